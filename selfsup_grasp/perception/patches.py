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

from selfsup_grasp.core.gripper import BAXTER, GripperSpec

PATCH_CONTEXT = 1.5


def fingertip_span(spec: GripperSpec = BAXTER) -> float:
    """Outer width (m) of the open fingertips, across the closing direction."""
    return spec.open_width + 2 * (spec.pad_thickness + spec.finger_thickness)


def patch_size_px(intrinsics: np.ndarray, world_from_camera: np.ndarray, spec: GripperSpec = BAXTER) -> float:
    """Side (px) of a grasp patch: 1.5x the fingertip span projected at the table plane."""
    height = float(world_from_camera[2, 3])  # camera above the table (z = 0); overhead camera
    return PATCH_CONTEXT * fingertip_span(spec) * float(intrinsics[0, 0]) / height


def extract_patch(image: np.ndarray, u: float, v: float, size_px: float, out_px: int,
                  rotation: float = 0.0, out: np.ndarray | None = None) -> np.ndarray:
    """A square patch of side `size_px` centred on (u, v), turned counter-clockwise by
    `rotation` (rad), resampled to out_px x out_px (bilinear; borders replicated)."""
    scale = out_px / size_px
    c, s = math.cos(rotation) / scale, math.sin(rotation) / scale
    centre_out = (out_px - 1) / 2
    # Output pixel (p, q) samples input (u, v) + R(rotation) (p - centre, q - centre) / scale: on
    # screen (v down) that shows the input turned counter-clockwise by `rotation`.
    matrix = np.array([[c, -s, u - (c - s) * centre_out], [s, c, v - (s + c) * centre_out]])
    return cv2.warpAffine(image, matrix, (out_px, out_px), dst=out,
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)


def patches(image: np.ndarray, centres: np.ndarray, size_px: float, out_px: int,
            rotations: np.ndarray | None = None) -> np.ndarray:
    """N x out_px x out_px x C patches at centres (N x 2, (u, v) px)."""
    rotations = np.zeros(len(centres)) if rotations is None else rotations
    batch = np.empty((len(centres), out_px, out_px, *image.shape[2:]), image.dtype)
    for k, ((u, v), r) in enumerate(zip(centres, rotations)):
        extract_patch(image, float(u), float(v), size_px, out_px, float(r), out=batch[k])
    return batch
