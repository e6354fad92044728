"""Random policies: the paper's stage-0 trials, and the random baselines (planar and SE(3)) of the robot tests."""

from __future__ import annotations

import math

import numpy as np

from selfsup_grasp.core.geometry import backproject, project
from selfsup_grasp.core.grasps import PlanarGrasp, PoseGrasp
from selfsup_grasp.core.gripper import BAXTER
from selfsup_grasp.policies.base import Decision, Observation, Policy


def random_point_grasp(rng: np.random.Generator, observation: Observation, region: np.ndarray | None,
                       region_index: int = -1, blind: bool = True) -> PlanarGrasp | None:
    """A pixel drawn uniformly from `region` (a boolean mask; None: the whole image) among those
    whose surface point lies within reach, and an angle uniform in [0, pi). With nothing to aim
    at: a point uniform in reach at table height if `blind` (the paper's trials always run),
    else None."""
    depth, K, pose = observation.depth, observation.intrinsics, observation.extrinsics
    rows, cols = np.nonzero(region if region is not None else np.ones(depth.shape, bool))
    points = backproject(depth, K, pose, np.c_[cols, rows])
    (x0, x1), (y0, y1) = observation.reach
    inside = np.flatnonzero((points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1))
    theta = float(rng.uniform(0.0, math.pi))
    if len(inside) == 0:
        if not blind:
            return None
        x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
        u, v = project(np.array([[x, y, 0.0]]), K, pose)[0]
        return PlanarGrasp(float(u), float(v), x, y, theta, -1)
    k = inside[int(rng.integers(len(inside)))]
    return PlanarGrasp(float(cols[k]), float(rows[k]), float(points[k, 0]), float(points[k, 1]), theta,
                       region_index)


def random_region_grasp(rng: np.random.Generator, observation: Observation, blind: bool = True) -> PlanarGrasp | None:
    """The paper's random trial: one of the foreground regions at random, then a point in it."""
    regions = observation.regions
    if not regions:
        return random_point_grasp(rng, observation, np.zeros(observation.depth.shape, bool), blind=blind)
    index = int(rng.integers(len(regions)))
    return random_point_grasp(rng, observation, regions[index], index, blind=blind)


class RandomPlanarPolicy(Policy):
    """Stage 0 (section 3.A): a region at random, a point in it, an angle uniform in [0, pi).

    `blind` (collection): with no region in reach it still grasps, at a random point of the
    reachable area, as the paper's robot did; robot tests use `blind=False`, so that a policy
    that sees nothing says so."""

    name = "random"

    def __init__(self, blind: bool = False):
        super().__init__()
        self.blind = blind

    def act(self, observation: Observation) -> Decision:
        grasp = random_region_grasp(self.rng, observation, self.blind)
        return Decision(grasp, reason="" if grasp else "no foreground region in reach")


class RandomPosePolicy(Policy):
    """The SE(3) random baseline: a point on a foreground region (as the planar random policy
    draws it), an approach within `max_tilt` degrees of straight down, a random yaw; the TCP
    `depth` metres past the surface along the approach, its pads kept off the table. `blind`, as
    for the planar policy: with no region in reach it grasps at a random point of the reach."""

    kind = "pose"
    name = "random-pose"

    def __init__(self, max_tilt: float = 15.0, depth: float = 0.02, blind: bool = False):
        super().__init__()
        if not 0 <= max_tilt <= 90 or depth < 0:
            raise ValueError(f"need 0 <= max_tilt <= 90 and depth >= 0, got max_tilt={max_tilt} depth={depth}")
        self.max_tilt, self.depth, self.blind = math.radians(max_tilt), depth, blind

    def act(self, observation: Observation) -> Decision:
        grasp = random_region_grasp(self.rng, observation, blind=self.blind)
        if grasp is None:
            return Decision(None, reason="no foreground region in reach")
        surface = backproject(observation.depth, observation.intrinsics, observation.extrinsics,
                              np.array([[grasp.u, grasp.v]]))[0]
        return Decision(tilted_grasp(self.rng, surface, self.max_tilt, self.depth))


def tilted_grasp(rng: np.random.Generator, surface: np.ndarray, max_tilt: float, depth: float) -> PoseGrasp:
    """A grasp at a surface point: approach uniform on the cap within `max_tilt` (radians) of
    straight down, random heading and closing direction, the TCP `depth` past the surface along
    the approach, its pads kept off the table (the random SE(3) policy's, and the SE(3) ceiling's)."""
    tilt = math.acos(1 - rng.uniform(0, 1) * (1 - math.cos(max_tilt)))  # uniform on the cap
    heading, yaw = rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)
    approach = np.array([math.sin(tilt) * math.cos(heading), math.sin(tilt) * math.sin(heading), -math.cos(tilt)])
    position = surface + approach * depth
    position[2] = max(position[2], BAXTER.pad_height + 0.005)
    return PoseGrasp(position, rotation_about(approach, yaw))


def rotation_about(approach: np.ndarray, yaw: float) -> np.ndarray:
    """A gripper rotation (columns approach, closing, normal) with the given approach axis and
    the closing axis turned by `yaw` about it."""
    x = approach / np.linalg.norm(approach)
    helper = np.array([1.0, 0.0, 0.0]) if abs(x[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(x, helper)
    u /= np.linalg.norm(u)
    v = np.cross(x, u)
    y = math.cos(yaw) * u + math.sin(yaw) * v
    return np.column_stack([x, y, np.cross(x, y)])
