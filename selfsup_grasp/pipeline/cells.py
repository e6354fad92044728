"""The one cache rule of every cell (a table's campaigns, trainings and evaluations, a comparison's
episodes): a cell is a JSON file holding the key of the inputs that made it, written whole. The
key holds the content of the files and folders a cell reads (`core.files.content_hash`), so a
model refit in the same folder is a new input and its cells run again."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from selfsup_grasp.core.files import content_hash, write_json_atomic

CELL_FILE = "cell.json"


def stored(cell: Path, key: dict[str, Any]) -> dict[str, Any] | None:
    """The record of a done cell made with this key, or None (missing, or made from other inputs)."""
    if not cell.is_file():
        return None
    record = json.loads(cell.read_text())
    return record if record.get("key") == key else None


def store(cell: Path, key: dict[str, Any], **record: Any) -> dict[str, Any]:
    """Write a cell whole (atomically) with its key and when it was made."""
    record = {"key": key, **record, "made": time.strftime("%Y-%m-%d %H:%M:%S")}
    cell.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(cell, record)
    return record


def scene_key(scene: str) -> dict[str, str]:
    """A scene as a cell's key holds it: its name and its file's content, so an edited scene
    file makes every cell made on it stale (not only the reproduction's step around them)."""
    from selfsup_grasp.core.resources import resolve

    return {"scene": scene, "scene_file": content_hash(resolve("envs", scene))}


def cached(folder: Path, key: dict[str, Any], compute: Callable[[], Any]) -> Any:
    """A folder's cell (`folder/cell.json`): its stored value if made with this key, otherwise
    `compute()`'s, stored with the key."""
    done = stored(folder / CELL_FILE, key)
    if done is not None:
        return done["value"]
    return store(folder / CELL_FILE, key, value=compute())["value"]
