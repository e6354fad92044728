"""The GPD-style learners' data: physical candidate labels, one row per scene of a
`CandidateStore` (written by `pipeline.gpd_labels`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.data.sqlite_store import StoreError
from selfsup_grasp.learners.gpd.candidate_store import CandidateStore


def load_candidate_labels(folder: str | Path) -> dict[str, np.ndarray]:
    """Every stored candidate: images (N x 12 x 20 x 20), points (N x 256 x 3), labels, kinds, scene."""
    try:
        with CandidateStore.open(folder, readonly=True) as store:
            if not store.scene_indices():
                raise ConfigError(f"{folder}: the candidate-label store holds no scene yet")
            return store.load()
    except StoreError as exc:
        hint = " (scene_*.npz files: made by an older selfsup-grasp; label anew)" if any(
            Path(folder).glob("scene_*.npz")) else ""
        raise ConfigError(f"{exc}{hint}") from None
