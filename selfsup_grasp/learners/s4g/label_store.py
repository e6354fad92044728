"""The S4G label store: one SQLite database (WAL) per label set, one row per scene.

The guarantees are the trial store's: a scene's row is committed in one transaction, so a
killed run never leaves half a scene and a rerun labels only what is missing; the config that
made the labels is recorded, and a store is never extended with another config. Arrays travel
as compressed NumPy archives inside the row.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from selfsup_grasp.data.sqlite_store import SqliteStore, StoreError, pack_arrays, scenes_fingerprint, unpack_arrays

LABEL_SCHEMA_VERSION = 1
LABEL_DB_NAME = "labels.sqlite"

SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE scenes (
    scene_index INTEGER PRIMARY KEY,
    objects TEXT NOT NULL,      -- JSON: per object its scene index, name, split, scale, pose, grasp counts
    camera TEXT NOT NULL,       -- JSON: intrinsics 3 x 3, extrinsics 4 x 4
    arrays BLOB NOT NULL,       -- npz: the view cloud and its labels, the complete cloud, the frames
    view_points INTEGER NOT NULL,
    positives INTEGER NOT NULL, -- view points with a feasible grasp
    frames INTEGER NOT NULL,    -- candidate frames checked
    feasible INTEGER NOT NULL,  -- of which feasible
    seconds REAL NOT NULL
);
"""


@dataclass
class LabelledScene:
    """One scene of a label set, as written and read back."""

    scene_index: int
    objects: list[dict[str, Any]]
    camera: dict[str, Any]
    arrays: dict[str, np.ndarray]
    """view_points, view_owners, classes, scores, rotations (V x 3 x 3), offsets; complete
    (C x 3), complete_normals, complete_owners; frame_positions, frame_rotations, frame_scores, frame_objects,
    frame_rejects (a sample of all candidates)."""
    frames: int
    feasible: int
    seconds: float

    @property
    def positives(self) -> int:
        return int(np.sum(self.arrays["classes"] > 0))


class LabelStore(SqliteStore):
    """A label set's SQLite store. `create` a new one, `open` an existing one (or its folder)."""

    SCHEMA, SCHEMA_VERSION, FILE_NAME = SCHEMA, LABEL_SCHEMA_VERSION, LABEL_DB_NAME
    WHAT, HOLDS, KIND = "S4G label store", "label", "s4g labels"

    def add_scene(self, scene: LabelledScene) -> bool:
        """Insert a scene unless it is stored already (atomic); True if it was added."""
        with self.writing():
            cursor = self.db.execute(
                "INSERT OR IGNORE INTO scenes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (scene.scene_index, json.dumps(scene.objects), json.dumps(scene.camera), pack_arrays(scene.arrays),
                 len(scene.arrays["view_points"]), scene.positives, scene.frames, scene.feasible, scene.seconds))
        return cursor.rowcount == 1

    def scene_indices(self) -> list[int]:
        return [r[0] for r in self.db.execute("SELECT scene_index FROM scenes ORDER BY scene_index")]

    def __len__(self) -> int:
        return self.db.execute("SELECT COUNT(*) FROM scenes").fetchone()[0]

    def scene(self, scene_index: int) -> LabelledScene:
        row = self.db.execute("SELECT objects, camera, arrays, frames, feasible, seconds FROM scenes "
                              "WHERE scene_index = ?", (scene_index,)).fetchone()
        if row is None:
            raise StoreError(f"{self.path}: no scene {scene_index}")
        return LabelledScene(scene_index, json.loads(row[0]), json.loads(row[1]), unpack_arrays(row[2]), row[3], row[4],
                             row[5])

    def summary_rows(self) -> list[tuple]:
        """(scene_index, objects JSON, view_points, positives, frames, feasible, seconds) per scene."""
        return self.db.execute("SELECT scene_index, objects, view_points, positives, frames, feasible, seconds "
                               "FROM scenes ORDER BY scene_index").fetchall()

    def fingerprint(self) -> str:
        """A hash of every scene's content (timings excluded): equal stores label alike."""
        return scenes_fingerprint(self.db, "objects")
