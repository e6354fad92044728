"""The sections of Pinto-Gupta's table files (`experiments/ablations/`): `[cnn]`, what every
table with a patch CNN in it reads (stage 0, the test set, the nets), and each kind's own."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from selfsup_grasp.core.config import ConfigError, added
from selfsup_grasp.pipeline.tables import section


@section("cnn")
@dataclass(frozen=True)
class CnnSettings:
    """`[cnn]`: the stage-0 campaign, the test set and the nets of every table with the patch CNN
    in it (another learner's table naming the CNN as its baseline reads it too)."""

    stage0: str | None = None
    """Stage-0 campaign TOML."""
    testset: str | None = None
    """Novel-object campaign TOML of the test set."""
    stages: str | None = None
    """Stages TOML (tables methods, stages, aggregation; '' or none: no staged run)."""
    stage0_dir: str | None = None
    """An existing stage-0 campaign folder to reuse instead of out/cells/stage0."""
    testset_dir: str | None = None
    """An existing test-set folder to reuse instead of out/cells/testset."""
    test_size: int = 1000
    oracle_points: int = 300
    epochs: int = 12
    preset: str = "small"
    input: str = "rgb"
    """What the nets read: 'rgb' (the paper's tables) or 'rgbd' (the height channel beside)."""
    shared_head: bool = False
    """Tables methods, data_size, robot: the shared-head net (`train --heads shared`) beside the
    paper's 18 heads, a row and a curve of its own."""

    def need(self, name: str, table: str) -> str:
        value = getattr(self, name)
        if not value:
            raise ConfigError(f"table {table!r} needs {name!r} in its [cnn] section")
        return value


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
