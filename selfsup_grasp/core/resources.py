"""The scene and experiment files the package ships, found by name from any folder.

The repository keeps them at its top level (`envs/`, `experiments/`); the package reaches
them through `selfsup_grasp/_shipped/`, whose two entries link there, so a wheel carries
copies and an editable install reads the checkout. Nothing is found by walking up from a
module's file.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import Literal, TypeVar

from selfsup_grasp.core.config import ConfigError, from_dict, load_toml

T = TypeVar("T")

Kind = Literal["envs", "experiments"]


def shipped_dir(kind: Kind) -> Path:
    """The folder of shipped scene (`envs`) or experiment (`experiments`) files."""
    return Path(str(files("selfsup_grasp") / "_shipped" / kind))


def shipped_names(kind: Kind) -> list[str]:
    """Names of the shipped files of a kind, as accepted by `resolve` (e.g. 'ablations/methods_small')."""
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


def load_experiment(cls: type[T], path: str | Path) -> T:
    """A config dataclass from its TOML: a path, or the name of a shipped file in `experiments/`
    (e.g. 'demo', 's4g/labels_small'); every field checked as `from_dict` checks it."""
    path = resolve("experiments", path)
    return from_dict(cls, load_toml(path), where=str(path))
