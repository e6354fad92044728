"""The GPD-style learners' candidate labels: one SQLite database (WAL) per label set, one row
per scene, on the store base every store shares (`SqliteStore`): a scene is committed whole in
one transaction, a killed run resumes scene by scene, the labeller's config is the identity and
a store is never extended with another config."""

from __future__ import annotations

import json

import numpy as np

from selfsup_grasp.data.sqlite_store import SqliteStore, pack_arrays, scenes_fingerprint, unpack_arrays

SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE scenes (
    scene_index INTEGER PRIMARY KEY,
    candidates INTEGER NOT NULL,
    lifted INTEGER NOT NULL,
    kinds TEXT NOT NULL,      -- JSON: what physics did at each candidate
    arrays BLOB NOT NULL      -- npz: images (N x 12 x 20 x 20), points (N x 256 x 3), labels (N)
);
"""

ARRAYS = ("images", "points", "labels")


class CandidateStore(SqliteStore):
    """A candidate-label set. `resume_or_create` it for a labelling run, `open` it to read."""

    SCHEMA, SCHEMA_VERSION, FILE_NAME = SCHEMA, 1, "candidates.sqlite"
    WHAT, HOLDS, KIND = "candidate-label store", "candidate-label", "gpd candidate labels"

    def add_scene(self, scene_index: int, arrays: dict[str, np.ndarray]) -> bool:
        """Store a scene's candidates (images, points, labels, kinds) unless stored already (atomic)."""
        with self.writing():
            cursor = self.db.execute("INSERT OR IGNORE INTO scenes VALUES (?, ?, ?, ?, ?)", (
                scene_index, len(arrays["labels"]), int(np.sum(arrays["labels"])),
                json.dumps([str(k) for k in arrays["kinds"]]), pack_arrays({k: arrays[k] for k in ARRAYS})))
        return cursor.rowcount == 1

    def scene_indices(self) -> list[int]:
        return [r[0] for r in self.db.execute("SELECT scene_index FROM scenes ORDER BY scene_index")]

    def candidates(self) -> int:
        return int(self.db.execute("SELECT COALESCE(SUM(candidates), 0) FROM scenes").fetchone()[0])

    def load(self) -> dict[str, np.ndarray]:
        """Every candidate in scene order: images, points, labels, kinds and its scene."""
        parts, kinds, scenes = [], [], []
        for index, kind_json, blob in self.db.execute("SELECT scene_index, kinds, arrays FROM scenes "
                                                      "ORDER BY scene_index"):
            arrays = unpack_arrays(blob)
            parts.append(arrays)
            kinds += json.loads(kind_json)
            scenes += [index] * len(arrays["labels"])
        out = {k: np.concatenate([p[k] for p in parts]) for k in ARRAYS}
        return out | {"kinds": np.array(kinds, dtype="U40"), "scene": np.array(scenes, int)}

    def fingerprint(self) -> str:
        """A hash of every scene's candidates (equal stores label alike)."""
        return scenes_fingerprint(self.db, "kinds")
