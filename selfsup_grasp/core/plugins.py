"""Plugins found through entry points: a learner (ours or another package's) registers itself
when its plugin module is imported, and the registries below it never name it."""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

LEARNER_PLUGINS = "selfsup_grasp.learners"
"""The entry-point group of learner plugins (pyproject.toml: [project.entry-points."selfsup_grasp.learners"])."""

_loaded: set[str] = set()


def load_plugins(group: str = LEARNER_PLUGINS) -> None:
    """Import every plugin module of an entry-point group, once per process, in name order."""
    if group in _loaded:
        return
    _loaded.add(group)
    for entry in sorted(entry_points(group=group), key=lambda e: e.name):
        importlib.import_module(entry.value)
