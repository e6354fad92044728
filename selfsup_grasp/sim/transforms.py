"""Rotations for grasp frames (x = approach, y = closing, z = x cross y)."""

from __future__ import annotations

import math

import numpy as np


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
