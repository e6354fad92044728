"""S4G's training data: label sets on the net's voxel grid, each scene's rows for an epoch
(a fixed sample and its indices, redrawn only for scenes larger than the net), and batches
turned about the vertical with their labels."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.learners.s4g import streams
from selfsup_grasp.learners.s4g.label_store import LabelStore
from selfsup_grasp.learners.s4g.net import (
    PRESETS,
    CloudIndices,
    batch_indices,
    cloud_indices,
    input_rows,
    view_normals,
    voxel_cloud,
)


@dataclass
class SceneLabels:
    """One labelled scene on the net's voxel grid: points (V x 3) and their labels."""

    points: np.ndarray
    classes: np.ndarray
    scores: np.ndarray
    rotations: np.ndarray
    """V x K x 3 x 3: each point's K choices of frame (the target first; K = 1 for label sets
    made with one)."""
    offsets: np.ndarray
    """V x K x 3."""
    normals: np.ndarray
    """The view's surface normals at the points (`view_normals`)."""
    weights: np.ndarray | None = None
    """Per-point loss weights where physical trials set them (0: unlabelled); None: all 1."""


@dataclass
class CloudSamples:
    """Every scene's voxel cloud and labels, and the rows the net sees this epoch: a scene with
    more voxels than the net's points gets a new subset each epoch (`draw`), the others keep
    all their points (and their indices, computed once)."""

    scenes: list[SceneLabels]
    preset: str
    label_identity: dict
    rows: list[np.ndarray] = field(default_factory=list)
    distinct: list[int] = field(default_factory=list)
    indices: list[CloudIndices] = field(default_factory=list)
    index_seconds: float = 0.0
    """CPU time spent on sampling and grouping indices (all draws)."""
    sources: list[tuple[int, int]] = field(default_factory=list)
    """(label folder, scene index) of each scene."""

    def __len__(self) -> int:
        return len(self.scenes)

    def draw(self, rng: np.random.Generator | None) -> None:
        """This epoch's rows of every scene: with `rng` None the first draw (kept for
        evaluation), with an epoch's `rng` a new subset of every scene larger than the net."""
        p = PRESETS[self.preset]
        start = time.perf_counter()
        first = not self.rows
        for k, scene in enumerate(self.scenes):
            if not first and len(scene.points) <= p.points:
                continue
            rows, distinct = input_rows(len(scene.points), p, rng or streams.S4G_POINTS.rng(0, k))
            drawn = (rows, distinct, cloud_indices(scene.points[rows], p, distinct))
            if first:
                self.rows.append(drawn[0]), self.distinct.append(drawn[1]), self.indices.append(drawn[2])
            else:
                self.rows[k], self.distinct[k], self.indices[k] = drawn
        self.index_seconds += time.perf_counter() - start

    @property
    def positive_share(self) -> float:
        return float(np.mean(np.concatenate([s.classes > 0 for s in self.scenes])))


def scene_labels(arrays: dict[str, np.ndarray], voxel: float, choices: int | None = None) -> SceneLabels:
    """A stored scene's view labels moved onto the voxel grid: each voxel takes the label of its
    viewed point nearest the voxel's mean, the grasp centre kept where the label put it; each
    point keeps its first `choices` frames (None: all)."""
    cloud = voxel_cloud(arrays["view_points"], voxel)
    src = cloud.source
    if "rotation_choices" in arrays:  # the target as stored exactly, its alternatives in float16
        rotations = arrays["rotation_choices"][src][:, :choices].astype(np.float32)
        offsets = arrays["offset_choices"][src][:, :choices].astype(np.float32)
        rotations[:, 0], offsets[:, 0] = arrays["rotations"][src], arrays["offsets"][src]
    else:
        rotations, offsets = arrays["rotations"][src][:, None], arrays["offsets"][src][:, None]
    centres = arrays["view_points"][src][:, None] + offsets.astype(np.float32)
    return SceneLabels(cloud.points, arrays["classes"][src].astype(np.int64), arrays["scores"][src].astype(np.float32),
                       rotations.astype(np.float32), (centres - cloud.points[:, None]).astype(np.float32),
                       view_normals(cloud.points))


def load_clouds(folders: list[str] | tuple[str, ...], preset: str, limit: int | None = None,
                choices: int | None = None) -> CloudSamples:
    """The scenes of label sets on the preset's voxel grid, with their first draw of rows; each
    point keeps its first `choices` frames (None: all the set keeps)."""
    p = PRESETS[preset]
    scenes, identity, sources = [], None, []
    for f, folder in enumerate(folders):
        with LabelStore.open(folder, readonly=True) as store:
            mine = store.identity
            if identity is not None and _labeller(mine) != _labeller(identity):
                raise ConfigError(f"{folder}: labels made with another labeller config than {folders[0]} "
                                  f"({mine['name']!r} vs {identity['name']!r}); train on one kind of label")
            identity = identity or mine
            for k in store.scene_indices()[:limit]:
                a = store.scene(k).arrays
                if len(a["view_points"]):
                    scenes.append(scene_labels(a, p.voxel, choices))
                    sources.append((f, k))
    if not scenes:
        raise ConfigError(f"no labelled scenes in {', '.join(folders)}")
    samples = CloudSamples(scenes, preset, identity, sources=sources)
    samples.draw(None)
    return samples


def _labeller(identity: dict) -> dict:
    return identity.get("labels", {})


def rotate_about_z(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((len(angle), 3, 3), np.float32)
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1
    return out


def make_batch(samples: CloudSamples, pick: np.ndarray, rng: np.random.Generator | None):
    """Tensors of a batch (points, indices, labels, which rows are real, not repeats, and the
    normals); with `rng`, each cloud turned about the vertical (labels and normals with it).
    The batch is as wide as its largest cloud: the repeats beyond it, which change no feature
    (`cloud_indices`), are left out."""
    width = max(samples.distinct[i] for i in pick)
    rows = [samples.rows[i][:width] for i in pick]
    scenes = [samples.scenes[i] for i in pick]
    xyz, rotations, offsets, classes, scores, normals = (
        np.stack([getattr(s, name)[r] for s, r in zip(scenes, rows)])
        for name in ("points", "rotations", "offsets", "classes", "scores", "normals"))
    weights = None if scenes[0].weights is None else torch.from_numpy(np.stack([s.weights[r] for s, r in
                                                                               zip(scenes, rows)]))
    real = np.arange(width)[None, :] < np.array([samples.distinct[i] for i in pick])[:, None]
    if rng is not None:
        turn = rotate_about_z(rng.uniform(-math.pi, math.pi, len(pick)))
        xyz = xyz @ turn.transpose(0, 2, 1)
        offsets = offsets @ turn[:, None].transpose(0, 1, 3, 2)
        rotations = turn[:, None, None] @ rotations
        normals = normals @ turn.transpose(0, 2, 1)
    idx = batch_indices([samples.indices[i] for i in pick])
    idx["up_index"][0], idx["up_weight"][0] = idx["up_index"][0][:, :width], idx["up_weight"][0][:, :width]
    t = torch.from_numpy
    return (t(np.ascontiguousarray(xyz, np.float32)), idx, t(classes), t(scores),
            t(np.ascontiguousarray(rotations, np.float32)), t(np.ascontiguousarray(offsets, np.float32)), t(real),
            t(np.ascontiguousarray(normals, np.float32)), weights)
