"""Tasks in a pool of processes, each with its own worker (its own PyBullet client).

A worker is built once per process from a picklable config (`factory(config)`) and answers
`run(task)`; results come back in completion order, and the driver alone writes them, so a
task's result may depend only on the task (never on which worker ran it, or when).
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol


class Worker(Protocol):
    def run(self, task: Any) -> Any: ...

    def close(self) -> None: ...


_worker: Worker | None = None


def single_thread() -> None:
    """One BLAS / torch thread per worker: the workers are the parallelism."""
    from threadpoolctl import threadpool_limits
    threadpool_limits(1)


def _init(factory: Callable[[Any], Worker], config: Any) -> None:
    global _worker
    single_thread()
    _worker = factory(config)


def _run(task: Any) -> Any:
    return _worker.run(task)


def map_tasks(factory: Callable[[Any], Worker], config: Any, tasks: Sequence[Any], workers: int) -> Iterator[Any]:
    """Results of `tasks`, in a spawn pool of `workers` processes (or in this one for 1)."""
    if not tasks:
        return
    if workers == 1:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):  # as a worker would run; restored afterwards
            worker = factory(config)
            try:
                for task in tasks:
                    yield worker.run(task)
            finally:
                worker.close()
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(min(workers, len(tasks)), initializer=_init, initargs=(factory, config)) as pool:
        yield from pool.imap_unordered(_run, tasks, chunksize=1)
