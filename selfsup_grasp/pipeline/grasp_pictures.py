"""Pictures of what each method chooses: its first grasp on the same scene draws, side by
side (`selfsup-grasp picture --policy ...`), where people would rather look than read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selfsup_grasp.pipeline.robot_tests import (
    EpisodeJob,
    EpisodeRule,
    EpisodeWorker,
    PolicyLike,
    policy_name,
    policy_source,
)
from selfsup_grasp.pipeline.scene_jobs import JobTask, run_jobs
from selfsup_grasp.pipeline.trials import Attempt
from selfsup_grasp.pipeline.workers import Pool
from selfsup_grasp.policies.registry import parse_spec


class FirstGraspPicturer(EpisodeWorker):
    """Pictures a policy's first grasp on scene draws: the whole head-camera frame before it,
    the grasp drawn green (lifted) or red (failed)."""

    def run(self, index: int) -> tuple[int, np.ndarray | None, bool]:
        from selfsup_grasp.viz import GREEN, RED, draw_grasp

        shots: list[np.ndarray] = []

        camera = self.test.spec.camera

        def keep(rgb: np.ndarray, attempt: Attempt) -> None:
            pose = attempt.outcome.pose
            shots.append(draw_grasp(rgb.copy(), camera.intrinsics, camera.world_from_camera, pose.position,
                                    pose.rotation, GREEN if attempt.outcome.success else RED))

        episode = self.test.episode(self.policy, self.job.seed, index, EpisodeRule(1), on_attempt=keep)
        return index, (shots[0] if shots else None), episode.successes > 0


def short_name(policy: str | object) -> str:
    """'cnn (cnn_stage0)' for 'cnn:runs/.../cnn_stage0/model.pt?rerank=1': the kind and the
    folder of its model, short enough for a picture's title."""
    spec = parse_spec(policy_name(policy))  # a spec as it is; a Policy by the spec it was built from
    if not spec.target:
        return spec.name
    path = Path(spec.target)
    return f"{spec.name} ({path.parent.name if path.suffix else path.name})"  # a model file's folder, or the folder


def first_grasps_sheet(scene: str, policies: list[PolicyLike], seed: int, scenes: int, out: str | Path,
                       pool: Pool | int = 1) -> Path:
    """A grid (a row per scene draw, a column per policy) of each policy's first grasp on the
    same scenes: where people would rather look than read which grasps each method picks."""
    from selfsup_grasp.core.plotting import figure

    tasks = [JobTask(j, FirstGraspPicturer, EpisodeJob(policy_source(p), scene, seed, EpisodeRule(1)), i)
             for j, p in enumerate(policies) for i in range(scenes)]
    rows: list[dict[int, tuple[np.ndarray | None, bool]]] = [{} for _ in policies]
    for j, (i, image, won) in run_jobs(tasks, pool, desc="first grasps", unit="scene"):
        rows[j][i] = (image, won)
    with figure(Path(out), scenes, len(policies), figsize=(2.6 * len(policies), 2.1 * scenes),
                squeeze=False) as (fig, axes):
        for j, p in enumerate(policies):
            for i in range(scenes):
                image, won = rows[j][i]
                ax = axes[i][j]
                ax.axis("off")
                if image is not None:  # the middle of the view, where the families put their objects
                    h, w = image.shape[:2]
                    ax.imshow(image[h // 2 - 85:h // 2 + 85, w // 2 - 85:w // 2 + 85])
                ax.set_title(f"{short_name(p)}: {'lifted' if won else 'failed' if image is not None else 'no grasp'}"
                             if i == 0 else ("lifted" if won else "failed" if image is not None else "no grasp"),
                             fontsize=7)
        fig.suptitle(f"{Path(scene).stem}: first grasp of each method on scenes {seed}..{seed + scenes - 1}",
                     fontsize=9)
    return Path(out)
