"""Grasp angles: theta in [0, pi) (the gripper is symmetric) and the paper's 18 bins of 10 degrees."""

from __future__ import annotations

import math

import numpy as np

ANGLE_BINS = 18
BIN_WIDTH = math.pi / ANGLE_BINS


def wrap_angle(theta):
    """Angle(s) wrapped into [0, pi)."""
    return np.mod(theta, math.pi)


def angle_bin(theta):
    """Bin index (0..17) of angle(s) theta (rad); bin b covers [b * 10, (b + 1) * 10) degrees."""
    bins = np.floor(wrap_angle(theta) / BIN_WIDTH).astype(int) % ANGLE_BINS
    return int(bins) if np.ndim(bins) == 0 else bins


def bin_centre(b):
    """Centre angle (rad) of bin(s) b."""
    return (np.asarray(b) + 0.5) * BIN_WIDTH
