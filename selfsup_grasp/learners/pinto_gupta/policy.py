"""The Pinto-Gupta policies: sample patches in the ROI, score 18 angles each, then choose.

Patch mode (the paper): 800 patch centres drawn in the ROI, all scored in one batched
forward pass into an 800 x 18 graspability prior. Optional re-ranking (section 4.F): the top
10 (patch, angle) pairs are re-scored by the mean best-angle score of 10 patches around
each. Dense mode: the same net run fully-convolutionally over the whole image gives the
18-angle map at every stride-aligned centre in one pass. `PriorSamplingPolicy` is a stage-k
trial (section 3.D): it draws the executed (patch, angle) in proportion to that prior.

A shared-head net scores a (patch, angle) on the patch turned by -angle, one forward pass per
pair, so 800 x 18 would cost 18 times the paper's pass: it scores the 800 patches at `coarse`
evenly spaced angles, then the `refine` best of them at all 18 (800 x 3 + 16 x 18 = 2688 patches).
In dense mode it turns the region's neighbourhood once per angle instead and runs the net over
the 18 turned crops in one pass (`TurnedMaps`): every stride-aligned patch of every turn scored,
each turn's lattice of centres a candidate set, and any point's 18 scores read off the maps.
"""

from __future__ import annotations

import copy
import itertools
import math
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from selfsup_grasp.core.angles import ANGLE_BINS, BIN_WIDTH, bin_centre
from selfsup_grasp.core.geometry import backproject
from selfsup_grasp.core.grasps import PlanarGrasp
from selfsup_grasp.learners.pinto_gupta.graspnet import NORMALISED_PIXELS, SHARED, GraspNet
from selfsup_grasp.learning import devices
from selfsup_grasp.perception.depth import net_image
from selfsup_grasp.perception.patches import distinct_patches, patch_matrices
from selfsup_grasp.policies.base import Decision, Laps, Observation, Policy
from selfsup_grasp.policies.random_policy import random_region_grasp

PRECISIONS = ("auto", "float32", "bfloat16")
"""The shared head's dense maps' arithmetic: auto is bfloat16 where the processor has bfloat16
units (oneDNN says so), float32 elsewhere (emulated bfloat16 is slower than float32)."""

SCENE_CHANGE_PIXELS = 30
"""A scene changed if more pixels than this moved by over 1 cm in depth (5 x 5 median): sensor
noise alone moves none (measured), an object pushed by 1 cm moves ~200."""


class CnnPolicy(Policy):
    """Chooses planar grasps with a trained `GraspNet`: the best (patch, angle) in the reachable ROI.

    Options beyond the paper (all off by default, so its tables are unchanged): `smooth` adds
    that weight of the two neighbouring angle bins' scores to each bin's when choosing (the
    10 degree bins are not independent); `avoid_failures` lowers, by `avoid_factor`, the score of
    grasps within `avoid_radius` (m) and `avoid_degrees` of one that failed earlier in the episode,
    while the scene has not changed since."""

    name = "cnn"

    def __init__(self, net: GraspNet, patch_px: float, samples: int = 800, rerank: bool = False,
                 mode: str = "patch", top: int = 10, neighbours: int = 10, smooth: float = 0.0,
                 avoid_failures: bool = False, avoid_radius: float = 0.015, avoid_degrees: float = 20.0,
                 avoid_factor: float = 0.1, coarse: int = 3, refine: int = 16, precision: str = "auto",
                 lattice: int | None = None, refine_lattice: bool = False):
        super().__init__()
        self.refine_lattice = bool(refine_lattice)
        self.lattice = net.stride if lattice is None else int(lattice)
        if self.lattice < 1 or net.stride % self.lattice:
            raise ValueError(f"lattice must divide the net's stride ({net.stride} px), got {lattice}")
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
        if mode not in ("patch", "dense"):
            raise ValueError(f"mode must be 'patch' or 'dense', got {mode!r}")
        if not 1 <= coarse <= ANGLE_BINS or refine < 1:
            raise ValueError(f"need 1 <= coarse <= {ANGLE_BINS} and refine >= 1, got coarse={coarse} refine={refine}")
        self.coarse_bins = np.round(np.arange(coarse) * ANGLE_BINS / coarse).astype(int)
        self.refine = int(refine)
        if not 0 <= smooth <= 1 or not 0 <= avoid_factor <= 1:
            raise ValueError(f"smooth and avoid_factor must lie in [0, 1], got {smooth} and {avoid_factor}")
        self.net, self.patch_px = net.eval(), patch_px
        self.samples, self.rerank, self.mode = samples, rerank, mode
        self.top, self.neighbours = top, neighbours
        self.smooth, self.avoid_failures = smooth, bool(avoid_failures)
        self.avoid_radius, self.avoid_angle, self.avoid_factor = avoid_radius, math.radians(avoid_degrees), avoid_factor
        self._inference_s = 0.0
        self._failures: list[tuple[float, float, float, np.ndarray]] = []
        self._depth: np.ndarray | None = None
        self._maps: TurnedMaps | None = None
        if precision == "auto":
            precision = "bfloat16" if torch.ops.mkldnn._is_mkldnn_bf16_supported() else "float32"
        self.precision = precision
        self._dense_net: GraspNet | None = None

    def reset(self, seed) -> None:
        super().reset(seed)
        self._failures, self._depth = [], None

    def feedback(self, decision: Decision, success: bool) -> None:
        grasp = decision.action
        if self.avoid_failures and not success and isinstance(grasp, PlanarGrasp) and self._depth is not None:
            self._failures.append((grasp.x, grasp.y, grasp.theta, self._depth))

    @classmethod
    def from_model(cls, path: str | Path, **options) -> "CnnPolicy":
        """The policy of a saved model (`selfsup-grasp train`'s model.pt)."""
        from selfsup_grasp.learners.pinto_gupta.train import load_model

        net, meta = load_model(path)
        policy = cls(net.to(devices.current()), meta["patch_px"], **options)
        policy.version = meta["version"]
        return policy

    # --- scoring ----------------------------------------------------------------------------
    @torch.inference_mode()
    def score_patches(self, image: np.ndarray, centres: np.ndarray, bins: np.ndarray | None = None,
                      batch: int | None = None) -> np.ndarray:
        """Success probabilities (N x 18, or N x len(bins)) of grasps at centres (N x 2, (u, v)
        px) of `image` (the net's input: `net_image`): the 18 heads on one patch per centre, or
        the shared head on each centre's patch turned to each bin; the scores of each `batch`
        centres as a pass of their own would give them."""
        bins = np.arange(ANGLE_BINS) if bins is None else np.asarray(bins)
        if len(centres) == 0:
            return np.zeros((0, len(bins)), np.float32)
        shared = self.net.heads == SHARED
        turns = np.tile(-bin_centre(bins), len(centres)) if shared else None
        x, inverse = distinct_patches(image, np.repeat(centres, len(bins), axis=0) if shared else centres,
                                      self.patch_px, self.net.preset.input_px, turns)
        start = time.perf_counter()
        rows = batch and batch * (len(bins) if shared else 1)
        scores = torch.sigmoid(self.net.logits_of_pixels(x, inverse, rows)).cpu().numpy()
        self._inference_s += time.perf_counter() - start
        return scores.reshape(len(centres), len(bins)) if shared else scores[:, bins]

    @torch.inference_mode()
    def dense_map(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(centres (M x 2 px), scores (M x 18)) for every stride-aligned patch of the image."""
        s = self.net.preset.input_px / self.patch_px
        h, w = image.shape[:2]
        size = (int(math.floor(w * s)), int(math.floor(h * s)))
        # Same bilinear sampling as `extract_patch`: scaled pixel q samples original q / s.
        scaled = cv2.warpAffine(image, np.array([[1 / s, 0, 0], [0, 1 / s, 0]]), size,
                                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        x = torch.from_numpy(scaled).permute(2, 0, 1)[None].float().div_(255.0).to(self.net.fc8.weight.device)
        start = time.perf_counter()
        logits = self.net.dense_scores(x).cpu()  # 18 x H' x W'
        self._inference_s += time.perf_counter() - start
        rows, cols = np.indices(logits.shape[1:])
        half = (self.net.preset.input_px - 1) / 2
        stride = self.net.stride
        centres = np.c_[(cols.ravel() * stride + half) / s, (rows.ravel() * stride + half) / s]
        return centres, torch.sigmoid(logits).reshape(ANGLE_BINS, -1).T.numpy()

    @torch.inference_mode()
    def turned_maps(self, image: np.ndarray, region: np.ndarray) -> "TurnedMaps":
        """Dense maps of the region's neighbourhood: the 18 scores of every stride-aligned patch,
        one pass of the net. A shared head's crops are the neighbourhood turned to each of the 18
        bins (its one output per turn); the 18 heads' one crop is it unturned (18 outputs). Each
        crop is sampled as `extract_patch` samples its patches; with a `lattice` finer than the
        net's stride, the crops shifted by it too ((stride / lattice)^2 times the crops)."""
        rows, cols = np.nonzero(region)
        scale = self.net.preset.input_px / self.patch_px
        stride, size = self.net.stride, self.net.preset.input_px
        middle = np.array([cols.min() + cols.max(), rows.min() + rows.max()], float) / 2
        radius = 0.5 * math.hypot(cols.max() - cols.min(), rows.max() - rows.min()) + 1
        steps = math.ceil(radius * scale / stride)  # lattice points each side of the middle
        side = size + 2 * steps * stride
        turns = -bin_centre(np.arange(ANGLE_BINS)) if self.net.heads == SHARED else np.zeros(1)
        lattice_middle = np.full(2, steps * stride + (size - 1) / 2)
        matrices = patch_matrices(np.repeat(middle[None], len(turns), axis=0), self.patch_px, size, turns)
        # The patch maps' output centre is (size - 1) / 2; the crop's is `lattice_middle`.
        matrices[:, :, 2] -= np.einsum("bij,j->bi", matrices[:, :, :2], lattice_middle - (size - 1) / 2)
        # A lattice finer than the net's stride: the crops again, shifted by `lattice` px at a time.
        shifts = [(dx, dy) for dy in range(0, stride, self.lattice) for dx in range(0, stride, self.lattice)]
        crops = np.empty((len(shifts) * len(turns), side, side, image.shape[2]), np.uint8)
        for k, (shift, matrix) in enumerate(itertools.product(shifts, matrices)):
            shifted = np.c_[matrix[:, :2], matrix[:, 2] + matrix[:, :2] @ shift]
            cv2.warpAffine(image, shifted, (side, side), crops[k], cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                           cv2.BORDER_REPLICATE)  # OpenCV's own threads split each crop
        flat = crops.reshape(len(crops) * side, -1)
        x = torch.from_numpy(cv2.LUT(flat, NORMALISED_PIXELS)).view(*crops.shape).permute(0, 3, 1, 2)
        x = x.to(self.net.fc8.weight.device)
        if self._dense_net is None:
            self._dense_net = copy.deepcopy(self.net).to(getattr(torch, self.precision))
        start = time.perf_counter()
        # Channels-last: oneDNN's fastest layout for 18 crops (2x); bfloat16 another 2x where the
        # processor has its units (18 crops of 200 px: 40 ms float32, 22 channels-last, 10 bfloat16).
        x = x.to(getattr(torch, self.precision)).contiguous(memory_format=torch.channels_last)
        logits = self._dense_net.dense_logits_of_normalised(x).float().cpu()
        logits = logits.reshape(len(shifts), ANGLE_BINS, *logits.shape[2:])  # shifts x 18 x H' x W'
        self._inference_s += time.perf_counter() - start
        per, (height, width) = stride // self.lattice, logits.shape[2:]
        maps = np.empty((ANGLE_BINS, height * per, width * per), np.float32)
        for k, (dx, dy) in enumerate(shifts):  # interleaved: shift (dx, dy) fills every per-th point
            maps[:, dy // self.lattice::per, dx // self.lattice::per] = torch.sigmoid(logits[k]).numpy()
        return TurnedMaps(matrices, self.lattice, (size - 1) / 2, maps)

    def refined(self, image: np.ndarray, region: np.ndarray, centres: np.ndarray,
                scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The candidates and, around each of the `refine` best (centre, bin) pairs of the lattice,
        the 8 points half a lattice step away (along that bin's crop axes) in the region, each
        scored exactly on its own patch at that bin: the lattice's resolution halved where the
        choice is made, for 8 x `refine` patches."""
        best = np.argsort(-scores.ravel(), kind="stable")[:self.refine]
        rows, bins = np.divmod(best, ANGLE_BINS)
        half = self.lattice / 2
        steps = np.array([(dx, dy) for dy in (-half, 0, half) for dx in (-half, 0, half) if dx or dy])
        axes = self._maps.matrices[bins, :, :2]  # crop -> image, per chosen bin
        near = (centres[rows, None, :] + np.einsum("kij,sj->ksi", axes, steps)).reshape(-1, 2)
        near_bins = np.repeat(bins, len(steps))
        keep = in_region(near, region)
        near, near_bins = near[keep], near_bins[keep]
        if not len(near):
            return centres, scores
        shared = self.net.heads == SHARED
        x, inverse = distinct_patches(image, near, self.patch_px, self.net.preset.input_px,
                                      -bin_centre(near_bins) if shared else None)
        # Padded to one batch size: oneDNN sets up its kernels once per shape (a patch's features
        # are the same bits in any batch), so every decision reuses the first one's.
        x = np.concatenate([x, np.repeat(x[-1:], self.refine * len(steps) - len(x), axis=0)])
        start = time.perf_counter()
        with torch.inference_mode():
            logits = self.net.logits_of_pixels(x, inverse)
            exact = torch.sigmoid(logits[:, 0] if shared else logits[torch.arange(len(near)), near_bins]).cpu().numpy()
        self._inference_s += time.perf_counter() - start
        near_scores = self._maps.scores(near)
        near_scores[np.arange(len(near)), near_bins] = exact
        return np.r_[centres, near], np.r_[scores, near_scores]

    def image(self, observation: Observation) -> np.ndarray:
        """The image the net reads: RGB, or RGB-D for a net trained with the height channel."""
        net_input = "rgbd" if self.net.channels == 4 else "rgb"
        return net_image(observation.rgb, observation.depth, observation.intrinsics, observation.extrinsics, net_input)

    def candidates(self, region: np.ndarray, image: np.ndarray, full: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Centres in the region and their 18-angle scores, by patch or dense mode; a shared-head
        net scores every angle of the best few only, unless `full`."""
        rng = self.rng
        self._maps = None
        if self.mode == "dense":
            if not region.any():
                return np.zeros((0, 2)), np.zeros((0, ANGLE_BINS), np.float32)
            self._maps = self.turned_maps(image, region)
            centres = self._maps.centres()
            centres = centres[in_region(centres, region)]
            scores = self._maps.scores(centres)
            return self.refined(image, region, centres, scores) if self.refine_lattice else (centres, scores)
        rows, cols = np.nonzero(region)
        if len(rows) == 0:
            return np.zeros((0, 2)), np.zeros((0, ANGLE_BINS), np.float32)
        pick = rng.integers(len(rows), size=self.samples)
        centres = np.c_[cols[pick], rows[pick]].astype(np.float64)
        if self.net.heads != SHARED or full:
            return centres, self.score_patches(image, centres)
        scores = np.zeros((len(centres), ANGLE_BINS), np.float32)  # unscored (patch, angle) pairs rank last
        scores[:, self.coarse_bins] = self.score_patches(image, centres, self.coarse_bins)
        best = np.argsort(-scores.max(axis=1), kind="stable")[:self.refine]
        scores[best] = self.score_patches(image, centres[best])
        return centres, scores

    # --- choosing ---------------------------------------------------------------------------
    def choice_scores(self, observation: Observation, centres: np.ndarray, scores: np.ndarray) -> np.ndarray:
        """What the choice ranks by: the heads' scores, smoothed across neighbouring angle bins
        and lowered near failures in an unchanged scene (the options); the raw scores without them."""
        out = scores
        if self.smooth:
            out = (out + self.smooth * (np.roll(out, 1, axis=1) + np.roll(out, -1, axis=1))) / (1 + 2 * self.smooth)
        if self.avoid_failures:
            depth = cv2.medianBlur(np.ascontiguousarray(observation.depth, np.float32), 5)
            self._depth = depth
            same = [f for f in self._failures if int((np.abs(f[3] - depth) > 0.01).sum()) <= SCENE_CHANGE_PIXELS]
            if same:
                points = backproject(observation.depth, observation.intrinsics, observation.extrinsics, centres)
                angles = bin_centre(np.arange(ANGLE_BINS))
                out = out.copy()
                for x, y, theta, _ in same:
                    near = np.hypot(points[:, 0] - x, points[:, 1] - y) <= self.avoid_radius
                    turn = np.abs((angles - theta + math.pi / 2) % math.pi - math.pi / 2) <= self.avoid_angle
                    out[np.ix_(near, turn)] *= self.avoid_factor
        return out

    def act(self, observation: Observation) -> Decision:
        """The best (patch, angle) in the reachable ROI."""
        self._inference_s = 0.0
        lap = Laps()
        region = observation.reachable(observation.roi_mask)
        image = self.image(observation)
        lap("reachable region and net image")
        centres, scores = self.candidates(region, image)
        lap("patches and inference")
        scored_ms = 1000 * self._inference_s
        if len(centres) == 0:
            return Decision(None, reason="no foreground region in reach")
        flat = self.choice_scores(observation, centres, scores).ravel()
        if self.rerank:
            order = np.argsort(-flat)[: self.top]
            around = []
            radius = self.patch_px / 8
            for k in order:
                i = k // ANGLE_BINS
                angle = self.rng.uniform(0, 2 * math.pi, self.neighbours)
                r = radius * np.sqrt(self.rng.uniform(0, 1, self.neighbours))
                around.append(centres[i] + np.c_[r * np.cos(angle), r * np.sin(angle)])
            around = np.concatenate(around)
            best_angles = (self._maps.scores(around) if self._maps is not None else
                           self.score_patches(image, around, batch=self.neighbours)).max(axis=1)
            refined = [group.mean() for group in best_angles.reshape(len(order), self.neighbours)]
            best = int(order[int(np.argmax(refined))])
        else:
            best = int(np.argmax(flat))
        i, b = divmod(best, ANGLE_BINS)
        grasp = observation.planar_grasp(*centres[i], float(bin_centre(b)))
        lap("choice" + (" (re-ranking: patches and inference)" if self.rerank else ""))
        cropping = lap.ms.pop("patches and inference") - scored_ms
        stages = {**lap.ms, "patches (cropping)": cropping}
        return Decision(grasp, float(scores[i, b]), inference_ms=1000 * self._inference_s, candidates=centres,
                        candidate_scores=scores, stages_ms=stages)


class PriorSamplingPolicy(CnnPolicy):
    """A stage-k trial (section 3.D): a region at random, `samples` patches in it scored into an
    N x 18 graspability prior, the executed (patch, angle) drawn with probability proportional
    to it, the angle uniform within the drawn bin. Where the region is out of reach (or there is
    none) the trial is a random one, as at stage 0. The decision's score is the prior's."""

    name = "cnn-prior"

    def act(self, observation: Observation) -> Decision:
        self._inference_s = 0.0
        regions = observation.regions
        if not regions:
            return Decision(random_region_grasp(self.rng, observation))
        index = int(self.rng.integers(len(regions)))
        centres, scores = self.candidates(observation.reachable(regions[index]), self.image(observation), full=True)
        if len(centres) == 0:
            return Decision(random_region_grasp(self.rng, observation))
        p = scores.ravel().astype(np.float64)
        k = int(self.rng.choice(len(p), p=p / p.sum()))
        i, b = divmod(k, ANGLE_BINS)
        theta = float((b + self.rng.uniform()) * BIN_WIDTH)
        return Decision(observation.planar_grasp(*centres[i], theta, index), float(scores[i, b]),
                        inference_ms=1000 * self._inference_s)


def in_region(points: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Which image points (N x 2, (u, v)) fall on a pixel of the region mask (none off the image)."""
    u, v = np.round(points).astype(int).T
    inside = (u >= 0) & (v >= 0) & (u < region.shape[1]) & (v < region.shape[0])
    inside[inside] = region[v[inside], u[inside]]
    return inside


class TurnedMaps:
    """Dense score maps, one per angle bin, over crops of the image: crop b samples it at
    `matrices[b]` (output pixel -> image pixel, as `patch_matrices` maps a patch turned to bin b),
    so its stride-aligned windows are exactly the patches at the centres of its lattice. A shared
    head has a crop per bin (turned to it), the 18 heads one crop (unturned) for every bin.
    `scores` reads any point's 18 scores off the maps (bilinear between lattice points)."""

    def __init__(self, crops: np.ndarray, stride: int, half: float, probabilities: np.ndarray):
        self.crops = crops
        """The crops' matrices: one per bin, or one for all."""
        self.matrices = np.broadcast_to(crops, (ANGLE_BINS, 2, 3))
        self.stride, self.half, self.probabilities = stride, half, probabilities
        self.inverse = np.linalg.inv(self.matrices[:, :, :2])  # image -> crop pixels, per bin

    def _lattice(self) -> np.ndarray:
        """Lattice (column, row) of every output of one map, at its window's centre in crop pixels."""
        rows, cols = np.indices(self.probabilities.shape[1:])
        return np.c_[cols.ravel(), rows.ravel()] * self.stride + self.half

    def centres(self) -> np.ndarray:
        """Image (u, v) of every crop's every lattice point (crops x H' x W' of them)."""
        crop = self._lattice()
        return np.concatenate([crop @ m[:, :2].T + m[:, 2] for m in self.crops])

    def scores(self, points: np.ndarray) -> np.ndarray:
        """N x 18 success probabilities at image points (N x 2): each bin's map at the point's
        place in its lattice, bilinear, held at the edge outside it."""
        bins, height, width = self.probabilities.shape
        inverse = self.inverse
        du = points[:, 0] - self.matrices[:, 0, 2, None]  # bins x N
        dv = points[:, 1] - self.matrices[:, 1, 2, None]
        col = (inverse[:, 0, 0, None] * du + inverse[:, 0, 1, None] * dv - self.half) / self.stride
        row = (inverse[:, 1, 0, None] * du + inverse[:, 1, 1, None] * dv - self.half) / self.stride
        col, row = np.clip(col, 0, width - 1), np.clip(row, 0, height - 1)
        c0 = np.minimum(col.astype(int), max(0, width - 2))
        r0 = np.minimum(row.astype(int), max(0, height - 2))
        c1, r1 = np.minimum(c0 + 1, width - 1), np.minimum(r0 + 1, height - 1)
        fc, fr = col - c0, row - r0
        flat, base = self.probabilities.reshape(bins, -1), np.arange(bins)[:, None]

        def at(r: np.ndarray, c: np.ndarray) -> np.ndarray:
            return flat[base, r * width + c]

        value = (1 - fr) * ((1 - fc) * at(r0, c0) + fc * at(r0, c1)) + fr * ((1 - fc) * at(r1, c0) + fc * at(r1, c1))
        return value.T.astype(np.float32)
