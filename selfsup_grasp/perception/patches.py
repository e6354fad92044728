"""Image patches around grasp points: the one patch function every learner and policy uses.

A patch is centred on the grasp pixel, `PATCH_CONTEXT` (1.5) times the projected span of the
open fingertips on a side (context included, as the paper's 380 px on its Kinect), resampled
to the net's input size. Rotating a patch by alpha turns a grasp at angle theta into one at
theta + alpha: the image's u axis is world x and its v axis world -y, so a counter-clockwise
turn on screen is a counter-clockwise turn of the world seen from above.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import cache

import cv2
import numpy as np

from selfsup_grasp.core.arrays import distinct_rows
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
    # `patch_matrices` for one patch, in scalars: at N = 1 its arrays cost as much as the warp, and
    # training crops patch by patch; tests/test_learning.py holds the two to the same bits.
    scale = out_px / size_px
    c, s = math.cos(rotation) / scale, math.sin(rotation) / scale
    centre_out = (out_px - 1) / 2
    matrix = np.array([[c, -s, u - (c - s) * centre_out], [s, c, v - (s + c) * centre_out]])
    return _warp(image, matrix, out_px, out)


def patch_matrices(centres: np.ndarray, size_px: float, out_px: int, rotations: np.ndarray) -> np.ndarray:
    """N x 2 x 3 inverse affine maps, output pixel -> input pixel, of the patches at centres
    (N x 2, (u, v) px) turned by rotations (N,): output pixel (p, q) samples input (u, v) +
    R(rotation) (p - centre, q - centre) / scale, which on screen (v down) shows the input
    turned counter-clockwise by `rotation`."""
    scale = out_px / size_px
    # math.cos / math.sin, not NumPy's (whose vectorised float64 kernels may differ by an ulp).
    c = np.array([math.cos(r) for r in rotations], float) / scale
    s = np.array([math.sin(r) for r in rotations], float) / scale
    centre_out = (out_px - 1) / 2
    matrices = np.empty((len(centres), 2, 3))
    matrices[:, 0, 0], matrices[:, 0, 1], matrices[:, 0, 2] = c, -s, centres[:, 0] - (c - s) * centre_out
    matrices[:, 1, 0], matrices[:, 1, 1], matrices[:, 1, 2] = s, c, centres[:, 1] - (s + c) * centre_out
    return matrices


_WARP = (cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, cv2.BORDER_REPLICATE)
"""warpAffine's flags and border, passed by position (keywords cost ~2 us of a ~10 us warp)."""


def _warp(image: np.ndarray, matrix: np.ndarray, out_px: int, out: np.ndarray | None) -> np.ndarray:
    return cv2.warpAffine(image, matrix, (out_px, out_px), out, *_WARP)


def patches(image: np.ndarray, centres: np.ndarray, size_px: float, out_px: int,
            rotations: np.ndarray | None = None) -> np.ndarray:
    """N x out_px x out_px x C patches at centres (N x 2, (u, v) px): `extract_patch` of each, its
    maps computed for all at once (a warp of a 48 px patch takes about as long as its Python)."""
    batch, inverse = distinct_patches(image, centres, size_px, out_px, rotations)
    return batch[inverse]


def distinct_patches(image: np.ndarray, centres: np.ndarray, size_px: float, out_px: int,
                     rotations: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(batch, inverse): one patch per distinct (centre, rotation) pair, and `batch[inverse]` the
    N patches asked for. Policies draw centres with
    replacement (a fifth of 800 repeat in a clutter's regions, half on one object), and what
    reads a patch (HoG, the net's convolutions) need read each once."""
    centres = np.asarray(centres, float).reshape(-1, 2)
    rotations = np.zeros(len(centres)) if rotations is None else np.asarray(rotations, float)
    first, inverse = distinct_rows(np.c_[centres, rotations])
    batch = np.empty((len(first), out_px, out_px, *image.shape[2:]), image.dtype)
    matrices = patch_matrices(centres[first], size_px, out_px, rotations[first])
    in_parallel(lambda i: _warp(image, matrices[i], out_px, batch[i]), len(first))
    return batch, inverse


def in_parallel(work: Callable[[int], None], count: int) -> None:
    """`work(k)` for k in range(count), in contiguous runs on `cv2.getNumThreads()` threads: for
    OpenCV calls that release the GIL and are each too small for OpenCV's own threads to help
    (HoG of a 48 px patch, a patch's warp). A pool's worker process sets one
    (`pipeline.workers.single_thread`)."""
    threads = min(cv2.getNumThreads(), max(1, count // 64))
    if threads <= 1:
        for k in range(count):
            work(k)
        return
    bounds = np.linspace(0, count, threads + 1).astype(int)

    def run(run_index: int) -> None:
        for k in range(bounds[run_index], bounds[run_index + 1]):
            work(k)

    list(_executor(threads, os.getpid()).map(run, range(threads)))


@cache
def _executor(threads: int, pid: int) -> ThreadPoolExecutor:
    """One pool per process (a fork's copy of its parent's pool has no threads)."""
    return ThreadPoolExecutor(threads, thread_name_prefix="patches")
