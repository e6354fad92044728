"""The families' data-size curve in test accuracy: every net of run.sh scored on the two novel-object
family test sets (balanced test accuracy, ROC AUC, and at the oracle points how often the net's best
angle lifts), paired along the curves; each net's training log set against the committed one.

    python experiments/results/families_accuracy/accuracy.py runs/families_accuracy
    # writes accuracy.md / .csv / .png, paired.md / .csv and fingerprints.md here

GSR / DR beside each net come from the committed GIGA tables (families_curve/curve.csv, and this
folder's giga.csv for the net first made here); nothing of them is measured here.
"""

from __future__ import annotations

import csv
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from selfsup_grasp.core.plotting import figure
from selfsup_grasp.data.testsets import load_testset
from selfsup_grasp.evaluation.stats import PairedComparison, Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learners.pinto_gupta.evaluate import score_model
from selfsup_grasp.learners.pinto_gupta.jobs.tables import oracle_correct

HERE = Path(__file__).resolve().parent
RESULTS = HERE.parent
FAMILIES = ("pile", "packed")


@dataclass(frozen=True)
class Net:
    name: str
    """Its folder under nets/ (run.sh)."""
    trials: int
    """Random family trials it was trained on (pile + packed)."""
    curve: str
    log: Path | None
    """The committed training log of the net this one makes again (None: first made here)."""
    point: str
    """Its row in families_curve/curve.csv, or its method in this folder's giga.csv."""


NETS = (
    Net("cnn10k", 10000, "18 heads", None, "5000 + 5000"),
    Net("cnn20k", 20000, "18 heads", RESULTS / "families_20k" / "cnn0_log.csv", "10000 + 10000"),
    Net("cnn40k", 40000, "18 heads", RESULTS / "families_curve" / "stage0_log.csv", "20000 + 20000"),
    Net("cnn100k", 100000, "18 heads", RESULTS / "families_100k" / "cnn100k_log.csv", "50000 + 50000"),
    Net("shared40k", 40000, "one shared head", RESULTS / "families_curve" / "shared40k_log.csv",
        "20000 + 20000, one shared head"),
    Net("shared100k", 100000, "one shared head", RESULTS / "families_100k" / "shared100k_log.csv",
        "50000 + 50000, one shared head"),
    Net("cnn100k_rgbd", 100000, "18 heads, RGB-D", None,
        "CNN stage 0, RGB-D (50000 pile_train + 50000 packed_train trials)"),
    Net("shared100k_rgbd", 100000, "one shared head, RGB-D", RESULTS / "families_100k" / "shared100k_rgbd_log.csv",
        "50000 + 50000, one shared head, RGB-D"),
)
PAIRS = (  # (A, B): B against A on the same test points
    ("cnn10k", "cnn20k"), ("cnn20k", "cnn40k"), ("cnn40k", "cnn100k"), ("shared40k", "shared100k"),
    ("cnn40k", "shared40k"), ("cnn100k", "shared100k"), ("cnn100k", "cnn100k_rgbd"),
    ("shared100k", "shared100k_rgbd"), ("cnn100k_rgbd", "shared100k_rgbd"),
)
LOGGED = ("epoch", "train_loss", "val_accuracy", "val_balanced_accuracy")
"""The columns of a training log that the net determines (the rest are timings)."""


@dataclass
class Score:
    correct: np.ndarray
    """Per test point: the executed angle's head right at 0.5."""
    accuracy: Rate
    auc: float
    best_angle: np.ndarray
    """Per oracle point: the net's best angle lifted."""


def score(net_folder: Path, test: Path) -> Score:
    report, scores, samples, _ = score_model(net_folder / "model.pt", test)
    oracle = load_testset(test)[1]
    return Score(report.correct, report.accuracy, report.auc, oracle_correct(scores, samples, oracle))


def fingerprint(net_folder: Path, committed: Path | None) -> str:
    """'same as <log>' where the net's training log equals the committed one in every column the net
    determines; else where it first differs."""
    if committed is None:
        return "first made here"

    def rows(path: Path) -> list[tuple[str, ...]]:
        with path.open(newline="") as f:
            return [tuple(r[c] for c in LOGGED) for r in csv.DictReader(f)]

    mine, theirs = rows(net_folder / "log.csv"), rows(committed)
    where = f"{committed.parent.name}/{committed.name}"
    if mine == theirs:
        return f"same as {where} ({len(mine)} epochs)"
    k = next((i for i, (a, b) in enumerate(zip(mine, theirs)) if a != b), min(len(mine), len(theirs)))
    return f"differs from {where} from epoch {k + 1}"


def giga_figures() -> dict[str, dict[str, str]]:
    """net point -> {family: 'GSR / DR'} from the committed tables."""
    out: dict[str, dict[str, str]] = {}
    with (RESULTS / "families_curve" / "curve.csv").open(newline="") as f:
        for r in csv.DictReader(f):
            gsr_dr = f"{float(r['GSR %']):.1f} / {float(r['DR %']):.1f}"
            out.setdefault(r["point"], {})[r["scene"].split("_")[0]] = gsr_dr
    giga = HERE / "giga.csv"
    if giga.exists():
        with giga.open(newline="") as f:
            for r in csv.DictReader(f):
                gsr, dr = (r[c].split("+-")[0].strip() for c in ("GSR % (mean +- std over seeds)",
                                                                  "DR % (mean +- std over seeds)"))
                out.setdefault(r["method"], {})[r["table"].split("_")[0]] = f"{gsr} / {dr}"
    return out


def main(run: Path) -> None:
    tests = {family: run / f"test_{family}" for family in FAMILIES}
    scores = {(net.name, family): score(run / "nets" / net.name, tests[family])
              for net in NETS for family in FAMILIES}
    giga = giga_figures()
    header = ["net", "family trials", *(f"{family}: {what}" for family in FAMILIES
                                        for what in ("test accuracy", "ROC AUC", "best angle lifts (oracle points)",
                                                     "GSR / DR")), "training log"]
    rows = []
    for net in NETS:
        row: list[object] = [f"{net.curve}, {net.trials // 1000}K", net.trials]
        for family in FAMILIES:
            s = scores[net.name, family]
            lifts = Rate(int(s.best_angle.sum()), len(s.best_angle))
            row += [str(s.accuracy), f"{s.auc:.3f}", str(lifts), giga.get(net.point, {}).get(family, "-")]
        rows.append((*row, fingerprint(run / "nets" / net.name, net.log)))
    bounds = []
    for family in FAMILIES:
        oracle = load_testset(tests[family])[1]
        outcomes = np.array(list(oracle.values()))
        bounds.append(f"{family}: any angle lifts at {Rate(int(outcomes.any(axis=1).sum()), len(outcomes))} of the "
                      f"oracle points, a random angle at {100 * outcomes.mean():.1f}%")
    title = ("The families' data-size curve in test accuracy: balanced novel-object test sets (1000 points each, "
             "300 oracle points replayed at all 18 angles), 95% Wilson intervals. " + "; ".join(bounds) + ".")
    write_table(HERE, "accuracy", header, rows, title=title)
    paired = []
    for a, b in PAIRS:
        row = [f"{b} against {a}"]
        for family in FAMILIES:
            sa, sb = scores[a, family], scores[b, family]
            row += [str(PairedComparison.of(sa.correct, sb.correct)),
                    str(PairedComparison.of(sa.best_angle, sb.best_angle))]
        paired.append(row)
    write_table(HERE, "paired", ["nets", *(f"{family}: {what}" for family in FAMILIES
                                           for what in ("test accuracy", "best angle lifts"))], paired,
                title="Paired on the same test points and oracle points (exact McNemar on the disagreements).")
    (HERE / "fingerprints.md").write_text("\n".join(
        ["| net | its training log against the committed one |", "|---|---|",
         *(f"| {net.name} | {fingerprint(run / 'nets' / net.name, net.log)} |" for net in NETS)]) + "\n")
    with figure(HERE / "accuracy.png", 1, 2, figsize=(9, 4.2)) as (fig, axes):
        for ax, what in zip(axes, ("test accuracy", "best angle lifts")):
            for family, colour in zip(FAMILIES, ("tab:orange", "tab:blue")):
                for curve, style in (("18 heads", "o-"), ("one shared head", "D--")):
                    points = [n for n in NETS if n.curve == curve]
                    values = [100 * (scores[n.name, family].accuracy.value if what == "test accuracy"
                                     else scores[n.name, family].best_angle.mean()) for n in points]
                    ax.plot([n.trials for n in points], values, style, color=colour,
                            mfc="none" if "shared" in curve else colour, label=f"{family}, {curve}")
            ax.set_xscale("log")
            ax.set_xlabel("random family trials (pile + packed)")
            ax.set_ylabel(f"{what} %" + (" (at the oracle points)" if what != "test accuracy" else ""))
            ax.set_title(what)
        axes[0].legend(fontsize=7)
        fig.suptitle("the patch CNN on novel-object family test sets against the family trials it saw")
    print((HERE / "accuracy.md").read_text())


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/families_accuracy"))
