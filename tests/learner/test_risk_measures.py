"""Risk measures (riskmarl.risk): bin weights and fraction transforms against hand-computed values."""

from __future__ import annotations

import math
from statistics import NormalDist

import pytest
import torch

from riskmarl.errors import ConfigError
from riskmarl.risk import (
    RISK_FORMS,
    check_measure_fits,
    head_weights,
    parse_risk,
    parse_risk_list,
    weighted_greedy_actions,
)

PHI = NormalDist()


def test_cvar_quarter_of_eight_bins_is_the_mean_of_the_lowest_two() -> None:
    w = parse_risk("cvar:0.25").bin_weights(8, 1.0)
    assert w.tolist() == pytest.approx([0.5, 0.5, 0, 0, 0, 0, 0, 0])
    quantiles = torch.tensor([-7.0, -3.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert float((w * quantiles).sum()) == pytest.approx((-7.0 - 3.0) / 2)


@pytest.mark.parametrize("spec", ["wang:0", "pow:0", "cpw:1", "cvar:1"])
def test_neutral_parameters_are_the_mean(spec: str) -> None:
    m = parse_risk(spec)
    assert m.is_mean
    assert m.bin_weights(8).tolist() == pytest.approx([1 / 8] * 8)
    tau = torch.linspace(0.01, 0.99, 7, dtype=torch.float64)
    assert m.transform(tau).tolist() == pytest.approx(tau.tolist())


def test_wang_and_pow_weights_by_hand() -> None:
    # wang:-0.75: g(u) = Phi(Phi^-1(u) + 0.75); the first bin's weight is g(1/8)
    w = parse_risk("wang:-0.75").bin_weights(8)
    g = [PHI.cdf(PHI.inv_cdf(j / 8) + 0.75) if 0 < j < 8 else float(j == 8) for j in range(9)]
    assert w.tolist() == pytest.approx([g[j + 1] - g[j] for j in range(8)], abs=1e-6)
    # pow:-2: g(u) = 1 - (1 - u)^3
    w = parse_risk("pow:-2").bin_weights(4)
    g = [1 - (1 - j / 4) ** 3 for j in range(5)]
    assert w.tolist() == pytest.approx([g[j + 1] - g[j] for j in range(4)], abs=1e-6)
    # pow:2 (risk-seeking): g(u) = u^3
    w = parse_risk("pow:2").bin_weights(4)
    assert w.tolist() == pytest.approx([(j + 1) ** 3 / 64 - j**3 / 64 for j in range(4)], abs=1e-6)


@pytest.mark.parametrize("spec", ["cvar:0.1", "cvar:0.25", "cvar:0.6", "wang:-0.75", "wang:-2", "pow:-1", "pow:-5"])
def test_risk_averse_weights_are_non_increasing_and_sum_to_one(spec: str) -> None:
    for n in (1, 3, 8, 32):
        w = parse_risk(spec).bin_weights(n)
        assert float(w.sum()) == pytest.approx(1.0, abs=1e-6)
        assert (w >= 0).all()
        assert (w[1:] <= w[:-1] + 1e-7).all(), (spec, n, w)


@pytest.mark.parametrize("spec", ["wang:0.75", "pow:1.5", "cpw:0.71", "cpw:0.28", "cpw:5", "mean"])
def test_every_measure_sums_to_one_and_inverts(spec: str) -> None:
    m = parse_risk(spec)
    assert float(m.bin_weights(16).sum()) == pytest.approx(1.0, abs=1e-6)
    u = torch.linspace(0.02, 0.98, 25, dtype=torch.float64)
    assert m.transform(m.distortion(u)).tolist() == pytest.approx(u.tolist(), abs=1e-9)
    assert (m.distortion(u)[1:] >= m.distortion(u)[:-1]).all()


def test_cpw_by_hand() -> None:
    m = parse_risk("cpw:0.71")
    t = 0.3
    expected = t**0.71 / (t**0.71 + 0.7**0.71) ** (1 / 0.71)
    assert float(m.transform(torch.tensor([t], dtype=torch.float64))) == pytest.approx(expected, rel=1e-12)


def test_acting_fractions_are_transformed_midpoints() -> None:
    assert parse_risk("cvar:0.1").acting_fractions(4).tolist() == pytest.approx([0.0125, 0.0375, 0.0625, 0.0875])
    assert parse_risk("mean").acting_fractions(2).tolist() == pytest.approx([0.25, 0.75])
    wang = parse_risk("wang:-0.75").acting_fractions(1)
    assert float(wang) == pytest.approx(PHI.cdf(0.0 - 0.75), abs=1e-6)


def test_xi_scaled_head_weights_and_refusals() -> None:
    # cvar:0.05 inside a 0.15-tail of 8 bins of width 0.01875: 2 2/3 bins
    w = parse_risk("cvar:0.05").bin_weights(8, 0.15)
    assert w.tolist() == pytest.approx([0.375, 0.375, 0.25, 0, 0, 0, 0, 0], abs=1e-6)
    assert head_weights(parse_risk("cvar:0.15"), 8, 0.15) is None  # the paper's own rule: the plain mean
    assert head_weights(parse_risk("mean"), 8, 1.0) is None
    for spec in ("cvar:0.25", "mean", "wang:-0.75", "pow:-1", "cpw:0.71"):
        with pytest.raises(ConfigError, match=r"^risk: .*lowest 0.15 .*allowed: cvar:A with A <= 0.15"):
            check_measure_fits(parse_risk(spec), 8, 0.15)
    with pytest.raises(ConfigError, match="expected-value Q-network"):
        check_measure_fits(parse_risk("cvar:0.1"), 1, 1.0)
    check_measure_fits(parse_risk("wang:-0.75"), 8, 1.0)  # a xi = 1 head takes every measure


@pytest.mark.parametrize(
    ("spec", "why"),
    [
        ("cvar:0", "out of range"),
        ("cvar:1.5", "out of range"),
        ("cvar:-0.1", "out of range"),
        ("wang:abc", "not a number"),
        ("wang:nan", "out of range"),
        ("cpw:0.1", "out of range"),
        ("entropic:1", "unknown measure"),
        ("cvar", "needs a parameter"),
        ("mean:1", "takes no parameter"),
        ("", "unknown measure"),
    ],
)
def test_every_bad_spec_is_one_line_naming_it_and_the_forms(spec: str, why: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_risk(spec)
    text = str(info.value)
    assert "\n" not in text and why in text and repr(spec) in text
    assert all(form in text for form in RISK_FORMS)


def test_specs_round_trip_and_lists() -> None:
    for spec in ("mean", "cvar:0.1", "wang:-0.75", "cpw:0.71", "pow:-2"):
        assert parse_risk(parse_risk(spec).spec) == parse_risk(spec)
        assert parse_risk(spec).spec == spec
    assert parse_risk(" CVaR:0.10 ").spec == "cvar:0.1"
    assert [m.spec for m in parse_risk_list("mean,cvar:0.5,wang:-0.75")] == ["mean", "cvar:0.5", "wang:-0.75"]
    with pytest.raises(ConfigError, match="listed twice"):
        parse_risk_list("cvar:0.1,cvar:0.10")
    with pytest.raises(ConfigError, match="empty"):
        parse_risk_list(" ")


def test_weighted_greedy_actions() -> None:
    # two actions, four quantiles: action 0 has the better mean, action 1 the better lower tail
    values = torch.tensor([[[[-10.0, 0.0, 10.0, 20.0], [-1.0, 0.0, 1.0, 2.0]]]])  # [B=1, I=1, A=2, N=4]
    assert int(weighted_greedy_actions(values, None)) == 0
    assert int(weighted_greedy_actions(values, parse_risk("cvar:0.25").bin_weights(4))) == 1
    assert math.isclose(float(parse_risk("cvar:0.5").bin_weights(4)[:2].sum()), 1.0)
