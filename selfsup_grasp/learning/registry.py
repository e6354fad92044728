"""Learners by what they declare, so that the house above them never branches on a name.

A learner is a folder `learners/<name>/` whose `plugin.py` registers, when imported, a `Learner`
(what its training data is and what it cost, how its model files are recognised) and its
policies (`policies.registry.register`). Plugins are found through the `selfsup_grasp.learners`
entry-point group (`core.plugins`), so a learner in another package registers the same way:

    [project.entry-points."selfsup_grasp.learners"]
    mylearner = "mypackage.plugin"

`compare`, `bench`, the tables and the CLI ask this module, never a learner by name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.plugins import import_reference, load_plugins


@dataclass(frozen=True)
class DataCost:
    """What a folder of training data holds and what it cost to collect."""

    size: str
    """E.g. '20000 trials', '400 labelled scenes'."""
    minutes: float | None
    """Wall-clock minutes of its collection (None: not recorded)."""
    note: str = ""
    """How it was collected, e.g. '2 workers'."""

    @property
    def time(self) -> str:
        if self.minutes is None:
            return "-"
        return f"{self.minutes:.1f} min" + (f" ({self.note})" if self.note else "")


@dataclass(frozen=True)
class Learner:
    name: str
    summary: str
    data_cost: Callable[[Path], DataCost | None]
    """The cost of a folder's data if the folder holds this learner's training data, else None."""
    model_policy: Callable[[Path], str | None] = lambda path: None
    """The policy name that loads a model file if the file is this learner's, else None."""
    tables: str | None = None
    """Its table module (`jobs/tables.py`, the pipeline floor): imported by `selfsup-grasp ablate`,
    it registers the learner's table kinds, their file sections and any model cells."""
    commands: str | None = None
    """Its command module (`commands.py`, the CLI floor): its `add_commands(commands)` adds the
    learner's command group (`selfsup-grasp s4g ...`) and any benchmarks."""
    fingerprint: Callable[[Path], str | None] = lambda folder: None
    """A digest of the training data a folder holds if it is this learner's (equal digests:
    the same data, to the bit), else None: what a refactor's check compares."""
    privileged: dict[str, str] = field(default_factory=dict)
    """Simulator truth its oracles ask for: name -> 'module:callable' of the provider (in its
    `jobs/`), which the robot tests build as `callable(scene_name, world)` (the learner's model
    side imports no simulator)."""


LEARNERS: dict[str, Learner] = {}


def register(learner: Learner) -> None:
    """Add a learner (its plugin calls this once, when imported)."""
    if learner.name in LEARNERS:
        raise ValueError(f"learner {learner.name!r} is registered already")
    LEARNERS[learner.name] = learner


def learners() -> dict[str, Learner]:
    load_plugins()
    return LEARNERS


def _asked(question: Callable[[Learner], Any]) -> Any | None:
    """The first learner's answer that is not None (each answers for its own data or files)."""
    return next((answer for learner in learners().values() if (answer := question(learner)) is not None), None)


def data_cost(folder: str | Path) -> DataCost:
    """The training data a folder holds, asked of every learner."""
    return _known_data(folder, _asked(lambda learner: learner.data_cost(Path(folder))))


def data_fingerprint(folder: str | Path) -> str:
    """The digest of a folder's training data, asked of every learner."""
    return _known_data(folder, _asked(lambda learner: learner.fingerprint(Path(folder))))


def _known_data(folder: str | Path, answer: Any | None) -> Any:
    if answer is None:
        raise ConfigError(f"{folder}: no learner recognises the data here ({', '.join(learners())} know their own)")
    return answer


def policy_for_model(path: str | Path) -> str:
    """The policy name that loads a model file, asked of every learner."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such model file")
    name = _asked(lambda learner: learner.model_policy(path))
    if name is None:
        raise ConfigError(f"{path}: no learner recognises this model file")
    return name


def privileged_provider(what: str) -> Callable:
    """The provider of a kind of simulator truth an oracle policy asks for."""
    for learner in learners().values():
        if what in learner.privileged:
            return import_reference(learner.privileged[what])
    raise ConfigError(f"no learner provides privileged {what!r}")
