"""The gripper as boxes in its own frame, and the one test of a grasp frame against points.

Frame (as `core.grasps`): x = approach, y = closing, z = x cross y, origin at the TCP (midway
between the pad faces). Every size comes from `GripperSpec`; nothing is retyped here. The
labeller checks frames against the complete scene, the policy against the observed cloud:
both call `check_frames`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from selfsup_grasp.core.gripper import GripperSpec


@dataclass(frozen=True)
class Box:
    name: str
    low: np.ndarray
    high: np.ndarray


@dataclass(frozen=True)
class GripperBoxes:
    """The open gripper: pads, finger plates and palm (solid), and the closing region between
    the pads. `approach_distance` extends every solid box back along -x: the approach sweep
    from the pre-grasp pose."""

    solids: tuple[Box, ...]
    closing: Box
    approach_distance: float
    _corners: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        corners = []
        for box in self.solids:
            for back in (0.0, self.approach_distance):
                for x in (box.low[0], box.high[0]):
                    for y in (box.low[1], box.high[1]):
                        for z in (box.low[2], box.high[2]):
                            corners.append((x - back, y, z))
        corners = np.array(corners)
        corners.flags.writeable = False
        object.__setattr__(self, "_corners", corners)  # made once: a check may run 30 times a decision

    @classmethod
    def of(cls, spec: GripperSpec, approach_distance: float) -> "GripperBoxes":
        half_open = spec.open_width / 2
        tip = spec.pad_height  # fingertips, along +x from the TCP
        palm_face = tip - spec.finger_length
        zf = spec.finger_width / 2
        solids = []
        for side, sign in (("left", 1.0), ("right", -1.0)):
            pad_y = sorted((sign * half_open, sign * (half_open + spec.pad_thickness)))
            finger_y = sorted((sign * (half_open + spec.pad_thickness),
                               sign * (half_open + spec.pad_thickness + spec.finger_thickness)))
            solids.append(Box(f"{side} pad", np.array([-spec.pad_height, pad_y[0], -zf]),
                              np.array([tip, pad_y[1], zf])))
            solids.append(Box(f"{side} finger", np.array([palm_face, finger_y[0], -zf]),
                              np.array([tip, finger_y[1], zf])))
        px, py, pz = spec.palm_size
        solids.append(Box("palm", np.array([palm_face - px, -py / 2, -pz / 2]), np.array([palm_face, py / 2, pz / 2])))
        closing = Box("closing region", np.array([-spec.pad_height, -half_open, -zf]), np.array([tip, half_open, zf]))
        return cls(tuple(solids), closing, approach_distance)

    def corners(self, swept: bool = True) -> np.ndarray:
        """Corners of every solid box, at the grasp pose and at the pre-grasp pose (K x 3, read
        only): all above a plane means the whole swept gripper is above it (the boxes are convex).
        Not `swept`: at the grasp pose only."""
        return self._corners if swept else self._corners.reshape(len(self.solids), 2, 8, 3)[:, 0].reshape(-1, 3)


@dataclass
class FrameCheck:
    """Per frame: does the swept gripper hit a point, how many points lie in the closing
    region (the minimum over perturbations), and how many distinct owners they have (max)."""

    collides: np.ndarray
    closing_points: np.ndarray
    closing_owners: np.ndarray
    below_table: np.ndarray
    closing_span: np.ndarray | None = None
    """Where asked (`span`): the extent along the closing axis of the points between the pads (0: none)."""


def perturbations(step: float, count: int = 3) -> np.ndarray:
    """Offsets (K x 3, gripper frame) of the TCP along y and z: S4G's 3 x 3 grid of +-step."""
    values = np.linspace(-step, step, count) if count > 1 else np.zeros(1)
    return np.array([(0.0, dy, dz) for dy in values for dz in values])


def check_frames(rotations: np.ndarray, positions: np.ndarray, points: np.ndarray, owners: np.ndarray | None,
                 boxes: GripperBoxes, offsets: np.ndarray, table_clearance: float | None,
                 chunk: int = 64, span: bool = False) -> FrameCheck:
    """Test M frames (rotations M x 3 x 3 with columns approach, closing, normal; TCP positions
    M x 3) against points (P x 3, same frame) under every TCP offset (K x 3, gripper frame).

    A frame collides if a point lies in a solid box swept back along the approach and grown by
    the offsets' extent (the union of the offset boxes, so: under any offset); its closing
    count is the fewest points between the pads under any offset; its owners are the distinct
    `owners` (P,: object of each point, -1 none) between the pads under any offset.
    `table_clearance` (m) checks the swept gripper's corners stay above z = 0 (None: no table);
    `span` also measures how wide what lies between the pads is (under any offset)."""
    m = len(rotations)
    collides = np.zeros(m, bool)
    closing_points = np.zeros(m, np.int64)
    closing_owners = np.zeros(m, np.int64)
    below = below_table(rotations, positions, boxes, offsets, table_clearance)
    span_high, span_low = (np.full(m, -np.inf), np.full(m, np.inf)) if span else (None, None)
    if m == 0 or len(points) == 0:
        return FrameCheck(collides, closing_points, closing_owners, below, _span(span_high, span_low))
    grow = np.abs(offsets).max(axis=0)
    back = np.array([boxes.approach_distance, 0.0, 0.0])  # the solids swept back along the approach
    solids = [(b.low - back - grow, b.high + grow) for b in boxes.solids]
    closing_any = (boxes.closing.low - grow, boxes.closing.high + grow)
    # every box lies in their union's bounding box: only the points inside it are tested box by box
    outer = (np.minimum.reduce([low for low, _ in [*solids, closing_any]]),
             np.maximum.reduce([high for _, high in [*solids, closing_any]]))
    pts = points.astype(np.float32)
    owners = np.full(len(points), -1) if owners is None else np.asarray(owners)
    owner_count = int(owners.max()) + 1 if len(owners) else 0
    closing_boxes = [(boxes.closing.low + off, boxes.closing.high + off) for off in offsets]
    buffers = ScratchBuffers(min(m, chunk), len(pts))
    for start in range(0, m, chunk):
        sl = slice(start, min(m, start + chunk))
        n = sl.stop - sl.start
        frame, point, near = near_points(pts, rotations[sl], positions[sl], *outer, buffers)
        hit = np.zeros(len(frame), bool)
        for low, high in solids:
            hit |= _inside(near, low, high)
        collides[sl] = np.bincount(frame[hit], minlength=n) > 0
        between = _inside(near, *closing_any)
        frame, point, near = frame[between], point[between], near[:, between]
        if span:
            per_frame(np.maximum, frame, near[1], span_high[sl])
            per_frame(np.minimum, frame, near[1], span_low[sl])
        # points in each offset box, per frame: `frame` is sorted, so counts are differences of
        # running totals at the frames' first points (each offset box lies inside `between`)
        starts = np.searchsorted(frame, np.arange(n + 1))
        counts = np.full(n, np.iinfo(np.int64).max)
        for low, high in closing_boxes:
            total = np.r_[0, np.cumsum(_inside(near, low, high))]
            counts = np.minimum(counts, np.diff(total[starts]))
        closing_points[sl] = counts
        owned = owners[point] >= 0
        present = np.zeros((n, owner_count), bool)  # frame x owner: some point of it between the pads
        present[frame[owned], owners[point][owned]] = True
        closing_owners[sl] = present.sum(axis=1)
    return FrameCheck(collides, closing_points, closing_owners, below, _span(span_high, span_low))


def _span(high: np.ndarray | None, low: np.ndarray | None) -> np.ndarray | None:
    return None if high is None else np.where(np.isfinite(high), high - low, 0.0)


def below_table(rotations: np.ndarray, positions: np.ndarray, boxes: GripperBoxes, offsets: np.ndarray,
                table_clearance: float | None) -> np.ndarray:
    """Per frame: does a corner of the swept gripper, under some TCP offset, come within
    `table_clearance` of z = 0 (never, where it is None)."""
    below = np.zeros(len(rotations), bool)
    if table_clearance is not None and len(rotations):
        corners = boxes.corners()
        for off in offsets:
            z = positions[:, 2:3] + np.einsum("mk,ck->mc", rotations[:, 2, :], corners + off)
            below |= (z < table_clearance).any(axis=1)
    return below


class ScratchBuffers:
    """Scratch arrays for `near_points`, made once per check and reused chunk by chunk: a worker that
    forks for every scene would otherwise fault fresh pages in for every temporary."""

    def __init__(self, frames: int, points: int):
        self.coords = np.empty((3, frames, points), np.float32)
        self.product = np.empty((frames, points), np.float32)
        self.inside = np.empty((frames, points), bool)
        self.test = np.empty((frames, points), bool)


def near_points(points: np.ndarray, rotations: np.ndarray, positions: np.ndarray, low: np.ndarray,
                high: np.ndarray, buffers: ScratchBuffers) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frame, point, the point in the frame's coordinates: 3 x pairs, a row per axis) wherever one
    of the points (P x 3, float32) lies inside box (low, high) of one of the M frames. A coordinate
    at a time over all pairs, each summed over the rotation's rows in order as
    `np.einsum("pj,mjk->mpk")` sums: the same bits as that product, at half its time (a matrix
    product is faster still, but rounds differently, and a grasp on a box's edge would change its
    label)."""
    m = len(rotations)
    rot = rotations.astype(np.float32)
    origin = np.einsum("mj,mjk->mk", positions.astype(np.float32), rot)
    product, inside, test = buffers.product[:m], buffers.inside[:m], buffers.test[:m]
    inside[:] = True
    for k in range(3):
        c = buffers.coords[k, :m]
        np.multiply(points[None, :, 0], rot[:, 0, k, None], out=c)
        c += np.multiply(points[None, :, 1], rot[:, 1, k, None], out=product)
        c += np.multiply(points[None, :, 2], rot[:, 2, k, None], out=product)
        c -= origin[:, k, None]
        inside &= np.greater(c, low[k], out=test)
        inside &= np.less(c, high[k], out=test)
    pairs = np.flatnonzero(inside)
    frame, point = np.divmod(pairs, len(points))
    return frame, point, buffers.coords[:, :m].reshape(3, -1)[:, pairs]


def closing_members(rotations: np.ndarray, positions: np.ndarray, points: np.ndarray, boxes: GripperBoxes,
                    chunk: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frame index, point index, the point in the frame's coordinates) of every point inside
    each frame's closing region."""
    frames, members, where = [], [], []
    pts = points.astype(np.float32)
    buffers = ScratchBuffers(min(len(rotations), chunk), len(pts))
    for start in range(0, len(rotations), chunk):
        sl = slice(start, start + chunk)
        f, p, local = near_points(pts, rotations[sl], positions[sl], boxes.closing.low, boxes.closing.high, buffers)
        frames.append(f + start)
        members.append(p)
        where.append(local.T)
    if not frames:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.float32)
    return np.concatenate(frames), np.concatenate(members), np.concatenate(where)


def per_frame(reduce: np.ufunc, frame: np.ndarray, values: np.ndarray, out: np.ndarray) -> np.ndarray:
    """`out` with each frame's row reduced (`np.minimum`, `np.maximum`) with the values of its
    points; `frame` sorted, as `near_points` and `closing_members` give it: `reduce.at`'s result
    (a minimum or maximum is exact in any order) at a tenth of its time."""
    if len(frame):
        starts = np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])
        rows = frame[starts]
        out[rows] = reduce(out[rows], reduce.reduceat(values, starts, axis=0))
    return out


def _inside(local: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Which of the points (3 x N, a row per axis) lie strictly inside box (low, high)."""
    x, y, z = local
    return (x > low[0]) & (x < high[0]) & (y > low[1]) & (y < high[1]) & (z > low[2]) & (z < high[2])


def flip(rotations: np.ndarray) -> np.ndarray:
    """The same grasp with the fingers swapped: 180 degrees about the approach axis."""
    return rotations * np.array([1.0, -1.0, -1.0])


def rotation_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between rotations a and b (... x 3 x 3), the smaller over b's flip."""
    def angle(r: np.ndarray) -> np.ndarray:
        trace = np.einsum("...ji,...ji->...", a, r)
        return np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0))
    return np.minimum(angle(b), angle(flip(b)))
