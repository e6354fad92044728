"""Geometry without a simulator: pinhole cameras, projection, back-projection, grasp-frame rotations.

Only numpy: the simulator renders with these cameras, and perception, policies and learners
use them without importing PyBullet.

Frames: the camera frame is OpenCV's (x right, y down, z forward along the optical axis);
pixel (u, v) = (column, row) with integer coordinates at pixel centres. `world_from_camera`
is the 4x4 pose of the camera frame in the world frame (metres). Grasp frames: x = approach,
y = closing, z = x cross y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def look_at(eye, target, up) -> list[float]:
    """OpenGL view matrix (column-major) of a camera at `eye` looking at `target`, in float32
    arithmetic as PyBullet's computeViewMatrix does it (equal to it, bit for bit, for the
    overhead cameras in envs/; a test checks)."""
    f32 = np.float32
    eye, target, up = (np.asarray(v, f32) for v in (eye, target, up))
    forward = target - eye
    forward = forward / np.sqrt(forward @ forward).astype(f32)
    side = np.cross(forward, up).astype(f32)
    side = side / np.sqrt(side @ side).astype(f32)
    upward = np.cross(side, forward).astype(f32)
    matrix = np.array([side[0], upward[0], -forward[0], 0, side[1], upward[1], -forward[1], 0,
                       side[2], upward[2], -forward[2], 0,
                       -(side @ eye), -(upward @ eye), forward @ eye, 1], f32)
    return [float(v) for v in matrix]


@dataclass(frozen=True)
class CameraSpec:
    """A Kinect-like camera looking from `eye` at `target`."""

    width: int = 320
    """Image width (px)."""
    height: int = 240
    """Image height (px)."""
    fov_vertical: float = 43.0
    """Vertical field of view (degrees), as `computeProjectionMatrixFOV` takes it."""
    near: float = 0.3
    """Near clipping plane (m)."""
    far: float = 2.0
    """Far clipping plane (m)."""
    eye: tuple[float, float, float] = (0.0, 0.0, 0.7)
    """Camera position in the world (m)."""
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Point the optical axis passes through (m)."""
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    """World direction that appears as 'up' in the image."""
    depth_noise: float = 0.005
    """Standard deviation of multiplicative Gaussian depth noise (fraction of depth)."""
    rgb_noise: float = 2.0
    """Standard deviation of additive Gaussian RGB noise (intensity levels)."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera size must be positive, got {self.width}x{self.height}")
        if not 0 < self.near < self.far:
            raise ValueError(f"camera needs 0 < near < far, got near={self.near} far={self.far}")

    @property
    def intrinsics(self) -> np.ndarray:
        """3x3 pinhole matrix K (pixels)."""
        fy = (self.height / 2) / math.tan(math.radians(self.fov_vertical) / 2)
        return np.array([[fy, 0, (self.width - 1) / 2], [0, fy, (self.height - 1) / 2], [0, 0, 1]])

    @property
    def view_matrix(self) -> list[float]:
        """OpenGL view matrix (column-major, 16 floats) that the renderer draws with."""
        return look_at(self.eye, self.target, self.up)

    @property
    def world_from_camera(self) -> np.ndarray:
        """4x4 extrinsics: the OpenCV camera frame's pose in the world."""
        gl_from_world = np.array(self.view_matrix).reshape(4, 4).T  # PyBullet is column-major
        cv_from_world = np.diag([1.0, -1.0, -1.0, 1.0]) @ gl_from_world  # GL looks along -z, y up
        return np.linalg.inv(cv_from_world)


def depth_from_buffer(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer values in [0, 1] to metric depth along the optical axis (m)."""
    return (far * near / (far - (far - near) * buffer)).astype(np.float32)


def backproject(depth: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray,
                pixels: np.ndarray | None = None) -> np.ndarray:
    """World-frame points (N x 3, m) of the given (u, v) pixels, or of every pixel (H*W x 3)."""
    if pixels is None:
        v, u = np.indices(depth.shape)
        u, v, z = u.ravel(), v.ravel(), depth.ravel()
    else:
        pixels = np.asarray(pixels)
        u, v = pixels[:, 0], pixels[:, 1]
        z = depth[np.round(v).astype(int), np.round(u).astype(int)]
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    cam = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z, np.ones_like(z)], axis=0)
    return (world_from_camera @ cam)[:3].T


def project(points: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N x 2, float) of world points (N x 3)."""
    points = np.atleast_2d(points)
    cam = np.linalg.inv(world_from_camera) @ np.c_[points, np.ones(len(points))].T
    uv = intrinsics @ cam[:3]
    return (uv[:2] / uv[2]).T



# --- grasp-frame rotations ---------------------------------------------------------------


def top_down_matrix(theta: float) -> np.ndarray:
    approach = np.array([0.0, 0.0, -1.0])
    closing = np.array([math.cos(theta), math.sin(theta), 0.0])
    return np.column_stack([approach, closing, np.cross(approach, closing)])


def quat_from_matrix(rot: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix to a PyBullet quaternion (x, y, z, w)."""
    m = np.asarray(rot, float)
    trace = np.trace(m)
    if trace > 0:
        s = 2 * math.sqrt(1 + trace)
        q = (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * math.sqrt(1 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = s / 4
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return tuple(float(v) for v in q / np.linalg.norm(q))


def matrix_from_quat(quat) -> np.ndarray:
    """A PyBullet quaternion (x, y, z, w) to a 3x3 rotation matrix."""
    x, y, z, w = np.asarray(quat, float) / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def pose_matrix(position, quat) -> np.ndarray:
    """A 4 x 4 transform from a position and a PyBullet quaternion."""
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = matrix_from_quat(quat), position
    return out


def matrix_from_rotvec(rotvec) -> np.ndarray:
    """Rotation vector (axis * angle, rad) to a 3x3 matrix (Rodrigues)."""
    r = np.asarray(rotvec, float)
    angle = float(np.linalg.norm(r))
    if angle < 1e-12:
        return np.eye(3)
    k = r / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def rotvec_from_matrix(rot: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix to a rotation vector (rad)."""
    m = np.asarray(rot, float)
    angle = math.acos(max(-1.0, min(1.0, (np.trace(m) - 1) / 2)))
    if angle < 1e-9:
        return np.zeros(3)
    if angle > math.pi - 1e-6:  # near pi: axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(m) + 1) / 2, 0))
        i = int(np.argmax(axis))
        axis = m[:, i] + np.eye(3)[i]
        return axis / np.linalg.norm(axis) * angle
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) / (2 * math.sin(angle))
    return axis * angle


def voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    """One int64 per point naming its `voxel`-sized cell, ordered as the cells' (x, y, z) indices
    are ordered lexicographically: `np.unique` of these keys gives the cells in the order that
    `np.unique(cells, axis=0)` gives them, with the same inverse, counts and first indices, at
    a fraction of its time (a 1-D sort instead of one over rows)."""
    cells = np.floor(np.asarray(points) / voxel).astype(np.int64)  # in the points' own precision
    if len(cells) == 0:
        return np.zeros(0, np.int64)
    cells -= cells.min(axis=0)
    extent = cells.max(axis=0) + 1
    if float(extent[0]) * float(extent[1]) * float(extent[2]) >= 2.0 ** 62:
        raise ValueError(f"voxel {voxel} m is too fine for a cloud this wide ({extent.tolist()} cells)")
    return (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]
