import numpy as np
import pytest
from scipy import stats as sps

from analysis import stats


def test_iqm_trims_a_quarter_each_end():
    x = np.array([0.0, 1, 2, 3, 4, 5, 6, 100])  # 8 runs: drop 2 lowest and 2 highest
    assert stats.iqm(x) == pytest.approx(np.mean([2, 3, 4, 5]))
    # A list of per-task arrays is pooled before trimming.
    assert stats.iqm([x[:3], x[3:]]) == pytest.approx(3.5)


def test_bootstrap_interval_contains_iqm_and_is_reproducible():
    rng = np.random.default_rng(1)
    per_task = [rng.uniform(0.2, 0.9, size=5) for _ in range(6)]
    point = stats.iqm(per_task)
    low, high = stats.stratified_bootstrap_ci(per_task, "iqm")
    assert low < point < high
    assert (low, high) == stats.stratified_bootstrap_ci(per_task, "iqm")  # fixed seed
    m_low, m_high = stats.stratified_bootstrap_ci(per_task, "mean")
    assert m_low < stats.mean_of_task_means(per_task) < m_high


def test_bootstrap_needs_two_runs_per_task():
    low, high = stats.stratified_bootstrap_ci([np.array([0.5, 0.6]), np.array([0.7])])
    assert np.isnan(low) and np.isnan(high)
    assert np.isnan(stats.stratified_bootstrap_ci([])[0])


def test_probability_of_improvement_hand_examples():
    hi, lo = [np.array([5.0, 6, 7])], [np.array([1.0, 2])]
    assert stats.probability_of_improvement(hi, lo) == 1.0
    assert stats.probability_of_improvement(lo, hi) == 0.0
    assert stats.probability_of_improvement([np.array([1.0, 1])], [np.array([1.0])]) == 0.5  # ties count 1/2
    # Averaged over tasks: task 1 all better (1.0), task 2: 3 of 4 pairs better (0.75).
    x = [np.array([5.0, 6]), np.array([2.0, 4])]
    y = [np.array([1.0, 2]), np.array([1.0, 3])]
    assert stats.probability_of_improvement(x, y) == pytest.approx((1.0 + 0.75) / 2)


def test_vectorised_poi_matches_mann_whitney_and_ci_brackets_it():
    rng = np.random.default_rng(2)
    x = [rng.normal(0.6, 0.1, 5) for _ in range(3)]
    y = [rng.normal(0.5, 0.1, 4) for _ in range(3)]
    expected = np.mean([sps.mannwhitneyu(a, b).statistic / (len(a) * len(b)) for a, b in zip(x, y)])
    assert stats._poi_stat(*x, *y) == pytest.approx(expected)
    assert stats.probability_of_improvement(x, y) == pytest.approx(expected)
    low, high = stats.probability_of_improvement_ci(x, y)
    assert 0 <= low <= expected <= high <= 1


def test_the_one_mean_interval_is_scipys_t_interval_from_its_minimum():
    seeds = np.array([733.3, 427.4, 735.7, 610.0, 690.0, 702.0, 655.0, 640.0, 720.0, 590.0])
    want = sps.ttest_1samp(seeds, 0.0).confidence_interval(0.95)
    assert stats.mean_interval(seeds) == pytest.approx((want.low, want.high))
    assert stats.supports_mean_interval(8) and not stats.supports_mean_interval(7)
    assert stats.no_interval_why(7, minimum=stats.ONE_MEAN_MIN_SEEDS) == "n = 7 < 8 seeds: no interval"


def test_the_interval_rule_wants_seven_seeds_on_every_side():
    assert stats.supports_interval(7, 10) and not stats.supports_interval(7, 6) and not stats.supports_interval()
    assert stats.no_interval_why(3, 2) == "n = 3 vs 2 < 7 seeds: no interval"
    assert stats.no_interval_why(1, what="P(X > Y)") == "n = 1 < 7 seeds: no P(X > Y)"
    assert stats.seeds_text([733.3, 427.4, 735.7]) == "n = 3: 733, 427, 736"


def test_welch_and_paired_intervals_match_scipys_t_tests():
    x = np.array([733.3, 427.4, 735.7, 610.0, 690.0, 702.0, 655.0])
    y = np.array([452.9, 773.6, 362.6, 500.0, 480.0, 700.0, 455.0, 610.0])
    welch = sps.ttest_ind(x, y, equal_var=False).confidence_interval(0.95)
    assert stats.difference_interval(x, y) == pytest.approx((welch.low, welch.high))
    paired = sps.ttest_rel(x, y[:7]).confidence_interval(0.95)
    assert stats.difference_interval(x, y[:7], paired=True) == pytest.approx((paired.low, paired.high))
