"""Scene specs (declarative, TOML in `envs/`) and the PyBullet world that builds them."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pybullet as pb
import pybullet_data

from selfsup_grasp.core.config import ConfigError, added, from_dict, load_toml, to_dict
from selfsup_grasp.core.geometry import CameraSpec
from selfsup_grasp.core.gripper import BAXTER, GripperSpec
from selfsup_grasp.core.resources import resolve
from selfsup_grasp.sim.camera import RGBD, Renderer, quiet_stdout
from selfsup_grasp.sim.gripper import Gripper
from selfsup_grasp.sim.layouts import FAMILIES, DropSettings
from selfsup_grasp.sim.objects import ObjectSource, ObjectSpec, sample_objects

TABLE_SIZE = (1.4, 1.2, 0.05)
"""Table box extents (m); its top face is the world plane z = 0."""
TABLE_RGBA = (0.9, 0.9, 0.87, 1.0)
"""'Dark white', as in the paper's lab."""
FLOOR_Z = -0.75


@dataclass(frozen=True)
class Workspace:
    """Where objects are dropped (world frame, m); grasps may be aimed here too unless the
    scene names a wider `Reach`."""

    x: tuple[float, float] = (-0.2, 0.2)
    y: tuple[float, float] = (-0.2, 0.2)
    drop_height: float = 0.12
    """Height above the table from which sampled objects are dropped."""

    def __post_init__(self) -> None:
        if not (self.x[0] < self.x[1] and self.y[0] < self.y[1]):
            raise ValueError(f"workspace ranges must be (low, high), got x={list(self.x)} y={list(self.y)}")


@dataclass(frozen=True)
class Reach:
    """Where grasps may be aimed (world frame, m): the action space and every policy's bounds.
    Unset, it is the drop area (`Workspace`), as every campaign so far was collected."""

    x: tuple[float, float] | None = None
    y: tuple[float, float] | None = None
    camera_view: bool = False
    """The part of the table the head camera sees (overrides x and y): what a robot can aim at
    once objects are pushed beyond where they were dropped."""

    def __post_init__(self) -> None:
        if (self.x is None) != (self.y is None):
            raise ValueError("reach needs both x and y ranges, or neither")
        for r in (self.x, self.y):
            if r is not None and not r[0] < r[1]:
                raise ValueError(f"reach ranges must be (low, high), got {list(r)}")


@dataclass(frozen=True)
class Physics:
    """Simulation settings; the defaults were chosen by label agreement and speed."""

    timestep: float = 1 / 240
    """Seconds per step; 1/120 changed labels (PYBULLET_NOTES)."""
    solver_iterations: int = 30
    settle_steps: int = 480
    """Most steps to let dropped objects come to rest."""
    settle_speed: float = 0.005
    """Objects moving slower than this (m/s, rad/s) count as settled."""
    protocol: Literal["standard", "fast"] = added("standard")
    """The grasp protocol (`sim.grasp.PROTOCOLS`): 'fast' ends an attempt whose fingers closed
    on nothing before the lift (experiments/results/fast_protocol). Opt-in: every committed
    table uses 'standard'."""

    def __post_init__(self) -> None:
        if self.timestep <= 0 or self.solver_iterations <= 0 or self.settle_steps < 0:
            raise ValueError("physics timestep and solver_iterations must be > 0, settle_steps >= 0")


@dataclass(frozen=True)
class Layout:
    """How a scene's objects come to rest: a registered family (`sim.layouts.FAMILIES`: our drop,
    VGN / GIGA's pile and packed) and that family's own settings. Written as one table,
    `[layout] family = "pile"` and the family's keys beside it."""

    family: str = "drop"
    settings: Any = field(default_factory=DropSettings)

    @classmethod
    def from_table(cls, data: dict[str, Any], where: str) -> "Layout":
        data = dict(data)
        name = data.pop("family", "drop")
        if name not in FAMILIES:
            raise ConfigError(f"{where}.family: {name!r} is not one of the layout families "
                              f"({', '.join(sorted(FAMILIES))})")
        return cls(name, from_dict(FAMILIES[name].settings, data, where))

    def as_table(self) -> dict[str, Any]:
        return {"family": self.family, **to_dict(self.settings)}


@dataclass(frozen=True)
class SceneSpec:
    """A tabletop scene: objects, workspace, head camera, physics and episode length."""

    name: str = "scene"
    objects: ObjectSource = field(default_factory=ObjectSource)
    workspace: Workspace = field(default_factory=Workspace)
    reach: Reach = field(default_factory=Reach)
    camera: CameraSpec = field(default_factory=CameraSpec)
    physics: Physics = field(default_factory=Physics)
    layout: Layout = added(default_factory=Layout)
    exact_objects: list[ObjectSpec] = field(default_factory=list)
    """If given (`[[exact_objects]]` tables), every scene is exactly these objects and
    `objects` is not sampled."""
    max_attempts: int = 20
    """Episode step limit (truncation) for clutter removal."""
    max_consecutive_failures: int | None = None
    """Clutter removal ends after this many failed grasps in a row (None: only the cap)."""
    renderer: str = "tiny"
    """'tiny' (TinyRenderer: bit-reproducible, as fast as EGL at 320x240) or 'egl' (~3x faster
    at 640x480, falls back to tiny where the plugin does not load; its images were seen to
    differ by a few pixels between identical scenes, so seeded images repeat only with 'tiny')."""

    def __post_init__(self) -> None:
        if self.max_attempts <= 0:
            raise ValueError(f"max_attempts must be > 0, got {self.max_attempts}")
        if self.renderer not in ("egl", "tiny"):
            raise ValueError(f"renderer must be 'egl' or 'tiny', got {self.renderer!r}")

    @property
    def holds_primitives(self) -> bool:
        """Whether a scene of this spec can hold a box, cylinder, capsule or sphere."""
        if self.exact_objects:
            return any(o.shape != "urdf" for o in self.exact_objects)
        objects = self.objects
        return objects.source == "primitives" or (objects.source == "random_urdfs" and objects.primitives > 0)

    @property
    def reach_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Where grasps may be aimed ((x0, x1), (y0, y1), world, m): the policies' bounds."""
        if self.reach.camera_view:
            return camera_table_view(self.camera)
        if self.reach.x is not None:
            return self.reach.x, self.reach.y
        return self.workspace.x, self.workspace.y

    @classmethod
    def load(cls, path: str | Path) -> "SceneSpec":
        """Load a scene TOML: a path, or the name of a shipped scene in `envs/` (e.g. 'random_train5')."""
        path = resolve("envs", path)
        return from_dict(cls, load_toml(path), where=str(path))


def camera_table_view(camera: CameraSpec, margin: float = 0.01) -> tuple[tuple[float, float], tuple[float, float]]:
    """The table area (world x, y ranges, m) the camera sees, `margin` inside the image border
    and the table's edges."""
    h, w = camera.height, camera.width
    corners = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], float)
    ground = _table_points(corners, camera)
    x0, x1 = max(ground[:, 0].min(), -TABLE_SIZE[0] / 2), min(ground[:, 0].max(), TABLE_SIZE[0] / 2)
    y0, y1 = max(ground[:, 1].min(), -TABLE_SIZE[1] / 2), min(ground[:, 1].max(), TABLE_SIZE[1] / 2)
    return (float(x0 + margin), float(x1 - margin)), (float(y0 + margin), float(y1 - margin))


def _table_points(pixels: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """Where the rays of `pixels` meet the table plane z = 0 (N x 3, world)."""
    K, pose = camera.intrinsics, camera.world_from_camera
    rays = np.c_[(pixels[:, 0] - K[0, 2]) / K[0, 0], (pixels[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(pixels))]
    directions = rays @ pose[:3, :3].T
    origin = pose[:3, 3]
    t = -origin[2] / directions[:, 2]
    return origin + t[:, None] * directions


@dataclass
class SceneObject:
    """An object in the world: its spec and its PyBullet body id."""

    spec: ObjectSpec
    body: int
    index: int
    """Position in the scene's object list as loaded; stable while objects are removed."""


def _quat(roll: float, pitch: float, yaw: float) -> tuple:
    return pb.getQuaternionFromEuler([roll, pitch, yaw])


class World:
    """One PyBullet client: table, gripper, objects, head camera.

    It owns physics and nothing else: grasp protocols drive it, learners never see it.
    """

    def __init__(self, spec: SceneSpec, gripper: GripperSpec = BAXTER):
        self.spec = spec
        self.client = pb.connect(pb.DIRECT)
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
        self.renderer = Renderer(self.client, prefer_egl=spec.renderer == "egl")
        self.gripper_spec = gripper
        self._build_static()

    # --- construction -----------------------------------------------------------------------
    def _build_static(self) -> None:
        """Reset the simulation to table, floor and gripper: a fresh start makes every scene
        independent of what was simulated before (body ids, cached contacts)."""
        c = self.client
        self.objects: list[SceneObject] = []
        self._next_index = 0
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=self.spec.physics.timestep,
                                     numSolverIterations=self.spec.physics.solver_iterations,
                                     deterministicOverlappingPairs=1, physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        half = [s / 2 for s in TABLE_SIZE]
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        visual = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=TABLE_RGBA, physicsClientId=c)
        self.table = pb.createMultiBody(0, shape, visual, [0, 0, -half[2]], physicsClientId=c)
        pb.changeDynamics(self.table, -1, lateralFriction=0.6, physicsClientId=c)
        self.floor = pb.loadURDF("plane.urdf", [0, 0, FLOOR_Z], physicsClientId=c)
        self.gripper = Gripper(c, self.gripper_spec)

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            if self.renderer.plugin >= 0:
                with quiet_stdout():
                    pb.unloadPlugin(self.renderer.plugin, physicsClientId=self.client)
            pb.disconnect(self.client)
        self.client = None

    def add_object(self, spec: ObjectSpec) -> SceneObject:
        c = self.client
        x, y = spec.position[:2]
        quat = _quat(spec.roll, spec.pitch, spec.yaw)
        if spec.shape == "urdf":
            if not Path(spec.urdf).is_file():
                raise FileNotFoundError(f"object urdf {spec.urdf!r}: no such file")
            z = spec.position[2] if len(spec.position) == 3 else 0.1
            body = pb.loadURDF(spec.urdf, [x, y, z], quat, globalScaling=spec.scale, physicsClientId=c)
            if len(spec.position) == 2:  # rest it on the table: lift its lowest point to z = 0
                low = pb.getAABB(body, -1, physicsClientId=c)[0][2]
                pb.resetBasePositionAndOrientation(body, [x, y, z - low + 1e-3], quat, physicsClientId=c)
        else:
            z = spec.position[2] if len(spec.position) == 3 else spec.rest_height()
            if spec.shape == "box":
                geom = dict(shapeType=pb.GEOM_BOX, halfExtents=[s / 2 for s in spec.size])
                vis = dict(geom)
            elif spec.shape == "cylinder":
                geom = dict(shapeType=pb.GEOM_CYLINDER, radius=spec.size[0] / 2, height=spec.size[1])
                vis = dict(shapeType=pb.GEOM_CYLINDER, radius=spec.size[0] / 2, length=spec.size[1])
            elif spec.shape == "capsule":  # PyBullet's height is the straight part between the caps
                geom = dict(shapeType=pb.GEOM_CAPSULE, radius=spec.size[0] / 2, height=spec.size[1] - spec.size[0])
                vis = dict(shapeType=pb.GEOM_CAPSULE, radius=spec.size[0] / 2, length=spec.size[1] - spec.size[0])
            else:
                geom = dict(shapeType=pb.GEOM_SPHERE, radius=spec.size[0] / 2)
                vis = dict(geom)
            shape = pb.createCollisionShape(physicsClientId=c, **geom)
            visual = pb.createVisualShape(rgbaColor=spec.rgba, physicsClientId=c, **vis)
            body = pb.createMultiBody(spec.mass, shape, visual, [x, y, z], quat, physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=spec.friction, physicsClientId=c)
        if spec.shape == "urdf":
            pb.changeVisualShape(body, -1, rgbaColor=spec.rgba, physicsClientId=c)
        obj = SceneObject(spec=spec, body=body, index=self._next_index)
        self._next_index += 1
        self.objects.append(obj)
        return obj

    def load_objects(self, specs: list[ObjectSpec], settle: bool = True) -> None:
        """Replace the scene's objects by `specs`, let them settle, drop any that fell off."""
        self._build_static()
        for spec in specs:
            self.add_object(spec)
        if settle:
            self.settle()
        self.remove_fallen()

    def sample_scene(self, rng: np.random.Generator) -> list[ObjectSpec]:
        """Draw and build a scene from the spec (or its exact objects) as its layout family asks;
        returns the specs as placed (a packed scene leaves out objects it found no room for)."""
        ws = self.spec.workspace
        specs = list(self.spec.exact_objects) or sample_objects(self.spec.objects, rng, (ws.x, ws.y),
                                                               ws.drop_height)
        layout = self.spec.layout
        return FAMILIES[layout.family].build(self, specs, rng, layout.settings)

    def settle(self) -> int:
        """Step until every object is at rest (or the step budget runs out); returns steps."""
        physics = self.spec.physics
        for step in range(0, physics.settle_steps, 24):
            self.step(24)
            if self.max_object_speed() < physics.settle_speed:
                return step + 24
        return physics.settle_steps

    # --- queries ----------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.gripper.before_step()
            pb.stepSimulation(physicsClientId=self.client)

    def object_poses(self) -> np.ndarray:
        """N x 7 array of object positions (m) and quaternions (x, y, z, w)."""
        poses = [sum(pb.getBasePositionAndOrientation(o.body, physicsClientId=self.client), ())
                 for o in self.objects]
        return np.array(poses, dtype=float).reshape(-1, 7)

    def max_object_speed(self, angular: bool = True) -> float:
        """Fastest object: linear speed (m/s), or the larger of it and the angular (rad/s)."""
        speeds = [max(np.linalg.norm(v), np.linalg.norm(w) if angular else 0.0) for o in self.objects
                  for v, w in [pb.getBaseVelocity(o.body, physicsClientId=self.client)]]
        return float(max(speeds, default=0.0))

    def on_table(self, obj: SceneObject) -> bool:
        (x, y, z), _ = pb.getBasePositionAndOrientation(obj.body, physicsClientId=self.client)
        return abs(x) < TABLE_SIZE[0] / 2 and abs(y) < TABLE_SIZE[1] / 2 and z > -0.02

    def remove_fallen(self) -> list[SceneObject]:
        """Remove objects that are no longer on the table."""
        fallen = [o for o in self.objects if not self.on_table(o)]
        for obj in fallen:
            self.remove_object(obj)
        return fallen

    def remove_object(self, obj: SceneObject) -> None:
        pb.removeBody(obj.body, physicsClientId=self.client)
        self.objects.remove(obj)

    def take_back(self, obj: SceneObject) -> None:
        """Remove the object added last as if it had never been added (its index is reused):
        a placement that was tried and refused leaves no gap in the scene's object indices."""
        if not self.objects or self.objects[-1] is not obj or obj.index != self._next_index - 1:
            raise ValueError(f"take_back: {obj.spec.label!r} is not the object added last")
        self.remove_object(obj)
        self._next_index -= 1

    def object_by_body(self, body: int) -> SceneObject | None:
        return next((o for o in self.objects if o.body == body), None)

    # --- state and sensing ------------------------------------------------------------------
    def save(self) -> int:
        """Snapshot the whole simulation (~6 ms) for many grasps from one settled scene."""
        return pb.saveState(physicsClientId=self.client)

    def restore(self, state: int, fresh_contacts: bool = False) -> None:
        """Back to a snapshot. `restoreState` keeps the contact manifolds the last steps left,
        whose cached impulses warm-start the solver, so an attempt from a snapshot depends on
        the attempt before it; `fresh_contacts` drops them (every collision object out of the
        broadphase and back), making what follows a function of the snapshot alone, or nearly:
        119 of 120 replays repeat to the bit, against 64 without (experiments/results/fast_protocol)."""
        pb.restoreState(stateId=state, physicsClientId=self.client)
        if fresh_contacts:
            c = self.client
            for body in (self.table, self.floor, self.gripper.body, *(o.body for o in self.objects)):
                for link in range(-1, pb.getNumJoints(body, physicsClientId=c)):
                    static = pb.getDynamicsInfo(body, link, physicsClientId=c)[0] == 0
                    # Bullet's own defaults: static links (group 2) do not meet each other.
                    group, mask = (2, -1 ^ 2) if static else (1, -1)
                    pb.setCollisionFilterGroupMask(body, link, group, mask, physicsClientId=c)

    def discard(self, state: int) -> None:
        pb.removeState(state, physicsClientId=self.client)

    def render(self, rng: np.random.Generator | None = None, camera: CameraSpec | None = None) -> RGBD:
        """A head-camera frame with the gripper parked out of view; `rng` adds sensor noise."""
        return self.renderer.render(camera or self.spec.camera, rng)

    def render_wrist(self, camera: CameraSpec | None = None, rng: np.random.Generator | None = None) -> RGBD:
        """A frame from a camera on the palm looking along the approach axis, between the
        fingers; `camera` gives size and optics (its eye/target are ignored)."""
        pos, quat = self.gripper.base_pose()
        rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
        eye = pos + rot[:, 0] * (self.gripper.spec.palm_size[0] / 2 + 1e-3)
        view = pb.computeViewMatrix(eye, eye + rot[:, 0], rot[:, 2])
        camera = camera or CameraSpec(width=160, height=120, fov_vertical=60.0, near=0.01, far=1.0)
        return self.renderer.render(camera, rng, view_matrix=view)
