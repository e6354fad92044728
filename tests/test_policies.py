"""The Policy seam: every method behind one interface, named one way, run by one runner."""

from __future__ import annotations

import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.geometry import CameraSpec
from selfsup_grasp.core.grasps import PlanarGrasp
from selfsup_grasp.pipeline.robot_tests import EpisodeRule, RobotTest, clutter_removal, grasp_outcomes
from selfsup_grasp.policies.base import Decision, Observation, Policy
from selfsup_grasp.policies.random_policy import RandomPlanarPolicy
from selfsup_grasp.policies.registry import PolicySpec, make_policy, parse_spec

ARCHITECTURE = Path(__file__).resolve().parents[1] / "ARCHITECTURE.md"


def documented_policy() -> type[Policy]:
    """The twenty-line example policy of ARCHITECTURE.md, executed as written."""
    blocks = re.findall(r"```python\n(.*?)```", ARCHITECTURE.read_text(), re.S)
    namespace: dict = {}
    exec(next(b for b in blocks if "class BiggestRegionPolicy" in b), namespace)  # noqa: S102 - our own doc
    return namespace["BiggestRegionPolicy"]


def test_the_documented_policy_runs_through_the_robot_tests():
    test = RobotTest("exact_box_cylinder")
    try:
        episode = test.episode(documented_policy()(), seed=0, index=0, rule=EpisodeRule(max_attempts=3))
    finally:
        test.close()
    assert episode.objects == 2 and 1 <= len(episode.executed) <= 3
    assert all(a.processing_ms > 0 for a in episode.attempts)
    # the ending the runner reports is the one the attempts show
    ends = {"cleared": episode.removed == 2, "attempt cap": len(episode.executed) == 3 and episode.removed < 2,
            "consecutive failures": False}  # the rule allows 3 attempts and no failure limit
    assert ends.get(episode.end, False), (episode.end, episode.removed, len(episode.executed))


def test_policy_specs_read_one_way_everywhere():
    assert parse_spec("random") == PolicySpec("random", "random", None, ())
    cnn = parse_spec("cnn:runs/m/model.pt?rerank=1&mode=dense")  # read once: its options already typed
    assert (cnn.name, cnn.target, cnn.options) == ("cnn", "runs/m/model.pt", (("rerank", True), ("mode", "dense")))
    assert str(cnn) == "cnn:runs/m/model.pt?rerank=1&mode=dense" and parse_spec(cnn) is cnn
    assert parse_spec("heuristic?samples=200").options == (("samples", 200),)
    assert pickle.loads(pickle.dumps(cnn)) == cnn  # what a driver hands its workers
    # ... which build it in a fresh process, where no plugin has registered its policies yet
    script = ("import pickle, sys; from selfsup_grasp.policies.registry import PolicySpec; "
              "print(pickle.loads(sys.stdin.buffer.read()).build().name)")
    built = subprocess.run([sys.executable, "-c", script], input=pickle.dumps(parse_spec("heuristic?samples=20")),
                           capture_output=True, timeout=120)
    assert built.returncode == 0 and built.stdout.decode().strip() == "heuristic?samples=20", built.stderr[-800:]
    for spec, match in [("nope", "unknown policy 'nope'"), ("cnn", "needs a model file"),
                        ("random:x.pt", "takes no target"), ("random?speed=3", "unknown option 'speed'"),
                        ("cnn:missing.pt", "no such model file"),
                        ("random?blind=maybe", r"option 'blind' = 'maybe' is not a switch"),
                        ("heuristic?samples=2.5", r"option 'samples' = '2.5' is not an int"),
                        ("analytic-view?normal_radius_mm=wide", r"'normal_radius_mm' = 'wide' is not a float")]:
        with pytest.raises(ConfigError, match=match):
            make_policy(spec)
    policy = make_policy("random?blind=0")
    assert policy.name == "random?blind=0" and policy.blind is False  # "0" is off, not a truthy string
    assert make_policy("random?blind=on").blind is True
    assert make_policy("heuristic?samples=200").samples == 200


def test_a_policy_that_sees_nothing_ends_the_episode_instead_of_grasping_blind():
    camera = CameraSpec()
    empty = Observation(np.zeros((240, 320, 3), np.uint8), np.full((240, 320), 0.7, np.float32), camera.intrinsics,
                        camera.world_from_camera, ((-0.2, 0.2), (-0.2, 0.2)), ())
    decision = RandomPlanarPolicy().act(empty)
    assert decision.action is None and "no foreground region" in decision.reason
    assert isinstance(RandomPlanarPolicy(blind=True).act(empty).action, PlanarGrasp)  # collection still grasps


class AlwaysMisses(Policy):
    """Grasps a corner of the table, where nothing ever is."""

    def act(self, observation: Observation) -> Decision:
        return Decision(PlanarGrasp(0.0, 0.0, -0.19, -0.19, 0.0), score=0.5)


def test_clutter_removal_ends_after_k_consecutive_failures_and_says_so():
    episodes = clutter_removal(AlwaysMisses(), "exact_box_cylinder", runs=1, seed=0,
                               rule=EpisodeRule(max_attempts=10, max_consecutive_failures=2), progress=False)
    assert [e.end for e in episodes] == ["consecutive failures"] and len(episodes[0].executed) == 2
    assert episodes[0].removed == 0 and all(not a.success for a in episodes[0].attempts)


def test_heuristic_policy_grasps_the_box_across_its_width():
    wins = grasp_outcomes("exact_box_cylinder", 2, 0, make_policy("heuristic"), progress=False)
    assert wins.dtype == bool and wins.any()


def test_the_cnn_policy_does_not_repeat_a_failure_in_an_unchanged_scene():
    import math

    import torch

    from selfsup_grasp.learners.pinto_gupta.graspnet import GraspNet
    from selfsup_grasp.learners.pinto_gupta.policy import CnnPolicy

    torch.manual_seed(0)
    net = GraspNet("small").eval()
    with torch.no_grad():
        net.fc8.weight.mul_(300)  # scores that vary
    test = RobotTest("exact_box_cylinder")
    try:
        obs, info = test.env.reset(seed=0)
        observation = test.observation(test.env.frame)
    finally:
        test.close()
    for avoid, moves in ((True, True), (False, False)):
        policy = CnnPolicy(net, 60.0, samples=200, avoid_failures=avoid)
        policy.reset(0)
        first = policy.act(observation)
        policy.feedback(first, success=False)
        policy.reset(0) if not avoid else None
        second = policy.act(observation)
        a, b = first.action, second.action
        apart = math.hypot(a.x - b.x, a.y - b.y) > 0.015 or abs((a.theta - b.theta + math.pi / 2) % math.pi
                                                                 - math.pi / 2) > math.radians(20)
        assert apart == moves, (avoid, a, b)


def test_clutter_scenes_reach_the_whole_table_the_camera_sees():
    from selfsup_grasp.env import TabletopGraspEnv
    from selfsup_grasp.sim.scene import SceneSpec, camera_table_view

    spec = SceneSpec.load("clutter_test10")
    (x0, x1), (y0, y1) = camera_table_view(spec.camera)
    assert x0 < spec.workspace.x[0] - 0.1 and y1 > spec.workspace.y[1] + 0.1  # wider than the drop area
    env = TabletopGraspEnv("clutter_test5")
    try:
        assert env.action_space.low[:2] == pytest.approx([x0, y0])
        assert env.action_space.high[:2] == pytest.approx([x1, y1])
        _, info = env.reset(seed=0)
        assert info["objects_out_of_reach"] == 0 and info["objects_fallen"] == 0
    finally:
        env.close()
    assert SceneSpec.load("random_train5").reach_bounds == ((-0.2, 0.2), (-0.2, 0.2))  # campaigns: the drop area


def plain(episodes):
    """Episodes without their decision times (which differ run to run)."""
    from dataclasses import asdict

    return [{**asdict(e), "attempts": [{**asdict(a), "processing_ms": 0, "inference_ms": 0} for a in e.attempts]}
            for e in episodes]


MISSES_RULE = EpisodeRule(max_attempts=4, max_consecutive_failures=2)


@pytest.fixture(scope="module")
def robot_tests_here():
    """Single grasps and clutter runs in this process: what every pool must give."""
    return (grasp_outcomes("random_test1", 4, 5000, "random", progress=False),
            plain(clutter_removal(AlwaysMisses(), "exact_box_cylinder", runs=2, seed=0, rule=MISSES_RULE,
                                  progress=False)),
            clutter_removal("random", "clutter_test5", runs=3, seed=7000, progress=False))


@pytest.mark.slow
@pytest.mark.parametrize("pool", ["2 workers", "ray"])
def test_robot_tests_give_the_same_episodes_on_any_pool(pool, request, robot_tests_here, monkeypatch):
    """Single grasps and clutter runs on 2 local processes (a worker SIGKILLed on each job's
    second task) or Ray actors equal those run here."""
    from selfsup_grasp.pipeline.workers import KILL_TASK, Pool

    if pool != "ray":
        monkeypatch.setenv(KILL_TASK, "1")
    if pool == "ray":
        request.getfixturevalue("ray_local")
    there = Pool(2, "ray" if pool == "ray" else "local")
    singles, misses, random_here = robot_tests_here
    assert np.array_equal(grasp_outcomes("random_test1", 4, 5000, "random", progress=False, pool=there), singles)
    if pool != "ray":  # a Policy object travels to local workers (Ray's would not find this test module)
        theirs = clutter_removal(AlwaysMisses(), "exact_box_cylinder", runs=2, seed=0, rule=MISSES_RULE,
                                 progress=False, pool=there)
        assert plain(theirs) == misses
    random_there = clutter_removal("random", "clutter_test5", runs=3, seed=7000, progress=False, pool=there)
    assert plain(random_there) == plain(random_here) and sum(len(e.executed) for e in random_here) >= 3


@pytest.mark.slow
def test_the_oracle_sweep_lifts_the_box_and_cylinder_the_same_on_any_pool():
    from selfsup_grasp.pipeline.ceiling import oracle_bound

    here = oracle_bound("exact_box_cylinder", 2, 0, points=2, progress=False)
    assert here.objects == 4 and here.liftable >= 2 and here.attempts >= here.objects
    assert oracle_bound("exact_box_cylinder", 2, 0, points=2, progress=False, pool=2) == here


@pytest.mark.slow
def test_the_labellers_frames_lift_what_a_sparse_planar_sweep_misses():
    """The SE(3) ceiling's candidate frames: S4G's labeller on the complete scene, best first."""
    from selfsup_grasp.core.config import ConfigError
    from selfsup_grasp.pipeline.ceiling import SweepJob, oracle_bound

    bound = oracle_bound("clutter_test5", 1, 7000, points=1, progress=False, frames=8, frames_from="s4g-frames")
    assert bound.objects == 5 and bound.liftable < 5  # one pixel x 18 angles misses some of the five
    assert bound.by_frames > 0 and bound.liftable_any_pose == bound.liftable + bound.by_frames
    assert bound.attempts > bound.liftable
    with pytest.raises(ConfigError, match="no learner provides privileged 'nope'"):
        oracle_bound("clutter_test5", 1, 7000, points=1, progress=False, frames=1, frames_from="nope")
    with pytest.raises(ValueError, match="needs frames_from"):
        SweepJob("clutter_test5", 7000, 1, frames=2)


@pytest.mark.slow
def test_the_first_grasps_sheet_draws_each_policy_on_the_same_scenes(tmp_path):
    from PIL import Image

    from selfsup_grasp.pipeline.grasp_pictures import first_grasps_sheet

    path = first_grasps_sheet("exact_box_cylinder", ["random", "heuristic"], 0, 2, tmp_path / "sheet.png")
    image = np.asarray(Image.open(path).convert("RGB")).astype(int)
    assert image.shape[0] > 200 and image.shape[1] > 300
    from selfsup_grasp.viz import GREEN, RED

    drawn = sum(int((np.abs(image - np.array(c)).sum(-1) < 40).sum()) for c in (GREEN, RED))
    assert drawn > 50  # grasps were drawn (the objects' own red is (204, 51, 51), further than 40 away)
