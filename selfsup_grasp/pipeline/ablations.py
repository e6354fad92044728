"""The paper's tables, each from one declarative file: every cell is a cached, resumable run.

A cell is a folder under `out/cells/`: a campaign, a training run or an evaluation, reused
when it is complete and continued when it is not, so a table can be rerun after any
interruption, and tables sharing cells (stage 0, the test set) compute them once when they
share an `out`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign
from selfsup_grasp.core.resources import resolve
from selfsup_grasp.core.config import from_dict, load_toml
from selfsup_grasp.evaluation.grasp_eval import score_report, testset_samples
from selfsup_grasp.evaluation.stats import PairedComparison, Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learners.pinto_gupta.dataset import GraspSamples, load_samples
from selfsup_grasp.learners.pinto_gupta.train import TrainConfig, load_model, predict, train
from selfsup_grasp.pipeline.stages import StagesSpec, run_stages
from selfsup_grasp.data.store import DB_NAME, TrialStore
from selfsup_grasp.pipeline.testset import TESTSET_FILE, balanced_draw, build_testset

Table = Literal["methods", "data_size", "pretraining", "stages", "aggregation", "robot"]

PAPER = {
    "methods": {"heuristic": "62.11%", "HoG + kNN": "69.4%", "HoG + SVM": "73.3%", "CNN stage 0": "76.9%",
                "CNN after stages": "79.5%"},
    "pretraining": {"scratch": "64.6%", "pretrained": "76.9% (ImageNet)"},
    "stages": {0: "76.9%", 1: "79.3%", 2: "-", 3: "79.5%"},
    "aggregation": {"with aggregation": "76.9%", "without (current stage only)": "72.3%"},
    "robot": {"novel": "- (not in our notes)", "seen": "- (not in our notes)",
              "clutter": "26 attempts to clear 10 objects (5 runs)"},
}

COLUMNS = {
    "stages": "'vs stage 0 (paired)': the stage's accuracy minus stage 0's on the same points, from the points "
              "where the two nets disagree, with the exact McNemar test. 'accuracy on grasps the stage-0 net "
              "chooses': a balanced draw of novel-object grasps chosen by importance sampling on the stage-0 "
              "net's prior, the distribution stage-k data come from. 'its prior's grasp success': the share of "
              "such importance-sampled grasps that succeed when the stage's own net chooses, on the same novel "
              "scenes for every stage. 'its best grasp': one grasp per single-novel-object scene at the net's "
              "best (patch, angle), the same seeds for every stage. 'its campaign's success': stage k's own "
              "training trials (seen objects), chosen by importance sampling on stage k-1's net. Hard "
              "negatives: failed stage-k trials its chooser scored above 0.5.\n\n",
    "aggregation": "'vs with aggregation (paired)': the difference on the same test points, with the exact "
                   "McNemar test.\n\n",
}


@dataclass(frozen=True)
class AblationSpec:
    """One table (TOML in `experiments/ablations/`)."""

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
    data_sizes: list[int] | None = None
    """Training-sample counts of the data-size curve."""
    robot_trials: int = 50
    """Grasps per scene kind in the robot table."""
    clutter_runs: int = 5
    policy_trials: int = 0
    """Table stages: novel-object trials chosen by each stage's net (importance sampling on its
    prior, the same scenes for every stage), giving the policy's success and a second test set of
    the grasps the stage-0 net chooses. 0: skip."""
    stage_grasps: int = 0
    """Table stages: one grasp per single-novel-object scene by each stage's net (its best
    patch and angle), on the same seeds for every stage. 0: skip."""
    seed: int = 0

    @classmethod
    def load(cls, path: str | Path) -> "AblationSpec":
        path = resolve("experiments", path)
        return from_dict(cls, load_toml(path), where=str(path))


class Cells:
    """The shared, cached building blocks of the tables."""

    def __init__(self, spec: AblationSpec, out: Path, progress: bool):
        self.spec, self.out, self.progress = spec, out, progress
        (out / "cells").mkdir(parents=True, exist_ok=True)

    def stage0(self) -> Path:
        if self.spec.stage0_dir:
            return Path(self.spec.stage0_dir)
        folder = self.out / "cells" / "stage0"
        run_campaign(CampaignSpec.load(self.spec.stage0), folder, progress=self.progress)
        return folder

    def testset(self) -> Path:
        if self.spec.testset_dir:
            return Path(self.spec.testset_dir)
        folder = self.out / "cells" / "testset"
        if not (folder / TESTSET_FILE).exists() or not (folder / "oracle.npz").exists():
            build_testset(CampaignSpec.load(self.spec.testset), folder, self.spec.test_size, self.spec.oracle_points,
                          self.spec.seed, progress=self.progress)
        return folder

    def cnn(self, name: str, data: list[Path], **options: Any) -> Path:
        """A trained model (cell `cnn_<name>`), resumed or reused."""
        folder = self.out / "cells" / f"cnn_{name}"
        config = TrainConfig(data=tuple(map(str, data)), out=str(folder), preset=self.spec.preset,
                             epochs=self.spec.epochs, seed=self.spec.seed, **options)
        train(config, progress=self.progress)
        return folder / "model.pt"

    def evaluate(self, model: Path) -> dict[str, Any]:
        """Test-set metrics of a model (with each point's right/wrong, for paired comparisons),
        cached next to it for this test set."""
        test = self.testset()
        key = f"{test.resolve()}@{(test / TESTSET_FILE).stat().st_mtime_ns}"
        cache = model.parent / "testset_metrics.json"
        if cache.exists() and cache.stat().st_mtime >= model.stat().st_mtime:
            metrics = json.loads(cache.read_text())
            if metrics.get("testset") == key:
                return metrics
        samples, _, oracle = testset_samples(test)
        report = model_report(model, samples, oracle)
        metrics = {"accuracy": report["accuracy"].value, "interval": list(report["accuracy"].interval),
                   "text": str(report["accuracy"]), "n": report["n"], "auc": report["auc"],
                   "correct": report["correct"].astype(int).tolist(), "testset": key}
        if "oracle" in report:
            metrics["oracle_best_angle"] = str(report["oracle"]["net_best_angle"])
        cache.write_text(json.dumps(metrics))
        return metrics

    def policy_campaign(self, k: int, model: Path) -> Path:
        """Novel-object trials chosen by `model`'s prior; every stage's on the same scenes."""
        test = CampaignSpec.load(self.spec.testset)
        campaign = replace(test, name=f"{test.name}_policy_stage{k}", trials=self.spec.policy_trials, stage=k,
                           seed=seeding.policy_test_seed(test.seed), policy="prior", model=str(model))
        folder = self.out / "cells" / "policy_test" / f"stage{k}"
        run_campaign(campaign, folder, progress=self.progress)
        return folder

    def grasps(self, model: Path, scene: str, trials: int, seed: int) -> np.ndarray:
        """Outcomes of one grasp per scene draw by `model`'s best (patch, angle), cached beside it."""
        from selfsup_grasp.pipeline.robot_tests import grasp_outcomes
        from selfsup_grasp.policies.registry import make_policy

        cache = model.parent / f"grasps_{Path(scene).stem}_{seed}_{trials}.json"
        if cache.exists() and cache.stat().st_mtime >= model.stat().st_mtime:
            return np.array(json.loads(cache.read_text()), bool)
        outcomes = grasp_outcomes(scene, trials, seed, make_policy(f"cnn:{model}"), self.progress)
        cache.write_text(json.dumps(outcomes.astype(int).tolist()))
        return outcomes

    def chosen_testset(self, campaign: Path) -> GraspSamples:
        """A balanced draw of a policy campaign's trials: a test set of the grasps a net chose."""
        samples = load_samples([campaign])
        return samples.subset(balanced_draw(samples.label > 0.5, seeding.CHOSEN_TESTSET.rng(self.spec.seed)))

    def staged(self, aggregate: bool = True) -> list[dict]:
        spec = StagesSpec.load(self.spec.stages)
        spec = replace(spec, stage0=str(self.stage0()), aggregate=aggregate, preset=self.spec.preset)
        return run_stages(spec, self.out / "cells" / ("stages" if aggregate else "stages_no_aggregation"),
                          progress=self.progress)


def run_table(spec: AblationSpec, out: str | Path, progress: bool = True,
              command: str = "selfsup-grasp ablate") -> tuple[list[str], list[tuple]]:
    """Compute (or reuse) every cell of the table (under `out/cells/`); write its table.md/.csv,
    report.md and plot.png under `out/<table>/`."""
    out = Path(out)
    cells = Cells(spec, out, progress)
    folder = out / spec.table
    table = spec.table
    if table == "methods":
        from selfsup_grasp.learners.pinto_gupta.baselines import heuristic_baseline, hog_baselines

        stage0, test_dir = cells.stage0(), cells.testset()
        test, _, _ = testset_samples(test_dir)
        results = [heuristic_baseline(test), *hog_baselines(load_samples([stage0]), test, spec.seed)]
        rows = [(name, str(Rate(r.correct, r.n)), r.setting, PAPER[table][name])
                for name, r in zip(("heuristic", "HoG + kNN", "HoG + SVM"), results)]
        rows.append(("CNN stage 0", cells.evaluate(cells.cnn("stage0", [stage0]))["text"], spec.preset,
                     PAPER[table]["CNN stage 0"]))
        if spec.stages:
            last = cells.staged()[-1]
            rows.append((f"CNN after {last['stage']} stage(s)", cells.evaluate(Path(last["model"]))["text"],
                         spec.preset, PAPER[table]["CNN after stages"]))
        header = ["method", "test accuracy (ours)", "setting", "paper"]
    elif table == "data_size":
        stage0 = cells.stage0()
        points = [(n, cells.evaluate(cells.cnn(f"n{n}", [stage0], max_train=n)))
                  for n in spec.data_sizes or [1000, 2000, 5000, 10000, 20000]]
        rows = [(n, m["text"], "rises until ~20K") for n, m in points]
        header = ["training points", "test accuracy (ours)", "paper"]
        folder.mkdir(parents=True, exist_ok=True)
        _plot_data_size(points, folder / "plot.png")
    elif table == "pretraining":
        from selfsup_grasp.learners.pinto_gupta.pretrain import pretrain

        stage0 = cells.stage0()
        pre = out / "cells" / "pretrain"
        if not (pre / "model.pt").exists():
            pretrain([str(stage0)], str(pre), preset=spec.preset, seed=spec.seed)
        rows = [("scratch", cells.evaluate(cells.cnn("stage0", [stage0]))["text"], PAPER[table]["scratch"]),
                ("our pretraining (MOG foreground)",
                 cells.evaluate(cells.cnn("pretrained", [stage0], init_from=str(pre / "model.pt")))["text"],
                 PAPER[table]["pretrained"])]
        header = ["initialisation", "test accuracy (ours)", "paper"]
    elif table == "stages":
        stages = cells.staged()
        first = cells.evaluate(Path(stages[0]["model"]))
        rows, header = [], ["stage", "test accuracy (ours)", "vs stage 0 (paired)", "ROC AUC"]
        if spec.policy_trials:
            header += ["accuracy on grasps the stage-0 net chooses", "vs stage 0 (paired)",
                       "its prior's grasp success, novel objects"]
            chosen = cells.chosen_testset(cells.policy_campaign(0, Path(stages[0]["model"])))
            base = model_report(Path(stages[0]["model"]), chosen)["correct"]
        if spec.stage_grasps:
            header += ["its best grasp, one novel object", "vs stage 0 (paired)"]
            first_grasps = cells.grasps(Path(stages[0]["model"]), "random_test1", spec.stage_grasps, 5000)
        header += ["its campaign's success (chosen by stage k-1)", "hard negatives", "paper"]
        for s in stages:
            m, model = cells.evaluate(Path(s["model"])), Path(s["model"])
            versus = str(PairedComparison.of(np.array(first["correct"]), np.array(m["correct"]))) if s["stage"] else "-"
            row = [s["stage"], m["text"], versus, f"{m['auc']:.3f}"]
            if spec.policy_trials:
                report = model_report(model, chosen)
                row += [str(report["accuracy"]), str(PairedComparison.of(base, report["correct"])) if s["stage"] else "-",
                        str(campaign_success(cells.policy_campaign(s["stage"], model)))]
            if spec.stage_grasps:
                wins = cells.grasps(model, "random_test1", spec.stage_grasps, 5000)
                row += [str(Rate(int(wins.sum()), len(wins))),
                        str(PairedComparison.of(first_grasps, wins)) if s["stage"] else "-"]
            rows.append(tuple(row + [str(campaign_success(Path(s["campaign"]))) if s["stage"] else "random",
                                     s["hard_negatives"] if s["stage"] else "-", PAPER[table].get(s["stage"], "-")]))
    elif table == "robot":
        from selfsup_grasp.pipeline.robot_tests import clutter_removal, clutter_summary, grasp_success
        from selfsup_grasp.policies.registry import make_policy

        policy = make_policy(f"cnn:{cells.cnn('stage0', [cells.stage0()])}?rerank=1")
        success = grasp_success([policy], ["random_test1", "random_train1"], spec.robot_trials, 5000, progress=progress)
        rows = [(f"{kind} objects, one per scene, re-ranked", r[3], PAPER[table][kind])
                for kind, r in zip(("novel", "seen"), success)]
        clutter = clutter_removal(policy, "clutter_test10", spec.clutter_runs, 7000, progress=progress)
        rows.append(("clutter removal, 10 novel objects, cap 40", clutter_summary(clutter), PAPER[table]["clutter"]))
        header = ["robot test", "ours", "paper"]
    else:  # aggregation
        with_agg, without = cells.staged(True)[-1], cells.staged(False)[-1]
        a, b = cells.evaluate(Path(with_agg["model"])), cells.evaluate(Path(without["model"]))
        rows = [("with aggregation", a["text"], "-", PAPER[table]["with aggregation"]),
                ("without (current stage only)", b["text"],
                 str(PairedComparison.of(np.array(a["correct"]), np.array(b["correct"]))),
                 PAPER[table]["without (current stage only)"])]
        header = ["training data", "test accuracy (ours)", "vs with aggregation (paired)", "paper"]
    title = f"{table} ({spec.variant})"
    write_table(folder, "table", header, rows, title=title)
    (folder / "report.md").write_text(
        f"# {title}\n\nMade {time.strftime('%Y-%m-%d %H:%M')} by `{command}`.\n"
        f"Test accuracy on the balanced novel-object test set, 95% Wilson intervals; the paper's figure beside.\n"
        + COLUMNS.get(table, "\n") + (folder / "table.md").read_text().split("\n", 2)[2])
    return header, rows


def model_report(model: Path, samples: GraspSamples, oracle: dict[int, np.ndarray] | None = None) -> dict[str, Any]:
    """`score_report` of a model file on test samples."""
    net, _ = load_model(model)
    return score_report(predict(net, samples, np.arange(len(samples))), samples, oracle or {})


def campaign_success(folder: Path) -> Rate:
    """Gripper-sensed successes among a campaign's valid trials."""
    with TrialStore.open(folder / DB_NAME, readonly=True) as store:
        return Rate(store.count("valid = 1 AND success = 1"), store.count("valid = 1"))


def _plot_data_size(points: list[tuple[int, dict]], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sizes = [n for n, _ in points]
    values = np.array([100 * m["accuracy"] for _, m in points])
    bounds = np.array([[100 * m["interval"][0], 100 * m["interval"][1]] for _, m in points])
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.errorbar(sizes, values, yerr=[values - bounds[:, 0], bounds[:, 1] - values], fmt="o-", capsize=3)
    ax.set_xscale("log")
    ax.set_xlabel("training points")
    ax.set_ylabel("test accuracy (%)")
    ax.set_title("accuracy against training data")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
