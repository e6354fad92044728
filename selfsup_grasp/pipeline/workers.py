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

A worker that dies (killed by the OOM killer, a segfault inside PyBullet) is noticed and its
task rerun on a fresh one, up to `Pool.retries` times: since a task's result depends on the task
alone, the rerun gives what the lost run would have. A task that kills its worker every time is
given up: the others go on, and the job ends with `WorkerDied` naming it. Fault injection for
tests and soaks: `SELFSUP_GRASP_KILL_TASK=i[:n]` makes a worker SIGKILL itself the first n
(default 1) times it is given the job's i-th task.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait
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


KILL_TASK = "SELFSUP_GRASP_KILL_TASK"


def _doomed() -> Callable[[int, int], bool]:
    """Whether the fault-injection variable dooms a task's try: (index, tries so far) -> bool."""
    text = os.environ.get(KILL_TASK)
    if not text:
        return lambda index, tried: False
    index, _, times = text.partition(":")
    try:
        doomed, count = int(index), int(times or 1)
    except ValueError:
        raise ConfigError(f"{KILL_TASK}={text!r}: expected a task index and an optional count, e.g. '3' or '3:2'") \
            from None
    return lambda index, tried: index == doomed and tried < count


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _serve(factory: Callable[[Any], Worker], config: Any, connection: Any) -> None:
    """A worker process: build the worker, then answer (index, die, task) messages with
    (index, ok, result or error) until told to stop (None). Ctrl-C is the driver's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    single_thread()
    try:
        worker = factory(config)
    except BaseException as exc:
        connection.send((None, False, _shippable(exc)))
        return
    try:
        while (message := connection.recv()) is not None:
            index, die, task = message
            if die:
                _die()
            try:
                answer = (index, True, worker.run(task))
            except BaseException as exc:
                answer = (index, False, _shippable(exc))
            connection.send(answer)
    except EOFError:  # the driver went away
        pass
    finally:
        worker.close()


def _shippable(exc: BaseException) -> BaseException:
    """The error with its worker-side traceback as a note, or a RuntimeError saying what it was
    where the error itself does not pickle."""
    import pickle

    text = "".join(traceback.format_exception(exc))
    try:
        pickle.dumps(exc)
    except Exception:
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    exc.add_note(f"in the worker process:\n{text}")
    return exc


@dataclass(frozen=True)
class FailedTask:
    """A task whose worker died on every try."""

    index: int
    task: Any
    tries: int
    exit: str
    """How the last worker ended: 'signal SIGKILL', 'exit code 1', ..."""


class WorkerDied(RuntimeError):
    """Tasks given up after their worker died `Pool.retries` + 1 times; every other task's
    result was delivered first."""

    def __init__(self, failed: list[FailedTask]):
        self.failed = failed
        shown = "; ".join(f"task {f.task!r} (the job's #{f.index}): {f.tries} tries, {f.exit}" for f in failed[:10])
        more = f" and {len(failed) - 10} more" if len(failed) > 10 else ""
        super().__init__(f"{len(failed)} task(s) killed their worker on every try: {shown}{more}")


def _exit_text(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"


@dataclass(frozen=True)
class Pool:
    """Where a job's scene tasks run: `workers` processes here ('local'), or as many Ray actors
    on a local Ray or the cluster at `ray_address` ('ray'). Where they run changes no result."""

    workers: int = 2
    backend: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    retries: int = 2
    """Times a task is rerun on a fresh worker after its worker died (not after an error it raised)."""

    def __post_init__(self) -> None:
        if self.workers <= 0:
            raise ConfigError(f"workers must be > 0, got {self.workers}")
        if self.retries < 0:
            raise ConfigError(f"retries must be >= 0, got {self.retries}")
        if self.backend not in ("local", "ray"):
            raise ConfigError(f"backend must be 'local' or 'ray', got {self.backend!r}")


def as_pool(pool: Pool | int) -> Pool:
    """A job's pool: a `Pool`, or an int, that many local processes (1: this process)."""
    return pool if isinstance(pool, Pool) else Pool(pool)


def _lost(index: int, why: str, tasks: Sequence[Any], tries: list[int], todo: deque[int],
          failed: list[FailedTask], retries: int) -> None:
    """A task whose worker died: back to the front of the queue for a fresh worker, or given up
    (recorded with why) once it has been rerun `retries` times."""
    tries[index] += 1
    if tries[index] <= retries:
        todo.appendleft(index)
    else:
        failed.append(FailedTask(index, tasks[index], tries[index], why))


def map_tasks(factory: Callable[[Any], Worker], config: Any, tasks: Sequence[Any],
              pool: Pool | int) -> Iterator[Any]:
    """Results of `tasks` on the pool (an int: that many local processes; 1: this process)."""
    pool = as_pool(pool)
    if not tasks:
        return
    if pool.backend == "ray":
        yield from _map_ray(factory, config, tasks, pool)
        return
    if pool.workers == 1 or len(tasks) == 1:  # one task: starting a process would cost more than it runs
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):  # as a worker would run; restored afterwards
            worker = factory(config)
            try:
                for task in tasks:
                    yield worker.run(task)
            finally:
                worker.close()
        return
    yield from _map_processes(factory, config, tasks, pool)


def _map_processes(factory: Callable[[Any], Worker], config: Any, tasks: Sequence[Any], pool: Pool) -> Iterator[Any]:
    """Tasks one at a time to each of `pool.workers` processes, results as they come; a dead
    worker (its pipe closed without an answer) is replaced and its task rerun."""
    context, doomed = _start_method(), _doomed()
    todo, tries, failed = deque(range(len(tasks))), [0] * len(tasks), []
    holding: dict[Any, tuple[Any, int | None]] = {}  # pipe -> (process, index of its task)

    def start() -> None:
        mine, theirs = context.Pipe()
        process = context.Process(target=_serve, args=(factory, config, theirs), daemon=True)
        process.start()
        theirs.close()
        holding[mine] = (process, None)

    def give(pipe: Any) -> None:
        index = todo.popleft()
        holding[pipe] = (holding[pipe][0], index)
        pipe.send((index, doomed(index, tries[index]), tasks[index]))

    try:
        for _ in range(min(pool.workers, len(tasks))):
            start()
        for pipe in list(holding):
            give(pipe)
        while busy := [pipe for pipe, (_, index) in holding.items() if index is not None]:
            ready = set(wait(busy + [holding[pipe][0].sentinel for pipe in busy]))
            for pipe in busy:
                process, index = holding[pipe]
                if pipe not in ready and process.sentinel not in ready:
                    continue
                try:  # a dead worker's pipe reads as closed, or (killed as it started) stays silent
                    answer, ok, value = pipe.recv() if pipe.poll() else (None, None, None)
                except (EOFError, ConnectionError):
                    ok = None
                if ok is None:  # the worker died holding `index`
                    process.join()
                    pipe.close()
                    del holding[pipe]
                    _lost(index, _exit_text(process.exitcode), tasks, tries, todo, failed, pool.retries)
                    if todo:
                        start()
                        give(next(reversed(holding)))
                    continue
                if not ok:
                    raise value
                holding[pipe] = (process, None)
                if todo:
                    give(pipe)
                yield value
        if failed:
            raise WorkerDied(sorted(failed, key=lambda f: f.index))
    finally:
        for pipe, (process, index) in holding.items():
            if index is None:
                try:
                    pipe.send(None)
                except (BrokenPipeError, OSError):
                    pass
            else:
                process.terminate()
        for pipe, (process, _) in holding.items():
            process.join(timeout=10)
            if process.is_alive():
                process.kill()
                process.join()
            pipe.close()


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

    def run(self, die: bool, task: Any) -> Any:
        if die:
            _die()
        return self.worker.run(task)

    def ready(self) -> None:
        """Answered once the actor is built: a replacement gets work only then."""


def _map_ray(factory: Callable[[Any], Worker], config: Any, tasks: Sequence[Any], pool: Pool) -> Iterator[Any]:
    """As `_map_processes`, on Ray actors: an actor that dies is replaced and its task rerun by
    whichever actor is free first (Ray tells of the death in under a second; a new actor takes
    10-20 s to start on 2 busy cores, so the rerun does not wait for it)."""
    try:
        import ray
        from ray.exceptions import RayActorError
    except ImportError:
        raise ConfigError("backend 'ray' needs Ray: pip install 'selfsup-grasp[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=pool.ray_address, include_dashboard=False, log_to_driver=False,
                 num_cpus=None if pool.ray_address else pool.workers)
    doomed = _doomed()
    todo, tries, failed = deque(range(len(tasks))), [0] * len(tasks), []
    running: dict[Any, tuple[Any, int | None]] = {}  # result ref -> (actor, index of its task; None: starting)
    actor_class = ray.remote(num_cpus=1)(_RayWorker)

    def give(actor: Any) -> None:
        index = todo.popleft()
        running[actor.run.remote(doomed(index, tries[index]), tasks[index])] = (actor, index)

    try:
        for _ in range(min(pool.workers, len(tasks))):
            give(actor_class.remote(factory, config))
        while running:
            [done], _ = ray.wait(list(running), num_returns=1)
            actor, index = running.pop(done)
            try:
                value = ray.get(done)
            except RayActorError as exc:  # the actor died holding `index` (or while starting)
                if index is not None:
                    _lost(index, f"actor died ({type(exc).__name__})", tasks, tries, todo, failed, pool.retries)
                if todo:
                    replacement = actor_class.remote(factory, config)
                    running[replacement.ready.remote()] = (replacement, None)
                continue
            if todo:
                give(actor)
            if index is not None:
                yield value
        if failed:
            raise WorkerDied(sorted(failed, key=lambda f: f.index))
    finally:
        for actor, _ in running.values():
            ray.kill(actor)
        if started:
            ray.shutdown()
