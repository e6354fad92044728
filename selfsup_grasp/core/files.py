"""Files written whole or not at all: a killed run, a parallel worker or a resumed campaign never
reads half of one."""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside `path` (same suffix, so writers that infer the format from it
    still work); it takes `path`'s place when the block ends without error, and is removed if not."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        yield tmp
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(path: str | Path, value: Any, indent: int | None = None) -> Path:
    return write_text_atomic(path, json.dumps(value, indent=indent))


TRANSIENT = ("-shm", "-wal")
"""SQLite's shared-memory index and write-ahead log beside a store: rewritten by every reader, so
not part of what a folder holds (a store closed by its writer has its log checkpointed)."""


class Digest:
    """The one content hash (SHA-256) of files, folders, stores, models and keys: `update` it with
    text, bytes or arrays in order, read `hex(length)`. Updates concatenate, so a record hashed
    field by field hashes as its fields joined."""

    def __init__(self, *parts: str | bytes | Any):
        import hashlib

        self._sha = hashlib.sha256()
        self.update(*parts)

    def update(self, *parts: str | bytes | Any) -> "Digest":
        for part in parts:
            if isinstance(part, str):
                part = part.encode()
            elif not isinstance(part, (bytes, bytearray, memoryview)):
                import numpy as np

                part = np.ascontiguousarray(part).tobytes()  # an array (or tensor as numpy) by its bytes
            self._sha.update(part)
        return self

    def hex(self, length: int | None = None) -> str:
        """The digest in hex, its first `length` digits (None: all 64)."""
        return self._sha.hexdigest()[:length]

    def bytes(self) -> bytes:
        return self._sha.digest()


def short_hash(text: str, length: int = 8) -> str:
    """A key's name in a folder: the first digits of its text's content hash."""
    return Digest(text).hex(length)


def content_hash(path: str | Path | None) -> str | None:
    """What a cache keys an input file or folder by: the SHA-256 (16 hex digits) of a file's
    bytes, or of a folder's files (their relative names and bytes, in name order; not SQLite's
    `TRANSIENT` files), so a model refit in the same place is a new input; None where nothing is
    there."""
    if path is None:
        return None
    path = Path(path)
    if path.is_file():
        return Digest(path.read_bytes()).hex(16)
    if not path.is_dir():
        return None
    digest = Digest()
    for file in sorted(p for p in path.rglob("*") if p.is_file() and not p.name.endswith(TRANSIENT)):
        digest.update(str(file.relative_to(path)) + "\0", Digest(file.read_bytes()).bytes())
    return digest.hex(16)
