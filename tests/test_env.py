import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import selfsup_grasp  # noqa: F401  (registers the envs)
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.geometry import rotvec_from_matrix, top_down_matrix

IDS = ["selfsup_grasp/TabletopGrasp-v0", "selfsup_grasp/TabletopGrasp6DoF-v0"]
CYLINDER = {"shape": "cylinder", "size": [0.05, 0.08], "position": [0.05, 0.0]}


@pytest.fixture
def env():
    e = gym.make(IDS[0], render_mode="rgb_array")
    yield e
    e.close()


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_check_env(env_id):
    e = gym.make(env_id)
    check_env(e.unwrapped, skip_render_check=True)
    e.close()


def test_same_seed_same_observations_and_rewards():
    envs = [gym.make(IDS[0]) for _ in range(2)]
    observations = [e.reset(seed=7)[0] for e in envs]
    assert all(np.array_equal(observations[0][k], observations[1][k]) for k in ("rgb", "depth"))
    rng = np.random.default_rng(0)
    for _ in range(4):
        action = envs[0].action_space.sample() if rng.random() < 0.3 else np.array([0.0, 0.0, 1.0], np.float32)
        results = [e.step(action) for e in envs]
        (o1, r1, t1, u1, i1), (o2, r2, t2, u2, i2) = results
        assert np.array_equal(o1["rgb"], o2["rgb"]) and np.array_equal(o1["depth"], o2["depth"])
        assert (r1, t1, u1, i1["lifted_truth"]) == (r2, t2, u2, i2["lifted_truth"])
    for e in envs:
        e.close()


def test_exact_scene_grasp_and_clutter_removal(env):
    obs, info = env.reset(seed=0, options={"objects": [CYLINDER]})
    assert obs["rgb"].dtype == np.uint8 and obs["depth"].dtype == np.float32
    assert info["intrinsics"].shape == (3, 3) and info["extrinsics"].shape == (4, 4)
    obs, reward, terminated, truncated, info = env.step(np.array([0.05, 0.0, 0.4], np.float32))
    assert reward == 1.0 and info["success"] and info["lifted_truth"] and info["valid"]
    assert info["object_id"] == 0
    assert terminated and not truncated and info["objects_left"] == 0  # the table is clear
    image = env.render()
    assert image.shape == obs["rgb"].shape and image.dtype == np.uint8


def test_an_attempt_is_a_step_typed_both_ways():
    """The runners' `attempt(action) -> GraspOutcome` and Gymnasium's `step(array)` are one grasp:
    the same outcome from the same scene, the action held to the action space as a step holds it."""
    from selfsup_grasp.core.grasps import PlanarGrasp

    envs = [gym.make(IDS[0]).unwrapped for _ in range(2)]
    for e in envs:
        e.reset(seed=0, options={"objects": [CYLINDER]})
    outcome = envs[0].attempt(PlanarGrasp(0.0, 0.0, 0.05, 0.0, 0.4))
    _, reward, terminated, truncated, info = envs[1].step(np.array([0.05, 0.0, 0.4], np.float32))  # the space's dtype
    assert (outcome.success, outcome.kind, outcome.reason) == (bool(reward), info["kind"], info["reason"])
    assert np.array_equal(outcome.pose.position, info["grasp_position"])
    assert (envs[0].terminated, envs[0].truncated) == (terminated, truncated) == (True, False)
    far = envs[0].action_space.high[0] + 0.5  # beyond the reach: held to its edge, not refused
    envs[0].reset(seed=0, options={"objects": [CYLINDER]})
    assert envs[0].attempt(PlanarGrasp(0.0, 0.0, far, 0.0, 0.4)).pose.position[0] == pytest.approx(
        envs[0].action_space.high[0], abs=1e-6)
    for e in envs:
        e.close()


def test_missed_grasp_truncates_at_the_step_limit():
    e = gym.make(IDS[0], max_attempts=2)
    e.reset(seed=0, options={"objects": [CYLINDER]})
    results = [e.step(np.array([-0.15, -0.15, 0.0], np.float32)) for _ in range(2)]
    assert [r[1] for r in results] == [0.0, 0.0]
    assert results[0][3] is False and results[1][3] is True and results[1][2] is False
    e.close()


def test_six_dof_top_down_matches_planar():
    e = gym.make(IDS[1])
    e.reset(seed=0, options={"objects": [CYLINDER]})
    action = np.r_[0.05, 0.0, 0.05, rotvec_from_matrix(top_down_matrix(0.4))].astype(np.float32)
    _, reward, terminated, _, info = e.step(action)
    assert reward == 1.0 and terminated
    assert info["grasp_rotation"] == pytest.approx(top_down_matrix(0.4), abs=1e-6)
    e.close()


@pytest.mark.parametrize("action, match", [
    ([math.nan, 0.0, 0.0], "finite"),
    ([0.0, 0.0, 4.0], "outside the action space"),
    ([1.0, 0.0, 0.0], "outside the action space"),
    ([0.0, 0.0], "shape"),
])
def test_bad_actions_raise(env, action, match):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(np.array(action, np.float32))


def test_bad_object_list_names_the_field(env):
    with pytest.raises(ConfigError, match=r"objects'\]\[0\]: a box needs size of 3 values"):
        env.reset(options={"objects": [{"shape": "box", "size": [0.1, 0.1]}]})
    with pytest.raises(ConfigError, match="unknown key 'colour'"):
        env.reset(options={"objects": [{"shape": "sphere", "size": [0.05], "colour": "red"}]})


def test_step_before_reset_raises():
    e = gym.make(IDS[0]).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        e.step(np.zeros(3, np.float32))
    e.close()


def test_spaces_pickle():
    e = gym.make(IDS[0])
    assert pickle.loads(pickle.dumps(e.unwrapped.action_space)) == e.unwrapped.action_space
    e.close()
