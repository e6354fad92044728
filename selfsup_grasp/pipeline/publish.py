"""A reproduction as the repository keeps it: the run's tables, plots, logs and step records
copied into a results folder (stores, models and cells stay in `runs/`), and the README's results
table written from the run's headline comparisons, so the table a reader sees is the run's.

    selfsup-grasp publish runs/reproduce_small experiments/results/small --readme README.md
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

KEPT = (".md", ".csv", ".png", ".html", ".json", ".txt", ".log")
"""What a published run keeps: what a reader opens. Stores, models and arrays stay in runs/."""
LARGEST = 2_000_000
"""Bytes: a larger file (a long log) stays in runs/ too."""
LEFT = ("cells",)
"""Folders left behind: a comparison's or table's cached cells (episodes, trained nets)."""
PICTURES = "pictures"
"""A comparison's thumbnails: kept where its report or tables show them, the rest left in runs/."""
HEADLINES = ("comparison", "giga")
"""The steps whose comparison.csv the README's table is made of, in its column order."""
BEGIN = "<!-- results: written by `selfsup-grasp publish` from the committed run; rerun it, do not edit -->"
END = "<!-- /results -->"


def publish(run: Path, dest: Path) -> list[Path]:
    """Copy what a reader opens of a finished run into `dest` (emptied first, so a step that no
    longer exists leaves nothing behind); returns the files written."""
    if not (run / "index.md").is_file():
        raise FileNotFoundError(f"{run}: no index.md; run `selfsup-grasp reproduce` to its end first")
    if dest.exists():
        shutil.rmtree(dest)
    shown = _pictures_shown(run)
    written = []
    for path in sorted(run.rglob("*")):
        relative = path.relative_to(run)
        if (not path.is_file() or path.suffix not in KEPT or path.stat().st_size > LARGEST
                or any(part in LEFT for part in relative.parts)
                or (PICTURES in relative.parts and path.resolve() not in shown)):
            continue
        target = dest / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, target)
        written.append(target)
    return written


def _pictures_shown(run: Path) -> set[Path]:
    """Every picture a page of the run links (`src="..."` or a Markdown image), resolved."""
    import re

    shown = set()
    for page in [*run.rglob("*.html"), *run.rglob("*.md")]:
        for target in re.findall(r'src="([^"]+)"|!\[[^\]]*\]\(([^)]+)\)', page.read_text(errors="replace")):
            link = next(t for t in target if t)
            shown.add((page.parent / link).resolve())
    return shown


def _figure(cell: str) -> str:
    """'85.0% [79.4, 89.3] (170/200)' -> '85.0'; '71.8 +- 3.1' -> '71.8'; '-' stays."""
    head = cell.split("%")[0].split("+-")[0].strip()
    return "-" if head in ("", "-", "nan") else head


def headline_table(run: Path) -> tuple[list[str], list[list[str]]]:
    """One row per method (and ceiling row) of the run's headline comparisons, one column per
    table: success on single objects, success / completion in clutter, GSR / DR under GIGA's
    protocol; then the decision time the comparisons were timed with (median / p90 ms)."""
    columns: list[str] = []
    cells: dict[str, dict[str, str]] = {}
    times: dict[str, str] = {}
    for step in HEADLINES:
        path = run / step / "comparison.csv"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: the run has no {step!r} step's table")
        giga = {r["table"] + r["method"]: r for r in _rows(run / step / "giga.csv")}
        for row in _rows(path):
            table, method = row["table"], row["method"]
            if table not in columns:
                columns.append(table)
            measured = giga.get(table + method)
            if measured:
                value = f"{_figure(measured['GSR % (mean +- std over seeds)'])} / " \
                        f"{_figure(measured['DR % (mean +- std over seeds)'])}"
            elif row["completion"] == "-":
                value = _figure(row["success"])
            else:
                value = f"{_figure(row['success'])} / {_figure(row['completion'])}"
            cells.setdefault(method, {})[table] = value
            if row.get("processing ms (median / p90)", "-") != "-":
                times.setdefault(method, _total_ms(run, method) or "-")
    header = ["method", *columns, "decision ms (median / p90)"]
    rows = [[method, *(by_table.get(t, "") for t in columns), times.get(method, "-")]
            for method, by_table in cells.items()]
    return header, rows


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _total_ms(run: Path, method: str) -> str | None:
    path = run / "decisions" / "decision_times.json"
    if not path.is_file():
        return None
    figures = json.loads(path.read_text())["methods"].get(method)
    return None if figures is None else f"{figures['total_median']:.1f} / {figures['total_p90']:.1f}"


def readme_block(run: Path, shown_as: str) -> str:
    """The README's results table (between its markers), with the line that says where it is from."""
    from selfsup_grasp.evaluation.tables import markdown_table

    header, rows = headline_table(run)
    return "\n".join([BEGIN, "", f"From [{shown_as}]({shown_as}/index.md) (its `index.md` names the machine, the "
                      "commit and each step's time). Success %, clutter success / completion %, GSR / DR % (mean "
                      "over GIGA's 5 seed groups); the intervals and paired tests are in its tables.", "",
                      markdown_table(header, rows).rstrip("\n"), "", END])


def readme_with(readme_text: str, block: str, where: str = "README.md") -> str:
    """The README with its results block replaced by `block`."""
    if readme_text.count(BEGIN) != 1 or readme_text.count(END) != 1:
        raise ValueError(f"{where}: needs one results block, {BEGIN!r} ... {END!r}")
    before, rest = readme_text.split(BEGIN)
    return before + block + rest.split(END, 1)[1]


def readme_block_of(readme_text: str) -> str:
    """The results block as the README holds it now."""
    return BEGIN + readme_text.split(BEGIN, 1)[1].split(END, 1)[0] + END


INDEX_NOTE = """Every folder here that holds an `index.md` is a reproduction's output, copied by
`selfsup-grasp publish` (its `index.md`: the machine, the commit, each step's command and time);
`selfsup-grasp reproduce PRESET --out runs/X --dry-run` says what remaking it costs. The other
entries were made by hand before `reproduce` could make them; each says its own commands, and a
chapter (`experiments/reproduce/`) remakes it. What was measured when, and why: docs/history.md."""


def title_of(entry: Path) -> str:
    """An entry's first Markdown heading: its index.md, README.md or first .md file's."""
    candidates = ([entry / "index.md", entry / "README.md", *sorted(entry.glob("*.md"))] if entry.is_dir()
                  else [entry])
    for path in candidates:
        if path.is_file() and path.suffix == ".md":
            for line in path.read_text().splitlines():
                if line.startswith("# "):
                    return line[2:].strip()
    return "-"


def results_index(results: Path) -> str:
    """`experiments/results/README.md`: the runs first, then every other entry, one line each."""
    from selfsup_grasp.evaluation.tables import markdown_table

    entries = sorted(p for p in results.iterdir() if p.name != "README.md" and (p.is_dir() or p.suffix == ".md"))
    runs = [p for p in entries if (p / "index.md").is_file()]
    rows = [(f"[{p.name}/]({p.name}/index.md)" if p in runs else f"[{p.name}]({p.name})",
             "reproduction" if p in runs else "by hand", title_of(p)) for p in runs + [p for p in entries
                                                                                       if p not in runs]]
    return "\n".join(["# Results", "", INDEX_NOTE, "", markdown_table(["entry", "made by", "title"], rows).rstrip(),
                      ""]) + "\n"
