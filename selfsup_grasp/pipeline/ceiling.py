"""The ceiling: what some grasp of this gripper lifts at the start of a scene.

Every object of a scene draw's first, settled scene is swept from the saved state at some of its
pixels x the 18 bin-centre angles until a grasp lifts it (labelled by the gripper, checked
against the truth that it was this object). The objects none lifts bound every planar policy's
declutter rate; the robot tests put this bound beside each number, the comparison a ceiling row.
Where asked, an object no planar grasp lifts is then tried with sampled tilted grasps (approach
up to 60 degrees from vertical, the random SE(3) policy's geometry), and then with a learner's
candidate frames on the complete scene (privileged truth, e.g. S4G's labeller: its best-scored
feasible frames on the object): the SE(3) ceiling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.angles import ANGLE_BINS, bin_centre
from selfsup_grasp.env import TabletopGraspEnv
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.learning.registry import privileged_provider
from selfsup_grasp.pipeline.scene_jobs import run_tasks
from selfsup_grasp.pipeline.workers import Pool
from selfsup_grasp.policies.random_policy import tilted_grasp

TILTED_SWEEP = seeding.stream("tilted_sweep", "episode", tag=14)
"""The SE(3) sweep's draws (its own stream: the planar sweep's picks stay as they were)."""
MAX_TILT_DEG = 60.0
"""The SE(3) sweep's steepest approach from vertical."""
TILTED_DEPTH = 0.02
"""How far past the surface along the approach the TCP goes (the random SE(3) policy's)."""


@dataclass(frozen=True)
class SweepJob:
    """What a sweeper sweeps: scene draws `seed + index` of `scene`, `points` pixels per object at
    the 18 angles, then `tilted` sampled tilted grasps per object none of those lifted, then up
    to `frames` candidate frames of the privileged truth `frames_from` on it, best score first."""

    scene: str
    seed: int
    points: int
    tilted: int = 0
    frames: int = 0
    frames_from: str = ""
    """A kind of privileged truth that a learner provides as candidate frames on the complete
    scene (rotations, positions, score, object_index), e.g. S4G's labeller frames."""

    def __post_init__(self) -> None:
        if self.frames and not self.frames_from:
            raise ValueError(f"frames = {self.frames} needs frames_from: the learner's frames to sweep")

    @property
    def se3(self) -> bool:
        """Whether anything but planar grasps is swept."""
        return bool(self.tilted or self.frames)

    def key(self) -> dict[str, object]:
        """What a ceiling cell is made from (the frames only where swept: older cells stay valid)."""
        return {"points": self.points, "tilted": self.tilted,
                **({"frames": self.frames, "frames_from": self.frames_from} if self.frames else {})}


@dataclass(frozen=True)
class SweptScene:
    """One scene draw's sweep: objects, those some planar grasp lifts, those some planar, tilted
    or candidate-frame grasp lifts (equal where none was tried), and the grasps replayed."""

    index: int
    objects: int
    planar: int
    any_pose: int
    grasps: int
    by_frames: int = 0
    """Objects only a candidate frame lifted."""


@dataclass(frozen=True)
class OracleBound:
    """What a dense oracle sweep can lift on a scene set: the upper bound of any planar policy."""

    objects: int
    liftable: int
    attempts: int
    """Grasps the sweep replayed."""
    liftable_any_pose: int | None = None
    """Objects some planar, tilted or candidate-frame grasp lifts (None: planar sweep only)."""
    by_frames: int = 0
    """Objects only a candidate frame lifted."""

    @property
    def unliftable(self) -> Rate:
        return Rate(self.objects - self.liftable, self.objects)


class OracleSweeper:
    """Sweeps the objects of scene draws of one scene kind (a worker of `oracle_bound` and of the
    comparison's ceiling)."""

    def __init__(self, job: SweepJob):
        self.job = job
        self.env = TabletopGraspEnv(job.scene)
        self.frames_of = privileged_provider(job.frames_from)(job.scene, self.env.world) if job.frames else None

    def run(self, index: int) -> SweptScene:
        """The sweep of episode `index`'s first scene."""
        env, job = self.env, self.job
        env.reset(seed=job.seed + index)
        state = env.world.save()
        rng, tilted_rng = seeding.EPISODE_POLICY.rng(job.seed, index), TILTED_SWEEP.rng(job.seed, index)
        objects = planar = any_pose = grasps = by_frames = 0
        frames = None  # the candidate frames of the complete scene, made once where first needed
        for obj in list(env.world.objects):
            lifted, tries = _sweep_object(env, state, obj, job.points, rng)
            lifted_any = lifted
            if not lifted_any and job.tilted:
                lifted_any, more = _sweep_tilted(env, state, obj, job.tilted, tilted_rng)
                tries += more
            if not lifted_any and job.frames:
                if frames is None:
                    env.world.restore(state)
                    frames = self.frames_of()
                lifted_any, more = _sweep_frames(env, state, obj, frames, job.frames)
                tries, by_frames = tries + more, by_frames + lifted_any
            objects, planar, any_pose, grasps = (objects + 1, planar + lifted, any_pose + lifted_any,
                                                 grasps + tries)
        env.world.restore(state)
        env.world.discard(state)
        return SweptScene(index, objects, planar, any_pose, grasps, by_frames)

    def close(self) -> None:
        self.env.close()


ORACLE_POINTS = 8
"""Points per object of the dense oracle sweep (each tried at the 18 angles)."""


def oracle_bound(scene: str, episodes: int, seed: int, points: int = ORACLE_POINTS, progress: bool = True,
                 pool: Pool | int = 1, tilted: int = 0, frames: int = 0, frames_from: str = "") -> OracleBound:
    """For each object of each episode's first scene (seeds as `run_episodes`), replay planar
    grasps from the saved state at `points` pixels of the object (simulator segmentation) x the
    18 bin-centre angles, until one lifts it (gripper-sensed, and the truth says it was this
    object). Objects no such grasp lifts bound every planar policy's completion from above; in
    clutter it is the bound at the start (an object may become liftable once others are gone).
    `tilted` > 0: each object none lifts is tried with that many tilted grasps, `frames` > 0: then
    with up to that many of the `frames_from` candidate frames on it (the SE(3) bound)."""
    job = SweepJob(scene, seed, points, tilted, frames, frames_from)
    sums = np.zeros(5, int)
    for swept in run_tasks(OracleSweeper, job, list(range(episodes)), pool, desc=f"oracle sweep: {scene}",
                           unit="scene", progress=progress):
        sums += (swept.objects, swept.planar, swept.grasps, swept.any_pose, swept.by_frames)
    objects, planar, grasps, any_pose, by_frames = map(int, sums)
    return OracleBound(objects, planar, grasps, any_pose if job.se3 else None, by_frames)


def _sweep_object(env: TabletopGraspEnv, state: int, obj, points: int, rng: np.random.Generator) -> tuple[bool, int]:
    """(lifted, grasps tried) of the sweep over one object."""
    from selfsup_grasp.core.geometry import backproject
    from selfsup_grasp.core.grasps import PlanarGrasp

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
            tries += 1
            if _lifts(env, state, obj, PlanarGrasp(float(u), float(v), float(x), float(y), float(bin_centre(b)))):
                return True, tries
    return False, tries


def _sweep_tilted(env: TabletopGraspEnv, state: int, obj, tries: int, rng: np.random.Generator) -> tuple[bool, int]:
    """(lifted, grasps tried) of up to `tries` tilted grasps at the object's pixels: approach
    uniform on the cap up to MAX_TILT_DEG, random heading and closing direction, the TCP
    TILTED_DEPTH past the surface, its pads off the table."""
    from selfsup_grasp.core.geometry import backproject

    frame, camera = env.frame, env.scene_spec.camera
    rows, cols = np.nonzero(frame.segmentation == obj.body)
    if len(rows) == 0:
        return False, 0
    for k in range(tries):
        i = rng.integers(len(rows))
        pixel = np.array([[cols[i], rows[i]]])
        surface = backproject(frame.depth, camera.intrinsics, camera.world_from_camera, pixel)[0]
        if _lifts(env, state, obj, tilted_grasp(rng, surface, math.radians(MAX_TILT_DEG), TILTED_DEPTH)):
            return True, k + 1
    return False, tries


def _sweep_frames(env: TabletopGraspEnv, state: int, obj, frames, tries: int) -> tuple[bool, int]:
    """(lifted, grasps tried) of up to `tries` of the object's feasible candidate frames (score > 0),
    best score first, each executed from the saved state as a pose grasp."""
    from selfsup_grasp.core.grasps import PoseGrasp

    mine = np.flatnonzero((frames.object_index == obj.index) & (frames.score > 0))
    best = mine[np.argsort(-frames.score[mine], kind="stable")][:tries]
    for k, i in enumerate(best):
        if _lifts(env, state, obj, PoseGrasp(frames.positions[i], frames.rotations[i])):
            return True, k + 1
    return False, len(best)


def _lifts(env: TabletopGraspEnv, state: int, obj, grasp) -> bool:
    """Whether `grasp`, replayed from the saved state, lifts this object (gripper-sensed, and the
    truth says it was this object)."""
    from selfsup_grasp.sim.grasp import execute_action

    env.world.restore(state)
    outcome = execute_action(env.world, grasp, env.frame.depth)
    return bool(outcome.success and outcome.object_index == obj.index)
