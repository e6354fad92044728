"""Objects on the table: exact specs, the random_urdfs train/novel split, scene sampling."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
import pybullet_data

from selfsup_grasp.core.config import added

Shape = Literal["box", "cylinder", "capsule", "sphere", "urdf"]
Primitive = Literal["box", "cylinder", "capsule", "sphere"]
Split = Literal["train", "test"]

RANDOM_URDFS = Path(pybullet_data.getDataPath()) / "random_urdfs"
RANDOM_URDF_COUNT = 1000


def random_urdf_ids(split: Split) -> list[int]:
    """Ids of `pybullet_data/random_urdfs` in a split: ids ending in 0 are the novel test set
    (as in PyBullet's Kuka diverse-object env), the other 900 are for training."""
    return [i for i in range(RANDOM_URDF_COUNT) if (i % 10 == 0) == (split == "test")]


def random_urdf_path(object_id: int) -> Path:
    return RANDOM_URDFS / f"{object_id:03d}" / f"{object_id:03d}.urdf"


@dataclass(frozen=True)
class ObjectSpec:
    """One object, given exactly. Sizes in metres, angles in radians, mass in kg.

    `size`: box (x, y, z) full extents; cylinder and capsule (diameter, height: a capsule's
    height includes its caps); sphere (diameter,).
    `position`: (x, y) rests the object on the table; (x, y, z) places its centre at z.
    """

    shape: Shape
    size: tuple[float, ...] = ()
    position: tuple[float, ...] = (0.0, 0.0)
    yaw: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    mass: float = 0.1
    friction: float = 0.8
    urdf: str | None = None
    """URDF path, for shape = "urdf"."""
    scale: float = 1.0
    """Global scaling of a URDF."""
    rgba: tuple[float, float, float, float] = (0.8, 0.2, 0.2, 1.0)
    name: str = ""
    """A stable name for records (e.g. 'random_urdfs/123'); defaults to the shape."""
    split: str = "custom"
    """'train', 'test' or 'custom': which object set this came from."""

    def __post_init__(self) -> None:
        expected = {"box": 3, "cylinder": 2, "capsule": 2, "sphere": 1}.get(self.shape)
        if expected is not None:
            if len(self.size) != expected:
                raise ValueError(f"a {self.shape} needs size of {expected} values, got {list(self.size)}")
            if min(self.size) <= 0:
                raise ValueError(f"object size must be positive, got {list(self.size)}")
            if self.shape == "capsule" and self.size[1] <= self.size[0]:
                raise ValueError(f"a capsule's height must exceed its diameter, got {list(self.size)}")
        elif self.urdf is None:
            raise ValueError("a 'urdf' object needs a 'urdf' path")
        if len(self.position) not in (2, 3):
            raise ValueError(f"position must be (x, y) or (x, y, z), got {list(self.position)}")
        if self.mass <= 0 or self.friction < 0 or self.scale <= 0:
            raise ValueError(f"mass and scale must be > 0 and friction >= 0, got "
                             f"mass={self.mass} friction={self.friction} scale={self.scale}")
        if not all(math.isfinite(v) for v in (*self.size, *self.position, self.yaw, self.roll, self.pitch)):
            raise ValueError("object size, position and angles must be finite")

    @property
    def label(self) -> str:
        return self.name or (Path(self.urdf).stem if self.shape == "urdf" else self.shape)

    def rest_height(self) -> float | None:
        """Centre height above the table when resting upright, for primitives."""
        if self.shape == "box":
            return self.size[2] / 2
        if self.shape in ("cylinder", "capsule"):
            return self.size[1] / 2
        if self.shape == "sphere":
            return self.size[0] / 2
        return None


@dataclass(frozen=True)
class ObjectSource:
    """Where a scene's objects come from and how many (the `[objects]` table of a scene)."""

    source: Literal["random_urdfs", "primitives", "urdf"] = "random_urdfs"
    split: Split = "train"
    """random_urdfs split: 'train' (900 ids) or 'test' (the 100 novel ids ending in 0)."""
    count: tuple[int, int] = (5, 5)
    """Inclusive range of the number of objects per scene."""
    scale: tuple[float, float] = (0.6, 0.7)
    """Global scale range for URDF objects (random_urdfs are mostly wider than the gripper)."""
    urdf_paths: list[str] = field(default_factory=list)
    """For source = 'urdf': the files to draw from."""
    shapes: list[Primitive] = field(default_factory=lambda: ["box", "cylinder", "sphere"])
    box_min: tuple[float, float, float] = (0.02, 0.04, 0.03)
    box_max: tuple[float, float, float] = (0.07, 0.12, 0.08)
    cylinder_diameter: tuple[float, float] = (0.03, 0.07)
    """Cylinders and capsules."""
    cylinder_height: tuple[float, float] = (0.04, 0.10)
    sphere_diameter: tuple[float, float] = (0.03, 0.07)
    mass: tuple[float, float] = (0.05, 0.3)
    friction: tuple[float, float] = (0.6, 1.0)
    primitives: float = added(0.0)
    """random_urdfs: the share of objects drawn as primitives instead (`shapes`, the size ranges)."""
    fit_width: float | None = added(None)
    """random_urdfs: shrink a mesh below its drawn scale until its middle extent (its width when
    stood on its longest side) is at most this (m): objects the gripper can close on."""

    def __post_init__(self) -> None:
        lo, hi = self.count
        if not 0 <= lo <= hi:
            raise ValueError(f"count must be a range 0 <= min <= max, got {list(self.count)}")
        if not 0.0 <= self.primitives <= 1.0:
            raise ValueError(f"primitives must be a share in [0, 1], got {self.primitives}")
        if self.fit_width is not None and self.fit_width <= 0:
            raise ValueError(f"fit_width must be > 0 (m), got {self.fit_width}")
        if self.source == "urdf" and not self.urdf_paths:
            raise ValueError("source 'urdf' needs a non-empty urdf_paths list")
        for path in self.urdf_paths:
            if not Path(path).is_file():
                raise ValueError(f"urdf_paths: no such file {path!r}")


def _uniform(rng: np.random.Generator, bounds) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def _colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A saturated colour, never close to the light table."""
    hue = rng.uniform(0, 6)
    c = [max(0.0, min(1.0, abs((hue + k) % 6 - 3) - 1)) for k in (0, 4, 2)]
    level = rng.uniform(0.35, 0.85)
    return (c[0] * level, c[1] * level, c[2] * level, 1.0)


def sample_objects(source: ObjectSource, rng: np.random.Generator,
                   xy_bounds: tuple[tuple[float, float], tuple[float, float]],
                   drop_height: float) -> list[ObjectSpec]:
    """Draw a scene's objects, each dropped at a random pose above the workspace."""
    count = int(rng.integers(source.count[0], source.count[1] + 1))
    (x0, x1), (y0, y1) = xy_bounds
    objects = []
    for k in range(count):
        pose = dict(position=(float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), drop_height + 0.05 * k),
                    yaw=float(rng.uniform(-math.pi, math.pi)))
        if source.source == "primitives" or (source.source == "random_urdfs" and source.primitives > 0
                                              and rng.random() < source.primitives):
            objects.append(_primitive(source, rng, pose))
            continue
        if source.source == "random_urdfs":
            ids = random_urdf_ids(source.split)
            object_id = ids[int(rng.integers(len(ids)))]
            while len(mesh_vertices(str(random_urdf_path(object_id)))) < 4:  # 168: every vertex NaN
                object_id = ids[int(rng.integers(len(ids)))]
            urdf, name, split = str(random_urdf_path(object_id)), f"random_urdfs/{object_id:03d}", source.split
            scale = _uniform(rng, source.scale)
            if source.fit_width is not None:
                scale = min(scale, source.fit_width / sorted(urdf_extents(urdf))[1])
        else:
            urdf = source.urdf_paths[int(rng.integers(len(source.urdf_paths)))]
            name, split, scale = Path(urdf).stem, "custom", _uniform(rng, source.scale)
        objects.append(ObjectSpec(shape="urdf", urdf=urdf, scale=scale, name=name,
                                  split=split, roll=float(rng.uniform(-math.pi, math.pi)),
                                  pitch=float(rng.uniform(-math.pi / 2, math.pi / 2)),
                                  friction=_uniform(rng, source.friction), rgba=_colour(rng), **pose))
    return objects


def _primitive(source: ObjectSource, rng: np.random.Generator, pose: dict) -> ObjectSpec:
    shape = source.shapes[int(rng.integers(len(source.shapes)))]
    if shape == "box":
        size = tuple(float(rng.uniform(lo, hi)) for lo, hi in zip(source.box_min, source.box_max))
    elif shape == "cylinder":
        size = (_uniform(rng, source.cylinder_diameter), _uniform(rng, source.cylinder_height))
    elif shape == "capsule":
        diameter = _uniform(rng, source.cylinder_diameter)
        size = (diameter, max(_uniform(rng, source.cylinder_height), 1.2 * diameter))
    else:
        size = (_uniform(rng, source.sphere_diameter),)
    return ObjectSpec(shape=shape, size=size, mass=_uniform(rng, source.mass), friction=_uniform(rng, source.friction),
                      rgba=_colour(rng), split="custom", **pose)


@lru_cache(maxsize=None)
def mesh_vertices(urdf: str) -> np.ndarray:
    """The collision mesh's vertices (N x 3, m) of a one-mesh URDF at global scale 1 (the OBJ's
    vertices times the mesh scale the URDF gives), read from the files: sizing an object needs
    no simulator. Non-finite vertices (random_urdfs/168 has some) are left out."""
    folder = Path(urdf).parent
    match = re.search(r'<collision>.*?<mesh filename="([^"]+)"(?:\s+scale="([^"]+)")?', Path(urdf).read_text(), re.S)
    if match is None:
        raise ValueError(f"{urdf}: no collision mesh to size")
    scale = np.array([float(v) for v in match.group(2).split()]) if match.group(2) else np.ones(3)
    vertices = np.array([line.split()[1:4] for line in (folder / match.group(1)).read_text().splitlines()
                         if line.startswith("v ")], float)
    return vertices[np.all(np.isfinite(vertices), axis=1)] * scale


def urdf_extents(urdf: str) -> tuple[float, float, float]:
    """Full extents (x, y, z, m) of a one-mesh URDF at global scale 1."""
    vertices = mesh_vertices(urdf)
    return tuple(float(v) for v in vertices.max(0) - vertices.min(0))


@lru_cache(maxsize=None)
def rest_normal(urdf: str) -> tuple[float, float, float]:
    """The outward normal (body frame) of the convex-hull facet a mesh rests on most stably: the
    facet plane nearest its centre of mass (the link origin, where these URDFs put it); the
    centre's foot on that plane lies inside the facet, so the object stands on it."""
    from scipy.spatial import ConvexHull

    equations = ConvexHull(mesh_vertices(urdf)).equations  # n . x + d <= 0 inside
    distance = -equations[:, 3]
    inside = distance > 0
    k = int(np.argmin(np.where(inside, distance, np.inf))) if inside.any() else int(np.argmax(distance))
    return tuple(float(v) for v in equations[k, :3])
