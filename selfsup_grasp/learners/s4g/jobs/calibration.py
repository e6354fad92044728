"""The labeller against physics on frames it did not pick: uniformly sampled candidate frames
on settled scenes, each judged by every rule set and executed from the scene's snapshot.

Or the frames are a policy's: the grasps an S4G policy keeps on the scene's view, best first
(`policy`, a spec): how far the verdict can be trusted on what the net asks for.

A frame is drawn on an object of the scene: two of its surface points less than the open
gripper apart (no normal test), the closing axis through them, an approach about that axis at
a uniform angle (those from below the horizontal are redrawn: the table answers them), the TCP
backed off the line by a uniform depth. The draws come from (seed, scene index) alone, so any
worker count gives the same rows. Precision, recall and the score's ROC AUC against the
gripper's label say how far the analytic verdict can be trusted, per rule set and by what
physics did.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from selfsup_grasp.core.grasps import PoseGrasp
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learners.s4g import streams
from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec, SceneLabeller
from selfsup_grasp.learners.s4g.labels import REJECTS, LabelSettings, judge_grasp
from selfsup_grasp.learners.s4g.surface import Surface
from selfsup_grasp.perception.depth import view_cloud
from selfsup_grasp.pipeline.scene_jobs import run_tasks
from selfsup_grasp.pipeline.trials import attempt_from_state, settle_scene
from selfsup_grasp.pipeline.workers import Pool

DEPTHS = (-0.01, 0.02)
"""Range of the TCP's back-off from the sampled contact line (m)."""


@dataclass(frozen=True)
class CalibrationConfig:
    scene: str = "random_test5"
    seed: int = 5000
    per_scene: int = 24
    rules: tuple[LabelSettings, ...] = (LabelSettings(), LabelSettings(rules="s4g"))
    policy: str | None = None
    """An S4G policy spec whose kept grasps are the frames (None: uniformly sampled frames)."""


@dataclass(frozen=True)
class CalibrationRow:
    scene_index: int
    tilt_deg: float
    success: bool
    kind: str
    verdicts: tuple[tuple[str, float], ...]
    """(reject reason, score) per rule set, in the config's order."""
    rotation: np.ndarray
    position: np.ndarray


class CalibrationWorker(SceneLabeller):
    """Settles a scene, samples frames on its objects, judges and executes each."""

    def __init__(self, config: CalibrationConfig):
        super().__init__(LabelSetSpec(scene=config.scene, seed=config.seed, labels=config.rules[0]))
        self.calibration = config
        self.policy = None
        if config.policy:
            from selfsup_grasp.policies.registry import make_policy

            self.policy = make_policy(config.policy)

    def run(self, scene_index: int) -> list[CalibrationRow]:
        c, world = self.calibration, self.world
        settled = settle_scene(world, c.seed, scene_index)
        rng = streams.S4G_CALIBRATION.rng(c.seed, scene_index)
        surface, owner = self.complete_surface()
        rows = []
        if len(surface.points):
            for rotation, position in self.frames(settled, surface, owner, rng):
                verdicts = []
                for settings in c.rules:
                    reject, score = judge_grasp(rotation, position, surface, owner, world.gripper.spec, settings)
                    verdicts.append((REJECTS[reject], score))
                outcome = attempt_from_state(world, settled, PoseGrasp(position, rotation))
                tilt = math.degrees(math.acos(float(np.clip(-rotation[2, 0], -1, 1))))
                rows.append(CalibrationRow(scene_index, tilt, outcome.success, outcome.kind, tuple(verdicts), rotation,
                                           position))
        world.discard(settled.state)
        return rows


    def frames_of_policy(self, settled) -> list[tuple[np.ndarray, np.ndarray]]:
        """The first `per_scene` grasps the policy keeps on the scene's view."""
        camera = self.world.spec.camera
        cloud, _ = view_cloud(settled.frame.depth, camera.intrinsics, camera.world_from_camera,
                              self.world.spec.reach_bounds)
        self.policy.reset(settled.index)
        if len(cloud) < 32:
            return []
        _, rotations, positions, kept = self.policy.grasps(cloud)
        return [(rotations[k], positions[k].astype(float)) for k in kept[:self.calibration.per_scene]]

    def frames(self, settled, complete: Surface, owners: np.ndarray,
               rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
        if self.policy is not None:
            return self.frames_of_policy(settled)
        _, first = np.unique(owners, return_index=True)  # each object's points, in the scene's order
        objects = [Surface(p, n) for p, n in zip(*(np.split(a, np.sort(first)[1:]) for a in
                                                   (complete.points, complete.normals)))]
        return sample_frames(objects, self.world.gripper.spec.open_width, self.calibration.per_scene, rng)


def sample_frames(objects: list[Surface], open_width: float, count: int,
                  rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """`count` frames (rotation, TCP) drawn as the module says, on objects drawn uniformly."""
    frames = []
    while len(frames) < count:
        surface = objects[int(rng.integers(len(objects)))]
        i, j = rng.integers(len(surface.points), size=2)
        line = surface.points[j] - surface.points[i]
        width = float(np.linalg.norm(line))
        if not 1e-3 < width < open_width:
            continue
        y = line / width
        u = np.cross(y, [0.0, 0.0, 1.0]) if abs(y[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(y, u)
        phi = rng.uniform(0, 2 * math.pi)
        x = math.cos(phi) * u + math.sin(phi) * v
        if x[2] > 0:  # from below the horizontal
            continue
        rotation = np.stack([x, y, np.cross(x, y)], axis=1)
        centre = (surface.points[i] + surface.points[j]) / 2
        frames.append((rotation, centre - x * rng.uniform(*DEPTHS)))
    return frames


def run_calibration(config: CalibrationConfig, scenes: int, pool: Pool | int = 2,
                    progress: bool = True) -> list[CalibrationRow]:
    """Rows of scenes 0..scenes-1, in scene order whatever finished first."""
    out: dict[int, list[CalibrationRow]] = {}
    for rows in run_tasks(CalibrationWorker, config, list(range(scenes)), pool, desc="labeller vs physics",
                          unit="scene", progress=progress, leave=True):
        if rows:
            out[rows[0].scene_index] = rows
    return [r for k in sorted(out) for r in out[k]]


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (ties count half); NaN with one class."""
    from scipy.stats import rankdata

    positives, negatives = int(labels.sum()), int((~labels).sum())
    if not positives or not negatives:
        return float("nan")
    ranks = rankdata(scores)
    return float((ranks[labels].sum() - positives * (positives + 1) / 2) / (positives * negatives))


def calibration_tables(rows: list[CalibrationRow], names: list[str], out: str | Path, title: str) -> Path:
    """Precision, recall, agreement and AUC per rule set; the gripper's outcome per reject
    reason and rule set; every attempt as CSV."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lifted = np.array([r.success for r in rows])
    table = []
    for k, name in enumerate(names):
        feasible = np.array([r.verdicts[k][0] == "feasible" for r in rows])
        scores = np.array([r.verdicts[k][1] for r in rows])
        tp = int((feasible & lifted).sum())
        auc = roc_auc(scores, lifted)
        table.append((name, len(rows), _rate(tp, int(feasible.sum())), _rate(tp, int(lifted.sum())),
                      _rate(int((feasible == lifted).sum()), len(rows)), "-" if math.isnan(auc) else f"{auc:.3f}"))
    md, _ = write_table(out, "calibration", ["rules", "frames", "precision (feasible that lift)",
                                             "recall (lifting judged feasible)", "verdict = gripper's label",
                                             "score ROC AUC"], table, title=title)
    by_reason = []
    for k, name in enumerate(names):
        for reason, n in Counter(r.verdicts[k][0] for r in rows).most_common():
            mine = [r for r in rows if r.verdicts[k][0] == reason]
            by_reason.append((name, reason, n, _rate(sum(r.success for r in mine), n)))
    write_table(out, "calibration_by_reason", ["rules", "verdict", "frames", "lifted (gripper-sensed)"], by_reason,
                title="What the gripper sensed, by each rule set's verdict")
    kinds = [(kind, n) for kind, n in Counter(r.kind for r in rows).most_common()]
    write_table(out, "calibration_outcomes", ["physical outcome", "frames"], kinds, title="What physics did")
    with (out / "calibration_attempts.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["scene_index", "tilt_deg", "success", "kind",
                         *(f"{n}_{part}" for n in names for part in ("verdict", "score"))])
        for r in rows:  # the frames themselves: rebuilt from the scene's seed (`sample_frames`)
            writer.writerow([r.scene_index, f"{r.tilt_deg:.1f}", r.success, r.kind,
                             *(v for verdict in r.verdicts for v in (verdict[0], f"{verdict[1]:.4f}"))])
    return md



def _rate(k: int, n: int) -> str:
    return str(Rate(k, n)) if n else "- (none)"
