"""Model files that hold only data, so that opening a stranger's file can run nothing.

Every model and checkpoint this package writes is one safetensors file: the tensors (and numpy
arrays) by name, and everything else (format, preset, heads, training provenance, optimiser
settings, history) as JSON in its header. A blob is the nested dict a learner saves; `write`
stores its tensors by their path in it (`state/conv1.weight`) and `read` rebuilds it.

The older files were Python pickles (`torch.save`, `joblib.dump`), and unpickling runs whatever
the file says. They are refused by name; `convert-model OLD NEW --trust` (`convert_legacy`) is
the one place that unpickles, and only with restricted unpicklers that build data and nothing
else (`_unpickle`): a crafted file is refused there too.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.files import atomic_path

FORMAT = "selfsup-grasp-data-1"
HEADER_KEY = "selfsup_grasp"
_PICKLE_STARTS = (b"PK\x03\x04", b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05")
"""How a pickle begins: torch's zip archive, or a raw pickle of protocol 2-5 (joblib's and
torch's legacy form). A safetensors file is told apart first (`_is_safetensors`): its header's
length may begin with the same bytes."""


def _is_safetensors(start: bytes, size: int) -> bool:
    """A safetensors file begins with its JSON header's length (8 bytes, little-endian), then '{'."""
    return len(start) >= 9 and start[8:9] == b"{" and 8 + int.from_bytes(start[:8], "little") <= size


class LegacyModelFile(ConfigError):
    """A model file in the old pickle format: named, with how to convert it."""


def write(path: str | Path, blob: dict[str, Any]) -> None:
    """`blob` (dicts, lists, tuples, numbers, strings, torch tensors, numpy arrays) as one
    safetensors file, written whole or not at all."""
    from safetensors.torch import save_file

    tensors: dict[str, Any] = {}
    tree = _encode(blob, "", tensors)
    with atomic_path(Path(path)) as tmp:
        save_file(tensors, str(tmp), metadata={HEADER_KEY: json.dumps({"format": FORMAT, "data": tree})})


def read(path: str | Path, what: str = "model file") -> dict[str, Any]:
    """The blob `write` stored; a missing, empty, truncated, foreign or pickled file is a
    `ConfigError` that names it (a pickle is never opened)."""
    from safetensors import safe_open

    tree, path = _header(path, what)
    try:
        with safe_open(str(path), framework="pt") as f:
            tensors = {key: f.get_tensor(key) for key in f.keys()}  # noqa: SIM118 - safe_open is no dict
    except Exception as exc:  # noqa: BLE001 - a damaged file is the same error to the user
        raise ConfigError(f"{path}: not a readable {what} ({type(exc).__name__}: {exc})") from None
    return _decode(tree, tensors, path)


def read_tensors(path: str | Path, what: str = "weights file") -> dict[str, Any]:
    """The tensors of any safetensors file by name, another tool's too (torchvision's AlexNet
    saved with `safetensors.torch.save_file`); a missing, empty or pickled file as in `read`."""
    from safetensors.torch import load_file

    path = _checked(path, what)
    try:
        return load_file(str(path))
    except Exception as exc:  # noqa: BLE001
        raise ConfigError(f"{path}: not a readable {what} ({type(exc).__name__}: {exc})") from None


def header(path: str | Path, what: str = "model file") -> dict[str, Any]:
    """The blob's fields other than its tensors (each tensor left as its reference), read from
    the file's header alone: which learner a file belongs to, without loading its weights."""
    tree, _ = _header(path, what)
    return tree if isinstance(tree, dict) else {}


def require(blob: dict[str, Any], path: str | Path, **fields: type | tuple[type, ...]) -> None:
    """Each named field present in `blob` and of its type, else a `ConfigError` naming the file,
    the field and what was expected."""
    for name, kind in fields.items():
        if name not in blob:
            raise ConfigError(f"{path}: the model file has no field {name!r}")
        if not isinstance(blob[name], kind):
            expected = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
            raise ConfigError(f"{path}: field {name!r} is a {type(blob[name]).__name__}, expected {expected}")


def load_weights(net: Any, state: Any, path: str | Path, what: str) -> None:
    """`state` into `net`; weights of another shape or with other names are a `ConfigError`
    naming the file and the first tensor that does not fit."""
    if not isinstance(state, dict):
        raise ConfigError(f"{path}: its weights are a {type(state).__name__}, expected a dict of tensors")
    own = net.state_dict()
    missing = [k for k in own if k not in state]
    extra = [k for k in state if k not in own]
    wrong = [k for k in own if k in state and tuple(getattr(state[k], "shape", ())) != tuple(own[k].shape)]
    if missing or extra or wrong:
        first = (f"no tensor {missing[0]!r}" if missing else f"an unknown tensor {extra[0]!r}" if extra else
                 f"{wrong[0]!r} of shape {tuple(state[wrong[0]].shape)}, the net's is {tuple(own[wrong[0]].shape)}")
        raise ConfigError(f"{path}: its weights do not fit {what} ({first}; {len(missing)} missing, {len(extra)} "
                          f"unknown, {len(wrong)} of another shape)")
    net.load_state_dict(state)


def field_of(path: str | Path, key: str) -> Any:
    """The value of `key` in a model file's header, or None where the file is none of ours (a
    pickle is still refused by name: it may be ours from before, and is never opened)."""
    try:
        return header(path).get(key)
    except LegacyModelFile:
        raise
    except ConfigError:
        return None


def _checked(path: str | Path, what: str) -> Path:
    """A file that is there, not empty, and no pickle (read its first bytes only)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such {what}")
    with open(path, "rb") as f:
        start = f.read(9)
    if not start:
        raise ConfigError(f"{path}: an empty file, not a {what}")
    if not _is_safetensors(start, path.stat().st_size) and start.startswith(_PICKLE_STARTS):
        raise LegacyModelFile(
            f"{path}: this {what} is in the old pickle format, which can run code when it is opened, so it is not; "
            f"if you trust where it came from, convert it once: selfsup-grasp convert-model {path} NEW --trust")
    return path


def _header(path: str | Path, what: str) -> tuple[Any, Path]:
    from safetensors import safe_open

    path = _checked(path, what)

    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
    except Exception as exc:  # noqa: BLE001
        raise ConfigError(f"{path}: not a readable {what} ({type(exc).__name__}: {exc})") from None
    if HEADER_KEY not in meta:
        raise ConfigError(f"{path}: a safetensors file without selfsup-grasp's header, not a {what} of this package")
    try:
        stored = json.loads(meta[HEADER_KEY])
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: its header is not JSON ({exc})") from None
    if not isinstance(stored, dict) or stored.get("format") != FORMAT:
        found = stored.get("format") if isinstance(stored, dict) else None
        raise ConfigError(f"{path}: header format {found!r}, expected {FORMAT!r}")
    return stored.get("data"), path


def _encode(value: Any, where: str, tensors: dict[str, Any]) -> Any:
    import torch

    if isinstance(value, torch.Tensor):
        tensors[where] = value.detach().cpu().contiguous().clone()
        return {"$tensor": where}
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            raise TypeError(f"model file field {where!r}: an array of Python objects")
        tensors[where] = torch.from_numpy(np.ascontiguousarray(value).copy())
        return {"$array": where}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        if all(isinstance(k, str) and not k.startswith("$") for k in value):
            return {k: _encode(v, f"{where}/{k}" if where else k, tensors) for k, v in value.items()}
        return {"$items": [[k, _encode(v, f"{where}/{k}", tensors)] for k, v in value.items()]}
    if isinstance(value, tuple):
        return {"$tuple": [_encode(v, f"{where}/{i}", tensors) for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [_encode(v, f"{where}/{i}", tensors) for i, v in enumerate(value)]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"model file field {where!r}: {type(value).__name__} is not data a model file holds")


def _decode(value: Any, tensors: dict[str, Any], path: Path) -> Any:
    if isinstance(value, list):
        return [_decode(v, tensors, path) for v in value]
    if not isinstance(value, dict):
        return value
    for tag in ("$tensor", "$array"):
        if tag in value:
            if value[tag] not in tensors:
                raise ConfigError(f"{path}: its header names tensor {value[tag]!r}, which the file does not hold")
            tensor = tensors[value[tag]]
            return tensor.numpy() if tag == "$array" else tensor
    if "$tuple" in value:
        return tuple(_decode(v, tensors, path) for v in value["$tuple"])
    if "$items" in value:
        return {k: _decode(v, tensors, path) for k, v in value["$items"]}
    return {k: _decode(v, tensors, path) for k, v in value.items()}


def convert_legacy(old: str | Path, new: str | Path, trust: bool) -> str:
    """Rewrite a pickled model file (`torch.save` of a dict, or the HoG baselines' joblib) as a
    data-only file; this unpickles `old` (restricted to data), so it runs only with `trust`. Every tensor keeps its
    bits. Returns what was converted."""
    old, new = Path(old), Path(new)
    if not trust:
        raise ConfigError(f"{old}: converting unpickles the file (only data is let through); say --trust if you "
                          f"trust where it came from")
    if not old.is_file():
        raise ConfigError(f"{old}: no such model file")
    if new.exists():
        raise ConfigError(f"{new}: exists already; convert into a new file")
    with open(old, "rb") as f:
        start = f.read(9)
    if _is_safetensors(start, old.stat().st_size) or not start.startswith(_PICKLE_STARTS):
        raise ConfigError(f"{old}: not a pickled model file (nothing to convert)")
    try:
        blob = _unpickle(old)
    except Exception as exc:  # noqa: BLE001 - a damaged pickle is the same error to the user
        raise ConfigError(f"{old}: not a readable pickled model file ({type(exc).__name__}: {exc})") from None
    converted = getattr(blob, "as_blob", None)
    blob = converted() if callable(converted) else blob
    if not isinstance(blob, dict):
        raise ConfigError(f"{old}: holds a {type(blob).__name__}, not a selfsup-grasp model")
    write(new, blob)
    return f"{old} -> {new}: {len(blob)} fields"


_DATA_GLOBALS = frozenset({
    ("numpy", "ndarray"), ("numpy", "dtype"), ("joblib.numpy_pickle", "NumpyArrayWrapper"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"), ("numpy.core.multiarray", "scalar"),
    ("sklearn.svm._classes", "LinearSVC"),
})
"""What an old HoG baselines' joblib may name besides a class of ours that converts itself
(`as_blob`): arrays and scikit-learn's linear SVM, each rebuilt by setting its fields. No
callable that could run code is among them."""


def _unpickle(path: Path) -> Any:
    """The one unpickling in the package (`convert_legacy`): restricted unpicklers only, so a
    crafted file is refused, not run. Torch files through torch's weights-only unpickler
    (tensors, numbers, strings, containers: every old torch model file of ours); the HoG
    baselines' joblib through joblib's, allowed to build only `_DATA_GLOBALS` and our classes
    that convert themselves."""
    import inspect
    import pickle

    import torch
    from joblib.numpy_pickle import NumpyUnpickler

    with open(path, "rb") as f:
        zipped = f.read(4) == b"PK\x03\x04"  # torch's archive; a raw pickle is the HoG baselines' joblib
    if zipped:
        return torch.load(path, map_location="cpu", weights_only=True)

    class DataOnly(NumpyUnpickler):
        def find_class(self, module: str, name: str) -> Any:
            if (module, name) in _DATA_GLOBALS:
                return super().find_class(module, name)
            if module.split(".")[0] == __name__.split(".")[0]:  # ours: only a class that converts itself
                found = super().find_class(module, name)
                if isinstance(found, type) and callable(getattr(found, "as_blob", None)):
                    return found
            raise pickle.UnpicklingError(f"it names {module}.{name}, which is not data")

    with open(path, "rb") as f:
        native = {"ensure_native_byte_order": True} if "ensure_native_byte_order" in inspect.signature(
            NumpyUnpickler.__init__).parameters else {}
        return DataOnly(str(path), f, **native).load()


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

