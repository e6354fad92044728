"""Determinism and scene reuse: same seed, same scenes, images and labels."""

import numpy as np
import pytest

from selfsup_grasp.pipeline.trials import random_attempts, settle_scene
from selfsup_grasp.sim.objects import random_urdf_ids


def labels(world, seed, reuse=True):
    return [(a.action, a.outcome.success, a.outcome.lifted_truth, a.outcome.valid)
            for a in random_attempts(world, seed, scenes=2, per_scene=4, reuse=reuse)]


@pytest.mark.slow
def test_same_seed_same_trials(world):
    assert labels(world, 3) == labels(world, 3)
    assert labels(world, 3) != labels(world, 4)


@pytest.mark.slow
def test_scene_reuse_gives_the_labels_of_fresh_scenes(world):
    assert labels(world, 5, reuse=True) == labels(world, 5, reuse=False)


def test_same_seed_same_images(world):
    a, b = settle_scene(world, 9, 2).frame, settle_scene(world, 9, 2).frame
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)


def test_train_and_test_objects_never_mix():
    train, test = set(random_urdf_ids("train")), set(random_urdf_ids("test"))
    assert not train & test and len(train) == 900 and len(test) == 100
    assert all(i % 10 == 0 for i in test)


def test_sampled_scenes_use_their_split(world):
    from selfsup_grasp.sim.objects import sample_objects
    from selfsup_grasp.sim.scene import SceneSpec
    for name, split in (("random_train5", "train"), ("random_test5", "test")):
        spec = SceneSpec.load(name)
        objects = sample_objects(spec.objects, np.random.default_rng(0), (spec.workspace.x, spec.workspace.y), 0.1)
        assert len(objects) == 5
        assert all(o.split == split and (int(o.name[-3:]) % 10 == 0) == (split == "test") for o in objects)


def test_mog_roi_matches_the_objects(world):
    from selfsup_grasp.core import seeding
    from selfsup_grasp.perception.roi import RoiSettings, mask_iou
    from selfsup_grasp.pipeline.trials import learn_background
    background = learn_background(world, RoiSettings(), seeding.BACKGROUND.rng(0))
    for k in range(3):
        frame = settle_scene(world, 21, k).frame
        mask, regions = background.regions(frame.rgb)
        truth = np.isin(frame.segmentation, [o.body for o in world.objects])
        assert mask_iou(mask, truth) > 0.9  # measured 0.97-0.99
        assert 1 <= len(regions) <= len(world.objects)


def test_a_scene_names_one_of_the_grasp_protocols():
    from dataclasses import replace
    from typing import get_args, get_type_hints

    from selfsup_grasp.core.config import ConfigError, from_dict
    from selfsup_grasp.sim.grasp import FAST_PROTOCOL, PROTOCOL, PROTOCOLS
    from selfsup_grasp.sim.scene import Physics

    assert set(get_args(get_type_hints(Physics)["protocol"])) == set(PROTOCOLS)
    assert PROTOCOLS["standard"] is PROTOCOL and not PROTOCOL.stop_when_closed
    assert FAST_PROTOCOL == replace(PROTOCOL, stop_when_closed=True)  # every motion as the standard's
    with pytest.raises(ConfigError, match="protocol"):
        from_dict(Physics, {"protocol": "quick"}, "scene.toml")


def test_a_campaign_may_override_its_scenes_protocol(tmp_path):
    from dataclasses import replace

    from selfsup_grasp.pipeline.campaign import CampaignSpec

    campaign = CampaignSpec(name="c", scene="random_train1", trials=10)
    assert campaign.scene_spec().physics.protocol == "standard"
    assert "protocol" not in campaign.identity()["scene"]["physics"]  # every store made before keeps its identity
    fast = replace(campaign, protocol="fast")
    assert fast.scene_spec().physics.protocol == "fast" and fast.identity() != campaign.identity()
    constants = fast.identity()["scene"]["physics"]["protocol_constants"]
    assert constants["stop_when_closed"] is True  # a store made under other 'fast' constants is not resumed


@pytest.mark.slow
def test_two_protocols_run_the_same_grasps_from_the_same_snapshots():
    from selfsup_grasp.pipeline.label_noise import compare_protocols, measure_label_noise
    from selfsup_grasp.sim.scene import SceneSpec

    scene = SceneSpec.load("random_train1")
    pairs = compare_protocols(scene, "fast", attempts=4, per_scene=1, seed=2, progress=False)
    alone = measure_label_noise(scene, 4, 1, 2, progress=False)
    assert pairs.noise["standard"].confusion == alone.confusion  # the first protocol's attempts are its own
    assert sum(pairs.pairs.values()) == 4 and pairs.agreement.n == 4
    steps = list(zip(pairs.steps["fast"], pairs.steps["standard"]))
    assert all(f <= s for f, s in steps) and any(f < s for f, s in steps)  # some closed on nothing and stopped
    rows = dict((r[0], r[1:]) for r in pairs.rows())
    assert rows["attempts"] == ("4", "4")
    again = compare_protocols(scene, "standard", attempts=2, per_scene=1, seed=2, progress=False)
    assert again.protocols == ("standard", "standard again")


@pytest.mark.slow
def test_fresh_contacts_make_an_attempt_a_function_of_its_snapshot(world):
    from selfsup_grasp.pipeline.trials import attempt_from_state, random_scene_grasps

    def readings(order, fresh):
        return {j: attempt_from_state(world, scene, decisions[j].action, fresh_contacts=fresh).reading.finger_positions
                for j in order}

    scene, decisions = random_scene_grasps(world, 0, 3, 6)

    def repeats(fresh):  # the same six attempts in two orders: how many give the same readings
        forward, backward = readings(range(6), fresh), readings(reversed(range(6)), fresh)
        return sum(forward[j] == backward[j] for j in range(6))

    fresh, warm = repeats(True), repeats(False)
    assert fresh >= 5 and warm < fresh  # measured: 5 and 1
    heights = world.object_poses()[:, 2]
    world.restore(scene.state, fresh_contacts=True)
    world.gripper.park()  # (a restore leaves the gripper's target where the last attempt set it)
    world.step(240)  # the table and the objects still meet: nothing falls through
    assert np.allclose(world.object_poses()[:, 2], heights, atol=2e-3)
    world.discard(scene.state)


def test_a_planar_grasps_height_follows_the_protocol_it_runs_by(world):
    """A protocol's clearances place the planar pose (not the standard's whatever is passed): a
    variant named for a probe is the grasp it says."""
    from dataclasses import replace

    from selfsup_grasp.core.grasps import PlanarGrasp
    from selfsup_grasp.sim.grasp import PROTOCOL, grasp_pose

    depth = settle_scene(world, 9, 2).frame.depth
    bare_table = PlanarGrasp(0.0, 0.0, world.spec.workspace.x[0], world.spec.workspace.y[0], 0.3)
    args = (bare_table, depth, world.spec.camera, world.gripper.spec)
    standard, raised = grasp_pose(*args, PROTOCOL), grasp_pose(*args, replace(PROTOCOL, table_clearance=0.02))
    assert raised.position[2] - standard.position[2] == pytest.approx(0.02 - PROTOCOL.table_clearance, abs=1e-9)
