"""Benchmarks that print figures (speed is measured here, never asserted by a test)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.files import Digest
from selfsup_grasp.learning.registry import privileged_provider
from selfsup_grasp.perception.roi import BackgroundModel, RoiSettings
from selfsup_grasp.pipeline.trials import learn_background, observe, random_attempts, settle_scene
from selfsup_grasp.policies.base import Observation, Policy, decide
from selfsup_grasp.policies.registry import make_policy
from selfsup_grasp.sim.grasp import PHASES
from selfsup_grasp.sim.scene import SceneSpec, World


def bench_sim(scene: SceneSpec, scenes: int, per_scene: int, seed: int = 0,
              renders: int = 20) -> dict[str, float | str]:
    """Lift-labelled attempts/s with and without scene reuse, render time per frame, one attempt
    by phase (steps and ms, medians over the attempts), and PyBullet's raw stepping rate on the
    same settled scenes: `limit_ratio` is an attempt's time over what its steps alone take."""
    world = World(scene)
    try:
        figures: dict[str, float | str] = {"objects_per_scene": float(np.mean(scene.objects.count))}
        phases: dict[str, list[tuple[int, float]]] = {name: [] for name in PHASES}
        totals = []
        for reuse in (True, False):
            start = time.perf_counter()
            n = 0
            for attempt in random_attempts(world, seed, scenes, per_scene, reuse=reuse):
                n += 1
                if reuse:
                    for name, value in attempt.outcome.phases.items():
                        phases[name].append(value)
                    totals.append((attempt.outcome.steps, sum(v[1] for v in attempt.outcome.phases.values())))
            figures[f"attempts_per_s_{'reuse' if reuse else 'no_reuse'}"] = n / (time.perf_counter() - start)
        for name, values in phases.items():
            if values:
                figures[f"{name}_steps"] = float(np.median([v[0] for v in values]))
                figures[f"{name}_ms"] = 1000 * float(np.median([v[1] for v in values]))
        steps, seconds = np.array(totals, float).T if totals else (np.zeros(1), np.zeros(1))
        figures["attempt_steps"], figures["attempt_ms"] = float(np.median(steps)), 1000 * float(np.median(seconds))
        figures["raw_step_ms"] = raw_step_ms(world, seed, scenes, int(figures["attempt_steps"]))
        figures["limit_ratio"] = figures["attempt_ms"] / (figures["attempt_steps"] * figures["raw_step_ms"])
        world.sample_scene(seeding.SCENE.rng(seed, 0))
        times = []
        for _ in range(renders):
            start = time.perf_counter()
            world.render()
            times.append(time.perf_counter() - start)
        figures["render_ms"] = 1000 * statistics.median(times)
        figures["renderer"] = world.renderer.name
        return figures
    finally:
        world.close()


def raw_step_ms(world: World, seed: int, scenes: int, steps: int) -> float:
    """PyBullet's own stepping (ms per step, median over the scenes) on the settled scenes with
    the gripper parked: the limit of any attempt of that many steps."""
    per_step = []
    for k in range(scenes):
        scene = settle_scene(world, seed, k)
        world.restore(scene.state)
        start = time.perf_counter()
        world.step(max(1, steps))
        per_step.append((time.perf_counter() - start) / max(1, steps))
        world.discard(scene.state)
    return 1000 * float(np.median(per_step))


@dataclass
class BenchFrames:
    """Settled frames of a scene and the MOG background, the same for every policy timed; and,
    per frame, the simulator truth any oracle among them asks for (computed beside the frames,
    never timed: it is the simulator's, not the policy's)."""

    spec: SceneSpec
    background: BackgroundModel
    frames: list
    truth: list[dict[str, Any]] = field(default_factory=list)

    def observation(self, i: int, privileged: str | None = None) -> tuple[Observation, float]:
        """What a policy sees of frame `i` (cycling), its MOG regions found now, and their ms."""
        frame = self.frames[i % len(self.frames)]
        start = time.perf_counter()
        _, regions = self.background.regions(frame.rgb)
        mog = 1000 * (time.perf_counter() - start)
        observation = observe(frame, self.spec.camera, self.spec.reach_bounds, [r.mask for r in regions])
        if privileged is not None:
            observation = replace(observation, privileged=self.truth[i % len(self.frames)][privileged])
        return observation, mog


def bench_frames(scene: str, frames: int = 5, seed: int = 0, privileged: frozenset[str] = frozenset()) -> BenchFrames:
    spec = SceneSpec.load(scene)
    world = World(spec)
    try:
        background = learn_background(world, RoiSettings(), seeding.BACKGROUND.rng(seed))
        providers = {what: privileged_provider(what)(spec.name, world) for what in privileged}
        settled, truth = [], []
        for k in range(frames):
            state = settle_scene(world, seed, k)
            settled.append(state.frame)
            truth.append({what: provide() for what, provide in providers.items()})
            world.discard(state.state)
    finally:
        world.close()
    return BenchFrames(spec, background, settled, truth)


def decision_times(policy: Policy, bench: BenchFrames, decisions: int = 10, seed: int = 0) -> dict[str, float]:
    """The one timing loop: a policy's decisions through the Policy seam, MOG regions included,
    cycling over the frames; medians and 90th percentiles (ms) of the total, processing,
    inference, and each stage the policy reports (`Decision.stages_ms`). A first decision on each
    frame goes untimed: it pays for setting up kernels for that frame's shapes (a robot pays it
    once), which made a policy timed alone look up to 1.5x slower than beside others (issue 49)."""
    series: dict[str, list[float]] = {"total": [], "processing": [], "inference": [], "regions (MOG)": []}
    for i in range(-len(bench.frames), decisions):
        if i <= -len(bench.frames) or i == 0:
            policy.reset(seed)
        observation, mog = bench.observation(i, policy.privileged)
        decision = decide(policy, observation)
        if i < 0:
            continue
        for name, value in (("processing", mog + decision.processing_ms), ("inference", decision.inference_ms),
                            ("total", mog + decision.processing_ms + decision.inference_ms), ("regions (MOG)", mog),
                            *((k, v) for k, v in decision.stages_ms.items() if k != "inference")):
            series.setdefault(name, []).append(value)
    return {f"{name}_{q}": float(np.percentile(values, p)) for name, values in series.items()
            for q, p in (("median", 50), ("p90", 90))}


def bench_policies(specs: list[str], scene: str = "random_test5", frames: int = 5, decisions: int = 10,
                   seed: int = 0, after_each: Callable[[str], dict[str, float]] | None = None
                   ) -> list[dict[str, float | str]]:
    """Per policy spec: `decision_times` on the same frames and threads for every policy; and
    `after_each(spec)`'s figures, taken right after that policy's (the same minute's machine)."""
    policies = [make_policy(text) for text in specs]
    bench = bench_frames(scene, frames, seed, frozenset(p.privileged for p in policies if p.privileged))
    rows = []
    for text, policy in zip(specs, policies):
        rows.append({"policy": text, **decision_times(policy, bench, decisions, seed)})
        rows[-1].update(after_each(text) if after_each else {})
    return rows


class _Stopwatch:
    """A worker whose task `(n, doomed, mark)` returns the wall time it started; the doomed task
    writes that time to `mark` and kills its own process, once (its retry finds the mark)."""

    def __init__(self, config: Any) -> None:
        pass

    def run(self, task: tuple[int, bool, str]) -> tuple[int, float]:
        import os
        import signal
        from pathlib import Path

        n, doomed, mark = task
        now = time.time()
        if doomed and not Path(mark).exists():
            Path(mark).write_text(repr(now))
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(0.2)
        return n, now

    def close(self) -> None:
        pass


def decision_digest(spec: str, bench: BenchFrames, decisions: int = 100, seed: int = 7) -> dict[str, Any]:
    """Every decision of a policy on the same settled frames as one digest: the action, its score
    and reason, and every candidate and candidate score, to the bit. A speed change that keeps the
    digest changed nothing the policy chooses or reports."""
    import dataclasses

    policy = make_policy(spec)
    policy.reset(seed)
    h, candidates, acted = Digest(), 0, 0
    for i in range(decisions):
        decision = decide(policy, bench.observation(i, policy.privileged if bench.truth else None)[0])
        action = None if decision.action is None else dataclasses.astuple(decision.action)
        h.update(repr((action, decision.score, decision.reason)))
        for array in (decision.candidates, decision.candidate_scores):
            if array is not None:
                h.update(array)
        candidates += 0 if decision.candidate_scores is None else decision.candidate_scores.size
        acted += decision.action is not None
    return {"digest": h.hex(16), "actions": acted, "candidate_scores": candidates}


def bench_worker_death(pool: Any, tasks: int = 8) -> dict[str, float]:
    """How fast the pool gets over a worker killed mid-task (SIGKILL): seconds from the death to
    the rerun's start on a new worker, and what a new worker's start costs alone (the first
    answer of a fresh job), so that the noticing is the difference."""
    import tempfile
    from pathlib import Path

    from selfsup_grasp.pipeline.scene_jobs import run_tasks

    def timed(count: int, doomed: int | None) -> Iterator[tuple[int, float]]:
        return run_tasks(_Stopwatch, None, [(n, n == doomed, mark) for n in range(count)], pool, desc="worker death",
                         unit="task", progress=False)

    with tempfile.TemporaryDirectory() as tmp:
        mark = str(Path(tmp) / "died")
        start = time.time()
        first = min(t for _, t in timed(2, None))
        answers = dict(timed(tasks, 1))
        died = float(Path(mark).read_text())
    return {"worker start (s)": first - start, "death to rerun (s)": answers[1] - died}
