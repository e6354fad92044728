"""The pile and packed families are what they say, physically: piles heap, packed objects
stand, nothing starts out of reach, and a seed gives the same settled scene on any pool."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from selfsup_grasp.core import seeding
from selfsup_grasp.pipeline.workers import map_tasks
from selfsup_grasp.sim.layouts import tilt_degrees
from selfsup_grasp.sim.scene import SceneSpec, World

SEEDS = range(10)


class SettleWorker:
    """Settles scenes of one family; answers the settled poses."""

    def __init__(self, scene: str):
        self.world = World(SceneSpec.load(scene))

    def run(self, index: int) -> tuple[int, np.ndarray]:
        self.world.sample_scene(seeding.SCENE.rng(0, index))
        return index, self.world.object_poses()

    def close(self) -> None:
        self.world.close()


@pytest.fixture(scope="module", params=["pile_test", "packed_train"])
def family(request):
    world = World(SceneSpec.load(request.param))
    yield request.param, world
    world.close()


def resting_on_another(world: World) -> bool:
    """Some object touches another through a contact whose normal is closer to vertical than to
    horizontal: one rests on (or leans on) the other."""
    return any(abs(c[7][2]) > 0.5 for a in world.objects for b in world.objects if a.body < b.body
               for c in pb.getContactPoints(a.body, b.body, physicsClientId=world.client))


def test_piles_heap_and_packed_objects_stand(family):
    name, world = family
    heaps, tilts, primitive_tilts = 0, [], []
    for seed in SEEDS:
        world.sample_scene(seeding.SCENE.rng(1, seed))
        poses = world.object_poses()
        assert 3 <= len(world.objects) <= 5  # what rolled out of reach is taken away, as VGN does
        heaps += resting_on_another(world)
        if name.startswith("packed"):  # refused placements leave no gaps in the object indices
            assert [o.index for o in world.objects] == list(range(len(world.objects)))
        for obj, pose in zip(world.objects, poses):
            tilts.append(tilt_degrees(pose[3:], obj.spec))
            if obj.spec.shape != "urdf":
                primitive_tilts.append(tilts[-1])
    tilts = np.array(tilts)
    if name.startswith("pile"):
        assert heaps >= len(SEEDS) // 2, f"only {heaps} of {len(SEEDS)} piles have an object on another"
        assert np.mean(tilts > 10) > 0.5  # dropped in random poses: most lie on their side
    else:
        assert heaps <= 2  # stood apart: at most an odd pair touches once settled
        assert primitive_tilts and max(primitive_tilts) < 10, primitive_tilts
        assert np.mean(tilts < 10) >= 0.9, sorted(tilts)[-5:]


def test_nothing_starts_out_of_reach(family):
    name, world = family
    (x0, x1), (y0, y1) = world.spec.reach_bounds
    for seed in SEEDS:
        world.sample_scene(seeding.SCENE.rng(2, seed))
        xy = world.object_poses()[:, :2]
        assert np.all((xy[:, 0] > x0) & (xy[:, 0] < x1) & (xy[:, 1] > y0) & (xy[:, 1] < y1)), (name, seed, xy)


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["pile_train", "packed_test"])
def test_a_seed_settles_the_same_for_any_worker_count(scene):
    one = dict(map_tasks(SettleWorker, scene, list(range(6)), 1))
    two = dict(map_tasks(SettleWorker, scene, list(range(6)), 2))
    assert sorted(two) == list(range(6))
    for i in range(6):
        assert np.array_equal(one[i], two[i]), i


def test_a_layout_needs_a_known_family(tmp_path):
    from selfsup_grasp.core.config import ConfigError

    (tmp_path / "bad.toml").write_text('name = "bad"\n[layout]\nfamily = "heap"\n')
    with pytest.raises(ConfigError, match=r"bad.toml.layout.family: 'heap' is not one of the layout families "
                                          r"\(drop, packed, pile\)"):
        SceneSpec.load(tmp_path / "bad.toml")


def test_a_family_reads_its_own_settings_and_no_others(tmp_path):
    """Each family's keys are its own: a pile's box beside `family = "pile"`, and a packed key in a
    pile's table named as unknown there; the table is written back as it was read."""
    from selfsup_grasp.core.config import ConfigError, to_dict
    from selfsup_grasp.sim.layouts import PileSettings

    (tmp_path / "pile.toml").write_text('name = "p"\n[layout]\nfamily = "pile"\nbox_size = 0.2\n')
    spec = SceneSpec.load(tmp_path / "pile.toml")
    assert spec.layout.settings == PileSettings(box_size=0.2)
    assert to_dict(spec.layout) == {"family": "pile", "box_size": 0.2, "drop_area": 0.1, "wall_height": 0.12}
    (tmp_path / "bad.toml").write_text('name = "b"\n[layout]\nfamily = "pile"\nplacement_tries = 3\n')
    with pytest.raises(ConfigError, match=r"bad.toml.layout: unknown key 'placement_tries'"):
        SceneSpec.load(tmp_path / "bad.toml")
    assert "layout" not in to_dict(SceneSpec.load("random_train5"))  # a drop scene's identity as before


def test_a_mesh_without_vertices_is_never_drawn():
    """random_urdfs/168 has only NaN vertices: Bullet gives it a bounding box read from memory
    before its vertex array, so a scene holding it settled by what the process did before (scene
    115 of random_train5, seed 0, drew it). Every scene kind draws another object instead."""
    from dataclasses import replace

    from selfsup_grasp.sim.objects import mesh_vertices, random_urdf_path, sample_objects

    assert len(mesh_vertices(str(random_urdf_path(168)))) == 0
    for scene in ("pile_train", "random_train5"):
        source = replace(SceneSpec.load(scene).objects, primitives=0.0)
        names = {o.name for seed in range(300) for o in sample_objects(source, np.random.default_rng(seed),
                                                                       ((-0.1, 0.1), (-0.1, 0.1)), 0.1)}
        assert len(names) > 300 and "random_urdfs/168" not in names, scene
    spec = SceneSpec.load("random_train5")
    drawn = sample_objects(spec.objects, seeding.SCENE.rng(0, 115), (spec.workspace.x, spec.workspace.y), 0.1)
    assert all(len(mesh_vertices(o.urdf)) >= 4 for o in drawn)


def test_a_scene_rests_alike_whatever_the_process_settled_before():
    """Scene 115 settled after scene 13 in the same world, and first in a new one: the same
    poses to the bit (before 168 was redrawn, 8 of the 40 scenes before it moved it)."""
    spec = SceneSpec.load("random_train5")

    def poses(order: list[int]) -> np.ndarray:
        world = World(spec)
        try:
            for index in order:
                world.sample_scene(seeding.SCENE.rng(0, index))
            return world.object_poses()
        finally:
            world.close()

    assert np.array_equal(poses([13, 115]), poses([115]))
