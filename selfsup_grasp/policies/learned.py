"""The learned grasp policy: sample patches in the ROI, score 18 angles each, pick the best.

Patch mode (the paper): 800 patch centres drawn in the ROI, all scored in one batched
forward pass into an 800 x 18 graspability prior. Optional re-ranking (section 4.F): the top
10 (patch, angle) pairs are re-scored by the mean best-angle score of 10 patches around
each. Dense mode: the same net run fully-convolutionally over the whole image gives the
18-angle map at every stride-aligned centre in one pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from selfsup_grasp.angles import ANGLE_BINS, BIN_WIDTH, bin_centre
from selfsup_grasp.models.graspnet import GraspNet
from selfsup_grasp.perception.patches import patches
from selfsup_grasp.policies.random_policy import Bounds, PlanarGrasp
from selfsup_grasp.sim.camera import backproject


@dataclass
class Decision:
    grasp: PlanarGrasp
    score: float
    """The net's probability of success for the chosen (patch, angle)."""
    centres: np.ndarray
    """Candidate centres (N x 2 px) and their scores (N x 18): the graspability prior."""
    scores: np.ndarray


class LearnedPolicy:
    """Chooses planar grasps with a trained `GraspNet` from an RGB-D frame and an ROI mask."""

    def __init__(self, net: GraspNet, patch_px: float, samples: int = 800, rerank: bool = False,
                 mode: str = "patch", top: int = 10, neighbours: int = 10):
        if mode not in ("patch", "dense"):
            raise ValueError(f"mode must be 'patch' or 'dense', got {mode!r}")
        self.net, self.patch_px = net.eval(), patch_px
        self.samples, self.rerank, self.mode = samples, rerank, mode
        self.top, self.neighbours = top, neighbours

    # --- scoring ----------------------------------------------------------------------------
    @torch.no_grad()
    def score_patches(self, rgb: np.ndarray, centres: np.ndarray) -> np.ndarray:
        """Success probabilities (N x 18) of patches at centres (N x 2, (u, v) px)."""
        if len(centres) == 0:
            return np.zeros((0, ANGLE_BINS), np.float32)
        x = patches(rgb, centres, self.patch_px, self.net.preset.input_px)
        x = torch.from_numpy(x).permute(0, 3, 1, 2).float().div_(255.0)
        return torch.sigmoid(self.net(x)).numpy()

    @torch.no_grad()
    def dense_map(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(centres (M x 2 px), scores (M x 18)) for every stride-aligned patch of the image."""
        s = self.net.preset.input_px / self.patch_px
        h, w = rgb.shape[:2]
        size = (int(math.floor(w * s)), int(math.floor(h * s)))
        # Same bilinear sampling as `extract_patch`: scaled pixel q samples original q / s.
        scaled = cv2.warpAffine(rgb, np.array([[1 / s, 0, 0], [0, 1 / s, 0]]), size,
                                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        x = torch.from_numpy(scaled).permute(2, 0, 1)[None].float().div_(255.0)
        logits = self.net.dense_scores(x)  # 18 x H' x W'
        rows, cols = np.indices(logits.shape[1:])
        half = (self.net.preset.input_px - 1) / 2
        stride = self.net.stride
        centres = np.c_[(cols.ravel() * stride + half) / s, (rows.ravel() * stride + half) / s]
        return centres, torch.sigmoid(logits).reshape(ANGLE_BINS, -1).T.numpy()

    # --- choosing ---------------------------------------------------------------------------
    def candidates(self, rng: np.random.Generator, rgb: np.ndarray, region: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres in the region and their 18-angle scores, by patch or dense mode."""
        if self.mode == "dense":
            centres, scores = self.dense_map(rgb)
            u, v = np.round(centres).astype(int).T
            keep = region[np.clip(v, 0, region.shape[0] - 1), np.clip(u, 0, region.shape[1] - 1)]
            centres, scores = centres[keep], scores[keep]
            if len(centres) > self.samples:
                pick = np.sort(rng.choice(len(centres), self.samples, replace=False))
                centres, scores = centres[pick], scores[pick]
            return centres, scores
        rows, cols = np.nonzero(region)
        if len(rows) == 0:
            return np.zeros((0, 2)), np.zeros((0, ANGLE_BINS), np.float32)
        pick = rng.integers(len(rows), size=self.samples)
        centres = np.c_[cols[pick], rows[pick]].astype(np.float64)
        return centres, self.score_patches(rgb, centres)

    def choose(self, rng: np.random.Generator, rgb: np.ndarray, depth: np.ndarray, intrinsics: np.ndarray,
               world_from_camera: np.ndarray, bounds: Bounds, region: np.ndarray) -> Decision | None:
        """The best (patch, angle) in the region (None if the region is empty)."""
        region = _in_bounds(region, depth, intrinsics, world_from_camera, bounds)
        centres, scores = self.candidates(rng, rgb, region)
        if len(centres) == 0:
            return None
        flat = scores.ravel()
        if self.rerank:
            order = np.argsort(-flat)[: self.top]
            refined = []
            radius = self.patch_px / 8
            for k in order:
                i = k // ANGLE_BINS
                angle = rng.uniform(0, 2 * math.pi, self.neighbours)
                r = radius * np.sqrt(rng.uniform(0, 1, self.neighbours))
                around = centres[i] + np.c_[r * np.cos(angle), r * np.sin(angle)]
                refined.append(self.score_patches(rgb, around).max(axis=1).mean())
            best = int(order[int(np.argmax(refined))])
        else:
            best = int(np.argmax(flat))
        i, b = divmod(best, ANGLE_BINS)
        u, v = centres[i]
        x, y, _ = backproject(depth, intrinsics, world_from_camera, np.array([[u, v]]))[0]
        grasp = PlanarGrasp(float(u), float(v), float(x), float(y), float(bin_centre(b)))
        return Decision(grasp, float(scores[i, b]), centres, scores)


def sample_by_prior(policy: LearnedPolicy, rng: np.random.Generator, rgb: np.ndarray, depth: np.ndarray,
                    intrinsics: np.ndarray, world_from_camera: np.ndarray, bounds: Bounds,
                    region: np.ndarray, region_index: int = -1) -> tuple[PlanarGrasp, float] | None:
    """Stage k's trial (section 3.D): score `policy.samples` patches in the region into an
    N x 18 graspability prior and draw the executed (patch, angle) with probability
    proportional to it; the angle is uniform within the drawn bin. Returns the grasp and its
    prior score (None if the region is empty)."""
    region = _in_bounds(region, depth, intrinsics, world_from_camera, bounds)
    centres, scores = policy.candidates(rng, rgb, region)
    if len(centres) == 0:
        return None
    p = scores.ravel().astype(np.float64)
    k = int(rng.choice(len(p), p=p / p.sum()))
    i, b = divmod(k, ANGLE_BINS)
    u, v = centres[i]
    x, y, _ = backproject(depth, intrinsics, world_from_camera, np.array([[u, v]]))[0]
    theta = float((b + rng.uniform()) * BIN_WIDTH)
    return PlanarGrasp(float(u), float(v), float(x), float(y), theta, region_index), float(scores[i, b])


def _in_bounds(region: np.ndarray, depth: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray,
               bounds: Bounds) -> np.ndarray:
    """The region's pixels whose world point (from depth) lies within the workspace bounds."""
    rows, cols = np.nonzero(region)
    points = backproject(depth, intrinsics, world_from_camera, np.c_[cols, rows])
    (x0, x1), (y0, y1) = bounds
    keep = (points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)
    out = np.zeros_like(region, dtype=bool)
    out[rows[keep], cols[keep]] = True
    return out
