"""Robot tests in simulation: any Policy, episode by episode, in the env.

An episode is one env reset (seeded, so every policy meets the same scenes) and then grasps
until its rule ends it: one grasp (single-grasp tests), or clutter removal, where what the
gripper holds leaves the table and the run ends when the table is clear, when the policy sees
nothing to grasp, at the attempt cap, or after K consecutive failures. The runner knows nothing
of how a policy decides (VGN's clutter experiment takes its planner the same way).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.files import content_hash
from selfsup_grasp.core.resources import resolve
from selfsup_grasp.env import TabletopGrasp6DoFEnv, TabletopGraspEnv
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learning.registry import privileged_provider
from selfsup_grasp.perception.roi import BackgroundModel, RoiSettings
from selfsup_grasp.pipeline.scene_jobs import run_tasks
from selfsup_grasp.pipeline.trials import Attempt, learn_background
from selfsup_grasp.pipeline.workers import Pool
from selfsup_grasp.policies.base import Observation, Policy, decide
from selfsup_grasp.policies.registry import PolicySpec, parse_spec
from selfsup_grasp.sim.camera import RGBD


@dataclass(frozen=True)
class EpisodeRule:
    """When an episode ends (besides a clear table)."""

    max_attempts: int
    max_consecutive_failures: int | None = None
    """K: end after K failed grasps in a row; None: no such rule."""


@dataclass(frozen=True)
class AttemptRecord:
    """One decision and what came of it."""

    success: bool
    score: float | None
    reason: str
    """The outcome's reason ('' on success), or why the policy chose nothing."""
    processing_ms: float
    inference_ms: float
    executed: bool = True
    kind: str = ""
    """What happened (`sim.grasp.FAILURE_KINDS`, 'lifted', 'two objects grasped'); '' if not executed."""
    approach_tilt_deg: float | None = None
    """How far the executed approach leaned from straight down (0: top-down; 90: from the side)."""

    @classmethod
    def of(cls, attempt: Attempt) -> "AttemptRecord":
        """What an episode keeps of an executed attempt."""
        decision, outcome = attempt.decision, attempt.outcome
        return cls(outcome.success, decision.score, outcome.reason, decision.processing_ms, decision.inference_ms,
                   kind=outcome.kind, approach_tilt_deg=attempt.approach_tilt_deg)


@dataclass
class Episode:
    seed: int
    objects: int
    """Objects on the table after the reset."""
    objects_left: int = 0
    attempts: list[AttemptRecord] = field(default_factory=list)
    end: str = ""
    """'cleared', 'nothing to grasp', 'attempt cap' or 'consecutive failures'."""
    fell_off: int = 0
    """Objects that left the table (knocked off, or dropped outside it)."""
    out_of_reach: int = 0
    """Objects left on the table outside the reach at the end."""

    @property
    def removed(self) -> int:
        """Objects the gripper took off the table (those that fell off do not count)."""
        return self.objects - self.objects_left - self.fell_off

    @property
    def executed(self) -> list[AttemptRecord]:
        return [a for a in self.attempts if a.executed]

    @property
    def successes(self) -> int:
        return sum(a.success for a in self.executed)


class RobotTest:
    """One scene kind in the env, with the MOG background learned once, running any policy."""

    def __init__(self, scene: str, policy_kind: str = "planar", roi: RoiSettings | None = None, seed: int = 0):
        env_class = TabletopGrasp6DoFEnv if policy_kind == "pose" else TabletopGraspEnv
        self.env = env_class(scene)
        self.spec = self.env.scene_spec
        self.background: BackgroundModel = learn_background(self.env.world, roi or RoiSettings(),
                                                            seeding.BACKGROUND.rng(seed))
        self.truth: dict[str, Callable[[], object]] = {}

    def observation(self, frame: RGBD, privileged: str | None = None) -> Observation:
        _, regions = self.background.regions(frame.rgb)
        camera = self.spec.camera
        return Observation(frame.rgb, frame.depth, camera.intrinsics, camera.world_from_camera, self.spec.reach_bounds,
                           tuple(r.mask for r in regions), self.privileged(privileged))

    def privileged(self, what: str | None):
        """The simulator truth an oracle asks for (None for every real method)."""
        if what is None:
            return None
        if what not in self.truth:
            self.truth[what] = privileged_provider(what)(self.spec.name, self.env.world)
        return self.truth[what]()

    def episode(self, policy: Policy, seed: int, index: int, rule: EpisodeRule,
                on_attempt: Callable[[np.ndarray, Attempt], None] | None = None) -> Episode:
        """Reset to scene `seed + index`, seed the policy for the episode, grasp until the rule
        ends it: each decision goes to `env.attempt` as the policy's own action, its outcome comes
        back typed. `on_attempt(rgb_before, attempt)` sees every executed attempt (pictures)."""
        env = self.env
        _, info = env.reset(seed=seed + index)
        frame = env.frame
        policy.reset(seeding.EPISODE_POLICY.entropy(seed, index))
        episode = Episode(seed=seed + index, objects=info["objects_left"], objects_left=info["objects_left"],
                          out_of_reach=info["objects_out_of_reach"])
        failures = 0
        while True:
            start = time.perf_counter()
            decision = decide(policy, self.observation(frame, policy.privileged))
            if decision.action is None:
                episode.attempts.append(AttemptRecord(False, None, decision.reason, decision.processing_ms,
                                                      decision.inference_ms, executed=False))
                episode.end = "nothing to grasp"
                break
            before = frame.rgb
            attempt = Attempt(index, len(episode.attempts), decision, env.attempt(decision.action),
                              time.perf_counter() - start)
            frame = env.frame
            if on_attempt is not None:
                on_attempt(before, attempt)
            success = attempt.outcome.success
            episode.attempts.append(AttemptRecord.of(attempt))
            episode.objects_left = len(env.world.objects)
            episode.fell_off, episode.out_of_reach = env.objects_fallen, env.objects_out_of_reach()
            policy.feedback(decision, success)
            failures = 0 if success else failures + 1
            if env.terminated:
                episode.end = "cleared"
            elif len(episode.executed) >= rule.max_attempts:
                episode.end = "attempt cap"
            elif rule.max_consecutive_failures is not None and failures >= rule.max_consecutive_failures:
                episode.end = "consecutive failures"
            if episode.end:
                break
        return episode

    def close(self) -> None:
        self.env.close()


THUMBNAIL_PX = 120
"""Side of the square cut around each pictured grasp (px of the head camera), shown at 2x."""


@dataclass(frozen=True)
class EpisodeJob:
    """What every episode of one (policy spec, scene) run shares; picklable, so a worker builds
    its policy and robot test from it once."""

    policy: PolicySpec | Policy
    """A policy spec, read once by the driver, or a Policy (built there; it must pickle to reach
    other workers)."""
    scene: str
    seed: int
    rule: EpisodeRule
    pictures: int = 0
    """Attempts pictured in each of the first three episodes (the driver keeps the first few)."""


class _Kept(OrderedDict):
    """What a process keeps built for its next job: up to `size` values, the least recently
    used dropped (and closed, where it closes) first."""

    def __init__(self, size: int):
        super().__init__()
        self.size = size

    def built(self, key: Any, build: Callable[[], Any]) -> Any:
        if key not in self:
            self[key] = build()
            while len(self) > self.size:
                dropped = self.popitem(last=False)[1]
                if hasattr(dropped, "close"):
                    dropped.close()
        self.move_to_end(key)
        return self[key]


_SHARED_TESTS = _Kept(6)
"""Robot tests a process keeps for the next job on the same scenes (a comparison's tables, each
planar and 6-DoF)."""
_SHARED_POLICIES = _Kept(2)
"""Policies a process keeps built for its next job (a comparison runs a policy's tables in turn)."""


def shared_robot_test(scene: str, policy_kind: str, seed: int) -> RobotTest:
    """This process's robot test of (scene, kind, seed), built once and handed to each policy run
    here in turn: a comparison builds the env and learns the background once per table, not once
    per method. Every episode resets the scene from its own seed, so sharing moves no outcome
    (the same episodes on 1 and 2 workers, whose histories differ). Kept by the scene file's
    content too: a file edited in place is a new robot test."""
    key = (scene, content_hash(resolve("envs", scene)), policy_kind, seed)
    return _SHARED_TESTS.built(key, lambda: RobotTest(scene, policy_kind, seed=seed))


def shared_policy(spec: PolicySpec) -> Policy:
    """This process's policy of `spec`, built (its model loaded) once for every job that runs it:
    each episode reseeds it (`Policy.reset`), so which jobs it ran before moves no outcome. Kept
    by the content of what it loads too: a model refitted in place is a new policy."""
    return _SHARED_POLICIES.built((spec, content_hash(spec.target)), spec.build)


class EpisodeWorker:
    """Runs episodes of one job: its policy, and the scene's robot test this process shares."""

    def __init__(self, job: EpisodeJob):
        self.job = job
        self.policy = shared_policy(job.policy) if isinstance(job.policy, PolicySpec) else job.policy
        self.test = shared_robot_test(job.scene, self.policy.kind, job.seed)

    def run(self, index: int) -> tuple[int, Episode, list[tuple[np.ndarray, str]]]:
        """(index, the episode, thumbnails of its first attempts as (image, kind))."""
        from selfsup_grasp.core.geometry import project
        from selfsup_grasp.viz import GREEN, RED, crop, draw_grasp

        wanted = self.job.pictures if index < 3 else 0
        shots: list[tuple[np.ndarray, str]] = []

        camera = self.test.spec.camera

        def keep(rgb: np.ndarray, attempt: Attempt) -> None:
            outcome = attempt.outcome
            if len(shots) < wanted:
                position, rotation = outcome.pose.position, outcome.pose.rotation
                image = draw_grasp(rgb, camera.intrinsics, camera.world_from_camera, position, rotation,
                                   GREEN if outcome.success else RED)
                u, v = project(position[None], camera.intrinsics, camera.world_from_camera)[0]
                shots.append((crop(image, u, v, THUMBNAIL_PX), outcome.kind))

        episode = self.test.episode(self.policy, self.job.seed, index, self.job.rule, on_attempt=keep)
        return index, episode, shots

    def close(self) -> None:
        """The robot test stays for the next policy (`shared_robot_test` closes the ones it drops)."""


PolicyLike = str | PolicySpec | Policy
"""A policy as a robot test takes it: a spec (its text, read here once) or a built Policy."""


def policy_source(policy: PolicyLike) -> PolicySpec | Policy:
    """What an episode job carries: a Policy as it is, a spec read once."""
    return policy if isinstance(policy, Policy) else parse_spec(policy)


def policy_name(policy: PolicyLike) -> str:
    return policy.name if isinstance(policy, Policy) else str(policy)


def run_episodes(scene: str, policy: PolicyLike, episodes: int, seed: int, rule: EpisodeRule | None,
                 progress: bool = True, desc: str = "", pool: Pool | int = 1) -> list[Episode]:
    """`episodes` episodes of the policy spec on scene draws seed, seed + 1, ... on the pool (in
    index order); `rule` None: one grasp each."""
    job = EpisodeJob(policy_source(policy), scene, seed, rule or EpisodeRule(max_attempts=1))
    done = {i: e for i, e, _ in run_tasks(EpisodeWorker, job, list(range(episodes)), pool, unit="episode",
                                          desc=desc or f"{Path(scene).stem}: {policy_name(policy)}",
                                          progress=progress)}
    return [done[i] for i in range(episodes)]


def grasp_outcomes(scene: str, trials: int, seed: int, policy: PolicyLike, progress: bool = True,
                   pool: Pool | int = 1) -> np.ndarray:
    """Success of one grasp per scene draw, seeds seed..seed+trials-1; the same seeds give the
    same scenes to every policy, so outcomes pair up (a policy that grasps nothing fails)."""
    return np.array([e.successes > 0 for e in run_episodes(scene, policy, trials, seed, None, progress, pool=pool)],
                    bool)


GRASP_SUCCESS_HEADER = ["scene", "objects", "policy", "success", "vs the first policy (paired)"]


def grasp_success(policies: list[PolicyLike], scenes: list[str], trials: int, seed: int, out: str | None = None,
                  progress: bool = True, pool: Pool | int = 1) -> list[tuple]:
    """One grasp per scene draw for each policy on each scene; success rates, and each policy
    against the first on the same scenes (paired difference, exact McNemar)."""
    from selfsup_grasp.evaluation.stats import PairedComparison
    from selfsup_grasp.sim.scene import SceneSpec

    rows = []
    for scene in scenes:
        spec = SceneSpec.load(scene)
        first = None
        for policy in policies:
            wins = grasp_outcomes(scene, trials, seed, policy, progress, pool)
            paired = "-" if first is None else str(PairedComparison.of(first, wins))
            first = wins if first is None else first
            rows.append((spec.name, f"{spec.objects.count[0]}-{spec.objects.count[1]} {spec.objects.split}",
                         policy_name(policy), str(Rate(int(wins.sum()), trials)), paired))
    if out:
        write_table(Path(out), "grasp_success", GRASP_SUCCESS_HEADER, rows,
                    title=f"Grasp success, {trials} trials per scene, seeds {seed}..{seed + trials - 1}")
    return rows


CLUTTER_HEADER = ["run", "objects", "removed", "attempts", "cleared", "ended by", "fell off", "out of reach"]


def episode_rule(scene: str, max_attempts: int | None = None, max_failures: int | None = None) -> EpisodeRule:
    """The scene's clutter-removal rule (its `max_attempts` cap and `max_consecutive_failures`),
    with either overridden where given."""
    from selfsup_grasp.sim.scene import SceneSpec

    spec = SceneSpec.load(scene)
    return EpisodeRule(max_attempts or spec.max_attempts,
                       spec.max_consecutive_failures if max_failures is None else max_failures)


def clutter_removal(policy: PolicyLike, scene: str, runs: int, seed: int, rule: EpisodeRule | None = None,
                    out: str | None = None, progress: bool = True, pool: Pool | int = 1) -> list[Episode]:
    """Clear a cluttered table: attempts until the rule ends each run (default: the scene's
    `episode_rule`); the paper: 26 attempts for 10 objects."""
    rule = rule or episode_rule(scene)
    episodes = run_episodes(scene, policy, runs, seed, rule, progress, desc=f"clutter: {policy_name(policy)}",
                            pool=pool)
    if out:
        write_table(Path(out), "clutter_removal", CLUTTER_HEADER, clutter_rows(episodes),
                    title=f"Clutter removal with {policy_name(policy)} on {scene}, seeds {seed}..{seed + runs - 1}")
    return episodes


def clutter_rows(episodes: list[Episode]) -> list[tuple]:
    return [(i, e.objects, e.removed, len(e.executed), "yes" if e.end == "cleared" else "no", e.end, e.fell_off,
             e.out_of_reach) for i, e in enumerate(episodes)]


def clutter_summary(episodes: list[Episode]) -> str:
    """One line over clutter-removal runs: tables cleared, mean attempts to clear, share removed."""
    cleared = [len(e.executed) for e in episodes if e.end == "cleared"]
    removed = sum(e.removed for e in episodes) / max(1, sum(e.objects for e in episodes))
    mean = f" in {np.mean(cleared):.1f} attempts on average" if cleared else ""
    return f"{len(cleared)}/{len(episodes)} cleared{mean}, {100 * removed:.0f}% of objects removed"
