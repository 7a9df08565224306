"""Value diagnostics by hand-computed values: returns-to-go, the scale ratio, the tail, the joint value."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import torch

from riskmarl.algos import learner_config
from riskmarl.diagnostics import (
    TAIL_FRACTIONS,
    bellman_iterations,
    joint_values,
    quantile_at,
    returns_to_go,
    tail_check,
    value_check,
)
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.losses import action_values


def test_returns_to_go_by_hand() -> None:
    rewards = np.array([1.0, 2.0, 3.0, 10.0, 20.0, 5.0])
    ends = np.array([False, False, True, False, True, False])  # two episodes, then one cut by the data
    g, complete = returns_to_go(rewards, ends, gamma=0.5)
    # 3; 2 + 0.5 * 3 = 3.5; 1 + 0.5 * 3.5 = 2.75 | 20; 10 + 10 = 20 | 5 (its episode goes on)
    np.testing.assert_allclose(g, [2.75, 3.5, 3.0, 20.0, 20.0, 5.0])
    assert complete.tolist() == [True, True, True, True, True, False]


def test_value_check_by_hand() -> None:
    g = np.array([-10.0, -20.0, -30.0, -99.0])
    q = np.array([-5.0, -10.0, -15.0, 0.0])
    check = value_check(q, g, np.array([True, True, True, False]))
    assert check.transitions == 3
    assert check.value_mean == pytest.approx(-10.0) and check.return_mean == pytest.approx(-20.0)
    assert check.ratio == pytest.approx(0.5)
    assert check.correlation == pytest.approx(1.0)
    flat = value_check(np.ones(3), np.array([1.0, 2.0, 3.0]), np.ones(3, dtype=bool))
    assert math.isnan(flat.correlation)


def test_tail_check_by_hand() -> None:
    taus = np.array([0.125, 0.375, 0.625, 0.875])
    # a learned distribution spread -8 .. 0 at every flagged state
    z = np.tile([-8.0, -4.0, -2.0, 0.0], (5, 1))
    rewards = np.array([-300.0, 0.0, 0.0, 0.0, -1.0])
    flags = np.array([True, True, True, True, False])
    check = tail_check(z, taus, rewards, flags)
    assert check.transitions == 4
    median = 0.5 * (-4.0 + -2.0)
    low = float(np.interp(0.05, taus, z[0]))  # flat below the first fraction: -8
    assert low == -8.0
    assert check.learned_spread[0] == pytest.approx(-8.0 - median)
    reward_median = float(np.quantile(rewards[:4], 0.5))
    assert check.reward_spread[0] == pytest.approx(float(np.quantile(rewards[:4], 0.05)) - reward_median)
    assert check.held[0] == pytest.approx(check.learned_spread[0] / check.reward_spread[0])
    assert quantile_at(z[:1], taus, 0.5)[0] == pytest.approx(-3.0)
    assert len(check.fractions) == len(TAIL_FRACTIONS)
    empty = tail_check(z, taus, rewards, np.zeros(5, dtype=bool))
    assert empty.transitions == 0 and all(math.isnan(v) for v in empty.learned_spread)


def test_bellman_iterations() -> None:
    assert bellman_iterations(1900, 1e-3) == pytest.approx(1.9)
    assert bellman_iterations(5700, 1e-2) == pytest.approx(57.0)


@pytest.mark.parametrize("algo", ["ma-ccqr", "ma-ciqr", "ma-ccqr-iqn", "ma-qmix-cqr"])
def test_joint_value_follows_the_mixing(algo: str, tiny_dataset: Any) -> None:
    config = learner_config(algo, hidden=(16,))
    env = tiny_dataset.env_config
    learner = OfflineLearner.for_env(config, env, seed=0)
    data = transitions_from(tiny_dataset)
    z = joint_values(learner, data)
    assert z.shape[0] == len(data)
    assert np.all(np.diff(z, axis=1) >= 0)  # sorted along the quantiles
    if config.quantile_head != "fixed" or config.mixing == "qmix":
        return
    with torch.no_grad():
        per_agent = action_values(learner.net(data.observations), data.actions).double().numpy()  # [T, I, N]
    by_hand = per_agent.sum(axis=1) if config.mixing == "vdn" else per_agent.mean(axis=1)
    np.testing.assert_allclose(z, np.sort(by_hand, axis=1), rtol=1e-6, atol=1e-6)


def test_diagnose_command(tiny_dataset_file: Any, tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from cli_helpers import error_line
    from riskmarl.cli import main

    out = tmp_path / "run"
    flags = ["--algo", "ma-ccqr", "--dataset", str(tiny_dataset_file), "--out", str(out), "--epochs", "2",
             "--eval-episodes", "2", "--hidden", "[16]", "--no-progress", "--no-tensorboard"]
    assert main(["train", *flags]) == 0
    capsys.readouterr()
    assert main(["diagnose", str(out), "--dataset", str(tiny_dataset_file), "--json"]) == 0
    result = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))
    rows = 300
    assert result["value"]["transitions"] == rows
    assert result["updates"] == 2 * math.ceil(rows / 128)  # 2 epochs of ceil(300 / 128) mini-batches
    tau = json.loads((out / "config.json").read_text())["train"]["learner"]["target_tau"]
    assert result["bellman_iterations"] == pytest.approx(result["updates"] * tau)
    assert set(result["tail"]) >= {"learned_spread", "reward_spread", "held", "transitions"}
    assert main(["diagnose", str(out), "--dataset", str(tiny_dataset_file)]) == 0
    assert "ratio" in capsys.readouterr().out
    assert main(["diagnose", str(tmp_path), "--dataset", str(tiny_dataset_file)]) == 2
    assert "not a run folder" in error_line(capsys)
