"""Physical self-supervision for S4G: trials override the analytic labels around their grasp,
hard negatives weigh Gamma, and a staged run lands its trials on the label set's own scenes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec, run_labels
from selfsup_grasp.learners.s4g.jobs.stages import S4GStagesSpec, run_s4g_stages, stage_report
from selfsup_grasp.learners.s4g.net import s4g_loss
from selfsup_grasp.learners.s4g.physical import TOP_CLASS, OverrideCounts, PhysicalTrial, apply_trials
from selfsup_grasp.learners.s4g.train import S4GTrainConfig, train
from selfsup_grasp.policies.random_policy import rotation_about

DOWN = rotation_about(np.array([0.0, 0.0, -1.0]), 0.0)  # approach straight down, closing along +x
TURNED = rotation_about(np.array([0.0, 0.0, -1.0]), np.pi / 2)  # the same, closing along y


def tiny_scene():
    """Two clusters of points 10 cm apart, each 2 cm across: where one grasp's pads close, and elsewhere."""
    rng = np.random.default_rng(0)
    here = rng.uniform(-0.01, 0.01, (40, 3)) + [0.0, 0.0, 0.03]
    there = rng.uniform(-0.01, 0.01, (40, 3)) + [0.1, 0.0, 0.03]
    points = np.r_[here, there].astype(np.float32)
    n = len(points)
    classes = np.zeros(n, np.int64)
    classes[:20] = 2  # positives whose grasp is the executed one
    classes[20:30] = 1  # positives of another grasp: turned by 90 degrees
    classes[40:60] = 3  # elsewhere
    rotations = np.tile(DOWN, (n, 1, 1)).astype(np.float32)
    rotations[20:30] = TURNED
    offsets = (np.array([0.0, 0.0, 0.03]) - points).astype(np.float32)
    offsets[40:] = (np.array([0.1, 0.0, 0.03]) - points[40:]).astype(np.float32)
    scores = np.where(classes > 0, classes / 3, 0).astype(np.float32)
    return points, classes, scores, rotations, offsets, np.ones(n, np.float32)


def test_a_failure_overrides_the_labels_of_its_grasp_only_and_a_hard_one_weighs_gamma():
    points, classes, scores, rotations, offsets, weights = tiny_scene()
    failed = PhysicalTrial(0, DOWN, np.array([0.0, 0.0, 0.03]), False, chooser_score=0.8)
    counts = OverrideCounts()
    apply_trials(points, classes, scores, rotations, offsets, weights, [failed], 3.0, 0.5, counts)
    assert np.all(classes[:20] == 0) and np.all(weights[:20] == 3.0)  # the executed grasp: a hard negative
    assert np.all(classes[20:30] == 1) and np.all(weights[20:30] == 1.0)  # another grasp there: untouched
    assert np.all(weights[30:40] == 3.0)  # negatives there stay negative, now hard
    assert np.all(classes[40:60] == 3) and np.all(weights[40:] == 1.0)  # nothing elsewhere
    assert counts.flipped_to_negative == 20 and counts.hard_negatives == 1
    soft = PhysicalTrial(0, DOWN, np.array([0.0, 0.0, 0.03]), False, chooser_score=0.2)
    points, classes, scores, rotations, offsets, weights = tiny_scene()
    apply_trials(points, classes, scores, rotations, offsets, weights, [soft], 3.0, 0.5, OverrideCounts())
    assert np.all(classes[:20] == 0) and np.all(weights[:40] == 1.0)


def test_a_lift_makes_its_grasp_a_top_positive_where_the_labeller_said_no():
    points, classes, scores, rotations, offsets, weights = tiny_scene()
    lifted = PhysicalTrial(0, DOWN, np.array([0.0, 0.0, 0.03]), True, chooser_score=float("nan"))
    counts = OverrideCounts()
    apply_trials(points, classes, scores, rotations, offsets, weights, [lifted], 3.0, 0.5, counts)
    assert np.all(classes[30:40] == TOP_CLASS) and np.allclose(rotations[30:40], DOWN)
    assert np.allclose(points[30:40] + offsets[30:40], [0.0, 0.0, 0.03], atol=1e-6)
    assert np.all(classes[20:30] == 1)  # the other grasp keeps its label
    assert counts.flipped_to_positive == 10 and counts.hard_negatives == 0


def test_weights_leave_out_unlabelled_points_and_scale_hard_negatives():
    torch.manual_seed(0)
    n = 50
    out = {"logits": torch.randn(1, n, 4), "rotations": torch.eye(3).repeat(1, n, 1, 1),
           "offsets": torch.zeros(1, n, 3)}
    classes = torch.randint(0, 4, (1, n))
    scores = classes.float() / 3
    rotations, offsets = torch.eye(3).repeat(1, n, 1, 1), torch.zeros(1, n, 3)
    plain, _ = s4g_loss(out, classes, scores, rotations, offsets)
    ones, _ = s4g_loss(out, classes, scores, rotations, offsets, weights=torch.ones(1, n))
    assert torch.equal(plain, ones)
    weights = torch.ones(1, n)
    weights[0, :10] = 0
    masked, _ = s4g_loss(out, classes, scores, rotations, offsets, weights=weights)
    other = classes.clone()
    other[0, :10] = 3 - other[0, :10]
    assert torch.equal(masked, s4g_loss(out, other, other.float() / 3, rotations, offsets, weights=weights)[0])
    negative = int(torch.nonzero(classes[0] == 0)[0, 0])
    hard = torch.ones(1, n)
    hard[0, negative] = 3.0
    assert s4g_loss(out, classes, scores, rotations, offsets, weights=hard)[1]["feasible"] != \
        s4g_loss(out, classes, scores, rotations, offsets)[1]["feasible"]


@pytest.mark.slow
def test_a_staged_run_lands_its_trials_on_the_label_scenes_and_resumes(tmp_path):
    labels = tmp_path / "labels"
    run_labels(LabelSetSpec(name="tiny", scene="random_train1", scenes=3, seed=3), labels, progress=False)
    train(S4GTrainConfig(labels=(str(labels),), out=str(tmp_path / "s0"), epochs=1), progress=False)
    spec = S4GStagesSpec(name="tiny", labels=str(labels), stage0=str(tmp_path / "s0" / "model.pt"), trials=[6],
                         epochs=[1], physical_only_epochs=1)
    stages = run_s4g_stages(spec, tmp_path / "run", progress=False)
    assert [s.name for s in stages] == ["stage0", "stage1", "physical_only"]
    assert [s.attempts for s in stages] == [0, 6, 6] and all(s.model.is_file() for s in stages)
    with TrialStore.open(stages[1].campaign / DB_NAME, readonly=True) as store:
        t = store.trials()
        fingerprint = store.fingerprint()
    assert set(t["grasp_kind"]) == {"pose"} and set(t["scene_index"]) == {0, 1, 2}
    assert all(v for v in t["analytic_verdict"])
    assert set(t["policy"]) <= {f"s4g:{spec.stage0}?{spec.choose}", "random-pose"}  # random where the net saw none
    stages_md, agreement_md, _ = stage_report(spec, stages, tmp_path / "run")
    assert len(stages_md.read_text().splitlines()) == 4 + 3 and "| stage1 | 3 | 6 |" in stages_md.read_text()
    assert len(agreement_md.read_text().splitlines()) == 4 + 2
    again = run_s4g_stages(spec, tmp_path / "run", progress=False)  # everything done: reused as it is
    assert [s.model for s in again] == [s.model for s in stages]
    with TrialStore.open(stages[1].campaign / DB_NAME, readonly=True) as store:
        assert store.count() == 6 and store.fingerprint() == fingerprint
    with pytest.raises(ConfigError, match="physical_only needs trial folders"):
        S4GTrainConfig(labels=(str(labels),), out=str(tmp_path / "x"), physical_only=True)
    with pytest.raises(ConfigError, match="one entry per stage"):
        replace(spec, epochs=[1, 1])
