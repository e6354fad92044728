"""Image patches around grasp points: the one patch function every learner and policy uses.

A patch is centred on the grasp pixel, `PATCH_CONTEXT` (1.5) times the projected span of the
open fingertips on a side (context included, as the paper's 380 px on its Kinect), resampled
to the net's input size. Rotating a patch by alpha turns a grasp at angle theta into one at
theta + alpha: the image's u axis is world x and its v axis world -y, so a counter-clockwise
turn on screen is a counter-clockwise turn of the world seen from above.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from selfsup_grasp.sim.gripper import BAXTER, GripperSpec

PATCH_CONTEXT = 1.5


def fingertip_span(spec: GripperSpec = BAXTER) -> float:
    """Outer width (m) of the open fingertips, across the closing direction."""
    return spec.open_width + 2 * (spec.pad_thickness + spec.finger_thickness)


def patch_size_px(intrinsics: np.ndarray, world_from_camera: np.ndarray, spec: GripperSpec = BAXTER) -> float:
    """Side (px) of a grasp patch: 1.5x the fingertip span projected at the table plane."""
    height = float(world_from_camera[2, 3])  # camera above the table (z = 0); overhead camera
    return PATCH_CONTEXT * fingertip_span(spec) * float(intrinsics[0, 0]) / height


def extract_patch(image: np.ndarray, u: float, v: float, size_px: float, out_px: int,
                  rotation: float = 0.0) -> np.ndarray:
    """A square patch of side `size_px` centred on (u, v), turned counter-clockwise by
    `rotation` (rad), resampled to out_px x out_px (bilinear; borders replicated)."""
    scale = out_px / size_px
    # Map output pixels to input pixels: centre the output on (u, v), turned and scaled.
    c, s = math.cos(rotation), math.sin(rotation)
    centre_out = (out_px - 1) / 2
    # Input offset = R(rotation)^-1 applied on screen (v down), divided by scale.
    a = np.array([[c, -s], [s, c]]) / scale  # output (du, dv) -> input (du, dv)
    offset = np.array([u, v]) - a @ np.array([centre_out, centre_out])
    matrix = np.c_[a, offset]
    return cv2.warpAffine(image, matrix, (out_px, out_px), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def patches(image: np.ndarray, centres: np.ndarray, size_px: float, out_px: int,
            rotations: np.ndarray | None = None) -> np.ndarray:
    """N x out_px x out_px x C patches at centres (N x 2, (u, v) px)."""
    rotations = np.zeros(len(centres)) if rotations is None else rotations
    return np.stack([extract_patch(image, u, v, size_px, out_px, r) for (u, v), r in zip(centres, rotations)])
