"""Batched evaluation: the metrics by hand, seeding, the folded greedy actor."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from riskmarl.envs import EnvConfig, get_preset
from riskmarl.errors import ConfigError
from riskmarl.evaluate import METRIC_KEYS, TEST_SEED, GreedyActor, evaluate_policy, rollout
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.policy import QPolicy
from riskmarl.risk import greedy_actions


def hover_no_device(env: EnvConfig):  # type: ignore[no-untyped-def]
    """Every UAV hovers and serves no device: action 5 M + 0."""
    return lambda obs: np.full((obs.shape[0], env.n_uavs), 5 * env.n_devices, dtype=np.int64)


def test_metrics_of_a_hovering_policy_by_hand() -> None:
    env = get_preset("paper-2uav")
    m = evaluate_policy(hover_no_device(env), env, episodes=20)
    # No device is ever served: the AoI of every device after step t is min(1 + t, 100); no power, and UAVs
    # start outside the risk region and never move. Return = -sum_{t=1..100} min(1 + t, 100) = -(5150 - 1).
    assert m["return_avg"] == pytest.approx(-5.149)
    assert m["return_cvar"] == pytest.approx(-5.149)
    assert m["violations_pct"] == 0.0
    assert m["mean_aoi"] == pytest.approx(np.mean(np.minimum(np.arange(2, 102), 100)))
    assert m["sum_aoi"] == pytest.approx(10 * m["mean_aoi"])
    assert m["sum_power_w"] == 0.0 and m["sum_power"] == 0.0
    assert tuple(m) == METRIC_KEYS


def test_metrics_against_a_per_step_recount() -> None:
    env = get_preset("paper-2uav").replace(episode_length=30)
    rng = np.random.default_rng(0)
    table = rng.integers(0, env.n_actions, size=(64, env.n_uavs))

    def act(obs: np.ndarray) -> np.ndarray:  # deterministic in the state
        key = (obs[:, :4].astype(np.int64) * np.array([1, 3, 7, 11])).sum(axis=1) % 64
        return table[key]

    r = rollout(act, env, episodes=40, seed=5, record_positions=True)
    m = r.metrics()
    returns = r.report_rewards.sum(axis=0)
    assert m["return_avg"] == pytest.approx(returns.mean() / 1000)
    worst = np.sort(returns)[:6]  # ceil(0.15 * 40) = 6
    assert m["return_cvar"] == pytest.approx(worst.mean() / 1000)
    risk = set(env.risk_cells)
    assert r.positions is not None and r.positions.shape == (31, 40, 2, 2)
    in_risk = np.array([[[tuple(c) in risk for c in step_e] for step_e in step] for step in r.positions[1:]])
    assert np.array_equal(in_risk, r.violation)
    assert m["violations_pct"] == pytest.approx(100 * in_risk.any(axis=2).mean())
    assert not any(tuple(c) in risk for c in r.positions[0].reshape(-1, 2))  # starts are outside
    # the test reward is the training reward with the cost divided by I
    cost = r.records["sum_power"] + r.records["penalty"]
    assert np.allclose(r.report_rewards, -r.records["mean_aoi"] - cost / 2)
    assert np.allclose(r.rewards, -r.records["mean_aoi"] - cost)


def test_batched_episodes_equal_single_episodes_with_offset_seeds() -> None:
    env = get_preset("paper-2uav").replace(episode_length=25, risk_penalty=300.0)

    def act(obs: np.ndarray) -> np.ndarray:  # head towards (5, 4), in the risk region
        x, y = obs[:, 0:4:2], obs[:, 1:4:2]
        direction = np.where(x < 5, 1, np.where(x > 5, 2, np.where(y < 4, 3, np.where(y > 4, 4, 0))))
        return (5 * env.n_devices + direction).astype(np.int64)

    batch = rollout(act, env, episodes=6, seed=TEST_SEED)
    for b in range(6):
        single = rollout(act, env, episodes=1, seed=TEST_SEED + b)
        assert np.array_equal(single.report_rewards[:, 0], batch.report_rewards[:, b])
        assert np.array_equal(single.records["risk_event"][:, 0], batch.records["risk_event"][:, b])
    assert batch.metrics()["violations_pct"] > 0
    assert batch.records["risk_event"].any()


def _random_net(n_quantiles: int, seed: int) -> AgentMLP:
    torch.manual_seed(seed)
    return AgentMLP(NetSpec(n_agents=2, in_dim=14, n_actions=55, n_quantiles=n_quantiles, hidden=(64, 64)))


@pytest.mark.parametrize("n_quantiles", [1, 8])
def test_folded_actor_equals_greedy_actions(n_quantiles: int) -> None:
    net = _random_net(n_quantiles, seed=n_quantiles)
    obs = np.random.default_rng(1).uniform(0, 100, size=(500, 14)).astype(np.float32)
    want = greedy_actions(net(torch.from_numpy(obs))).numpy()
    folded, exact = GreedyActor(net), GreedyActor(net, fold_quantiles=False)
    assert np.array_equal(exact(obs), want)
    assert np.array_equal(folded(obs), want)
    env = get_preset("paper-2uav")
    assert np.array_equal(QPolicy(net, env).act(obs), want)
    scores = folded.scores(torch.from_numpy(obs))
    assert scores.shape == (500, 2, 55)
    assert torch.allclose(scores, net(torch.from_numpy(obs)).mean(-1), atol=1e-4)


def test_evaluate_accepts_networks_policies_and_callables() -> None:
    env = get_preset("paper-2uav").replace(episode_length=10)
    net = _random_net(8, 0)
    a = evaluate_policy(net, env, episodes=5)
    b = evaluate_policy(QPolicy(net, env), env, episodes=5)
    c = evaluate_policy(QPolicy(net, env).act, env, episodes=5)
    assert a == b == c


@pytest.mark.parametrize(("episodes", "seed"), [(0, 0), (-3, 0), (2.5, 0), (5, -1)])
def test_bad_episodes_or_seed(episodes: object, seed: object) -> None:
    env = get_preset("paper-2uav")
    with pytest.raises(ConfigError):
        evaluate_policy(hover_no_device(env), env, episodes=episodes, seed=seed)  # type: ignore[arg-type]
