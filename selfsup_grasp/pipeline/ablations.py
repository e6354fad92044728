"""The paper's tables, each from one declarative file; every cell is a cached, resumable run.

A table kind is one function registered in `TABLES`; every scene, seed and trial count comes
from its TOML (`experiments/ablations/`), the paper's figures and the column notes from
`experiments/ablations/paper_figures.toml`. A cell is a folder under `out/cells/`: a campaign,
a training run or an evaluation. One rule says a cell is done: its folder holds `cell.json`
with the key of the inputs that made it (a rerun with other inputs recomputes it; campaigns
and trainings resume from their own checkpoints meanwhile). Tables sharing an `out` share
their cells (stage 0, the test set, trained nets).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.config import ConfigError, from_dict, load_toml, to_dict
from selfsup_grasp.core.files import write_json_atomic
from selfsup_grasp.core.plotting import figure
from selfsup_grasp.core.resources import resolve
from selfsup_grasp.data.store import DB_NAME, TrialStore
from selfsup_grasp.data.testsets import TESTSET_FILE
from selfsup_grasp.evaluation.grasp_eval import ScoreReport, score_report, testset_samples
from selfsup_grasp.evaluation.stats import PairedComparison, Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learners.pinto_gupta.dataset import GraspSamples, load_samples
from selfsup_grasp.learners.pinto_gupta.train import TrainConfig, load_model, predict, train
from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign
from selfsup_grasp.pipeline.robot_tests import AttemptRecord, Episode, OracleBound
from selfsup_grasp.pipeline.stages import StagesSpec, StageSummary, run_stages
from selfsup_grasp.pipeline.testset import balanced_draw, build_testset

Table = Literal["methods", "data_size", "pretraining", "stages", "aggregation", "robot", "s4g_robot", "s4g_ablations"]
CELL_FILE = "cell.json"


@dataclass(frozen=True)
class S4GSettings:
    """The S4G tables' part of a table file (`[s4g]`): label sets, the net, the robot tests."""

    labels: str
    """Label-set TOML on training objects (amodal)."""
    scenes: int
    """Scenes labelled for the main net."""
    val: str
    """Held-out label-set TOML on novel objects (measured every epoch)."""
    val_scenes: int
    robot_seed: int
    robot_scenes: list[str] = field(default_factory=lambda: ["random_test1", "random_test5"])
    robot_trials: int = 200
    epochs: int = 20
    preset: str = "small"
    batch_size: int = 8
    options: str = ""
    """The S4G policy's options in the robot tests (e.g. 'top=10&beta=5')."""
    random: str = "random-pose"
    """The SE(3) random baseline's policy spec."""
    visible_labels: str | None = None
    """Table s4g_ablations: the visible-cloud labeller's TOML (same scenes and seed as `labels`)."""
    ablation_scenes: int = 300
    """Table s4g_ablations: scenes both label kinds train their nets on."""
    ablation_scene: str = "random_test5"
    ablation_trials: int = 200

    def need_visible(self) -> str:
        if self.visible_labels is None:
            raise ConfigError("table 's4g_ablations' needs 'visible_labels' in its [s4g] table")
        return self.visible_labels


@dataclass(frozen=True)
class AblationSpec:
    """One table (TOML in `experiments/ablations/`): what to compute, on which scenes and seeds."""

    table: Table
    variant: str
    """'small' (this laptop) or 'paper' (the paper's scale)."""
    stage0: str
    """Stage-0 campaign TOML."""
    testset: str
    """Novel-object campaign TOML for the test set."""
    stages: str | None = None
    """Stages TOML (tables methods, stages, aggregation)."""
    stage0_dir: str | None = None
    """An existing stage-0 campaign folder to reuse instead of out/cells/stage0."""
    testset_dir: str | None = None
    """An existing test-set folder to reuse instead of out/cells/testset."""
    test_size: int = 1000
    oracle_points: int = 300
    epochs: int = 12
    preset: str = "small"
    seed: int = 0
    """Seed of the nets, the test-set draw and the baselines' validation split."""
    input: str = "rgb"
    """What the nets read: 'rgb' (the paper's tables) or 'rgbd' (the height channel beside)."""
    data_sizes: list[int] | None = None
    """Table data_size: training-sample counts of the curve."""
    robot_trials: int = 50
    """Table robot: grasps per scene kind."""
    robot_scenes: list[str] | None = None
    """Table robot: the single-object scenes, novel then seen."""
    robot_seed: int | None = None
    """Table robot: first scene seed of the single-grasp tests."""
    clutter_scene: str | None = None
    clutter_seed: int | None = None
    clutter_runs: int = 5
    robot_paper: str = "rerank=1"
    """Table robot: the CNN policy's options as the paper chose (re-ranking)."""
    robot_ours: str | None = None
    """Table robot: our options beside it (e.g. 'rerank=1&smooth=0.5&avoid_failures=1')."""
    policy_trials: int = 0
    """Table stages: novel-object trials chosen by each stage's net (importance sampling on its
    prior, the same scenes for every stage), giving the policy's success and a second test set of
    the grasps the stage-0 net chooses. 0: skip."""
    stage_grasps: int = 0
    """Table stages: one grasp per single-novel-object scene by each stage's net (its best
    patch and angle), on the same seeds for every stage. 0: skip."""
    stage_grasps_scene: str | None = None
    stage_grasps_seed: int | None = None
    s4g: S4GSettings | None = None
    """Tables s4g_robot and s4g_ablations."""

    @classmethod
    def load(cls, path: str | Path) -> "AblationSpec":
        path = resolve("experiments", path)
        return from_dict(cls, load_toml(path), where=str(path))

    def need(self, name: str) -> Any:
        """A setting this table cannot do without (a clear error naming it when the file lacks it)."""
        value = getattr(self, name)
        if value is None:
            raise ConfigError(f"table {self.table!r} ({self.variant}) needs {name!r} in its file")
        return value


@dataclass(frozen=True)
class TestMetrics:
    """A model on the test set, with each point's right/wrong for paired comparisons."""

    accuracy: float
    interval: tuple[float, float]
    text: str
    n: int
    auc: float
    correct: list[int]
    oracle_best_angle: str | None = None

    @classmethod
    def of(cls, report: ScoreReport) -> "TestMetrics":
        oracle = str(report.oracle.net_best_angle) if report.oracle else None
        return cls(report.accuracy.value, report.accuracy.interval, str(report.accuracy), report.n, report.auc,
                   report.correct.astype(int).tolist(), oracle)


@dataclass
class TableResult:
    header: list[str]
    rows: list[tuple]
    plot: Callable[[Path], None] | None = None


class Cells:
    """The shared, cached building blocks of the tables."""

    def __init__(self, spec: AblationSpec, out: Path, progress: bool):
        self.spec, self.out, self.progress = spec, out, progress
        (out / "cells").mkdir(parents=True, exist_ok=True)

    def cached(self, folder: Path, key: dict[str, Any], compute: Callable[[], Any]) -> Any:
        """The one rule: `folder/cell.json` with this key is a done cell (its stored value is
        returned); otherwise `compute()` runs and its value is stored, atomically, with the key."""
        marker = folder / CELL_FILE
        if marker.is_file():
            done = json.loads(marker.read_text())
            if done.get("key") == key:
                return done["value"]
        value = compute()
        folder.mkdir(parents=True, exist_ok=True)
        write_json_atomic(marker, {"key": key, "value": value, "made": time.strftime("%Y-%m-%d %H:%M:%S")})
        return value

    def stage0(self) -> Path:
        if self.spec.stage0_dir:
            return Path(self.spec.stage0_dir)
        folder = self.out / "cells" / "stage0"
        campaign = CampaignSpec.load(self.spec.stage0)
        self.cached(folder, {"campaign": campaign.identity(), "trials": campaign.trials},
                    lambda: run_campaign(campaign, folder, progress=self.progress).total)
        return folder

    def testset(self) -> Path:
        if self.spec.testset_dir:
            return Path(self.spec.testset_dir)
        folder = self.out / "cells" / "testset"
        campaign = CampaignSpec.load(self.spec.testset)
        key = {"campaign": campaign.identity(), "size": self.spec.test_size, "oracle": self.spec.oracle_points,
               "seed": self.spec.seed}
        self.cached(folder, key, lambda: build_testset(campaign, folder, self.spec.test_size, self.spec.oracle_points,
                                                       self.spec.seed, progress=self.progress)["size"])
        return folder

    def cnn(self, name: str, data: list[Path], **options: Any) -> Path:
        """A trained model (cell `cnn_<name>`), resumed or reused."""
        folder = self.out / "cells" / (f"cnn_{name}" if self.spec.input == "rgb" else f"cnn_{name}_{self.spec.input}")
        config = TrainConfig(data=tuple(map(str, data)), out=str(folder), preset=self.spec.preset,
                             epochs=self.spec.epochs, seed=self.spec.seed, input=self.spec.input, **options)
        self.cached(folder, {"config": to_dict(config), "data": [_store_key(d) for d in data]},
                    lambda: train(config, progress=self.progress))
        return folder / "model.pt"

    def evaluate(self, model: Path) -> TestMetrics:
        """Test-set metrics of a model, cached beside it for this model file and this test set."""
        test = self.testset()
        key = {"model": _file_hash(model), "testset": _file_hash(test / TESTSET_FILE)}

        def compute() -> dict:
            net, meta = load_model(model)
            samples, _, oracle = testset_samples(test, meta["input"])
            scores = predict(net, samples, np.arange(len(samples)))
            return asdict(TestMetrics.of(score_report(scores, samples, oracle)))

        value = self.cached(model.parent / "testset_metrics", key, compute)
        return TestMetrics(**{**value, "interval": tuple(value["interval"])})

    def policy_campaign(self, k: int, model: Path) -> Path:
        """Novel-object trials chosen by `model`'s prior; every stage's on the same scenes."""
        test = CampaignSpec.load(self.spec.testset)
        campaign = replace(test, name=f"{test.name}_policy_stage{k}", trials=self.spec.policy_trials, stage=k,
                           seed=seeding.policy_test_seed(test.seed), policy="prior", model=str(model))
        folder = self.out / "cells" / "policy_test" / f"stage{k}"
        self.cached(folder, {"campaign": {**campaign.identity(), "model": _file_hash(model)},
                             "trials": campaign.trials},
                    lambda: run_campaign(campaign, folder, progress=self.progress).total)
        return folder

    def grasps(self, model: Path, scene: str, trials: int, seed: int, options: str = "") -> np.ndarray:
        """Outcomes of one grasp per scene draw by `model`'s CNN policy (with `options`; none:
        the best patch and angle), cached beside the model."""
        from selfsup_grasp.pipeline.robot_tests import grasp_outcomes
        from selfsup_grasp.policies.registry import make_policy

        key = {"model": _file_hash(model), "scene": scene, "trials": trials, "seed": seed, "options": options}
        name = f"grasps_{Path(scene).stem}_{seed}_{trials}" + (f"_{_short_hash(options)}" if options else "")
        return np.array(self.cached(model.parent / name, key, lambda: grasp_outcomes(
            scene, trials, seed, make_policy(f"cnn:{model}?{options}"), self.progress).astype(int).tolist()), bool)

    def random_grasps(self, scene: str, trials: int, seed: int) -> np.ndarray:
        """Outcomes of the random policy's grasps on the same scene draws."""
        from selfsup_grasp.pipeline.robot_tests import grasp_outcomes
        from selfsup_grasp.policies.registry import make_policy

        folder = self.out / "cells" / "random_grasps" / f"{Path(scene).stem}_{seed}_{trials}"
        return np.array(self.cached(folder, {"scene": scene, "trials": trials, "seed": seed}, lambda: grasp_outcomes(
            scene, trials, seed, make_policy("random"), self.progress).astype(int).tolist()), bool)

    def clutter(self, model: Path, options: str, scene: str, runs: int, seed: int) -> list[Episode]:
        """Clutter-removal episodes of `model`'s CNN policy with `options`, cached beside the model."""
        from selfsup_grasp.pipeline.robot_tests import clutter_removal
        from selfsup_grasp.policies.registry import make_policy

        key = {"model": _file_hash(model), "scene": scene, "runs": runs, "seed": seed, "options": options}
        folder = model.parent / f"clutter_{Path(scene).stem}_{seed}_{runs}_{_short_hash(options)}"
        value = self.cached(folder, key, lambda: [asdict(e) for e in clutter_removal(
            make_policy(f"cnn:{model}?{options}"), scene, runs, seed, progress=self.progress)])
        return [Episode(**{**e, "attempts": [AttemptRecord(**a) for a in e["attempts"]]}) for e in value]

    def oracle_bound(self, scene: str, episodes: int, seed: int) -> OracleBound:
        """What the dense oracle sweep lifts on these scene draws (cached)."""
        from selfsup_grasp.pipeline.robot_tests import oracle_bound

        folder = self.out / "cells" / "oracle_bound" / f"{Path(scene).stem}_{seed}_{episodes}"
        value = self.cached(folder, {"scene": scene, "episodes": episodes, "seed": seed},
                            lambda: asdict(oracle_bound(scene, episodes, seed, progress=self.progress)))
        return OracleBound(**value)

    def chosen_testset(self, campaign: Path) -> GraspSamples:
        """A balanced draw of a policy campaign's trials: a test set of the grasps a net chose."""
        samples = load_samples([campaign])
        return samples.subset(balanced_draw(samples.label > 0.5, seeding.CHOSEN_TESTSET.rng(self.spec.seed)))

    def s4g_labels(self, config: str, scenes: int) -> Path:
        """A label set (cell `s4g_labels/<name>`), labelled or resumed to `scenes` scenes."""
        from selfsup_grasp.pipeline.s4g_labels import LabelConfig, run_labels

        labels = replace(LabelConfig.load(config), scenes=scenes)
        folder = self.out / "cells" / "s4g_labels" / labels.name
        self.cached(folder, {"labels": labels.identity(), "scenes": scenes},
                    lambda: run_labels(labels, folder, progress=self.progress).total)
        return folder

    def s4g_net(self, name: str, labels: list[Path], val: Path, scenes: int) -> Path:
        """An S4G net trained on the first `scenes` scenes of label sets (cell `s4g_<name>`),
        resumed or reused."""
        from selfsup_grasp.learners.s4g.train import S4GTrainConfig
        from selfsup_grasp.learners.s4g.train import train as train_s4g

        s4g = self.spec.need("s4g")
        folder = self.out / "cells" / f"s4g_{name}"
        config = S4GTrainConfig(labels=tuple(map(str, labels)), val=str(val), out=str(folder), preset=s4g.preset,
                                epochs=s4g.epochs, batch_size=s4g.batch_size, seed=self.spec.seed, scenes=scenes)
        key = {"config": to_dict(config), "labels": [json.loads((f / CELL_FILE).read_text())["key"]["labels"]
                                                     for f in labels]}
        self.cached(folder, key, lambda: train_s4g(config, progress=self.progress))
        return folder / "model.pt"

    def policy_grasps(self, policy: str, model: Path | None, scene: str, trials: int, seed: int) -> np.ndarray:
        """Outcomes of one grasp per scene draw by any policy spec (`{model}` in it stands for
        `model`), cached under `cells/policy_grasps/`."""
        from selfsup_grasp.pipeline.robot_tests import grasp_outcomes
        from selfsup_grasp.policies.registry import make_policy

        spec = policy.format(model=model)
        key = {"policy": policy, "model": _file_hash(model) if model else None, "scene": scene, "trials": trials,
               "seed": seed}
        folder = self.out / "cells" / "policy_grasps" / f"{Path(scene).stem}_{seed}_{trials}_{_short_hash(repr(key))}"
        return np.array(self.cached(folder, key, lambda: grasp_outcomes(
            scene, trials, seed, make_policy(spec), self.progress).astype(int).tolist()), bool)

    def staged(self, aggregate: bool = True) -> list[StageSummary]:
        """The staged run (it resumes itself; each of its models is a cell of its own when evaluated)."""
        spec = StagesSpec.load(self.spec.need("stages"))
        spec = replace(spec, stage0=str(self.stage0()), aggregate=aggregate, preset=self.spec.preset)
        return run_stages(spec, self.out / "cells" / ("stages" if aggregate else "stages_no_aggregation"),
                          progress=self.progress)


# --- the tables ---------------------------------------------------------------------------------
TableFunction = Callable[[AblationSpec, Cells, dict[str, str]], TableResult]
TABLES: dict[str, TableFunction] = {}


def table(name: str) -> Callable[[TableFunction], TableFunction]:
    """Register a table kind under `name`."""
    def register(fn: TableFunction) -> TableFunction:
        TABLES[name] = fn
        return fn
    return register


@table("methods")
def methods_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """The baselines and the CNN on the same test set (the paper's Table 1)."""
    from selfsup_grasp.learners.pinto_gupta.baselines import heuristic_baseline, hog_baselines

    stage0, test_dir = cells.stage0(), cells.testset()
    test, _, _ = testset_samples(test_dir)
    results = [heuristic_baseline(test), *hog_baselines(load_samples([stage0]), test, spec.seed)[0]]
    rows = [(name, str(Rate(r.correct, r.n)), r.setting, paper[name])
            for name, r in zip(("heuristic", "HoG + kNN", "HoG + SVM"), results)]
    rows.append(("CNN stage 0", cells.evaluate(cells.cnn("stage0", [stage0])).text, spec.preset, paper["CNN stage 0"]))
    if spec.stages:
        last = cells.staged()[-1]
        rows.append((f"CNN after {last.stage} stage(s)", cells.evaluate(last.model).text, spec.preset,
                     paper["CNN after stages"]))
    return TableResult(["method", "test accuracy (ours)", "setting", "paper"], rows)


@table("data_size")
def data_size_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """Test accuracy against the amount of random training data."""
    stage0 = cells.stage0()
    points = [(n, cells.evaluate(cells.cnn(f"n{n}", [stage0], max_train=n))) for n in spec.need("data_sizes")]
    rows = [(n, m.text, paper["every size"]) for n, m in points]
    return TableResult(["training points", "test accuracy (ours)", "paper"], rows,
                       plot=lambda path: _plot_data_size(points, path))


@table("pretraining")
def pretraining_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """Scratch against our MOG-foreground pretraining proxy."""
    from selfsup_grasp.learners.pinto_gupta.pretrain import pretrain

    stage0 = cells.stage0()
    pre = cells.out / "cells" / "pretrain"

    def pretrained() -> str:
        pretrain([str(stage0)], str(pre), preset=spec.preset, seed=spec.seed)
        return str(pre / "model.pt")

    cells.cached(pre, {"data": _store_key(stage0), "preset": spec.preset, "seed": spec.seed}, pretrained)
    rows = [("scratch", cells.evaluate(cells.cnn("stage0", [stage0])).text, paper["scratch"]),
            ("our pretraining (MOG foreground)",
             cells.evaluate(cells.cnn("pretrained", [stage0], init_from=str(pre / "model.pt"))).text,
             paper["pretrained"])]
    return TableResult(["initialisation", "test accuracy (ours)", "paper"], rows)


@table("stages")
def stages_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """Each stage judged on points and scenes shared by all stages (paired)."""
    stages = cells.staged()
    first = cells.evaluate(stages[0].model)
    header = ["stage", "test accuracy (ours)", "vs stage 0 (paired)", "ROC AUC"]
    if spec.policy_trials:
        header += ["accuracy on grasps the stage-0 net chooses", "vs stage 0 (paired)",
                   "its prior's grasp success, novel objects"]
        chosen = cells.chosen_testset(cells.policy_campaign(0, stages[0].model))
        base = model_report(stages[0].model, chosen).correct
    if spec.stage_grasps:
        header += ["its best grasp, one novel object", "vs stage 0 (paired)"]
        scene, seed = spec.need("stage_grasps_scene"), spec.need("stage_grasps_seed")
        first_grasps = cells.grasps(stages[0].model, scene, spec.stage_grasps, seed)
    header += ["its campaign's success (chosen by stage k-1)", "hard negatives", "paper"]
    rows = []
    for s in stages:
        m = cells.evaluate(s.model)
        versus = str(PairedComparison.of(np.array(first.correct), np.array(m.correct))) if s.stage else "-"
        row = [s.stage, m.text, versus, f"{m.auc:.3f}"]
        if spec.policy_trials:
            report = model_report(s.model, chosen)
            row += [str(report.accuracy), str(PairedComparison.of(base, report.correct)) if s.stage else "-",
                    str(campaign_success(cells.policy_campaign(s.stage, s.model)))]
        if spec.stage_grasps:
            wins = cells.grasps(s.model, scene, spec.stage_grasps, seed)
            row += [str(Rate(int(wins.sum()), len(wins))),
                    str(PairedComparison.of(first_grasps, wins)) if s.stage else "-"]
        rows.append(tuple(row + [str(campaign_success(s.campaign)) if s.stage else "random",
                                 s.hard_negatives if s.stage else "-", paper.get(str(s.stage), "-")]))
    return TableResult(header, rows)


@table("aggregation")
def aggregation_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """The last stage trained on the aggregate against on its own stage's data."""
    with_agg, without = cells.staged(True)[-1], cells.staged(False)[-1]
    a, b = cells.evaluate(with_agg.model), cells.evaluate(without.model)
    rows = [("with aggregation", a.text, "-", paper["with aggregation"]),
            ("without (current stage only)", b.text,
             str(PairedComparison.of(np.array(a.correct), np.array(b.correct))), paper["without (current stage only)"])]
    return TableResult(["training data", "test accuracy (ours)", "vs with aggregation (paired)", "paper"], rows)


@table("robot")
def robot_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """The stage-0 net in the env: the paper's choice (re-ranked) against ours (its options in
    the file), paired on the same scenes, random beside, and what a dense oracle sweep can lift;
    then clutter removal."""
    model = cells.cnn("stage0", [cells.stage0()])
    options = (spec.robot_paper, spec.need("robot_ours"))
    seed, trials = spec.need("robot_seed"), spec.robot_trials
    header = ["robot test", f"paper's choice ({options[0]})", f"ours ({options[1]})", "ours vs paper's (paired)",
              "random", "oracle sweep: objects it lifts", "paper"]
    rows = []
    for scene in spec.need("robot_scenes"):
        a, b = (cells.grasps(model, scene, trials, seed, o) for o in options)
        bound = cells.oracle_bound(scene, trials, seed)
        rows.append((f"{scene}: one grasp per scene, {trials} scenes", _rate(a), _rate(b),
                     str(PairedComparison.of(a, b)), _rate(cells.random_grasps(scene, trials, seed)),
                     str(Rate(bound.liftable, bound.objects)), paper.get(scene, "-")))
    clutter, clutter_seed = spec.need("clutter_scene"), spec.need("clutter_seed")
    runs = [cells.clutter(model, o, clutter, spec.clutter_runs, clutter_seed) for o in options]
    bound = cells.oracle_bound(clutter, spec.clutter_runs, clutter_seed)
    cleared = [np.array([e.end == "cleared" for e in episodes]) for episodes in runs]
    rows.append((f"{clutter}: tables cleared, {spec.clutter_runs} runs", *(_rate(c) for c in cleared),
                 str(PairedComparison.of(*cleared)), "-", "-", paper["clutter"]))
    figures = [clutter_figures(episodes) for episodes in runs]
    liftable = f"{Rate(bound.liftable, bound.objects)} at the start"
    for name in figures[0]:
        upper = liftable if name.startswith("objects removed") else "-"
        rows.append((f"{clutter}: {name}", figures[0][name], figures[1][name], "-", "-", upper, "-"))
    return TableResult(header, rows)


def _s4g_main(spec: AblationSpec, cells: Cells) -> tuple[S4GSettings, Path, Path]:
    s4g = spec.need("s4g")
    val = cells.s4g_labels(s4g.val, s4g.val_scenes)
    labels = cells.s4g_labels(s4g.labels, s4g.scenes)
    return s4g, cells.s4g_net(f"amodal_{s4g.scenes}", [labels], val, s4g.scenes), val


def _s4g_spec(options: str) -> str:
    return "s4g:{model}" + (f"?{options}" if options else "")


@table("s4g_robot")
def s4g_robot_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """S4G against the random SE(3) policy and the stage-0 CNN, one grasp per novel-object scene,
    the same scene draws for all (paired); the S4G net's held-out label metrics below."""
    s4g, model, val = _s4g_main(spec, cells)
    cnn = cells.cnn("stage0", [cells.stage0()])
    header = ["robot test", "S4G", "random SE(3)", "CNN stage 0", "S4G vs random SE(3) (paired)",
              "S4G vs CNN stage 0 (paired)", "paper"]
    rows = []
    for scene in s4g.robot_scenes:
        a = cells.policy_grasps(_s4g_spec(s4g.options), model, scene, s4g.robot_trials, s4g.robot_seed)
        r = cells.policy_grasps(s4g.random, None, scene, s4g.robot_trials, s4g.robot_seed)
        c = cells.policy_grasps("cnn:{model}?" + spec.robot_paper, cnn, scene, s4g.robot_trials, s4g.robot_seed)
        rows.append((f"{scene}: one grasp per scene, {s4g.robot_trials} scenes", _rate(a), _rate(r), _rate(c),
                     str(PairedComparison.of(r, a)), str(PairedComparison.of(c, a)), paper.get(scene, "-")))
    metrics = cells.cached(model.parent / "heldout", {"model": _file_hash(model), "val": str(val)},
                           lambda: _s4g_heldout(model, val, spec.seed))
    rows.append((f"S4G net on held-out novel-object labels ({s4g.val_scenes} scenes)",
                 f"score class {100 * metrics['class_accuracy']:.1f}%, feasible-or-not "
                 f"{100 * metrics['feasible_accuracy']:.1f}% (positives {100 * metrics['positive_share']:.1f}%), "
                 f"rotation {metrics['rotation_error_deg']:.1f} deg, translation "
                 f"{metrics['translation_error_mm']:.1f} mm (medians on positives)", "-", "-", "-", "-",
                 paper.get("heldout", "-")))
    return TableResult(header, rows)


def _s4g_heldout(model: Path, val: Path, seed: int) -> dict[str, float]:
    from selfsup_grasp.learners.s4g.train import evaluate, load_clouds
    from selfsup_grasp.learners.s4g.train import load_model as load_s4g

    net, _ = load_s4g(model)
    return evaluate(net, load_clouds([str(val)], net.preset.name))


@table("s4g_ablations")
def s4g_ablations_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """S4G's choices, one at a time: amodal against visible-cloud labels (two nets on the same
    scenes), NMS, and near-vertical approaches only; one grasp per novel-object scene, paired."""
    s4g, model, val = _s4g_main(spec, cells)
    scene, trials, seed = s4g.ablation_scene, s4g.ablation_trials, s4g.robot_seed
    n = s4g.ablation_scenes
    amodal = cells.s4g_net(f"amodal_{n}", [cells.s4g_labels(s4g.labels, max(n, s4g.scenes))], val, n)
    visible = cells.s4g_net(f"visible_{n}", [cells.s4g_labels(s4g.need_visible(), n)], val, n)
    policy = _s4g_spec(s4g.options)
    with_amodal = cells.policy_grasps(policy, amodal, scene, trials, seed)
    with_visible = cells.policy_grasps(policy, visible, scene, trials, seed)
    full = cells.policy_grasps(policy, model, scene, trials, seed)
    options = [o for o in (s4g.options,) if o]
    no_nms = cells.policy_grasps(_s4g_spec("&".join([*options, "nms=0"])), model, scene, trials, seed)
    vertical = cells.policy_grasps(_s4g_spec("&".join([*options, "max_tilt=15"])), model, scene, trials, seed)
    rows = [
        (f"amodal labels (complete scene), {n} scenes", _rate(with_amodal), "-", paper.get("amodal", "-")),
        (f"labels from the visible cloud only, {n} scenes", _rate(with_visible),
         str(PairedComparison.of(with_amodal, with_visible)), paper.get("visible", "-")),
        (f"S4G, {s4g.scenes} scenes: NMS, full SE(3)", _rate(full), "-", "-"),
        (f"S4G, {s4g.scenes} scenes: without NMS (top collision-free grasps)", _rate(no_nms),
         str(PairedComparison.of(full, no_nms)), "-"),
        (f"S4G, {s4g.scenes} scenes: near-vertical approaches only (<= 15 deg)", _rate(vertical),
         str(PairedComparison.of(full, vertical)), paper.get("vertical", "-")),
    ]
    return TableResult([f"variant ({scene}, one grasp per scene, {trials} scenes)", "success",
                        "vs its reference: amodal / NMS, full SE(3) (paired)", "paper"], rows)


def clutter_figures(episodes: list) -> dict[str, str]:
    """Completion, grasp success, attempts to clear, how runs ended, objects lost, over runs."""
    attempts = [len(e.executed) for e in episodes if e.end == "cleared"]
    ends = sorted({e.end for e in episodes})
    return {
        "objects removed (completion)": str(Rate(sum(e.removed for e in episodes), sum(e.objects for e in episodes))),
        "grasp success (successes / attempts)": str(Rate(sum(e.successes for e in episodes),
                                                         sum(len(e.executed) for e in episodes))),
        "mean attempts to clear": f"{np.mean(attempts):.1f}" if attempts else "-",
        "runs ended by": ", ".join(f"{end}: {sum(e.end == end for e in episodes)}" for end in ends),
        "objects fallen off / left out of reach": f"{sum(e.fell_off for e in episodes)} / "
                                                  f"{sum(e.out_of_reach for e in episodes)}",
    }


def _rate(outcomes: np.ndarray) -> str:
    return str(Rate(int(np.sum(outcomes)), len(outcomes)))


def paper_figures() -> dict[str, dict[str, Any]]:
    """The paper's figures and the column notes of every table kind (`paper_figures.toml`)."""
    return load_toml(resolve("experiments", "ablations/paper_figures"))


def run_table(spec: AblationSpec, out: str | Path, progress: bool = True,
              command: str = "selfsup-grasp ablate") -> tuple[list[str], list[tuple]]:
    """Compute (or reuse) every cell of the table (under `out/cells/`); write its table.md/.csv,
    report.md and plot.png under `out/<table>/`."""
    out = Path(out)
    figures = paper_figures()[spec.table]
    result = TABLES[spec.table](spec, Cells(spec, out, progress), figures["paper"])
    folder = out / (spec.table if spec.input == "rgb" else f"{spec.table}_{spec.input}")
    title = f"{spec.table} ({spec.variant}{', ' + spec.input.upper() if spec.input != 'rgb' else ''})"
    write_table(folder, "table", result.header, result.rows, title=title)
    if result.plot:
        result.plot(folder / "plot.png")
    (folder / "report.md").write_text(
        f"# {title}\n\nMade {time.strftime('%Y-%m-%d %H:%M')} by `{command}`.\n{figures['notes']}\n\n"
        + (folder / "table.md").read_text().split("\n", 2)[2])
    return result.header, result.rows


def model_report(model: Path, samples: GraspSamples, oracle: dict[int, np.ndarray] | None = None) -> ScoreReport:
    """`score_report` of a model file on test samples."""
    net, _ = load_model(model)
    return score_report(predict(net, samples, np.arange(len(samples))), samples, oracle or {})


def campaign_success(folder: Path) -> Rate:
    """Gripper-sensed successes among a campaign's valid trials."""
    with TrialStore.open(folder / DB_NAME, readonly=True) as store:
        return Rate(store.count("valid = 1 AND success = 1"), store.count("valid = 1"))


def _short_hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def _file_hash(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _store_key(folder: Path) -> dict[str, Any]:
    """What a campaign store holds: its identity and its trial count."""
    with TrialStore.open(Path(folder) / DB_NAME, readonly=True) as store:
        return {"identity": store.identity, "trials": store.count()}


def _plot_data_size(points: list[tuple[int, TestMetrics]], path: Path) -> None:
    sizes = [n for n, _ in points]
    values = np.array([100 * m.accuracy for _, m in points])
    bounds = np.array([[100 * m.interval[0], 100 * m.interval[1]] for _, m in points])
    with figure(path, figsize=(5, 3.5)) as (fig, ax):
        ax.errorbar(sizes, values, yerr=[values - bounds[:, 0], bounds[:, 1] - values], fmt="o-", capsize=3)
        ax.set_xscale("log")
        ax.set_xlabel("training points")
        ax.set_ylabel("test accuracy (%)")
        ax.set_title("accuracy against training data")

