"""Fitted-Q evaluation and the start-state check: known values, determinism, the command's output."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from riskmarl.algos import learner_config
from riskmarl.diagnostics import diagnose, fqe_scale, greedy_start_states, start_state_check
from riskmarl.envs.record import Recording
from riskmarl.evaluate import rollout
from riskmarl.fqe import episode_starts, fitted_q_evaluation, fqe_values, greedy_actions
from riskmarl.learner import OfflineLearner, Transitions, transitions_from
from riskmarl.value_checks import joint_values


def _learner(dataset: Any, algo: str = "ma-ccqr", **overrides: Any) -> OfflineLearner:
    return OfflineLearner.for_env(learner_config(algo, hidden=(16,), **overrides), dataset.env_config, seed=0)


def test_episode_starts() -> None:
    ends = np.array([False, True, False, False, True, False])
    assert episode_starts(ends).tolist() == [0, 2, 5]
    assert episode_starts(np.zeros(0, dtype=bool)).size == 0


@pytest.mark.parametrize("algo", ["ma-ccqr", "ma-qmix-cqr"])
def test_fqe_solves_the_policys_bellman_equation(algo: str, tiny_dataset: Any) -> None:
    """A cycle of 40 states, the data's action at each the greedy policy's own, s'_t = s_{t+1}: then
    Q^pi = (I - gamma P)^-1 r exactly (P the cycle), and FQE's Q_K must come out at it."""
    learner = _learner(tiny_dataset, algo, gamma=0.5)
    x = torch.from_numpy(np.unique(tiny_dataset.observations, axis=0)[:40]).float()
    n = x.shape[0]
    actions = greedy_actions(learner, x, None)
    rewards = torch.from_numpy(np.random.default_rng(0).uniform(-1.0, 0.0, n)).float()
    data = Transitions(x, actions, rewards, torch.roll(x, -1, 0), torch.zeros(n))
    exact = np.linalg.solve(np.eye(n) - 0.5 * np.roll(np.eye(n), 1, axis=1), rewards.double().numpy())
    result, q = fitted_q_evaluation(learner, data, np.array([0, 5]), 1.0, iterations=15, steps=40, batch_size=64,
                                    lr=3e-3)
    fitted = fqe_values(q, x, actions, None, 1.0)
    assert np.abs(fitted - exact).max() < 0.1  # the values lie in -0.4 .. -1.6; Q = r would miss by 0.5
    assert result.data_value == pytest.approx(exact.mean(), abs=0.02)
    assert result.start_value == pytest.approx(exact[[0, 5]].mean(), abs=0.1) and result.start_states == 2
    lazy, _ = fitted_q_evaluation(learner, data, np.array([0]), 1.0, iterations=1, steps=300, batch_size=64, lr=3e-3)
    assert lazy.data_value == pytest.approx(float(rewards.mean()), abs=0.05)  # Q_1 = r: one backup


def test_fqe_is_seeded_and_reads_the_learner_only(tiny_dataset: Any) -> None:
    learner = _learner(tiny_dataset)
    data = transitions_from(tiny_dataset)
    state = {k: v.clone() for k, v in learner.net.state_dict().items()}
    rng = torch.get_rng_state().clone()
    first, _ = fitted_q_evaluation(learner, data, np.array([0]), 10.0, iterations=3, steps=4)
    second, _ = fitted_q_evaluation(learner, data, np.array([0]), 10.0, iterations=3, steps=4)
    other, _ = fitted_q_evaluation(learner, data, np.array([0]), 10.0, iterations=3, steps=4, seed=1)
    assert first == second and first.data_value != other.data_value
    assert torch.equal(torch.get_rng_state(), rng)
    assert all(torch.equal(v, learner.net.state_dict()[k]) for k, v in state.items())


def test_greedy_actions_are_the_actors(tiny_dataset: Any) -> None:
    learner = _learner(tiny_dataset)
    data = transitions_from(tiny_dataset)
    expected = learner.actor()(data.next_observations.numpy())
    np.testing.assert_array_equal(greedy_actions(learner, data.next_observations, None).numpy(), expected)


def test_discounted_returns_by_hand(tiny_dataset: Any) -> None:
    learner = _learner(tiny_dataset)
    rec: Recording = rollout(learner.actor(), tiny_dataset.env_config, episodes=3, seed=7)
    by_hand = [sum(0.9**t * rec.rewards[t, e] for t in range(rec.rewards.shape[0])) for e in range(3)]
    np.testing.assert_allclose(rec.discounted_returns(0.9), by_hand)


def test_start_state_check_by_hand(tiny_dataset: Any) -> None:
    learner = _learner(tiny_dataset)
    env = tiny_dataset.env_config
    start = greedy_start_states(learner, env, 4, 123, None, 0.9)
    rec = rollout(learner.actor(), env, episodes=4, seed=123)
    np.testing.assert_allclose(start.returns, rec.discounted_returns(0.9))
    np.testing.assert_array_equal(start.actions.numpy(), rec.actions[0])
    np.testing.assert_array_equal(start.actions.numpy(), learner.actor()(start.observations.numpy()))
    check = start_state_check(learner, start)
    v = joint_values(learner, start.transitions(), start.actions).mean(axis=1)
    assert check.transitions == 4 and check.ratio == pytest.approx(v.mean() / rec.discounted_returns(0.9).mean())


def test_fqe_scale() -> None:
    assert fqe_scale(np.array([-10.0, 30.0]), np.array([1.0])) == 20.0
    assert fqe_scale(np.zeros(3), np.array([-2.0, 2.0])) == 2.0
    assert fqe_scale(np.zeros(0), np.zeros(2)) == 1.0


def test_diagnose_reports_start_and_fqe(tiny_dataset: Any) -> None:
    learner = _learner(tiny_dataset)
    start = greedy_start_states(learner, tiny_dataset.env_config, 3, 50, None, learner.config.gamma)
    out = diagnose(learner, tiny_dataset, start=start, fqe={"iterations": 2, "steps": 2})
    assert out["start"]["episodes"] == 3 and out["start"]["seed"] == 50
    fqe = out["fqe"]
    assert fqe["iterations"] == 2 and fqe["start_states"] == 15  # 15 episodes of 20 steps
    assert fqe["test_return"] == pytest.approx(float(start.returns.mean()))
    assert fqe["test_ratio"] == pytest.approx(fqe["test_start_value"] / fqe["test_return"])


def test_diagnose_command_start_and_fqe(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cli_helpers import error_line
    from riskmarl.cli import main

    out = tmp_path / "run"
    flags = ["--algo", "ma-ccqr", "--dataset", str(tiny_dataset_file), "--out", str(out), "--epochs", "1",
             "--eval-episodes", "3", "--hidden", "[16]", "--no-progress", "--no-tensorboard"]
    assert main(["train", *flags]) == 0
    capsys.readouterr()
    base = ["diagnose", str(out), "--dataset", str(tiny_dataset_file)]
    assert main([*base, "--fqe-iterations", "2", "--fqe-steps", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["start"]["episodes"] == 3 and result["fqe"]["steps"] == 3
    assert math.isfinite(result["fqe"]["test_ratio"])
    assert main([*base, "--fqe-iterations", "2", "--fqe-steps", "3"]) == 0
    text = capsys.readouterr().out
    assert "fitted-Q evaluation" in text and "start states (3 test episodes" in text
    assert main([*base, "--fqe-iterations", "0", "--eval-episodes", "0", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert "fqe" not in result and "start" not in result
    assert main([*base, "--fqe-steps", "-1"]) == 2
    assert "--fqe-steps" in error_line(capsys)
