"""The tiny learner's registration: its data, its model files, its table module, its commands
and its policy."""

from __future__ import annotations

from pathlib import Path

from selfsup_grasp.learning.registry import DataCost, Learner, register
from selfsup_grasp.policies.registry import PolicyEntry
from selfsup_grasp.policies.registry import register as register_policy


def data_cost(folder: Path) -> DataCost | None:
    from tinylearner.store import AngleStore

    if not (folder / AngleStore.FILE_NAME).is_file():
        return None
    with AngleStore.open(folder, readonly=True) as store:
        return DataCost(f"{store.attempts()} tiny attempts", store.wall_seconds / 60, store.workers_note)


def model_policy(path: Path) -> str | None:
    return "tiny" if path.name == "tiny_model.json" else None


register(Learner("tiny", "the closing angle that lifts the biggest thing, learnt from its own tries", data_cost,
                 model_policy, tables="tinylearner.jobs", commands="tinylearner.commands"))
register_policy("tiny", PolicyEntry("tinylearner.policy:TinyPolicy.from_model", "model file",
                                    "the biggest region's middle, at the learnt angle"))
