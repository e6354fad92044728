"""The grasp our executor performs, modelled on points: where the guarded descent stops, what
each pad meets, whether the two contacts hold against the pads' friction.

`sim.grasp.execute_grasp` starts `approach_distance` back along the approach, moves fast
until the last `guarded_distance`, then slowly with a force guard that stops the gripper where
it touches something (an object or the table), closes each finger until its pad touches,
squeezes, lifts. S4G's released rules test a fixed pose with every solid grown by the
perturbations instead; that grasp is not the one performed (issue 34). Here:

1. the solids (pads, finger plates, palm) are swept forward from the pre-grasp: a point or the
   table met before the guarded zone is a crash (`collision` / `table`); an object met by the
   fingers inside it blocks them on it (measured: 69 % of such grasps failed); the table, or
   an object met by the palm, stops the gripper there, and the grasp is the stopped pose;
2. at the stopped pose, the pads close on the extreme points between them along the closing
   axis; a finger plate that meets a point before its pad, points of two objects, or a span
   at the closed width reject the grasp;
3. the two contact patches must hold by friction: the line joining them within the cone of
   `friction` about the closing axis, and each patch's surface normal within `normal_cone`
   (a flat pad meets a slanted face at its edge, so the face's normal is a weaker test).

Every size comes from `GripperSpec` through `GripperBoxes`; the motion's lengths are the
protocol's, mirrored in `LabelSettings` (a test holds them equal), which holds every constant
the model reads (its `executor` rules' fields).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from selfsup_grasp.core.gripper import GripperSpec
from selfsup_grasp.core.gripper_boxes import GripperBoxes, ScratchBuffers, near_points
from selfsup_grasp.learners.s4g.settings import LabelSettings

FEASIBLE, COLLISION, TABLE, TWO_OBJECTS, TOO_FEW, NOT_HELD, TOO_THIN, FINGER_FIRST, BLOCKED = 0, 2, 3, 4, 5, 6, 7, 8, 9
"""Reject codes, indices into `labels.REJECTS`."""


@dataclass
class ExecutorVerdict:
    """Per frame: the reject code (0: holds), the stopped TCP, the grasp's width and quality."""

    reject: np.ndarray
    positions: np.ndarray
    """The TCP where the guarded descent stops (the commanded one where nothing is met)."""
    advance: np.ndarray
    """How far short of the commanded TCP it stopped (m, >= 0)."""
    width: np.ndarray
    """Span between the two contact patches along the closing axis (m; 0 where none)."""
    quality: np.ndarray
    """cos of the larger angle of the contact line and the patch normals to the closing axis (0: rejected)."""
    closing_points: np.ndarray
    contact_depth: np.ndarray
    """How far the contacts lie from the fingertips along the approach (m; mean of the two patches)."""
    owner: np.ndarray
    """The object held (-1: none)."""


def execute_frames(rotations: np.ndarray, positions: np.ndarray, points: np.ndarray, normals: np.ndarray | None,
                   owners: np.ndarray | None, spec: GripperSpec, settings: LabelSettings, table: bool = True,
                   chunk: int = 64) -> ExecutorVerdict:
    """The executor model on M frames (rotations M x 3 x 3, columns approach, closing, normal;
    TCP positions M x 3) against points (P x 3) with outward normals and owners (P,: the
    object of each point), and the table z = 0 unless `table` is False."""
    m = len(rotations)
    boxes = GripperBoxes.of(spec, settings.approach_distance)
    out = ExecutorVerdict(np.zeros(m, np.int64), np.asarray(positions, float).copy(), np.zeros(m), np.zeros(m),
                          np.zeros(m), np.zeros(m, np.int64), np.zeros(m), np.full(m, -1, np.int64))
    if m == 0:
        return out
    never = (np.full(m, np.inf),) * 3
    left_table, right_table, palm_table = _table_stop(rotations, positions, boxes) if table else never
    # both fingers on the table where the gripper stops: pressed on it, neither can close
    with np.errstate(invalid="ignore"):  # -inf - -inf: those start in the table, rejected below
        both_on_table = (np.maximum(left_table, right_table)
                         - np.minimum.reduce([left_table, right_table, palm_table]) < settings.table_touch)
    finger_table, palm_table = np.minimum(np.minimum(left_table, right_table), 0.0), np.minimum(palm_table, 0.0)
    table_advance = np.minimum(finger_table, palm_table)
    table_reject = table_advance < -settings.guarded_distance
    out.reject[table_reject] = TABLE
    todo = np.flatnonzero(~table_reject)
    pts = np.asarray(points, np.float32)
    owners = np.zeros(len(pts), np.int64) if owners is None else np.asarray(owners, np.int64)
    normals = None if normals is None or not settings.normal_cone else np.asarray(normals, np.float32)
    geometry = _Geometry.of(spec, boxes)
    buffers = ScratchBuffers(min(len(todo), chunk), len(pts)) if len(pts) else None
    for start in range(0, len(todo), chunk):
        idx = todo[start:start + chunk]
        fingers, palm = np.zeros(len(idx)), palm_table[idx].copy()  # the fingers' stop on points; the palm's on either
        if buffers is None:
            frame, point, local = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((3, 0))
        else:
            frame, point, local = near_points(pts, rotations[idx], positions[idx], *geometry.outer, buffers)
        object_stop = np.zeros(len(idx))
        x, y, z = local
        for k, (low, high) in enumerate(geometry.solids):
            hit = (y > low[1]) & (y < high[1]) & (z > low[2]) & (z < high[2]) & (x < high[0])
            hit &= x > low[0] - settings.approach_distance
            stop = np.maximum(x[hit] - high[0], -settings.approach_distance)
            np.minimum.at(palm if k == len(geometry.solids) - 1 else fingers, frame[hit], stop)
            np.minimum.at(object_stop, frame[hit], stop)
        _close(out, idx, fingers, finger_table[idx], palm, both_on_table[idx], frame, point, local, object_stop,
               rotations, owners, normals, geometry, settings, spec)
    return out


@dataclass(frozen=True)
class _Geometry:
    """The boxes the model tests, as (low, high) pairs in the gripper frame."""

    solids: tuple[tuple[np.ndarray, np.ndarray], ...]
    outer: tuple[np.ndarray, np.ndarray]
    """A box around the swept solids and the space between the fingers."""
    pad_x: tuple[float, float]
    finger_x: tuple[float, float]
    half_open: float
    half_width: float

    @classmethod
    def of(cls, spec: GripperSpec, boxes: GripperBoxes) -> "_Geometry":
        solids = tuple((b.low, b.high) for b in boxes.solids)
        back = np.array([boxes.approach_distance, 0.0, 0.0])
        outer = (np.minimum.reduce([low for low, _ in solids]) - back, np.maximum.reduce([high for _, high in solids]))
        # after the stop the points move forward in the gripper's frame by at most the guarded
        # distance, which the outer box already spans behind the pads
        return cls(solids, outer, (-spec.pad_height, spec.pad_height),
                   (spec.pad_height - spec.finger_length, -spec.pad_height), spec.open_width / 2,
                   spec.finger_width / 2)


def _table_stop(rotations: np.ndarray, positions: np.ndarray, boxes: GripperBoxes) -> tuple[np.ndarray, ...]:
    """Per frame: how far before the commanded TCP the left finger, the right finger and the
    palm would meet the table, were the approach to go on (< 0: before it; > 0: past it, inf:
    never; -inf where one would start in it or drag through it)."""
    def stop_of(solids) -> np.ndarray:
        corners = np.array([(x, y, z) for b in solids for x in (b.low[0], b.high[0])
                            for y in (b.low[1], b.high[1]) for z in (b.low[2], b.high[2])])
        lowest = (positions[:, 2:3] + np.einsum("mk,ck->mc", rotations[:, 2, :], corners)).min(axis=1)
        down = -rotations[:, 2, 0]  # how fast the TCP descends per metre advanced
        stop = np.full(len(rotations), np.inf)
        descending = down > 1e-6
        stop[descending] = lowest[descending] / down[descending]
        start_low = lowest + boxes.approach_distance * down < 0  # the pre-grasp in the table
        stop[start_low | (~descending & (lowest < 0))] = -np.inf
        return stop

    left, right = [[b for b in boxes.solids if b.name.startswith(side)] for side in ("left", "right")]
    palm = [b for b in boxes.solids if b.name == "palm"]
    return stop_of(left), stop_of(right), stop_of(palm)


def _close(out: ExecutorVerdict, idx: np.ndarray, fingers: np.ndarray, finger_table: np.ndarray, palm: np.ndarray,
           both_on_table: np.ndarray, frame: np.ndarray, point: np.ndarray, local: np.ndarray,
           object_stop: np.ndarray, rotations: np.ndarray, owners: np.ndarray, normals: np.ndarray | None,
           g: _Geometry, settings: LabelSettings, spec: GripperSpec) -> None:
    """Fill `out` at frames `idx` (where the fingers would stop on points and on the table, and
    the palm on either): the crash and blocking tests, then the closing."""
    n = len(idx)
    reject = np.zeros(n, np.int64)
    stop = np.minimum.reduce([fingers, finger_table, palm])
    crashed = stop < -settings.guarded_distance
    reject[crashed] = np.where(object_stop[crashed] <= stop[crashed], COLLISION, TABLE)
    reject[(reject == 0) & (fingers < 0) & (fingers <= np.minimum(palm, finger_table))] = BLOCKED
    reject[(reject == 0) & (finger_table < 0) & (finger_table <= np.minimum(palm, fingers)) & both_on_table] = BLOCKED
    x = local[0] - stop[frame]  # each point's depth in the stopped gripper's frame
    y, z = local[1], local[2]
    across = (z > -g.half_width) & (z < g.half_width)
    pad = across & (x > g.pad_x[0]) & (x < g.pad_x[1]) & (np.abs(y) < g.half_open)
    finger = across & (x > g.finger_x[0]) & (x <= g.pad_x[0]) & (np.abs(y) < g.half_open + spec.pad_thickness)
    count = np.bincount(frame[pad], minlength=n)
    y_max, y_min = np.full(n, -np.inf), np.full(n, np.inf)
    np.maximum.at(y_max, frame[pad], y[pad])
    np.minimum.at(y_min, frame[pad], y[pad])
    plate_max, plate_min = np.full(n, -np.inf), np.full(n, np.inf)
    np.maximum.at(plate_max, frame[finger], y[finger] - spec.pad_thickness)
    np.minimum.at(plate_min, frame[finger], y[finger] + spec.pad_thickness)
    owner_lo, owner_hi = np.full(n, np.iinfo(np.int64).max), np.full(n, -1)
    np.minimum.at(owner_lo, frame[pad], owners[point[pad]])
    np.maximum.at(owner_hi, frame[pad], owners[point[pad]])
    width = np.where(count > 0, y_max - y_min, 0.0)
    open_ = reject == 0
    reject[open_ & (count < settings.min_closing_points)] = TOO_FEW
    reject[(reject == 0) & (owner_lo != owner_hi)] = TWO_OBJECTS
    reject[(reject == 0) & ((plate_max > y_max) | (plate_min < y_min))] = FINGER_FIRST
    reject[(reject == 0) & (width <= spec.closed_width + settings.thin_margin)] = TOO_THIN
    # the contact patches: points near each extreme, their centroids and mean normals
    f = frame[pad]
    left = y[pad] >= (y_max - settings.contact_patch)[f]
    right = y[pad] <= (y_min + settings.contact_patch)[f]
    coords = np.stack([x[pad], y[pad], z[pad]], axis=1)
    centre_l, centre_r = _mean_by(f[left], coords[left], n), _mean_by(f[right], coords[right], n)
    depth = g.pad_x[1] - (centre_l[:, 0] + centre_r[:, 0]) / 2  # contacts at the fingertips slip
    reject[(reject == 0) & (depth < settings.min_contact_depth)] = TOO_FEW
    line = centre_l - centre_r
    cos_line = line[:, 1] / np.maximum(np.linalg.norm(line, axis=1), 1e-12)
    cos_normals = np.ones(n)
    if normals is not None:
        local_normals = np.einsum("pj,pjk->pk", normals[point[pad]], rotations[idx][f])
        normal_l, normal_r = _mean_by(f[left], local_normals[left], n), _mean_by(f[right], local_normals[right], n)
        cos_l = normal_l[:, 1] / np.maximum(np.linalg.norm(normal_l, axis=1), 1e-12)
        cos_r = -normal_r[:, 1] / np.maximum(np.linalg.norm(normal_r, axis=1), 1e-12)
        cos_normals = np.minimum(cos_l, cos_r)
    held = (cos_line >= math.cos(math.atan(settings.friction))) & (cos_normals >= math.cos(math.radians(
        settings.normal_cone)))
    reject[(reject == 0) & ~held] = NOT_HELD
    held = reject == 0
    out.reject[idx] = reject
    out.advance[idx] = np.where(np.isfinite(stop), -stop, np.inf)
    moved = ~crashed & (reject != BLOCKED)
    out.positions[idx[moved]] += rotations[idx[moved], :, 0] * stop[moved, None]
    out.width[idx] = width
    out.quality[idx] = np.where(held, np.minimum(cos_line, cos_normals), 0.0)
    out.closing_points[idx] = count
    out.contact_depth[idx] = depth
    out.owner[idx] = np.where(held, owner_lo, -1)


def _mean_by(groups: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Mean of `values` (K x 3) per group index in [0, n) (zeros for an empty group)."""
    sums = np.zeros((n, values.shape[1]))
    np.add.at(sums, groups, values)
    counts = np.bincount(groups, minlength=n)
    return sums / np.maximum(counts, 1)[:, None]
