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

from selfsup_grasp.core.config import from_dict
from selfsup_grasp.core.grasps import PoseGrasp
from selfsup_grasp.data.trial_store import StoreError
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learners.s4g import streams
from selfsup_grasp.learners.s4g.label_store import LabelStore
from selfsup_grasp.learners.s4g.labels import REJECTS, score_class
from selfsup_grasp.pipeline.trials import attempt_from_state, settle_scene
from selfsup_grasp.sim.scene import SceneSpec, World

POSE_TOLERANCE = 0.002
"""A rebuilt scene is used only if its objects rest within this (m) of the stored poses. A scene
rebuilds to the bit now; a label set made before random_urdfs/168 was redrawn holds scenes that
drew it, whose rest depended on the process's history (up to 0.6 mm for scene 115) or which now
hold another object: those are skipped (`skipped` counts them)."""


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


@dataclass
class Agreement:
    rows: list[Executed]
    scenes: int
    skipped: list[tuple[int, float]]
    """(scene index, largest position difference in m) of scenes that did not rebuild."""


def run_agreement(folder: str | Path, attempts: int, per_scene: int = 8, seed: int = 0,
                  progress: bool = True) -> Agreement:
    """Execute about `attempts` stored candidate frames, half analytic positives and half
    negatives (`per_scene` per scene, drawn by `seed`), scene by scene in index order."""
    from tqdm import tqdm

    with LabelStore.open(folder, readonly=True) as store:
        identity = store.identity
        spec = from_dict(SceneSpec, identity["scene"], where=f"{folder}: its scene")  # as it was labelled
        label_seed = identity["seed"]
        world = World(spec)
        rows: list[Executed] = []
        skipped: list[tuple[int, float]] = []
        used = 0
        bar = tqdm(total=attempts, unit="grasp", desc="analytic vs physical", disable=not progress, mininterval=1.0)
        try:
            for k in store.scene_indices():
                if len(rows) >= attempts:
                    break
                scene = store.scene(k)
                settled = settle_scene(world, label_seed, k)
                poses = world.object_poses()
                stored = np.array([o["pose"] for o in scene.objects]).reshape(-1, 7)
                if poses.shape != stored.shape:
                    skipped.append((k, float("inf")))
                    world.discard(settled.state)
                    continue
                moved = float(np.abs(poses[:, :3] - stored[:, :3]).max(initial=0))
                if moved > POSE_TOLERANCE:
                    skipped.append((k, moved))
                    world.discard(settled.state)
                    continue
                used += 1
                a = scene.arrays
                rng = streams.S4G_REJECTS.rng(seed, k)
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
    if len(skipped) > max(3, used // 4):
        raise StoreError(f"{folder}: {len(skipped)} of {len(skipped) + used} scenes do not rebuild to their stored "
                         f"poses (another simulator build or scene file?)")
    return Agreement(rows, used, skipped)


def agreement_tables(agreement: Agreement, out: str | Path, title: str) -> Path:
    """The agreement table (analytic verdict x physical lift), by score class, by reject
    reason and by physical failure kind; plus every attempt as CSV."""
    rows = agreement.rows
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
    worst = max((m for _, m in agreement.skipped), default=0.0)
    table.append((f"scenes rebuilt and used / skipped (rest > {1000 * POSE_TOLERANCE:.0f} mm from the stored poses; "
                  f"worst {1000 * worst:.1f} mm)", agreement.scenes, str(len(agreement.skipped))))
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
