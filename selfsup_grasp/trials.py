"""Random grasp attempts on settled scenes, many per rendered scene via save/restore.

One settled scene is rendered once and snapshotted; every attempt restores the snapshot,
so each sees exactly the scene in the image. Seeds derive from (seed, scene index) alone,
so scene k is the same whatever ran before it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from selfsup_grasp.perception.depth import depth_foreground
from selfsup_grasp.perception.roi import BackgroundModel, RoiSettings
from selfsup_grasp.policies.random_policy import PlanarGrasp, random_planar_grasp
from selfsup_grasp.sim.camera import RGBD
from selfsup_grasp.sim.grasp import GraspOutcome, execute_grasp, planar_grasp_pose
from selfsup_grasp.sim.scene import World


def scene_rng(seed: int, scene_index: int, stream: int = 0) -> np.random.Generator:
    """Generator of one scene's draws (stream 0: the scene and its image noise; stream 1: its
    grasps), independent of worker count, of interruptions and of each other."""
    return np.random.default_rng([seed, scene_index, stream])


@dataclass
class Attempt:
    scene_index: int
    attempt_index: int
    grasp: PlanarGrasp
    outcome: GraspOutcome
    seconds: float


@dataclass
class SettledScene:
    index: int
    frame: RGBD
    state: int
    """PyBullet saveState id of the settled scene, gripper parked."""


def background_rng(seed: int) -> np.random.Generator:
    """Noise of the empty-table frames: a stream no scene uses."""
    return np.random.default_rng([seed, 2**32])


def learn_background(world: World, settings: RoiSettings, rng: np.random.Generator) -> BackgroundModel:
    """A MOG2 model of the empty table, from noisy frames of the world's own camera and renderer."""
    world.load_objects([])
    return BackgroundModel(settings, [world.render(rng).rgb for _ in range(settings.background_frames)])


def settle_scene(world: World, seed: int, scene_index: int) -> SettledScene:
    """Draw scene `scene_index`, let it settle, render it once (with sensor noise), snapshot it."""
    rng = scene_rng(seed, scene_index)
    world.sample_scene(rng)
    frame = world.render(rng)
    return SettledScene(scene_index, frame, world.save())


def attempt_from_state(world: World, scene: SettledScene, grasp: PlanarGrasp) -> GraspOutcome:
    """One planar grasp from the scene's snapshot; the world is restored before and after."""
    world.restore(scene.state)
    pose = planar_grasp_pose(scene.frame.depth, world.spec.camera, *grasp.action, world.gripper.spec)
    outcome = execute_grasp(world, pose)
    world.restore(scene.state)
    return outcome


def random_attempts(world: World, seed: int, scenes: int, per_scene: int, first_scene: int = 0,
                    reuse: bool = True) -> Iterator[Attempt]:
    """Random grasps at depth-foreground points: `per_scene` from each of `scenes` scenes.

    With `reuse=False` every attempt rebuilds, settles and renders its scene afresh (the
    slow baseline the benchmark compares against); it draws the same scenes and grasps.
    """
    bounds = (world.spec.workspace.x, world.spec.workspace.y)
    camera = world.spec.camera
    for k in range(first_scene, first_scene + scenes):
        scene = settle_scene(world, seed, k)
        region = depth_foreground(scene.frame.depth, camera)
        grasp_rng = scene_rng(seed, k, stream=1)
        for j in range(per_scene):
            start = time.perf_counter()
            if not reuse and j > 0:
                world.discard(scene.state)
                scene = settle_scene(world, seed, k)
                region = depth_foreground(scene.frame.depth, camera)
            grasp = random_planar_grasp(grasp_rng, scene.frame.depth, camera, bounds, region)
            outcome = attempt_from_state(world, scene, grasp)
            yield Attempt(k, j, grasp, outcome, time.perf_counter() - start)
        world.discard(scene.state)
