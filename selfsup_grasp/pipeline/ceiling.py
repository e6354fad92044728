"""The planar ceiling: what some planar grasp of this gripper lifts at the start of a scene.

Every object of a scene draw's first, settled scene is swept from the saved state at some of its
pixels x the 18 bin-centre angles until a grasp lifts it (labelled by the gripper, checked
against the truth that it was this object). The objects none lifts bound every planar policy's
declutter rate; the robot tests put this bound beside each number, the comparison a ceiling row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.angles import ANGLE_BINS, bin_centre
from selfsup_grasp.env import TabletopGraspEnv
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.pipeline.workers import Pool, map_tasks


@dataclass(frozen=True)
class OracleBound:
    """What a dense oracle sweep can lift on a scene set: the upper bound of any planar policy."""

    objects: int
    liftable: int
    attempts: int
    """Grasps the sweep replayed."""

    @property
    def unliftable(self) -> Rate:
        return Rate(self.objects - self.liftable, self.objects)


class OracleSweeper:
    """Sweeps the objects of scene draws of one scene kind (a worker of `oracle_bound`)."""

    def __init__(self, job: tuple[str, int, int]):
        self.scene, self.seed, self.points = job
        self.env = TabletopGraspEnv(self.scene)

    def run(self, index: int) -> tuple[int, int, int, int]:
        """(index, objects, liftable, grasps tried) of episode `index`'s first scene."""
        env = self.env
        env.reset(seed=self.seed + index)
        state, rng = env.world.save(), seeding.EPISODE_POLICY.rng(self.seed, index)
        objects = liftable = attempts = 0
        for obj in list(env.world.objects):
            lifted, tries = _sweep_object(env, state, obj, self.points, rng)
            objects, liftable, attempts = objects + 1, liftable + lifted, attempts + tries
        env.world.restore(state)
        env.world.discard(state)
        return index, objects, liftable, attempts

    def close(self) -> None:
        self.env.close()


ORACLE_POINTS = 8
"""Points per object of the dense oracle sweep (each tried at the 18 angles)."""


def oracle_bound(scene: str, episodes: int, seed: int, points: int = ORACLE_POINTS, progress: bool = True,
                 pool: Pool | int = 1) -> OracleBound:
    """For each object of each episode's first scene (seeds as `run_episodes`), replay planar
    grasps from the saved state at `points` pixels of the object (simulator segmentation) x the
    18 bin-centre angles, until one lifts it (gripper-sensed, and the truth says it was this
    object). Objects no such grasp lifts bound every planar policy's completion from above; in
    clutter it is the bound at the start (an object may become liftable once others are gone)."""
    from tqdm import tqdm

    sums = np.zeros(3, int)
    for counts in tqdm(map_tasks(OracleSweeper, (scene, seed, points), list(range(episodes)), pool), total=episodes,
                       desc=f"oracle sweep: {scene}", unit="scene", disable=not progress, leave=False):
        sums += counts[1:]
    return OracleBound(*map(int, sums))


def _sweep_object(env: TabletopGraspEnv, state: int, obj, points: int, rng: np.random.Generator) -> tuple[bool, int]:
    """(lifted, grasps tried) of the sweep over one object."""
    from selfsup_grasp.core.geometry import backproject
    from selfsup_grasp.core.grasps import PlanarGrasp
    from selfsup_grasp.sim.grasp import execute_action

    frame, camera = env.frame, env.scene_spec.camera
    rows, cols = np.nonzero(frame.segmentation == obj.body)
    if len(rows) == 0:
        return False, 0
    pick = rng.choice(len(rows), min(points, len(rows)), replace=False)
    pixels = np.c_[cols[pick], rows[pick]]
    xyz = backproject(frame.depth, camera.intrinsics, camera.world_from_camera, pixels)
    tries = 0
    for (u, v), (x, y, _) in zip(pixels, xyz):
        for b in range(ANGLE_BINS):
            env.world.restore(state)
            grasp = PlanarGrasp(float(u), float(v), float(x), float(y), float(bin_centre(b)))
            outcome = execute_action(env.world, grasp, frame.depth)
            tries += 1
            if outcome.success and outcome.object_index == obj.index:
                return True, tries
    return False, tries
