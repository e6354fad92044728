"""The comparison report: one table (Markdown, CSV, HTML), bar charts with intervals, the
failure taxonomy per method and pictures of attempts, in one self-contained page.

Pure: it reads per-episode numbers, never the simulator. Success rate = successful grasps /
attempts (single objects: successes / scenes); completion rate = objects removed / objects
placed (95% Wilson intervals). The
paired test is against the best method of the table (highest completion in clutter, highest
success on single objects) on the same scene seeds: Wilcoxon signed-rank on per-table
completion in clutter, the exact McNemar test on single-object success.
"""

from __future__ import annotations

import html
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from selfsup_grasp.core.plotting import figure
from selfsup_grasp.evaluation.stats import PairedComparison, Rate
from selfsup_grasp.evaluation.tables import write_table


@dataclass
class MethodResult:
    """One method on one table: per-episode numbers, decision times, outcomes, pictures."""

    method: str
    table: str
    kind: str
    """'clutter' or 'single'."""
    placed: list[int]
    removed: list[int]
    successes: list[int]
    attempts: list[int]
    processing_ms: list[float]
    inference_ms: list[float]
    kinds: Counter
    pictures: list[str] = field(default_factory=list)
    """Paths (relative to the report) of pictures of attempts, outcome in the name's colour."""
    picture_kinds: list[str] = field(default_factory=list)
    groups: int = 1
    """Seed groups the episodes fall into, in order (GIGA: 5 seeds of 100 rounds)."""
    success_tilts: list[float] = field(default_factory=list)
    """Approach tilt from straight down (degrees) of every successful grasp."""

    def per_group(self) -> tuple[np.ndarray, np.ndarray]:
        """GSR and DR (%) of each seed group, pooled over its rounds as VGN / GIGA pool them:
        successful grasps / attempts, objects removed / objects placed."""
        n = len(self.placed) // self.groups
        chunks = [slice(g * n, (g + 1) * n) for g in range(self.groups)]
        gsr = [100 * sum(self.successes[c]) / max(1, sum(self.attempts[c])) for c in chunks]
        dr = [100 * sum(self.removed[c]) / max(1, sum(self.placed[c])) for c in chunks]
        return np.array(gsr), np.array(dr)

    @property
    def success(self) -> Rate:
        """Successful grasps / attempts; on single objects successes / scenes (a policy that
        sees nothing to grasp fails that scene)."""
        if self.kind == "single":
            return Rate(sum(s > 0 for s in self.successes), len(self.successes))
        return Rate(sum(self.successes), sum(self.attempts))

    @property
    def completion(self) -> Rate:
        return Rate(sum(self.removed), sum(self.placed))

    @property
    def per_episode(self) -> np.ndarray:
        """What the paired test pairs: completion per table, or success per scene."""
        if self.kind == "single":
            return np.array([s > 0 for s in self.successes], bool)
        return np.array([r / p if p else 0.0 for r, p in zip(self.removed, self.placed)])


@dataclass
class Ceiling:
    """What some grasp of this gripper lifts at the start of each round of a clutter table (the
    dense oracle sweep): planar, and where swept SE(3) (planar or tilted); each method's DR is
    given as a share of the widest one."""

    table: str
    placed: list[int]
    planar: list[int]
    any_pose: list[int] | None = None
    """Objects some planar, tilted or candidate-frame grasp lifts (None: planar sweep only)."""
    groups: int = 1
    points: int = 8
    """Pixels per object, each tried at the 18 angles."""
    tilted: int = 0
    """Tilted grasps per object no planar grasp lifts."""
    frames: int = 0
    """A learner's candidate frames per object no planar or tilted grasp lifts."""

    def rows(self) -> list[tuple[str, list[int]]]:
        """(name, objects liftable per round) of each ceiling swept, the widest last."""
        rows = [(f"ceiling, planar: some planar grasp lifts it at the start ({self.points} points x 18 angles)",
                 self.planar)]
        if self.any_pose is not None:
            tried = ([f"one of {self.tilted} tilted grasps (up to 60 deg)"] * bool(self.tilted)
                     + [f"one of {self.frames} labeller frames"] * bool(self.frames))
            rows.append((f"ceiling, SE(3): ... or {' or '.join(tried)}", self.any_pose))
        return rows

    def per_group(self, liftable: list[int] | None = None) -> np.ndarray:
        """A ceiling's DR (%) of each seed group, pooled as a method's (default: the widest)."""
        liftable = self.rows()[-1][1] if liftable is None else liftable
        n = len(self.placed) // self.groups
        chunks = [slice(g * n, (g + 1) * n) for g in range(self.groups)]
        return np.array([100 * sum(liftable[c]) / max(1, sum(self.placed[c])) for c in chunks])


def paired_against(best: MethodResult, other: MethodResult) -> str:
    if other is best:
        return "best"
    a, b = best.per_episode, other.per_episode
    if len(a) != len(b):
        return "not paired (different episode counts)"
    if best.kind == "single":
        return str(PairedComparison.of(a, b))
    from scipy.stats import wilcoxon

    d = b - a
    if not np.any(d):
        return "equal on every table"
    p = wilcoxon(b, a, zero_method="zsplit").pvalue
    return f"{100 * np.mean(d):+.1f} points completion, Wilcoxon p = {p:.3g}"


def _ms(values: list[float]) -> tuple[str, str]:
    if not values:
        return "-", "-"
    return f"{np.median(values):.1f}", f"{np.percentile(values, 90):.1f}"


HEADER = ["table", "method", "success", "completion", "paired vs best", "processing ms (median / p90)",
          "inference ms (median / p90)", "training data", "data collection (wall)", "training time"]


def comparison_rows(results: list[MethodResult], costs: dict[str, dict[str, str]],
                    reference: str | None = None, timings: dict[str, dict[str, float]] | None = None,
                    ceilings: list[Ceiling] = ()) -> list[tuple]:
    """A row per (table, method), and a table's ceiling last where one was swept; the paired test
    is against `reference` (a method's name), or the table's best method where none is named.
    The time columns are the episodes' own, or, given `timings` (method -> `bench policies`
    figures, ms), the controlled bench's."""
    rows = []
    for table in dict.fromkeys(r.table for r in results):
        mine = [r for r in results if r.table == table]
        named = [r for r in mine if r.method == reference]
        best = named[0] if named else max(mine, key=lambda r: (r.success if r.kind == "single" else r.completion).value)
        for r in mine:
            cost = costs.get(r.method, {})
            paired = "reference" if named and r is best else paired_against(best, r)
            rows.append((table, r.method, str(r.success), str(r.completion) if r.kind == "clutter" else "-",
                         paired, *(_episode_times(r) if timings is None else _bench_times(timings.get(r.method))),
                         cost.get("data", "-"), cost.get("data_time", "-"), cost.get("train_time", "-")))
        for c in (c for c in ceilings if c.table == table):
            rows += [(table, name, "-", str(Rate(sum(liftable), sum(c.placed))), "-", "-", "-", "-", "-", "-")
                     for name, liftable in c.rows()]
    return rows


def _episode_times(r: MethodResult) -> tuple[str, str]:
    return " / ".join(_ms(r.processing_ms)), " / ".join(_ms(r.inference_ms))


def _bench_times(figures: dict[str, float] | None) -> tuple[str, str]:
    if figures is None:
        return "-", "-"
    return tuple(f"{figures[f'{part}_median']:.1f} / {figures[f'{part}_p90']:.1f}"
                 for part in ("processing", "inference"))


EPISODE_TIMES_HEADER = ["table", "method", "processing ms (median / p90)", "inference ms (median / p90)", "attempts"]


GIGA_HEADER = ["table", "method", "GSR % (mean +- std over seeds)", "DR % (mean +- std over seeds)", "seeds",
               "successes from the side (approach tilted > 30 deg)", "median tilt of successes (deg)"]


CEILING_COLUMN = "DR as % of the ceiling (the widest swept; mean +- std over seeds)"


def _spread(values: np.ndarray) -> str:
    return f"{values.mean():.1f} +- {values.std():.1f}"


def giga_rows(results: list[MethodResult], ceilings: list[Ceiling] = ()) -> list[tuple]:
    """GIGA's Table I columns for clutter tables: GSR and DR per seed group, mean +- std
    (population std, numpy's default), and how steeply each method's successes came in; with
    `ceilings`, each table's ceiling row and every DR as a share of it, seed group by group."""
    rows = []
    for table in dict.fromkeys(r.table for r in results if r.kind == "clutter"):
        ceiling = next((c for c in ceilings if c.table == table), None)
        for r in (r for r in results if r.table == table):
            gsr, dr = r.per_group()
            tilts = np.array(r.success_tilts)
            side = f"{int((tilts > 30).sum())} / {len(tilts)}" if len(tilts) else "-"
            median = f"{np.median(tilts):.0f}" if len(tilts) else "-"
            share = () if not ceilings else ("-",) if ceiling is None else (
                _spread(100 * dr / np.maximum(ceiling.per_group(), 1e-9)),)
            rows.append((r.table, r.method, _spread(gsr), _spread(dr), r.groups, side, median, *share))
        if ceiling is not None:
            rows += [(table, name, "-", _spread(ceiling.per_group(liftable)), ceiling.groups, "-", "-",
                      _spread(100 * ceiling.per_group(liftable) / np.maximum(ceiling.per_group(), 1e-9)))
                     for name, liftable in ceiling.rows()]
    return rows


def tilt_histogram(results: list[MethodResult], path: Path) -> Path | None:
    """Per clutter table, a histogram of the approach tilt of each method's successes."""
    tables = list(dict.fromkeys(r.table for r in results if r.kind == "clutter"))
    if not tables:
        return None
    bins = np.arange(0, 91, 5)
    with figure(path, 1, len(tables), figsize=(max(6, 4.5 * len(tables)), 3.6), squeeze=False) as (fig, axes):
        for ax, table in zip(axes[0], tables):
            for r in (r for r in results if r.table == table and r.success_tilts):
                counts, _ = np.histogram(r.success_tilts, bins)
                ax.step(bins[:-1], counts, where="post", label=r.method)
            ax.set_yscale("symlog", linthresh=1)  # a few side grasps show beside hundreds from above
            ax.set_xlim(0, 90)
            ax.set_xlabel("approach tilt of successful grasps (deg from straight down)")
            ax.set_ylabel("successes")
            ax.set_title(table, fontsize=9)
            ax.legend(fontsize=6)
    return path


def taxonomy_rows(results: list[MethodResult]) -> tuple[list[str], list[tuple]]:
    kinds = sorted({k for r in results for k in r.kinds}, key=lambda k: (k != "lifted", k))
    rows = []
    for r in results:
        total = sum(r.kinds.values())
        rows.append((r.table, r.method, total, *(f"{r.kinds.get(k, 0)} ({100 * r.kinds.get(k, 0) / max(1, total):.0f}%)"
                                                 for k in kinds)))
    return ["table", "method", "attempts", *kinds], rows


def bar_chart(results: list[MethodResult], path: Path) -> Path:
    """Success and completion per method and table, with 95% intervals."""
    tables = list(dict.fromkeys(r.table for r in results))
    with figure(path, 1, len(tables), figsize=(max(6, 3.2 * len(tables) + 2), 4), squeeze=False) as (fig, axes):
        for ax, table in zip(axes[0], tables):
            mine = [r for r in results if r.table == table]
            x = np.arange(len(mine))
            for offset, (label, rate) in enumerate((("success", lambda r: r.success),
                                                    ("completion", lambda r: r.completion))):
                if label == "completion" and mine[0].kind == "single":
                    continue
                values = [rate(r) for r in mine]
                centre = np.array([v.value for v in values])
                low = centre - np.array([v.interval[0] for v in values])
                high = np.array([v.interval[1] for v in values]) - centre
                ax.bar(x + 0.4 * offset - 0.2, 100 * centre, 0.38, yerr=100 * np.vstack([low, high]), capsize=3,
                       label=label)
            ax.set_xticks(x, [r.method for r in mine], rotation=35, ha="right", fontsize=8)
            ax.set_ylim(0, 100)
            ax.set_title(table, fontsize=9)
            ax.set_ylabel("%")
            ax.legend(fontsize=7)
    return path


def _html_table(header: list[str], rows: list[tuple], cls: str) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 1400px; }}
table {{ border-collapse: collapse; margin: 1em 0; font-size: 13px; }}
th, td {{ border: 1px solid #bbb; padding: 3px 7px; text-align: left; }}
th {{ background: #eee; }}
figure {{ display: inline-block; margin: 4px; font-size: 11px; text-align: center; }}
figure img {{ width: 240px; border: 1px solid #999; }}
</style></head>
<body data-images="pending">
<h1>{title}</h1>
<p>{rule}. Success = successful grasps / attempts (single objects: successes / scenes); completion = objects
removed / objects placed; 95% Wilson
intervals; paired tests against the best method of each table on the same scene seeds. Markdown and CSV beside
this page: <a href="comparison.md">comparison.md</a>, <a href="comparison.csv">comparison.csv</a>,
<a href="taxonomy.md">taxonomy.md</a>.</p>
{table}
<h2>Success and completion</h2>
<img id="bars" src="bars.png" alt="success and completion per method with 95% intervals">
{giga}
<h2>What happened, attempt by attempt (failure taxonomy)</h2>
{taxonomy}
<h2>Sample attempts (scene before the grasp, the chosen grasp drawn: green lifted, red failed)</h2>
{pictures}
<script>
// For people and for the test: how many of the page's images loaded.
window.addEventListener("load", function () {{
  var images = Array.from(document.images);
  var loaded = images.filter(function (i) {{ return i.complete && i.naturalWidth > 0; }}).length;
  document.body.setAttribute("data-images", loaded + "/" + images.length);
}});
</script>
</body></html>
"""


def write_report(title: str, results: list[MethodResult], out: Path, costs: dict[str, dict[str, str]],
                 rule: str, per_seed: bool = False, reference: str | None = None,
                 timings: dict[str, Any] | None = None, ceilings: list[Ceiling] = ()) -> Path:
    """comparison.md/.csv, taxonomy.md/.csv, bars.png and report.html under `out`; with
    `per_seed` (GIGA's protocol) also giga.md/.csv and tilt.png. Paired tests are against
    `reference` where one is named, else against each table's best. Given `timings` (a `bench
    policies --out` file's content), the time columns are the bench's, the title says which bench
    on which machine, and the episodes' own times go to episode_times.md/.csv for the record.
    `ceilings` (clutter tables' planar ceilings) add a row per table and GIGA's DR as a share."""
    methods = timings["methods"] if timings else None
    rows = comparison_rows(results, costs, reference, methods, ceilings)
    header = HEADER if reference is None else [h if h != "paired vs best" else f"paired vs {reference}"
                                               for h in HEADER]
    if timings:
        title = f"{title} (decision times: {timings['note']})"
        write_table(out, "episode_times", EPISODE_TIMES_HEADER,
                    [(r.table, r.method, *_episode_times(r), len(r.processing_ms)) for r in results],
                    title="Decision times inside the episodes (beside the other workers: for the record)")
    write_table(out, "comparison", header, rows, title=title)
    tax_header, tax_rows = taxonomy_rows(results)
    write_table(out, "taxonomy", tax_header, tax_rows, title=f"{title}: what happened per attempt")
    bar_chart(results, out / "bars.png")
    giga = ""
    rows_giga = giga_rows(results, ceilings) if per_seed else []
    giga_header = GIGA_HEADER + [CEILING_COLUMN] * bool(ceilings)
    if rows_giga:
        write_table(out, "giga", giga_header, rows_giga, title=f"{title}: GSR and DR per seed, as GIGA's Table I")
        tilt_histogram(results, out / "tilt.png")
        giga = ("<h2>As GIGA's Table I: GSR and DR, mean +- std over seeds, and how steep the successes were</h2>"
                + _html_table(giga_header, rows_giga, "giga")
                + '<img id="tilt" src="tilt.png" alt="approach tilt of each method\'s successful grasps">')
    pictures = []
    for r in results:
        figures = "".join(f'<figure><img src="{html.escape(p)}" alt="{html.escape(r.method)}"><figcaption>'
                          f"{html.escape(k)}</figcaption></figure>" for p, k in zip(r.pictures, r.picture_kinds))
        if figures:
            pictures.append(f"<h3>{html.escape(r.method)} on {html.escape(r.table)}</h3>{figures}")
    page = PAGE.format(title=html.escape(title), rule=html.escape(rule), table=_html_table(header, rows, "main"),
                       taxonomy=_html_table(tax_header, tax_rows, "taxonomy"), pictures="\n".join(pictures),
                       giga=giga)
    path = out / "report.html"
    path.write_text(page)
    return path
