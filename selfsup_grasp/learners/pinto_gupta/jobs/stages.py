"""Multi-stage learning (section 3.D): stage 0 random, stage k chosen by the stage k-1 net.

Stage k's campaign draws each trial from the k-1 net's 800 x 18 prior (importance sampling),
so its failures are the hard negatives. Training on the aggregate D_k = {D_(k-1), Gamma d_k}:
the data of stages 1..k are weighted Gamma in the loss (weights, not repetition), stage 0 weight
1, fine-tuned from the k-1 net; without aggregation stage k trains on d_k alone. A stage on
several scenes (the pile and packed families) splits its trials evenly over them, a campaign each.
Every step is resumable: a finished campaign or model is reused, a partial one continued.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from selfsup_grasp.core import seeding
from selfsup_grasp.core.config import ConfigError, added
from selfsup_grasp.core.resources import load_experiment
from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.learners.pinto_gupta.train import TrainConfig, load_model, train
from selfsup_grasp.perception.roi import RoiSettings
from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign
from selfsup_grasp.pipeline.workers import Pool


@dataclass(frozen=True)
class StagesSpec:
    """A staged run (TOML in `experiments/`)."""

    name: str
    scene: str | list[str]
    """The training scene of every stage, or several (each stage's trials split evenly over them)."""
    trials: list[int]
    """Trials of stage 0, 1, ... (its length is the number of stages)."""
    epochs: list[int]
    """Training epochs of each stage (stage k > 0 fine-tunes)."""
    trials_per_scene: int = 10
    seed: int = 0
    gamma: float = 3.0
    aggregate: bool = True
    preset: str = "small"
    stage0: str | list[str] | None = None
    """An existing stage-0 campaign folder (or several: one per family) to reuse instead of collecting."""
    stage_scenes: list[str | list[str]] | None = None
    """A scene (or scenes) per stage (e.g. new training objects in later stages); default: `scene`."""
    roi: RoiSettings = field(default_factory=RoiSettings)
    stage0_model: str | None = added(None)
    """A model already trained on exactly the `stage0` campaigns (e.g. by `pinto-gupta train`):
    stage 1 starts from it instead of training stage 0 again."""

    def __post_init__(self) -> None:
        if self.stage0_model and not self.stage0:
            raise ValueError(f"stage0_model {self.stage0_model!r} needs the stage0 campaigns it was trained on")
        if not self.trials or len(self.trials) != len(self.epochs):
            raise ValueError(f"trials and epochs need one entry per stage, got {self.trials} and {self.epochs}")
        if self.stage_scenes is not None and len(self.stage_scenes) != len(self.trials):
            raise ValueError(f"stage_scenes needs one scene per stage ({len(self.trials)}), got {self.stage_scenes}")
        if self.gamma <= 0:
            raise ValueError(f"gamma must be > 0, got {self.gamma}")

    @classmethod
    def load(cls, path: str | Path) -> "StagesSpec":
        return load_experiment(cls, path)

    def scenes_of(self, stage: int) -> list[str]:
        scenes = self.stage_scenes[stage] if self.stage_scenes else self.scene
        return [scenes] if isinstance(scenes, str) else list(scenes)

    def stage0_folders(self) -> list[Path]:
        return [Path(self.stage0)] if isinstance(self.stage0, str) else [Path(f) for f in self.stage0 or ()]


PRIOR_SAMPLES = 800
"""(patch, angle) pairs a stage-k trial draws from the net's prior (the paper's 800 x 18)."""


def prior_policy(model: str | Path, samples: int = PRIOR_SAMPLES) -> str:
    """The policy spec of a stage-k trial: importance sampling on the k-1 net's prior."""
    return f"cnn-prior:{model}?samples={samples}"


def stage_campaigns(spec: StagesSpec, k: int, model: str | None) -> dict[str, CampaignSpec]:
    """Stage k's campaigns by folder name: `campaign` on one scene, `campaign_<scene>` on each of
    several (the stage's trials split evenly, the first scenes taking the remainder)."""
    scenes = spec.scenes_of(k)
    share, remainder = divmod(spec.trials[k], len(scenes))
    campaigns = {}
    for i, scene in enumerate(scenes):
        suffix = "" if len(scenes) == 1 else f"_{Path(scene).stem}"
        campaigns[f"campaign{suffix}"] = CampaignSpec(
            name=f"{spec.name}_stage{k}{suffix}", scene=scene, trials=share + (i < remainder),
            trials_per_scene=spec.trials_per_scene, seed=seeding.stage_seed(spec.seed, k), stage=k,
            policy=prior_policy(model) if model else "random", roi=spec.roi)
    return campaigns


def stage_counts(folders: list[Path], threshold: float = 0.5) -> tuple[int, int, int]:
    """(failed trials the chooser scored above `threshold`, successes, valid trials) of campaigns."""
    counts = []
    for folder in folders:
        with TrialStore.open(folder / DB_NAME, readonly=True) as store:
            counts.append([store.count(f"valid = 1 AND success = 0 AND prior_score > {threshold}"),
                           store.count("valid = 1 AND success = 1"), store.count("valid = 1")])
    hard, successes, valid = (sum(c) for c in zip(*counts))
    return hard, successes, valid


@dataclass(frozen=True)
class StageSummary:
    """What one stage made: its campaigns, its model and the figures of both."""

    stage: int
    campaigns: tuple[Path, ...]
    model: Path
    hard_negatives: int
    successes: int
    """Gripper-sensed successes among the stage's valid trials."""
    valid_trials: int
    val_balanced_accuracy: float
    """The model's class-balanced accuracy on its validation scenes (last epoch)."""


def run_stages(spec: StagesSpec, out: str | Path, progress: bool = True, pool: Pool | int = 1) -> list[StageSummary]:
    """All stages into `out/stage<k>/{campaign*,model}`, the trials on `pool`; one summary per stage."""
    out = Path(out)
    for k in range(len(spec.trials)):
        for campaign in stage_campaigns(spec, k, None).values():
            objects = campaign.scene_spec().objects
            if objects.source == "random_urdfs" and objects.split == "test":
                raise ConfigError(f"staged run {spec.name!r}: stage {k}'s scene {campaign.scene!r} draws the novel "
                                  f"test objects; stages train on training objects only")
    summaries, model, data = [], None, []  # data: (campaign folder, its stage) of every stage so far
    for k in range(len(spec.trials)):
        stage_dir = out / f"stage{k}"
        if k == 0 and spec.stage0:
            folders = spec.stage0_folders()
            for folder in folders:
                if not (folder / DB_NAME).is_file():
                    raise ConfigError(f"stage0 {folder}: no campaign store there")
        else:
            folders = []
            for name, campaign in stage_campaigns(spec, k, model).items():
                run_campaign(campaign, stage_dir / name, progress=progress, pool=pool)
                folders.append(stage_dir / name)
        data += [(folder, k) for folder in folders]
        used = data if spec.aggregate else [(folder, k) for folder in folders]
        if k == 0 and spec.stage0_model:
            model, accuracy = spec.stage0_model, _trained_stage0(spec.stage0_model, folders)
        else:
            config = TrainConfig(data=tuple(str(folder) for folder, _ in used), out=str(stage_dir / "model"),
                                 data_weights=tuple(1.0 if stage == 0 or not spec.aggregate else spec.gamma
                                                    for _, stage in used),
                                 preset=spec.preset, epochs=spec.epochs[k], seed=spec.seed, init_from=model)
            metrics = train(config, progress=progress)
            model, accuracy = str(stage_dir / "model" / "model.pt"), metrics.get("val_balanced_accuracy", math.nan)
        hard, successes, valid = stage_counts(folders)
        summaries.append(StageSummary(k, tuple(folders), Path(model), hard, successes, valid, float(accuracy)))
    return summaries


def _trained_stage0(model: str, folders: list[Path]) -> float:
    """The given stage-0 model's validation balanced accuracy (its saved epoch), once it is known
    to be trained on exactly the stage-0 campaigns."""
    meta = load_model(model)[1]
    trained_on = [Path(folder) for folder in meta.get("trained_on", [])]
    if [f.resolve() for f in trained_on] != [f.resolve() for f in folders]:
        raise ConfigError(f"stage0_model {model}: trained on {[str(f) for f in trained_on]}, not on the stage0 "
                          f"campaigns {[str(f) for f in folders]}")
    return meta.get("val", {}).get("balanced_accuracy", math.nan)
