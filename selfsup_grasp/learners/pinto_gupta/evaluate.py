"""A model on the test set: the paper's accuracy, per-bin accuracy, calibration, oracle rates.

Paper metric: at each balanced test point, is the executed angle's head right about the
outcome (threshold 0.5)? ROC AUC beside it says whether a change is in ranking or only in
calibration (where the 0.5 threshold falls). Oracle metric (simulation only): at the oracle points, how often does
the net's best angle succeed, against the best any angle could do and a random angle?
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.metrics import roc_auc_score

from selfsup_grasp.core.angles import ANGLE_BINS
from selfsup_grasp.core.plotting import figure
from selfsup_grasp.data.testsets import load_testset
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learners.pinto_gupta.dataset import GraspSamples, load_samples
from selfsup_grasp.perception.depth import NetInput


def testset_samples(folder: str | Path, net_input: NetInput = "rgb"
                    ) -> tuple[GraspSamples, dict, dict[int, np.ndarray]]:
    """The test set's samples (images with the channels a net reads), its index and oracle outcomes."""
    folder = Path(folder)
    index, oracle = load_testset(folder)
    campaign = folder / index["campaign"]
    samples = load_samples([campaign], trial_ids={str(campaign): set(index["trial_ids"])}, net_input=net_input)
    return samples, index, oracle


@dataclass(frozen=True)
class OracleReport:
    """At the oracle points: the net's best angle against the best any angle could do."""

    points: int
    net_best_angle: Rate
    oracle_best_possible: Rate
    random_angle: float


@dataclass(frozen=True)
class ScoreReport:
    """Metrics of 18-angle scores on test samples (`score_report`)."""

    n: int
    accuracy: Rate
    correct: np.ndarray
    """Per point: the executed angle's head was right at 0.5."""
    auc: float
    mean_score: float
    best_threshold: tuple[float, float]
    precision: Rate
    recall: Rate
    confusion: dict[str, int]
    """tp, fp, fn, tn."""
    per_bin: list[Rate]
    calibration: list[tuple[float, float, int]]
    """(mean predicted, observed success rate, count) in 10 score bins."""
    oracle: OracleReport | None = None


def score_model(model: str | Path, test: str | Path | GraspSamples,
                oracle: dict[int, np.ndarray] | None = None) -> tuple[ScoreReport, np.ndarray, GraspSamples, dict]:
    """Load -> predict -> score, the one way: a model file on a test-set folder (read with the
    model's own input) or on samples; returns the report, the 18 scores per point, the samples
    and the model's metadata."""
    from selfsup_grasp.learners.pinto_gupta.train import load_model, predict

    net, meta = load_model(model)
    if not isinstance(test, GraspSamples):
        test, _, oracle = testset_samples(test, meta["input"])
    scores = predict(net, test, np.arange(len(test)))
    return score_report(scores, test, oracle or {}), scores, test, meta


def score_report(scores: np.ndarray, samples: GraspSamples, oracle: dict[int, np.ndarray]) -> ScoreReport:
    """Metrics of 18-angle scores (N x 18, probabilities) on test samples."""
    bins = samples.angle_bin
    labels = samples.label > 0.5
    executed = scores[np.arange(len(bins)), bins]
    predicted = executed > 0.5
    correct = predicted == labels
    tp, fp = int((predicted & labels).sum()), int((predicted & ~labels).sum())
    fn, tn = int((~predicted & labels).sum()), int((~predicted & ~labels).sum())
    ids = np.array([int(k.rsplit(":", 1)[1]) for k in samples.trial_key])
    rows = [(i, k) for k, i in enumerate(ids) if int(i) in oracle]
    oracle_report = None
    if rows:
        outcome = np.array([oracle[int(i)] for i, _ in rows])
        best = scores[[k for _, k in rows]].argmax(axis=1)
        oracle_report = OracleReport(len(rows), Rate(int(outcome[np.arange(len(rows)), best].sum()), len(rows)),
                                     Rate(int(outcome.any(axis=1).sum()), len(rows)), float(outcome.mean()))
    edges = np.linspace(0, 1, 11)
    which = np.clip(np.digitize(executed, edges) - 1, 0, 9)
    calibration = [(float(executed[which == k].mean()), float(labels[which == k].mean()), int((which == k).sum()))
                   for k in range(10) if (which == k).any()]
    return ScoreReport(
        n=int(len(labels)), accuracy=Rate(int(correct.sum()), len(labels)), correct=correct,
        auc=float(roc_auc_score(labels, executed)) if 0 < labels.sum() < len(labels) else float("nan"),
        mean_score=float(executed.mean()), best_threshold=best_threshold(executed, labels),
        precision=Rate(tp, tp + fp), recall=Rate(tp, tp + fn), confusion={"tp": tp, "fp": fp, "fn": fn, "tn": tn},
        per_bin=[Rate(int(correct[bins == b].sum()), int((bins == b).sum())) for b in range(ANGLE_BINS)],
        calibration=calibration, oracle=oracle_report)


def best_threshold(scores: np.ndarray, labels: np.ndarray) -> tuple[float, float]:
    """(threshold, accuracy) of the threshold that does best on these very points: optimistic,
    but it tells a change in calibration (where 0.5 falls) from one in ranking."""
    thresholds = np.linspace(0.05, 0.95, 91)
    accuracy = [float(((scores > t) == labels).mean()) for t in thresholds]
    k = int(np.argmax(accuracy))
    return float(thresholds[k]), accuracy[k]


def report_rows(report: ScoreReport) -> list[tuple[str, str]]:
    c = report.confusion
    rows = [("test points", str(report.n)), ("accuracy", str(report.accuracy)),
            ("ROC AUC (threshold-free)", f"{report.auc:.3f}"),
            ("mean score of the executed angle", f"{report.mean_score:.3f}"),
            ("accuracy at the best threshold (optimistic)",
             f"{100 * report.best_threshold[1]:.1f}% at {report.best_threshold[0]:.2f}"),
            ("precision", str(report.precision)), ("recall", str(report.recall)),
            ("confusion (tp, fp, fn, tn)", f"{c['tp']}, {c['fp']}, {c['fn']}, {c['tn']}")]
    if report.oracle:
        o = report.oracle
        rows += [("oracle points", str(o.points)), ("net's best angle succeeds", str(o.net_best_angle)),
                 ("best possible (any angle succeeds)", str(o.oracle_best_possible)),
                 ("a random angle succeeds", f"{100 * o.random_angle:.1f}%")]
    return rows


def write_report(report: ScoreReport, out: str | Path, title: str) -> Path:
    out = Path(out)
    md, _ = write_table(out, "evaluation", ["figure", "value"], report_rows(report), title=title)
    write_table(out, "per_angle_bin", ["bin (deg)", "accuracy"],
                [(f"{10 * b}-{10 * b + 10}", str(r)) for b, r in enumerate(report.per_bin)])
    c = report.confusion
    write_table(out, "confusion", ["", "predicted success", "predicted failure"],
                [("actual success", c["tp"], c["fn"]), ("actual failure", c["fp"], c["tn"])])
    with figure(out / "calibration.png", figsize=(4, 4)) as (fig, ax):
        ax.plot([0, 1], [0, 1], "--", color="grey")
        mean_p, observed, counts = zip(*report.calibration)
        ax.scatter(mean_p, observed, s=[10 + c / 2 for c in counts])
        ax.plot(mean_p, observed, "-")
        ax.set_xlabel("predicted success probability (executed angle)")
        ax.set_ylabel("observed success rate")
        ax.set_title("calibration")
    return md
