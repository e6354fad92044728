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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

SCHEMA_VERSION = 1
DEPTH_UNIT = 1e-4
"""Metres per unit of the stored 16-bit depth."""
DB_NAME = "trials.sqlite"

SCHEMA = """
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
    trial_id INTEGER PRIMARY KEY,   -- scene_index * trials_per_scene + trial_index
    scene_index INTEGER NOT NULL REFERENCES scenes(scene_index),
    trial_index INTEGER NOT NULL,
    campaign TEXT NOT NULL,
    stage INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    object_split TEXT NOT NULL,     -- split of the scene's objects: train, test, custom, mixed
    roi_index INTEGER NOT NULL,     -- region the grasp was drawn in; -1: no region, whole workspace
    u REAL NOT NULL, v REAL NOT NULL,                -- grasp point in pixels
    x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL, -- grasp (TCP) in the world, metres
    theta REAL NOT NULL,            -- closing direction from world x, radians in [0, pi)
    angle_bin INTEGER NOT NULL,     -- 0..17, 10 degrees each
    success INTEGER NOT NULL,       -- label: gripper-sensed
    valid INTEGER NOT NULL,         -- 0: physics failed, the label means nothing
    lifted_truth INTEGER NOT NULL,  -- simulator truth: an object rose with the gripper
    truth_object INTEGER NOT NULL,  -- its index in the scene's objects, -1 none
    truth_object_name TEXT NOT NULL,
    gap REAL NOT NULL, pad_force_left REAL NOT NULL, pad_force_right REAL NOT NULL,
    descent_blocked INTEGER NOT NULL,
    reason TEXT NOT NULL,
    policy TEXT NOT NULL,
    model_version TEXT NOT NULL,
    prior_score REAL,               -- stage k: the chooser's score of the executed grasp
    seconds REAL NOT NULL,
    UNIQUE (scene_index, trial_index)
);
CREATE INDEX trials_by_scene ON trials(scene_index);
"""

TRIAL_COLUMNS: dict[str, str] = {
    "trial_id": "i8", "scene_index": "i8", "trial_index": "i8", "campaign": "U", "stage": "i8", "seed": "i8",
    "object_split": "U", "roi_index": "i8", "u": "f8", "v": "f8", "x": "f8", "y": "f8", "z": "f8",
    "theta": "f8", "angle_bin": "i8", "success": "i8", "valid": "i8", "lifted_truth": "i8",
    "truth_object": "i8", "truth_object_name": "U", "gap": "f8", "pad_force_left": "f8",
    "pad_force_right": "f8", "descent_blocked": "i8", "reason": "U", "policy": "U", "model_version": "U",
    "prior_score": "f8", "seconds": "f8",
}
"""Trial columns and their NumPy dtypes (prior_score is NaN where no model chose the grasp)."""


class StoreError(RuntimeError):
    """A trial store that cannot be used as asked (names the file and the problem)."""


@dataclass
class SceneRecord:
    """One scene as collected: images, camera, objects, and its trials."""

    scene_index: int
    stage: int
    objects: list[dict[str, Any]]
    rgb: np.ndarray
    depth: np.ndarray
    roi_mask: np.ndarray
    regions: int
    intrinsics: np.ndarray
    extrinsics: np.ndarray
    seconds: float
    trials: list[dict[str, Any]]
    """Rows for the trials table, keyed by TRIAL_COLUMNS."""


def _png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise StoreError("could not encode an image as PNG")
    return data.tobytes()


def _unpng(blob: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_UNCHANGED)


class TrialStore:
    """A campaign's SQLite store. Use `create` for a new one, `open` for an existing one."""

    def __init__(self, path: Path, connection: sqlite3.Connection):
        self.path = path
        self.db = connection

    # --- opening ----------------------------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path, identity: dict[str, Any]) -> "TrialStore":
        """A new, empty store recording the campaign `identity` (what makes its trials)."""
        path = Path(path)
        if path.exists():
            raise StoreError(f"{path}: already exists")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".creating")
        tmp.unlink(missing_ok=True)
        db = sqlite3.connect(tmp)
        with db:
            db.executescript(SCHEMA)
            db.executemany("INSERT INTO meta VALUES (?, ?)", [
                ("schema_version", str(SCHEMA_VERSION)), ("identity", json.dumps(identity, sort_keys=True)),
                ("wall_seconds", "0"),
            ])
        db.close()
        tmp.replace(path)  # a store exists whole or not at all
        return cls.open(path)

    @classmethod
    def open(cls, path: str | Path, readonly: bool = False) -> "TrialStore":
        """Open an existing store, checking that it is one and of our schema version."""
        path = Path(path)
        if not path.is_file():
            raise StoreError(f"{path}: no trial store here")
        uri = f"file:{path}?mode={'ro' if readonly else 'rw'}"
        try:
            db = sqlite3.connect(uri, uri=True, timeout=30)
            if not readonly:
                db.execute("PRAGMA journal_mode=WAL")
                db.execute("PRAGMA synchronous=NORMAL")
            rows = dict(db.execute("SELECT key, value FROM meta").fetchall())
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{path}: not a readable trial store ({exc})") from None
        version = rows.get("schema_version")
        if version != str(SCHEMA_VERSION):
            db.close()
            raise StoreError(f"{path}: schema version {version}, this selfsup-grasp reads version "
                             f"{SCHEMA_VERSION}; collect it anew or use a matching release")
        return cls(path, db)

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> "TrialStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- metadata ---------------------------------------------------------------------------
    def meta(self, key: str) -> str | None:
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return row[0] if row else None

    @property
    def identity(self) -> dict[str, Any]:
        return json.loads(self.meta("identity"))

    def add_wall_seconds(self, seconds: float) -> None:
        with self.db:
            self.db.execute("UPDATE meta SET value = CAST(CAST(value AS REAL) + ? AS TEXT) "
                            "WHERE key = 'wall_seconds'", (seconds,))

    def integrity(self) -> str:
        return self.db.execute("PRAGMA integrity_check").fetchone()[0]

    # --- writing ----------------------------------------------------------------------------
    def trials_done(self) -> dict[int, int]:
        """scene_index -> number of trials stored."""
        return dict(self.db.execute("SELECT scene_index, COUNT(*) FROM trials GROUP BY scene_index"))

    def add_scene(self, scene: SceneRecord) -> int:
        """Insert a scene and those of its trials not stored yet, atomically; returns how many."""
        with self.db:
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
                [tuple(t[c] for c in TRIAL_COLUMNS) for t in scene.trials],
            )
            return self.db.total_changes - before

    # --- reading ----------------------------------------------------------------------------
    def count(self, where: str = "1") -> int:
        return self.db.execute(f"SELECT COUNT(*) FROM trials WHERE {where}").fetchone()[0]

    def trials(self, where: str = "1", params: tuple = ()) -> dict[str, np.ndarray]:
        """Trial columns as NumPy arrays, in trial_id order (optionally filtered by SQL)."""
        rows = self.db.execute(f"SELECT {', '.join(TRIAL_COLUMNS)} FROM trials WHERE {where} "
                               f"ORDER BY trial_id", params).fetchall()
        columns = list(zip(*rows)) if rows else [()] * len(TRIAL_COLUMNS)
        return {name: np.array(values, dtype=dtype) for (name, dtype), values in zip(TRIAL_COLUMNS.items(), columns)}

    def scene_indices(self) -> list[int]:
        return [r[0] for r in self.db.execute("SELECT scene_index FROM scenes ORDER BY scene_index")]

    def scene(self, scene_index: int) -> dict[str, Any]:
        """A scene's images (RGB uint8, depth float32 m, ROI mask bool), camera and objects."""
        row = self.db.execute("SELECT objects, rgb, depth, roi_mask, regions, intrinsics, extrinsics "
                              "FROM scenes WHERE scene_index = ?", (scene_index,)).fetchone()
        if row is None:
            raise StoreError(f"{self.path}: no scene {scene_index}")
        objects, rgb, depth, mask, regions, K, T = row
        return {
            "objects": json.loads(objects), "rgb": _unpng(rgb)[..., ::-1].copy(),
            "depth": _unpng(depth).astype(np.float32) * DEPTH_UNIT, "roi_mask": _unpng(mask) > 0,
            "regions": regions, "intrinsics": np.array(json.loads(K)), "extrinsics": np.array(json.loads(T)),
        }

    def export_csv(self, path: str | Path, where: str = "1") -> Path:
        """Every trial column (no images) as CSV, for inspection."""
        path = Path(path)
        rows = self.db.execute(f"SELECT {', '.join(TRIAL_COLUMNS)} FROM trials WHERE {where} ORDER BY trial_id")
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(TRIAL_COLUMNS)
            writer.writerows(rows)
        tmp.replace(path)
        return path

    def export_npz(self, path: str | Path, where: str = "1") -> Path:
        """Trial columns as a compressed NumPy archive."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, **self.trials(where))
        tmp.replace(path)
        return path
