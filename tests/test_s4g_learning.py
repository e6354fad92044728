"""What makes S4G learn: a label target set by the geometry (not by the pair sampler), grouping
that does not depend on point density, the ceilings of its labels as policies, the offline
metric that judges a policy's grasps with the labeller, and clear errors for the new options."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.geometry import pose_matrix
from selfsup_grasp.core.gripper import BAXTER
from selfsup_grasp.core.gripper_boxes import rotation_distance
from selfsup_grasp.learners.s4g.data import CloudSamples, SceneLabels, make_batch, scene_labels
from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec, run_labels
from selfsup_grasp.learners.s4g.label_store import LabelStore
from selfsup_grasp.learners.s4g.labels import (
    LabelSettings,
    judge_frames,
    object_grasps,
    scene_frames,
    view_labels,
)
from selfsup_grasp.learners.s4g.net import (
    PRESETS,
    S4GNet,
    batch_indices,
    cloud_indices,
    gram_schmidt,
    input_rows,
    s4g_loss,
    voxel_cloud,
)
from selfsup_grasp.learners.s4g.offline import settings_of, top_grasp_feasibility
from selfsup_grasp.learners.s4g.policy import AnalyticViewPolicy, OraclePolicy, S4GPolicy
from selfsup_grasp.learners.s4g.surface import sample_surface
from selfsup_grasp.pipeline.robot_tests import RobotTest
from selfsup_grasp.policies.base import Policy
from selfsup_grasp.policies.registry import make_policy
from selfsup_grasp.sim.objects import ObjectSpec
from selfsup_grasp.sim.scene import SceneSpec, World
from selfsup_grasp.sim.shapes import collision_parts

pytestmark = pytest.mark.slow  # physics, training or subprocesses: `make test-fast` leaves it out

BOX = (0.05, 0.09, 0.04)


@pytest.fixture(scope="module")
def box_surface():
    world = World(SceneSpec.load("random_train1"))
    obj = world.add_object(ObjectSpec(shape="box", size=BOX, position=(0.0, 0.0, 0.2)))
    surface = sample_surface(collision_parts(world, obj), LabelSettings().voxel, np.random.default_rng(0))
    world.close()
    return surface


def labels_with_pair_seed(surface, settings: LabelSettings, seed: int):
    """The box lying on the table, labelled with contact pairs drawn from `seed`."""
    grasps = object_grasps(surface, BAXTER, settings, np.random.default_rng(seed))
    pose = pose_matrix((0.0, 0.0, BOX[2] / 2), (0.0, 0.0, 0.0, 1.0))
    top = surface.points[surface.points[:, 2] > BOX[2] / 2 - 0.002] + pose[:3, 3]  # what a camera above sees
    frames, complete = scene_frames([(0, grasps, pose)], top, np.zeros(len(top), int), BAXTER, settings)
    return view_labels(frames, complete, top, BAXTER, settings)


def test_frames_below_the_table_get_their_exact_codes_when_asked(box_surface):
    """The labeller leaves the points test out for frames that reach below the table (their
    score is 0 either way); asked, it tells those that also collide ('collision' ranks first)."""
    s4g = LabelSettings(rules="s4g")
    grasps = object_grasps(box_surface, BAXTER, s4g, np.random.default_rng(1))
    poses = [pose_matrix((x, 0.0, BOX[2] / 2), (0.0, 0.0, 0.0, 1.0)) for x in (0.0, 0.1)]  # two boxes side by side
    placed = [(i, grasps, pose) for i, pose in enumerate(poses)]
    view = np.zeros((0, 3))
    full, _ = scene_frames(placed, view, np.zeros(0, int), BAXTER, s4g)
    quick, _ = scene_frames(placed, view, np.zeros(0, int), BAXTER, s4g, test_below_table=False)
    assert np.array_equal(quick.score, full.score) and (full.score > 0).any()
    below = quick.untested
    assert (full.reject[below] == 2).any() and (full.reject[below] == 3).any()  # both codes among them
    assert np.all(quick.reject[below] == 3)
    assert np.array_equal(quick.rejects(np.arange(len(full.score))), full.reject)
    assert np.array_equal(full.rejects(np.arange(5)), full.reject[:5])


def disagreement(a, b) -> tuple[float, float, float]:
    """Share of points whose feasibility differs; median rotation (deg) and centre (mm) change."""
    both = (a.classes > 0) & (b.classes > 0)
    turn = np.degrees(rotation_distance(a.rotations[both].astype(float), b.rotations[both].astype(float)))
    moved = 1000 * np.linalg.norm(a.offsets[both] - b.offsets[both], axis=1)
    return float(np.mean((a.classes > 0) != (b.classes > 0))), float(np.median(turn)), float(np.median(moved))


@pytest.mark.parametrize("rules", ["s4g", pytest.param("executor", marks=pytest.mark.xfail(
    strict=True, reason="issue 34, open: the executor rules admit pairs up to 60 degrees off the faces' normals, and "
                        "the 5 mm width steps do not tell a pair turned 24 degrees from a square one: the kept frame "
                        "turns 21 degrees between sampler seeds on this box (experiments/results/s4g_executor/"
                        "label_consistency.md)"))])
def test_the_label_target_is_the_geometrys_not_the_samplers(box_surface, rules):
    labels = [labels_with_pair_seed(box_surface, LabelSettings(rules=rules), seed) for seed in (1, 2, 3)]
    assert np.mean(labels[0].classes > 0) > 0.5  # the top of a 5 cm wide box is graspable
    for other in labels[1:]:
        flipped, turn, moved = disagreement(labels[0], other)
        # what is left: pairs up to 13 degrees off the faces' normals pass the antipodal test
        assert flipped < 0.05 and turn < 12.0 and moved < 6.0, (flipped, turn, moved)
    best = [labels_with_pair_seed(box_surface, LabelSettings(rules=rules, target="best"), seed) for seed in (1, 2)]
    assert disagreement(*best)[1] > 20.0  # S4G's rule: a coin toss between the box's two grasps
    # the kept grasp closes across the 5 cm side (the narrowest), from straight above
    kept = labels[0].rotations[labels[0].classes > 0]
    assert np.median(np.abs(kept[:, 0, 1])) > 0.95 and np.median(-kept[:, 2, 0]) > 0.95


def test_a_points_choices_hold_the_other_samplers_target(box_surface):
    """Where the target itself is the sampler's (the executor rules, above), the grasps a point
    keeps are not: the first seed's target lies near one of the second seed's choices, which
    is what the loss asks of the net (the nearest choice)."""
    settings = LabelSettings(choices=8)
    labels = [labels_with_pair_seed(box_surface, settings, seed) for seed in (1, 2)]
    plain = labels_with_pair_seed(box_surface, LabelSettings(), 1)
    assert np.array_equal(labels[0].rotations, plain.rotations) and np.array_equal(labels[0].classes, plain.classes)
    assert labels[0].rotation_choices.shape == (len(plain.points), 8, 3, 3) and plain.rotation_choices is None
    assert np.array_equal(labels[0].rotation_choices[:, 0], plain.rotations)
    both = (labels[0].classes > 0) & (labels[1].classes > 0)
    target = labels[0].rotations[both].astype(float)[:, None]
    nearest = np.degrees(rotation_distance(target, labels[1].rotation_choices[both].astype(float)).min(axis=1))
    turned = np.degrees(rotation_distance(target[:, 0], labels[1].rotations[both].astype(float)))
    assert np.median(nearest) < 0.75 * np.median(turned), (np.median(nearest), np.median(turned))
    # training on the first choice alone (`S4GTrainConfig.choices` = 1) sees the one-target set
    one = {"view_points": plain.points, "classes": plain.classes, "scores": plain.scores,
           "rotations": plain.rotations, "offsets": plain.offsets}
    stored = {**one, "rotation_choices": labels[0].rotation_choices.astype(np.float16),
              "offset_choices": labels[0].offset_choices.astype(np.float16)}
    first, single = scene_labels(stored, 0.005, choices=1), scene_labels(one, 0.005)
    assert first.rotations.shape[1] == 1 and np.array_equal(first.rotations, single.rotations)
    assert np.array_equal(first.offsets, single.offsets)
    assert scene_labels(stored, 0.005).rotations.shape[1] == 8


def test_anchored_targets_put_each_point_on_its_pads_mid_plane(box_surface):
    """`anchor`: a point's frame is slid across its pads onto the point and kept where the
    executor model says the slid frame still holds: on the top of a box most are (the pads cover
    the box's 9 cm length anywhere), the rest as the sampler left them; the rotations, classes
    and which points are positive do not change."""
    plain = labels_with_pair_seed(box_surface, LabelSettings(choices=4), 1)
    anchored = labels_with_pair_seed(box_surface, LabelSettings(choices=4, anchor=True), 1)
    assert np.array_equal(plain.rotation_choices, anchored.rotation_choices)
    assert np.array_equal(plain.classes > 0, anchored.classes > 0)
    positive = plain.classes > 0

    def across(labels):
        return 1000 * np.abs(np.einsum("nkj,nkj->nk", labels.offset_choices, labels.rotation_choices[..., :, 2]))

    assert np.median(across(plain)[positive]) > 2.0  # the sampler spreads the pads across the point
    assert np.mean(across(anchored)[positive] < 0.01) > 0.6  # anchored, most lie on the mid-plane
    with pytest.raises(ValueError, match="anchor needs the executor rules"):
        LabelSettings(rules="s4g", anchor=True)


def test_the_loss_takes_the_choice_nearest_the_prediction():
    """A prediction equal to any of a point's choices costs no rotation or translation; with one
    choice the loss is the single-target loss exactly."""
    torch.manual_seed(0)
    n, k = 5, 3
    out = {"logits": torch.randn(1, n, 4), "rotations": gram_schmidt(torch.randn(1, n, 6)),
           "offsets": 0.01 * torch.randn(1, n, 3)}
    classes, scores = torch.full((1, n), 3), torch.ones(1, n)
    others = gram_schmidt(torch.randn(1, n, k, 6))
    rotations = torch.cat([others[:, :, :1], out["rotations"].unsqueeze(2), others[:, :, 2:]], dim=2)
    offsets = torch.cat([torch.zeros(1, n, 1, 3), out["offsets"].unsqueeze(2), torch.ones(1, n, 1, 3)], dim=2)
    _, parts = s4g_loss(out, classes, scores, rotations, offsets)
    assert parts["rotation"] < 1e-10 and parts["translation"] < 1e-10
    single = s4g_loss(out, classes, scores, others[:, :, 0], offsets[:, :, 0])
    assert torch.equal(single[0], s4g_loss(out, classes, scores, others[:, :, :1], offsets[:, :, :1])[0])
    assert single[1]["rotation"] > 0.1
    with pytest.raises(ValueError, match="choices"):
        LabelSettings(choices=2, target="best")


def test_grouping_reaches_its_radius_whatever_the_density():
    rng = np.random.default_rng(0)
    cloud = np.concatenate([rng.normal(c, 0.015, (150, 3)) for c in ([0, 0, 0.03], [0.1, 0.05, 0.02])])
    cloud = voxel_cloud(cloud.astype(np.float32), PRESETS["small"].voxel).points
    assert np.array_equal(voxel_cloud(np.tile(cloud, (4, 1)), PRESETS["small"].voxel).points, cloud)
    preset, n = PRESETS["small"], len(cloud)
    torch.manual_seed(0)
    net = S4GNet("small").eval()

    def features(points, distinct):
        idx = batch_indices([cloud_indices(points, preset, distinct)])
        with torch.no_grad():
            return net(torch.from_numpy(points[None]), idx)["logits"][0, :n]

    rows, distinct = input_rows(n, preset, rng)
    assert distinct == n and np.array_equal(rows[:n], np.arange(n))
    tiled = cloud[rows]
    shuffled = cloud[np.r_[np.arange(n), rng.choice(n, preset.points - n)]]  # other repeats, same cloud
    assert torch.allclose(features(tiled, n), features(shuffled, n), atol=1e-5)
    # counting the repeats as points (the old grouping) changes what a point's group holds
    assert not torch.allclose(features(tiled, n), features(shuffled, None), atol=1e-3)


def test_a_level_groups_as_pointnet_does_and_a_batch_is_as_wide_as_its_largest_cloud():
    """The set abstraction's first layer, computed per point and gathered, is PointNet++'s MLP
    over each neighbour's [(p - c) / r, f(p)]; and a batch cut to its largest cloud gives its
    real points the outputs of the batch padded to the net's rows."""
    rng = np.random.default_rng(1)
    preset = PRESETS["small"]
    torch.manual_seed(0)
    net = S4GNet("small", "anchored").eval()
    clouds = [voxel_cloud(rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.04], (n, 3)).astype(np.float32),
                          preset.voxel).points for n in (400, 900)]
    idx = batch_indices([cloud_indices(clouds[1], preset)])
    xyz = torch.from_numpy(clouds[1][None])
    centres = torch.gather(xyz, 1, idx["centroids"][0][..., None].expand(-1, -1, 3))
    near = xyz[0][idx["neighbours"][0][0]][None]
    rows = torch.cat([(near - centres.unsqueeze(2)) / preset.radii[0], near], dim=-1)
    with torch.no_grad():
        textbook = net.sa[0](rows).max(dim=2).values
        assert torch.allclose(net.set_abstraction(0, xyz, xyz, centres, idx["neighbours"][0]), textbook, atol=1e-5)

    def labelled(points):
        n = len(points)
        return SceneLabels(points, rng.integers(0, 4, n), rng.uniform(0, 1, n).astype(np.float32),
                           np.tile(np.eye(3, dtype=np.float32), (n, 1, 1, 1)), np.zeros((n, 1, 3), np.float32),
                           np.tile(np.float32([0, 0, 1]), (n, 1)))

    samples = CloudSamples([labelled(c) for c in clouds], "small", {})
    samples.draw(None)
    cut = make_batch(samples, np.array([0, 1]), None)
    assert cut[0].shape[1] == max(len(c) for c in clouds) < preset.points
    with torch.no_grad():
        out = net(cut[0], cut[1])
        for k, cloud in enumerate(clouds):  # each cloud alone, padded to the net's rows by repeats
            rows = samples.rows[k]
            alone = net(torch.from_numpy(cloud[rows][None]), batch_indices([samples.indices[k]]))
            real = cut[6][k]
            assert real.sum() == len(cloud)
            for key in ("logits", "rotations", "offsets"):
                assert torch.allclose(out[key][k][real], alone[key][0][:len(cloud)], atol=1e-4), key


def test_the_ceilings_on_a_tiny_scene():
    test = RobotTest("random_test1", "pose")
    try:
        obs, info = test.env.reset(seed=0, options={"objects": [{"shape": "box", "size": list(BOX),
                                                                  "position": [0.0, 0.0], "mass": 0.2}]})
        oracle = OraclePolicy()
        with pytest.raises(ValueError, match="complete scene"):
            oracle.act(test.observation(test.env.frame))
        observation = test.observation(test.env.frame, oracle.privileged)
        decision = oracle.act(observation)
        assert decision.action is not None and decision.score > 0.5
        _, reward, *_ = test.env.step(decision.action.as_array())
        assert reward > 0  # the labeller's best frame lifts the box
        obs, info = test.env.reset(seed=0, options={"objects": [{"shape": "box", "size": list(BOX),
                                                                  "position": [0.0, 0.0], "mass": 0.2}]})
        seen = AnalyticViewPolicy().act(test.observation(test.env.frame))
        # the box's long sides show at the edge of the view: enough for one antipodal pair
        assert seen.action is not None and abs(seen.action.rotation[1, 1]) < 0.2  # closing across the 5 cm
        _, reward, *_ = test.env.step(seen.action.as_array())
        assert reward > 0
    finally:
        test.close()


class StoredFrames(Policy):
    """A stand-in S4G policy whose grasps are a label store's own candidate frames."""

    kind = "pose"

    def __init__(self, store: LabelStore, feasible: bool):
        super().__init__()
        self.store, self.feasible, self.scene = store, feasible, 0

    def reset(self, seed):
        self.scene = int(seed)

    def grasps(self, cloud):
        a = self.store.scene(self.scene).arrays
        pick = np.flatnonzero((a["frame_scores"] > 0) == self.feasible)[:10]
        return a["frame_scores"], a["frame_rotations"].astype(float), a["frame_positions"].astype(float), list(pick)

    def act(self, observation):
        raise NotImplementedError


def test_the_offline_metric_judges_as_the_labeller(tmp_path):
    config = LabelSetSpec(name="offline", scene="random_train1", scenes=3, seed=5,
                         labels=LabelSettings(max_pairs=24))
    run_labels(config, tmp_path / "labels", progress=False)
    with LabelStore.open(tmp_path / "labels", readonly=True) as store:
        assert settings_of(store.identity) == config.labels
        good = top_grasp_feasibility(StoredFrames(store, True), str(tmp_path / "labels"))
        bad = top_grasp_feasibility(StoredFrames(store, False), str(tmp_path / "labels"))
        a = store.scene(0).arrays
        verdict, _ = judge_frames(a["frame_rotations"].astype(float), a["frame_positions"].astype(float),
                                  a["complete"], a["complete_owners"], BAXTER, config.labels, a["complete_normals"])
        assert np.array_equal(verdict == 0, a["frame_scores"] > 0)
    assert good.top.n > 0 and good.top.k == good.top.n
    assert bad.top.n > 0 and bad.top.k == 0 and sum(bad.rejects.values()) == bad.top.n
    with pytest.raises(ValueError, match="needs an S4G policy"):
        top_grasp_feasibility(OraclePolicy(), str(tmp_path / "labels"))


def test_bad_options_are_clear_errors():
    with pytest.raises(ValueError, match="min_closing >= 0"):
        S4GPolicy(S4GNet("small"), min_closing=-1)
    with pytest.raises(ValueError, match="max_candidates >= top"):
        S4GPolicy(S4GNet("small"), top=10, max_candidates=5)
    with pytest.raises(ValueError, match="target must be one of normal, vertical, best"):
        LabelSettings(target="nearest")
    with pytest.raises(ValueError, match="tilt_bin"):
        LabelSettings(tilt_bin=0)
    with pytest.raises(ConfigError, match="max_tilt"):
        make_policy("s4g-oracle?max_tilt=200")
    with pytest.raises(ConfigError, match="takes no target"):
        make_policy("analytic-view:runs/x")
    with pytest.raises(ConfigError, match="normal_radius_mm"):
        make_policy("analytic-view?normal_radius_mm=0")
    points = np.random.default_rng(0).uniform(-0.05, 0.05, (64, 3)).astype(np.float32)
    idx = batch_indices([cloud_indices(points, PRESETS["small-normals"])])
    with pytest.raises(ValueError, match="needs the points' normals"):
        S4GNet("small-normals")(torch.from_numpy(points[None]), idx)
    with pytest.raises(ValueError, match="distinct rows"):
        cloud_indices(points, PRESETS["small"], distinct=65)
