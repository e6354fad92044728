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


def flush_subnormal_weights(net: Any) -> int:
    """Zero a loaded net's subnormal weights (|w| < 1.2e-38; training leaves a few on dead units)
    and return how many: on x86 every multiply by one takes the slow microcoded path, which cost
    the trained planar CNN ~25 ms a decision. Their products are below float32's resolution of any
    sum they join, so no output changes (the benchmark checks it on 100 frames); no process-wide
    flush-to-zero switch is left on."""
    import torch

    flushed = 0
    with torch.no_grad():
        for tensor in net.state_dict().values():
            if tensor.is_floating_point():
                tiny = (tensor != 0) & (tensor.abs() < torch.finfo(tensor.dtype).tiny)
                flushed += int(tiny.sum())
                tensor[tiny] = 0
    return flushed
