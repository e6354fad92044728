"""The Policy seam: every grasping method, from random to learned, behind one small interface.

A policy sees an `Observation` (one head-camera RGB-D frame, the camera, the reachable table
area and the MOG foreground regions) and returns a `Decision`: a grasp action (planar or
SE(3)), or none with the reason, and its own score. The runners in `pipeline/` time every
decision (processing and inference apart, as S4G reports them) and execute the action through
the one grasp path of `sim.grasp`; they know nothing of how a policy decides.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from selfsup_grasp.core.geometry import backproject
from selfsup_grasp.core.grasps import GraspAction, PlanarGrasp

Bounds = tuple[tuple[float, float], tuple[float, float]]
"""((x0, x1), (y0, y1)): an axis-aligned area of the table (m, world)."""


@dataclass(frozen=True)
class Observation:
    """What a policy may use: sensor data and what the robot knows, never simulator state."""

    rgb: np.ndarray
    """H x W x 3 uint8."""
    depth: np.ndarray
    """H x W float32, metric depth along the optical axis (m)."""
    intrinsics: np.ndarray
    """3 x 3 pinhole matrix K (px)."""
    extrinsics: np.ndarray
    """4 x 4 pose of the (OpenCV) camera frame in the world."""
    reach: Bounds
    """Where grasps may be aimed (world x, y ranges, m)."""
    regions: tuple[np.ndarray, ...] = ()
    """MOG foreground regions (H x W bool masks), largest first."""
    privileged: Any = None
    """Simulator truth, for the ceilings only (oracles that bound what a method's labels allow):
    a runner fills it for a policy whose `privileged` names what it needs; every learned and
    baseline policy sees None."""

    @property
    def roi_mask(self) -> np.ndarray:
        """The union of the regions."""
        mask = np.zeros(self.depth.shape, bool)
        for region in self.regions:
            mask |= region
        return mask

    def planar_grasp(self, u: float, v: float, theta: float, region: int = -1) -> PlanarGrasp:
        """The top-down grasp at pixel (u, v), its world point from depth, closing at `theta`."""
        x, y, _ = backproject(self.depth, self.intrinsics, self.extrinsics, np.array([[u, v]]))[0]
        return PlanarGrasp(float(u), float(v), float(x), float(y), float(theta), region)

    def reachable(self, mask: np.ndarray) -> np.ndarray:
        """The mask's pixels whose surface point (from depth) lies within `reach`."""
        rows, cols = np.nonzero(mask)
        points = backproject(self.depth, self.intrinsics, self.extrinsics, np.c_[cols, rows])
        (x0, x1), (y0, y1) = self.reach
        keep = (points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)
        out = np.zeros_like(mask, dtype=bool)
        out[rows[keep], cols[keep]] = True
        return out


@dataclass
class Decision:
    """A policy's answer to one observation."""

    action: GraspAction | None
    """The grasp to execute; None: the policy sees nothing it would grasp (`reason` says why)."""
    score: float | None = None
    """The policy's own estimate of success for the action (None: it has none)."""
    reason: str = ""
    inference_ms: float = 0.0
    """Time inside the learned model (the forward passes)."""
    processing_ms: float = 0.0
    """Everything else the decision took (sampling, cropping, ROI, choosing); set by `decide`."""
    stages_ms: dict[str, float] = field(default_factory=dict)
    """Optional: the decision's parts by name (ms; inference among them), for the benchmarks."""
    candidates: np.ndarray | None = field(default=None, repr=False)
    """Optional: the candidates the policy scored (e.g. N x 2 patch centres, px)."""
    candidate_scores: np.ndarray | None = field(default=None, repr=False)
    """Optional: their scores (e.g. N x 18)."""


class Policy(ABC):
    """A grasping method. Subclasses set `kind` and implement `act`; draws come from
    `self.rng`, which `reset` seeds once per episode (or per scene of a campaign)."""

    kind: ClassVar[Literal["planar", "pose"]] = "planar"
    """The actions it returns: `PlanarGrasp` or `PoseGrasp`."""
    name: str = "policy"
    version: str = ""
    """The version of the model behind it (a hash of its weights), recorded with each trial it
    chooses; '' for a policy without one."""
    privileged: ClassVar[str | None] = None
    """What simulator truth an oracle needs in `Observation.privileged` (a name that a learner's
    plugin provides, e.g. S4G's labeller frames on the complete scene); None for every real method."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)  # reproducible even before the first reset

    def reset(self, seed: int | Sequence[int]) -> None:
        """Start an episode: seed the policy's draws (anything `np.random.default_rng` takes)."""
        self.rng = np.random.default_rng(seed)

    @abstractmethod
    def act(self, observation: Observation) -> Decision:
        """Choose a grasp for this observation."""

    def feedback(self, decision: Decision, success: bool) -> None:
        """What came of the last decision, as the gripper sensed it (within an episode); a
        policy may use it, e.g. not to repeat a failure. Default: ignored."""


class Laps:
    """A decision's parts by name, timed back to back (ms, summed where a name repeats): what
    a policy puts in `Decision.stages_ms` for the benchmarks."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._last = time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.ms[name] = self.ms.get(name, 0.0) + 1000 * (now - self._last)
        self._last = now


def decide(policy: Policy, observation: Observation) -> Decision:
    """`policy.act`, timed: the decision's processing time is its total less its inference time."""
    start = time.perf_counter()
    decision = policy.act(observation)
    decision.processing_ms = max(0.0, 1000 * (time.perf_counter() - start) - decision.inference_ms)
    return decision
