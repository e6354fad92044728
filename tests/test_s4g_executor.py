"""The S4G labeller's executor model: the grasp `sim.grasp` performs, judged on points (where
the guarded descent stops, what each pad meets, the friction cone), and keys that see every
labeller setting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from selfsup_grasp.core.gripper import BAXTER
from selfsup_grasp.learners.s4g.executor_model import execute_frames
from selfsup_grasp.learners.s4g.labels import REJECTS, LabelSettings, judge_grasp
from selfsup_grasp.learners.s4g.surface import Surface
from selfsup_grasp.sim.grasp import PROTOCOL

BOX = (0.05, 0.09, 0.04)
"""A box on the table: 5 cm across x (graspable), 9 cm along y (wider than the open gripper)."""


def box_surface(size=BOX, step=0.004) -> Surface:
    """Points on the faces of an axis-aligned box standing on z = 0, with outward normals."""
    half = np.array(size) / 2
    centre = np.array([0.0, 0.0, half[2]])
    points, normals = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            others = [a for a in range(3) if a != axis]
            u = np.arange(-half[others[0]], half[others[0]] + 1e-9, step)
            v = np.arange(-half[others[1]], half[others[1]] + 1e-9, step)
            uu, vv = np.meshgrid(u, v)
            p = np.zeros((uu.size, 3))
            p[:, axis] = sign * half[axis]
            p[:, others[0]], p[:, others[1]] = uu.ravel(), vv.ravel()
            n = np.zeros_like(p)
            n[:, axis] = sign
            points.append(p + centre)
            normals.append(n)
    return Surface(np.concatenate(points), np.concatenate(normals))


def top_down(theta: float) -> np.ndarray:
    """Approach straight down, closing at angle theta from world x."""
    closing = np.array([math.cos(theta), math.sin(theta), 0.0])
    approach = np.array([0.0, 0.0, -1.0])
    return np.stack([approach, closing, np.cross(approach, closing)], axis=1)


def verdict(rotation, position, surface=None, settings=LabelSettings()):
    surface = surface or box_surface()
    out = execute_frames(rotation[None], np.asarray(position, float)[None], surface.points, surface.normals,
                         np.zeros(len(surface.points), int), BAXTER, settings)
    return REJECTS[int(out.reject[0])], out


def test_the_models_lengths_are_the_protocols():
    settings = LabelSettings()
    assert settings.approach_distance == PROTOCOL.pregrasp_distance
    assert settings.guarded_distance == PROTOCOL.contact_zone


def tilted(degrees: float) -> np.ndarray:
    """Approach tilted in the closing plane: the right finger lower than the left."""
    t = math.radians(degrees)
    approach, closing = np.array([math.sin(t), 0.0, -math.cos(t)]), np.array([math.cos(t), 0.0, math.sin(t)])
    return np.stack([approach, closing, np.cross(approach, closing)], axis=1)


def test_the_guarded_descent_stops_on_the_table_and_the_grasp_is_the_stopped_pose():
    # straight down with the pad tips 12.5 mm in the table: both fingers pressed on it, neither closes
    assert verdict(top_down(0.0), (0.0, 0.0, 0.0))[0] == "fingers blocked on descent"
    # tilted 15 degrees: the lower finger meets the table first, the gripper stops there and closes
    rotation, commanded = tilted(15), np.array([0.0, 0.0, 0.005])
    reason, out = verdict(rotation, commanded)
    assert reason == "feasible" and 0.0 < out.advance[0] < LabelSettings().guarded_distance
    assert np.allclose(out.positions[0], commanded - rotation[:, 0] * out.advance[0])
    assert BOX[0] < out.width[0] < BAXTER.open_width  # the box section's extreme points along the tilted axis
    again, replay = verdict(rotation, out.positions[0])  # a label re-executed stops where it starts closing
    assert again == "feasible" and replay.advance[0] == pytest.approx(0.0, abs=1e-9)
    # met before the guarded stretch: the fast descent crashes into the table
    assert verdict(top_down(0.0), (0.0, 0.0, -0.04))[0] == "table"
    # commanded with the fingertips just above the table: nothing met, the grasp as commanded
    reason, out = verdict(top_down(0.0), (0.0, 0.0, BAXTER.pad_height + 0.002))
    assert reason == "feasible" and out.advance[0] == 0.0 and out.quality[0] == pytest.approx(1.0)


def test_fingers_that_land_on_the_object_are_blocked_and_a_crash_is_a_collision():
    assert verdict(top_down(math.pi / 2), (0.0, 0.0, 0.03))[0] == "fingers blocked on descent"  # 9 cm: too wide
    assert verdict(top_down(math.pi / 2), (0.0, 0.0, 0.0))[0] == "collision"  # 4 cm into it at speed


def test_a_thin_span_and_a_slanted_pair_are_rejected():
    thin = box_surface((0.03, 0.09, 0.04))
    assert verdict(top_down(0.0), (0.0, 0.0, 0.02), thin)[0] == "too thin or too wide"
    # the closing axis turned off the faces: the pads meet them at their edges, so the line
    # between the first contacts stays in the friction cone, and the faces' normals decide
    narrow = box_surface((0.05, 0.03, 0.04))
    slanted = top_down(math.radians(50)), (0.0, 0.0, 0.02), narrow
    assert verdict(*slanted)[0] == "feasible"  # a patch at a corner averages two faces' normals
    assert verdict(*slanted, settings=LabelSettings(normal_cone=10))[0] == "not antipodal"
    assert verdict(top_down(math.radians(10)), (0.0, 0.0, 0.02), narrow, LabelSettings(normal_cone=10))[0] \
        == "feasible"


def test_nothing_between_the_pads_and_a_palm_stop():
    assert verdict(top_down(0.0), (0.2, 0.0, 0.02))[0] == "too few points"
    tall = box_surface((0.05, 0.05, 0.2))
    top = tall.points[:, 2].max()
    reason, out = verdict(top_down(0.0), (0.0, 0.0, 0.13), tall)  # the palm meets the top 2.5 mm early: it stops
    assert reason == "feasible" and out.advance[0] == pytest.approx(0.0025, abs=1e-6)
    assert out.positions[0, 2] == pytest.approx(top - (BAXTER.finger_length - BAXTER.pad_height), abs=1e-6)
    assert verdict(top_down(0.0), (0.0, 0.0, 0.1), tall)[0] == "collision"  # the palm meets it at speed


def test_both_rule_sets_judge_any_grasp_and_s4gs_stay_as_they_were():
    surface = box_surface()
    owners = np.zeros(len(surface.points), int)
    rotation, position = top_down(0.0), np.array([0.0, 0.0, 0.03])
    assert judge_grasp(rotation, position, surface, owners, BAXTER, LabelSettings())[0] == 0
    s4g = LabelSettings(rules="s4g")
    assert (s4g.depths, s4g.perturbation, s4g.table_clearance, s4g.width_margin, s4g.target) == \
        ((0.0, 0.01), 0.005, 0.005, 0.004, "vertical")
    # S4G's grown solids reach 5 mm towards the table from tips 17.5 mm above it: still clear
    assert judge_grasp(rotation, position, surface, owners, BAXTER, s4g)[0] == 0
    assert judge_grasp(rotation, np.array([0.0, 0.0, 0.015]), surface, owners, BAXTER, s4g)[0] == REJECTS.index("table")


def test_bad_settings_are_clear_errors():
    with pytest.raises(ValueError, match="rules must be one of executor, s4g"):
        LabelSettings(rules="mine")
    with pytest.raises(ValueError, match="normal_cone"):
        LabelSettings(normal_cone=95)
    with pytest.raises(ValueError, match="friction"):
        LabelSettings(friction=0)


@pytest.mark.slow
def test_calibration_rows_repeat_for_any_worker_count_and_the_tables_say_what_they_measured(tmp_path):
    from selfsup_grasp.learners.s4g.jobs.calibration import CalibrationConfig, calibration_tables, run_calibration

    config = CalibrationConfig(scene="random_train1", seed=3, per_scene=3)
    one, two = run_calibration(config, 2, 1, progress=False), run_calibration(config, 2, 2, progress=False)
    assert len(one) == 6 and [(r.scene_index, r.success, r.verdicts) for r in one] == \
        [(r.scene_index, r.success, r.verdicts) for r in two]
    assert all(np.allclose(a.rotation, b.rotation) for a, b in zip(one, two))
    assert all(len(r.verdicts) == 2 and r.kind for r in one)
    md = calibration_tables(one, ["executor", "s4g"], tmp_path, "tiny")
    text = md.read_text()
    assert "precision" in text and "| executor | 6 |" in text and "| s4g | 6 |" in text
    assert (tmp_path / "calibration_attempts.csv").read_text().count("\n") == 7


def test_a_label_set_made_under_one_rule_set_is_refused_under_another(tmp_path):
    from selfsup_grasp.data.trial_store import StoreError
    from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec, open_label_store
    from selfsup_grasp.learners.s4g.label_store import LabelStore

    released = LabelSetSpec(scene="random_train1", labels=LabelSettings(rules="s4g"))
    LabelStore.resume_or_create(tmp_path / "old", released.identity(), {}).close()
    with pytest.raises(StoreError, match=r"different config \(labels\.depths: \[0.0, 0.006, 0.012\] here"):
        open_label_store(LabelSetSpec(scene="random_train1"), tmp_path / "old")
    assert LabelSetSpec().identity()["labels"]["depths"] == [0.0, 0.006, 0.012]  # the resolved values, stored


def test_the_policy_moves_a_grasp_to_the_observed_surface_and_measures_what_its_pads_hold():
    from selfsup_grasp.core.gripper_boxes import check_frames
    from selfsup_grasp.learners.s4g.net import S4GNet
    from selfsup_grasp.learners.s4g.policy import S4GPolicy

    policy = S4GPolicy(S4GNet("small"), surface_mm=10, min_width_mm=38)
    top = 0.04  # the observed top of a 40 mm wide object, 20 mm deep
    cloud = np.array([[x, y, top] for x in np.linspace(-0.02, 0.02, 11) for y in np.linspace(-0.01, 0.01, 5)])
    rotation = top_down(0.0)[None]
    moved = policy.to_surface(rotation, np.array([[0.0, 0.0, 0.2]]), cloud)
    assert moved[0, 2] == pytest.approx(top - 0.01 + BAXTER.pad_height)  # the fingertips 10 mm past the top
    assert policy.to_surface(rotation, np.array([[0.3, 0.0, 0.2]]), cloud)[0, 2] == 0.2  # nothing ahead: unchanged
    def span(rotation):
        return check_frames(rotation, moved, cloud, None, policy.boxes, np.zeros((1, 3)), None, span=True).closing_span

    assert span(rotation)[0] == pytest.approx(0.04)
    assert span(top_down(math.pi / 2)[None])[0] == pytest.approx(0.02)  # the 20 mm side: thinner than closed
    with pytest.raises(ValueError, match="surface_mm >= 0"):
        S4GPolicy(S4GNet("small"), surface_mm=-1)
