"""The one worker pool of every scene-parallel job: processes on this machine, or Ray actors on
this machine or a cluster (`Pool(backend="ray", ray_address=...)`), each with its own worker
(its own PyBullet client).

A worker is built once per process from a picklable config (`factory(config)`) and answers
`run(task)`; results come back in completion order, and the driver alone writes them, so a
task's result may depend only on the task (never on which worker ran it, where, or when).

A scene settles the same in any process, whatever it simulated before: the one object that
did not (random_urdfs/168, all NaN vertices, whose bounding box Bullet read from the memory
before its vertex array) is never drawn (experiments/results/refactor_17, "The state that
carried over").
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.memory import keep_freed_memory


class Worker(Protocol):
    def run(self, task: Any) -> Any: ...

    def close(self) -> None: ...


_worker: Worker | None = None


def single_thread() -> None:
    """A worker process's set-up: one BLAS / torch / OpenCV thread (the workers are the
    parallelism), and freed memory kept for reuse as in the command's own process."""
    import cv2
    from threadpoolctl import threadpool_limits
    threadpool_limits(1)
    cv2.setNumThreads(1)
    keep_freed_memory()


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
    with _start_method().Pool(min(workers, len(tasks)), initializer=_init,
                              initargs=(factory, config)) as processes:
        yield from processes.imap_unordered(_run, tasks, chunksize=1)


PRELOADED = ("selfsup_grasp.sim", "torch", "cv2", "scipy.spatial", "sklearn.svm")
"""What the fork server imports once, so that a pool's process starts in ~20 ms instead of ~1 s."""


def _start_method() -> multiprocessing.context.BaseContext:
    """Fresh processes, by forking a server that has imported the heavy libraries and never
    simulated or run torch (so a worker starts as clean as a spawned one); spawn where the
    platform has no fork server."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(PRELOADED))
    return context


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
