"""Exact ground truth by dynamic programming (riskmarl.groundtruth, docs/groundtruth.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from riskmarl.envs import EnvConfig, get_preset
from riskmarl.envs.dynamics import UAVTables, transition
from riskmarl.errors import ConfigError
from riskmarl.groundtruth import (
    Objective,
    binomial_pmf,
    enumerate_states,
    evaluate_exact,
    ground_truth,
    lower_tail_mean,
    penalty_per_count,
    region_saving,
    simulate,
    solve,
    tail_events,
)

GAMMA = 0.9


def tiny() -> EnvConfig:
    """1 UAV on a 3 x 3 grid, one-cell moves, one device at the centre, which is the risk region."""
    return EnvConfig(
        n_uavs=1, devices=((1, 1),), grid_size=3, risk_cells=((1, 1),), move_cells=1, aoi_max=2,
        episode_length=3, power_weight=800.0, p_risk=0.1, risk_penalty=1.0,
    )  # fmt: skip


def test_the_only_randomness_of_a_step_is_the_risk_penalty() -> None:
    env = get_preset("tradeoff-1uav-small")
    tables = UAVTables.from_config(env)
    rng = np.random.default_rng(0)
    b = 2000
    pos = rng.integers(0, env.grid_size, (b, env.n_uavs, 2))
    aoi = rng.integers(1, env.aoi_max + 1, (b, env.n_devices + 1))
    acts = rng.integers(0, env.n_actions, (b, env.n_uavs))
    never = transition(tables, pos, aoi, acts, risk_draws=np.ones((b, env.n_uavs)))
    always = transition(tables, pos, aoi, acts, risk_draws=np.zeros((b, env.n_uavs)))
    for name in ("pos", "aoi", "in_risk", "sum_power_w", "mean_aoi"):
        np.testing.assert_array_equal(getattr(never, name), getattr(always, name))
    assert not never.risk_event.any() and np.array_equal(always.risk_event, always.in_risk)
    np.testing.assert_allclose(never.reward - always.reward, env.risk_penalty * always.in_risk.sum(axis=1))


def test_the_upper_tail_of_the_event_count() -> None:
    assert tail_events(1, 0.1, 0.1) == pytest.approx(1.0)
    assert tail_events(1, 0.1, 0.5) == pytest.approx(0.2)  # min(p, a) / a
    assert tail_events(2, 0.1, 0.1) == pytest.approx((0.01 * 2 + 0.09 * 1) / 0.1)
    assert tail_events(3, 0.2, 1.0) == pytest.approx(0.6)  # alpha 1: the mean n p
    assert tail_events(0, 0.1, 0.1) == 0.0
    env = get_preset("tradeoff-2uav")
    np.testing.assert_allclose(penalty_per_count(env, Objective.parse("mean")), [0.0, 1.0, 2.0])
    np.testing.assert_allclose(penalty_per_count(env, Objective.parse("cvar:0.1")), [0.0, 10.0, 11.0])


def test_the_binomial_probabilities() -> None:
    np.testing.assert_allclose(binomial_pmf(2, 0.1), [0.81, 0.18, 0.01])
    np.testing.assert_array_equal(binomial_pmf(3, 0.0), [1, 0, 0, 0])
    np.testing.assert_array_equal(binomial_pmf(3, 1.0), [0, 0, 0, 1])
    big = binomial_pmf(5000, 0.1)  # math.comb(5000, 2500) overflows a float
    assert big.sum() == pytest.approx(1.0) and (big * np.arange(5001)).sum() == pytest.approx(500.0)


def test_the_cvar_of_a_discrete_distribution() -> None:
    values, probs = np.array([3.0, 1.0, 2.0]), np.array([0.5, 0.1, 0.4])
    assert lower_tail_mean(values, probs, 0.1) == pytest.approx(1.0)
    assert lower_tail_mean(values, probs, 0.3) == pytest.approx((0.1 * 1 + 0.2 * 2) / 0.3)
    assert lower_tail_mean(values, probs, 1.0) == pytest.approx(0.5 * 3 + 0.1 * 1 + 0.4 * 2)


def test_hand_computed_values_on_a_tiny_grid() -> None:
    env = tiny()
    space = enumerate_states(env)
    # positions x AoI 1..2 of the one device (the starts have AoI 1: every state is reachable)
    assert space.n_states == 9 * 2 and space.n_joint == 10 and len(space.starts) == 8
    lam = env.power_weight * env.power_factor * env.uav_height_m**2  # lambda' per (1 + d^2), h = L_c
    centre, edge, corner = 1 + lam, 1 + 2 * lam, 1 + 3 * lam  # cost of serving from d^2 = 0, 1, 2 (AoI 1)
    assert corner < 2  # serving always beats the AoI 2 of not serving
    p_pen, tail_pen = env.p_risk * env.risk_penalty, env.risk_penalty  # mean 0.1, CVaR_0.1 1
    assert p_pen < edge - centre < tail_pen  # lambda' = 0.248: the trade-off
    s3 = 1 + GAMMA + GAMMA**2
    mean = solve(space, "mean", gamma=GAMMA)
    cvar = solve(space, "cvar:0.1", gamma=GAMMA)
    edge_start, corner_start = (
        space.index(np.array([[[0, 1]]]), np.ones((1, 2), int)),
        space.index(np.array([[[0, 0]]]), np.ones((1, 2), int)),
    )
    # mean: into the centre and serve there; from a corner one step to an edge first
    assert mean.values[0, edge_start][0] == pytest.approx(-(centre + p_pen) * s3)
    assert mean.values[0, corner_start][0] == pytest.approx(-edge - (centre + p_pen) * (GAMMA + GAMMA**2))
    first = space.joint_actions(mean.action(0, edge_start))[0, 0]
    assert (first // 5, first % 5) == (0, 1)  # serve device 0, move +x into the centre
    # CVaR_0.1: the centre costs its full penalty; stay on an edge cell and serve from there
    assert cvar.values[0, edge_start][0] == pytest.approx(-edge * s3)
    assert cvar.values[0, corner_start][0] == pytest.approx(-edge * s3)
    m, c = evaluate_exact(space, mean), evaluate_exact(space, cvar)
    assert m["discounted_return"] == pytest.approx(
        -(centre + p_pen) * s3 / 2 - (edge + (centre + p_pen) * (s3 - 1)) / 2
    )
    assert m["violations_pct"] == pytest.approx(100 * (3 + 2) / 6)  # edges 3 of 3 steps, corners 2 of 3
    assert m["risk_events_per_episode"] == pytest.approx(env.p_risk * 2.5)
    assert m["return_avg"] == pytest.approx(-(3 * centre + 3 * p_pen + edge + 2 * centre + 2 * p_pen) / 2 / 1000)
    assert c["discounted_return"] == pytest.approx(-edge * s3) == c["objective_value"]
    assert c["violations_pct"] == 0.0 == c["risk_events_per_episode"]
    assert c["return_cvar"] == pytest.approx(-3 * edge / 1000)
    # the nested CVaR value of the mean policy (GT-3 along its path) is below the CVaR policy's
    nested = -(centre + tail_pen) * s3 / 2 - (edge + (centre + tail_pen) * (s3 - 1)) / 2
    assert evaluate_exact(space, mean, objective="cvar:0.1")["objective_value"] == pytest.approx(nested)
    assert nested < c["objective_value"]


@pytest.fixture(scope="module")
def small() -> tuple:
    env = get_preset("tradeoff-1uav-small")
    space = enumerate_states(env)
    return space, solve(space, "mean"), solve(space, "cvar:0.1")


def test_on_the_trade_off_scenario_the_mean_policy_enters_and_the_cvar_policy_does_not(small: tuple) -> None:
    space, mean, cvar = small
    m, c = evaluate_exact(space, mean), evaluate_exact(space, cvar)
    assert m["violations_pct"] >= 10.0 and c["violations_pct"] == 0.0
    assert m["risk_events_per_episode"] > 0.5 and c["risk_events_per_episode"] == 0.0
    assert m["discounted_return"] > c["discounted_return"]  # the mean pays for entering...
    assert m["return_avg"] > c["return_avg"]
    assert c["return_cvar"] > m["return_cvar"]  # ...and the tail of its test return is worse
    env = space.env
    s = region_saving(space, mean, cvar)
    assert env.p_risk * env.risk_penalty < s < env.risk_penalty  # the window of docs/scenarios.md
    # the infinite-horizon (stationary) policies make the same choice
    m_inf = evaluate_exact(space, solve(space, "mean", horizon="infinite"))
    c_inf = evaluate_exact(space, solve(space, "cvar:0.1", horizon="infinite"))
    assert m_inf["violations_pct"] >= 10.0 and c_inf["violations_pct"] == 0.0


def test_value_iteration_reaches_the_bellman_equation(small: tuple) -> None:
    space = small[0]
    for objective in ("mean", "cvar:0.1"):
        sol = solve(space, objective, horizon="infinite")
        step = space.reward - penalty_per_count(space.env, sol.objective)[space.n_in]
        residual = (step + sol.gamma * sol.values[0][space.next_state]).max(axis=1) - sol.values[0]
        assert np.abs(residual).max() < 1e-5


@pytest.mark.parametrize("which", [1, 2])
def test_the_exact_metrics_agree_with_episodes_of_the_real_env(small: tuple, which: int) -> None:
    space, solution = small[0], small[which]
    exact = evaluate_exact(space, solution)
    sim = simulate(space, solution, episodes=4000, seed=7)
    for key in ("discounted_return", "return_avg", "violations_pct", "risk_events_per_episode"):
        tol = 4 * sim[f"{key}_se"] + 1e-9 * max(1.0, abs(exact[key]))  # 4 standard errors
        assert abs(sim[key] - exact[key]) <= tol, (key, sim[key], exact[key])


def test_ground_truth_rows() -> None:
    out = ground_truth(tiny(), gamma=GAMMA, episodes=200)
    assert out["states"] == 18 and [r["objective"] for r in out["policies"]] == ["mean", "cvar:0.1"]
    mean, cvar = out["policies"]
    assert mean["violations_pct"] > cvar["violations_pct"] == 0.0
    assert cvar["simulated"]["violations_pct"] == 0.0 and mean["simulated"]["episodes"] == 200


def test_bad_input_is_one_line() -> None:
    with pytest.raises(ConfigError, match=r"state-action pairs|62-bit"):
        enumerate_states(get_preset("paper-2uav"))
    with pytest.raises(ConfigError, match="allowed: mean or cvar:ALPHA"):
        Objective.parse("wang:0.5")
    with pytest.raises(ConfigError, match=r"not in \(0, 1\]"):
        Objective.parse("cvar:0")
    space = enumerate_states(tiny())
    with pytest.raises(ConfigError, match="horizon"):
        solve(space, horizon="forever")
    with pytest.raises(ConfigError, match="gamma"):
        solve(space, gamma=1.0, horizon="infinite")
    assert math.isnan(region_saving(space, solve(space, "cvar:0.1"), solve(space, "cvar:0.1")))


def test_two_uavs_on_the_small_trade_off_scenario() -> None:
    """tradeoff-2uav-small: 15,625 states x 225 joint actions; one UAV serves the region's device
    from inside it under the mean, none enters under CVaR_0.1, and the real env agrees."""
    space = enumerate_states(get_preset("tradeoff-2uav-small"))
    assert (space.n_states, space.n_joint, len(space.starts)) == (15_625, 225, 16 * 16)
    mean, cvar = solve(space, "mean"), solve(space, "cvar:0.1")
    m, c = evaluate_exact(space, mean), evaluate_exact(space, cvar)
    assert m["violations_pct"] >= 10.0 and c["violations_pct"] == 0.0 == c["risk_events_per_episode"]
    assert m["return_avg"] > c["return_avg"] and c["return_cvar"] > m["return_cvar"]
    env = space.env
    assert env.p_risk * env.risk_penalty < region_saving(space, mean, cvar) < env.risk_penalty
    sim = simulate(space, mean, episodes=2000, seed=5)
    for key in ("discounted_return", "violations_pct", "risk_events_per_episode"):
        assert abs(sim[key] - m[key]) <= 4 * sim[f"{key}_se"] + 1e-9 * max(1.0, abs(m[key])), key
