"""What every store shares, once: one SQLite file (WAL when writing) with a `meta` table of its
kind, schema version, identity (what made its content) and wall seconds; made whole or not at
all; opened with a clear error naming the file; and the folder rule of a resumable job (an
existing store of the same identity is resumed, any other is refused, naming what differs)."""

from __future__ import annotations

import io
import json
import os
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np

from selfsup_grasp.core.config import first_difference
from selfsup_grasp.core.files import Digest, atomic_path, write_json_atomic

S = TypeVar("S", bound="SqliteStore")


class StoreError(RuntimeError):
    """A store that cannot be used as asked (missing, foreign, of another schema or config)."""


class SqliteStore:
    """A store of one kind. Subclasses set the class attributes and add their own tables' rows."""

    SCHEMA: ClassVar[str]
    """Its tables (a `meta (key, value)` table among them)."""
    SCHEMA_VERSION: ClassVar[int]
    FILE_NAME: ClassVar[str]
    WHAT: ClassVar[str]
    """How errors name it, e.g. 'trial store'."""
    HOLDS: ClassVar[str]
    """How errors name what a folder of it holds, e.g. 'campaign', 'label'."""
    KIND: ClassVar[str | None] = None
    """Its `meta.kind` row (None: a store of before kinds, told apart by its schema alone)."""

    def __init__(self, path: Path, connection: sqlite3.Connection):
        self.path = path
        self.db = connection

    @contextmanager
    def writing(self) -> Iterator[sqlite3.Connection]:
        """One transaction, committed whole or rolled back; a disk that is full or read-only is
        a StoreError naming the file, the store as it was before the transaction."""
        try:
            with self.db:
                yield self.db
        except sqlite3.OperationalError as exc:
            raise StoreError(f"{self.path}: could not write ({exc}); everything stored before is intact, and the "
                             f"same command resumes from it once the disk has room") from None

    @classmethod
    def create(cls: type[S], path: str | Path, identity: dict[str, Any]) -> S:
        """A new, empty store recording `identity` (what makes its content), made whole or not at all."""
        path = Path(path)
        if path.exists():
            raise StoreError(f"{path}: already exists")
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = [("schema_version", str(cls.SCHEMA_VERSION)), *((("kind", cls.KIND),) if cls.KIND else ()),
                ("identity", json.dumps(identity, sort_keys=True)), ("wall_seconds", "0")]
        with atomic_path(path) as tmp:
            db = sqlite3.connect(tmp)
            with db:
                db.executescript(cls.SCHEMA)
                db.executemany("INSERT INTO meta VALUES (?, ?)", meta)
            db.close()
            try:  # in place only if none is there yet: a store another process made and writes is never replaced
                os.link(tmp, path)
            except FileExistsError:
                raise StoreError(f"{path}: already exists") from None
        return cls.open(path)

    @classmethod
    def open(cls: type[S], path: str | Path, readonly: bool = False) -> S:
        """An existing store (a file, or the folder that holds it), checked to be of this kind
        and of a schema this code reads."""
        path = Path(path)
        if path.is_dir():
            path = path / cls.FILE_NAME
        if not path.is_file():
            raise StoreError(f"{path}: no {cls.WHAT} here")
        try:
            db = sqlite3.connect(f"file:{path}?mode={'ro' if readonly else 'rw'}", uri=True, timeout=30)
            if not readonly:
                db.execute("PRAGMA journal_mode=WAL")
                db.execute("PRAGMA synchronous=NORMAL")
            meta = dict(db.execute("SELECT key, value FROM meta").fetchall())
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{path}: not a readable {cls.WHAT} ({exc})") from None
        try:
            cls.check_meta(path, db, meta, readonly)
        except StoreError:
            db.close()
            raise
        return cls(path, db)

    @classmethod
    def check_meta(cls, path: Path, db: sqlite3.Connection, meta: dict[str, str], readonly: bool) -> None:
        """Refuse a store of another kind or schema (a subclass may migrate older schemas here)."""
        if meta.get("kind") != cls.KIND:
            raise StoreError(f"{path}: not a {cls.WHAT} (its kind: {meta.get('kind') or 'trial store'})")
        if meta.get("schema_version") != str(cls.SCHEMA_VERSION):
            raise StoreError(f"{path}: {cls.WHAT} schema {meta.get('schema_version')}, this selfsup-grasp reads "
                             f"{cls.SCHEMA_VERSION}; make it anew")

    @classmethod
    def resume_or_create(cls: type[S], out: Path, identity: dict[str, Any], config: dict[str, Any]) -> S:
        """The store of a resumable job in folder `out`: the one there if it was made by this
        identity, else a new one in an empty or new folder (its `config.json` beside it)."""
        path = out / cls.FILE_NAME
        if path.exists():
            store = cls.open(path)
            theirs = store.identity
            if theirs != identity:
                store.close()
                raise StoreError(f"{out} holds the {cls.HOLDS} store {theirs.get('name')!r}, made with a different "
                                 f"config ({first_difference(identity, theirs)}); use another --out folder")
            return store
        if out.exists() and any(not _being_made(p, config) for p in out.iterdir()):
            raise StoreError(f"{out} exists and holds no {cls.HOLDS} store ({cls.FILE_NAME}); use an empty or new "
                             f"folder")
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / "config.json", config, indent=2)
        try:
            return cls.create(path, identity)
        except StoreError:
            if path.exists():  # another process of the same job made it meanwhile: resume that one
                return cls.resume_or_create(out, identity, config)
            raise

    def close(self) -> None:
        self.db.close()

    def __enter__(self: S) -> S:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def meta(self, key: str) -> str | None:
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return row[0] if row else None

    @property
    def identity(self) -> dict[str, Any]:
        return json.loads(self.meta("identity"))

    @property
    def wall_seconds(self) -> float:
        return float(self.meta("wall_seconds"))

    def add_wall_seconds(self, seconds: float, workers: int | None = None) -> None:
        """Add a run's wall time, and the worker count it ran with to those recorded."""
        with self.writing():
            self.db.execute("UPDATE meta SET value = CAST(CAST(value AS REAL) + ? AS TEXT) "
                            "WHERE key = 'wall_seconds'", (seconds,))
            if workers is not None:
                counts = sorted(set(self.workers) | {int(workers)})
                self.db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES ('workers', ?)",
                                (",".join(map(str, counts)),))

    @property
    def workers(self) -> list[int]:
        """The worker counts of the runs that recorded one (stores made before: none)."""
        text = self.meta("workers")
        return [int(w) for w in text.split(",")] if text else []

    @property
    def workers_note(self) -> str:
        """'2 workers', '1 and 2 workers', or '' where no run recorded its count."""
        counts = self.workers
        if not counts:
            return ""
        return f"{' and '.join(map(str, counts))} worker{'s' if counts != [1] else ''}"


def pack_arrays(arrays: dict[str, np.ndarray]) -> bytes:
    """Named arrays as one compressed blob (a row's payload in a store)."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def unpack_arrays(blob: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(blob)) as archive:
        return {k: archive[k] for k in archive.files}


def _being_made(entry: Path, config: dict[str, Any]) -> bool:
    """What a job of this config leaves in its folder while it makes the store: its
    `config.json`, and the temporary files of a write under way (`files.atomic_path`)."""
    if entry.name.startswith(".") and ".tmp" in entry.name:
        return True
    if entry.name != "config.json":
        return False
    try:
        return json.loads(entry.read_text()) == json.loads(json.dumps(config))
    except (OSError, ValueError):
        return False


def scenes_fingerprint(db: sqlite3.Connection, text_column: str) -> str:
    """The content hash of a store of per-scene arrays (a label set, candidate labels): each
    scene's index, its `text_column` and its arrays by name, in scene order (timings excluded):
    equal stores label alike."""
    digest = Digest()
    for index, text, blob in db.execute(f"SELECT scene_index, {text_column}, arrays FROM scenes "
                                        "ORDER BY scene_index"):
        digest.update(str(index), text)
        for key, value in sorted(unpack_arrays(blob).items()):
            digest.update(key, value)
    return digest.hex()

