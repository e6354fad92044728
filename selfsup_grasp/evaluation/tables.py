"""Result tables written as Markdown (for people) and CSV (for programs)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(map(str, header)) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(map(str, row)) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def write_table(folder: str | Path, name: str, header: Sequence[str], rows: Sequence[Sequence[object]],
                title: str = "") -> tuple[Path, Path]:
    """Write `name.md` and `name.csv` under `folder`; returns both paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    md, csv_path = folder / f"{name}.md", folder / f"{name}.csv"
    md.write_text((f"# {title}\n\n" if title else "") + markdown_table(header, rows))
    with csv_path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    return md, csv_path
