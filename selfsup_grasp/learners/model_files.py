"""Peeking into a saved model file (a torch pickle of a dict) without building its net."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def model_field(path: Path, key: str) -> Any:
    """The value of `key` in a model file's top-level dict (None if absent or not a model file)."""
    import torch

    try:
        blob = torch.load(path, map_location="cpu", weights_only=False)
    except Exception:  # noqa: BLE001 - not a torch file: not this learner's
        return None
    return blob.get(key) if isinstance(blob, dict) else None
