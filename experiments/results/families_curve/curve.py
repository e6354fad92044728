"""The families' data-size curve from the committed GIGA tables: pile / packed GSR and DR of the
patch CNN against the random family trials it saw (to 100K: families_100k/), 18 heads and one
shared head, beside the SE(3) ceiling of the same rounds; off the curves, the 40K and 100K nets
after one stage of prior-sampled trials and the 100K shared head on RGB-D.

    python experiments/results/families_curve/curve.py    # writes curve.md / .csv / .png here

Each point is a row of a committed `giga.csv` (mean +- std over GIGA's 5 seed groups); the
ceiling is the widest measured, `experiments/results/ceiling/ceiling_frames.csv`. Nothing is
measured here.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

from selfsup_grasp.core.plotting import figure

HERE = Path(__file__).resolve().parent
RESULTS = HERE.parent
BIG = RESULTS / "families_100k" / "giga.csv"
CURVES = {  # head: [(family trials, the giga.csv that holds the row, the row's method)]
    "18 heads": [
        (10000, RESULTS / "giga_small" / "giga.csv", "CNN stage 0 (families' training scenes)"),
        (20000, HERE / "giga.csv", "CNN stage 0 (10000 pile_train + 10000 packed_train trials)"),
        (40000, HERE / "giga.csv", "CNN stage 0 (20000 pile_train + 20000 packed_train trials)"),
        (100000, BIG, "CNN stage 0 (50000 pile_train + 50000 packed_train trials)"),
    ],
    "one shared head": [
        (40000, HERE / "giga.csv", "CNN stage 0, one shared head (20000 pile_train + 20000 packed_train trials)"),
        (100000, BIG, "CNN stage 0, one shared head (50000 pile_train + 50000 packed_train trials)"),
    ],
}
STYLE = {"18 heads": "o-", "one shared head": "D--"}
SHARED = ("one shared head",)
BESIDE = [  # (plotted at, the giga.csv, the row's method, its label, its marker): points off the curves
    (46000, HERE / "giga.csv", "CNN stage 1 (+ 3000 + 3000 prior-sampled family trials, Gamma = 3)",
     "20000 + 20000, + 3000 + 3000 by the prior (stage 1)", "s"),
    (106000, BIG, "CNN stage 1 on 100K (+ 3000 + 3000 prior-sampled family trials, Gamma = 3)",
     "50000 + 50000, + 3000 + 3000 by the prior (stage 1)", "^"),
    (100000, BIG, "CNN stage 0, one shared head, RGB-D (50000 pile_train + 50000 packed_train trials)",
     "50000 + 50000, one shared head, RGB-D", "X"),
]
SCENES = ("pile_test", "packed_test")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _mean_std(text: str) -> tuple[float, float]:
    mean, std = (float(x) for x in text.split("+-"))
    return mean, std


def _ceiling() -> dict[str, float]:
    """Each scene's widest SE(3) ceiling: the share of its objects some planar, tilted or labeller
    grasp lifts at the start, %."""
    rows = _rows(RESULTS / "ceiling" / "ceiling_frames.csv")
    column = next(c for c in rows[0] if c.startswith("by a planar or tilted grasp or one of"))
    return {row["scene"]: float(re.match(r"([\d.]+)%", row[column]).group(1)) for row in rows}


def curve() -> list[dict[str, object]]:
    """One row per (point, scene): GSR and DR (mean, std over seed groups) and DR as % of the ceiling."""
    ceiling, out = _ceiling(), []
    entries = [(trials, path, method, head, f"{trials // 2} + {trials // 2}" + (f", {head}" if head in SHARED else ""))
               for head, points in CURVES.items() for trials, path, method in points]
    entries += [(trials, path, method, None, label) for trials, path, method, label, _ in BESIDE]
    for trials, path, method, head, label in entries:
        for scene in SCENES:
            row = next(r for r in _rows(path) if r["method"] == method and r["table"].startswith(scene))
            gsr, dr = _mean_std(row["GSR % (mean +- std over seeds)"]), _mean_std(row["DR % (mean +- std over seeds)"])
            out.append({"point": label, "family trials": trials, "curve": head or "", "scene": scene,
                        "GSR %": gsr[0], "GSR std": gsr[1], "DR %": dr[0], "DR std": dr[1],
                        "DR % of the SE(3) ceiling": round(100 * dr[0] / ceiling[scene], 1),
                        "source": f"{path.parent.name}/{path.name}"})
    return out


def main() -> None:
    rows = curve()
    with (HERE / "curve.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| family trials (pile + packed) | pile GSR / DR | packed GSR / DR | pile DR, % of the SE(3) ceiling "
             "| packed DR, % of it |", "|---|---|---|---|---|"]
    for label in dict.fromkeys(r["point"] for r in rows):
        pile, packed = (next(r for r in rows if r["point"] == label and r["scene"] == s) for s in SCENES)
        lines.append(f"| {label} | {pile['GSR %']:.1f} / {pile['DR %']:.1f} "
                     f"| {packed['GSR %']:.1f} / {packed['DR %']:.1f} | {pile['DR % of the SE(3) ceiling']} "
                     f"| {packed['DR % of the SE(3) ceiling']} |")
    (HERE / "curve.md").write_text("\n".join(lines) + "\n")
    ceiling = _ceiling()
    with figure(HERE / "curve.png", 1, 2, figsize=(9, 4.8), tight=False) as (fig, axes):
        for ax, metric in zip(axes, ("GSR", "DR")):
            for scene, colour in zip(SCENES, ("tab:orange", "tab:blue")):
                for head, style in STYLE.items():
                    points = [r for r in rows if r["scene"] == scene and r["curve"] == head]
                    ax.errorbar([r["family trials"] for r in points], [r[f"{metric} %"] for r in points],
                                yerr=[r[f"{metric} std"] for r in points], fmt=style, capsize=3, color=colour,
                                mfc="none" if head in SHARED else colour, label=f"{scene}, {head}")
                for _, _, _, label, marker in BESIDE:
                    r = next(r for r in rows if r["scene"] == scene and r["point"] == label)
                    ax.errorbar([r["family trials"]], [r[f"{metric} %"]], yerr=[r[f"{metric} std"]], fmt=marker,
                                capsize=3, color=colour, mfc="none", label=f"{scene}, {label}")
                if metric == "DR":
                    ax.axhline(ceiling[scene], color=colour, ls="--", lw=1, label=f"{scene} SE(3) ceiling")
            ax.set_xscale("log")
            ax.set_xlabel("random family trials (pile + packed)")
            ax.set_ylabel(f"{metric} % (mean +- std over 5 seed groups)")
        fig.suptitle("the patch CNN against the family trials it saw (GIGA's protocol)")
        fig.legend(*axes[1].get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=7)
        fig.subplots_adjust(bottom=0.36, wspace=0.3)
    print((HERE / "curve.md").read_text())


if __name__ == "__main__":
    main()
