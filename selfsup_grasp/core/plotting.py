"""One matplotlib set-up for every plot: the file-only Agg backend (no screen on these
machines), laid out, saved whole, closed."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from selfsup_grasp.core.files import atomic_path


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, imported only when a plot is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@contextmanager
def figure(path: str | Path, *grid: int, dpi: int = 100, tight: bool = True, **subplots: Any) -> Iterator[tuple]:
    """`(fig, axes)` of `plt.subplots(*grid, **subplots)`; when the block ends the figure is laid
    out (`tight`), written to `path` and closed (closed also when the block fails)."""
    plt = pyplot()
    fig, axes = plt.subplots(*grid, **subplots)
    try:
        yield fig, axes
        if tight:
            fig.tight_layout()
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
