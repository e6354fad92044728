"""GPD- and PointNetGPD-style baselines: the shared candidate sampler, their inputs, physical
candidate labels that resume, the classifiers and their policy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.gripper import BAXTER
from selfsup_grasp.core.gripper_boxes import GripperBoxes, check_frames
from selfsup_grasp.learners.gpd.candidates import (
    SamplerSettings,
    candidate_frames,
    candidate_images,
    candidate_points,
    cloud_normals,
    feasible,
    local_points,
    region_images,
    sample_candidates,
)
from selfsup_grasp.learners.gpd.data import load_candidate_labels
from selfsup_grasp.learners.gpd.jobs.candidate_labels import CandidateLabelSpec, run_candidate_labels
from selfsup_grasp.learners.gpd.model import KINDS, OCCUPANCY_CHANNELS, load_classifier, make_net
from selfsup_grasp.learners.gpd.policy import CandidatePolicy
from selfsup_grasp.learners.gpd.train import CandidateTrainConfig, train
from selfsup_grasp.learning import model_files
from selfsup_grasp.pipeline.trials import observe, settle_scene
from selfsup_grasp.sim.scene import SceneSpec, World

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out


def box_cloud() -> np.ndarray:
    """The top and sides of a 5 x 12 x 4 cm box on the table, as a camera above would see it."""
    xs, ys = np.meshgrid(np.linspace(-0.025, 0.025, 26), np.linspace(-0.06, 0.06, 61))  # 2 mm apart
    top = np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, 0.04)]
    zs, ys2 = np.meshgrid(np.linspace(0.012, 0.04, 15), np.linspace(-0.06, 0.06, 61))
    sides = [np.c_[np.full(zs.size, x), ys2.ravel(), zs.ravel()] for x in (-0.025, 0.025)]
    return np.concatenate([top, *sides]).astype(np.float32)


def test_candidates_on_a_box_close_across_its_width():
    cloud = box_cloud()
    normals = cloud_normals(cloud, 0.01, np.array([0.0, 0.0, 0.7]))
    assert np.median(normals[:26 * 61, 2]) > 0.99  # the top's normals point up, to the camera
    rotations, positions = sample_candidates(cloud, normals, np.random.default_rng(0))
    assert len(rotations) > 5
    middle = np.abs(positions[:, 1]) < 0.03  # away from the ends, only across the 5 cm width fits
    assert middle.sum() > 3 and np.all(np.abs(rotations[middle, 1, 1]) < 0.5)
    points, n = local_points(rotations[0], positions[0], cloud, normals)
    assert len(points) >= 10
    assert candidate_images(points, n, 3).shape == (3, 20, 20) and candidate_images(points, n, 12).shape == (12, 20, 20)
    # gpd3's images are made alone, and are the twelve's occupancy channels to the bit
    assert np.array_equal(candidate_images(points, n, 3), candidate_images(points, n, 12)[list(OCCUPANCY_CHANNELS)])
    regions = [(points, n), (points[:0], n[:0]), (points[::2], n[::2])]  # all at once: each one's bits
    for channels in (3, 12):
        assert np.array_equal(region_images(regions, channels),
                              np.stack([candidate_images(p, q, channels) for p, q in regions]))
    assert candidate_points(points, np.random.default_rng(0)).shape == (256, 3)


def test_testing_candidates_above_the_table_near_their_axis_gives_the_whole_clouds_verdicts():
    rng = np.random.default_rng(1)
    box = box_cloud()
    cloud = np.concatenate([box, box + [0.07, 0.02, 0.0], box + [-0.05, 0.1, 0.0],  # three boxes, one near
                            np.c_[rng.uniform(-0.2, 0.2, (600, 2)), rng.uniform(0.01, 0.1, 600)]]).astype(np.float32)
    normals = cloud_normals(cloud, 0.01, np.array([0.0, 0.0, 0.7]))
    settings = SamplerSettings(points=40)
    rotations, positions, picks = candidate_frames(cloud, normals, np.random.default_rng(2), settings)
    check = check_frames(rotations, positions, cloud, None, GripperBoxes.of(BAXTER, settings.approach_distance),
                         np.zeros((1, 3)), settings.table_clearance)
    whole = ~check.collides & ~check.below_table & (check.closing_points >= settings.min_points)
    assert 0 < whole.sum() < len(whole) and 0 < check.below_table.sum() < len(whole)
    assert (check.collides & ~check.below_table).any()  # the points test decides some of those above
    assert np.array_equal(feasible(cloud, rotations, positions, picks, settings), whole)


def test_pointnet_scores_each_distinct_point_once_with_the_whole_batchs_bits():
    """At inference a candidate's repeated points (a small region drawn with replacement) go
    through the point MLP once; the scores are those of the plain batch, to the bit."""
    torch.manual_seed(0)
    net = make_net("pointnet").eval()
    rng = np.random.default_rng(4)
    regions = [rng.normal(size=(size, 3)).astype(np.float32) for size in (3, 40, 256, 300, 12)]
    x = torch.from_numpy(np.stack([candidate_points(r, rng) for r in regions]))
    two = x[:1, :2].repeat(1, 128, 1)  # two distinct rows: the plain path
    plain, plain_two = net(x), net(two)  # gradients on: the plain batch
    rows = []
    net.points.register_forward_hook(lambda module, args, out: rows.append(args[0].reshape(-1, 3).shape[0]))
    with torch.no_grad():
        once, few = net(x), net(two)
    assert rows == [3 + 40 + 256 + 256 + 12, 256]  # each region's distinct points, once
    assert torch.equal(once, plain) and torch.equal(few, plain_two)


def test_labels_resume_train_and_grasp(tmp_path):
    config = CandidateLabelSpec(name="tiny", scene="random_train5", scenes=2, per_scene=3, seed=0)
    run_candidate_labels(config, tmp_path / "whole", progress=False)
    run_candidate_labels(replace(config, scenes=1), tmp_path / "labels", progress=False)  # killed after scene 0
    assert set(load_candidate_labels(tmp_path / "labels")["scene"]) == {0}
    run_candidate_labels(config, tmp_path / "labels", progress=False)  # resumed: scene 1 only
    whole, resumed = load_candidate_labels(tmp_path / "whole"), load_candidate_labels(tmp_path / "labels")
    assert whole.keys() == resumed.keys() and all(np.array_equal(whole[k], resumed[k]) for k in whole)
    labels = load_candidate_labels(tmp_path / "labels")
    assert set(labels["scene"]) == {0, 1} and len(labels["labels"]) == len(labels["kinds"]) > 0
    with pytest.raises(ConfigError, match=r"made with a different config \(name: 'other' here, 'tiny' in the store"):
        run_candidate_labels(CandidateLabelSpec(name="other", scenes=2), tmp_path / "labels", progress=False)
    with pytest.raises(ConfigError, match="no candidate-label store here"):
        load_candidate_labels(tmp_path)
    for kind in KINDS:
        train(CandidateTrainConfig(labels=str(tmp_path / "labels"), out=str(tmp_path / kind), kind=kind, epochs=1,
                                   threads=1), progress=False)
        net, loaded = load_classifier(tmp_path / kind / "model.pt")
        assert loaded == kind
    world = World(SceneSpec.load("random_test5"))
    scene = settle_scene(world, 0, 0)
    world.close()
    spec = SceneSpec.load("random_test5")
    policy = CandidatePolicy.from_model(tmp_path / "gpd12" / "model.pt")
    decision = policy.act(observe(scene.frame, spec.camera, spec.reach_bounds))
    assert decision.action is not None and decision.inference_ms > 0
    assert np.allclose(decision.action.rotation.T @ decision.action.rotation, np.eye(3), atol=1e-6)


def test_a_foreign_model_file_is_refused(tmp_path):
    model_files.write(tmp_path / "m.pt", {"kind": "s4g"})
    with pytest.raises(ConfigError, match="not a GPD/PointNetGPD-style classifier"):
        load_classifier(tmp_path / "m.pt")
    with pytest.raises(ConfigError, match="not one of"):
        make_net("gpd7")


def test_candidate_labels_are_the_same_for_one_worker_two_and_ray(tmp_path, ray_local):
    from selfsup_grasp.pipeline.workers import Pool

    config = CandidateLabelSpec(name="tiny", scene="random_train5", scenes=3, per_scene=3, seed=2)
    pools = {"one": Pool(1), "two": Pool(2), "ray": Pool(2, "ray")}
    for name, pool in pools.items():
        run_candidate_labels(config, tmp_path / name, progress=False, pool=pool)
    first = load_candidate_labels(tmp_path / "one")
    assert len(first["labels"]) == 9
    for name in pools:
        other = load_candidate_labels(tmp_path / name)
        assert all(np.array_equal(first[k], other[k]) for k in first), name


def test_a_killed_classifier_run_resumes_to_the_same_model(tmp_path):
    config = CandidateLabelSpec(name="tiny", scene="random_train5", scenes=3, per_scene=4, seed=0)
    run_candidate_labels(config, tmp_path / "labels", progress=False)
    whole = CandidateTrainConfig(labels=str(tmp_path / "labels"), out=str(tmp_path / "whole"), kind="gpd3",
                                 epochs=3, threads=1)
    killed = CandidateTrainConfig(**{**whole.__dict__, "out": str(tmp_path / "killed")})
    train(whole, progress=False)
    train(killed, progress=False, stop_after=2)
    assert len((tmp_path / "killed" / "log.csv").read_text().splitlines()) == 3  # header + 2 epochs
    train(killed, progress=False)
    read = [(tmp_path / d / "log.csv").read_text().splitlines() for d in ("whole", "killed")]
    assert [r.rsplit(",", 1)[0] for r in read[0]] == [r.rsplit(",", 1)[0] for r in read[1]]  # all but seconds
    a, b = (model_files.read(tmp_path / d / "model.pt")["state"] for d in ("whole", "killed"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert (tmp_path / "killed" / "curve.png").is_file()
    with pytest.raises(ConfigError, match="another config"):
        train(CandidateTrainConfig(**{**whole.__dict__, "lr": 0.1}), progress=False)
