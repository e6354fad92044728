"""Physical self-supervision for S4G: the gripper's own labels of executed SE(3) grasps, moved
onto the label set's voxel clouds.

A trial of an S4G stage campaign was run on a scene of the label set itself (the same scene
file, seed and index), so its executed grasp lands on that scene's cloud: the points in the
grasp's closing region, and the points within the labeller's assignment radius of them (of the
TCP where the pads held no point), are where it speaks - but only for the labels that describe
that grasp: a point's label is overridden where it is negative or its grasp lies within
`SAME_GRASP_MM` and `SAME_GRASP_DEG` of the executed one (a point may hold another, different
grasp the trial says nothing about). A lift makes them positives of the top score class with the
executed rotation and centre (the gripper proved that grasp); a failure makes them negatives,
weighted Gamma where the chooser had scored the grasp at least `hard_score` (the hard
negatives of Pinto and Gupta's section 3.D). Trials apply in trial order.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from selfsup_grasp.core.config import ConfigError, first_difference
from selfsup_grasp.core.geometry import matrix_from_rotvec
from selfsup_grasp.core.gripper import BAXTER, GripperSpec
from selfsup_grasp.core.gripper_boxes import GripperBoxes, closing_members, rotation_distance
from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.learners.s4g.label_store import LabelStore
from selfsup_grasp.learners.s4g.labels import CLASS_VALUES, LabelSettings

TOP_CLASS = len(CLASS_VALUES) - 1
SAME_GRASP_MM = 20.0
SAME_GRASP_DEG = 30.0
"""A point's grasp this near the executed one (centre, rotation over the gripper's flip) is the
executed grasp, as S4G's NMS counts two grasps the same."""


@dataclass(frozen=True)
class PhysicalTrial:
    """One executed SE(3) grasp and what the gripper sensed."""

    scene_index: int
    rotation: np.ndarray
    position: np.ndarray
    success: bool
    chooser_score: float
    """The collecting policy's score of the grasp (NaN where it had none)."""


@dataclass
class OverrideCounts:
    """What the trials did to the labels: trials applied, the voxel points whose labels they set,
    analytic negatives made positive and positives made negative, and the hard negatives."""

    trials: int = 0
    points: int = 0
    flipped_to_positive: int = 0
    flipped_to_negative: int = 0
    hard_negatives: int = 0


def read_trials(folder: str | Path, scene: dict, seed: int) -> list[PhysicalTrial]:
    """The valid SE(3) trials of a campaign folder, checked to have run on the label set's
    scenes (`scene`: its resolved scene, `seed`: its seed)."""
    with TrialStore.open(Path(folder) / DB_NAME, readonly=True) as store:
        identity = store.identity
        if identity["scene"] != scene or identity["seed"] != seed:
            theirs = {"scene": identity["scene"], "seed": identity["seed"]}
            raise ConfigError(f"{folder}: its trials ran on other scenes than the label set's "
                              f"({first_difference({'scene': scene, 'seed': seed}, theirs)})")
        t = store.trials("valid = 1 AND grasp_kind = 'pose'")
    rotvecs = np.c_[t["rotvec_x"], t["rotvec_y"], t["rotvec_z"]]
    positions = np.c_[t["x"], t["y"], t["z"]]
    return [PhysicalTrial(int(k), matrix_from_rotvec(r), p, bool(s), float(c))
            for k, r, p, s, c in zip(t["scene_index"], rotvecs, positions, t["success"], t["prior_score"])]


def apply_trials(points: np.ndarray, classes: np.ndarray, scores: np.ndarray, rotations: np.ndarray,
                 offsets: np.ndarray, weights: np.ndarray, trials: list[PhysicalTrial], gamma: float,
                 hard_score: float, counts: OverrideCounts, spec: GripperSpec = BAXTER,
                 settings: LabelSettings = LabelSettings()) -> None:
    """Write one scene's trials into its labels and weights (in place). `rotations` V x 3 x 3 and
    `offsets` V x 3, or V x K x ... with a point's K choices: a trial replaces all of them."""
    if not trials or not len(points):
        return
    if rotations.ndim == 3:  # views with one choice: writes go through to the caller's arrays
        rotations, offsets = rotations[:, None], offsets[:, None]
    boxes = GripperBoxes.of(spec, settings.approach_distance)
    tree = cKDTree(points)
    for trial in trials:
        _, member, _ = closing_members(trial.rotation[None], trial.position[None], points, boxes)
        seeds = points[member] if len(member) else trial.position[None]
        near = np.unique(np.concatenate([np.asarray(n, int) for n in tree.query_ball_point(
            seeds, settings.assign_radius)] + [member]))
        counts.trials += 1
        centre_mm = 1000 * np.linalg.norm(points[near] + offsets[near, 0] - trial.position, axis=1)
        turn = np.degrees(rotation_distance(rotations[near, 0].astype(np.float64),
                                            np.broadcast_to(trial.rotation, (len(near), 3, 3))))
        near = near[(classes[near] == 0) | ((centre_mm < SAME_GRASP_MM) & (turn < SAME_GRASP_DEG))]
        if not len(near):
            continue
        counts.points += len(near)
        if trial.success:
            counts.flipped_to_positive += int(np.sum(classes[near] == 0))
            classes[near], scores[near] = TOP_CLASS, CLASS_VALUES[TOP_CLASS]
            rotations[near] = trial.rotation
            offsets[near] = (trial.position - points[near])[:, None]
            weights[near] = 1.0
        else:
            counts.flipped_to_negative += int(np.sum(classes[near] > 0))
            hard = np.isfinite(trial.chooser_score) and trial.chooser_score >= hard_score
            counts.hard_negatives += int(hard)
            classes[near], scores[near] = 0, 0.0
            weights[near] = gamma if hard else 1.0


def add_trials(samples: Any, labels: str, config: Any) -> OverrideCounts:
    """Override the label set `labels`' labels (the first of `samples`' folders: a training
    run's `CloudSamples`) with the physical trials of `config.trials` (run on its scenes), in
    place; `config.physical_only` keeps only the trials' labels and scenes."""
    with LabelStore.open(labels, readonly=True) as store:
        identity = store.identity
    by_scene: dict[int, list] = {}
    for folder in config.trials:
        for trial in read_trials(folder, identity["scene"], identity["seed"]):
            by_scene.setdefault(trial.scene_index, []).append(trial)
    counts, keep = OverrideCounts(), []
    for i, (scene, (f, k)) in enumerate(zip(samples.scenes, samples.sources)):
        trials = by_scene.get(k, []) if f == 0 else []
        if config.physical_only:
            scene.classes[:], scene.scores[:] = 0, 0.0
        scene.weights = np.full(len(scene.points), 0.0 if config.physical_only else 1.0, np.float32)
        apply_trials(scene.points, scene.classes, scene.scores, scene.rotations, scene.offsets, scene.weights,
                     trials, config.gamma, config.hard_score, counts)
        if not config.physical_only or trials:
            keep.append(i)
    if not counts.trials:
        raise ConfigError(f"no valid SE(3) trials on the label set's scenes in {', '.join(config.trials)}")
    if len(keep) < len(samples.scenes):
        for name in ("scenes", "sources", "rows", "distinct", "indices"):
            setattr(samples, name, [getattr(samples, name)[i] for i in keep])
    return counts
