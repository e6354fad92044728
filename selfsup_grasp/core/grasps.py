"""Grasp actions, the one vocabulary of policies, the env and the grasp executor.

Units: metres and radians, world frame (table top at z = 0). Gripper frame: x = approach,
y = closing, z = x cross y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from selfsup_grasp.core.geometry import rotvec_from_matrix


@dataclass(frozen=True)
class PlanarGrasp:
    """A top-down grasp (the paper's (x, y, theta)), in pixels and in the world frame; the
    executor takes its height from the depth image."""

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

    def as_array(self) -> np.ndarray:
        """The planar env's action (x, y, theta)."""
        return np.array(self.action, np.float32)


@dataclass(frozen=True)
class PoseGrasp:
    """An SE(3) grasp: the TCP's world position (m) and rotation (columns: approach, closing, normal)."""

    position: np.ndarray
    rotation: np.ndarray

    def as_array(self) -> np.ndarray:
        """The 6-DoF env's action: position (m) and rotation vector (rad)."""
        return np.r_[self.position, rotvec_from_matrix(self.rotation)].astype(np.float32)


GraspAction = PlanarGrasp | PoseGrasp


def approach_tilt_deg(rotations: np.ndarray) -> np.ndarray | float:
    """How far each grasp frame's approach leans from straight down (degrees; 0: top-down, 90:
    from the side), for one rotation (3, 3) or a stack (..., 3, 3)."""
    tilt = np.degrees(np.arccos(np.clip(-np.asarray(rotations)[..., 2, 0], -1.0, 1.0)))
    return float(tilt) if np.ndim(tilt) == 0 else tilt
