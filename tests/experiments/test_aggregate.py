"""Means and 95 % bootstrap intervals, checked by hand on fixed numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from riskmarl.experiments.aggregate import Curve, curve
from riskmarl.experiments.reproduce import convergence_epoch
from riskmarl.stats import (
    Estimate,
    aggregate,
    bootstrap_band,
    bootstrap_ci,
    estimate,
    estimate_of,
)


def test_two_values_give_their_range() -> None:
    # Means of resamples of {1, 3}: 1 (p 1/4), 2 (p 1/2), 3 (p 1/4); the 2.5 % and 97.5 % quantiles
    # fall inside the blocks of 1s and 3s.
    assert bootstrap_ci([1.0, 3.0]) == (1.0, 3.0)


def test_constant_values_and_too_few_values() -> None:
    assert bootstrap_ci([2.5, 2.5, 2.5]) == (2.5, 2.5)
    low, high = bootstrap_ci([4.0])
    assert math.isnan(low) and math.isnan(high)
    low, high = bootstrap_ci([4.0, math.nan])  # NaN dropped: one value left
    assert math.isnan(low) and math.isnan(high)


def test_matches_a_direct_implementation_with_the_same_draws() -> None:
    x = np.array([0.3, -1.2, 2.5, 0.9, 1.7])
    rng = np.random.default_rng(0)
    idx = rng.integers(0, x.size, size=(10_000, x.size))
    expected = np.quantile(x[idx].mean(axis=1), [0.025, 0.975])
    assert bootstrap_ci(x) == pytest.approx(tuple(expected), abs=1e-12)


def test_interval_is_close_to_the_normal_one_and_seeded() -> None:
    x = np.arange(5.0)  # mean 2, population std sqrt(2): normal interval 2 -+ 1.96 sqrt(2 / 5)
    low, high = bootstrap_ci(x)
    half = 1.96 * math.sqrt(2.0 / 5.0)
    assert low == pytest.approx(2.0 - half, abs=0.15)
    assert high == pytest.approx(2.0 + half, abs=0.15)
    assert bootstrap_ci(x) == (low, high)  # the same numbers give the same interval
    y = np.array([0.3, -1.2, 2.5, 0.9, 1.7])
    assert bootstrap_ci(y, seed=1) != bootstrap_ci(y)  # the seed is what fixes the draws


def test_band_resamples_whole_curves() -> None:
    curves = np.array([[1.0, 2.0, 5.0], [3.0, 4.0, 5.0]])  # [seeds, epochs]
    low, high = bootstrap_band(curves)
    assert low.tolist() == [1.0, 2.0, 5.0]
    assert high.tolist() == [3.0, 4.0, 5.0]
    low1, high1 = bootstrap_band(curves[:1])
    assert np.isnan(low1).all() and np.isnan(high1).all()


def test_estimate_and_its_format() -> None:
    e = estimate([1.0, 3.0])
    assert (e.mean, e.low, e.high, e.n) == (2.0, 1.0, 3.0, 2)
    assert e.format(2) == "2.00 ± 1.00"
    assert e.contains(2.9) and not e.contains(3.1)
    assert Estimate(1.5, math.nan, math.nan, 1).format(1) == "1.5 (n=1)"
    assert estimate([]).format() == "n/a"


def test_aggregate_by_hand() -> None:
    rows = [
        {"algo": "a", "seed": 0, "status": "done", "return_avg": "1.0", "violations_pct": 10.0},
        {"algo": "a", "seed": 1, "status": "done", "return_avg": "3.0", "violations_pct": 20.0},
        {"algo": "b", "seed": 0, "status": "done", "return_avg": 2.0, "violations_pct": ""},
        {"algo": "b", "seed": 1, "status": "done", "return_avg": 2.0, "violations_pct": 5.0},
        {"algo": "b", "seed": 2, "status": "failed", "return_avg": 100.0, "violations_pct": 0.0},
    ]
    out = aggregate(rows, ["algo"], ["return_avg", "violations_pct"])
    assert [r["algo"] for r in out] == ["a", "b"]
    a, b = out
    assert a["n"] == 2 and a["return_avg_mean"] == 2.0
    assert (a["return_avg_ci_low"], a["return_avg_ci_high"]) == (1.0, 3.0)
    assert a["violations_pct_mean"] == 15.0
    assert b["n"] == 2 and b["return_avg_mean"] == 2.0  # the failed seed is left out
    assert (b["return_avg_ci_low"], b["return_avg_ci_high"]) == (2.0, 2.0)
    assert b["violations_pct_mean"] == 5.0 and b["violations_pct_n"] == 1  # the missing value is left out
    assert estimate_of(b, "violations_pct").n == 1


def test_curve_cuts_to_the_shortest_run() -> None:
    runs = [
        [{"epoch": 1, "r": 1.0}, {"epoch": 2, "r": 2.0}, {"epoch": 3, "r": 9.0}],
        [{"epoch": 1, "r": 3.0}, {"epoch": 2, "r": 4.0}],
    ]
    c = curve("x", runs, "r")
    assert c.n == 2
    assert c.epochs.tolist() == [1.0, 2.0]
    assert c.mean.tolist() == [2.0, 3.0]
    assert c.low.tolist() == [1.0, 2.0] and c.high.tolist() == [3.0, 4.0]
    assert curve("x", [], "r").n == 0


def test_convergence_epoch() -> None:
    epochs = np.arange(1, 21, dtype=float)
    mean = np.concatenate([np.linspace(-5.0, -1.0, 10), np.full(10, -1.0)])  # rises, then flat from epoch 10
    nan = np.full(20, math.nan)
    assert convergence_epoch(Curve("x", epochs, mean, nan, nan, 1)) == 10.0
    flat = Curve("x", epochs, np.full(20, -2.0), nan, nan, 1)
    assert convergence_epoch(flat) == 1.0
