"""The one driver of a resumable scene job: its pending tasks on the pool, each result stored
by the driver alone as it comes back, a progress bar with rate and ETA, and the run's wall time
and worker count recorded in the store. Campaigns, S4G label sets and candidate labels run on it;
each says only which tasks are pending and how a result is stored."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from selfsup_grasp.data.sqlite_store import SqliteStore
from selfsup_grasp.pipeline.workers import Pool, Worker, as_pool, map_tasks


@dataclass
class JobRun:
    added: int
    """Units (trials, scenes) this run stored."""
    seconds: float


def run_scene_job(store: SqliteStore, factory: Callable[[Any], Worker], config: Any, tasks: Sequence[Any],
                  pool: Pool | int, keep: Callable[[Any], int], *, total: int, done: int, desc: str, unit: str,
                  progress: bool = True, postfix: Callable[[int], dict[str, str]] | None = None) -> JobRun:
    """Run `tasks` on `pool` (workers built by `factory(config)`) and `keep` each result in
    `store` (returning the units it added); the bar counts `unit`s from `done` to `total`, with
    `postfix(units added so far)` beside it."""
    from tqdm import tqdm

    pool = as_pool(pool)
    bar = tqdm(total=total, initial=done, unit=unit, desc=desc, disable=not progress, mininterval=1.0, smoothing=0.1)
    start, added = time.perf_counter(), 0
    for result in map_tasks(factory, config, tasks, pool):
        new = keep(result)
        added += new
        bar.update(new)
        if postfix is not None:
            bar.set_postfix(postfix(added), refresh=False)
    bar.close()
    seconds = time.perf_counter() - start
    if added:  # a rerun with nothing left to do costs the job nothing
        store.add_wall_seconds(seconds, pool.workers)
    return JobRun(added, seconds)
