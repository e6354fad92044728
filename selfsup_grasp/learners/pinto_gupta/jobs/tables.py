"""The Pinto-Gupta tables (the paper's Tables 1-4, the stages, the robot tests) and their cells:
the stage-0 campaign, the test set, trained CNNs and their test metrics, the CNN's grasps."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.config import to_dict
from selfsup_grasp.core.files import content_hash, short_hash
from selfsup_grasp.core.plotting import figure
from selfsup_grasp.data.testsets import TESTSET_FILE
from selfsup_grasp.evaluation.stats import PairedComparison, Rate
from selfsup_grasp.learners.pinto_gupta import streams
from selfsup_grasp.learners.pinto_gupta.dataset import GraspSamples, load_samples, split_by_scene
from selfsup_grasp.learners.pinto_gupta.evaluate import ScoreReport, score_model, testset_samples
from selfsup_grasp.learners.pinto_gupta.jobs.sections import CnnSettings, DataSizeSettings, HeadsSettings, RobotSettings
from selfsup_grasp.learners.pinto_gupta.jobs.stages import StagesSpec, StageSummary, prior_policy, run_stages
from selfsup_grasp.learners.pinto_gupta.jobs.testset import balanced_draw, build_testset
from selfsup_grasp.learners.pinto_gupta.train import TrainConfig, train
from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign
from selfsup_grasp.pipeline.cells import scene_key
from selfsup_grasp.pipeline.robot_tests import AttemptRecord, Episode
from selfsup_grasp.pipeline.tables import (
    AblationSpec,
    Cells,
    TableResult,
    campaign_success,
    clutter_figures,
    model_cell,
    rate_text,
    store_key,
    table,
)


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


def cnn(cells: Cells) -> CnnSettings:
    """The table file's `[cnn]` section (its defaults where the file has none)."""
    return cells.spec.section("cnn")


def stage0_campaign(cells: Cells) -> Path:
    if cnn(cells).stage0_dir:
        return Path(cnn(cells).stage0_dir)
    folder = cells.out / "cells" / "stage0"
    campaign = CampaignSpec.load(cnn(cells).need("stage0", cells.spec.table))
    cells.cached(folder, {"campaign": campaign.identity(), "trials": campaign.trials},
                lambda: run_campaign(campaign, folder, progress=cells.progress, pool=cells.pool).total)
    return folder


def testset_folder(cells: Cells) -> Path:
    if cnn(cells).testset_dir:
        return Path(cnn(cells).testset_dir)
    folder = cells.out / "cells" / "testset"
    campaign = CampaignSpec.load(cnn(cells).need("testset", cells.spec.table))
    key = {"campaign": campaign.identity(), "size": cnn(cells).test_size, "oracle": cnn(cells).oracle_points,
           "seed": cells.spec.seed}
    cells.cached(folder, key, lambda: build_testset(campaign, folder, cnn(cells).test_size, cnn(cells).oracle_points,
                                                   cells.spec.seed, progress=cells.progress,
                                                   pool=cells.pool)["size"])
    return folder


def cnn_model(cells: Cells, name: str, data: list[Path], **options: Any) -> Path:
    """A trained model (cell `cnn_<name>`), resumed or reused."""
    folder = cells.out / "cells" / (f"cnn_{name}" if cnn(cells).input == "rgb" else f"cnn_{name}_{cnn(cells).input}")
    config = TrainConfig(data=tuple(map(str, data)), out=str(folder), preset=cnn(cells).preset,
                         epochs=cnn(cells).epochs, seed=cells.spec.seed, input=cnn(cells).input, **options)
    cells.cached(folder, {"config": to_dict(config), "data": [store_key(d) for d in data]},
                lambda: train(config, progress=cells.progress))
    return folder / "model.pt"


@model_cell("cnn-stage0")
def stage0_cnn(cells: Cells) -> Path:
    """The CNN trained on the stage-0 campaign: this learner's baseline for other learners' tables."""
    return cnn_model(cells, "stage0", [stage0_campaign(cells)])


def test_metrics(cells: Cells, model: Path) -> TestMetrics:
    """Test-set metrics of a model, cached beside it for this model file and this test set."""
    test = testset_folder(cells)
    key = {"model": content_hash(model), "testset": content_hash(test / TESTSET_FILE)}

    value = cells.cached(model.parent / "testset_metrics", key,
                         lambda: asdict(TestMetrics.of(score_model(model, test)[0])))
    return TestMetrics(**{**value, "interval": tuple(value["interval"])})


def policy_campaign(cells: Cells, k: int, model: Path) -> Path:
    """Novel-object trials chosen by `model`'s prior; every stage's on the same scenes."""
    test = CampaignSpec.load(cnn(cells).need("testset", cells.spec.table))
    trials = cells.spec.section("stage_tests").policy_trials
    campaign = replace(test, name=f"{test.name}_policy_stage{k}", trials=trials, stage=k,
                       seed=seeding.policy_test_seed(test.seed), policy=prior_policy(model))
    folder = cells.out / "cells" / "policy_test" / f"stage{k}"
    # keyed by the model's content, not its path: the key's layout from before the chooser was a spec
    key = {**campaign.identity(), "policy": "prior", "model": content_hash(model)}
    cells.cached(folder, {"campaign": key, "trials": campaign.trials},
                lambda: run_campaign(campaign, folder, progress=cells.progress, pool=cells.pool).total)
    return folder


def cnn_grasps(cells: Cells, model: Path, scene: str, trials: int, seed: int, options: str = "") -> np.ndarray:
    """Outcomes of one grasp per scene draw by `model`'s CNN policy (with `options`; none:
    the best patch and angle), cached beside the model."""
    from selfsup_grasp.pipeline.robot_tests import grasp_outcomes

    key = {"model": content_hash(model), **scene_key(scene), "trials": trials, "seed": seed, "options": options}
    name = f"grasps_{Path(scene).stem}_{seed}_{trials}" + (f"_{short_hash(options)}" if options else "")
    return np.array(cells.cached(model.parent / name, key, lambda: grasp_outcomes(
        scene, trials, seed, f"cnn:{model}?{options}", cells.progress, cells.pool).astype(int).tolist()), bool)


def cnn_clutter(cells: Cells, model: Path, options: str, scene: str, runs: int, seed: int) -> list[Episode]:
    """Clutter-removal episodes of `model`'s CNN policy with `options`, cached beside the model."""
    from selfsup_grasp.pipeline.robot_tests import clutter_removal

    key = {"model": content_hash(model), **scene_key(scene), "runs": runs, "seed": seed, "options": options}
    folder = model.parent / f"clutter_{Path(scene).stem}_{seed}_{runs}_{short_hash(options)}"
    value = cells.cached(folder, key, lambda: [asdict(e) for e in clutter_removal(
        f"cnn:{model}?{options}", scene, runs, seed, progress=cells.progress, pool=cells.pool)])
    return [Episode(**{**e, "attempts": [AttemptRecord(**a) for a in e["attempts"]]}) for e in value]


def chosen_testset(cells: Cells, campaign: Path) -> GraspSamples:
    """A balanced draw of a policy campaign's trials: a test set of the grasps a net chose."""
    samples = load_samples([campaign])
    return samples.subset(balanced_draw(samples.label > 0.5, streams.CHOSEN_TESTSET.rng(cells.spec.seed)))


def staged_run(cells: Cells, aggregate: bool = True) -> list[StageSummary]:
    """The staged run (it resumes itself; each of its models is a cell of its own when evaluated)."""
    spec = StagesSpec.load(cnn(cells).need("stages", cells.spec.table))
    spec = replace(spec, stage0=str(stage0_campaign(cells)), aggregate=aggregate, preset=cnn(cells).preset)
    return run_stages(spec, cells.out / "cells" / ("stages" if aggregate else "stages_no_aggregation"),
                      progress=cells.progress, pool=cells.pool)


@table("methods")
def methods_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """The baselines and the CNN on the same test set (the paper's Table 1)."""
    from selfsup_grasp.learners.pinto_gupta.baselines import heuristic_baseline, hog_baselines

    stage0, test_dir = stage0_campaign(cells), testset_folder(cells)
    test, _, _ = testset_samples(test_dir)
    results = [heuristic_baseline(test), *hog_baselines(load_samples([stage0]), test, spec.seed)[0]]
    rows = [(name, str(Rate(r.correct, r.n)), r.setting, paper[name])
            for name, r in zip(("heuristic", "HoG + kNN", "HoG + SVM"), results)]
    cnn0 = test_metrics(cells, cnn_model(cells, "stage0", [stage0]))
    rows.append(("CNN stage 0", cnn0.text, cnn(cells).preset, paper["CNN stage 0"]))
    if cnn(cells).shared_head:
        shared = test_metrics(cells, cnn_model(cells, "shared", [stage0], heads="shared"))
        rows.append(("CNN stage 0, one shared head", shared.text, cnn(cells).preset, "-"))
    if cnn(cells).stages:
        last = staged_run(cells)[-1]
        rows.append((f"CNN after {last.stage} stage(s)", test_metrics(cells, last.model).text, cnn(cells).preset,
                     paper["CNN after stages"]))
    return TableResult(["method", "test accuracy (ours)", "setting", "paper"], rows)


@table("data_size")
def data_size_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """Test accuracy against the amount of random training data."""
    data_size: DataSizeSettings = spec.need("data_size")
    stage0, sizes = stage0_campaign(cells), data_size.sizes
    curves = {"18 heads": [(n, test_metrics(cells, cnn_model(cells, f"n{n}", [stage0], max_train=n))) for n in sizes]}
    if cnn(cells).shared_head:
        curves["shared head"] = [(n, test_metrics(cells, cnn_model(cells, f"shared_n{n}", [stage0], max_train=n,
                                                                     heads="shared"))) for n in sizes]
    columns = [f"test accuracy, {name}" if cnn(cells).shared_head else "test accuracy (ours)" for name in curves]
    rows = [(n, *(points[i][1].text for points in curves.values()), paper["every size"])
            for i, n in enumerate(sizes)]
    return TableResult(["training points", *columns, "paper"], rows, plot=lambda path: _plot_curves(curves, path))


@table("pretraining")
def pretraining_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """Scratch against our MOG-foreground pretraining proxy."""
    from selfsup_grasp.learners.pinto_gupta.pretrain import pretrain

    stage0 = stage0_campaign(cells)
    pre = cells.out / "cells" / "pretrain"

    def pretrained() -> str:
        pretrain([str(stage0)], str(pre), preset=cnn(cells).preset, seed=spec.seed)
        return str(pre / "model.pt")

    cells.cached(pre, {"data": store_key(stage0), "preset": cnn(cells).preset, "seed": spec.seed}, pretrained)
    rows = [("scratch", test_metrics(cells, cnn_model(cells, "stage0", [stage0])).text, paper["scratch"]),
            ("our pretraining (MOG foreground)",
             test_metrics(cells, cnn_model(cells, "pretrained", [stage0], init_from=str(pre / "model.pt"))).text,
             paper["pretrained"])]
    return TableResult(["initialisation", "test accuracy (ours)", "paper"], rows)


@table("stages")
def stages_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """Each stage judged on points and scenes shared by all stages (paired)."""
    stages, tests = staged_run(cells), spec.section("stage_tests")
    first = test_metrics(cells, stages[0].model)
    header = ["stage", "test accuracy (ours)", "vs stage 0 (paired)", "ROC AUC"]
    if tests.policy_trials:
        header += ["accuracy on grasps the stage-0 net chooses", "vs stage 0 (paired)",
                   "its prior's grasp success, novel objects"]
        chosen = chosen_testset(cells, policy_campaign(cells, 0, stages[0].model))
        base = score_model(stages[0].model, chosen)[0].correct
    if tests.grasps:
        header += ["its best grasp, one novel object", "vs stage 0 (paired)"]
        scene, seed = tests.need("grasps_scene"), tests.need("grasps_seed")
        first_grasps = cnn_grasps(cells, stages[0].model, scene, tests.grasps, seed)
    header += ["its campaign's success (chosen by stage k-1)", "hard negatives", "paper"]
    rows = []
    for s in stages:
        m = test_metrics(cells, s.model)
        versus = str(PairedComparison.of(np.array(first.correct), np.array(m.correct))) if s.stage else "-"
        row = [s.stage, m.text, versus, f"{m.auc:.3f}"]
        if tests.policy_trials:
            report = score_model(s.model, chosen)[0]
            row += [str(report.accuracy), str(PairedComparison.of(base, report.correct)) if s.stage else "-",
                    str(campaign_success(policy_campaign(cells, s.stage, s.model)))]
        if tests.grasps:
            wins = cnn_grasps(cells, s.model, scene, tests.grasps, seed)
            row += [str(Rate(int(wins.sum()), len(wins))),
                    str(PairedComparison.of(first_grasps, wins)) if s.stage else "-"]
        rows.append(tuple(row + [str(Rate(s.successes, s.valid_trials)) if s.stage else "random",
                                 s.hard_negatives if s.stage else "-", paper.get(str(s.stage), "-")]))
    return TableResult(header, rows)


@table("aggregation")
def aggregation_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """The last stage trained on the aggregate against on its own stage's data."""
    with_agg, without = staged_run(cells, True)[-1], staged_run(cells, False)[-1]
    a, b = test_metrics(cells, with_agg.model), test_metrics(cells, without.model)
    rows = [("with aggregation", a.text, "-", paper["with aggregation"]),
            ("without (current stage only)", b.text,
             str(PairedComparison.of(np.array(a.correct), np.array(b.correct))), paper["without (current stage only)"])]
    return TableResult(["training data", "test accuracy (ours)", "vs with aggregation (paired)", "paper"], rows)


@table("robot")
def robot_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """The stage-0 net in the env: the paper's choice (re-ranked) against ours (its options in
    the file), paired on the same scenes, random beside, and what a dense oracle sweep can lift;
    then clutter removal. With `shared_head`, the shared-head net by our options beside."""
    stage0 = stage0_campaign(cells)
    models = [cnn_model(cells, "stage0", [stage0])] * 2
    robot: RobotSettings = spec.need("robot")
    options = [robot.paper, robot.ours]
    header = ["robot test", f"paper's choice ({options[0]})", f"ours ({options[1]})", "ours vs paper's (paired)"]
    if cnn(cells).shared_head:
        models.append(cnn_model(cells, "shared", [stage0], heads="shared"))
        options.append(robot.ours)
        header += [f"shared head, ours ({robot.ours})", "shared vs 18 heads, ours (paired)"]
    header += ["random", "oracle sweep: objects it lifts", "paper"]
    seed, trials = robot.seed, robot.trials

    def middle(texts: list[str], outcomes: list[np.ndarray] | None = None) -> list[str]:
        """The 18 heads by the paper's and our options and their pair; then the shared head and its
        pair against the 18 heads by ours ('-' for pairs without `outcomes`)."""
        def pair(a: int, b: int) -> str:
            return "-" if outcomes is None else str(PairedComparison.of(outcomes[a], outcomes[b]))
        return [texts[0], texts[1], pair(0, 1), *([texts[2], pair(1, 2)] if len(texts) > 2 else [])]

    rows = []
    for scene in robot.scenes:
        grasps = [cnn_grasps(cells, m, scene, trials, seed, o) for m, o in zip(models, options)]
        bound = cells.oracle_bound(scene, trials, seed, robot.oracle_points)
        rows.append((f"{scene}: one grasp per scene, {trials} scenes", *middle([rate_text(g) for g in grasps], grasps),
                     rate_text(cells.random_grasps(scene, trials, seed)), str(Rate(bound.liftable, bound.objects)),
                     paper.get(scene, "-")))
    clutter, clutter_seed, clutter_runs = robot.clutter_scene, robot.clutter_seed, robot.clutter_runs
    runs = [cnn_clutter(cells, m, o, clutter, clutter_runs, clutter_seed) for m, o in zip(models, options)]
    bound = cells.oracle_bound(clutter, clutter_runs, clutter_seed, robot.oracle_points)
    cleared = [np.array([e.end == "cleared" for e in episodes]) for episodes in runs]
    rows.append((f"{clutter}: tables cleared, {clutter_runs} runs", *middle([rate_text(c) for c in cleared], cleared),
                 "-", "-", paper["clutter"]))
    figures = [clutter_figures(episodes) for episodes in runs]
    liftable = f"{Rate(bound.liftable, bound.objects)} at the start"
    for name in figures[0]:
        upper = liftable if name.startswith("objects removed") else "-"
        rows.append((f"{clutter}: {name}", *middle([f[name] for f in figures]), "-", upper, "-"))
    return TableResult(header, rows)


HEAD_VARIANTS = (("18 heads (the paper)", "stage0", {}),
                 ("shared head", "shared", {"heads": "shared"}),
                 ("18 heads, no rotation augmentation", "stage0_noaug", {"augment": False}),
                 ("shared head, no half-turn augmentation", "shared_noaug", {"heads": "shared", "augment": False}))
"""(row, cell name, training options): the first is the paper's net, the cell the other tables share;
the robot tests and the data-size curves are the first two's."""


def oracle_correct(scores: np.ndarray, samples: GraspSamples, oracle: dict) -> np.ndarray:
    """Per oracle point (in test-set order): did the net's best angle lift?"""
    ids = np.array([int(k.rsplit(":", 1)[1]) for k in samples.trial_key])
    rows = [k for k, i in enumerate(ids) if int(i) in oracle]
    return np.array([bool(oracle[int(ids[k])][int(np.argmax(scores[k]))]) for k in rows])


@table("heads")
def heads_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    """The paper's 18 angle heads against one shared head on turned patches, with and without
    their augmentation, paired on the same test points, oracle points and scenes; the data-size
    curve of both."""
    settings: HeadsSettings = spec.need("heads")
    stage0 = stage0_campaign(cells)
    _, _, oracle = testset_samples(testset_folder(cells))
    header = ["net", "test accuracy", "vs 18 heads (paired)", "ROC AUC", "best angle lifts, oracle points",
              "vs 18 heads (paired)", *(f"{Path(s).stem}: one grasp per scene" for s in settings.scenes),
              f"{Path(settings.clutter_scene).stem}: tables cleared", "objects removed", "paper"]
    rows, base = [], None
    # the top of the curve: the rows' nets, on all the training data
    full = len(split_by_scene(load_samples([stage0]), TrainConfig.val_fraction, spec.seed)[0])
    for k, (name, cell, options) in enumerate(HEAD_VARIANTS):
        model = cnn_model(cells, cell, [stage0], **options)
        report, scores, samples, _ = score_model(model, testset_folder(cells))
        lifts = oracle_correct(scores, samples, oracle)
        robot = k < 2  # the robot tests for the two nets the issue compares
        grasps = [cnn_grasps(cells, model, s, settings.trials, settings.seed, settings.options) if robot else None
                  for s in settings.scenes]
        episodes = (cnn_clutter(cells, model, settings.options, settings.clutter_scene, settings.clutter_runs,
                                settings.clutter_seed) if robot else None)
        cleared = None if episodes is None else np.array([e.end == "cleared" for e in episodes])
        if base is None:
            base = (report.correct, lifts, grasps, cleared)

        def versus(mine, theirs):
            return "-" if k == 0 or mine is None else str(PairedComparison.of(theirs, mine))

        row = [name, str(report.accuracy), versus(report.correct, base[0]), f"{report.auc:.3f}",
               str(Rate(int(lifts.sum()), len(lifts))), versus(lifts, base[1])]
        for g, b in zip(grasps, base[2]):
            row.append("-" if g is None else rate_text(g) + ("" if k == 0 else f"; {versus(g, b)}"))
        row.append("-" if cleared is None else rate_text(cleared) + ("" if k == 0 else f"; {versus(cleared, base[3])}"))
        row.append("-" if episodes is None else clutter_figures(episodes)["objects removed (completion)"])
        rows.append((*row, paper.get(name, "-")))
    curves = {name: [*((n, test_metrics(cells, cnn_model(cells, f"{cell}_n{n}" if options else f"n{n}", [stage0],
                                                         max_train=n, **options))) for n in settings.sizes),
                     (full, test_metrics(cells, cnn_model(cells, cell, [stage0], **options)))]
              for name, cell, options in HEAD_VARIANTS[:2]}
    for name, points in curves.items():
        rows.append((f"{name}: data-size curve", *("-",) * (len(header) - 2), "; ".join(
            f"{n}: {100 * m.accuracy:.1f}%" for n, m in points)))
    return TableResult(header, rows, plot=lambda path: _plot_curves(curves, path, "18 heads against one shared head"))


def _plot_curves(curves: dict[str, list[tuple[int, TestMetrics]]], path: Path,
                 title: str = "accuracy against training data") -> None:
    with figure(path, figsize=(5.5, 3.8)) as (fig, ax):
        for name, points in curves.items():
            sizes = [n for n, _ in points]
            values = np.array([100 * m.accuracy for _, m in points])
            bounds = np.array([[100 * m.interval[0], 100 * m.interval[1]] for _, m in points])
            ax.errorbar(sizes, values, yerr=[values - bounds[:, 0], bounds[:, 1] - values], fmt="o-", capsize=3,
                        label=name)
        ax.set_xscale("log")
        ax.set_xlabel("training points (random stage-0 trials)")
        ax.set_ylabel("test accuracy (%)")
        ax.set_title(title)
        ax.legend(fontsize=8)
