"""The scene families, registered like learners: how a scene's objects come to rest, each with
its own settings (`[layout] family = "pile"` and its keys). Ours: drop (dropped loosely over the
workspace); VGN / GIGA's: pile (dropped into a box of walls that is then taken away, so the
objects heap and lean) and packed (stood upright, close together). A new family is a settings
dataclass and a build function under `@family(name, Settings)`.

Every draw comes from the scene's rng, after the objects were drawn, so a seed gives one scene.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pybullet as pb

from selfsup_grasp.sim.objects import ObjectSpec, rest_normal

World = Any
"""`sim.scene.World`, which builds its scenes through these families (so not imported here)."""

WALL_THICKNESS = 0.01

Build = Callable[[World, list[ObjectSpec], np.random.Generator, Any], list[ObjectSpec]]


@dataclass(frozen=True)
class Family:
    settings: type
    """Its `[layout]` keys beside `family`, a dataclass."""
    build: Build
    """(world, the drawn objects, the scene's rng, its settings) -> the objects as placed."""


FAMILIES: dict[str, Family] = {}


def family(name: str, settings: type) -> Callable[[Build], Build]:
    """Register a layout family under `name`, with its settings class."""
    def register(build: Build) -> Build:
        if name in FAMILIES:
            raise ValueError(f"layout family {name!r} is registered already")
        FAMILIES[name] = Family(settings, build)
        return build
    return register


@dataclass(frozen=True)
class DropSettings:
    """drop: no settings of its own (the workspace's drop height and area)."""


@dataclass(frozen=True)
class PileSettings:
    box_size: float = 0.16
    """Inner side of the square box of walls (m), centred on the workspace."""
    drop_area: float = 0.1
    """Side of the square (m, centred) objects are dropped over: VGN drops them over the middle
    third of its 30 cm workspace, so they heap."""
    wall_height: float = 0.12

    def __post_init__(self) -> None:
        if not 0 < self.drop_area <= self.box_size:
            raise ValueError(f"layout drop_area must be in (0, box_size], got {self.drop_area}")
        if self.box_size <= 0 or self.wall_height <= 0:
            raise ValueError("layout box_size and wall_height must be > 0")


@dataclass(frozen=True)
class PackedSettings:
    placement_tries: int = 12
    """Poses tried per object before it is left out (VGN's 12)."""
    packed_margin: float = 0.03
    """How far inside the workspace edges objects are stood (m)."""

    def __post_init__(self) -> None:
        if self.placement_tries <= 0 or self.packed_margin < 0:
            raise ValueError("layout placement_tries must be > 0, packed_margin >= 0")


@family("drop", DropSettings)
def drop(world: World, specs: list[ObjectSpec], rng: np.random.Generator, settings: DropSettings) -> list[ObjectSpec]:
    """Drop the drawn objects where they were drawn and let them settle."""
    world.load_objects(specs)
    return specs


@family("pile", PileSettings)
def pile(world: World, specs: list[ObjectSpec], rng: np.random.Generator, layout: PileSettings) -> list[ObjectSpec]:
    """Drop the objects in random poses over the middle of the box, settle, remove the walls,
    settle again; returns the specs of the objects left (as dropped)."""
    ws = world.spec.workspace
    cx, cy = (ws.x[0] + ws.x[1]) / 2, (ws.y[0] + ws.y[1]) / 2
    inner = layout.drop_area / 2
    world.load_objects([], settle=False)
    walls = _walls(world.client, cx, cy, layout.box_size, layout.wall_height)
    for spec in specs:
        x, y = cx + rng.uniform(-inner, inner), cy + rng.uniform(-inner, inner)
        roll, pitch = rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi / 2, math.pi / 2)
        z = spec.position[2] if len(spec.position) == 3 else world.spec.workspace.drop_height
        world.add_object(replace(spec, position=(float(x), float(y), float(z)), roll=float(roll), pitch=float(pitch)))
    world.settle()
    for wall in walls:
        pb.removeBody(wall, physicsClientId=world.client)
    world.settle()
    _remove_out_of_reach(world)
    return [o.spec for o in world.objects]


@family("packed", PackedSettings)
def packed(world: World, specs: list[ObjectSpec], rng: np.random.Generator,
           layout: PackedSettings) -> list[ObjectSpec]:
    """Stand each object upright at a random place and yaw, trying up to `placement_tries`
    poses for one that touches no object placed before (else it is left out); then settle."""
    ws = world.spec.workspace
    (x0, x1), (y0, y1) = ws.x, ws.y
    m = layout.packed_margin
    world.load_objects([], settle=False)
    for spec in specs:
        roll, pitch = upright(spec)
        for _ in range(layout.placement_tries):
            x, y = rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m)
            yaw = rng.uniform(-math.pi, math.pi)
            pose = replace(spec, position=(float(x), float(y)), roll=roll, pitch=pitch, yaw=float(yaw))
            obj = world.add_object(pose)
            if not any(pb.getClosestPoints(obj.body, other.body, 0.0, physicsClientId=world.client)
                       for other in world.objects if other is not obj):
                break
            world.take_back(obj)
    world.settle()
    _remove_out_of_reach(world)
    return [o.spec for o in world.objects]


def _remove_out_of_reach(world: World) -> None:
    """As VGN does once a scene has settled: what rolled off the table or out of the reach is
    taken away, so a round starts with graspable objects only (it may start with fewer)."""
    world.remove_fallen()
    (x0, x1), (y0, y1) = world.spec.reach_bounds
    for obj, (x, y) in zip(list(world.objects), world.object_poses()[:, :2]):  # poses read once
        if not (x0 < x < x1 and y0 < y < y1):
            world.remove_object(obj)


def upright(spec: ObjectSpec) -> tuple[float, float]:
    """(roll, pitch) of an object's standing pose: a primitive as its size gives it (height along
    z), a mesh on the hull facet it rests on most stably (`rest_normal` turned to point down).
    Measured: 60 % of random_urdfs meshes stood on their longest extent toppled, and blobby ones
    laid on their broadest side rocked over 10 degrees as often."""
    if spec.shape != "urdf":
        return 0.0, 0.0
    n = np.array(rest_normal(spec.urdf))
    down = np.array([0.0, 0.0, -1.0])
    axis, cos = np.cross(n, down), float(np.dot(n, down))
    if np.linalg.norm(axis) < 1e-9:
        quaternion = (0.0, 0.0, 0.0, 1.0) if cos > 0 else (1.0, 0.0, 0.0, 0.0)
    else:
        angle = math.atan2(float(np.linalg.norm(axis)), cos)
        quaternion = pb.getQuaternionFromAxisAngle((axis / np.linalg.norm(axis)).tolist(), angle)
    roll, pitch, _ = pb.getEulerFromQuaternion(quaternion)  # the yaw is drawn afterwards
    return float(roll), float(pitch)


def tilt_degrees(quaternion: np.ndarray, spec: ObjectSpec) -> float:
    """How far an object's standing axis leans from vertical (degrees), for the object as placed
    by `packed`: the body axis that `upright` turned to z."""
    rotation = np.array(pb.getMatrixFromQuaternion(quaternion)).reshape(3, 3)
    stand = np.array(pb.getMatrixFromQuaternion(pb.getQuaternionFromEuler([*upright(spec), 0.0]))).reshape(3, 3)
    axis = rotation @ stand.T @ np.array([0.0, 0.0, 1.0])
    return float(np.degrees(np.arccos(np.clip(axis[2], -1.0, 1.0))))


def _walls(client: int, cx: float, cy: float, side: float, height: float) -> list[int]:
    """Four static walls around the square of `side` (inner) centred on (cx, cy)."""
    half, t = side / 2, WALL_THICKNESS
    walls = []
    for dx, dy, ex, ey in ((half + t / 2, 0, t / 2, half + t), (-half - t / 2, 0, t / 2, half + t),
                           (0, half + t / 2, half + t, t / 2), (0, -half - t / 2, half + t, t / 2)):
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[ex, ey, height / 2], physicsClientId=client)
        walls.append(pb.createMultiBody(0, shape, -1, [cx + dx, cy + dy, height / 2], physicsClientId=client))
    return walls

