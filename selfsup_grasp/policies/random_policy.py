"""The paper's stage-0 policy: a point uniform in a region, an angle uniform in [0, pi)."""

from __future__ import annotations

import math

import numpy as np

from selfsup_grasp.sim.camera import CameraSpec, backproject

Bounds = tuple[tuple[float, float], tuple[float, float]]


def random_planar_grasp(rng: np.random.Generator, depth: np.ndarray, camera: CameraSpec, bounds: Bounds,
                        region: np.ndarray | None = None) -> tuple[float, float, float]:
    """(x m, y m, theta rad): a pixel drawn uniformly from `region` (a boolean mask) among those
    whose world point lies within `bounds` ((x0, x1), (y0, y1)); anywhere in bounds if none."""
    rows, cols = np.nonzero(region if region is not None else np.ones(depth.shape, bool))
    points = backproject(depth, camera.intrinsics, camera.world_from_camera, np.c_[cols, rows])
    (x0, x1), (y0, y1) = bounds
    inside = (points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)
    theta = float(rng.uniform(0.0, math.pi))
    if not inside.any():
        return float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), theta
    x, y, _ = points[np.flatnonzero(inside)[int(rng.integers(inside.sum()))]]
    return float(x), float(y), theta
