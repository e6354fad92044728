"""GPD- and PointNetGPD-style policies: candidates on the view cloud, the classifier's best."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from selfsup_grasp.core.grasps import PoseGrasp
from selfsup_grasp.learners.gpd.candidates import (
    SamplerSettings,
    candidate_frames,
    candidate_points,
    cloud_normals,
    feasible,
    local_points,
    region_images,
)
from selfsup_grasp.learners.gpd.model import load_classifier
from selfsup_grasp.learning import devices
from selfsup_grasp.perception.depth import view_cloud
from selfsup_grasp.policies.base import Decision, Laps, Observation, Policy


def candidate_inputs(kind: str, rotations: np.ndarray, positions: np.ndarray, cloud: np.ndarray,
                     normals: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """What the classifier of `kind` reads for each candidate (N x C x 20 x 20, or N x 256 x 3)."""
    regions = [local_points(r, p, cloud, normals) for r, p in zip(rotations, positions)]
    if kind == "pointnet":
        return np.stack([candidate_points(points, rng) for points, _ in regions])
    # gpd3's three channels are the occupancy channels of the twelve (OCCUPANCY_CHANNELS), made alone
    return region_images(regions, 3 if kind == "gpd3" else 12)


class CandidatePolicy(Policy):
    """Sample candidates on the view cloud, score each with the classifier, take the best."""

    kind = "pose"
    name = "gpd"

    def __init__(self, net: torch.nn.Module, classifier: str, points: int = 30):
        super().__init__()
        self.net, self.classifier = net, classifier
        self.settings = SamplerSettings(points=points)

    @classmethod
    def from_model(cls, path: str | Path, **options) -> "CandidatePolicy":
        net, kind = load_classifier(path)
        return cls(net.to(devices.current()), kind, **options)

    def act(self, observation: Observation) -> Decision:
        lap = Laps()
        cloud, _ = view_cloud(observation.depth, observation.intrinsics, observation.extrinsics, observation.reach)
        if len(cloud) < 32:
            return Decision(None, reason=f"{len(cloud)} points above the table in reach")
        normals = cloud_normals(cloud, self.settings.radius, observation.extrinsics[:3, 3])
        lap("view cloud and normals")
        frames, centres, picks = candidate_frames(cloud, normals, self.rng, self.settings)
        lap("candidate frames")
        keep = feasible(cloud, frames, centres, picks, self.settings)
        rotations, positions = frames[keep], centres[keep]
        lap("collision and occupancy tests")
        if len(rotations) == 0:
            return Decision(None, reason="no collision-free candidate", stages_ms=lap.ms)
        inputs = candidate_inputs(self.classifier, rotations, positions, cloud, normals, self.rng)
        lap("classifier inputs")
        with torch.no_grad():
            device = next(self.net.parameters()).device
            scores = torch.sigmoid(self.net(torch.from_numpy(inputs).to(device))).cpu().numpy()
        lap("inference")
        best = int(np.argmax(scores))
        return Decision(PoseGrasp(positions[best], rotations[best]), score=float(scores[best]),
                        inference_ms=lap.ms["inference"], candidates=positions, candidate_scores=scores,
                        stages_ms=lap.ms)
