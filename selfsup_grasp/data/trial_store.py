"""The trial store: one SQLite database (WAL mode) per campaign.

A scene's row (its pre-grasp images, camera, objects) and all its trials are committed in
one transaction, so a killed campaign never leaves half a scene, and a rerun inserts only
what is missing. Readers (training) may open the store while a campaign writes to it.

Images are stored whole, losslessly: RGB and the MOG foreground mask as PNG, metric depth
as a 16-bit PNG in units of 0.1 mm. Whole frames (about 190 KB a scene at 320 x 240) let a
learner re-crop patches at any size and context, run dense over the image, and recompute
masks, which stored patches would fix once and for all.
"""

from __future__ import annotations

import csv
import json
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from selfsup_grasp.core.files import Digest, atomic_path
from selfsup_grasp.data.records import TRIAL_COLUMNS, Trial, sql_literal, trial_column_sql, trial_defaults
from selfsup_grasp.data.sqlite_store import SqliteStore, StoreError

SCHEMA_VERSION = 3
"""2: the trials table gained processing_ms and inference_ms (the policy's decision time);
3: SE(3) trials (grasp_kind, rotvec_*), the failure kind, and a judge's analytic verdict and score.
Older stores are migrated when opened for writing and read as they are otherwise."""
DEPTH_UNIT = 1e-4
"""Metres per unit of the stored 16-bit depth."""
DB_NAME = "trials.sqlite"

SCHEMA = f"""
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE scenes (
    scene_index INTEGER PRIMARY KEY,
    stage INTEGER NOT NULL,
    objects TEXT NOT NULL,          -- JSON: the scene's object specs (name, split, size, ...)
    rgb BLOB NOT NULL,              -- PNG, H x W x 3
    depth BLOB NOT NULL,            -- 16-bit PNG, units of DEPTH_UNIT metres
    roi_mask BLOB NOT NULL,         -- PNG, 255 = MOG foreground
    regions INTEGER NOT NULL,       -- foreground regions found
    intrinsics TEXT NOT NULL,       -- JSON 3 x 3
    extrinsics TEXT NOT NULL,       -- JSON 4 x 4, camera (OpenCV frame) in world
    seconds REAL NOT NULL           -- settle + render + ROI
);
CREATE TABLE trials (
    {", ".join(trial_column_sql())},
    UNIQUE (scene_index, trial_index)
);
CREATE INDEX trials_by_scene ON trials(scene_index);
"""

FINGERPRINT_COLUMNS = ("trial_id", "scene_index", "trial_index", "roi_index", "u", "v", "x", "y", "z", "theta",
                       "angle_bin", "success", "valid", "lifted_truth", "truth_object", "truth_object_name", "gap",
                       "pad_force_left", "pad_force_right", "descent_blocked", "reason")
"""What makes two campaigns' trials the same (timings excluded)."""
POSE_FINGERPRINT_COLUMNS = ("grasp_kind", "rotvec_x", "rotvec_y", "rotvec_z", "analytic_verdict", "analytic_score")
"""What a pose or judged trial adds to its row of the fingerprint (a planar, unjudged trial's
row is what it was before schema 3, so older fingerprints stand)."""


@dataclass
class StoredScene:
    """A scene as read back: images (RGB uint8, depth float32 m, ROI mask bool), camera, objects."""

    objects: list[dict[str, Any]]
    rgb: np.ndarray
    depth: np.ndarray
    roi_mask: np.ndarray
    regions: int
    intrinsics: np.ndarray
    extrinsics: np.ndarray


@dataclass
class SceneRecord(StoredScene):
    """One scene as collected: what is stored of it, and its trials."""

    scene_index: int
    stage: int
    seconds: float
    trials: list[Trial]


def _png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise StoreError("could not encode an image as PNG")
    return data.tobytes()


def _unpng(blob: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_UNCHANGED)


class TrialStore(SqliteStore):
    """A campaign's SQLite store. Use `create` for a new one, `open` for an existing one."""

    SCHEMA, SCHEMA_VERSION, FILE_NAME = SCHEMA, SCHEMA_VERSION, DB_NAME
    WHAT, HOLDS = "trial store", "campaign"

    @classmethod
    def check_meta(cls, path: Path, db: sqlite3.Connection, meta: dict[str, str], readonly: bool) -> None:
        """Any schema from 1 to ours; an older one is migrated when opened for writing."""
        if meta.get("kind") is not None:
            raise StoreError(f"{path}: not a trial store (an {meta['kind']} store? use it with its own commands)")
        version = meta.get("schema_version")
        if version not in {str(v) for v in range(1, SCHEMA_VERSION + 1)}:
            raise StoreError(f"{path}: schema version {version}, this selfsup-grasp reads versions 1 to "
                             f"{SCHEMA_VERSION}; collect it anew or use a matching release")
        if version != str(SCHEMA_VERSION) and not readonly:
            _migrate(db)

    def integrity(self) -> str:
        return self.db.execute("PRAGMA integrity_check").fetchone()[0]

    # --- writing ----------------------------------------------------------------------------
    def trials_done(self) -> dict[int, int]:
        """scene_index -> number of trials stored."""
        return dict(self.db.execute("SELECT scene_index, COUNT(*) FROM trials GROUP BY scene_index"))

    def add_scene(self, scene: SceneRecord) -> int:
        """Insert a scene and those of its trials not stored yet, atomically; returns how many."""
        with self.writing():
            self.db.execute(
                "INSERT OR IGNORE INTO scenes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (scene.scene_index, scene.stage, json.dumps(scene.objects), _png(scene.rgb[..., ::-1]),
                 _png(np.clip(np.rint(scene.depth / DEPTH_UNIT), 0, 65535).astype(np.uint16)),
                 _png(scene.roi_mask.astype(np.uint8) * 255), scene.regions,
                 json.dumps(np.asarray(scene.intrinsics).tolist()),
                 json.dumps(np.asarray(scene.extrinsics).tolist()), scene.seconds),
            )
            placeholders = ", ".join("?" * len(TRIAL_COLUMNS))
            before = self.db.total_changes
            self.db.executemany(
                f"INSERT OR IGNORE INTO trials ({', '.join(TRIAL_COLUMNS)}) VALUES ({placeholders})",
                [t.row() for t in scene.trials],
            )
            return self.db.total_changes - before

    # --- reading ----------------------------------------------------------------------------
    def count(self, where: str = "1") -> int:
        return self.db.execute(f"SELECT COUNT(*) FROM trials WHERE {where}").fetchone()[0]

    def trials(self, where: str = "1", params: tuple = ()) -> dict[str, np.ndarray]:
        """Trial columns as NumPy arrays, in trial_id order (optionally filtered by SQL)."""
        rows = self.db.execute(f"SELECT {self._select_list()} FROM trials WHERE {where} "
                               f"ORDER BY trial_id", params).fetchall()
        columns = list(zip(*rows)) if rows else [()] * len(TRIAL_COLUMNS)
        return {name: np.array(values, dtype=dtype) for (name, dtype), values in zip(TRIAL_COLUMNS.items(), columns)}

    def _select_list(self, columns: Sequence[str] = tuple(TRIAL_COLUMNS)) -> str:
        """Trial columns (all by default); those an older store lacks read as their defaults."""
        present = {r[1] for r in self.db.execute("PRAGMA table_info(trials)")}
        defaults = trial_defaults()
        return ", ".join(c if c in present else f"{sql_literal(defaults[c])} AS {c}" for c in columns)

    def fingerprint(self) -> str:
        """SHA-256 of every trial's ids, grasp, label, truth and readings, in trial order: two
        campaigns with the same fingerprint collected the same trials."""
        digest = Digest()
        select = self._select_list(FINGERPRINT_COLUMNS + POSE_FINGERPRINT_COLUMNS)
        base = len(FINGERPRINT_COLUMNS)
        for row in self.db.execute(f"SELECT {select} FROM trials ORDER BY trial_id"):
            kind, verdict = row[base], row[base + 4]
            digest.update(repr(row if kind == "pose" or verdict else row[:base]))
        return digest.hex()

    def scene_indices(self) -> list[int]:
        return [r[0] for r in self.db.execute("SELECT scene_index FROM scenes ORDER BY scene_index")]

    def scene(self, scene_index: int) -> StoredScene:
        """A scene's images, camera and objects."""
        row = self.db.execute("SELECT objects, rgb, depth, roi_mask, regions, intrinsics, extrinsics "
                              "FROM scenes WHERE scene_index = ?", (scene_index,)).fetchone()
        if row is None:
            raise StoreError(f"{self.path}: no scene {scene_index}")
        objects, rgb, depth, mask, regions, K, T = row
        return StoredScene(objects=json.loads(objects), rgb=_unpng(rgb)[..., ::-1].copy(),
                           depth=_unpng(depth).astype(np.float32) * DEPTH_UNIT, roi_mask=_unpng(mask) > 0,
                           regions=regions, intrinsics=np.array(json.loads(K)), extrinsics=np.array(json.loads(T)))

    def export_csv(self, path: str | Path, where: str = "1") -> Path:
        """Every trial column (no images) as CSV, for inspection."""
        path = Path(path)
        rows = self.db.execute(f"SELECT {self._select_list()} FROM trials WHERE {where} ORDER BY trial_id")
        with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(TRIAL_COLUMNS)
            writer.writerows(rows)
        return path

    def export_npz(self, path: str | Path, where: str = "1") -> Path:
        """Trial columns as a compressed NumPy archive."""
        path = Path(path)
        with atomic_path(path) as tmp:
            np.savez_compressed(tmp, **self.trials(where))
        return path


def _migrate(db: sqlite3.Connection) -> None:
    """Any older version -> this one in one transaction: add the columns it lacks."""
    present = {r[1] for r in db.execute("PRAGMA table_info(trials)")}
    with db:
        for column, sql in zip(TRIAL_COLUMNS, trial_column_sql()):
            if column not in present:
                db.execute(f"ALTER TABLE trials ADD COLUMN {sql}")
        db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),))
