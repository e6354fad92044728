"""Pinto and Gupta's recipe for S4G: stages of physical trial and error on top of analytic labels.

Stage 0 is the S4G net trained on an analytic label set. Stage k runs a campaign of SE(3)
trials on the label set's own scenes (the same scene file, seed and indices, so every executed
grasp lands on a labelled cloud), chosen by stage k-1's net drawing among its best grasps in
proportion to exp(beta x score) (so its mistakes get tried, not only its favourite), labelled by
the gripper, with the analytic labeller's verdict on each executed grasp recorded beside (to
compare, never to train). Stage k's net fine-tunes stage k-1's on the analytic labels with the
trials of stages 1..k overriding them around each executed grasp, hard negatives weighted
Gamma (`learners.s4g.physical`). The physical-only contrast trains the same net on random SE(3)
trials alone, as many as all stages together. Every step resumes where it stopped.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.resources import load_experiment
from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learners.s4g.label_store import LabelStore
from selfsup_grasp.learners.s4g.plugin import VERDICT
from selfsup_grasp.learners.s4g.train import S4GTrainConfig, head_of, train
from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign
from selfsup_grasp.pipeline.workers import Pool


@dataclass(frozen=True)
class S4GStagesSpec:
    """A staged S4G run (TOML in `experiments/s4g/`)."""

    name: str
    labels: str
    """The analytic label set: stage 0's data, and the scenes every trial runs on."""
    trials: list[int]
    """Physical trials of stage 1, 2, ... (its length is the number of stages after 0)."""
    epochs: list[int]
    """Fine-tuning epochs of each stage after 0."""
    scenes: int | None = None
    """Use the label set's first this many scenes (None: all)."""
    stage0: str | None = None
    """An existing stage-0 model (trained on those scenes) to reuse instead of training one."""
    stage0_epochs: int = 80
    physical_only_epochs: int = 80
    choose: str = "top=32&beta=2"
    """The S4G policy's options while collecting: draw among its 32 best, p ~ exp(2 x score)."""
    gamma: float = 3.0
    hard_score: float = 0.5
    """A failure the chooser scored at least this is a hard negative (weight Gamma)."""
    lr: float = 3e-4
    """Fine-tuning learning rate (stage 0 and physical-only train at the net's 1e-3)."""
    val: str | None = None
    """A held-out label set measured after every epoch."""
    physical_only: bool = True
    preset: str = "small"

    def __post_init__(self) -> None:
        if not self.trials or len(self.trials) != len(self.epochs):
            raise ConfigError(f"trials and epochs need one entry per stage after 0, got {self.trials} and "
                              f"{self.epochs}")
        if min(self.trials) <= 0 or min(self.epochs) <= 0 or self.gamma <= 0:
            raise ConfigError("trials, epochs and gamma must be > 0")

    @classmethod
    def load(cls, path: str | Path) -> "S4GStagesSpec":
        return load_experiment(cls, path)


@dataclass(frozen=True)
class S4GStage:
    """One stage's model and, after stage 0, its campaign."""

    name: str
    model: Path
    campaign: Path | None
    attempts: int
    """Physical attempts of this stage and every one before it."""
    analytic_scenes: int


def label_scenes(spec: S4GStagesSpec) -> tuple[str, int, int]:
    """(scene name, seed, scenes used) of the label set."""
    folder = Path(spec.labels)
    with LabelStore.open(folder, readonly=True) as store:
        identity, count = store.identity, len(store)
    config = json.loads((folder / "config.json").read_text())
    scenes = min(count, spec.scenes or count)
    campaign = CampaignSpec(name="check", scene=config["scene"], trials=1, seed=identity["seed"])
    if campaign.identity()["scene"] != identity["scene"]:
        raise ConfigError(f"{folder}: its scene file {config['scene']!r} has changed since it was labelled; "
                          f"trials would not land on its clouds")
    return config["scene"], identity["seed"], scenes


def stage_campaign(spec: S4GStagesSpec, name: str, policy: str, trials: int, stage: int) -> CampaignSpec:
    """Trials spread evenly over the label set's scenes, judged by the labeller."""
    scene, seed, scenes = label_scenes(spec)
    return CampaignSpec(name=f"{spec.name}_{name}", scene=scene, trials=trials,
                        trials_per_scene=math.ceil(trials / scenes), seed=seed, stage=stage,
                        policy=policy, judge=VERDICT)


def run_s4g_stages(spec: S4GStagesSpec, out: str | Path, progress: bool = True,
                   pool: Pool | int = 1) -> list[S4GStage]:
    """Stage 0, the stages after it and the physical-only contrast, into `out/stage<k>/{campaign,model}`
    and `out/physical_only/`, the trials on `pool`; every step resumes where it stopped."""
    out = Path(out)
    _, _, scenes = label_scenes(spec)
    base = S4GTrainConfig(labels=(spec.labels,), out="", val=spec.val, preset=spec.preset,
                          epochs=spec.stage0_epochs, scenes=spec.scenes, gamma=spec.gamma,
                          hard_score=spec.hard_score)
    if spec.stage0:
        model = Path(spec.stage0)
        if not model.is_file():
            raise ConfigError(f"stage0 {model}: no such model file")
        base = replace(base, head=head_of(model))  # the stages fine-tune the grasp head stage 0 has
    else:
        train(replace(base, out=str(out / "stage0")), progress=progress)
        model = out / "stage0" / "model.pt"
    stages = [S4GStage("stage0", model, None, 0, scenes)]
    campaigns: list[str] = []
    for k, (trials, epochs) in enumerate(zip(spec.trials, spec.epochs), start=1):
        folder = out / f"stage{k}" / "campaign"
        run_campaign(stage_campaign(spec, f"stage{k}", f"s4g:{model}?{spec.choose}", trials, k), folder,
                     progress=progress, pool=pool)
        campaigns.append(str(folder))
        train(replace(base, out=str(out / f"stage{k}" / "model"), trials=tuple(campaigns), epochs=epochs,
                      lr=spec.lr, init=str(model)), progress=progress)
        model = out / f"stage{k}" / "model" / "model.pt"
        stages.append(S4GStage(f"stage{k}", model, folder, sum(spec.trials[:k]), scenes))
    if spec.physical_only:
        folder = out / "physical_only" / "campaign"
        run_campaign(stage_campaign(spec, "physical_only", "random-pose", sum(spec.trials), 1), folder,
                     progress=progress, pool=pool)
        train(replace(base, out=str(out / "physical_only" / "model"), trials=(str(folder),), physical_only=True,
                      epochs=spec.physical_only_epochs), progress=progress)
        stages.append(S4GStage("physical_only", out / "physical_only" / "model" / "model.pt", folder,
                               sum(spec.trials), 0))
    return stages


def training_minutes(model: Path) -> float:
    """The wall minutes of a training run, from its log (0 for a model without one)."""
    log = model.parent / "log.csv"
    if not log.is_file():
        return 0.0
    with log.open() as f:
        return sum(float(row["seconds"]) for row in csv.DictReader(f)) / 60


def stage_report(spec: S4GStagesSpec, stages: list[S4GStage], out: str | Path) -> list[Path]:
    """`stages.md/.csv` (each model's data and what it cost, everything it rests on counted) and
    `agreement.md/.csv` + `agreement_kinds` (the labeller's verdict on each stage's executed
    grasps against the gripper's label, and where they disagree, by failure kind), in `out`."""
    with LabelStore.open(spec.labels, readonly=True) as store:
        label_minutes_per_scene = store.wall_seconds / 60 / max(1, len(store))
    cost, agreement, kinds = [], [], []
    rests_on: list[S4GStage] = []
    for stage in stages:
        rests_on = [stage] if stage.name == "physical_only" else [*rests_on, stage]
        collection = sum(_wall_minutes(s.campaign) for s in rests_on if s.campaign)
        training = sum(training_minutes(s.model) for s in rests_on)
        row = [stage.name, stage.analytic_scenes, stage.attempts,
               f"{label_minutes_per_scene * stage.analytic_scenes:.1f}",
               f"{collection:.1f}", f"{training:.1f}"]
        if stage.campaign is None:
            cost.append((*row, "-", "-", "-"))
            continue
        t, chooser = _trials(stage.campaign)
        valid = t["valid"] == 1
        success = t["success"][valid] == 1
        hard = ~success & (np.nan_to_num(t["prior_score"][valid]) >= spec.hard_score)
        fallback = int(np.sum(t["policy"][valid] != chooser))
        cost.append((*row, _rate(success.sum(), len(success)), int(hard.sum()),
                     f"{fallback} of {len(success)}"))
        verdict, kind = t["analytic_verdict"][valid], t["failure_kind"][valid]
        positive = verdict == "feasible"
        agreement.append((stage.name, len(success), _rate(positive.sum(), len(success)),
                          _rate(np.sum(~success[positive]), positive.sum()),
                          _rate(np.sum(success[~positive]), (~positive).sum()),
                          _rate(np.sum(positive == success), len(success))))
        for label, group, what in (("analytic positive that failed", positive & ~success, kind),
                                   ("analytic negative that lifted", ~positive & success, verdict)):
            for value, n in Counter(what[group]).most_common():
                kinds.append((stage.name, label, value, n, f"{100 * n / max(1, int(group.sum())):.1f}%"))
    return [write_table(out, "stages", ["model", "analytic label scenes", "physical attempts",
                                        "labelling min (2 workers)", "collection min (2 workers)",
                                        "training min", "collection success (gripper)",
                                        f"hard negatives (failed, chooser score >= {spec.hard_score:g})",
                                        "random where the net chose none"], cost,
                        title=f"{spec.name}: what each model rests on and what it cost (the stages before it "
                              f"counted)")[0],
            write_table(out, "agreement", ["campaign", "executed grasps", "analytic positive (labeller: feasible)",
                                           "analytic positives that failed", "analytic negatives that lifted",
                                           "analytic verdict = gripper's label"], agreement,
                        title=f"{spec.name}: the labeller's verdict on the executed grasps")[0],
            write_table(out, "agreement_kinds", ["campaign", "disagreement", "failure kind / labeller's reason",
                                                 "grasps", "share"], kinds,
                        title=f"{spec.name}: where the labeller and the gripper disagree")[0]]


def _rate(k, n) -> str:
    return str(Rate(int(k), int(n))) if n else "-"


def _trials(folder: Path) -> tuple[dict[str, np.ndarray], str]:
    """A campaign's trials and the policy it chose them with."""
    with TrialStore.open(folder / DB_NAME, readonly=True) as store:
        return store.trials(), store.identity["policy"]


def _wall_minutes(folder: Path) -> float:
    with TrialStore.open(folder / DB_NAME, readonly=True) as store:
        return store.wall_seconds / 60
