"""Faults at the driver: a store whose disk fills part-way says so, naming its file, keeps every
scene committed before, and resumes to the same content once there is room."""

from __future__ import annotations

import numpy as np
import pytest

from selfsup_grasp.data.sqlite_store import StoreError
from selfsup_grasp.learners.gpd.candidate_store import CandidateStore


def scene(k: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(k)
    return {"images": rng.integers(0, 255, (8, 32, 32, 3), dtype=np.uint8), "points": rng.normal(size=(8, 3)),
            "labels": rng.integers(0, 2, 8).astype(bool), "kinds": np.array(["pose"] * 8)}


def test_a_full_disk_is_a_named_error_and_the_store_resumes_to_the_same_content(tmp_path):
    identity, config = {"name": "disk"}, {"name": "disk"}
    whole = CandidateStore.resume_or_create(tmp_path / "whole", identity, config)
    for k in range(6):
        whole.add_scene(k, scene(k))
    store = CandidateStore.resume_or_create(tmp_path / "full", identity, config)
    pages = store.db.execute("PRAGMA page_count").fetchone()[0]
    store.db.execute(f"PRAGMA max_page_count = {pages + 12}")  # room for a few scenes, as a disk filling up
    stored = 0
    with pytest.raises(StoreError, match=r"full.*candidates\.sqlite: could not write \(database or disk is full\)"):
        for k in range(6):
            store.add_scene(k, scene(k))
            stored += 1
    assert 0 < stored < 6 and store.scene_indices() == list(range(stored))
    store.close()
    resumed = CandidateStore.resume_or_create(tmp_path / "full", identity, config)
    assert resumed.db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert resumed.scene_indices() == list(range(stored))
    for k in range(stored, 6):
        resumed.add_scene(k, scene(k))
    assert resumed.fingerprint() == whole.fingerprint()
