"""The suites' statistics (``train.statistics``): rliable's estimates on data whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from train import statistics


def test_normalised_auc_is_the_mean_height_of_the_curve_over_its_span() -> None:
    assert statistics.normalised_auc([0, 100, 200], [0.0, 1.0, 1.0]) == pytest.approx(0.75)
    assert statistics.normalised_auc([0, 100, 300], [0.0, 1.0, 1.0]) == pytest.approx((0.5 * 100 + 200) / 300)
    assert statistics.normalised_auc([50, 150], [0.2, 0.4]) == pytest.approx(0.3)  # the span, not from 0
    assert statistics.normalised_auc([0], [0.4]) == 0.4
    assert statistics.final_score([0.0, 0.1, 0.5, 0.6, 0.7]) == pytest.approx(0.6)


def test_iqm_trims_a_quarter_at_each_end_and_its_ci_holds_it() -> None:
    scores = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 0.3, 0.5]  # sorted: 0 .2 .3 .4 .5 .6 .8 1; the middle four average 0.45
    e = statistics.iqm(scores)
    assert e.value == pytest.approx(0.45) and 0.0 <= e.low < e.value < e.high <= 1.0
    assert statistics.iqm(scores) == e  # seeded: the same table every time
    assert statistics.iqm([0.7]) == statistics.Estimate(0.7, 0.7, 0.7)
    m = statistics.mean([0.0, 1.0, 1.0, 1.0])
    assert m.value == pytest.approx(0.75) and 0.0 <= m.low < 0.75 < m.high <= 1.0  # never outside [0, 1]


def test_probability_of_improvement_counts_seed_pairs_and_ties_half() -> None:
    x, y = [0.9, 0.5, 0.7], [0.6, 0.6, 0.8]  # x beats y in 3 + 0 + 2 of 9 pairs
    imp = statistics.probability_of_improvement(x, y)
    assert imp.probability.value == pytest.approx(5 / 9) and imp.seeds == (3, 3)
    assert imp.probability.low <= 5 / 9 <= imp.probability.high
    assert statistics.probability_of_improvement([0.6, 0.6], [0.6, 0.6]).probability.value == 0.5
    better = statistics.probability_of_improvement([0.9, 0.8, 0.95], [0.5, 0.6, 0.4])
    assert better.probability.value == 1.0 and better.p_value == pytest.approx(0.05)  # 1 of the 20 splits of 3 + 3
    worse = statistics.probability_of_improvement([0.5, 0.6, 0.4], [0.9, 0.8, 0.95])
    assert worse.probability.value == 0.0 and worse.p_value == pytest.approx(1.0)


def test_holm_multiplies_the_kth_smallest_p_by_m_minus_k_and_keeps_the_order() -> None:
    assert statistics.holm([0.01, 0.04, 0.03, 0.2]) == pytest.approx([0.04, 0.09, 0.09, 0.2])
    assert statistics.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0]) and statistics.holm([]) == []


def test_iqm_curve_and_performance_profile() -> None:
    table = np.array([[0.0, 0.5, 1.0], [0.0, 0.7, 1.0], [0.0, 0.6, 0.8], [0.0, 0.9, 0.9]])
    mid, low, high = statistics.iqm_curve(table)
    assert mid == pytest.approx([0.0, 0.65, 0.95])  # the middle two of four at each evaluation
    assert (low <= mid + 1e-12).all() and (mid <= high + 1e-12).all() and low[0] == high[0] == 0.0
    profiles, bands = statistics.performance_profile({"a": [0.1, 0.5, 0.9], "b": [0.2, 0.3, 0.4]},
                                                     np.array([0.0, 0.35, 0.6]))
    assert profiles["a"] == pytest.approx([1.0, 2 / 3, 1 / 3]) and profiles["b"] == pytest.approx([1.0, 1 / 3, 0.0])
    assert bands["a"].shape == (2, 3)


def test_the_bootstraps_are_seeded_whatever_numpys_global_state_and_leave_it_as_it_was() -> None:
    """rliable draws from numpy's global RNG: a table must not depend on what ran before it in the process."""
    x, y = [0.753, 0.809, 0.87], [0.751, 0.831, 0.772]
    np.random.seed(1)
    first = statistics.probability_of_improvement(x, y), statistics.iqm(x)
    after = np.random.random()
    np.random.seed(1)
    statistics.probability_of_improvement(x, y)
    assert np.random.random() == after  # the caller's stream goes on where it was
    np.random.seed(2)
    assert (statistics.probability_of_improvement(x, y), statistics.iqm(x)) == first
