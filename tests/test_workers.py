"""The worker pool can run each task in a fork of its prepared worker: the answer comes back,
an error comes back as the error, and the worker's own state never sees a task."""

from __future__ import annotations

import os

import pytest

from selfsup_grasp.pipeline.workers import ForkEachTask, Pool, map_tasks


class Counter:
    """Counts the tasks it ran: in a fork, every task sees the count the worker was built with."""

    def __init__(self, start: int):
        self.count, self.pid = start, os.getpid()

    def run(self, task: int) -> tuple[int, int, bool]:
        if task < 0:
            raise ValueError(f"task {task} is negative")
        self.count += 1
        return task, self.count, os.getpid() != self.pid

    def close(self) -> None:
        pass


def test_every_task_starts_from_the_prepared_worker():
    worker = ForkEachTask(Counter(10))
    assert [worker.run(t) for t in range(3)] == [(0, 11, True), (1, 11, True), (2, 11, True)]
    assert worker.worker.count == 10  # the worker itself ran nothing
    with pytest.raises(ValueError, match="task -1 is negative"):
        worker.run(-1)


def test_the_pool_forks_when_told_to():
    forked = sorted(map_tasks(Counter, 0, [0, 1, 2], Pool(1, fork_each_task=True)))
    assert forked == [(0, 1, True), (1, 1, True), (2, 1, True)]
    plain = sorted(map_tasks(Counter, 0, [0, 1, 2], Pool(1)))
    assert plain == [(0, 1, False), (1, 2, False), (2, 3, False)]
