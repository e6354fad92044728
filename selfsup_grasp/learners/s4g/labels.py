"""S4G's analytic labeller: grasps from the complete ("amodal") scene geometry, labels on the view.

Per object (cached by the caller per object and scale): surface points a few mm apart with
normals, from the geometry the simulator collides with; antipodal contact pairs within the
gripper's opening; frames about each contact line at `approaches` directions; the object's own
points must not touch the swept gripper. Per scene: the frames moved to the settled poses and
checked against every other object and the table under small perturbations; score =
antipodal x occupancy; each complete-scene point keeps the best frame whose closing region
holds it, and each viewed point takes the frame of its nearest complete-scene point within
`assign_radius`. `geometry = "visible"` checks frames against the view cloud
only (the ablation of S4G's central claim).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from selfsup_grasp.core.gripper import GripperSpec
from selfsup_grasp.core.gripper_boxes import (
    GripperBoxes,
    below_table,
    check_frames,
    closing_members,
    perturbations,
)
from selfsup_grasp.learners.s4g.executor_model import execute_frames
from selfsup_grasp.learners.s4g.settings import LabelSettings
from selfsup_grasp.learners.s4g.surface import Surface

SCORE_CLASSES = 4
"""0: no feasible grasp; 1, 2, 3: score in (0, 1/3], (1/3, 2/3], (2/3, 1] (S4G's three levels)."""
CLASS_VALUES = np.array([0.0, 1 / 3, 2 / 3, 1.0], np.float32)
"""The score each class stands for (the policy's expected score)."""


@dataclass
class ObjectGrasps:
    """Candidate frames on one object, in its own frame."""

    surface: Surface
    rotations: np.ndarray
    """M x 3 x 3, columns approach, closing, normal."""
    positions: np.ndarray
    """M x 3 TCP positions."""
    antipodal: np.ndarray
    """M: cos a1 cos a2 of the frame's contact pair."""
    width: np.ndarray
    """M: the contact pair's width (m)."""
    self_free: np.ndarray
    """M: the object's own points do not touch the swept gripper and enough lie between the pads."""


def object_grasps(surface: Surface, spec: GripperSpec, settings: LabelSettings,
                  rng: np.random.Generator) -> ObjectGrasps:
    """Antipodal pairs on the surface, frames about each contact line, the self-collision check.
    Under the `executor` rules a pair need only lie in the friction cone and fit the gripper, and
    the self check is the crash test alone: where the descent stops depends on the scene."""
    pts, nrm = surface.points.astype(np.float64), surface.normals.astype(np.float64)
    executor = settings.rules == "executor"
    tree = cKDTree(pts)
    pairs = tree.query_pairs(spec.open_width - settings.width_margin, output_type="ndarray")
    if len(pairs):
        d = pts[pairs[:, 1]] - pts[pairs[:, 0]]
        width = np.linalg.norm(d, axis=1)
        d /= np.maximum(width, 1e-9)[:, None]
        cos_i = -np.einsum("ij,ij->i", nrm[pairs[:, 0]], d)  # outward normal at i points away from j
        cos_j = np.einsum("ij,ij->i", nrm[pairs[:, 1]], d)
        score = cos_i * cos_j
        if executor:
            cone = math.cos(math.radians(settings.normal_cone)) if settings.normal_cone else 0.0
            keep = (width > spec.closed_width + settings.thin_margin) & (cos_i > cone) & (cos_j > cone)
        else:
            keep = (width > spec.closed_width + settings.width_margin) & (cos_i > 0) & (cos_j > 0)
            keep &= score > settings.antipodal_threshold
        pairs, d, score, width = pairs[keep], d[keep], score[keep], width[keep]
    if len(pairs) > settings.max_pairs:
        centres = (pts[pairs[:, 0]] + pts[pairs[:, 1]]) / 2
        pick = farthest_points(centres, settings.max_pairs, int(rng.integers(len(centres))))
        pairs, d, score, width = pairs[pick], d[pick], score[pick], width[pick]
    if len(pairs) == 0:
        empty = np.zeros((0, 3))
        return ObjectGrasps(surface, np.zeros((0, 3, 3)), empty, np.zeros(0), np.zeros(0), np.zeros(0, bool))
    centres = (pts[pairs[:, 0]] + pts[pairs[:, 1]]) / 2
    about = frames_about(d, settings.approaches)
    n, depths = settings.approaches, np.asarray(settings.depths)
    rotations = np.repeat(about, len(depths), axis=0)
    positions = (np.repeat(np.repeat(centres, n, axis=0), len(depths), axis=0)
                 - rotations[:, :, 0] * np.tile(depths, len(about))[:, None])
    antipodal = np.repeat(score, n * len(depths))
    if executor:
        crash = execute_frames(rotations, positions, pts, None, None, spec, settings, table=False)
        self_free = crash.reject != REJECTS.index("collision")
    else:
        boxes = GripperBoxes.of(spec, settings.approach_distance)
        check = check_frames(rotations, positions, pts, None, boxes, np.zeros((1, 3)), table_clearance=None)
        self_free = ~check.collides & (check.closing_points >= settings.min_closing_points)
    return ObjectGrasps(surface, rotations, positions, antipodal, np.repeat(width, n * len(depths)), self_free)


def farthest_points(points: np.ndarray, count: int, start: int = 0) -> np.ndarray:
    """Indices of `count` points spread by farthest point sampling (fpsample's kd-tree variant)."""
    import fpsample

    if count >= len(points):
        return np.arange(len(points))
    return np.sort(fpsample.bucket_fps_kdline_sampling(np.ascontiguousarray(points, np.float32), count, h=5,
                                                       start_idx=start)).astype(np.int64)


def frames_about(closing: np.ndarray, approaches: int) -> np.ndarray:
    """For each closing direction (N x 3), `approaches` frames whose approach axes turn about it
    in equal steps, the first as close to straight down as the line allows (N*A x 3 x 3)."""
    y = closing / np.linalg.norm(closing, axis=1, keepdims=True)
    down = np.array([0.0, 0.0, -1.0])
    u = down - (y @ down)[:, None] * y
    degenerate = np.linalg.norm(u, axis=1) < 1e-6
    u[degenerate] = np.cross(y[degenerate], [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(y, u)
    phi = 2 * math.pi * np.arange(approaches) / approaches
    x = np.cos(phi)[None, :, None] * u[:, None] + np.sin(phi)[None, :, None] * v[:, None]
    yy = np.broadcast_to(y[:, None], x.shape)
    z = np.cross(x, yy)
    return np.stack([x, yy, z], axis=-1).reshape(-1, 3, 3)


@dataclass
class SceneFrames:
    """Every candidate frame of a scene in the world, with its analytic verdict."""

    rotations: np.ndarray
    positions: np.ndarray
    score: np.ndarray
    """Analytic score in [0, 1]; 0: rejected (see `reject`)."""
    object_index: np.ndarray
    """Scene index of the object the frame was generated on."""
    reject: np.ndarray
    """Why rejected, as an index into `REJECTS` (0: feasible); 'table' for every frame that
    reaches below it, also where it would collide too ('collision' ranks first), unless the
    frames were tested in full: `rejects` tells those apart."""
    width: np.ndarray
    """The contact pair's width (m)."""
    untested: np.ndarray
    """Frames below the table whose points test was left out."""
    judge: Callable[[np.ndarray], np.ndarray] = field(repr=False, compare=False)
    """The reject codes of the frames at some indices, by the scene's full check."""
    execute: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = field(
        default=None, repr=False, compare=False)
    """The executor model on any frames (rotations, TCPs) in this scene (`executor` rules): each
    one's reject code, stopped TCP and score."""

    def rejects(self, indices: np.ndarray) -> np.ndarray:
        """The reject codes of the frames at `indices`, each as the full check gives it."""
        indices = np.asarray(indices)
        codes = self.reject[indices].copy()
        pending = np.flatnonzero(self.untested[indices])
        if len(pending):
            codes[pending] = self.judge(indices[pending])
        return codes


REJECTS = ("feasible", "self collision or empty", "collision", "table", "two objects", "too few points",
           "not antipodal", "too thin or too wide", "finger plate before its pad", "fingers blocked on descent")
"""Why a frame is not a positive. Under the `s4g` rules 'not antipodal' and 'too thin or too
wide' come only for another's grasp (`judge_grasp`): its own frames come from antipodal pairs
of a graspable width. Under the `executor` rules 'collision' and 'table' are met before the
guarded descent, 'not antipodal' is a contact outside the friction cone, and the last two come
only from them (executor_model.py)."""


@dataclass
class ViewLabels:
    """Per viewed point: class, score, the grasp's rotation and its TCP offset from the point;
    with `settings.choices` > 1, the point's first `choices` feasible frames by the target rule
    too (the first is the target; a point short of them repeats its last)."""

    points: np.ndarray
    classes: np.ndarray
    scores: np.ndarray
    rotations: np.ndarray
    offsets: np.ndarray
    rotation_choices: np.ndarray | None = None
    """V x K x 3 x 3 (K = `settings.choices` > 1), else None."""
    offset_choices: np.ndarray | None = None


def _anchored(frames: SceneFrames, rotations: np.ndarray, offsets: np.ndarray, points: np.ndarray,
              score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's frames (m x k) slid across their pads onto the point and judged again by the
    executor model: where the slid frame holds, it replaces the frame (its stopped TCP, its
    score); elsewhere the frame stays as it was."""
    if frames.execute is None:
        raise ValueError("anchored targets need the executor rules (the executor model judges the slid frames)")
    m, k = score.shape
    across = np.einsum("mkj,mkj->mk", offsets, rotations[..., :, 2])
    slid = (points[:, None] + offsets - across[..., None] * rotations[..., :, 2]).reshape(-1, 3)
    reject, stopped, new_score = frames.execute(rotations.reshape(-1, 3, 3).astype(float), slid.astype(float))
    holds = (reject == 0).reshape(m, k)
    moved = stopped.reshape(m, k, 3) - points[:, None]
    return (np.where(holds[..., None], moved, offsets).astype(np.float32),
            np.where(holds, new_score.reshape(m, k), score))


def score_class(score: np.ndarray) -> np.ndarray:
    """S4G's quantisation: 0 for no grasp, else 1..3 by thirds."""
    return np.where(score > 0, np.clip(np.ceil(score * 3), 1, 3), 0).astype(np.int64)


def scene_frames(objects: list[tuple[int, ObjectGrasps, np.ndarray]], view_points: np.ndarray,
                 view_owners: np.ndarray, spec: GripperSpec, settings: LabelSettings,
                 test_below_table: bool = True) -> tuple[SceneFrames, Surface]:
    """Move each object's frames to its settled pose (4 x 4) and check them in the scene.

    `objects`: (scene index, grasps, world_from_object). Returns the frames and the complete
    scene's surface (its points' owners are the scene indices), which `view_labels` assigns
    from. Under the `executor` rules a feasible frame's TCP is where the guarded descent stops.
    Under the `s4g` rules without `test_below_table`, a frame that reaches below the table
    (~96 % of a five-object scene's) is rejected for it without the points test, which would
    only tell whether it also collides: the same scores, and `SceneFrames.rejects` gives any
    frame's exact code."""
    cloud, normals, owners, rots, poss, anti, obj, self_free, widths = [], [], [], [], [], [], [], [], []
    for index, grasps, pose in objects:
        r, t = pose[:3, :3], pose[:3, 3]
        cloud.append(grasps.surface.points @ r.T + t)
        normals.append(grasps.surface.normals @ r.T)
        owners.append(np.full(len(grasps.surface.points), index))
        rots.append(np.einsum("ij,mjk->mik", r, grasps.rotations))
        poss.append(grasps.positions @ r.T + t)
        anti.append(grasps.antipodal)
        widths.append(grasps.width)
        obj.append(np.full(len(grasps.antipodal), index))
        self_free.append(grasps.self_free)
    complete = Surface(*(np.concatenate(c) if c else np.zeros((0, 3)) for c in (cloud, normals)))
    complete_owners = np.concatenate(owners) if owners else np.zeros(0, int)
    rotations = np.concatenate(rots) if rots else np.zeros((0, 3, 3))
    positions = np.concatenate(poss) if poss else np.zeros((0, 3))
    antipodal = np.concatenate(anti) if anti else np.zeros(0)
    self_ok = np.concatenate(self_free) if self_free else np.zeros(0, bool)
    reject = np.where(self_ok, 0, 1)
    todo = np.flatnonzero(reject == 0) if settings.geometry == "amodal" else np.arange(len(rotations))
    if settings.geometry == "amodal":
        points, point_normals, point_owners = complete.points, complete.normals, complete_owners
    else:
        points, point_normals, point_owners = view_points, None, view_owners
    untested = np.zeros(len(rotations), bool)
    widths = np.concatenate(widths) if widths else np.zeros(0)
    occupancy = np.zeros(len(rotations))
    if settings.rules == "executor":
        verdict = execute_frames(rotations[todo], positions[todo], points, point_normals, point_owners, spec,
                                 settings)
        reject[todo], occupancy[todo] = verdict.reject, _occupancy(verdict.closing_points, settings)
        positions[todo] = verdict.positions
        widths[todo] = np.where(verdict.reject == 0, verdict.width, widths[todo])
        antipodal[todo] = verdict.quality
    else:
        if not test_below_table:
            boxes = GripperBoxes.of(spec, settings.approach_distance)
            untested[todo] = below_table(rotations[todo], positions[todo], boxes,
                                         perturbations(settings.perturbation), settings.table_clearance)
            reject[untested] = REJECTS.index("table")
            todo = todo[~untested[todo]]
        reject[todo], occupancy[todo] = judge_frames(rotations[todo], positions[todo], points, point_owners, spec,
                                                     settings)
    score = np.where(reject == 0, antipodal * occupancy, 0.0)

    def judge(indices: np.ndarray) -> np.ndarray:
        return judge_frames(rotations[indices], positions[indices], points, point_owners, spec, settings)[0]

    def execute(frame_rotations: np.ndarray, frame_positions: np.ndarray) -> tuple[np.ndarray, ...]:
        verdict = execute_frames(frame_rotations, frame_positions, points, point_normals, point_owners, spec, settings)
        quality = np.where(verdict.reject == 0, verdict.quality * _occupancy(verdict.closing_points, settings), 0.0)
        return verdict.reject, verdict.positions, quality

    frames = SceneFrames(rotations, positions, score, np.concatenate(obj) if obj else np.zeros(0, int), reject,
                         widths, untested, judge, execute if settings.rules == "executor" else None)
    return frames, complete


def _occupancy(closing_points: np.ndarray, settings: LabelSettings) -> np.ndarray:
    """S4G's occupancy score min(ln |P_close|, L) / L."""
    return np.minimum(np.log(np.maximum(closing_points, 1)), settings.occupancy_log) / settings.occupancy_log


def judge_frames(rotations: np.ndarray, positions: np.ndarray, points: np.ndarray, owners: np.ndarray | None,
                 spec: GripperSpec, settings: LabelSettings,
                 normals: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The labeller's verdict on frames (any frames: its own candidates, a policy's grasps)
    against a cloud with point owners (and outward normals, which the `executor` rules test
    where given): the reject code per frame (an index into `REJECTS`, 0: feasible) and the
    occupancy score. Under the `s4g` rules: S4G's perturbations; under the `executor` rules,
    the executor model from each frame as commanded."""
    if settings.rules == "executor":
        verdict = execute_frames(rotations, positions, points, normals, owners, spec, settings)
        return verdict.reject, _occupancy(verdict.closing_points, settings)
    boxes = GripperBoxes.of(spec, settings.approach_distance)
    check = check_frames(rotations, positions, points, owners, boxes, perturbations(settings.perturbation),
                         settings.table_clearance)
    verdict = np.zeros(len(rotations), int)
    verdict[check.closing_points < settings.min_closing_points] = 5
    verdict[check.closing_owners > 1] = 4
    verdict[check.below_table] = 3
    verdict[check.collides] = 2
    return verdict, _occupancy(check.closing_points, settings)


def judge_grasp(rotation: np.ndarray, position: np.ndarray, surface: Surface, owners: np.ndarray,
                spec: GripperSpec, settings: LabelSettings) -> tuple[int, float]:
    """The labeller's verdict on any grasp (a policy's) against a complete cloud with normals.
    Under the `executor` rules: the executor model, score = contact quality x occupancy. Under
    the `s4g` rules: its checks (`judge_frames`), then the contact pair its own frames are built
    from - the first surface points each pad meets along the closing axis - which must be
    antipodal and of a width the gripper holds. Returns (reject code, score; 0 if rejected)."""
    rotation, position = np.asarray(rotation, float), np.asarray(position, float)
    if settings.rules == "executor":
        verdict = execute_frames(rotation[None], position[None], surface.points, surface.normals, owners, spec,
                                 settings)
        return int(verdict.reject[0]), float(verdict.quality[0] * _occupancy(verdict.closing_points, settings)[0])
    reject, occupancy = judge_frames(rotation[None], position[None], surface.points, owners, spec, settings)
    if reject[0] != 0:
        return int(reject[0]), 0.0
    boxes = GripperBoxes.of(spec, settings.approach_distance)
    _, member, local = closing_members(rotation[None], position[None], surface.points, boxes)
    first, last = member[np.argmin(local[:, 1])], member[np.argmax(local[:, 1])]
    closing = rotation[:, 1]
    antipodal = abs(float(surface.normals[first] @ closing)) * abs(float(surface.normals[last] @ closing))
    width = float(local[:, 1].max() - local[:, 1].min())
    if not spec.closed_width + settings.width_margin < width < spec.open_width - settings.width_margin:
        return REJECTS.index("too thin or too wide"), 0.0
    if antipodal < settings.antipodal_threshold:
        return REJECTS.index("not antipodal"), 0.0
    return 0, antipodal * float(occupancy[0])


def view_labels(frames: SceneFrames, complete: Surface, view_points: np.ndarray, spec: GripperSpec,
                settings: LabelSettings) -> ViewLabels:
    """Each complete-scene point keeps one feasible frame whose closing region holds it (by
    `settings.target`), and its next best up to `settings.choices`; each viewed point takes the
    frames of its nearest complete-scene point within `assign_radius`. Points without one are
    negatives."""
    n, k = len(view_points), settings.choices
    classes, scores = np.zeros(n, np.int64), np.zeros(n, np.float32)
    chosen = np.full((n, k), -1)
    good = np.flatnonzero(frames.score > 0)
    if len(good) and len(complete.points) and n:
        boxes = GripperBoxes.of(spec, settings.approach_distance)
        frame, member, local = closing_members(frames.rotations[good], frames.positions[good], complete.points, boxes)
        frame = good[frame]
        best = np.full((len(complete.points), k), -1)
        if settings.target == "best":
            by_score = np.argsort(frames.score[frame], kind="stable")  # ascending: the best frame writes last
            best[member[by_score], 0] = frame[by_score]
        else:
            approach = frames.rotations[frame, :, 0]
            tilt = np.floor(np.degrees(np.arccos(np.clip(-approach[:, 2], -1.0, 1.0))) / settings.tilt_bin)
            keys = [-frames.score[frame], np.floor(np.hypot(local[:, 0], local[:, 2]) / settings.line_bin),
                    np.floor(frames.width[frame] / settings.width_bin), tilt]
            if settings.target == "normal":  # the approach along the point's inward normal first, tilt last
                inward = -np.einsum("ij,ij->i", approach, complete.normals[member])
                along = np.floor(np.degrees(np.arccos(np.clip(inward, -1.0, 1.0))) / settings.tilt_bin)
                keys = [keys[0], tilt, keys[1], keys[2], along]
            order = np.lexsort(keys + [member])  # the last key is the first rule: by point, then the target rule
            if k > 1:  # a point's choices turn: of its frames of one rotation (the back-off depths) the first
                turn = np.unique(np.round(frames.rotations[good].reshape(len(good), 9), 6), axis=0,
                                 return_inverse=True)[1].ravel()
                turn_of = np.zeros(len(frames.score), np.int64)
                turn_of[good] = turn
                combined = member[order] * (turn.max() + 1) + turn_of[frame[order]]
                order = order[np.sort(np.unique(combined, return_index=True)[1])]
            point, first, count = np.unique(member[order], return_index=True, return_counts=True)
            for rank in range(k):  # the rank-th frame of each point, or its last where it has fewer
                best[point, rank] = frame[order][first + np.minimum(rank, count - 1)]
        distance, nearest = cKDTree(complete.points).query(view_points, distance_upper_bound=settings.assign_radius)
        hit = np.isfinite(distance)
        chosen[hit] = best[nearest[hit]]
    has = chosen[:, 0] >= 0
    f = chosen[has]
    score = frames.score[f]
    rotations = np.tile(np.eye(3, dtype=np.float32), (n, k, 1, 1))
    offsets = np.zeros((n, k, 3), np.float32)
    rotations[has] = frames.rotations[f]
    offsets[has] = frames.positions[f] - view_points[has][:, None]
    if settings.anchor and len(f):
        offsets[has], score = _anchored(frames, rotations[has], offsets[has], view_points[has], score)
    scores[has] = score[:, 0]
    classes[has] = score_class(score[:, 0])
    if k == 1:
        return ViewLabels(view_points.astype(np.float32), classes, scores, rotations[:, 0], offsets[:, 0])
    return ViewLabels(view_points.astype(np.float32), classes, scores, rotations[:, 0], offsets[:, 0],
                      rotations, offsets)
