"""Height above the table from metric depth: the foreground it implies, and the depth channel
of RGB-D patches."""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

from selfsup_grasp.core.geometry import CameraSpec, backproject

NetInput = Literal["rgb", "rgbd"]
HEIGHT_UNIT = 0.001
"""Metres per level of the uint8 height channel: 1 mm, up to 255 mm above the table."""


def height_map(depth: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray) -> np.ndarray:
    """Height (m) of every pixel's surface point above the table plane z = 0 (H x W)."""
    points = backproject(depth, intrinsics, world_from_camera)
    return points[:, 2].reshape(depth.shape).astype(np.float32)


def depth_foreground(depth: np.ndarray, camera: CameraSpec, min_height: float = 0.01) -> np.ndarray:
    """Boolean mask of pixels standing `min_height` (m) above the table. A 5x5 median filter
    and a 3x3 opening keep sensor noise (~3 mm at 0.7 m) from making specks of foreground."""
    smooth = cv2.medianBlur(np.ascontiguousarray(depth, np.float32), 5)
    mask = (height_map(smooth, camera.intrinsics, camera.world_from_camera) > min_height).astype(np.uint8)
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)


def net_image(rgb: np.ndarray, depth: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray,
              net_input: NetInput) -> np.ndarray:
    """The image patches are cut from: RGB (H x W x 3), or RGB and the height above the table in
    mm (H x W x 4, uint8; the depth channel that tells a graspable edge from a painted one)."""
    if net_input == "rgb":
        return rgb
    height = height_map(depth, intrinsics, world_from_camera) / HEIGHT_UNIT
    return np.dstack([rgb, np.clip(np.rint(height), 0, 255).astype(np.uint8)])


def view_cloud(depth: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray,
               reach: tuple[tuple[float, float], tuple[float, float]], min_height: float = 0.01,
               max_height: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """The single-view point cloud of what stands on the table: world points (N x 3, float32)
    within `reach` and between `min_height` and `max_height` above the table (the table plane,
    which the robot knows, is cut at 3 sigma of the ~3.5 mm depth noise, judged on a 5 x 5
    median of the depth so that lone noisy pixels are not taken for objects), and their flat
    pixel indices. Non-finite depth is a clear error, not a silent hole."""
    if depth.size == 0:
        raise ValueError("view cloud: the depth image is empty")
    if not np.all(np.isfinite(depth)):
        bad = int(np.sum(~np.isfinite(depth)))
        raise ValueError(f"view cloud: the depth image holds {bad} non-finite values (NaN or inf)")
    points = backproject(depth, intrinsics, world_from_camera)
    height = height_map(cv2.medianBlur(np.ascontiguousarray(depth, np.float32), 5), intrinsics,
                        world_from_camera).ravel()
    (x0, x1), (y0, y1) = reach
    keep = np.flatnonzero((points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)
                          & (height > min_height) & (height < max_height))
    return points[keep].astype(np.float32), keep
