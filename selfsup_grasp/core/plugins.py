"""Plugins found through entry points: a learner (ours or another package's) registers itself
when its plugin module is imported, and the registries below it never name it. The registries
hold what a plugin names as `module[:attribute]` references, imported only when first used (a
command starts without importing every learner's torch code); `import_reference` is the one place any of
them is imported."""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any

LEARNER_PLUGINS = "selfsup_grasp.learners"
"""The entry-point group of learner plugins (pyproject.toml: [project.entry-points."selfsup_grasp.learners"])."""

_loaded: set[str] = set()


def import_reference(reference: str) -> Any:
    """The object a `module[:attribute.path]` reference names (the module where it names no
    attribute), imported now."""
    module, _, attribute = reference.partition(":")
    obj = importlib.import_module(module)
    for part in filter(None, attribute.split(".")):
        obj = getattr(obj, part)
    return obj


def load_plugins(group: str = LEARNER_PLUGINS) -> None:
    """Import every plugin module of an entry-point group, once per process, in name order."""
    if group in _loaded:
        return
    _loaded.add(group)
    for entry in sorted(entry_points(group=group), key=lambda e: e.name):
        import_reference(entry.value)
