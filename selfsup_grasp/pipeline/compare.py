"""Side by side: every policy on the same clutter and single-object scenes, one report.

A comparison is a TOML file (`experiments/compare/`): the policies by their seam names (with
`{name}` standing for a path given under `[paths]`), the tables (scene, runs, first seed, kind)
and the stopping rule. Each episode is a cell of its own (`cells/<policy>/<scene>_<seed>/<k>.json`,
holding the key of its inputs), so a killed comparison resumes episode by episode and a
changed policy reruns only its own cells. The report (`report.html`, Markdown and CSV beside
it) is made from the stored episodes alone.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, Self

from selfsup_grasp.core.config import ConfigError, added
from selfsup_grasp.core.files import content_hash
from selfsup_grasp.core.resources import load_experiment
from selfsup_grasp.evaluation.compare_report import Ceiling, MethodResult, write_report
from selfsup_grasp.learning.registry import data_cost
from selfsup_grasp.pipeline import cells
from selfsup_grasp.pipeline.ceiling import OracleSweeper, SweepJob
from selfsup_grasp.pipeline.robot_tests import (
    AttemptRecord,
    Episode,
    EpisodeJob,
    EpisodeRule,
    EpisodeWorker,
)
from selfsup_grasp.pipeline.scene_jobs import JobTask, run_jobs
from selfsup_grasp.pipeline.workers import Pool
from selfsup_grasp.policies.registry import PolicySpec, parse_spec


@dataclass(frozen=True)
class ComparePolicy:
    name: str
    """Its name in the report."""
    spec: str
    """A policy spec; `{key}` is replaced by `[paths]` key."""
    data: str | None = None
    """The training data (a campaign folder or an S4G label set; `{key}` allowed): its size and
    the wall time it took go into the report."""
    model: str | None = None
    """The trained model (`{key}` allowed): the training time beside it (log.csv) goes into the report."""
    data_note: str | None = None
    """Said instead of `data`'s size where one folder cannot say it (e.g. stage 0 and three stages)."""


@dataclass(frozen=True)
class CompareTable:
    scene: str
    runs: int
    seed: int
    kind: Literal["clutter", "single"] = "clutter"
    """clutter: remove objects until the rule ends the run; single: one grasp per scene."""
    seeds: int = 1
    """Groups of `runs` rounds (scene seeds seed, seed + 1, ... in turn): GIGA reports the mean
    and spread over 5 such seeds; the episodes are runs x seeds."""

    def __post_init__(self) -> None:
        if self.runs <= 0 or self.seeds <= 0:
            raise ConfigError(f"table {self.scene!r}: runs and seeds must be > 0, got {self.runs}, {self.seeds}")

    @property
    def episodes(self) -> int:
        return self.runs * self.seeds


@dataclass(frozen=True)
class CompareSpec:
    name: str
    policies: list[ComparePolicy]
    tables: list[CompareTable]
    paths: dict[str, str] = field(default_factory=dict)
    attempts_per_object: float = 2.0
    """Clutter: the attempt cap is this times the objects placed."""
    max_consecutive_failures: int = 3
    """Clutter: K, the run ends after K failed grasps in a row (S4G's slides give no rule)."""
    rule: Literal["cap", "giga"] = "cap"
    """Clutter: 'cap' ends a run at `attempts_per_object` x objects or K failures in a row;
    'giga' is VGN / GIGA's protocol: a round ends when the table is clear, when no grasp is
    found or after 2 failures in a row (no attempt cap), and GSR / DR come per seed group."""
    thumbnails: int = 6
    """Pictures of the first attempts per policy and table."""
    reference: str | None = added(None)
    """The method every paired test is against (a policy's name); None: each table's best."""
    ceiling_points: int = added(0)
    """Clutter tables: the ceiling row - each object of each round's first scene swept from the
    saved state at this many of its pixels x the 18 angles (the dense planar oracle, labelled
    by the gripper) - and every method's DR as a share of it; 0: no ceiling."""
    ceiling_tilted: int = added(0)
    """With `ceiling_points`: sampled tilted grasps per object no planar grasp lifts (approach up
    to 60 degrees from vertical): the SE(3) ceiling, a row of its own; 0: planar only."""
    ceiling_frames: int = added(0)
    """With `ceiling_points`: then up to this many of a learner's candidate frames per object
    none lifted (`ceiling_frames_from`; best score first): part of the SE(3) ceiling."""
    ceiling_frames_from: str = added("")
    """The privileged truth the frames come from, e.g. "s4g-frames" (S4G's labeller frames on
    the complete scene)."""

    def __post_init__(self) -> None:
        if self.ceiling_frames and not self.ceiling_frames_from:
            raise ConfigError(f"comparison {self.name!r}: ceiling_frames = {self.ceiling_frames} needs "
                              f"ceiling_frames_from (the learner's frames to sweep, e.g. \"s4g-frames\")")
        names = [p.name for p in self.policies]
        if len(set(names)) != len(names):
            raise ConfigError(f"comparison {self.name!r}: policy names repeat: {names}")
        if not self.policies or not self.tables:
            raise ConfigError(f"comparison {self.name!r} needs at least one policy and one table")
        if self.reference is not None and self.reference not in names:
            raise ConfigError(f"comparison {self.name!r}: reference {self.reference!r} is none of its policies "
                              f"({', '.join(names)})")

    @classmethod
    def load(cls, path: str | Path, variant: str | None = None) -> "CompareSpec":
        return load_experiment(cls, path, variant)

    def fill(self, text: str | None) -> str | None:
        if text is None:
            return None
        try:
            return text.format(**self.paths)
        except KeyError as exc:
            raise ConfigError(f"comparison {self.name!r}: {text!r} names {exc.args[0]!r}, which [paths] "
                              f"lacks") from None


GIGA_CONSECUTIVE_FAILURES = 2
"""VGN / GIGA's clutter removal: a round ends after two failed grasps in a row."""


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_").lower()


@dataclass
class Run:
    """The stored episodes of one (policy, table)."""

    policy: ComparePolicy
    table: CompareTable
    episodes: list[Episode]
    thumbnails: list[str]
    thumbnail_kinds: list[str]

    def result(self) -> MethodResult:
        """The report's view of it: per-episode numbers only."""
        e = self.episodes
        times = [a for ep in e for a in ep.attempts]
        t = self.table
        return MethodResult(self.policy.name, table_label(t), t.kind, [x.objects for x in e], [x.removed for x in e],
                            [x.successes for x in e], [len(x.executed) for x in e],
                            [a.processing_ms for a in times], [a.inference_ms for a in times], taxonomy(e),
                            self.thumbnails, self.thumbnail_kinds, groups=t.seeds,
                            success_tilts=[a.approach_tilt_deg for a in times
                                           if a.success and a.approach_tilt_deg is not None])


def table_rule(spec: CompareSpec, table: CompareTable) -> EpisodeRule:
    """The table's stopping rule: one grasp (single), or the comparison's clutter rule."""
    from selfsup_grasp.sim.scene import SceneSpec

    if table.kind == "single":
        return EpisodeRule(1)
    scene = SceneSpec.load(table.scene)
    n = len(scene.exact_objects) if scene.exact_objects else scene.objects.count[1]
    if spec.rule == "giga":  # each success takes an object away, so 2 n + 2 attempts bound a round
        return EpisodeRule(2 * n + 2, GIGA_CONSECUTIVE_FAILURES)
    return EpisodeRule(max(1, int(round(spec.attempts_per_object * n))), spec.max_consecutive_failures)


def cell_key(spec: CompareSpec, policy_spec: str | PolicySpec, table: CompareTable) -> dict[str, Any]:
    """What a (policy, table) cell's episodes depend on: the policy, the content of the file or
    folder it loads, the table and the stopping rule."""
    policy_spec = parse_spec(policy_spec)
    key = {"policy": str(policy_spec), "files": [content_hash(policy_spec.target)] if policy_spec.target else [],
           **cells.scene_key(table.scene),
           "kind": table.kind, "per_object": spec.attempts_per_object, "k": spec.max_consecutive_failures}
    if spec.rule != "cap":  # keys made before the rule existed stay as they were
        key["rule"] = spec.rule
    return key


@dataclass
class TableCells:
    """A table's cells, one an episode or round: where they lie, the key they hold (a cell of
    other inputs is not theirs), what is stored so far; the missing ones are run by `run_cells`
    and kept as they come."""

    table: CompareTable
    folder: Path
    key: dict[str, Any]
    records: dict[int, dict[str, Any]]

    @classmethod
    def stored(cls, table: CompareTable, folder: Path, key: dict[str, Any], **more: Any) -> Self:
        records = {i: r for i in range(table.episodes) if (r := cells.stored(folder / f"{i}.json", key)) is not None}
        return cls(table=table, folder=folder, key=key, records=records, **more)

    @property
    def missing(self) -> list[int]:
        return [i for i in range(self.table.episodes) if i not in self.records]


@dataclass
class EpisodeCells(TableCells):
    """One (policy, table)'s episodes."""

    policy: ComparePolicy
    pictures: Path
    job: EpisodeJob

    @classmethod
    def of(cls, spec: CompareSpec, out: Path, policy: ComparePolicy, table: CompareTable) -> "EpisodeCells":
        policy_spec = parse_spec(spec.fill(policy.spec))  # read once: the key and every worker
        place = f"{Path(table.scene).stem}_{table.seed}"
        job = EpisodeJob(policy_spec, table.scene, table.seed, table_rule(spec, table), spec.thumbnails)
        return cls.stored(table, out / "cells" / slug(policy.name) / f"{place}_{table.kind}",
                          cell_key(spec, policy_spec, table), policy=policy,
                          pictures=out / "pictures" / slug(policy.name) / place, job=job)

    def keep(self, result: tuple[int, Episode, list[tuple[Any, str]]]) -> None:
        """An episode's cell, its pictures first (the cell is whole or not there at all)."""
        from selfsup_grasp.viz import save_rgb

        i, episode, shots = result
        for j, (image, _) in enumerate(shots):
            save_rgb(self.pictures / f"{i}_{j}.png", image, scale=2)
        self.records[i] = cells.store(self.folder / f"{i}.json", self.key, episode=asdict(episode),
                                      pictures=[f"{i}_{j}.png" for j in range(len(shots))],
                                      kinds=[kind for _, kind in shots])

    def run(self, out: Path, thumbnails: int) -> Run:
        records = [self.records[i] for i in range(self.table.episodes)]
        thumbs = [str((self.pictures / p).relative_to(out)) for r in records for p in r.get("pictures", [])]
        kinds = [k for r in records for k in r.get("kinds", [])]
        return Run(self.policy, self.table, [_episode(r["episode"]) for r in records], thumbs[:thumbnails],
                   kinds[:thumbnails])


@dataclass
class CeilingCells(TableCells):
    """A clutter table's planar ceiling, round by round."""

    job: SweepJob

    @classmethod
    def of(cls, spec: CompareSpec, out: Path, table: CompareTable) -> "CeilingCells":
        job = SweepJob(table.scene, table.seed, spec.ceiling_points, spec.ceiling_tilted, spec.ceiling_frames,
                       spec.ceiling_frames_from)
        return cls.stored(table, out / "cells" / "ceiling" / f"{Path(table.scene).stem}_{table.seed}_{table.kind}",
                          {**job.key(), **cells.scene_key(table.scene)}, job=job)

    def keep(self, swept: Any) -> None:
        self.records[swept.index] = cells.store(self.folder / f"{swept.index}.json", self.key, **asdict(swept))

    def ceiling(self) -> Ceiling:
        column = [self.records[i] for i in range(self.table.episodes)]
        job, table = self.job, self.table
        return Ceiling(table_label(table), [r["objects"] for r in column], [r["planar"] for r in column],
                       [r["any_pose"] for r in column] if job.se3 else None, table.seeds, job.points, job.tilted,
                       job.frames)


def run_cells(grids: list[EpisodeCells], sweeps: list[CeilingCells], progress: bool = True,
              pool: Pool | int = 1, desc: str = "comparison") -> None:
    """Every missing episode and ceiling round as one task list on one pool, in the order of
    `grids` (policy by policy: a worker loads each model once, whatever the tables), each kept
    as it comes back."""
    tasks = ([JobTask(("episode", k), EpisodeWorker, g.job, i) for k, g in enumerate(grids) for i in g.missing] +
             [JobTask(("sweep", k), OracleSweeper, c.job, i) for k, c in enumerate(sweeps) for i in c.missing])
    for (what, k), result in run_jobs(tasks, pool, desc=desc, unit="episode", progress=progress):
        (grids if what == "episode" else sweeps)[k].keep(result)


def table_label(table: CompareTable) -> str:
    """A table as the report names it (its seed too: two tables of one scene are two tables)."""
    runs = f"{table.runs} runs" if table.seeds == 1 else f"{table.runs} rounds x {table.seeds} seeds"
    return f"{table.scene} ({table.kind}, {runs}, seed {table.seed})"


def _episode(value: dict[str, Any]) -> Episode:
    return Episode(**{**value, "attempts": [AttemptRecord(**a) for a in value["attempts"]]})


def run_comparison(spec: CompareSpec, out: str | Path, progress: bool = True, pool: Pool | int = 1,
                   timings: str | Path | None = None) -> list[Run]:
    """Every (table, policy), resumed episode by episode (missing episodes on the pool); then the
    report, its time columns from `timings` (a `bench policies --out` file) where one is given."""
    out = Path(out)
    bench = json.loads(Path(timings).read_text()) if timings else None
    if bench is not None:
        missing = [p.name for p in spec.policies if p.name not in bench["methods"]]
        if missing:
            raise ConfigError(f"{timings}: no decision times for {', '.join(missing)} (bench the comparison's "
                              f"own policies: bench policies --compare FILE)")
    out.mkdir(parents=True, exist_ok=True)
    grids = {(t, p): EpisodeCells.of(spec, out, policy, table) for p, policy in enumerate(spec.policies)
             for t, table in enumerate(spec.tables)}
    sweeps = [CeilingCells.of(spec, out, table) for table in spec.tables
              if spec.ceiling_points and table.kind == "clutter"]
    run_cells(list(grids.values()), sweeps, progress, pool, desc=spec.name)
    runs = [grids[key].run(out, spec.thumbnails) for key in sorted(grids)]  # the report's order: table by table
    ceilings = [sweep.ceiling() for sweep in sweeps]
    costs = {p.name: training_cost(spec, p) for p in spec.policies}
    clutter = (f"clutter (VGN / GIGA's protocol): a round ends when the table is clear, after "
               f"{GIGA_CONSECUTIVE_FAILURES} failures in a row, or when the policy finds no grasp"
               if spec.rule == "giga" else
               f"clutter: a run ends when the table is clear, after {spec.attempts_per_object:g} attempts per "
               f"object placed, after {spec.max_consecutive_failures} failures in a row, or when the policy "
               f"sees nothing to grasp")
    write_report(spec.name, [r.result() for r in runs], out, costs=costs,
                 rule=f"{clutter}; single: one grasp per scene", per_seed=spec.rule == "giga",
                 reference=spec.reference, timings=bench, ceilings=ceilings)
    return runs


def training_cost(spec: CompareSpec, policy: ComparePolicy) -> dict[str, str]:
    """What a policy's training data and training cost (from the stores and logs it names)."""
    data, model = spec.fill(policy.data), spec.fill(policy.model)
    out = {"data": "none", "data_time": "-", "train_time": "-"}
    if data:
        cost = data_cost(data)
        out["data"], out["data_time"] = cost.size, cost.time
    if policy.data_note:
        out["data"] = policy.data_note
    if model and (Path(model).parent / "log.csv").is_file():
        import csv

        with open(Path(model).parent / "log.csv") as f:
            seconds = sum(float(r.get("seconds", 0) or 0) for r in csv.DictReader(f))
        out["train_time"] = f"{seconds / 60:.1f} min"
    return out


def taxonomy(episodes: list[Episode]) -> Counter:
    """Executed attempts by what happened (`sim.grasp.FAILURE_KINDS`, 'lifted', ...)."""
    return Counter(a.kind or "unknown" for e in episodes for a in e.executed)
