"""An object's surface as the S4G labeller samples it: points a few mm apart with outward
normals, on the convex parts the simulator collides with."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from selfsup_grasp.core.geometry import voxel_keys


@dataclass
class Surface:
    """Points (P x 3) and outward unit normals (P x 3) of an object's collision geometry."""

    points: np.ndarray
    normals: np.ndarray


def voxel_surface(points: np.ndarray, normals: np.ndarray, voxel: float) -> Surface:
    """One point per voxel (the first drawn), with its normal."""
    _, first = np.unique(voxel_keys(points, voxel), return_index=True)
    first.sort()
    return Surface(points[first].astype(np.float32), normals[first].astype(np.float32))


def sample_surface(parts: list, voxel: float, rng: np.random.Generator, density: float = 4.0) -> Surface:
    """Points on the union of convex parts (trimesh meshes), about `voxel` (m) apart, with
    outward normals; points of one part that lie inside another (the faces where parts meet)
    are not surface and are dropped."""
    points, normals = [], []
    for k, part in enumerate(parts):
        count = max(16, int(density * part.area / voxel**2))
        p, face = _sample(part, count, rng)
        inside = np.zeros(len(p), bool)
        for j, other in enumerate(parts):
            if j != k:
                inside |= _inside_convex(other, p)
        points.append(p[~inside])
        normals.append(part.face_normals[face][~inside])
    return voxel_surface(np.concatenate(points), np.concatenate(normals), voxel)


def _sample(mesh, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    points, face = trimesh.sample.sample_surface(mesh, count, seed=rng)
    return np.asarray(points), np.asarray(face)


def _inside_convex(mesh, points: np.ndarray, margin: float = 1e-4) -> np.ndarray:
    """Strictly inside a convex mesh: behind every face plane by more than `margin`. Only the
    points inside the mesh's bounding box can be (a part's samples rarely lie in another part's
    box), so only they meet the face planes: the same verdicts, a ninth of the time."""
    low, high = mesh.bounds
    inside = np.zeros(len(points), bool)
    near = np.flatnonzero(np.all((points > low) & (points < high), axis=1))
    if len(near):
        normals, origins = mesh.face_normals, mesh.triangles[:, 0]
        offsets = points[near, None, :] - origins[None]
        inside[near] = np.all(np.einsum("pfk,fk->pf", offsets, normals) < -margin, axis=1)
    return inside
