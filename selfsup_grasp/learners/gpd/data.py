"""The GPD-style learners' data: physical candidate labels, one file per scene (`scene_<k>.npz`,
written whole by `pipeline.gpd_labels`), with the labeller's identity (`labels.json`) beside."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selfsup_grasp.core.config import ConfigError

IDENTITY_FILE = "labels.json"
WALL_FILE = "wall_seconds.txt"
"""Wall-clock seconds the labels took, summed over resumed runs."""


def load_candidate_labels(folder: str | Path) -> dict[str, np.ndarray]:
    """Every stored candidate: images (N x 12 x 20 x 20), points (N x 256 x 3), labels, kinds, scene."""
    files = sorted(Path(folder).glob("scene_*.npz"), key=lambda p: int(p.stem.split("_")[1]))
    if not files:
        raise ConfigError(f"{folder}: no candidate labels here")
    parts = [dict(np.load(p)) for p in files]
    scenes = np.concatenate([np.full(len(p["labels"]), int(f.stem.split("_")[1])) for p, f in zip(parts, files)])
    return {k: np.concatenate([p[k] for p in parts]) for k in ("images", "points", "labels", "kinds")} | {
        "scene": scenes}
