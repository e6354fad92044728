"""The worker pool: every task's answer comes back once, one worker runs in this process and
more in processes of their own, a task's error comes back as that error, and a bad pool is a
clear error."""

from __future__ import annotations

import os

import pytest

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.pipeline.workers import KILL_TASK, Pool, WorkerDied, map_tasks


class Counter:
    """Counts the tasks it ran, and says in which process."""

    def __init__(self, start: int):
        self.count = start

    def run(self, task: int) -> tuple[int, int, int]:
        if task < 0:
            raise ValueError(f"task {task} is negative")
        self.count += 1
        return task, self.count, os.getpid()

    def close(self) -> None:
        pass


def test_one_worker_runs_every_task_here_in_order():
    assert list(map_tasks(Counter, 10, [0, 1, 2], Pool(1))) == [(t, 11 + t, os.getpid()) for t in range(3)]


def test_two_workers_answer_every_task_once_from_their_own_processes():
    answers = sorted(map_tasks(Counter, 0, list(range(6)), Pool(2)))
    assert [a[0] for a in answers] == list(range(6))
    pids = {a[2] for a in answers}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2
    assert sum(max(a[1] for a in answers if a[2] == pid) for pid in pids) == 6  # each ran its share once


def test_a_task_error_comes_back_as_that_error():
    for pool in (Pool(1), Pool(2)):
        with pytest.raises(ValueError, match="task -1 is negative"):
            list(map_tasks(Counter, 0, [0, -1], pool))


def test_a_bad_pool_is_a_clear_error():
    with pytest.raises(ConfigError, match="workers must be > 0, got 0"):
        Pool(0)
    with pytest.raises(ConfigError, match="backend must be 'local' or 'ray', got 'slurm'"):
        Pool(2, backend="slurm")


def test_a_killed_worker_is_replaced_and_its_task_rerun(monkeypatch):
    """SIGKILL of the worker holding the job's 4th task (what the OOM killer does): the task
    comes back from a fresh worker, and every task's answer comes back exactly once."""
    monkeypatch.setenv(KILL_TASK, "3")
    answers = sorted(map_tasks(Counter, 0, list(range(8)), Pool(2)))
    assert [a[0] for a in answers] == list(range(8))
    assert len({a[2] for a in answers}) >= 2  # the task that killed one worker came back from another


def test_a_task_that_kills_every_worker_is_named_and_the_rest_delivered(monkeypatch):
    monkeypatch.setenv(KILL_TASK, "3:99")
    delivered = []
    with pytest.raises(WorkerDied) as caught:
        for answer in map_tasks(Counter, 0, list(range(8)), Pool(2, retries=2)):
            delivered.append(answer[0])
    assert sorted(delivered) == [0, 1, 2, 4, 5, 6, 7]
    [failed] = caught.value.failed
    assert (failed.index, failed.task, failed.tries, failed.exit) == (3, 3, 3, "signal SIGKILL")
    assert "task 3 (the job's #3): 3 tries, signal SIGKILL" in str(caught.value)
    with pytest.raises(ConfigError, match="retries must be >= 0"):
        Pool(2, retries=-1)
    monkeypatch.setenv(KILL_TASK, "three")
    with pytest.raises(ConfigError, match="SELFSUP_GRASP_KILL_TASK='three'"):
        list(map_tasks(Counter, 0, [0, 1], Pool(2)))


def test_a_worker_that_cannot_start_is_its_error():
    with pytest.raises(ValueError, match="task -1 is negative"):
        list(map_tasks(Broken, -1, [0, 1], Pool(2)))


class Broken(Counter):
    def __init__(self, start: int):
        super().__init__(start)
        self.run(start)


@pytest.mark.slow
def test_ray_replaces_a_dead_actor_and_names_a_task_that_always_kills(monkeypatch, ray_local):
    monkeypatch.setenv(KILL_TASK, "2")
    answers = sorted(map_tasks(Counter, 0, list(range(6)), Pool(2, backend="ray")))
    assert [a[0] for a in answers] == list(range(6))
    monkeypatch.setenv(KILL_TASK, "2:99")
    delivered = []
    with pytest.raises(WorkerDied) as caught:
        for answer in map_tasks(Counter, 0, list(range(6)), Pool(2, backend="ray", retries=1)):
            delivered.append(answer[0])
    assert sorted(delivered) == [0, 1, 3, 4, 5]
    assert [(f.index, f.tries) for f in caught.value.failed] == [(2, 2)]
