"""The paper's stage-0 policy: a region at random, a point uniform in it, an angle uniform
in [0, pi)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from selfsup_grasp.sim.camera import CameraSpec, backproject, project

Bounds = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class PlanarGrasp:
    """A planar grasp in pixels and in the world frame."""

    u: float
    v: float
    """Grasp point (px)."""
    x: float
    y: float
    """Grasp point (m, world), from depth."""
    theta: float
    """Closing direction from world x (rad, [0, pi))."""
    region: int = -1
    """Index of the region it was drawn in; -1: none (anywhere in bounds)."""

    @property
    def action(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta


def random_planar_grasp(rng: np.random.Generator, depth: np.ndarray, camera: CameraSpec, bounds: Bounds,
                        region: np.ndarray | None = None, region_index: int = -1) -> PlanarGrasp:
    """A pixel drawn uniformly from `region` (a boolean mask) among those whose world point
    lies within `bounds` ((x0, x1), (y0, y1)), or anywhere in bounds if there is none."""
    K, pose = camera.intrinsics, camera.world_from_camera
    rows, cols = np.nonzero(region if region is not None else np.ones(depth.shape, bool))
    points = backproject(depth, K, pose, np.c_[cols, rows])
    (x0, x1), (y0, y1) = bounds
    inside = np.flatnonzero((points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1))
    theta = float(rng.uniform(0.0, math.pi))
    if len(inside) == 0:  # nothing to aim at: a point uniform in the workspace, at table height
        x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
        u, v = project(np.array([[x, y, 0.0]]), K, pose)[0]
        return PlanarGrasp(float(u), float(v), x, y, theta, -1)
    k = inside[int(rng.integers(len(inside)))]
    return PlanarGrasp(float(cols[k]), float(rows[k]), float(points[k, 0]), float(points[k, 1]), theta,
                       region_index)


def random_region_grasp(rng: np.random.Generator, depth: np.ndarray, camera: CameraSpec, bounds: Bounds,
                        regions: list[np.ndarray]) -> PlanarGrasp:
    """The paper's random trial: one of the foreground regions at random, then a point in it."""
    if not regions:
        return random_planar_grasp(rng, depth, camera, bounds, np.zeros(depth.shape, bool))
    index = int(rng.integers(len(regions)))
    return random_planar_grasp(rng, depth, camera, bounds, regions[index], index)
