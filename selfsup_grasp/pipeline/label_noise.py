"""How often the gripper-sensed label agrees with the simulator's truth, and a picture of the
random grasps it counts."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.pipeline.scene_jobs import run_tasks
from selfsup_grasp.pipeline.trials import (
    Attempt,
    attempt_from_state,
    random_attempts,
    random_scene_grasps,
    settle_scene,
)
from selfsup_grasp.pipeline.workers import Pool
from selfsup_grasp.sim.grasp import PROTOCOLS
from selfsup_grasp.sim.scene import SceneSpec, World
from selfsup_grasp.viz import GREEN, RED, draw_grasp, save_rgb


@dataclass
class LabelNoise:
    """Counts over attempts: label (gripper-sensed) against truth (an object rose)."""

    attempts: int = 0
    invalid: int = 0
    confusion: Counter = field(default_factory=Counter)
    """(sensed, truth) -> count, valid attempts only."""
    reasons: Counter = field(default_factory=Counter)
    """Why attempts failed or were invalid."""
    seconds: float = 0.0

    def add(self, attempt: Attempt) -> None:
        o = attempt.outcome
        self.attempts += 1
        self.seconds += attempt.seconds
        if not o.valid:
            self.invalid += 1
        else:
            self.confusion[(o.success, o.lifted_truth)] += 1
        if o.reason:
            self.reasons[o.reason.split(" (")[0].split(" [")[0]] += 1

    @classmethod
    def of(cls, attempts: Iterable[Attempt]) -> "LabelNoise":
        noise = cls()
        for attempt in attempts:
            noise.add(attempt)
        return noise

    @property
    def valid(self) -> int:
        return self.attempts - self.invalid

    @property
    def success(self) -> Rate:
        return Rate(self.confusion[(True, True)] + self.confusion[(True, False)], self.valid)

    @property
    def agreement(self) -> Rate:
        return Rate(self.confusion[(True, True)] + self.confusion[(False, False)], self.valid)

    @property
    def invalid_share(self) -> Rate:
        return Rate(self.invalid, self.attempts)

    def rows(self) -> list[tuple[str, str]]:
        c = self.confusion
        return [
            ("attempts", str(self.attempts)),
            ("valid attempts", str(self.valid)),
            ("invalid share", str(self.invalid_share)),
            ("success rate (gripper-sensed)", str(self.success)),
            ("truth: an object rose", str(Rate(c[(True, True)] + c[(False, True)], self.valid))),
            ("label agrees with truth", str(self.agreement)),
            ("sensed success, nothing rose", str(c[(True, False)])),
            ("sensed failure, an object rose", str(c[(False, True)])),
            ("attempts/s (this process)", f"{self.attempts / self.seconds:.1f}" if self.seconds else "-"),
        ]


@dataclass
class ProtocolPairs:
    """The same random grasps executed from the same snapshots by two grasp protocols: each
    one's label noise, and how often their labels agree (`sim.grasp.PROTOCOLS`)."""

    protocols: tuple[str, str]
    noise: dict[str, LabelNoise]
    pairs: Counter = field(default_factory=Counter)
    """(first's label, second's label) -> count, attempts valid under both."""
    steps: dict[str, list[int]] = field(default_factory=dict)
    differences: list[tuple[int, int, str, str]] = field(default_factory=list)
    """(scene, attempt, first's kind, second's kind) wherever the labels differ."""

    @property
    def agreement(self) -> Rate:
        return Rate(self.pairs[(True, True)] + self.pairs[(False, False)], sum(self.pairs.values()))

    def rows(self) -> list[tuple[str, ...]]:
        a, b = self.protocols
        rows = [(name, va, vb) for (name, va), (_, vb) in zip(self.noise[a].rows(), self.noise[b].rows())]
        rows.append(("physics steps per attempt (median)", *(f"{np.median(self.steps[n]):.0f}" for n in (a, b))))
        rows.append((f"labels agree, {a} vs {b} (valid under both)", str(self.agreement), ""))
        rows.append((f"success under {a} only / {b} only", str(self.pairs[(True, False)]),
                     str(self.pairs[(False, True)])))
        return rows


@dataclass(frozen=True)
class _NoiseJob:
    scene: SceneSpec
    seed: int
    per_scene: int
    protocols: tuple[str, ...]
    fresh_contacts: bool = False


class _NoiseWorker:
    """Scene k's random grasps, each executed once by each protocol from the same snapshot."""

    def __init__(self, job: _NoiseJob):
        self.job, self.world = job, World(job.scene)

    def run(self, scene_index: int) -> tuple[int, list[list[Attempt]]]:
        job, world = self.job, self.world
        scene, decisions = random_scene_grasps(world, job.seed, scene_index, job.per_scene)
        tried = []
        for j, decision in enumerate(decisions):
            by_protocol = []
            for name in job.protocols:
                start = time.perf_counter()
                outcome = attempt_from_state(world, scene, decision.action, PROTOCOLS[name], job.fresh_contacts)
                by_protocol.append(Attempt(scene_index, j, decision, outcome, time.perf_counter() - start))
            tried.append(by_protocol)
        world.discard(scene.state)
        return scene_index, tried

    def close(self) -> None:
        self.world.close()


def _noise_runs(scene: SceneSpec, attempts: int, per_scene: int, seed: int, protocols: tuple[str, ...],
                pool: Pool | int, progress: bool, fresh_contacts: bool = False) -> Iterable[list[Attempt]]:
    """Each random grasp's attempts, one per protocol, in scene order whatever the pool."""
    for name in protocols:
        if name not in PROTOCOLS:
            raise ValueError(f"protocol {name!r}: not one of {sorted(PROTOCOLS)}")
    scenes = -(-attempts // per_scene)
    job = _NoiseJob(scene, seed, per_scene, protocols, fresh_contacts)
    results: dict[int, list[list[Attempt]]] = dict(run_tasks(
        _NoiseWorker, job, list(range(scenes)), pool, desc="label noise", unit="try", progress=progress,
        total=scenes * per_scene, units=lambda result: len(result[1]), leave=True))
    for k in range(scenes):
        yield from results[k]


def measure_label_noise(scene: SceneSpec, attempts: int, per_scene: int, seed: int,
                        progress: bool = True, pool: Pool | int = 1) -> LabelNoise:
    """Random grasps at objects, each gripper-sensed label counted against the simulator's truth."""
    name = scene.physics.protocol
    return LabelNoise.of(tried[0] for tried in _noise_runs(scene, attempts, per_scene, seed, (name,), pool, progress))


def compare_protocols(scene: SceneSpec, against: str, attempts: int, per_scene: int, seed: int,
                      progress: bool = True, pool: Pool | int = 1, fresh_contacts: bool = True) -> ProtocolPairs:
    """The scene's protocol and `against` on the same grasps from the same snapshots (the same
    protocol twice measures how far a replay from a snapshot repeats itself). With
    `fresh_contacts` (the default) every attempt starts from its snapshot alone, not from the
    contacts the attempt before it left (`World.restore`), so a difference is the protocols'."""
    names = (scene.physics.protocol, against if against != scene.physics.protocol else f"{against} again")
    result = ProtocolPairs(names, {n: LabelNoise() for n in names}, steps={n: [] for n in names})
    runs = _noise_runs(scene, attempts, per_scene, seed, (scene.physics.protocol, against), pool, progress,
                       fresh_contacts)
    for first, second in runs:
        for name, attempt in zip(names, (first, second)):
            result.noise[name].add(attempt)
            result.steps[name].append(attempt.outcome.steps)
        if first.outcome.valid and second.outcome.valid:
            result.pairs[(first.outcome.success, second.outcome.success)] += 1
            if first.outcome.success != second.outcome.success:
                result.differences.append((first.scene_index, first.attempt_index, first.outcome.kind,
                                           second.outcome.kind))
    return result


def random_grasps_picture(scene: SceneSpec, seed: int, attempts: int, out: str | Path) -> tuple[Path, int, int]:
    """A head-camera image of one settled scene with random grasps drawn (green: the gripper
    sensed success, red: failure); returns (path, grasps, successes)."""
    world = World(scene)
    try:
        image = settle_scene(world, seed, 0).frame.rgb.copy()
        tried = list(random_attempts(world, seed, 1, attempts))
        for attempt in tried:
            o = attempt.outcome
            draw_grasp(image, scene.camera.intrinsics, scene.camera.world_from_camera, o.pose.position,
                       o.pose.rotation, GREEN if o.success else RED, world.gripper.spec)
    finally:
        world.close()
    return save_rgb(out, image, scale=2), len(tried), sum(a.outcome.success for a in tried)
