"""Statistics over seeds, from ``rliable`` (Agarwal et al., NeurIPS 2021) and ``statsmodels``.

A suite's claims rest on a handful of runs per cell, and win rates are bounded: a Student-t interval on three
runs spans more than [0, 1]. rliable's stratified bootstrap gives intervals that stay in range and the
interquartile mean (IQM), which a single outlying seed moves less than the mean. Comparisons use the
probability of improvement P(X > Y) (the Mann–Whitney statistic over all seed pairs), with a bootstrap CI and the
one-sided Mann–Whitney p-value, Holm-corrected over the comparisons that share a reference.

The primary score of a run is the normalised area under its deterministic evaluation curve (sample efficiency);
the secondary one is the mean of its last three evaluations (final performance).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

AGGREGATE_REPS = 10_000
"""Bootstrap replications of an aggregate's CI (IQM, mean)."""
COMPARISON_REPS = 2_000
"""Bootstrap replications of a probability of improvement's CI and of a curve's bands (rliable's examples)."""
SEED = 0
"""Seed of every bootstrap, so that a table is the same on every run of it."""
FINAL_EVALUATIONS = 3
"""Evaluations averaged into a run's final score."""


def normalised_auc(steps: Sequence[int], values: Sequence[float]) -> float:
    """Area under ``values`` over ``steps`` (trapezoids) divided by the span of ``steps``: 1 means the best score
    from the first evaluation on; a single evaluation is its own value."""
    x, y = np.asarray(steps, dtype=float), np.asarray(values, dtype=float)
    if len(x) < 2 or x[-1] == x[0]:
        return float(y[-1])
    return float(np.trapezoid(y, x) / (x[-1] - x[0]))


def final_score(values: Sequence[float]) -> float:
    """The mean of the last ``FINAL_EVALUATIONS`` evaluations."""
    return float(np.mean(np.asarray(values, dtype=float)[-FINAL_EVALUATIONS:]))


def _estimates(data: dict, func, reps: int) -> tuple[dict, dict]:
    from rliable import library as rly

    logging.getLogger("absl").setLevel(logging.WARNING)  # rliable logs every estimate at INFO
    # rliable's stratified bootstraps draw from numpy's global RNG (np.random.choice), whatever random_state says:
    # seed it for the estimate and give the caller's state back
    state = np.random.get_state()
    np.random.seed(SEED)
    try:
        return rly.get_interval_estimates(data, func, reps=reps)
    finally:
        np.random.set_state(state)


@dataclass(frozen=True)
class Estimate:
    """A point estimate and its 95% stratified-bootstrap CI."""

    value: float
    low: float
    high: float


def _aggregate(scores: Sequence[float], name: str) -> Estimate:
    """rliable's ``aggregate_<name>`` of one score per run, with its CI (one run: no interval)."""
    from rliable import metrics

    func = getattr(metrics, f"aggregate_{name}")
    x = np.asarray(scores, dtype=float).reshape(-1, 1)
    point = float(func(x))
    if len(x) < 2:
        return Estimate(point, point, point)
    _, ci = _estimates({"x": x}, lambda s: np.array([func(s)]), AGGREGATE_REPS)
    return Estimate(point, float(ci["x"][0, 0]), float(ci["x"][1, 0]))


def iqm(scores: Sequence[float]) -> Estimate:
    """The interquartile mean of one score per run, with its CI (one run: no interval)."""
    return _aggregate(scores, "iqm")


def mean(scores: Sequence[float]) -> Estimate:
    """The mean of one score per run, with its CI (one run: no interval)."""
    return _aggregate(scores, "mean")


@dataclass(frozen=True)
class Improvement:
    """P(X > Y) over the seed pairs of two cells, its CI, and the one-sided Mann–Whitney p-value of P > ½."""

    probability: Estimate
    p_value: float
    seeds: tuple[int, int]


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> Improvement:
    """How likely a run of X scores above a run of Y (ties count ½), with its bootstrap CI and p-value."""
    from rliable import metrics
    from scipy.stats import mannwhitneyu

    a, b = np.asarray(x, dtype=float).reshape(-1, 1), np.asarray(y, dtype=float).reshape(-1, 1)
    point = float(metrics.probability_of_improvement(a, b))
    _, ci = _estimates({"xy": [a, b]}, metrics.probability_of_improvement, COMPARISON_REPS)
    p = float(mannwhitneyu(a[:, 0], b[:, 0], alternative="greater").pvalue)
    low, high = np.ravel(ci["xy"])
    return Improvement(Estimate(point, float(low), float(high)), p, (len(a), len(b)))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (statsmodels), which keeps the family-wise error."""
    from statsmodels.stats.multitest import multipletests

    if not p_values:
        return []
    return [float(p) for p in multipletests(list(p_values), method="holm")[1]]


def iqm_curve(table: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IQM over runs at each evaluation of ``table`` (runs, evaluations), with its bootstrap band: ``(iqm, low,
    high)`` (one run: no band)."""
    from rliable import metrics

    scores = table[:, None, :]  # (runs, tasks=1, evaluations)
    point = np.array([metrics.aggregate_iqm(scores[..., j]) for j in range(table.shape[1])])
    if table.shape[0] < 2:
        return point, point, point
    _, ci = _estimates({"x": scores},
                       lambda s: np.array([metrics.aggregate_iqm(s[..., j]) for j in range(s.shape[-1])]),
                       COMPARISON_REPS)
    return point, ci["x"][0], ci["x"][1]


def performance_profile(scores: dict[str, Sequence[float]], taus: np.ndarray) -> tuple[dict, dict]:
    """The fraction of runs of each entry scoring above each of ``taus`` (rliable's score distributions), with
    bootstrap bands: ``(profiles, bands)`` by entry."""
    from rliable import library as rly

    data = {k: np.asarray(v, dtype=float).reshape(-1, 1) for k, v in scores.items()}
    return _estimates(data, lambda s: rly.score_distributions(s, taus), COMPARISON_REPS)
