"""Two labels per attempt: the analytic labeller's verdict beside the gripper's own sensing.

Scenes of a label set are rebuilt from their seeds (the same settled state, checked against
the stored poses), and candidate frames the labeller judged feasible and infeasible are
executed through the one grasp path from the scene's snapshot. This calibrates the analytic
labeller against the simulator's physics.
"""

from __future__ import annotations

import csv
import time
from collections import Counter
from collections.abc import Iterator, Sequence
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
from selfsup_grasp.pipeline.trials import Attempt, SettledScene, Verdict, attempt_from_state, settle_scene
from selfsup_grasp.policies.base import Decision
from selfsup_grasp.sim.scene import SceneSpec, World

POSE_TOLERANCE = 0.002
"""A rebuilt scene is used only if its objects rest within this (m) of the stored poses. A scene
rebuilds to the bit now; a label set made before random_urdfs/168 was redrawn holds scenes that
drew it, whose rest depended on the process's history (up to 0.6 mm for scene 115) or which now
hold another object: those are skipped (`skipped` counts them)."""


@dataclass(frozen=True)
class FrameAttempt:
    """A stored candidate frame executed: the one attempt record (`pipeline.trials.Attempt`, the
    labeller's verdict and score on the frame as its `verdict`), and what a study adds to it."""

    attempt: Attempt

    @property
    def scene_index(self) -> int:
        return self.attempt.scene_index

    @property
    def success(self) -> bool:
        return self.attempt.outcome.success

    @property
    def lifted_truth(self) -> bool:
        return self.attempt.outcome.lifted_truth

    @property
    def kind(self) -> str:
        """What physics did (`sim.grasp.FAILURE_KINDS`, 'lifted', 'two objects grasped')."""
        return self.attempt.outcome.kind

    @property
    def approach_tilt_deg(self) -> float:
        return self.attempt.approach_tilt_deg


@dataclass(frozen=True)
class Executed(FrameAttempt):
    """A frame executed to meet the labeller's verdict on it with the gripper's sensing."""

    COLUMNS = ("scene_index", "analytic_score", "analytic_class", "reject", "success", "lifted_truth", "kind",
               "approach_tilt_deg")

    @property
    def analytic_score(self) -> float:
        return self.attempt.verdict[1]

    @property
    def analytic_class(self) -> int:
        """The score's class (`labels.score_class`)."""
        return int(score_class(np.array([self.analytic_score]))[0])

    @property
    def reject(self) -> str:
        """The labeller's verdict: 'feasible' or why not (`labels.REJECTS`)."""
        return self.attempt.verdict[0]


def execute_frame(world: World, settled: SettledScene, action: PoseGrasp, attempt_index: int,
                  verdict: Verdict) -> Attempt:
    """One stored frame executed from its scene's snapshot, as an attempt the labeller judged."""
    start = time.perf_counter()
    outcome = attempt_from_state(world, settled, action)
    return Attempt(settled.index, attempt_index, Decision(action), outcome, time.perf_counter() - start,
                   verdict=verdict)


def write_attempts(path: Path, rows: Sequence[FrameAttempt], columns: Sequence[str]) -> None:
    """Every executed frame as a CSV row of `columns` (the study's own fields and the attempt's)."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for r in rows:
            writer.writerow([getattr(r, k) for k in columns])


@dataclass
class Agreement:
    rows: list[Executed]
    scenes: int
    skipped: list[tuple[int, float]]
    """(scene index, largest position difference in m) of scenes that did not rebuild."""


def rebuilt_scenes(folder: str | Path, skipped: list[tuple[int, float]]) -> Iterator[tuple[int, object, World,
                                                                                          SettledScene]]:
    """Each scene of a label set rebuilt from its seed, in index order: (index, stored scene,
    world, settled state), the world reset after each. A scene whose objects do not rest at
    the stored poses is left out and appended to `skipped` (index, largest difference in m)."""
    with LabelStore.open(folder, readonly=True) as store:
        identity = store.identity
        spec = from_dict(SceneSpec, identity["scene"], where=f"{folder}: its scene")  # as it was labelled
        label_seed = identity["seed"]
        world = World(spec)
        try:
            for k in store.scene_indices():
                scene = store.scene(k)
                settled = settle_scene(world, label_seed, k)
                poses = world.object_poses()
                stored = np.array([o["pose"] for o in scene.objects]).reshape(-1, 7)
                moved = (float(np.abs(poses[:, :3] - stored[:, :3]).max(initial=0)) if poses.shape == stored.shape
                         else float("inf"))
                if moved > POSE_TOLERANCE:
                    skipped.append((k, moved))
                else:
                    yield k, scene, world, settled
                world.discard(settled.state)
        finally:
            world.close()


def _check_rebuilt(folder: str | Path, used: int, skipped: list[tuple[int, float]]) -> None:
    if len(skipped) > max(3, used // 4):
        raise StoreError(f"{folder}: {len(skipped)} of {len(skipped) + used} scenes do not rebuild to their stored "
                         f"poses (another simulator build or scene file?)")


def run_agreement(folder: str | Path, attempts: int, per_scene: int = 8, seed: int = 0,
                  progress: bool = True) -> Agreement:
    """Execute about `attempts` stored candidate frames, half analytic positives and half
    negatives (`per_scene` per scene, drawn by `seed`), scene by scene in index order."""
    from tqdm import tqdm

    rows: list[Executed] = []
    skipped: list[tuple[int, float]] = []
    used = 0
    bar = tqdm(total=attempts, unit="grasp", desc="analytic vs physical", disable=not progress, mininterval=1.0)
    scenes = rebuilt_scenes(folder, skipped)
    try:
        for k, scene, world, settled in scenes:
            if len(rows) >= attempts:
                break
            used += 1
            a = scene.arrays
            rng = streams.S4G_REJECTS.rng(seed, k)
            positive, negative = np.flatnonzero(a["frame_scores"] > 0), np.flatnonzero(a["frame_scores"] <= 0)
            half = per_scene // 2
            chosen = [*rng.choice(positive, min(half, len(positive)), replace=False),
                      *rng.choice(negative, min(per_scene - min(half, len(positive)), len(negative)),
                                  replace=False)]
            for i, f in enumerate(chosen):
                action = PoseGrasp(a["frame_positions"][f].astype(float), a["frame_rotations"][f].astype(float))
                score = float(a["frame_scores"][f])
                attempt = execute_frame(world, settled, action, i, (REJECTS[int(a["frame_rejects"][f])], score))
                rows.append(Executed(attempt))
                bar.update()
    finally:
        scenes.close()
        bar.close()
    _check_rebuilt(folder, used, skipped)
    return Agreement(rows, used, skipped)


AXES = ("approach", "closing", "normal")
"""The gripper frame's axes (columns of a grasp's rotation), as `core.gripper` names them."""


@dataclass(frozen=True)
class Shifted(FrameAttempt):
    """One labeller-feasible frame executed with its TCP moved along one of its own axes."""

    frame: int
    axis: str
    shift_mm: float
    """Signed: + along the axis (deeper, for the approach), - against it."""

    COLUMNS = ("scene_index", "frame", "axis", "shift_mm", "success", "kind", "approach_tilt_deg")


def run_tolerance(folder: str | Path, frames: int, shifts_mm: tuple[float, ...] = (3, 6, 10, 15),
                  per_scene: int = 2, seed: int = 0, min_score: float = 2 / 3,
                  progress: bool = True) -> list[Shifted]:
    """The executor's tolerance to a misplaced grasp centre: about `frames` stored frames the
    labeller judged feasible with a score above `min_score` (the top class, the frames a policy
    aims at: 89 % of them lift as labelled, 59 % of the middle class), `per_scene` per scene
    drawn by `seed`, each executed as labelled and with its TCP moved by +-each of `shifts_mm`
    along each of its axes."""
    from tqdm import tqdm

    moves = [("none", 0.0)] + [(axis, sign * m) for axis in AXES for m in shifts_mm for sign in (-1, 1)]
    rows: list[Shifted] = []
    skipped: list[tuple[int, float]] = []
    used = done = 0
    bar = tqdm(total=frames * len(moves), unit="grasp", desc="tolerance", disable=not progress, mininterval=1.0)
    scenes = rebuilt_scenes(folder, skipped)
    try:
        for k, scene, world, settled in scenes:
            if done >= frames:
                break
            used += 1
            a = scene.arrays
            positive = np.flatnonzero(a["frame_scores"] > min_score)
            rng = streams.S4G_REJECTS.rng(seed, k)
            for f in rng.choice(positive, min(per_scene, len(positive), frames - done), replace=False):
                rotation = a["frame_rotations"][f].astype(float)
                verdict = (REJECTS[int(a["frame_rejects"][f])], float(a["frame_scores"][f]))
                for axis, shift in moves:
                    position = a["frame_positions"][f].astype(float)
                    if axis != "none":
                        position = position + shift / 1000 * rotation[:, AXES.index(axis)]
                    attempt = execute_frame(world, settled, PoseGrasp(position, rotation), len(rows), verdict)
                    rows.append(Shifted(attempt, int(f), axis, shift))
                    bar.update()
                done += 1
    finally:
        scenes.close()
        bar.close()
    _check_rebuilt(folder, used, skipped)
    return rows


def tolerance_tables(rows: list[Shifted], out: str | Path, title: str) -> Path:
    """Success against shift, per axis (Markdown + CSV), a plot, and every attempt as CSV."""
    from selfsup_grasp.core.plotting import figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = [r for r in rows if r.axis == "none"]
    shifts = sorted({abs(r.shift_mm) for r in rows if r.axis != "none"})
    header = ["axis", "shift (mm)", "grasps", "lifted (gripper-sensed)", "of the unshifted's lifts"]
    table = [("none", 0, len(base), str(Rate(sum(r.success for r in base), len(base))), "")]
    lifted_base = {(r.scene_index, r.frame) for r in base if r.success}
    curves: dict[str, list[tuple[float, float]]] = {}
    for axis in AXES:
        for shift in sorted({r.shift_mm for r in rows if r.axis == axis}):
            mine = [r for r in rows if r.axis == axis and r.shift_mm == shift]
            kept = [r for r in mine if (r.scene_index, r.frame) in lifted_base]
            table.append((axis, f"{shift:+g}", len(mine), str(Rate(sum(r.success for r in mine), len(mine))),
                          str(Rate(sum(r.success for r in kept), len(kept)))))
            curves.setdefault(axis, []).append((shift, float(np.mean([r.success for r in mine]))))
    md, _ = write_table(out, "tolerance", header, table, title=title)
    write_attempts(out / "tolerance_attempts.csv", rows, Shifted.COLUMNS)
    with figure(out / "tolerance.png", 1, 1, figsize=(6, 4)) as (fig, ax):
        rate = float(np.mean([r.success for r in base])) if base else float("nan")
        for axis, points in curves.items():
            ax.plot(*zip(*points), "o-", label=axis)
        ax.axhline(rate, color="k", ls=":", label="as labelled")
        ax.set_xlabel("TCP shift along the grasp's own axis (mm)")
        ax.set_ylabel("lifted")
        ax.set_title(f"executor tolerance ({len(base)} feasible frames, up to {max(shifts, default=0):g} mm)")
        ax.legend(fontsize=8)
    return md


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
    write_attempts(out / "agreement_attempts.csv", rows, Executed.COLUMNS)
    return md
