"""The sections of Pinto-Gupta's table files (`experiments/ablations/`): what each of its table
kinds reads beside the shared fields of `AblationSpec`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from selfsup_grasp.core.config import ConfigError, added
from selfsup_grasp.pipeline.tables import section


@section("data_size")
@dataclass(frozen=True)
class DataSizeSettings:
    """Table data_size's part of a table file (`[data_size]`)."""

    sizes: list[int]
    """Training-sample counts of the curve."""


@section("heads")
@dataclass(frozen=True)
class HeadsSettings:
    """Table heads' part of a table file (`[heads]`): the 18 heads against one shared head."""

    sizes: list[int]
    """Training-sample counts of the data-size curve of both."""
    scenes: list[str]
    """Single-object robot-test scenes (one grasp per scene draw)."""
    seed: int
    trials: int
    clutter_scene: str
    clutter_seed: int
    clutter_runs: int
    options: str = ""
    """The CNN policy's options in the robot tests ('': the best patch and angle)."""


@section("robot")
@dataclass(frozen=True)
class RobotSettings:
    """Table robot's part of a table file (`[robot]`): single objects, then clutter."""

    scenes: list[str]
    """The single-object scenes, novel then seen."""
    seed: int
    """First scene seed of the single-grasp tests."""
    clutter_scene: str
    clutter_seed: int
    ours: str
    """Our CNN policy options beside the paper's (e.g. 'rerank=1&smooth=0.5&avoid_failures=1')."""
    trials: int = 50
    """Grasps per scene kind."""
    clutter_runs: int = 5
    paper: str = "rerank=1"
    """The CNN policy's options as the paper chose (re-ranking)."""
    oracle_points: int = added(8)
    """Points per object of the dense oracle sweep (x 18 angles) that bounds each row."""


@section("stage_tests")
@dataclass(frozen=True)
class StageTests:
    """Table stages' tests of each stage's net besides the test set (`[stage_tests]`)."""

    policy_trials: int = 0
    """Novel-object trials chosen by each stage's net (importance sampling on its prior, the
    same scenes for every stage), giving the policy's success and a second test set of the
    grasps the stage-0 net chooses. 0: skip."""
    grasps: int = 0
    """One grasp per single-novel-object scene by each stage's net (its best patch and angle),
    on the same seeds for every stage. 0: skip."""
    grasps_scene: str | None = None
    grasps_seed: int | None = None

    def need(self, name: str) -> Any:
        value = getattr(self, name)
        if value is None:
            raise ConfigError(f"table 'stages' needs {name!r} in its [stage_tests] table")
        return value
