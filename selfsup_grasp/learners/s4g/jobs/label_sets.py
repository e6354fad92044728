"""S4G label sets: settle a scene, label it analytically from its complete geometry, store it.

A scene's draws come from (seed, scene index) alone (`pipeline.trials.settle_scene`, the
campaigns' own scene stream), and an object's surface sample from its identity alone (name,
scale, a primitive's size), so a label set is the same for any worker count and however often
it was killed and resumed.
Workers compute; the driver alone writes the store.
"""

from __future__ import annotations

import copy
import json
import math
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from selfsup_grasp.core.config import to_dict
from selfsup_grasp.core.geometry import pose_matrix
from selfsup_grasp.core.grasps import approach_tilt_deg
from selfsup_grasp.core.resources import load_experiment
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.learners.s4g import streams
from selfsup_grasp.learners.s4g.label_store import LabelledScene, LabelStore
from selfsup_grasp.learners.s4g.labels import (
    REJECTS,
    LabelSettings,
    ObjectGrasps,
    SceneFrames,
    Surface,
    ViewLabels,
    judge_grasp,
    object_grasps,
    scene_frames,
    view_labels,
)
from selfsup_grasp.learners.s4g.surface import sample_surface
from selfsup_grasp.perception.depth import view_cloud
from selfsup_grasp.pipeline.scene_jobs import run_scene_job, run_tasks
from selfsup_grasp.pipeline.trials import settle_scene
from selfsup_grasp.pipeline.workers import Pool
from selfsup_grasp.sim.objects import ObjectSpec
from selfsup_grasp.sim.scene import SceneSpec, World
from selfsup_grasp.sim.shapes import collision_parts

NEAR_VERTICAL = math.radians(15)
"""An approach within this of straight down is 'near vertical' (S4G: 63.38% of objects)."""


@dataclass(frozen=True)
class ViewSettings:
    """Which viewed points a label set (and the S4G policy) keeps: what stands on the table."""

    min_height: float = 0.01
    max_height: float = 0.3


@dataclass(frozen=True)
class LabelSetSpec:
    """A label set (`experiments/s4g/*.toml`): scenes, seed and the labeller's constants."""

    name: str = "s4g_labels"
    scene: str = "random_train5"
    scenes: int = 1000
    seed: int = 0
    kept_rejects: int = 256
    """Rejected candidate frames kept per scene (with why), for the analytic-vs-physical table."""
    labels: LabelSettings = field(default_factory=LabelSettings)
    view: ViewSettings = field(default_factory=ViewSettings)

    def __post_init__(self) -> None:
        if self.scenes <= 0:
            raise ValueError(f"scenes must be > 0, got {self.scenes}")

    @classmethod
    def load(cls, path: str | Path) -> "LabelSetSpec":
        return load_experiment(cls, path)

    def scene_spec(self) -> SceneSpec:
        return SceneSpec.load(self.scene)

    def identity(self) -> dict[str, Any]:
        """What makes the labels: everything but the scene count. A scene with
        primitives says that they are known by their size, so that a label set made before
        (every box labelled as its worker's first box) is not resumed by this labeller."""
        out = to_dict(self)
        out.pop("scenes")
        spec = self.scene_spec()
        out["scene"] = to_dict(spec)
        if spec.holds_primitives:
            out["primitives_known_by_size"] = True
        return out


def object_identity(spec: ObjectSpec) -> str:
    """What an object's grasps depend on: its name and scale, and a primitive's size too (the
    boxes, cylinders and capsules of one name come in many sizes)."""
    size = "" if spec.shape == "urdf" else repr(tuple(spec.size))
    return f"{spec.label}{size}@{spec.scale!r}"


def object_key(identity: str) -> int:
    """An object's index in the `S4G_OBJECT` stream: from its identity alone, so every scene
    and worker samples an object alike."""
    return zlib.crc32(identity.encode()) & 0x7FFFFFFF


CACHED_OBJECTS = 256
"""Objects whose grasps and surfaces a labeller keeps, the least recently used let go: a scene
meets its objects several times (labels, verdicts, calibration), and a drawn scale makes most
objects new to the next scene, so an unbounded cache grew by every object a label set met
(+300 MB a worker over 1000 single-object scenes, `bench soak`). What is let go is recomputed
the same from its identity."""


class SceneLabeller:
    """Labels scenes in one process: its own world, and caches of object grasps by identity."""

    def __init__(self, config: LabelSetSpec, world: World | None = None):
        from cachetools import LRUCache

        self.config = config
        self.owns_world = world is None
        self.world = World(config.scene_spec()) if world is None else world
        self.cache: LRUCache[tuple[str, LabelSettings], ObjectGrasps] = LRUCache(CACHED_OBJECTS)
        self.surfaces: LRUCache[tuple[str, float], tuple[Surface, np.random.Generator]] = LRUCache(CACHED_OBJECTS)

    def grasps_of(self, obj, settings: LabelSettings | None = None) -> ObjectGrasps:
        """The object's candidate frames (cached by its identity and every labeller setting):
        its surface from its identity alone, its contact pairs from the same stream, or from
        `settings.sampler_seed`'s."""
        settings = settings or self.config.labels
        identity = object_identity(obj.spec)
        key = (identity, settings)
        if key not in self.cache:
            surface, rng = self.surface_of(obj, settings.voxel)
            if settings.sampler_seed:
                rng = streams.S4G_OBJECT.rng(settings.sampler_seed, object_key(identity))
            self.cache[key] = object_grasps(surface, self.world.gripper.spec, settings, rng)
        return self.cache[key]

    def surface_of(self, obj, voxel: float) -> tuple[Surface, np.random.Generator]:
        """The object's surface sample (cached by its identity and the spacing), and the stream
        it was drawn from as it stands after it (the contact pairs' stream goes on from there)."""
        identity = object_identity(obj.spec)
        if (identity, voxel) not in self.surfaces:
            rng = streams.S4G_OBJECT.rng(0, object_key(identity))
            surface = sample_surface(collision_parts(self.world, obj), voxel, rng)
            self.surfaces[identity, voxel] = surface, rng
        surface, rng = self.surfaces[identity, voxel]
        return surface, copy.deepcopy(rng)

    def complete_surface(self) -> tuple[Surface, np.ndarray]:
        """The complete scene as the world stands now: every object's surface at its pose, and
        the scene index owning each point."""
        points, normals, owners = [], [], []
        for o, p in zip(self.world.objects, self.world.object_poses()):
            pose = pose_matrix(p[:3], p[3:])
            surface, _ = self.surface_of(o, self.config.labels.voxel)
            points.append(surface.points @ pose[:3, :3].T + pose[:3, 3])
            normals.append(surface.normals @ pose[:3, :3].T)
            owners.append(np.full(len(surface.points), o.index))
        if not points:
            return Surface(np.zeros((0, 3)), np.zeros((0, 3))), np.zeros(0, np.int64)
        return Surface(np.concatenate(points), np.concatenate(normals)), np.concatenate(owners)

    def settle(self, scene_index: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """Settle scene `scene_index`: its view cloud, the object owning each viewed point, and
        the objects' poses (4 x 4)."""
        c, world = self.config, self.world
        scene = settle_scene(world, c.seed, scene_index)
        world.discard(scene.state)
        camera = world.spec.camera
        points, pixels = view_cloud(scene.frame.depth, camera.intrinsics, camera.world_from_camera,
                                    world.spec.reach_bounds, c.view.min_height, c.view.max_height)
        index_of_body = {o.body: o.index for o in world.objects}
        owners = np.array([index_of_body.get(int(b), -1) for b in scene.frame.segmentation.ravel()[pixels]], np.int64)
        return points, owners, [pose_matrix(p[:3], p[3:]) for p in world.object_poses()]

    def label(self, points: np.ndarray, owners: np.ndarray, poses: list[np.ndarray],
              settings: LabelSettings | None = None) -> tuple[list, SceneFrames, Surface, ViewLabels]:
        """The settled scene's frames, complete cloud and view labels under `settings`."""
        settings = settings or self.config.labels
        placed = [(o.index, self.grasps_of(o, settings), pose) for o, pose in zip(self.world.objects, poses)]
        frames, complete = scene_frames(placed, points, owners, self.world.gripper.spec, settings,
                                        test_below_table=False)
        return placed, frames, complete, view_labels(frames, complete, points, self.world.gripper.spec, settings)

    def run(self, scene_index: int) -> LabelledScene:
        c, world = self.config, self.world
        start = time.perf_counter()
        points, owners, matrices = self.settle(scene_index)
        camera = world.spec.camera
        poses = world.object_poses()
        placed, frames, complete, labels = self.label(points, owners, matrices)
        complete_owners = np.concatenate([np.full(len(g.surface.points), i) for i, g, _ in placed]) if placed \
            else np.zeros(0, np.int64)
        feasible = np.flatnonzero(frames.score > 0)
        rejected = np.flatnonzero(frames.score <= 0)
        rng = streams.S4G_REJECTS.rng(c.seed, scene_index)
        keep = np.r_[feasible, np.sort(rng.choice(rejected, min(c.kept_rejects, len(rejected)), replace=False))]
        keep = keep.astype(np.int64)
        objects = []
        for (index, grasps, _), obj, pose in zip(placed, world.objects, poses):
            mine = feasible[frames.object_index[feasible] == index]
            down = -frames.rotations[mine, 2, 0]  # approach . (-z)
            objects.append(dict(index=index, name=obj.spec.label, split=obj.spec.split, scale=obj.spec.scale,
                                pose=[float(v) for v in pose], surface_points=len(grasps.surface.points),
                                feasible=int(len(mine)), near_vertical=int(np.sum(down >= math.cos(NEAR_VERTICAL)))))
        arrays = dict(
            view_points=labels.points, view_owners=owners.astype(np.int16), classes=labels.classes.astype(np.int8),
            scores=labels.scores.astype(np.float16), rotations=labels.rotations.astype(np.float32),
            offsets=labels.offsets.astype(np.float32), complete=complete.points.astype(np.float32),
            complete_normals=complete.normals.astype(np.float16),
            complete_owners=complete_owners.astype(np.int16),
            frame_positions=frames.positions[keep].astype(np.float32),
            frame_rotations=frames.rotations[keep].astype(np.float32),
            frame_scores=frames.score[keep].astype(np.float32),
            frame_objects=frames.object_index[keep].astype(np.int16),
            frame_rejects=frames.rejects(keep).astype(np.int8))
        if labels.rotation_choices is not None:
            arrays.update(rotation_choices=labels.rotation_choices.astype(np.float16),
                          offset_choices=labels.offset_choices.astype(np.float16))
        return LabelledScene(scene_index, objects, dict(intrinsics=camera.intrinsics.tolist(),
                                                        extrinsics=camera.world_from_camera.tolist()),
                             arrays, frames=len(frames.score), feasible=len(feasible),
                             seconds=time.perf_counter() - start)

    def complete_frames(self) -> SceneFrames:
        """The labeller's frames on the world as it stands now (the complete scene): what the
        `s4g-oracle` ceiling chooses from."""
        poses = [pose_matrix(p[:3], p[3:]) for p in self.world.object_poses()]
        placed = [(o.index, self.grasps_of(o), pose) for o, pose in zip(self.world.objects, poses)]
        empty = np.zeros((0, 3))
        return scene_frames(placed, empty, np.zeros(0, np.int64), self.world.gripper.spec, self.config.labels)[0]

    def verdict(self, rotation: np.ndarray, position: np.ndarray) -> tuple[str, float]:
        """The labeller's verdict on one grasp (`judge_grasp`) against the complete scene as the
        world stands now: 'feasible' or why not (`REJECTS`), and its score."""
        complete, owners = self.complete_surface()
        if not len(complete.points):
            return "too few points", 0.0
        reject, score = judge_grasp(rotation, position, complete, owners, self.world.gripper.spec,
                                    self.config.labels)
        return REJECTS[reject], score

    def close(self) -> None:
        if self.owns_world:
            self.world.close()


class ReseedLabeller(SceneLabeller):
    """Labels each settled scene twice, the second time with another contact-pair sampler
    seed, and compares the view labels: how much of a label is the sampler's, not the scene's."""

    def run(self, scene_index: int) -> dict[str, np.ndarray]:
        from selfsup_grasp.core.gripper_boxes import rotation_distance

        points, owners, poses = self.settle(scene_index)
        first = self.label(points, owners, poses)[3]
        other = replace(self.config.labels, sampler_seed=self.config.labels.sampler_seed + 1)
        second = self.label(points, owners, poses, other)[3]
        both = (first.classes > 0) & (second.classes > 0)
        target = first.rotations[both].astype(np.float64)
        out = dict(flipped=(first.classes > 0) != (second.classes > 0),
                   rotation_deg=np.degrees(rotation_distance(target, second.rotations[both].astype(np.float64))),
                   centre_mm=1000 * np.linalg.norm(first.offsets[both] - second.offsets[both], axis=1))
        if second.rotation_choices is not None:  # the first target against the nearest of the second's choices
            choices = second.rotation_choices[both].astype(np.float64)
            out["nearest_choice_deg"] = np.degrees(rotation_distance(target[:, None], choices).min(axis=1))
        return out


def label_consistency(config: LabelSetSpec, scenes: int, progress: bool = True,
                      pool: Pool | int = 1) -> dict[str, float]:
    """Over `scenes` scenes of the config: the share of view points whose feasibility flips when
    the pair sampler is reseeded, and on points positive both times the median change of the
    kept frame (rotation, flip-symmetric; grasp centre)."""
    rows = list(run_tasks(ReseedLabeller, config, list(range(scenes)), pool, desc="label consistency", unit="scene",
                          progress=progress, leave=True))
    cat = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    return {"scenes": scenes, "view points": len(cat["flipped"]), "feasibility flipped": float(cat["flipped"].mean()),
            "median rotation change (deg)": float(np.median(cat["rotation_deg"])),
            "median centre change (mm)": float(np.median(cat["centre_mm"])),
            "kept frame turned > 30 deg": float(np.mean(cat["rotation_deg"] > 30)),
            "kept centre moved > 10 mm": float(np.mean(cat["centre_mm"] > 10)),
            **({"nearest of the other's choices > 30 deg": float(np.mean(cat["nearest_choice_deg"] > 30))}
               if "nearest_choice_deg" in cat else {})}


def open_label_store(config: LabelSetSpec, out: Path) -> LabelStore:
    """The store in `out`: created for a new label set, or checked to be this config's."""
    return LabelStore.resume_or_create(out, config.identity(), to_dict(config))


@dataclass
class LabelRun:
    added: int
    total: int
    seconds: float
    view_points: int
    """Labelled view points added by this run."""


def run_labels(config: LabelSetSpec, out: str | Path, progress: bool = True, pool: Pool | int = 1) -> LabelRun:
    """Label (or resume) `config.scenes` scenes into folder `out`, with scenes/s and an ETA, on
    `pool` (the same labels on any)."""
    out = Path(out)
    store = open_label_store(config, out)
    try:
        done = set(store.scene_indices())
        tasks = [k for k in range(config.scenes) if k not in done]
        start, points = time.perf_counter(), [0]

        def keep(scene: LabelledScene) -> int:
            if not store.add_scene(scene):
                return 0
            points[0] += len(scene.arrays["view_points"])
            return 1

        run = run_scene_job(store, SceneLabeller, config, tasks, pool, keep, total=config.scenes,
                            done=config.scenes - len(tasks), desc=config.name, unit="scene", progress=progress,
                            postfix=lambda added: {"points_per_s": f"{points[0] / (time.perf_counter() - start):.0f}"})
        return LabelRun(run.added, len(store), run.seconds, points[0])
    finally:
        store.close()


def label_stats(folder: str | Path, out: str | Path | None = None) -> list[tuple[str, str]]:
    """What a label set holds: points, positives, objects with no feasible grasp, and those
    graspable only from more than 15 degrees off vertical (S4G: 63.38% graspable near-vertically)."""
    with LabelStore.open(folder, readonly=True) as store:
        rows = store.summary_rows()
        seconds = store.wall_seconds
        tilted = positive_tilts(store)
    scenes = len(rows)
    view = sum(r[2] for r in rows)
    positives = sum(r[3] for r in rows)
    frames, feasible = sum(r[4] for r in rows), sum(r[5] for r in rows)
    objects = [o for r in rows for o in json.loads(r[1])]
    none = sum(o["feasible"] == 0 for o in objects)
    vertical = sum(o["near_vertical"] > 0 for o in objects)
    only_tilted = sum(o["feasible"] > 0 and o["near_vertical"] == 0 for o in objects)
    n = max(1, len(objects))
    label_seconds = sum(r[6] for r in rows)
    table = [
        ("scenes", str(scenes)),
        ("objects", str(len(objects))),
        ("view points labelled", f"{view} ({view / max(1, scenes):.0f} per scene)"),
        ("positive view points", f"{positives} ({100 * positives / max(1, view):.1f}%)"),
        ("candidate frames / feasible", f"{frames} / {feasible} ({100 * feasible / max(1, frames):.1f}%)"),
        ("feasible frames per object", f"{feasible / n:.1f}"),
        ("objects with no feasible grasp", f"{none} ({100 * none / n:.1f}%)"),
        ("objects graspable near-vertically (<= 15 deg)", f"{vertical} ({100 * vertical / n:.1f}%; S4G: 63.38%)"),
        ("objects graspable only > 15 deg from vertical", f"{only_tilted} ({100 * only_tilted / n:.1f}%)"),
        ("positive targets tilted > 30 deg from vertical", f"{100 * np.mean(tilted > 30) if len(tilted) else 0:.1f}%"),
        ("labelling CPU time per scene (one worker)", f"{label_seconds / max(1, scenes):.2f} s"),
        ("wall time (all runs)", f"{seconds:.0f} s ({60 * scenes / seconds:.1f} scenes/min, {view / seconds:.0f} "
                                 f"points/s)" if seconds > 0 else "not recorded yet (a run still labelling, or "
                                                                  "one killed before its end, records none)"),
    ]
    if out:
        write_table(Path(out), "label_stats", ["", "value"], table, title=f"S4G labels in {folder}")
    return table


def positive_tilts(store: LabelStore) -> np.ndarray:
    """The approach's angle from straight down (degrees) of every positive view point's target."""
    tilts = [approach_tilt_deg(a["rotations"][a["classes"] > 0])
             for a in (store.scene(k).arrays for k in store.scene_indices())]
    return np.concatenate(tilts) if tilts else np.zeros(0)


def reject_counts(folder: str | Path) -> dict[str, int]:
    """Why candidate frames were rejected, over the kept sample of every scene."""
    counts = dict.fromkeys(REJECTS, 0)
    with LabelStore.open(folder, readonly=True) as store:
        for k in store.scene_indices():
            for r in store.scene(k).arrays["frame_rejects"]:
                counts[REJECTS[int(r)]] += 1
    return counts


def complete_frames_provider(scene: str, world: World) -> Callable[[], SceneFrames]:
    """The privileged truth `s4g-oracle` asks for (registered by S4G's plugin): the labeller's
    frames on the complete scene, as the world stands when called."""
    return SceneLabeller(LabelSetSpec(scene=scene), world).complete_frames


def verdict_provider(scene: str, world: World) -> Callable[[np.ndarray, np.ndarray], tuple[str, float]]:
    """The privileged judge a campaign asks for (registered by S4G's plugin): the labeller's
    verdict on a grasp (rotation, TCP position) against the complete scene as it stands."""
    return SceneLabeller(LabelSetSpec(scene=scene), world).verdict
