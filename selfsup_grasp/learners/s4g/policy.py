"""S4G as a Policy: the view cloud in, one SE(3) grasp out, by the paper's Algorithm 1.

The view cloud is averaged on the net's voxel grid (as in training); per voxel point the net
predicts a grasp and a score class; the best `max_candidates` grasps by expected score are
taken in order, and one is kept only if the swept gripper is collision-free against the
observed cloud (and above the table), holds observed points between its pads, and is farther
than epsilon in translation or rotation (the smaller over the gripper's flip) from every grasp
kept before, until `top` are kept; one of them is drawn with probability proportional to
exp(beta * score) (S4G's code: beta = 5). The cap bounds the decision's time by design, however
unsure the net is.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from selfsup_grasp.core.grasps import PoseGrasp
from selfsup_grasp.core.gripper import BAXTER, GripperSpec
from selfsup_grasp.core.gripper_boxes import (
    Box,
    GripperBoxes,
    check_frames,
    closing_members,
    per_frame,
    rotation_distance,
)
from selfsup_grasp.learners.s4g.executor_model import execute_frames
from selfsup_grasp.learners.s4g.labels import LabelSettings, judge_frames, object_grasps
from selfsup_grasp.learners.s4g.net import (
    S4GNet,
    batch_indices,
    cloud_indices,
    expected_score,
    input_rows,
    view_normals,
    voxel_cloud,
)
from selfsup_grasp.learners.s4g.surface import Surface
from selfsup_grasp.learning import devices
from selfsup_grasp.perception.depth import view_cloud
from selfsup_grasp.policies.base import Decision, Laps, Observation, Policy

EXECUTOR_RULES = LabelSettings()
"""The labeller's executor model, as `check` applies it to the view."""

MIN_POINTS = 32
"""Fewer viewed points above the table than this: nothing to grasp."""


class S4GPolicy(Policy):
    """Options: `top` (N kept), `min_score` (expected score to consider), `epsilon_mm` and
    `epsilon_deg` (the NMS distance), `beta` (sampling sharpness; 0: uniform over the kept),
    `nms` (0: keep the top collision-free grasps, however close), `max_tilt` (degrees from
    straight down an approach may be; 180: full SE(3)), `collision` (0: skip the check),
    `min_closing` (observed points the pads must hold; 0, as S4G: none, which passes grasps
    that close on air beside or above an object), `max_candidates` (grasps considered at most),
    `min_width_mm` (the observed points between the pads must span more than this along the
    closing axis, else it closes on nothing; default the closed gripper's width + 1 mm, 0: no
    test; it lifted 9.0 / 4.5 points more of one / five novel objects, paired),
    `surface_mm` (the TCP moved along its approach to this far past the first observed surface
    the fingertips meet, as a planar grasp's height comes from the depth image; 0: as predicted),
    `centre` (1, the default: each grasp considered moved along its closing line and across its
    pads to the middle of the observed points between them, so the pads meet the object as the
    view shows it; 0: as predicted), `table_mm` (the clearance the table check asks of the
    gripper, default 1; S4G's 5 mm rejects every executor label that stops on the table) and
    `rest` (1, the default: each grasp considered whose fingers would reach below that
    clearance backed off along its approach until they rest at it, as the guarded descent
    stops them on the table). Met on the view so (issue 47), S4G lifted 71.5 % of 200 single
    novel objects against 58.5 % as S4G decides (`centre=0&table_mm=5&rest=0`, the policy before
    it), paired; `check` (1: the grasps considered judged by the executor model - the labeller's
    model of the guarded descent, the pads' closing and the contacts' friction - against the
    observed cloud with the view's normals, and those it rejects dropped while any it accepts
    remain; no gain measured, off by default)."""

    kind = "pose"
    name = "s4g"

    def __init__(self, net: S4GNet, top: int = 10, min_score: float = 0.2, epsilon_mm: float = 20.0,
                 epsilon_deg: float = 30.0, beta: float = 5.0, nms: bool = True, max_tilt: float = 180.0,
                 collision: bool = True, min_closing: int = 10, max_candidates: int = 64,
                 min_width_mm: float | None = None, surface_mm: float = 0.0,
                 centre: bool = True, table_mm: float = 1.0, rest: bool = True, check: bool = False,
                 spec: GripperSpec = BAXTER):
        super().__init__()
        if top < 1 or epsilon_mm < 0 or epsilon_deg < 0 or not 0 <= max_tilt <= 180:
            raise ValueError(f"need top >= 1, epsilons >= 0 and 0 <= max_tilt <= 180, got top={top} "
                             f"epsilon_mm={epsilon_mm} epsilon_deg={epsilon_deg} max_tilt={max_tilt}")
        if min_width_mm is None:
            min_width_mm = 1000 * spec.closed_width + 1.0
        if min_closing < 0 or max_candidates < top or min_width_mm < 0 or surface_mm < 0 or table_mm < 0:
            raise ValueError(f"need min_closing >= 0, max_candidates >= top, min_width_mm >= 0 and surface_mm >= 0, "
                             f"got min_closing={min_closing} max_candidates={max_candidates} top={top} "
                             f"min_width_mm={min_width_mm} surface_mm={surface_mm} table_mm={table_mm}")
        self.max_candidates = int(max_candidates)
        self.net, self.top, self.min_score, self.beta = net, int(top), float(min_score), float(beta)
        self.epsilon_t, self.epsilon_r = epsilon_mm / 1000, math.radians(epsilon_deg)
        self.nms, self.collision, self.max_tilt = bool(nms), bool(collision), math.radians(max_tilt)
        self.min_closing = int(min_closing)
        self.min_width, self.surface_depth = min_width_mm / 1000, surface_mm / 1000
        self.centre, self.check, self.spec = bool(centre), bool(check), spec
        self.boxes = GripperBoxes.of(spec, LabelSettings().approach_distance)
        self.table_clearance, self.rest_on_table = table_mm / 1000, bool(rest)

    @classmethod
    def from_model(cls, path: str | Path, preset: str | None = None, **options) -> "S4GPolicy":
        from selfsup_grasp.learners.s4g.train import load_model

        net, _ = load_model(path, preset)
        return cls(net.to(devices.current()), **options)

    def act(self, observation: Observation) -> Decision:
        lap = Laps()
        stages = lap.ms
        cloud, _ = view_cloud(observation.depth, observation.intrinsics, observation.extrinsics, observation.reach)
        if len(cloud) < MIN_POINTS:
            return Decision(None, reason=f"{len(cloud)} points above the table in reach")
        lap("view cloud")
        scores, rotations, positions, kept = self.grasps(cloud, lap, observation.extrinsics[:3, 3])
        if not kept:
            return Decision(None, reason="no collision-free grasp predicted", inference_ms=stages["inference"],
                            candidates=positions, candidate_scores=scores, stages_ms=stages)
        weights = np.exp(self.beta * (scores[kept] - scores[kept].max()))
        k = kept[int(self.rng.choice(len(kept), p=weights / weights.sum()))]
        return Decision(PoseGrasp(positions[k], rotations[k]), score=float(scores[k]), inference_ms=stages["inference"],
                        candidates=positions[kept], candidate_scores=scores[kept], stages_ms=stages)

    def grasps(self, cloud: np.ndarray, lap=lambda name: None,
               viewpoint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
        """The net's grasp at every voxel point of the view cloud (expected scores, rotations,
        TCP positions) and the indices Algorithm 1 keeps, best first; `viewpoint` (the camera's
        position) turns the view's normals for `check`."""
        preset = self.net.preset
        points = voxel_cloud(cloud, preset.voxel).points
        normals = torch.from_numpy(view_normals(points)[None]) if preset.normals else None
        # A view with fewer voxels than the net's rows goes in as it is: the repeats that fill a
        # training batch change no feature (`cloud_indices`), so leaving them out changes no
        # output and halves the inference on a five-object view.
        rows, distinct = input_rows(len(points), preset, self.rng)
        rows = rows[:distinct]
        points = points[rows]
        normals = None if normals is None else normals[:, rows]
        idx = batch_indices([cloud_indices(points, preset, distinct)])
        lap("voxels, sampling and grouping")
        device = next(self.net.parameters()).device
        with torch.no_grad():
            out = devices.to(self.net(*devices.to((torch.from_numpy(points[None]), idx, normals), device)), "cpu")
        lap("inference")
        scores = expected_score(out["logits"])[0, :distinct].numpy()
        rotations = out["rotations"][0, :distinct].numpy().astype(np.float64)
        positions = points[:distinct] + out["offsets"][0, :distinct].numpy()
        if self.surface_depth:
            positions = self.to_surface(rotations, positions, cloud)
        considered = np.argsort(-scores, kind="stable")[:self.max_candidates]  # what Algorithm 1 may look at
        if self.rest_on_table:
            positions[considered] = self.to_table(rotations[considered], positions[considered])
        if self.centre:
            positions[considered] = self.to_centre(rotations[considered], positions[considered], cloud)
        if self.check:
            scores = scores.copy()
            held = self.holds(rotations[considered], positions[considered], points, viewpoint)
            if held.any():
                scores[considered[~held]] = -1.0
        kept = self.choose(scores, rotations, positions, cloud)
        lap("choice (collision, NMS, sampling)")
        return scores, rotations, positions, kept

    def choose(self, scores: np.ndarray, rotations: np.ndarray, positions: np.ndarray, cloud: np.ndarray,
               chunk: int = 8) -> list[int]:
        """Algorithm 1: indices of up to `top` grasps, best first, collision-free and apart. The
        cheap distance test runs first, so only grasps NMS would keep pay for a collision check."""
        down = -rotations[:, 2, 0]  # approach . (-z)
        order = np.flatnonzero((scores >= self.min_score) & (down >= math.cos(self.max_tilt)))
        order = order[np.argsort(-scores[order], kind="stable")][:self.max_candidates]
        near = self._near(rotations[order], positions[order]) if self.nms else None
        rank = {int(k): r for r, k in enumerate(order)}  # a candidate's row of `near`
        order = list(order)
        kept: list[int] = []

        def near_kept(k: int) -> bool:
            return near is not None and bool(kept) and bool(near[[rank[j] for j in kept], rank[k]].any())

        while order and len(kept) < self.top:
            batch = []
            while order and len(batch) < chunk:  # the next few that no kept grasp is near
                k = int(order.pop(0))
                if not near_kept(k):
                    batch.append(k)
            batch = np.array(batch, int)
            if self.collision and len(batch):
                check = check_frames(rotations[batch], positions[batch], cloud, None, self.boxes, np.zeros((1, 3)),
                                     self.table_clearance, span=bool(self.min_width))
                ok = ~check.collides & ~check.below_table & (check.closing_points >= self.min_closing)
                batch = batch[ok & (check.closing_span > self.min_width) if self.min_width else ok]
            for k in batch:
                if near_kept(int(k)):
                    continue  # near one kept from the same batch
                kept.append(int(k))
                if len(kept) == self.top:
                    break
        return kept

    def to_surface(self, rotations: np.ndarray, positions: np.ndarray, cloud: np.ndarray) -> np.ndarray:
        """Each TCP moved along its approach so that the fingertips reach `surface_depth` past the
        first observed point in front of the pads' footprint (unchanged where none is)."""
        far = np.array([0.3, 0.0, 0.0])
        closing = self.boxes.closing
        reach = GripperBoxes(self.boxes.solids, Box("footprint", closing.low - far, closing.high + far), 0.0)
        frame, _, local = closing_members(rotations, positions, cloud, reach)
        first = per_frame(np.minimum, frame, local[:, 0], np.full(len(rotations), np.inf))
        shift = np.where(np.isfinite(first), first + self.surface_depth - self.boxes.closing.high[0], 0.0)
        return positions + rotations[:, :, 0] * shift[:, None]

    def to_centre(self, rotations: np.ndarray, positions: np.ndarray, cloud: np.ndarray,
                  passes: int = 2) -> np.ndarray:
        """Each TCP moved to the middle of the observed points between its pads, along its
        closing axis and across the pads (unchanged where none is): the pads meet the object
        evenly and as much of it as they can. A second pass takes in the points the first move
        brought between them."""
        positions = positions.copy()
        for _ in range(passes):
            frame, _, local = closing_members(rotations, positions, cloud, self.boxes)
            low = per_frame(np.minimum, frame, local[:, 1:], np.full((len(rotations), 2), np.inf))
            high = per_frame(np.maximum, frame, local[:, 1:], np.full((len(rotations), 2), -np.inf))
            seen = np.isfinite(low)
            shift = np.zeros_like(low)
            shift[seen] = (low[seen] + high[seen]) / 2
            positions += np.einsum("fij,fj->fi", rotations[:, :, 1:], shift)
        return positions

    def to_table(self, rotations: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Each TCP whose gripper would reach below the table clearance backed off along its
        approach until its lowest corner is at it (where the approach points down at all)."""
        corners = self.boxes.corners(swept=False)
        lowest = (positions[:, 2:3] + np.einsum("mk,ck->mc", rotations[:, 2, :], corners)).min(axis=1)
        down = -rotations[:, 2, 0]
        back = np.where((lowest < self.table_clearance) & (down > 0.1),
                        (self.table_clearance - lowest) / np.maximum(down, 0.1), 0.0)
        return positions - rotations[:, :, 0] * back[:, None]

    def holds(self, rotations: np.ndarray, positions: np.ndarray, points: np.ndarray,
              viewpoint: np.ndarray | None) -> np.ndarray:
        """Which grasps the executor model says hold, judged on the observed (voxel) points and
        their normals from the view: what the labeller asks of the complete scene, on what the
        camera sees."""
        normals = view_normals(points, viewpoint=viewpoint)
        reject = execute_frames(rotations, positions, points, normals, None, self.spec, EXECUTOR_RULES).reject
        return reject == 0

    def _near(self, rotations: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Which pairs of the grasps (N x N) NMS counts the same: nearer than epsilon in
        translation and in rotation (the smaller over the gripper's flip)."""
        n = len(rotations)
        close = np.linalg.norm(positions[:, None] - positions[None], axis=2) < self.epsilon_t
        turned = rotation_distance(np.repeat(rotations, n, axis=0), np.tile(rotations, (n, 1, 1))).reshape(n, n)
        return close & (turned < self.epsilon_r)


class OraclePolicy(Policy):
    """`s4g-oracle`: the analytic labeller's best frame on the complete scene (privileged: the
    runner hands it the labeller's frames). The ceiling of what S4G's labels allow: a net that
    matched its labels exactly would do this well, and no better."""

    kind = "pose"
    name = "s4g-oracle"
    privileged = "s4g-frames"

    def __init__(self, max_tilt: float = 180.0):
        super().__init__()
        if not 0 <= max_tilt <= 180:
            raise ValueError(f"need 0 <= max_tilt <= 180, got max_tilt={max_tilt}")
        self.max_tilt = math.radians(max_tilt)

    def act(self, observation: Observation) -> Decision:
        frames = observation.privileged
        if frames is None:
            raise ValueError("s4g-oracle needs the labeller's frames of the complete scene (a robot-test runner)")
        (x0, x1), (y0, y1) = observation.reach
        p = frames.positions
        ok = ((frames.score > 0) & (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
              & (-frames.rotations[:, 2, 0] >= math.cos(self.max_tilt)))
        if not ok.any():
            return Decision(None, reason="the labeller finds no feasible grasp in reach")
        k = int(np.flatnonzero(ok)[np.argmax(frames.score[ok])])
        return Decision(PoseGrasp(p[k], frames.rotations[k]), score=float(frames.score[k]))


class AnalyticViewPolicy(Policy):
    """`analytic-view`: S4G's labeller run on the observed cloud alone at test time - normals
    from the view, antipodal pairs, the gripper checked against what the camera sees - and its
    best frame. A non-learned 6-DoF method: what the net adds over its own labeller without the
    complete geometry."""

    kind = "pose"
    name = "analytic-view"

    def __init__(self, normal_radius_mm: float = 10.0, spec: GripperSpec = BAXTER):
        super().__init__()
        if normal_radius_mm <= 0:
            raise ValueError(f"need normal_radius_mm > 0, got {normal_radius_mm}")
        self.settings, self.spec, self.normal_radius = LabelSettings(rules="s4g"), spec, normal_radius_mm / 1000

    def act(self, observation: Observation) -> Decision:
        cloud, _ = view_cloud(observation.depth, observation.intrinsics, observation.extrinsics, observation.reach)
        if len(cloud) < MIN_POINTS:
            return Decision(None, reason=f"{len(cloud)} points above the table in reach")
        points = voxel_cloud(cloud, self.settings.voxel).points
        surface = Surface(points, view_normals(points, self.normal_radius, observation.extrinsics[:3, 3]))
        grasps = object_grasps(surface, self.spec, self.settings, self.rng)
        todo = np.flatnonzero(grasps.self_free)
        if len(todo) == 0:
            return Decision(None, reason="no antipodal pair in the view")
        verdict, occupancy = judge_frames(grasps.rotations[todo], grasps.positions[todo], surface.points, None,
                                          self.spec, self.settings, surface.normals)
        score = np.where(verdict == 0, grasps.antipodal[todo] * occupancy, 0.0)
        if not (score > 0).any():
            return Decision(None, reason="no antipodal frame in the view passes the gripper check")
        k = int(np.argmax(score))
        return Decision(PoseGrasp(grasps.positions[todo[k]], grasps.rotations[todo[k]]), score=float(score[k]))

