"""The statistics every table reports: Wilson intervals and paired comparisons."""

import numpy as np
import pytest

from selfsup_grasp.evaluation.stats import PairedComparison, Rate


def test_wilson_interval_of_a_known_rate():
    rate = Rate(784, 1000)
    lo, hi = rate.interval
    assert rate.value == 0.784 and lo == pytest.approx(0.7575, abs=5e-4) and hi == pytest.approx(0.8083, abs=5e-4)
    assert Rate(0, 10).interval[0] == 0.0 and np.isnan(Rate(0, 0).value)


def test_paired_comparison_counts_only_disagreements():
    a = np.array([1] * 50 + [0] * 44 + [1] * 57 + [0] * 849, bool)
    b = np.array([1] * 50 + [1] * 44 + [0] * 57 + [0] * 849, bool)
    c = PairedComparison.of(a, b)
    assert (c.n, c.b_only, c.a_only) == (1000, 44, 57)
    assert c.difference == pytest.approx(-0.013)
    assert c.p_value == pytest.approx(0.2323, abs=1e-4)  # exact binomial test of 44 of 101
    lo, hi = c.interval
    assert lo < c.difference < hi and hi - lo < 0.05  # far narrower than two separate Wilson intervals


def test_paired_comparison_of_large_samples_and_bad_input():
    assert PairedComparison(20000, 1200, 1300).p_value == pytest.approx(0.0477, abs=1e-4)  # no float overflow
    assert PairedComparison(10, 0, 0).p_value == 1.0
    with pytest.raises(ValueError, match="same points"):
        PairedComparison.of(np.ones(3, bool), np.ones(4, bool))


def test_score_report_tells_calibration_from_ranking():
    from selfsup_grasp.learners.pinto_gupta.dataset import GraspSamples
    from selfsup_grasp.learners.pinto_gupta.evaluate import score_report

    n = 200
    labels = np.r_[np.ones(n // 2), np.zeros(n // 2)].astype(np.float32)
    theta = np.full(n, np.deg2rad(45.0))  # bin 4
    samples = GraspSamples([], [], [], np.zeros(n, int), np.zeros(n), np.zeros(n), theta, labels,
                           np.ones(n, np.float32), np.array([f"f:{i}" for i in range(n)]), patch_px=64.0)
    ranking = np.r_[np.linspace(0.30, 0.45, n // 2), np.linspace(0.05, 0.29, n // 2)]  # perfect order, all below 0.5
    scores = np.zeros((n, 18))
    scores[:, 4] = ranking
    report = score_report(scores, samples, oracle={})
    assert report.accuracy.value == 0.5 and report.recall.value == 0.0  # 0.5 calls every point a failure
    assert report.auc == 1.0 and report.best_threshold[1] == 1.0 and 0.29 <= report.best_threshold[0] < 0.30
    assert report.correct.sum() == n // 2 and abs(report.mean_score - ranking.mean()) < 1e-9
