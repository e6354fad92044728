"""Pictures of a model's predictions: 18-angle fans over test patches, dense graspability maps."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from selfsup_grasp.core.angles import ANGLE_BINS, bin_centre
from selfsup_grasp.learners.pinto_gupta.dataset import GraspSamples
from selfsup_grasp.perception.patches import extract_patch
from selfsup_grasp.viz import GREEN, RED, grid, save_rgb


def fan_tile(patch: np.ndarray, scores: np.ndarray, executed_bin: int, success: bool) -> np.ndarray:
    """A patch with a bar per angle bin, as long as its predicted success probability; the
    executed angle drawn thick, green if it succeeded, red if not."""
    tile = patch.copy()
    c = (tile.shape[1] - 1) / 2
    length = 0.45 * tile.shape[0]
    for b in range(ANGLE_BINS):
        theta = float(bin_centre(b))
        d = np.array([math.cos(theta), -math.sin(theta)]) * length * float(scores[b])
        colour = tuple(int(255 * v) for v in (1 - scores[b], scores[b], 0.2))
        width = 3 if b == executed_bin else 1
        a, z = np.round([c - d[0], c - d[1]]).astype(int), np.round([c + d[0], c + d[1]]).astype(int)
        cv2.line(tile, tuple(map(int, a)), tuple(map(int, z)), (GREEN if success else RED) if b == executed_bin
                 else colour, width, cv2.LINE_AA)
    cv2.rectangle(tile, (0, 0), (tile.shape[1] - 1, tile.shape[0] - 1), GREEN if success else RED, 2)
    return tile


def score_fans(samples: GraspSamples, scores: np.ndarray, path: str | Path, count: int = 40, px: int = 96) -> Path:
    """A grid of test patches (half successes, half failures) with their 18-angle fans."""
    wins, losses = np.flatnonzero(samples.label > 0.5), np.flatnonzero(samples.label <= 0.5)
    picks = sorted([*wins[: count // 2], *losses[: count // 2]])
    tiles = [fan_tile(extract_patch(samples.images[samples.image[i]][..., :3], samples.u[i], samples.v[i],
                                    samples.patch_px, px), scores[i], int(samples.angle_bin[i]),
                      bool(samples.label[i] > 0.5)) for i in picks]
    return save_rgb(path, grid(tiles, columns=8))


def oracle_fans(samples: GraspSamples, scores: np.ndarray, oracle: dict[int, np.ndarray], path: str | Path,
                count: int = 24, most_lifting: int = 4, px: int = 96) -> Path | None:
    """The oracle points where the angle matters most (at most `most_lifting` of the 18 angles
    lift: long, thin objects), each with the net's 18-angle fan and a white dot at the rim for
    every angle the oracle lifted with; the net's best angle drawn as a white line. The points
    depend on the oracle alone, so two models' pictures show the same patches."""
    ids = np.array([int(k.rsplit(":", 1)[1]) for k in samples.trial_key])
    picks = [k for k, i in enumerate(ids) if int(i) in oracle and 0 < oracle[int(i)].sum() <= most_lifting][:count]
    if not picks:
        return None
    tiles = []
    for i in picks:
        lifts = oracle[int(ids[i])]
        tile = fan_tile(extract_patch(samples.images[samples.image[i]][..., :3], samples.u[i], samples.v[i],
                                      samples.patch_px, px), scores[i], int(samples.angle_bin[i]),
                        bool(samples.label[i] > 0.5))
        c, rim = (px - 1) / 2, 0.47 * px
        for b in np.flatnonzero(lifts):
            for sign in (1, -1):
                theta = float(bin_centre(b))
                dot = (int(round(c + sign * rim * math.cos(theta))), int(round(c - sign * rim * math.sin(theta))))
                cv2.circle(tile, dot, 3, (255, 255, 255), -1, cv2.LINE_AA)
        best = float(bin_centre(int(np.argmax(scores[i]))))
        d = np.array([math.cos(best), -math.sin(best)]) * 0.3 * px
        cv2.line(tile, (int(c - d[0]), int(c - d[1])), (int(c + d[0]), int(c + d[1])), (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    return save_rgb(path, grid(tiles, columns=8))


def dense_overlay(rgb: np.ndarray, centres: np.ndarray, scores: np.ndarray, path: str | Path) -> Path:
    """The image beside its best-angle graspability map (jet colours, red = likely success),
    with the best angle drawn where it is likely to succeed."""
    h, w = rgb.shape[:2]
    best = scores.max(axis=1)
    xs, ys = np.unique(centres[:, 0]), np.unique(centres[:, 1])
    heat = best.reshape(len(ys), len(xs))
    heat_img = cv2.resize((heat * 255).astype(np.uint8), (int(xs[-1] - xs[0]) + 1, int(ys[-1] - ys[0]) + 1),
                          interpolation=cv2.INTER_NEAREST)
    canvas = np.zeros((h, w), np.uint8)
    x0, y0 = int(xs[0]), int(ys[0])
    canvas[y0:y0 + heat_img.shape[0], x0:x0 + heat_img.shape[1]] = heat_img[: h - y0, : w - x0]
    colour = cv2.applyColorMap(canvas, cv2.COLORMAP_JET)[..., ::-1]
    blend = (0.55 * rgb + 0.45 * colour).astype(np.uint8)
    for (u, v), row in zip(centres[::2], scores[::2]):
        if row.max() < 0.5:
            continue
        b = int(row.argmax())
        d = np.array([math.cos(bin_centre(b)), -math.sin(bin_centre(b))]) * 4
        cv2.line(blend, (int(u - d[0]), int(v - d[1])), (int(u + d[0]), int(v + d[1])), (255, 255, 255), 1)
    return save_rgb(path, np.concatenate([rgb, blend], axis=1), scale=2)
