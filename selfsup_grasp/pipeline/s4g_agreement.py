"""Two labels per attempt: the analytic labeller's verdict beside the gripper's own sensing.

Scenes of a label set are rebuilt from their seeds (the same settled state, checked against
the stored poses), and candidate frames the labeller judged feasible and infeasible are
executed through the one grasp path from the scene's snapshot. This calibrates the analytic
labeller against the simulator's physics.
"""

from __future__ import annotations

import csv
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.grasps import PoseGrasp
from selfsup_grasp.data.label_store import LabelStore
from selfsup_grasp.data.store import StoreError
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learners.s4g.labels import REJECTS, score_class
from selfsup_grasp.pipeline.s4g_labels import LabelConfig
from selfsup_grasp.pipeline.trials import attempt_from_state, settle_scene
from selfsup_grasp.sim.scene import SceneSpec, World

POSE_TOLERANCE = 1e-4
"""A rebuilt scene's object positions must match the stored ones to this (m)."""


@dataclass(frozen=True)
class Executed:
    scene_index: int
    analytic_score: float
    analytic_class: int
    reject: str
    success: bool
    lifted_truth: bool
    kind: str
    """What physics did (`sim.grasp.FAILURE_KINDS`, 'lifted', 'two objects grasped')."""
    approach_tilt_deg: float


def run_agreement(folder: str | Path, attempts: int, per_scene: int = 8, seed: int = 0,
                  progress: bool = True) -> list[Executed]:
    """Execute about `attempts` stored candidate frames, half analytic positives and half
    negatives (`per_scene` per scene, drawn by `seed`), scene by scene in index order."""
    from tqdm import tqdm

    with LabelStore.open(folder, readonly=True) as store:
        identity = store.identity
        config = LabelConfig(name=identity["name"], scene=identity["scene"]["name"], seed=identity["seed"])
        spec = SceneSpec.load(config.scene) if _same_scene(config.scene, identity) else None
        if spec is None:
            raise StoreError(f"{folder}: its scene {identity['scene']['name']!r} is not the shipped scene of that "
                             f"name any more; the scenes cannot be rebuilt")
        world = World(spec)
        rows: list[Executed] = []
        bar = tqdm(total=attempts, unit="grasp", desc="analytic vs physical", disable=not progress, mininterval=1.0)
        try:
            for k in store.scene_indices():
                if len(rows) >= attempts:
                    break
                scene = store.scene(k)
                settled = settle_scene(world, config.seed, k)
                poses = world.object_poses()
                stored = np.array([o["pose"] for o in scene.objects]).reshape(-1, 7)
                if poses.shape != stored.shape or np.abs(poses[:, :3] - stored[:, :3]).max(initial=0) > POSE_TOLERANCE:
                    raise StoreError(f"{folder}: scene {k} does not rebuild to its stored poses (another simulator "
                                     f"build or scene file?)")
                a = scene.arrays
                rng = seeding.S4G_REJECTS.rng(seed, k)
                positive, negative = np.flatnonzero(a["frame_scores"] > 0), np.flatnonzero(a["frame_scores"] <= 0)
                half = per_scene // 2
                chosen = [*rng.choice(positive, min(half, len(positive)), replace=False),
                          *rng.choice(negative, min(per_scene - min(half, len(positive)), len(negative)),
                                      replace=False)]
                for f in chosen:
                    action = PoseGrasp(a["frame_positions"][f].astype(float), a["frame_rotations"][f].astype(float))
                    outcome = attempt_from_state(world, settled, action)
                    score = float(a["frame_scores"][f])
                    rows.append(Executed(k, score, int(score_class(np.array([score]))[0]),
                                         REJECTS[int(a["frame_rejects"][f])], outcome.success, outcome.lifted_truth,
                                         outcome.kind,
                                         float(np.degrees(np.arccos(np.clip(-action.rotation[2, 0], -1, 1))))))
                    bar.update()
                world.discard(settled.state)
        finally:
            bar.close()
            world.close()
    return rows


def _same_scene(name: str, identity: dict) -> bool:
    from selfsup_grasp.core.config import to_dict

    return to_dict(SceneSpec.load(name)) == identity["scene"]


def agreement_tables(rows: list[Executed], out: str | Path, title: str) -> Path:
    """The agreement table (analytic verdict x physical lift), by score class, by reject
    reason and by physical failure kind; plus every attempt as CSV."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pos = [r for r in rows if r.analytic_score > 0]
    neg = [r for r in rows if r.analytic_score <= 0]
    table = [
        ("analytic positive", len(pos), str(Rate(sum(r.success for r in pos), len(pos)))),
        ("analytic negative", len(neg), str(Rate(sum(r.success for r in neg), len(neg)))),
    ]
    for c in (1, 2, 3):
        mine = [r for r in pos if r.analytic_class == c]
        if mine:
            table.append((f"  positive, score class {c}", len(mine),
                          str(Rate(sum(r.success for r in mine), len(mine)))))
    for reason in REJECTS[1:]:
        mine = [r for r in neg if r.reject == reason]
        if mine:
            table.append((f"  negative: {reason}", len(mine), str(Rate(sum(r.success for r in mine), len(mine)))))
    agree = sum((r.analytic_score > 0) == r.success for r in rows)
    table.append(("agreement (analytic verdict = gripper's label)", len(rows), str(Rate(agree, len(rows)))))
    md, _ = write_table(out, "agreement", ["analytic verdict", "grasps", "lifted (gripper-sensed)"], table, title=title)
    kinds = []
    for label, group in (("analytic positive", pos), ("analytic negative", neg)):
        for kind, n in Counter(r.kind for r in group).most_common():
            kinds.append((label, kind, n, f"{100 * n / max(1, len(group)):.1f}%"))
    write_table(out, "agreement_outcomes", ["analytic verdict", "physical outcome", "grasps", "share"], kinds,
                title="What physics did, by the analytic verdict")
    with (out / "agreement_attempts.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(list(Executed.__dataclass_fields__))
        for r in rows:
            writer.writerow([getattr(r, k) for k in Executed.__dataclass_fields__])
    return md
