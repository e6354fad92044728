"""The S4G learner: labels from the geometry PyBullet collides with, a crash-safe label store,
the net and its loss, Algorithm 1, and clear errors for bad input."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pybullet as pb
import pytest
import torch

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.geometry import pose_matrix
from selfsup_grasp.core.gripper import BAXTER
from selfsup_grasp.core.gripper_boxes import GripperBoxes, check_frames, flip, rotation_distance
from selfsup_grasp.data.trial_store import StoreError
from selfsup_grasp.learners.s4g.data import load_clouds
from selfsup_grasp.learners.s4g.jobs.agreement import run_agreement, run_tolerance, tolerance_tables
from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec, SceneLabeller, object_identity, run_labels
from selfsup_grasp.learners.s4g.label_store import LabelStore
from selfsup_grasp.learners.s4g.labels import LabelSettings, object_grasps, scene_frames
from selfsup_grasp.learners.s4g.net import (
    DEPTH_BINS,
    LOSS_WEIGHTS,
    PRESETS,
    S4GNet,
    anchored_offsets,
    batch_indices,
    cloud_indices,
    gram_schmidt,
    s4g_loss,
)
from selfsup_grasp.learners.s4g.policy import S4GPolicy
from selfsup_grasp.learners.s4g.surface import sample_surface
from selfsup_grasp.learners.s4g.train import S4GTrainConfig, load_model, save_model, train
from selfsup_grasp.learning import model_files
from selfsup_grasp.perception.depth import view_cloud
from selfsup_grasp.pipeline.workers import KILL_TASK
from selfsup_grasp.policies.base import Observation
from selfsup_grasp.sim.grasp import PROTOCOL
from selfsup_grasp.sim.objects import ObjectSpec, random_urdf_path
from selfsup_grasp.sim.scene import SceneSpec, World
from selfsup_grasp.sim.shapes import collision_parts

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out

LABELS_TOML = """
name = "{name}"
scene = "random_train1"
scenes = {scenes}
seed = 3

[labels]
geometry = "{geometry}"
max_pairs = 24
"""


def label_config(tmp_path, name="tiny", scenes=4, geometry="amodal"):
    path = tmp_path / f"{name}.toml"
    path.write_text(LABELS_TOML.format(name=name, scenes=scenes, geometry=geometry))
    return path


@pytest.fixture(scope="module")
def labels(tmp_path_factory):
    """A 4-scene label set of single training objects, made by 2 workers, one of them SIGKILLed
    on the second scene (the tests below find it equal to undisturbed runs)."""
    root = tmp_path_factory.mktemp("s4g")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(KILL_TASK, "1")
        run_labels(LabelSetSpec.load(label_config(root)), root / "labels", progress=False, pool=2)
    return root


def test_collision_meshes_are_what_pybullet_collides_with():
    world = World(SceneSpec.load("random_train1"))
    rng = np.random.default_rng(0)
    errors = []
    capsule = ObjectSpec(shape="capsule", size=(0.04, 0.09), position=(0.05, -0.02, 0.2), roll=0.4, pitch=-0.3, yaw=1.1)
    for obj_spec in [*(ObjectSpec(shape="urdf", urdf=str(random_urdf_path(object_id)), scale=0.65,
                                  position=(0.05, -0.02, 0.2), roll=0.4, pitch=-0.3, yaw=1.1)
                       for object_id in (1, 42, 310)), capsule]:
        obj = world.add_object(obj_spec)
        surface = sample_surface(collision_parts(world, obj), LabelSettings().voxel, rng)
        pos, quat = pb.getBasePositionAndOrientation(obj.body, physicsClientId=world.client)
        pose = pose_matrix(pos, quat)
        points, normals = surface.points @ pose[:3, :3].T + pose[:3, 3], surface.normals @ pose[:3, :3].T
        hits = pb.rayTestBatch((points + 0.02 * normals).tolist(), (points - 0.02 * normals).tolist(),
                               physicsClientId=world.client)
        errors += [np.linalg.norm(np.array(h[3]) - p) for h, p in zip(hits, points) if h[0] == obj.body]
        world.remove_object(obj)
    world.close()
    # PyBullet's rays stop at the hull plus its ~1 mm collision margin; concave corners where
    # a ray starts inside another part of the same object make the tail.
    assert len(errors) > 500
    assert np.median(errors) < 0.0015


def test_gripper_boxes_come_from_the_spec():
    boxes = GripperBoxes.of(BAXTER, PROTOCOL.pregrasp_distance)
    assert LabelSettings().approach_distance == PROTOCOL.pregrasp_distance
    assert boxes.closing.high[1] == pytest.approx(BAXTER.open_width / 2)
    eye, zero, no_offset = np.eye(3)[None], np.zeros((1, 3)), np.zeros((1, 3))

    def check(point):
        return check_frames(eye, zero, np.array([point]), None, boxes, no_offset, table_clearance=None)

    assert not check([0, 0, 0]).collides[0] and check([0, 0, 0]).closing_points[0] == 1
    assert check([0, BAXTER.open_width / 2 + 0.001, 0]).collides[0]  # in the left pad
    assert check([-0.2, 0, 0]).collides[0]  # behind the palm: hit on the way in
    assert not check([0.05, 0, 0]).collides[0]  # beyond the fingertips
    top_down = np.array([[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]])  # columns: approach -z
    low = check_frames(top_down, np.array([[0.0, 0.0, 0.01]]), np.zeros((0, 3)), None, boxes, no_offset, 0.005)
    high = check_frames(top_down, np.array([[0.0, 0.0, 0.03]]), np.zeros((0, 3)), None, boxes, no_offset, 0.005)
    assert low.below_table[0] and not high.below_table[0]


def test_a_box_is_grasped_across_its_graspable_width():
    world = World(SceneSpec.load("random_train1"))
    obj = world.add_object(ObjectSpec(shape="box", size=(0.05, 0.12, 0.03), position=(0.0, 0.0, 0.2)))
    settings = LabelSettings(rules="s4g")
    surface = sample_surface(collision_parts(world, obj), settings.voxel, np.random.default_rng(0))
    world.close()
    grasps = object_grasps(surface, BAXTER, settings, np.random.default_rng(0))
    assert grasps.self_free.sum() > 10
    closing = grasps.rotations[grasps.self_free][:, :, 1]
    # 50 mm is the only extent inside the opening (the 30 mm side is thinner than the closed gripper).
    assert np.all(np.abs(closing[:, 0]) > 0.95)
    assert np.allclose(np.einsum("mij,mik->mjk", grasps.rotations, grasps.rotations), np.eye(3), atol=1e-6)
    # the executor model on the box lying on the table: most feasible frames close across the
    # 50 mm too, from above; the rest meet its corners, which the 60 degree normal cone admits
    executor = LabelSettings()
    lying = [(0, object_grasps(surface, BAXTER, executor, np.random.default_rng(0)), pose_matrix((0, 0, 0.015),
                                                                                                (0, 0, 0, 1)))]
    frames, _ = scene_frames(lying, np.zeros((0, 3)), np.zeros(0, int), BAXTER, executor)
    feasible = frames.rotations[frames.score > 0]
    assert len(feasible) > 50
    assert np.median(np.abs(feasible[:, 0, 1])) > 0.9 and np.median(-feasible[:, 2, 0]) > 0.8


def test_labels_are_identical_after_kill_9_and_for_any_worker_count(labels, tmp_path):
    cfg = label_config(labels)  # the fixture's file: same config, one worker here
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "selfsup_grasp.cli", "s4g", "labels", str(cfg), "--out", str(out),
                             "--quiet"], start_new_session=True, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline, count = time.time() + 300, 0
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
        try:
            with LabelStore.open(out, readonly=True) as store:
                count = len(store)
        except StoreError:
            continue
        if count >= 1:
            break
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 0 < count < 4, "the run was not caught part-way"
    result = subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", "s4g", "labels", str(cfg), "--out", str(out),
                             "--quiet"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "labelled points/s" in result.stdout and "objects with no feasible grasp" in result.stdout
    with LabelStore.open(out, readonly=True) as resumed, LabelStore.open(labels / "labels", readonly=True) as two:
        assert resumed.scene_indices() == [0, 1, 2, 3]
        assert resumed.fingerprint() == two.fingerprint()
        scenes = [two.scene(k) for k in range(4)]
    assert sum(s.positives for s in scenes) > 0 and sum(s.feasible for s in scenes) > 0
    scene = scenes[0]
    assert set(scene.arrays) >= {"view_points", "classes", "rotations", "offsets", "complete", "frame_scores"}
    other = LabelSetSpec.load(label_config(tmp_path, geometry="visible"))
    with pytest.raises(StoreError, match=r"different config \(labels\.geometry"):
        run_labels(replace(other, name="tiny"), out, progress=False)


def test_two_processes_on_one_label_set_store_each_scene_once(labels, tmp_path):
    cfg, out = label_config(labels), tmp_path / "shared"
    procs = [subprocess.Popen([sys.executable, "-m", "selfsup_grasp.cli", "s4g", "labels", str(cfg), "--out", str(out),
                               "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    errors = [proc.communicate(timeout=300)[1] for proc in procs]
    assert [proc.returncode for proc in procs] == [0, 0], errors
    with LabelStore.open(out, readonly=True) as both, LabelStore.open(labels / "labels", readonly=True) as one:
        assert both.scene_indices() == [0, 1, 2, 3] and both.fingerprint() == one.fingerprint()


def test_portable_training_gives_the_same_weights_on_other_kernel_paths(labels, tmp_path):
    """`--portable` trains on the one kernel path: a user's environment asking for AVX2 kernels
    (ATen's and MKL's, as on an older processor) changes no weight bit."""
    weights = []
    for name, env in (("here", {}), ("avx2", {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"})):
        result = subprocess.run([sys.executable, "-m", "selfsup_grasp.cli", "s4g", "train", "--labels",
                                 str(labels / "labels"), "--out", str(tmp_path / name), "--epochs", "1", "--portable",
                                 "--quiet"], capture_output=True, text=True, env={**os.environ, **env})
        assert result.returncode == 0, result.stderr
        weights.append(model_files.read(tmp_path / name / "model.pt")["state"])
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    if torch.backends.cpu.get_cpu_capability() != "DEFAULT":  # this process's torch took a faster path
        with pytest.raises(ConfigError, match="portable training needs torch loaded with ATEN_CPU_CAPABILITY"):
            train(S4GTrainConfig(labels=(str(labels / "labels"),), out=str(tmp_path / "late"), epochs=1,
                                 portable=True), progress=False)
        assert not (tmp_path / "late").exists()


def test_labels_are_identical_on_ray(labels, tmp_path, ray_local, monkeypatch):
    """The same pool, on Ray actors instead of local processes, one actor killed on the third
    scene: the same label set to the bit."""
    from selfsup_grasp.pipeline.workers import Pool

    monkeypatch.setenv(KILL_TASK, "2")
    run_labels(LabelSetSpec.load(label_config(labels)), tmp_path / "ray", progress=False, pool=Pool(2, "ray"))
    with (LabelStore.open(tmp_path / "ray", readonly=True) as ray,
          LabelStore.open(labels / "labels", readonly=True) as local):
        assert ray.scene_indices() == local.scene_indices() == [0, 1, 2, 3]
        assert ray.fingerprint() == local.fingerprint()


def test_bad_clouds_are_clear_errors():
    depth = np.full((24, 32), 0.7, np.float32)
    K, pose = np.array([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]]), np.eye(4)
    depth[3, 4] = np.nan
    with pytest.raises(ValueError, match="1 non-finite"):
        view_cloud(depth, K, pose, ((-1, 1), (-1, 1)))
    with pytest.raises(ValueError, match="empty"):
        view_cloud(np.zeros((0, 0), np.float32), K, pose, ((-1, 1), (-1, 1)))
    policy = S4GPolicy(S4GNet("small"))
    looking_down = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 0.7], [0, 0, 0, 1]])
    table = Observation(np.zeros((24, 32, 3), np.uint8), np.full((24, 32), 0.7, np.float32), K, looking_down,
                        ((-1, 1), (-1, 1)))  # an empty table seen from 0.7 m
    decision = policy.act(table)
    assert decision.action is None and "points above the table" in decision.reason


def test_wrong_model_files_are_clear_errors(tmp_path):
    net = S4GNet("small")
    save_model(net, tmp_path / "model.pt", {})
    assert load_model(tmp_path / "model.pt")[0].preset.name == "small"
    with pytest.raises(ConfigError, match="preset 'small', asked for preset 'paper'"):
        load_model(tmp_path / "model.pt", preset="paper")
    assert "head" not in model_files.read(tmp_path / "model.pt")  # a free net's file as before
    save_model(S4GNet("small", head="anchored"), tmp_path / "anchored.pt", {})
    assert load_model(tmp_path / "anchored.pt")[0].head == "anchored"
    with pytest.raises(ConfigError, match="'anchored' grasp head, asked for the 'free' head"):
        load_model(tmp_path / "anchored.pt", head="free")
    model_files.write(tmp_path / "other.pt", {"state": {}})
    with pytest.raises(ConfigError, match="not an S4G model"):
        load_model(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="junk.pt: not a readable S4G model file"):
        load_model(tmp_path / "junk.pt")


def test_rotation_head_and_loss():
    rotations = gram_schmidt(torch.randn(50, 6))
    assert torch.allclose(rotations.transpose(-1, -2) @ rotations, torch.eye(3).expand(50, 3, 3), atol=1e-5)
    assert torch.allclose(torch.linalg.det(rotations), torch.ones(50), atol=1e-5)
    n = 8
    out = {"logits": torch.zeros(1, n, 4), "rotations": rotations[:n][None], "offsets": torch.zeros(1, n, 3)}
    flipped = torch.from_numpy(flip(rotations[:n].numpy()))[None]
    classes = torch.full((1, n), 3)
    _, parts = s4g_loss(out, classes, torch.ones(1, n), flipped, torch.zeros(1, n, 3))
    assert parts["rotation"] == pytest.approx(0.0, abs=1e-8)  # the gripper's flip costs nothing
    _, parts = s4g_loss(out, classes, torch.ones(1, n), flipped, torch.full((1, n, 3), 0.01))
    # 1 cm on each axis, in cm^2, times its weight
    assert parts["translation"] == pytest.approx(3.0 * LOSS_WEIGHTS["translation"], rel=1e-5)
    assert rotation_distance(rotations[:n].numpy(), flipped[0].numpy()).max() < 1e-3


def test_the_anchored_head_places_the_centre_from_the_point_in_the_grasps_frame():
    """The anchored grasp: TCP = point + depth along the approach + offsets along the closing
    line and across the pads. A prediction that equals a label costs nothing, in either of the
    gripper's flips (both offsets change sign with it); the depth is a class, the offsets cm^2."""
    torch.manual_seed(0)
    n = 6
    rotations = gram_schmidt(torch.randn(1, n, 6))
    along = torch.as_tensor(DEPTH_BINS[[0, 2, 4, 5, 7, 9]], dtype=torch.float32)[None]
    across = torch.stack([torch.linspace(-0.02, 0.02, n), torch.linspace(0.008, -0.008, n)], -1)[None]
    offsets = anchored_offsets(rotations, along, across)
    local = torch.einsum("bnji,bnj->bni", rotations, offsets)  # the offset in the grasp's own frame
    assert torch.allclose(local, torch.cat([along.unsqueeze(-1), across], -1), atol=1e-6)
    depth = torch.full((1, n, len(DEPTH_BINS)), -20.0)
    depth[0, torch.arange(n), torch.tensor([0, 2, 4, 5, 7, 9])] = 20.0
    out = {"logits": torch.zeros(1, n, 4), "rotations": rotations, "depth_logits": depth, "across": across,
           "offsets": offsets}
    classes, scores = torch.full((1, n), 3), torch.ones(1, n)
    flipped = torch.from_numpy(flip(rotations[0].numpy())).float()[None]
    for truth in (rotations, flipped):  # the same grasp, whichever flip the label holds
        _, parts = s4g_loss(out, classes, scores, truth, offsets)
        assert parts["rotation"] < 1e-8 and parts["translation"] < 1e-8 and parts["depth"] < 1e-6
    moved = anchored_offsets(rotations, along, across + torch.tensor([0.01, 0.0]))  # 1 cm along the closing line
    _, parts = s4g_loss(out, classes, scores, rotations, moved)
    assert parts["translation"] == pytest.approx(LOSS_WEIGHTS["translation"], rel=1e-4)
    net = S4GNet("small", head="anchored")
    assert not hasattr(net, "offset") and S4GNet("small").head == "free"
    xyz = 0.05 * torch.randn(1, 64, 3)
    idx = batch_indices([cloud_indices(xyz[0].numpy(), net.preset)])
    local = torch.einsum("bnji,bnj->bni", *(net(xyz, idx)[k] for k in ("rotations", "offsets")))
    assert (local[..., 1].abs() <= BAXTER.open_width / 2).all()  # the point between the pads
    assert (local[..., 2].abs() <= BAXTER.finger_width / 2).all()
    with pytest.raises(ValueError, match="head must be one of"):
        S4GNet("small", head="nowhere")


def test_a_grasp_is_centred_between_the_observed_points_under_its_pads():
    """`centre=1`: a TCP 12 mm off the middle of a 50 mm block along its closing line is moved
    onto it, one whose pads hang 14 mm off the block's end is moved onto the block; along the
    approach it stays; a grasp with nothing between its pads is left alone."""
    grid = np.stack(np.meshgrid(np.linspace(-0.01, 0.01, 5), np.linspace(-0.025, 0.025, 26),
                                np.linspace(-0.008, 0.008, 5), indexing="ij"), -1).reshape(-1, 3)
    policy = S4GPolicy(S4GNet("small"))  # centre=1 is the default
    rotations = np.stack([np.eye(3), flip(np.eye(3)), np.eye(3)])
    positions = np.array([[0.002, 0.012, 0.001], [0.0, -0.012, 0.012], [0.5, 0.5, 0.5]])
    centred = policy.to_centre(rotations, positions, grid)
    assert np.allclose(centred[:2, 1], 0.0, atol=1e-6) and np.allclose(centred[:2, 0], positions[:2, 0])
    assert centred[0, 2] == pytest.approx(0.0, abs=1e-6)  # the 16 mm block in the middle of the 20 mm pads
    assert centred[1, 2] <= 0.004 + 1e-6  # from 4 mm of the block between the pads to 12 mm of it
    assert np.array_equal(centred[2], positions[2])


def test_a_grasp_into_the_table_rests_on_it():
    """`rest` (the default): a grasp from above whose fingertips would reach 7.5 mm into the
    table is backed off along its approach until they rest at `table_mm` (1 mm), as the guarded
    descent stops them; one above it and a horizontal one are left alone; the table check asks
    that clearance."""
    down = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])  # approach -z, closing +x
    side = np.eye(3)  # approach +x
    policy = S4GPolicy(S4GNet("small"))
    rotations = np.stack([down, down, side])
    positions = np.array([[0.0, 0.0, 0.005], [0.0, 0.0, 0.05], [0.0, 0.0, 0.005]])
    rested = policy.to_table(rotations, positions)
    assert rested[0, 2] == pytest.approx(0.001 + BAXTER.pad_height) and np.allclose(rested[0, :2], 0.0)
    assert np.array_equal(rested[1:], positions[1:])
    assert policy.table_clearance == pytest.approx(0.001)
    assert not S4GPolicy(S4GNet("small"), table_mm=5, rest=False).rest_on_table  # as S4G decides


def test_algorithm_1_keeps_grasps_apart_unless_told_not_to():
    policy = S4GPolicy(S4GNet("small"), top=5, collision=False, min_score=0.0)
    base = np.eye(3)
    rotations = np.stack([base, flip(base), base, base])
    positions = np.array([[0, 0, 0.05], [0.001, 0, 0.05], [0.1, 0, 0.05], [0.1, 0.005, 0.05]])
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    assert policy.choose(scores, rotations, positions, np.zeros((0, 3))) == [0, 2]
    policy.nms = False
    assert policy.choose(scores, rotations, positions, np.zeros((0, 3))) == [0, 1, 2, 3]
    policy.max_tilt = math.radians(15)  # identity's approach is +x: horizontal, refused
    assert policy.choose(scores, rotations, positions, np.zeros((0, 3))) == []


def test_training_resumes_to_the_same_weights_and_refuses_other_labels(labels, tmp_path):
    def config(out):
        return S4GTrainConfig(labels=(str(labels / "labels"),), val=str(labels / "labels"), out=str(tmp_path / out),
                              epochs=2, batch_size=2, threads=1)

    train(config("straight"), progress=False)
    train(config("killed"), progress=False, stop_after=1)
    last = train(config("killed"), progress=False)
    assert {"val_class_accuracy", "val_rotation_error_deg", "val_translation_error_mm"} <= set(last)
    a, b = load_model(tmp_path / "straight" / "model.pt")[0], load_model(tmp_path / "killed" / "model.pt")[0]
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    assert (tmp_path / "killed" / "curve.png").stat().st_size > 0
    visible = LabelSetSpec.load(label_config(tmp_path, name="visible", scenes=1, geometry="visible"))
    run_labels(visible, tmp_path / "visible", progress=False)
    with pytest.raises(ConfigError, match="another labeller config"):
        load_clouds([str(labels / "labels"), str(tmp_path / "visible")], "small")


def test_analytic_labels_meet_physics(labels):
    agreement = run_agreement(labels / "labels", attempts=6, per_scene=2, progress=False)
    rows = agreement.rows
    assert len(rows) == 6 and agreement.scenes >= 3
    assert {r.analytic_score > 0 for r in rows} == {True, False}
    assert all(r.kind for r in rows)
    # the two labels agree where it matters: every analytic positive lifts in physics (99.0% at
    # scale), and the negatives fail more often than not (75% at scale)
    positives, negatives = [r for r in rows if r.analytic_score > 0], [r for r in rows if r.analytic_score <= 0]
    assert all(r.success for r in positives), [(r.analytic_score, r.kind) for r in positives]
    assert sum(r.success for r in negatives) < len(negatives) / 2


def test_the_executors_tolerance_is_measured_on_shifted_feasible_frames(labels, tmp_path):
    rows = run_tolerance(labels / "labels", frames=2, shifts_mm=(15,), per_scene=1, progress=False)
    assert len(rows) == 2 * (1 + 3 * 2) and {r.axis for r in rows} == {"none", "approach", "closing", "normal"}
    assert all(r.success for r in rows if r.axis == "none")  # as labelled, every one lifts
    # 15 mm out along the closing line puts a pad on the object: not every shifted grasp holds
    assert not all(r.success for r in rows if r.axis == "closing")
    md = tolerance_tables(rows, tmp_path, "tolerance")
    assert "| closing | +15 |" in md.read_text() and (tmp_path / "tolerance.png").stat().st_size > 0


def test_presets_are_the_papers_and_ours():
    paper = PRESETS["paper"]
    assert (paper.points, paper.centroids, paper.radii, paper.neighbours) == (25600, (5120, 1024, 256),
                                                                              (0.02, 0.08, 0.32), 64)


def test_pile_labels_do_not_depend_on_which_worker_labelled_what(tmp_path):
    """Pile scene 1's capsule, labelled after scene 0's in the same worker, once got that capsule's
    grasps (the labeller's cache knew objects by name and scale alone): one worker and two agree."""
    config = replace(LabelSetSpec.load("s4g/labels_pile"), scenes=2)
    for workers in (1, 2):
        run_labels(config, tmp_path / f"w{workers}", progress=False, pool=workers)
    with (LabelStore.open(tmp_path / "w1", readonly=True) as one,
          LabelStore.open(tmp_path / "w2", readonly=True) as two):
        assert one.scene_indices() == two.scene_indices() == [0, 1]
        assert one.fingerprint() == two.fingerprint()


def test_primitives_of_one_shape_and_other_sizes_get_grasps_of_their_own():
    """Primitives of one name come in many sizes (pile scene 2 holds three cylinders): each gets
    its own surface, while a mesh is still known by name and scale (drop label sets unchanged)."""
    small = ObjectSpec(shape="box", size=(0.03, 0.03, 0.06))
    large = replace(small, size=(0.05, 0.04, 0.1))
    mesh = ObjectSpec(shape="urdf", urdf=str(random_urdf_path(1)), scale=0.7, name="random_urdfs/001")
    assert object_identity(mesh) == "random_urdfs/001@0.7"
    labeller = SceneLabeller(LabelSetSpec(scene="random_train1"))
    try:
        for spec in (small, large):
            surface = labeller.grasps_of(labeller.world.add_object(spec)).surface
            assert np.allclose(np.ptp(surface.points, axis=0), spec.size, atol=0.006)
        assert len(labeller.cache) == 2
    finally:
        labeller.world.close()


def test_the_labellers_object_caches_are_bounded_and_what_they_let_go_comes_back_the_same(monkeypatch):
    """A drawn scale makes most objects new to the next scene, so the caches keep the least
    recently used few (`CACHED_OBJECTS`); an object let go is recomputed bit for bit."""
    from selfsup_grasp.learners.s4g.jobs import label_sets

    monkeypatch.setattr(label_sets, "CACHED_OBJECTS", 2)
    labeller = SceneLabeller(LabelSetSpec(scene="random_train1"))
    try:
        boxes = [labeller.world.add_object(ObjectSpec(shape="box", size=(0.03, 0.03, 0.03 + 0.01 * k)))
                 for k in range(3)]
        first = labeller.grasps_of(boxes[0])
        for box in boxes[1:]:
            labeller.grasps_of(box)
        assert len(labeller.cache) == len(labeller.surfaces) == 2  # the first box let go
        again = labeller.grasps_of(boxes[0])
        assert again is not first and np.array_equal(again.rotations, first.rotations)
        assert np.array_equal(again.surface.points, first.surface.points)
    finally:
        labeller.world.close()


def test_a_primitive_label_set_made_before_they_were_known_by_size_is_not_resumed(tmp_path):
    from selfsup_grasp.learners.s4g.jobs.label_sets import open_label_store

    pile, drop = LabelSetSpec.load("s4g/labels_pile"), LabelSetSpec.load("s4g/labels_small")
    assert pile.identity()["primitives_known_by_size"] and "primitives_known_by_size" not in drop.identity()
    old = {k: v for k, v in pile.identity().items() if k != "primitives_known_by_size"}
    LabelStore.resume_or_create(tmp_path / "old", old, {}).close()
    with pytest.raises(StoreError, match="primitives_known_by_size"):
        open_label_store(pile, tmp_path / "old")
