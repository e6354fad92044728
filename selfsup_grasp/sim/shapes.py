"""The geometry PyBullet really collides with, as meshes, for labellers that need full shape.

PyBullet builds a moving body's mesh collision shape from its .obj file as one convex hull per
object ('o'/'g' group) of the file (Bullet's URDF importer, `createConvexHullFromShapes`), at
the mesh scale times the URDF's global scaling; `random_urdfs` files are such groups (VHACD
parts). Primitives are exact. Parts are returned in the body's base (inertial) frame, the
frame `World.object_poses` reports. `tests/test_s4g_labels.py` checks these meshes against
PyBullet's own ray casts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as pb
import trimesh

from selfsup_grasp.core.geometry import pose_matrix
from selfsup_grasp.sim.scene import SceneObject, World


def collision_parts(world: World, obj: SceneObject) -> list[trimesh.Trimesh]:
    """Convex parts (meshes, body frame) of an object's collision shape, as the simulator sees it."""
    parts = []
    for shape in pb.getCollisionShapeData(obj.body, -1, physicsClientId=world.client):
        geometry, dims, filename, local_pos, local_quat = shape[2], shape[3], shape[4], shape[5], shape[6]
        if geometry == pb.GEOM_MESH:
            meshes = [trimesh.convex.convex_hull(v * np.asarray(dims)) for v in obj_groups(Path(filename.decode()))]
        elif geometry == pb.GEOM_BOX:
            meshes = [trimesh.creation.box(extents=dims)]
        elif geometry == pb.GEOM_CYLINDER:
            meshes = [trimesh.creation.cylinder(radius=dims[1], height=dims[0], sections=48)]
        elif geometry == pb.GEOM_CAPSULE:  # dims: (the straight part's length, radius), as trimesh's
            meshes = [trimesh.creation.capsule(height=dims[0], radius=dims[1], count=[24, 24])]
        elif geometry == pb.GEOM_SPHERE:
            meshes = [trimesh.creation.icosphere(subdivisions=3, radius=dims[0])]
        else:
            raise ValueError(f"object {obj.spec.label!r}: collision geometry type {geometry} is not supported")
        for mesh in meshes:
            mesh.apply_transform(pose_matrix(local_pos, local_quat))
        parts.extend(meshes)
    return parts


def obj_groups(path: Path) -> list[np.ndarray]:
    """Vertices used by each object/group of a Wavefront .obj, as the Bullet importer splits it."""
    vertices, groups, current = [], [], None
    with open(path) as handle:
        for line in handle:
            head = line[:2]
            if head == "v ":
                vertices.append([float(v) for v in line.split()[1:4]])
            elif head in ("o ", "g "):
                current = None
            elif head == "f ":
                if current is None:
                    current = []
                    groups.append(current)
                current.extend(int(tok.split("/")[0]) for tok in line.split()[1:])
    if not groups:
        raise ValueError(f"{path}: no faces")
    table = np.array(vertices)
    n = len(table)
    return [table[np.unique([i - 1 if i > 0 else n + i for i in g])] for g in groups]
