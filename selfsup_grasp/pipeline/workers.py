"""The one worker pool of every scene-parallel job: processes on this machine, or Ray actors on
this machine or a cluster (`Pool(backend="ray", ray_address=...)`), each with its own worker
(its own PyBullet client).

A worker is built once per process from a picklable config (`factory(config)`) and answers
`run(task)`; results come back in completion order, and the driver alone writes them, so a
task's result may depend only on the task (never on which worker ran it, where, or when).
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from selfsup_grasp.core.config import ConfigError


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


@dataclass(frozen=True)
class Pool:
    """Where a job's scene tasks run: `workers` processes here ('local'), or as many Ray actors
    on a local Ray or the cluster at `ray_address` ('ray'). Where they run changes no result."""

    workers: int = 2
    backend: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    one_here: bool = True
    """One local worker runs in this process (False: in a fresh process of its own)."""

    def __post_init__(self) -> None:
        if self.workers <= 0:
            raise ConfigError(f"workers must be > 0, got {self.workers}")
        if self.backend not in ("local", "ray"):
            raise ConfigError(f"backend must be 'local' or 'ray', got {self.backend!r}")


def map_tasks(factory: Callable[[Any], Worker], config: Any, tasks: Sequence[Any],
              pool: Pool | int) -> Iterator[Any]:
    """Results of `tasks` on the pool (an int: that many local processes; 1: this process)."""
    pool = pool if isinstance(pool, Pool) else Pool(pool)
    if not tasks:
        return
    if pool.backend == "ray":
        yield from _map_ray(factory, config, tasks, pool)
        return
    workers = pool.workers
    if workers == 1 and pool.one_here:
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


class _RayWorker:
    """A worker in a Ray actor: one BLAS thread, built once from the config like a process's."""

    def __init__(self, factory: Callable[[Any], Worker], config: Any):
        single_thread()
        self.worker = factory(config)

    def run(self, task: Any) -> Any:
        return self.worker.run(task)


def _map_ray(factory: Callable[[Any], Worker], config: Any, tasks: Sequence[Any], pool: Pool) -> Iterator[Any]:
    try:
        import ray
        from ray.util import ActorPool
    except ImportError:
        raise ConfigError("backend 'ray' needs Ray: pip install 'selfsup-grasp[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=pool.ray_address, include_dashboard=False, log_to_driver=False,
                 num_cpus=None if pool.ray_address else pool.workers)
    try:
        actor = ray.remote(num_cpus=1)(_RayWorker)
        actors = [actor.remote(factory, config) for _ in range(min(pool.workers, len(tasks)))]
        yield from ActorPool(actors).map_unordered(lambda a, task: a.run.remote(task), tasks)
    finally:
        if started:
            ray.shutdown()
