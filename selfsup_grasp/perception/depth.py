"""Height above the table from metric depth, and the foreground it implies."""

from __future__ import annotations

import numpy as np

from selfsup_grasp.sim.camera import CameraSpec, backproject


def height_map(depth: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """Height (m) of every pixel's surface point above the table plane z = 0 (H x W)."""
    points = backproject(depth, camera.intrinsics, camera.world_from_camera)
    return points[:, 2].reshape(depth.shape).astype(np.float32)


def depth_foreground(depth: np.ndarray, camera: CameraSpec, min_height: float = 0.008) -> np.ndarray:
    """Boolean mask of pixels that stand `min_height` (m) above the table."""
    return height_map(depth, camera) > min_height
