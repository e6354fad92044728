"""Self-supervised collection campaigns: trials chosen by a policy, labelled by the gripper, stored.

The unit of work is a scene: settle it, render it once, find its ROIs, run its trials from
one saved state. The chooser is any registered policy, planar or SE(3): random (stage 0), a
model's prior (stage k), or a learner's own net; a privileged judge may record its verdict on
each executed grasp beside the gripper's label (only to compare the two, never to train). A
scene's draws come from (campaign seed, scene index) alone, so the trials do not depend on how
many workers ran, in which order, or how often the campaign was killed and resumed. Workers
only compute; the driver alone writes the store.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.angles import angle_bin, wrap_angle
from selfsup_grasp.core.config import added, to_dict
from selfsup_grasp.core.geometry import CameraSpec, project, rotvec_from_matrix
from selfsup_grasp.core.grasps import GraspAction, PlanarGrasp
from selfsup_grasp.core.resources import load_experiment
from selfsup_grasp.data.records import Trial
from selfsup_grasp.data.trial_store import SceneRecord, TrialStore
from selfsup_grasp.learning.registry import privileged_provider
from selfsup_grasp.perception.roi import RoiSettings
from selfsup_grasp.pipeline.scene_jobs import run_scene_job
from selfsup_grasp.pipeline.trials import Attempt, learn_background, observe, scene_policy_attempts, settle_scene
from selfsup_grasp.pipeline.workers import Pool, as_pool
from selfsup_grasp.policies.base import Policy
from selfsup_grasp.policies.random_policy import RandomPlanarPolicy, RandomPosePolicy
from selfsup_grasp.policies.registry import make_policy, parse_spec
from selfsup_grasp.sim.grasp import PROTOCOLS
from selfsup_grasp.sim.scene import SceneSpec, World

RETIRED_IDENTITY = {"model": None, "prior_samples": 800}
"""Two keys every campaign's identity held before a stage-k chooser became a policy spec, kept at
their old values so that every store and cell made before still stands."""


@dataclass(frozen=True)
class CampaignSpec:
    """A collection campaign (TOML in `experiments/`)."""

    RETIRED: ClassVar[dict[str, str]] = {
        "model": "write the chooser as one policy spec, e.g. policy = 'cnn-prior:MODEL?samples=800'",
        "prior_samples": "write the chooser as one policy spec, e.g. policy = 'cnn-prior:MODEL?samples=800'"}

    name: str
    scene: str
    """Scene TOML path, or a name in `envs/`."""
    trials: int
    """Trials to collect in all."""
    trials_per_scene: int = 10
    """Trials run from one settled, rendered scene (save/restore between them)."""
    seed: int = 0
    stage: int = 0
    split: Literal["train", "test"] | None = None
    """Override the scene's random_urdfs split."""
    protocol: Literal["standard", "fast"] | None = added(None)
    """Override the scene's grasp protocol (`[physics] protocol`)."""
    policy: str = "random"
    """'random' (stage 0: blind random planar trials), or any registered policy spec, planar or
    SE(3): a learner's own chooser, e.g. 'cnn-prior:runs/stage0/model.pt?samples=800' (stage k
    of Pinto-Gupta: importance sampling on the k-1 net's prior) or 's4g:runs/s4g/model.pt'.
    Where a spec's policy finds no grasp, that trial is a random one of its kind."""
    judge: str | None = added(None)
    """Privileged truth a learner provides (e.g. 's4g-verdict') that judges every executed grasp
    against the complete scene; its verdict and score are stored beside the gripper's label."""
    roi: RoiSettings = field(default_factory=RoiSettings)

    def __post_init__(self) -> None:
        if self.trials <= 0:
            raise ValueError(f"trials must be > 0, got {self.trials}")
        if self.trials_per_scene <= 0:
            raise ValueError(f"trials_per_scene must be > 0, got {self.trials_per_scene}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.policy != "random":
            target = parse_spec(self.policy).target  # a ConfigError naming the policy where it is unknown or mistyped
            if target is not None and not Path(target).exists():
                raise ValueError(f"policy {self.policy!r}: no such file {target!r}")
        if self.judge is not None:
            privileged_provider(self.judge)  # a ConfigError where no learner provides it

    @classmethod
    def load(cls, path: str | Path) -> "CampaignSpec":
        """A campaign TOML: a path, or the name of a shipped one in `experiments/` (e.g. 'demo')."""
        return load_experiment(cls, path)

    def scene_spec(self) -> SceneSpec:
        spec = SceneSpec.load(self.scene)
        if self.split is not None:
            spec = replace(spec, objects=replace(spec.objects, split=self.split))
        if self.protocol is not None:
            spec = replace(spec, physics=replace(spec.physics, protocol=self.protocol))
        return spec

    def identity(self) -> dict[str, Any]:
        """What determines the trials: everything but how many (how they are run, the pool, is
        not the spec's)."""
        mine = {**to_dict(self), **RETIRED_IDENTITY}
        mine.pop("trials")
        spec = self.scene_spec()
        mine["scene"] = to_dict(spec)
        if spec.physics.protocol != "standard":  # its constants, so a store made under others is not resumed
            mine["scene"]["physics"]["protocol_constants"] = to_dict(PROTOCOLS[spec.physics.protocol])
        return mine

    def scene_counts(self) -> list[int]:
        """Trials in each scene: full scenes, then the remainder."""
        full, rest = divmod(self.trials, self.trials_per_scene)
        return [self.trials_per_scene] * full + ([rest] if rest else [])


class SceneCollector:
    """Collects scenes in one process: its own PyBullet world, background model and policy."""

    def __init__(self, campaign: CampaignSpec):
        self.campaign = campaign
        self.world = World(campaign.scene_spec())
        self.background = learn_background(self.world, campaign.roi, seeding.BACKGROUND.rng(campaign.seed))
        self.policy, self.model_version = collection_policy(campaign)
        self.fallback = RandomPosePolicy(blind=True) if self.policy.kind == "pose" else RandomPlanarPolicy(blind=True)
        self.judge = (privileged_provider(campaign.judge)(campaign.scene, self.world)
                      if campaign.judge else None)

    def collect(self, scene_index: int, count: int) -> SceneRecord:
        """Scene `scene_index` and its first `count` trials."""
        c, world = self.campaign, self.world
        start = time.perf_counter()
        scene = settle_scene(world, c.seed, scene_index)
        mask, regions = self.background.regions(scene.frame.rgb)
        setup = time.perf_counter() - start
        objects = [dict(to_dict(o.spec), index=o.index) for o in world.objects]
        splits = {o["split"] for o in objects}
        split = splits.pop() if len(splits) == 1 else ("mixed" if splits else "none")
        observation = observe(scene.frame, world.spec.camera, world.spec.reach_bounds, [r.mask for r in regions])
        self.policy.reset(seeding.GRASPS.entropy(c.seed, scene_index))
        self.fallback.reset([*seeding.GRASPS.entropy(c.seed, scene_index), 1])  # a stream of its own
        attempts = scene_policy_attempts(world, scene, observation, self.policy, count, self.fallback, self.judge)
        trials = [self.trial(attempt, split) for attempt in attempts]
        world.discard(scene.state)
        cam = world.spec.camera
        return SceneRecord(scene_index=scene_index, stage=c.stage, objects=objects, rgb=scene.frame.rgb,
                           depth=scene.frame.depth, roi_mask=mask, regions=len(regions),
                           intrinsics=cam.intrinsics, extrinsics=cam.world_from_camera, seconds=setup,
                           trials=trials)

    def trial(self, attempt: Attempt, object_split: str) -> Trial:
        """The stored row of one of this campaign's attempts."""
        c, o, decision = self.campaign, attempt.outcome, attempt.decision
        u, v, theta, region, pose = grasp_fields(attempt.action, o.pose.rotation, self.world.spec.camera)
        verdict = attempt.verdict
        return Trial(
            trial_id=attempt.scene_index * c.trials_per_scene + attempt.attempt_index,
            scene_index=attempt.scene_index, trial_index=attempt.attempt_index,
            campaign=c.name, stage=c.stage, seed=c.seed, object_split=object_split, roi_index=region,
            u=u, v=v, x=float(o.pose.position[0]), y=float(o.pose.position[1]),
            z=float(o.pose.position[2]), theta=theta, angle_bin=angle_bin(theta),
            success=int(o.success), valid=int(o.valid), lifted_truth=int(o.lifted_truth),
            truth_object=o.object_index, truth_object_name=o.object_name, gap=o.reading.gap,
            pad_force_left=o.reading.pad_forces[0], pad_force_right=o.reading.pad_forces[1],
            descent_blocked=int(o.descent_blocked), reason=o.reason,
            policy=attempt.chooser or c.policy, model_version=self.model_version, prior_score=decision.score,
            seconds=attempt.seconds, processing_ms=decision.processing_ms, inference_ms=decision.inference_ms,
            **pose, failure_kind=o.kind, analytic_verdict=verdict[0] if verdict else "",
            analytic_score=verdict[1] if verdict else None,
        )

    def run(self, task: tuple[int, int]) -> SceneRecord:
        return self.collect(*task)

    def close(self) -> None:
        self.world.close()


def grasp_fields(grasp: GraspAction, rotation: np.ndarray, camera: CameraSpec) -> tuple[float, float, float, int, dict]:
    """(u, v, theta, region, pose columns) of a trial: a planar grasp's own; a pose grasp's TCP
    projected into the image, its closing axis' heading, no region, and its rotation vector."""
    if isinstance(grasp, PlanarGrasp):
        return grasp.u, grasp.v, grasp.theta, grasp.region, {}
    u, v = project(np.asarray(grasp.position, float)[None], camera.intrinsics, camera.world_from_camera)[0]
    closing = rotation[:, 1]
    theta = float(wrap_angle(math.atan2(closing[1], closing[0])))
    rx, ry, rz = (float(r) for r in rotvec_from_matrix(np.asarray(rotation, float)))
    return float(u), float(v), theta, -1, dict(grasp_kind="pose", rotvec_x=rx, rotvec_y=ry, rotvec_z=rz)


def collection_policy(campaign: CampaignSpec) -> tuple[Policy, str]:
    """The campaign's chooser and its model version: random trials (stage 0) that always grasp,
    importance sampling on the stage k-1 model's prior (stage k), or the policy its spec names."""
    if campaign.policy == "random":
        return RandomPlanarPolicy(blind=True), ""
    import torch  # only where a model is used

    torch.set_num_threads(1)
    policy = make_policy(campaign.policy)
    return policy, policy.version


# --- the driver --------------------------------------------------------------------------------
def open_campaign_store(campaign: CampaignSpec, out: Path) -> TrialStore:
    """The store in `out`: created for a new campaign, or checked to be this campaign's."""
    identity = campaign.identity()
    return TrialStore.resume_or_create(out, identity, dict(to_dict(campaign), resolved_scene=identity["scene"]))


@dataclass
class CampaignRun:
    """What one `run_campaign` call did."""

    added: int
    total: int
    seconds: float


def pending_tasks(campaign: CampaignSpec, store: TrialStore) -> list[tuple[int, int]]:
    done = store.trials_done()
    return [(k, n) for k, n in enumerate(campaign.scene_counts()) if done.get(k, 0) < n]


def run_campaign(campaign: CampaignSpec, out: str | Path, progress: bool = True,
                 pool: Pool | int = 1) -> CampaignRun:
    """Collect (or resume) `campaign` into folder `out` on `pool` (the same trials on any)."""
    out, pool = Path(out), as_pool(pool)
    store = open_campaign_store(campaign, out)
    log = (out / "log.txt").open("a")
    try:
        tasks = pending_tasks(campaign, store)
        already = store.count()
        log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {'resume' if already else 'start'}: {already} of "
                  f"{campaign.trials} trials stored, {len(tasks)} scenes to go, workers={pool.workers} "
                  f"backend={pool.backend}\n")
        log.flush()
        successes = [0]

        def keep(record: SceneRecord) -> int:
            new = store.add_scene(record)
            successes[0] += sum(t.success for t in record.trials[-new:]) if new else 0
            return new

        run = run_scene_job(store, SceneCollector, campaign, tasks, pool, keep, total=campaign.trials, done=already,
                            desc=campaign.name, unit="trial", progress=progress,
                            postfix=lambda added: {"success": f"{successes[0] / max(added, 1):.2f}"})
        added, seconds, total = run.added, run.seconds, store.count()
        log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} done: +{added} trials in {seconds:.1f} s, "
                  f"{total} stored\n")
    finally:
        log.close()
        store.close()
    return CampaignRun(added=added, total=total, seconds=seconds)
