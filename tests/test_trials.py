"""Determinism and scene reuse: same seed, same scenes, images and labels."""

import numpy as np
import pytest

from selfsup_grasp.pipeline.trials import random_attempts, settle_scene
from selfsup_grasp.sim.objects import random_urdf_ids


def labels(world, seed, reuse=True):
    return [(a.grasp, a.outcome.success, a.outcome.lifted_truth, a.outcome.valid)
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
