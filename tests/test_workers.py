"""The worker pool: every task's answer comes back once, one worker runs in this process and
more in processes of their own, a task's error comes back as that error, and a bad pool is a
clear error."""

from __future__ import annotations

import os

import pytest

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.pipeline.workers import Pool, map_tasks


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
