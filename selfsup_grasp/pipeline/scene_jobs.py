"""The one driver of every scene-parallel job: a task list run on the pool under one progress
bar (rate and ETA). `run_tasks` yields each result as it comes back; `run_jobs` runs the tasks of
many jobs as one list, each job's worker built once per process and kept for its next task, so a
comparison's workers load a model once, not once per table; `run_scene_job` is `run_tasks` for a
resumable job whose driver stores each result, with the run's wall time and workers recorded.
Campaigns, robot tests, comparisons, ceilings, label sets, candidate labels, test sets,
calibration, label noise and pictures all run here; each says only its tasks and what it keeps."""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from selfsup_grasp.data.sqlite_store import SqliteStore
from selfsup_grasp.pipeline.workers import Pool, Worker, as_pool, map_tasks


def run_tasks(factory: Callable[[Any], Worker], config: Any, tasks: Sequence[Any], pool: Pool | int, *,
              desc: str, unit: str, progress: bool = True, total: int | None = None, done: int = 0,
              units: Callable[[Any], int] | None = None, postfix: Callable[[int], dict[str, str]] | None = None,
              leave: bool = False) -> Iterator[Any]:
    """Results of `tasks` on `pool` (workers built by `factory(config)`), in completion order;
    the bar counts `unit`s from `done` to `total` (default: a unit a task), `units(result)` of
    them a result (default 1), with `postfix(units so far)` beside it."""
    from tqdm import tqdm

    bar = tqdm(total=len(tasks) + done if total is None else total, initial=done, unit=unit, desc=desc,
               disable=not progress, mininterval=1.0, smoothing=0.1, leave=leave)
    counted = 0
    try:
        for result in map_tasks(factory, config, tasks, pool):
            new = 1 if units is None else units(result)
            counted += new
            bar.update(new)
            if postfix is not None:
                bar.set_postfix(postfix(counted), refresh=False)
            yield result
    finally:
        bar.close()


@dataclass(frozen=True)
class JobTask:
    """One task of one of many jobs run as one list: `item` for the worker `factory(config)`;
    `key` says the driver whose it is (it comes back beside the result)."""

    key: Hashable
    factory: Callable[[Any], Worker]
    config: Any
    item: Any


class _JobsWorker:
    """Answers the tasks of many jobs: the worker of the job at hand is built when its first
    task comes and kept until another job's does (the driver orders tasks job by job)."""

    def __init__(self, _: None):
        self.job: tuple[Any, Any] | None = None
        self.worker: Worker | None = None

    def run(self, task: JobTask) -> tuple[Hashable, Any]:
        job = (task.factory, task.config)
        if job != self.job:
            self.close()
            self.worker, self.job = task.factory(task.config), job
        return task.key, self.worker.run(task.item)

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()
        self.worker = self.job = None


def run_jobs(tasks: Sequence[JobTask], pool: Pool | int, *, desc: str, unit: str,
             progress: bool = True) -> Iterator[tuple[Hashable, Any]]:
    """(key, result) of every task of many jobs, on one pool started once for all of them."""
    yield from run_tasks(_JobsWorker, None, tasks, pool, desc=desc, unit=unit, progress=progress)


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
    pool = as_pool(pool)
    start, added = time.perf_counter(), 0

    def kept(result: Any) -> int:
        nonlocal added
        added += (new := keep(result))
        return new

    for _ in run_tasks(factory, config, tasks, pool, desc=desc, unit=unit, progress=progress, total=total, done=done,
                       units=kept, postfix=postfix, leave=True):
        pass
    seconds = time.perf_counter() - start
    if added:  # a rerun with nothing left to do costs the job nothing
        store.add_wall_seconds(seconds, pool.workers)
    return JobRun(added, seconds)
