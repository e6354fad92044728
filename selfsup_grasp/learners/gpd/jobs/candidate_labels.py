"""Physical labels for the GPD- and PointNetGPD-style classifiers: candidates sampled on the
view cloud of training scenes, each executed from the settled scene's snapshot and labelled by
the gripper's own sensing (the project's label standard; the analytic labeller of S4G would
need the complete scene's normals at each candidate, which GPD's candidates do not carry).

One row per scene in a `CandidateStore` (committed whole): a killed run resumes scene by scene,
and a scene's candidates and labels depend on (seed, scene index) alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from selfsup_grasp.core.config import ConfigError, to_dict
from selfsup_grasp.core.grasps import PoseGrasp
from selfsup_grasp.core.resources import load_experiment
from selfsup_grasp.data.sqlite_store import StoreError
from selfsup_grasp.learners.gpd import streams
from selfsup_grasp.learners.gpd.candidate_store import CandidateStore
from selfsup_grasp.learners.gpd.candidates import (
    SamplerSettings,
    candidate_images,
    candidate_points,
    cloud_normals,
    local_points,
    sample_candidates,
)
from selfsup_grasp.perception.depth import view_cloud
from selfsup_grasp.pipeline.scene_jobs import run_scene_job
from selfsup_grasp.pipeline.trials import attempt_from_state, settle_scene
from selfsup_grasp.pipeline.workers import Pool
from selfsup_grasp.sim.scene import SceneSpec, World


@dataclass(frozen=True)
class CandidateLabelSpec:
    """`experiments/gpd/*.toml`: the training scenes and how many candidates each executes."""

    name: str = "gpd_labels"
    scene: str = "random_train5"
    scenes: int = 400
    per_scene: int = 10
    seed: int = 0

    @classmethod
    def load(cls, path: str | Path) -> "CandidateLabelSpec":
        return load_experiment(cls, path)


class CandidateLabeller:
    def __init__(self, config: CandidateLabelSpec):
        self.config = config
        self.world = World(SceneSpec.load(config.scene))

    def run(self, scene_index: int) -> tuple[int, dict[str, np.ndarray]]:
        c, world = self.config, self.world
        settled = settle_scene(world, c.seed, scene_index)
        cam = world.spec.camera
        cloud, _ = view_cloud(settled.frame.depth, cam.intrinsics, cam.world_from_camera, world.spec.reach_bounds)
        rng = streams.CANDIDATES.rng(c.seed, scene_index)
        out = {"images": [], "points": [], "labels": [], "kinds": []}
        if len(cloud) >= 32:
            normals = cloud_normals(cloud, SamplerSettings().radius, cam.world_from_camera[:3, 3])
            rotations, positions = sample_candidates(cloud, normals, rng)
            for k in rng.choice(len(rotations), min(c.per_scene, len(rotations)), replace=False):
                outcome = attempt_from_state(world, settled, PoseGrasp(positions[k], rotations[k]))
                points, n = local_points(rotations[k], positions[k], cloud, normals)
                out["images"].append(candidate_images(points, n, 12).astype(np.float16))
                out["points"].append(candidate_points(points, rng).astype(np.float16))
                out["labels"].append(outcome.success)
                out["kinds"].append(outcome.kind)
        world.discard(settled.state)
        return scene_index, {
            "images": np.array(out["images"], np.float16).reshape(-1, 12, 20, 20),
            "points": np.array(out["points"], np.float16).reshape(-1, 256, 3),
            "labels": np.array(out["labels"], bool), "kinds": np.array(out["kinds"], dtype="U40")}

    def close(self) -> None:
        self.world.close()


def run_candidate_labels(config: CandidateLabelSpec, out: str | Path, progress: bool = True,
                         pool: Pool | int = 1) -> int:
    """Label (or resume) `config.scenes` scenes into the store in folder `out` on `pool` (the
    same candidates on any); returns the candidates stored."""
    identity = to_dict(config)
    identity.pop("scenes")  # more scenes extend the same set
    try:
        store = CandidateStore.resume_or_create(Path(out), identity, to_dict(config))
    except StoreError as exc:
        raise ConfigError(str(exc)) from None
    with store:
        done = set(store.scene_indices())
        tasks = [k for k in range(config.scenes) if k not in done]
        run_scene_job(store, CandidateLabeller, config, tasks, pool, lambda result: int(store.add_scene(*result)),
                      total=config.scenes, done=config.scenes - len(tasks), desc=config.name, unit="scene",
                      progress=progress)
        return store.candidates()
