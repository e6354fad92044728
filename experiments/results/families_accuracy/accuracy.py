"""The families' data-size curve in test accuracy: every net of run.sh scored on the two novel-object
family test sets (balanced test accuracy, ROC AUC, and at the oracle points how often the net's best
angle lifts), paired along the curves; each net's training log set against the committed one.

    python experiments/results/families_accuracy/accuracy.py runs/families_accuracy
    # writes accuracy.md / .csv / .png, paired.md / .csv and repeat.md / .csv here

GSR / DR beside each net are this folder's giga.csv (run.sh's compare, the same nets); the committed
nets' (families_curve/curve.csv) beside them in repeat.md. Nothing of them is measured here.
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
    committed: str | None
    """The committed net's row in families_curve/curve.csv (None: first made here)."""

    @property
    def method(self) -> str:
        """Its row in this folder's giga.csv (compare.toml)."""
        half = f"{self.trials // 2} pile_train + {self.trials // 2} packed_train trials"
        head = {"18 heads": "", "one shared head": ", one shared head", "18 heads, RGB-D": ", RGB-D",
                "one shared head, RGB-D": ", one shared head, RGB-D"}[self.curve]
        return f"CNN stage 0{head} ({half})"


CURVE, BIG = RESULTS / "families_curve", RESULTS / "families_100k"
NETS = (
    Net("cnn10k", 10000, "18 heads", None, "5000 + 5000"),
    Net("cnn20k", 20000, "18 heads", RESULTS / "families_20k" / "cnn0_log.csv", "10000 + 10000"),
    Net("cnn40k", 40000, "18 heads", CURVE / "stage0_log.csv", "20000 + 20000"),
    Net("cnn100k", 100000, "18 heads", BIG / "cnn100k_log.csv", "50000 + 50000"),
    Net("shared40k", 40000, "one shared head", CURVE / "shared40k_log.csv", "20000 + 20000, one shared head"),
    Net("shared100k", 100000, "one shared head", BIG / "shared100k_log.csv", "50000 + 50000, one shared head"),
    Net("cnn100k_rgbd", 100000, "18 heads, RGB-D", None, None),
    Net("shared100k_rgbd", 100000, "one shared head, RGB-D", BIG / "shared100k_rgbd_log.csv",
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
    auc: float
    best_angle: np.ndarray
    """Per oracle point: the net's best angle lifted."""

    @property
    def accuracy(self) -> Rate:
        return Rate(int(self.correct.sum()), len(self.correct))


def score(net_folder: Path, test: Path, oracle: dict[int, np.ndarray]) -> Score:
    report, scores, samples, _ = score_model(net_folder / "model.pt", test)
    return Score(report.correct, report.auc, oracle_correct(scores, samples, oracle))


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


def _gsr_dr(gsr: str, dr: str) -> str:
    return f"{float(gsr.split('+-')[0]):.1f} / {float(dr.split('+-')[0]):.1f}"


def giga_figures() -> tuple[dict[str, dict[str, str]], dict[str, dict[str, str]]]:
    """(these nets: method -> {family: 'GSR / DR'} from this folder's giga.csv, the committed nets:
    point -> the same from families_curve/curve.csv)."""
    here: dict[str, dict[str, str]] = {}
    with (HERE / "giga.csv").open(newline="") as f:
        for r in csv.DictReader(f):
            here.setdefault(r["method"], {})[r["table"].split("_")[0]] = _gsr_dr(
                r["GSR % (mean +- std over seeds)"], r["DR % (mean +- std over seeds)"])
    committed: dict[str, dict[str, str]] = {}
    with (CURVE / "curve.csv").open(newline="") as f:
        for r in csv.DictReader(f):
            committed.setdefault(r["point"], {})[r["scene"].split("_")[0]] = _gsr_dr(r["GSR %"], r["DR %"])
    return here, committed


def main(run: Path) -> None:
    tests = {family: run / f"test_{family}" for family in FAMILIES}
    oracles = {family: load_testset(tests[family])[1] for family in FAMILIES}
    scores = {(net.name, family): score(run / "nets" / net.name, tests[family], oracles[family])
              for net in NETS for family in FAMILIES}
    here, committed = giga_figures()
    header = ["net", "family trials", *(f"{family}: {what}" for family in FAMILIES
                                        for what in ("test accuracy", "ROC AUC", "best angle lifts (oracle points)",
                                                     "GSR / DR"))]
    rows = []
    for net in NETS:
        row: list[object] = [f"{net.curve}, {net.trials // 1000}K", net.trials]
        for family in FAMILIES:
            s = scores[net.name, family]
            lifts = Rate(int(s.best_angle.sum()), len(s.best_angle))
            row += [str(s.accuracy), f"{s.auc:.3f}", str(lifts), here[net.method][family]]
        rows.append(row)
    bounds = []
    for family in FAMILIES:
        outcomes = np.array(list(oracles[family].values()))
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
    write_table(HERE, "repeat", ["net", *(f"{family} GSR / DR: {which}" for family in FAMILIES
                                          for which in ("committed", "made again")), "training log"],
                [(f"{net.curve}, {net.trials // 1000}K",
                  *(x for family in FAMILIES for x in (committed[net.committed][family] if net.committed else "-",
                                                       here[net.method][family])),
                  fingerprint(run / "nets" / net.name, net.log)) for net in NETS],
                title="The same recipe twice: the committed nets' GIGA figures and those of the nets made again "
                      "here (the same trials and command, another processor).")
    with figure(HERE / "accuracy.png", 1, 2, figsize=(9, 4.2)) as (fig, axes):
        for ax, what in zip(axes, ("test accuracy", "best angle lifts")):
            for family, colour in zip(FAMILIES, ("tab:orange", "tab:blue")):
                for curve, style in (("18 heads", "o-"), ("one shared head", "D--"), ("18 heads, RGB-D", "X"),
                                     ("one shared head, RGB-D", "P")):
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
