"""The dataset card, checked against numbers worked out by hand on a tiny dataset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from riskmarl.data import OfflineDataset, dataset_card, format_card
from riskmarl.data.card import cvar
from riskmarl.data.dataset import FORMAT_NAME, FORMAT_VERSION, arrays_sha256
from riskmarl.envs import resolve


def _tiny() -> OfflineDataset:
    """Seven rows of a 2-UAV, 2-device world: episodes of 3 steps, the slice starting mid-episode."""
    env = resolve("paper-2uav", devices=((1, 1), (8, 8)), episode_length=3)  # M = 2: 15 actions, S = 6
    t = 7
    obs = np.tile(np.array([0, 0, 9, 9, 1, 1], np.float32), (t, 1))
    actions = np.array([[0, 1], [0, 1], [14, 2], [0, 1], [3, 3], [0, 1], [5, 6]], np.int64)
    terminals = np.array([0, 1, 0, 0, 1, 0, 0], bool)  # rows 0-1: tail of an episode; 2-4 whole; 5-6 open
    in_risk = np.zeros((t, 2), bool)
    in_risk[[1, 2, 2, 5], [0, 0, 1, 1]] = True  # rows 1, 2 and 5 have a UAV in the region
    test_reward = np.array([-1, -2, -100, -200, -300, -7, -8], np.float32)
    ds = OfflineDataset(
        observations=obs,
        actions=actions,
        rewards=2 * test_reward,
        next_observations=obs.copy(),
        terminals=terminals,
        truncations=np.zeros(t, bool),
        infos={
            "in_risk_region": in_risk,
            "risk_event": np.zeros((t, 2), bool),
            "mean_aoi": np.ones(t, np.float32),
            "sum_power": np.zeros(t, np.float32),
            "sum_power_w": np.zeros(t, np.float32),
            "penalty": np.zeros(t, np.float32),
            "test_reward": test_reward,
        },
        metadata={
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "n_transitions": t,
            "env_config": env.to_dict(),
            "behaviour": {"name": "random"},
            "slice": {"first_row_starts_episode": False},
            "seed": 0,
            "package_version": "test",
            "sha256": "",
        },
    )
    ds.metadata["sha256"] = arrays_sha256(ds.arrays())
    ds.validate()
    return ds


def test_card_by_hand() -> None:
    card = dataset_card(_tiny())
    assert card["transitions"] == 7
    assert card["episodes"] == {"complete": 1, "partial": 2}
    ret = card["behaviour_return"]
    assert ret["mean"] == ret["min"] == ret["max"] == ret["cvar_0.15"] == pytest.approx(-0.6)  # -600 / 1000
    assert card["team_return"]["mean"] == pytest.approx(-1.2)
    assert card["violation_rate"] == pytest.approx(3 / 7)
    cov = card["action_coverage"]
    # joint actions: (0,1) (14,2) (3,3) (5,6): 4 distinct of 15^2 = 225
    assert (cov["distinct_joint_actions"], cov["joint_actions"]) == (4, 225)
    # agent 0: {0, 14, 3, 5}; agent 1: {1, 2, 3, 6}
    assert cov["per_agent"] == pytest.approx([4 / 15, 4 / 15])
    text = format_card(card, "tiny")
    assert "CVaR_0.15 -0.6000" in text and "42.86 %" in text and "4 of 225" in text


def test_cvar_is_the_mean_of_the_worst_share() -> None:
    values = np.arange(1.0, 101.0)  # 1 .. 100
    assert cvar(values, 0.15) == pytest.approx(np.mean(np.arange(1.0, 16.0)))  # worst 15 of 100
    assert cvar(np.array([5.0, -3.0, 2.0]), 0.15) == -3.0  # ceil(0.45) = 1 episode
    assert cvar(np.arange(20.0), 0.15) == pytest.approx(1.0)  # ceil(3.0) = 3: mean of 0, 1, 2
    assert math.isnan(cvar(np.array([])))
