"""One candidate sampler for the GPD- and PointNetGPD-style baselines, and what they see of a
candidate.

GPD's recipe on the observed cloud: sample points, a local frame from the ~1 cm neighbourhood
(normal = least principal axis, turned towards the camera), orientations about the normal x
finger placements along the closing axis, and keep the candidates whose swept gripper is
collision-free against the cloud (and above the table) with enough points between the pads
(`core.gripper_boxes`, the same test as the S4G labeller and policy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from selfsup_grasp.core.gripper import BAXTER, GripperSpec
from selfsup_grasp.core.gripper_boxes import GripperBoxes, below_table, check_frames


@dataclass(frozen=True)
class SamplerSettings:
    points: int = 30
    """Cloud points sampled per decision (GPD: ~30)."""
    radius: float = 0.01
    """Neighbourhood of the local frame (GPD: 1 cm)."""
    orientations: int = 8
    """Turns of the closing axis about the normal, over 180 degrees (GPD: 8)."""
    placements: int = 5
    """Finger placements along the closing axis (GPD: 10)."""
    placement_step: float = 0.006
    depth: float = 0.005
    """TCP this far past the sampled surface point along the approach."""
    min_points: int = 10
    """Fewer observed points between the pads: not a candidate."""
    approach_distance: float = 0.25
    table_clearance: float = 0.005


def cloud_normals(cloud: np.ndarray, radius: float, camera: np.ndarray) -> np.ndarray:
    """Unit normals (least principal axis of each point's neighbourhood), turned towards the camera."""
    tree = cKDTree(cloud)
    k = min(16, len(cloud))
    _, index = tree.query(cloud, k=k, distance_upper_bound=radius)
    index = np.where(index >= len(cloud), np.arange(len(cloud))[:, None], index)
    neighbours = cloud[index] - cloud[index].mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", neighbours, neighbours))
    normals = vectors[:, :, 0]
    flip = np.einsum("ni,ni->n", normals, camera - cloud) < 0
    normals[flip] *= -1
    return normals


def sample_candidates(cloud: np.ndarray, normals: np.ndarray, rng: np.random.Generator,
                      settings: SamplerSettings = SamplerSettings(),
                      spec: GripperSpec = BAXTER) -> tuple[np.ndarray, np.ndarray]:
    """Candidate grasps (rotations M x 3 x 3, columns approach, closing, normal; TCP positions
    M x 3) that pass the collision and occupancy checks against the observed cloud."""
    if len(cloud) == 0:
        return np.zeros((0, 3, 3)), np.zeros((0, 3))
    rotations, positions, picks = candidate_frames(cloud, normals, rng, settings)
    keep = feasible(cloud, rotations, positions, picks, settings, spec)
    return rotations[keep], positions[keep]


def candidate_frames(cloud: np.ndarray, normals: np.ndarray, rng: np.random.Generator,
                     settings: SamplerSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every candidate before the checks: GPD's local frame at each sampled point, turned about
    the normal and shifted along the closing axis; (rotations, positions, sampled points), the
    candidates of a point consecutive."""
    picks = rng.choice(len(cloud), min(settings.points, len(cloud)), replace=False)
    tree = cKDTree(cloud)
    phi = math.pi * np.arange(settings.orientations) / settings.orientations
    turn = np.c_[[math.cos(a) for a in phi], [math.sin(a) for a in phi]]  # math's, as a loop over them had
    shifts = (np.arange(settings.placements) - (settings.placements - 1) / 2) * settings.placement_step
    rotations, positions = [], []
    for i in picks:
        near = cloud[tree.query_ball_point(cloud[i], settings.radius)]
        approach = -normals[i]
        centred = near - near.mean(axis=0)
        _, vectors = np.linalg.eigh(centred.T @ centred)
        major = vectors[:, 2] - (vectors[:, 2] @ approach) * approach
        if np.linalg.norm(major) < 1e-6:
            major = np.cross(approach, [1.0, 0.0, 0.0])
        major /= np.linalg.norm(major)
        minor = np.cross(approach, major)
        # one row per orientation; the turn and shifts in the cloud's precision, as Python floats would be
        t = turn.astype(major.dtype)
        closing = t[:, :1] * major + t[:, 1:] * minor
        rotation = np.stack([np.broadcast_to(approach, closing.shape), closing, np.cross(approach, closing)], axis=2)
        rotations.append(np.repeat(rotation, settings.placements, axis=0))
        shift = shifts.astype(closing.dtype)[None, :, None]
        positions.append((cloud[i] + approach * settings.depth + closing[:, None, :] * shift).reshape(-1, 3))
    if not rotations:
        return np.zeros((0, 3, 3)), np.zeros((0, 3)), picks
    return np.concatenate(rotations), np.concatenate(positions), picks


def feasible(cloud: np.ndarray, rotations: np.ndarray, positions: np.ndarray, picks: np.ndarray,
             settings: SamplerSettings, spec: GripperSpec = BAXTER) -> np.ndarray:
    """Which candidates pass `check_frames` against the cloud. Most of them (~84 % in a clutter
    of five) reach below the table, which needs no point to tell; the others are tested, a
    sampled point's against the points near its approach axis only (the same verdicts as
    against the whole cloud, tested)."""
    boxes, no_offset = GripperBoxes.of(spec, settings.approach_distance), np.zeros((1, 3))
    live = np.flatnonzero(~below_table(rotations, positions, boxes, no_offset, settings.table_clearance))
    bounds = np.searchsorted(live // (settings.orientations * settings.placements), np.arange(len(picks) + 1))
    keep = np.zeros(len(rotations), bool)
    for g in np.flatnonzero(np.diff(bounds)):  # each sampled point with a candidate above the table
        frames = live[bounds[g]:bounds[g + 1]]
        approach = rotations[frames[0]][:, 0]
        near = points_near_axis(cloud, cloud[picks[g]] + approach * settings.depth, approach, boxes,
                                settings.placement_step * (settings.placements - 1) / 2)
        check = check_frames(rotations[frames], positions[frames], cloud[near], None, boxes, no_offset, None)
        keep[frames] = ~check.collides & (check.closing_points >= settings.min_points)
    return keep


def points_near_axis(cloud: np.ndarray, centre: np.ndarray, approach: np.ndarray, boxes: GripperBoxes,
                     shift: float, margin: float = 0.002) -> np.ndarray:
    """Indices of the points that may lie in a box (solids swept back along the approach, or the
    closing region) of any frame with this approach axis whose TCP is within `shift` of `centre`
    across it: the rest lie `margin` or more outside all of them, so leaving them out of
    `check_frames` changes no verdict and saves testing most of the cloud against every frame."""
    corners = np.array([(x, y, z) for b in (*boxes.solids, boxes.closing)
                        for x in (b.low[0], b.high[0]) for y in (b.low[1], b.high[1]) for z in (b.low[2], b.high[2])])
    along_low = corners[:, 0].min() - boxes.approach_distance - margin
    along_high = corners[:, 0].max() + margin
    across = float(np.hypot(corners[:, 1], corners[:, 2]).max()) + shift + margin
    offset = cloud - centre
    along = offset @ approach
    lateral = np.linalg.norm(offset - along[:, None] * approach, axis=1)
    return np.flatnonzero((along >= along_low) & (along <= along_high) & (lateral <= across))


REGION_LOW = np.array([-0.03, -BAXTER.open_width / 2, -0.01])
REGION_HIGH = np.array([BAXTER.pad_height, BAXTER.open_width / 2, 0.01])
"""The volume a candidate's classifier sees (gripper frame, m): between the fingers, from a
little behind the pads to the fingertips (GPD: 0.10 x 0.06 x 0.02 m)."""
IMAGE_PX = 20
POINTS = 256


def local_points(rotation: np.ndarray, position: np.ndarray, cloud: np.ndarray,
                 normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cloud points (and normals) inside a candidate's region, in its frame."""
    local = (cloud - position) @ rotation
    inside = np.all((local > REGION_LOW) & (local < REGION_HIGH), axis=1)
    return local[inside], normals[inside] @ rotation


def candidate_images(points: np.ndarray, normals: np.ndarray, channels: int) -> np.ndarray:
    """GPD's projections of the region onto its three planes: occupancy (3 channels), or per
    plane occupancy and the mean |normal| components (12 channels). channels x 20 x 20."""
    return region_images([(points, normals)], channels)[0]


def region_images(regions: list[tuple[np.ndarray, np.ndarray]], channels: int) -> np.ndarray:
    """`candidate_images` of each (points, normals) region, N x channels x 20 x 20: one count over
    all regions' points per plane instead of a loop of small ones (each cell's sums in the same
    order, so the same bits)."""
    cells_per_plane = IMAGE_PX * IMAGE_PX
    out = np.zeros((len(regions), channels, cells_per_plane), np.float32)
    sizes = [len(points) for points, _ in regions]
    if not sum(sizes):
        return out.reshape(len(regions), channels, IMAGE_PX, IMAGE_PX)
    points = np.concatenate([points for points, _ in regions])
    normals = np.concatenate([normals for _, normals in regions])
    owner = np.repeat(np.arange(len(regions)), sizes)
    cells = np.clip(((points - REGION_LOW) / (REGION_HIGH - REGION_LOW) * IMAGE_PX).astype(int), 0, IMAGE_PX - 1)
    per_plane = 1 if channels == 3 else 4
    seen = np.asarray(sizes) > 0
    for p, (a, b) in enumerate(((1, 0), (1, 2), (0, 2))):
        base, cell = p * per_plane, cells[:, a] * IMAGE_PX + cells[:, b]
        out[:, base] = np.bincount(owner * cells_per_plane + cell, minlength=len(regions) * cells_per_plane
                                   ).reshape(len(regions), -1)
        count = np.maximum(out[:, base], 1.0)
        if per_plane == 4:
            for c in range(3):
                np.add.at(out[:, base + 1 + c], (owner, cell), np.abs(normals[:, c]))
                out[:, base + 1 + c] /= count
        out[seen, base] /= out[seen, base].max(axis=1, keepdims=True)
    return out.reshape(len(regions), channels, IMAGE_PX, IMAGE_PX)


def candidate_points(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """PointNetGPD's input: 256 region points (drawn with replacement where fewer), in units of
    the region's half extents. 256 x 3."""
    if len(points) == 0:
        return np.zeros((POINTS, 3), np.float32)
    pick = rng.choice(len(points), POINTS, replace=len(points) < POINTS)
    return ((points[pick] - (REGION_LOW + REGION_HIGH) / 2) / ((REGION_HIGH - REGION_LOW) / 2)).astype(np.float32)
