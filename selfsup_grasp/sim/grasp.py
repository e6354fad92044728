"""One grasp attempt: approach, close, lift, and the gripper-sensed label.

The protocol is the paper's (section 3.A): move 25 cm above the point, rotate, descend,
close, lift 20 cm; success is what the gripper senses. The simulator's truth (did an object
rise with the gripper?) is recorded beside the label only to measure label noise.
SE(3) grasps run through `execute_grasp` too; a planar grasp is the top-down special case.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pybullet as pb

from selfsup_grasp.core.geometry import CameraSpec, backproject, project, quat_from_matrix, top_down_matrix
from selfsup_grasp.core.grasps import GraspAction, PlanarGrasp
from selfsup_grasp.core.gripper import GripperSpec
from selfsup_grasp.sim.gripper import GripperReading
from selfsup_grasp.sim.scene import World


@dataclass(frozen=True)
class GraspProtocol:
    """Motion and sensing constants of one attempt (metres, m/s, steps of the physics)."""

    pregrasp_distance: float = 0.25
    """Start this far back along the approach axis (paper: 25 cm above)."""
    lift_height: float = 0.20
    approach_speed: float = 2.0
    """Descent speed through space the depth image shows to be free."""
    contact_speed: float = 0.2
    """Descent speed once the pad tips are within `contact_zone` of the highest surface under
    the gripper's footprint (or over the last `contact_zone` when that is unknown)."""
    contact_zone: float = 0.03
    lift_speed: float = 0.6
    grasp_depth: float = 0.03
    """How far below the highest surface point the TCP goes (the pads straddle the object)."""
    table_clearance: float = 0.004
    """Pad tips stay at least this far above the table."""
    height_radius: float = 0.01
    """Radius (m) of the disc around the grasp point whose depth gives the surface height."""
    blocked_force: float = 40.0
    """Wrist force (N) that means the descent hit something: stop there, as a robot would."""
    arrive_steps: int = 12
    """Steps for the base to catch up with the end of a motion (the constraint lags)."""
    close_steps: int = 150
    """Most steps to close; closing ends early once the fingers stop."""
    close_window: int = 8
    """Closing has stopped when the gap shrank by under a tenth of the closing speed over this many steps."""
    squeeze_steps: int = 24
    stop_when_closed: bool = False
    """End the attempt after the squeeze where the gripper senses its fingers closed on nothing
    (the gap at the closed width): no lift makes that a success. Nothing is lifted, so the
    truth beside the label is 'nothing rose'."""
    hold_steps: int = 36
    """Steps held at the top of the lift before sensing, so a slipping object can fall."""
    lifted_fraction: float = 0.5
    """Truth: an object 'rose with the gripper' if it rose by this fraction of the lift."""
    max_object_speed: float = 8.0
    """Physics failure: any object faster than this (m/s) after the attempt."""
    finger_limit_tolerance: float = 0.003


PROTOCOL = GraspProtocol()
"""The standard protocol: every committed table was made with it."""
FAST_PROTOCOL = replace(PROTOCOL, stop_when_closed=True)
"""Opt-in (`[physics] protocol = "fast"`): the standard protocol, but an attempt whose fingers
closed on nothing ends there, without the lift and the hold (a quarter fewer steps). Shortening
any motion instead moved labels: the grasps that stop on an object's top edge settle one way or
the other by how they arrive (experiments/results/fast_protocol)."""
PROTOCOLS = {"standard": PROTOCOL, "fast": FAST_PROTOCOL}


@dataclass(frozen=True)
class GraspPose:
    """A grasp: the TCP's world position (m) and rotation (columns: approach, closing, normal)."""

    position: np.ndarray
    rotation: np.ndarray
    slow_zone: float | None = None
    """Length (m) of the final approach to take slowly; None: `GraspProtocol.contact_zone`.
    Planar grasps set it from the depth under the gripper's footprint."""

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        return quat_from_matrix(self.rotation)

    @property
    def approach(self) -> np.ndarray:
        return self.rotation[:, 0]

    @classmethod
    def top_down(cls, x: float, y: float, z: float, theta: float, slow_zone: float | None = None) -> "GraspPose":
        """Planar grasp: approach straight down, pads closing along angle theta from world x."""
        return cls(np.array([x, y, z], float), top_down_matrix(theta), slow_zone)


@dataclass
class GraspOutcome:
    """Everything one attempt produced: the label, the truth beside it, the readings."""

    success: bool
    """Gripper-sensed label: fingers stopped above the closed width with force on both pads."""
    valid: bool
    """False when physics failed (NaN, objects flying off, fingers past their limits)."""
    lifted_truth: bool
    """Simulator truth: an object rose with the gripper."""
    object_index: int
    """Scene index (`SceneObject.index`) of the object that rose (truth), -1 if none."""
    object_name: str
    reading: GripperReading
    pose: GraspPose
    reason: str = ""
    """Why the attempt failed or is invalid ('' on success)."""
    descent_blocked: bool = False
    """The gripper hit something before reaching the grasp pose and stopped there."""
    steps: int = 0
    held_bodies: set[int] = field(default_factory=set)
    phases: dict[str, tuple[int, float]] = field(default_factory=dict)
    """Physics steps and wall seconds of each phase of the attempt (`PHASES`), for `bench sim`."""
    kind: str = ""
    """What happened, from the gripper's readings and the simulator's truth (`FAILURE_KINDS`,
    or 'lifted' / 'two objects grasped'): for failure taxonomies, never a label."""


FAILURE_KINDS = ("nothing between the pads", "too thin (closed to the limit)", "too wide (blocked on it)",
                 "slipped during lift", "knocked or pushed away on descent", "collided with another object",
                 "hit the table on descent", "pregrasp in collision", "no force on the pads", "invalid physics")
MOVED = 0.01
"""An object that moved this far (m) during the descent was pushed."""


@dataclass
class _Trace:
    """Truth and readings gathered along one attempt, for its `kind`."""

    target: int = -1
    """Body id of the object nearest the grasp point at the start."""
    blocked_by: set[int] = field(default_factory=set)
    moved: float = 0.0
    closed_holding: bool = False
    closed_touching: set[int] = field(default_factory=set)
    phases: dict[str, tuple[int, float]] = field(default_factory=dict)
    clock: float = 0.0

    def phase(self, name: str, steps: int) -> None:
        """Close phase `name`, which took `steps` physics steps, at this moment."""
        now = time.perf_counter()
        self.phases[name] = (steps, now - self.clock)
        self.clock = now


PHASES = ("pre-grasp", "descent", "close", "squeeze", "lift", "hold")
"""The phases of an attempt, in order (`GraspOutcome.phases`)."""


def surface_height(depth: np.ndarray, camera: CameraSpec, x: float, y: float,
                   radius: float = PROTOCOL.height_radius) -> float:
    """Highest surface z (m, world) within `radius` of (x, y), from the depth image alone."""
    K, world_from_camera = camera.intrinsics, camera.world_from_camera
    centre = project(np.array([[x, y, 0.0]]), K, world_from_camera)[0]
    radius_px = max(1.0, radius * K[0, 0] / float(np.linalg.norm(world_from_camera[:3, 3] - [x, y, 0])))
    r = int(math.ceil(radius_px))
    us, vs = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1))
    inside = us**2 + vs**2 <= radius_px**2
    pixels = np.c_[us[inside] + centre[0], vs[inside] + centre[1]]
    h, w = depth.shape
    pixels = pixels[(pixels[:, 0] >= 0) & (pixels[:, 0] <= w - 1) & (pixels[:, 1] >= 0) & (pixels[:, 1] <= h - 1)]
    if len(pixels) == 0:
        return 0.0
    heights = backproject(depth, K, world_from_camera, pixels)[:, 2]
    return float(max(0.0, np.percentile(heights, 90)))  # robust to depth noise


def footprint_height(depth: np.ndarray, camera: CameraSpec, x: float, y: float, theta: float,
                     spec: GripperSpec) -> float:
    """Highest surface z (m) under the open gripper's footprint (both fingers and the gap
    between them), from the depth image: the descent is free above it."""
    span = spec.open_width / 2 + spec.pad_thickness + spec.finger_thickness + 0.005
    along, across = np.meshgrid(np.linspace(-span, span, 17), np.linspace(-spec.finger_width, spec.finger_width, 5))
    c, s = math.cos(theta), math.sin(theta)
    points = np.c_[x + along.ravel() * c - across.ravel() * s, y + along.ravel() * s + across.ravel() * c,
                   np.zeros(along.size)]
    pixels = np.round(project(points, camera.intrinsics, camera.world_from_camera))
    h, w = depth.shape
    pixels = pixels[(pixels[:, 0] >= 0) & (pixels[:, 0] < w) & (pixels[:, 1] >= 0) & (pixels[:, 1] < h)]
    if len(pixels) == 0:
        return 0.0
    return float(backproject(depth, camera.intrinsics, camera.world_from_camera, pixels)[:, 2].max())


def planar_grasp_pose(depth: np.ndarray, camera: CameraSpec, x: float, y: float, theta: float,
                      spec: GripperSpec, protocol: GraspProtocol = PROTOCOL) -> GraspPose:
    """The paper's planar grasp at (x, y, theta), its height taken from the depth image."""
    top = surface_height(depth, camera, x, y, protocol.height_radius)
    z = max(spec.pad_height + protocol.table_clearance, top - protocol.grasp_depth)
    clear = footprint_height(depth, camera, x, y, theta, spec) + protocol.contact_zone + spec.pad_height
    return GraspPose.top_down(x, y, z, theta, slow_zone=max(protocol.contact_zone, clear - z))


def grasp_pose(action: GraspAction, depth: np.ndarray, camera: CameraSpec, spec: GripperSpec,
               protocol: GraspProtocol = PROTOCOL) -> GraspPose:
    """The TCP pose an action asks for; a planar grasp takes its height from the depth image, by
    the protocol's clearances."""
    if isinstance(action, PlanarGrasp):
        return planar_grasp_pose(depth, camera, action.x, action.y, action.theta % math.pi, spec, protocol)
    return GraspPose(np.asarray(action.position, float), np.asarray(action.rotation, float))


def execute_action(world: World, action: GraspAction, depth: np.ndarray,
                   protocol: GraspProtocol | None = None) -> GraspOutcome:
    """The one grasp path: every campaign trial, oracle replay and env step runs through here.
    `depth` is the frame the action was chosen on (a planar grasp's height comes from it);
    `protocol` defaults to the one the scene names (`[physics] protocol`)."""
    protocol = PROTOCOLS[world.spec.physics.protocol] if protocol is None else protocol
    return execute_grasp(world, grasp_pose(action, depth, world.spec.camera, world.gripper.spec, protocol), protocol)


def execute_grasp(world: World, pose: GraspPose, protocol: GraspProtocol = PROTOCOL) -> GraspOutcome:
    """Run one attempt in `world` from its current state and label it by the gripper's sensing.

    The gripper is left at the top of the lift, still closed, so a caller can remove what it
    holds (where `protocol.stop_when_closed` ended it, where it closed, holding nothing); call
    `world.gripper.park()` before the next render.
    """
    gripper = world.gripper
    spec = gripper.spec
    before = world.object_poses()
    steps = 0

    def drive(path_points, quat, guarded: bool) -> tuple[int, bool]:
        """Follow base waypoints; if `guarded`, stop where the wrist feels a collision.
        Returns (steps, blocked)."""
        for k, target in enumerate([*path_points, *[path_points[-1]] * protocol.arrive_steps]):
            gripper.command(target, quat)
            world.step()
            if guarded and gripper.wrist_force() > protocol.blocked_force:
                gripper.command(gripper.base_pose()[0], quat)
                return k + 1, True
        return k + 1, False

    clock = time.perf_counter()
    quat = pose.quaternion
    grasp_base, _ = gripper.base_pose_for_tcp(pose.position, quat)
    start_base = grasp_base - pose.approach * protocol.pregrasp_distance
    gripper.teleport(start_base, quat)
    gripper.open()
    trace = _Trace(target=_nearest_object(world, pose.position), clock=clock)
    in_collision = _in_collision(world)
    trace.phase("pre-grasp", 0)
    if in_collision:
        return _outcome(world, pose, protocol, before, steps, reason="pregrasp in collision", trace=trace)

    dt = world.spec.physics.timestep
    slow = protocol.contact_zone if pose.slow_zone is None else pose.slow_zone
    fast = max(0.0, protocol.pregrasp_distance - slow)
    slow_start = start_base + pose.approach * fast
    n, _ = drive(_segment(start_base, slow_start, protocol.approach_speed * dt), quat, guarded=False)
    steps += n
    n2, blocked = drive(_segment(slow_start, grasp_base, protocol.contact_speed * dt), quat, guarded=True)
    steps += n2
    trace.phase("descent", n + n2)
    if blocked:
        trace.blocked_by = {c[2] for c in pb.getContactPoints(bodyA=gripper.body, physicsClientId=world.client)}
    if len(before):
        trace.moved = float(np.linalg.norm(world.object_poses()[:, :3] - before[:, :3], axis=1).max())

    gripper.start_closing()
    gaps = []
    for k in range(protocol.close_steps):  # until the fingers stop: on the object or at the limit
        world.step()
        gaps.append(gripper.read_gap())
        w = protocol.close_window
        if k >= w and gaps[-w] - gaps[-1] < 0.1 * spec.close_speed * w * world.spec.physics.timestep:
            break
    steps += k + 1
    trace.phase("close", k + 1)
    gripper.hold()
    world.step(protocol.squeeze_steps)
    steps += protocol.squeeze_steps
    trace.phase("squeeze", protocol.squeeze_steps)
    closed = gripper.read()
    trace.closed_holding = closed.holding(spec)
    trace.closed_touching = gripper.touching()
    if protocol.stop_when_closed and closed.closed(spec) and not physics_failure(world, protocol, closed):
        return _outcome(world, pose, protocol, before, steps, blocked=blocked, trace=trace)

    here, _ = gripper.base_pose()
    n, _ = drive(_segment(here, here + np.array([0, 0, protocol.lift_height]), protocol.lift_speed * dt), quat,
                 guarded=False)
    trace.phase("lift", n)
    world.step(protocol.hold_steps)
    trace.phase("hold", protocol.hold_steps)
    steps += n + protocol.hold_steps
    return _outcome(world, pose, protocol, before, steps, blocked=blocked, trace=trace)


def _nearest_object(world: World, point: np.ndarray) -> int:
    poses = world.object_poses()
    if not len(poses):
        return -1
    return world.objects[int(np.argmin(np.linalg.norm(poses[:, :3] - point, axis=1)))].body


def _kind(outcome: "GraspOutcome", trace: _Trace, world: World) -> str:
    """The failure taxonomy: the first that holds, in the order the attempt ran."""
    spec = world.gripper.spec
    if not outcome.valid:
        return "invalid physics"
    if outcome.success:
        return "two objects grasped" if len(outcome.held_bodies - {world.table}) >= 2 else "lifted"
    if outcome.reason == "pregrasp in collision":
        return "pregrasp in collision"
    if outcome.descent_blocked:
        if trace.target in trace.blocked_by:
            return "too wide (blocked on it)"
        if trace.blocked_by - {world.table, world.floor}:
            return "collided with another object"
        return "hit the table on descent"
    if trace.closed_holding:
        return "slipped during lift"
    if outcome.reading.closed(spec):
        if trace.closed_touching - {world.table}:
            return "too thin (closed to the limit)"
        if trace.moved > MOVED:
            return "knocked or pushed away on descent"
        return "nothing between the pads"
    return "no force on the pads"


def _segment(a: np.ndarray, b: np.ndarray, step: float) -> list[np.ndarray]:
    n = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
    return [a + (b - a) * (i / n) for i in range(1, n + 1)]


def _in_collision(world: World) -> bool:
    body = world.gripper.body
    others = [world.table, *(o.body for o in world.objects)]
    return any(pb.getClosestPoints(body, other, 0.0, physicsClientId=world.client) for other in others)


def _outcome(world: World, pose: GraspPose, protocol: GraspProtocol, before: np.ndarray, steps: int,
             reason: str = "", blocked: bool = False, trace: _Trace | None = None) -> GraspOutcome:
    gripper = world.gripper
    reading = gripper.read()
    after = world.object_poses()
    held = gripper.touching()
    why_invalid = physics_failure(world, protocol, reading)
    valid = not why_invalid
    rise = after[:, 2] - before[:, 2] if len(after) else np.zeros(0)
    risen = np.flatnonzero(rise > protocol.lifted_fraction * protocol.lift_height)
    index = int(risen[np.argmax(rise[risen])]) if len(risen) else -1
    success = valid and reading.holding(gripper.spec)
    if not valid:
        reason = why_invalid
    elif not success and not reason:
        if reading.closed(gripper.spec):
            reason = "fingers closed on nothing"
        else:
            reason = "no force on the pads"
    outcome = GraspOutcome(
        success=success, valid=valid, lifted_truth=index >= 0,
        object_index=world.objects[index].index if index >= 0 else -1,
        object_name=world.objects[index].spec.label if index >= 0 else "",
        reading=reading, pose=pose, reason=reason if not success else "", descent_blocked=blocked,
        steps=steps, held_bodies=held, phases=dict(trace.phases) if trace else {},
    )
    outcome.kind = _kind(outcome, trace or _Trace(), world)
    return outcome


def physics_failure(world: World, protocol: GraspProtocol, reading: GripperReading) -> str:
    """Why the simulation can no longer be trusted ('' if it can): NaN poses, an object
    flying off, fingers past their joint limits."""
    spec, poses = world.gripper.spec, world.object_poses()
    gripper_pos, _ = world.gripper.base_pose()
    if not np.all(np.isfinite(poses)) or not np.all(np.isfinite(gripper_pos)):
        return "physics: NaN pose"
    speed = world.max_object_speed(angular=False)
    if not math.isfinite(speed) or speed > protocol.max_object_speed or (len(poses) and np.abs(poses[:, :3]).max() > 5):
        return f"physics: object flew off ({speed:.1f} m/s)"
    tol = protocol.finger_limit_tolerance
    if any(q < -tol or q > spec.finger_travel + tol for q in reading.finger_positions):
        return f"physics: fingers past their limits {tuple(round(q, 4) for q in reading.finger_positions)}"
    return ""
