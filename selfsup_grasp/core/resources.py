"""The scene and experiment files the package ships, found by name from any folder.

The repository keeps them at its top level (`envs/`, `experiments/`); the package reaches
them through `selfsup_grasp/_shipped/`, whose two entries link there, so a wheel carries
copies and an editable install reads the checkout. Nothing is found by walking up from a
module's file.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import Any, Literal, TypeVar

from selfsup_grasp.core.config import ConfigError, from_dict, load_toml

T = TypeVar("T")

Kind = Literal["envs", "experiments"]


def shipped_dir(kind: Kind) -> Path:
    """The folder of shipped scene (`envs`) or experiment (`experiments`) files."""
    return Path(str(files("selfsup_grasp") / "_shipped" / kind))


def shipped_names(kind: Kind) -> list[str]:
    """Names of the shipped files of a kind, as accepted by `resolve` (e.g. 'ablations/methods')."""
    root = shipped_dir(kind)
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.toml"))


def resolve(kind: Kind, name: str | Path) -> Path:
    """A user's file (any existing path), else the shipped file of that name: 'demo',
    'demo.toml' and 'experiments/demo.toml' all name experiments/demo.toml."""
    path = Path(name)
    if path.is_file():
        return path
    relative = path.relative_to(kind) if path.parts[:1] == (kind,) else path
    candidate = shipped_dir(kind) / relative.with_suffix(".toml")
    if not path.is_absolute() and candidate.is_file():
        return candidate
    what = "scene" if kind == "envs" else "experiment"
    raise ConfigError(f"{name}: no such {what} file, and no shipped {what} of that name "
                      f"(shipped: {', '.join(shipped_names(kind))})")


def load_experiment(cls: type[T], path: str | Path, variant: str | None = None) -> T:
    """A config dataclass from its TOML: a path, or the name of a shipped file in `experiments/`
    (e.g. 'demo', 's4g/labels_small'); every field checked as `from_dict` checks it. `variant`
    names one of the file's `[variants.NAME]` tables, laid over the rest (`with_variant`)."""
    path = resolve("experiments", path)
    return from_dict(cls, with_variant(load_toml(path), variant, path), where=str(path))


def with_variant(data: dict[str, Any], variant: str | None, where: str | Path) -> dict[str, Any]:
    """A file's settings with its `[variants.NAME]` table laid over them: a table merges key by
    key, anything else (a value, a list of tables) replaces. Where the variants differ from the
    file in a few lines, one file holds them all (`tiny` for CI beside the file's own scale)."""
    data = dict(data)
    variants = data.pop("variants", {})
    if variant is None:
        return data
    if variant not in variants:
        raise ConfigError(f"{where}: no variant {variant!r} (its variants: {', '.join(sorted(variants)) or 'none'})")
    return _laid_over(data, variants[variant])


def _laid_over(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        out[key] = _laid_over(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out
