"""A test set on disk: `testset.json` (which trials of its campaign, how drawn) and `oracle.npz`
(all 18 angles replayed at a subset of its points). `pipeline.testset` builds them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from selfsup_grasp.core.config import ConfigError

TESTSET_FILE = "testset.json"
ORACLE_FILE = "oracle.npz"


def load_testset(folder: str | Path) -> tuple[dict, dict[int, np.ndarray]]:
    """The test-set index and its oracle outcomes (trial id -> 18 success flags)."""
    folder = Path(folder)
    if not (folder / TESTSET_FILE).is_file():
        raise ConfigError(f"{folder}: no test set here ({TESTSET_FILE} missing); build one with "
                          f"'selfsup-grasp testset'")
    index = json.loads((folder / TESTSET_FILE).read_text())
    oracle = {}
    if (folder / ORACLE_FILE).is_file():
        data = np.load(folder / ORACLE_FILE)
        oracle = {int(i): row for i, row in zip(data["trial_id"], data["success"])}
    return index, oracle
