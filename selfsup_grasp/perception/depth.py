"""Height above the table from metric depth, and the foreground it implies."""

from __future__ import annotations

import cv2
import numpy as np

from selfsup_grasp.core.geometry import CameraSpec, backproject


def height_map(depth: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """Height (m) of every pixel's surface point above the table plane z = 0 (H x W)."""
    points = backproject(depth, camera.intrinsics, camera.world_from_camera)
    return points[:, 2].reshape(depth.shape).astype(np.float32)


def depth_foreground(depth: np.ndarray, camera: CameraSpec, min_height: float = 0.01) -> np.ndarray:
    """Boolean mask of pixels standing `min_height` (m) above the table. A 5x5 median filter
    and a 3x3 opening keep sensor noise (~3 mm at 0.7 m) from making specks of foreground."""
    smooth = cv2.medianBlur(np.ascontiguousarray(depth, np.float32), 5)
    mask = (height_map(smooth, camera) > min_height).astype(np.uint8)
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
