"""The tiny learner's store: one row per scene, its angles and whether each lifted."""

from __future__ import annotations

import json

from selfsup_grasp.data.sqlite_store import SqliteStore

SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE scenes (scene_index INTEGER PRIMARY KEY, tries TEXT NOT NULL);
"""


class AngleStore(SqliteStore):
    SCHEMA, SCHEMA_VERSION, FILE_NAME = SCHEMA, 1, "tiny.sqlite"
    WHAT, HOLDS, KIND = "tiny learner's store", "tiny", "tiny tries"

    def add_scene(self, scene_index: int, tries: list[tuple[float, bool]]) -> int:
        with self.writing():
            cursor = self.db.execute("INSERT OR IGNORE INTO scenes VALUES (?, ?)", (scene_index, json.dumps(tries)))
        return len(tries) if cursor.rowcount == 1 else 0

    def scene_indices(self) -> list[int]:
        return [r[0] for r in self.db.execute("SELECT scene_index FROM scenes ORDER BY scene_index")]

    def tries(self) -> list[tuple[float, bool]]:
        return [tuple(t) for (row,) in self.db.execute("SELECT tries FROM scenes ORDER BY scene_index")
                for t in json.loads(row)]

    def attempts(self) -> int:
        return len(self.tries())
