"""Many grasp attempts per settled scene via save/restore: the fast path of campaigns.

One settled scene is rendered once and snapshotted; every attempt restores the snapshot, so
each sees exactly the scene in the image. Seeds derive from (seed, scene index) alone, so
scene k is the same whatever ran before it. Attempts run through `sim.grasp.execute_action`,
the path the env's step takes too.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.geometry import CameraSpec
from selfsup_grasp.core.grasps import GraspAction, approach_tilt_deg
from selfsup_grasp.perception.depth import depth_foreground
from selfsup_grasp.perception.roi import BackgroundModel, RoiSettings
from selfsup_grasp.policies.base import Bounds, Decision, Observation, Policy, decide
from selfsup_grasp.policies.random_policy import RandomPlanarPolicy
from selfsup_grasp.sim.camera import RGBD, with_sensor_noise
from selfsup_grasp.sim.grasp import GraspOutcome, GraspProtocol, execute_action
from selfsup_grasp.sim.scene import World

Verdict = tuple[str, float]
"""A privileged judge's verdict on a grasp ('feasible' or why not) and its score."""


@dataclass(frozen=True)
class Attempt:
    """One executed attempt, the record every runner makes (campaigns, stages, robot tests, label
    noise, benchmarks): where it was, what the policy decided, what the gripper did and sensed
    (`outcome`, the simulator's truth beside it), and what a runner adds. The stored trial
    (`data.records.Trial`) and a robot test's `AttemptRecord` are written from it."""

    scene_index: int
    """The campaign's scene, or the robot test's episode."""
    attempt_index: int
    decision: Decision
    """The chooser's decision: its action (planar or SE(3)), score and times."""
    outcome: GraspOutcome
    seconds: float
    """Wall time of the decision and the attempt."""
    chooser: str = ""
    """The name of the policy that chose, where it was a fallback; '' for the runner's own."""
    verdict: Verdict | None = None
    """A privileged judge's verdict on the executed pose against the settled scene; None where
    the runner named no judge."""

    @property
    def action(self) -> GraspAction:
        return self.decision.action

    @property
    def approach_tilt_deg(self) -> float:
        """How far the executed approach leaned from straight down (0: top-down; 90: from the side)."""
        return approach_tilt_deg(self.outcome.pose.rotation)


@dataclass
class SettledScene:
    index: int
    frame: RGBD
    state: int
    """PyBullet saveState id of the settled scene, gripper parked."""


def learn_background(world: World, settings: RoiSettings, rng: np.random.Generator) -> BackgroundModel:
    """A MOG2 model of the empty table, from noisy frames of the world's own camera and renderer
    (the table is still, so one render with fresh noise each time gives every frame)."""
    world.load_objects([])
    table = world.render()
    frames = [with_sensor_noise(table, world.spec.camera, rng).rgb for _ in range(settings.background_frames)]
    return BackgroundModel(settings, frames)


def settle_scene(world: World, seed: int, scene_index: int) -> SettledScene:
    """Draw scene `scene_index`, let it settle, render it once (with sensor noise), snapshot it."""
    rng = seeding.SCENE.rng(seed, scene_index)
    world.sample_scene(rng)
    frame = world.render(rng)
    return SettledScene(scene_index, frame, world.save())


def observe(frame: RGBD, camera: CameraSpec, reach: Bounds, regions: Sequence[np.ndarray] = ()) -> Observation:
    """What a policy sees of a frame: the images, the camera, the reach and the MOG regions."""
    return Observation(frame.rgb, frame.depth, camera.intrinsics, camera.world_from_camera, reach, tuple(regions))


def attempt_from_state(world: World, scene: SettledScene, action: GraspAction,
                       protocol: GraspProtocol | None = None, fresh_contacts: bool = False) -> GraspOutcome:
    """One grasp from the scene's snapshot (by `protocol`, else the scene's); the world is
    restored before and after (`World.restore` says what `fresh_contacts` does)."""
    world.restore(scene.state, fresh_contacts)
    outcome = execute_action(world, action, scene.frame.depth, protocol)
    world.restore(scene.state)
    return outcome


def random_scene_grasps(world: World, seed: int, scene_index: int,
                        count: int) -> tuple[SettledScene, list[Decision]]:
    """Scene `scene_index` settled and rendered, and `count` random grasp decisions at its
    depth-foreground points: stage 0's draws, the same whatever ran before."""
    scene = settle_scene(world, seed, scene_index)
    observation = observe(scene.frame, world.spec.camera, world.spec.reach_bounds,
                          [depth_foreground(scene.frame.depth, world.spec.camera)])
    policy = RandomPlanarPolicy(blind=True)
    policy.reset(seeding.GRASPS.entropy(seed, scene_index))
    return scene, [decide(policy, observation) for _ in range(count)]


def random_attempts(world: World, seed: int, scenes: int, per_scene: int, first_scene: int = 0,
                    reuse: bool = True) -> Iterator[Attempt]:
    """Random grasps at depth-foreground points: `per_scene` from each of `scenes` scenes.

    With `reuse=False` every attempt rebuilds, settles and renders its scene afresh (the
    slow baseline the benchmark compares against); it draws the same scenes and grasps.
    """
    for k in range(first_scene, first_scene + scenes):
        start = time.perf_counter()
        scene, decisions = random_scene_grasps(world, seed, k, per_scene)
        for j, decision in enumerate(decisions):
            if not reuse and j > 0:
                world.discard(scene.state)
                scene = settle_scene(world, seed, k)
            outcome = attempt_from_state(world, scene, decision.action)
            yield Attempt(k, j, decision, outcome, time.perf_counter() - start)
            start = time.perf_counter()
        world.discard(scene.state)


def scene_policy_attempts(world: World, scene: SettledScene, observation: Observation, policy: Policy,
                          count: int, fallback: Policy | None = None,
                          judge: Callable[[np.ndarray, np.ndarray], Verdict] | None = None,
                          ) -> Iterator[Attempt]:
    """`count` decisions on one settled scene, each executed from its snapshot (`fallback` decides
    where `policy` chose nothing, and is named as the chooser), each judged against the settled
    scene where a `judge` is given. The caller seeds the policies."""
    for j in range(count):
        start = time.perf_counter()
        chooser, decision = policy, decide(policy, observation)
        if decision.action is None and fallback is not None:
            chooser, decision = fallback, decide(fallback, observation)
        if decision.action is None:
            raise RuntimeError(f"policy {policy.name!r} chose no grasp ({decision.reason}); campaign policies "
                               f"must always grasp")
        outcome = attempt_from_state(world, scene, decision.action)
        verdict = None if judge is None else judge(outcome.pose.rotation, outcome.pose.position)  # restored scene
        yield Attempt(scene.index, j, decision, outcome, time.perf_counter() - start,
                      "" if chooser is policy else chooser.name, verdict)
