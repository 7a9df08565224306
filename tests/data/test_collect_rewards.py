"""Stored rewards equal the environment's reward recomputed from (s, a, s') by hand.

The recomputation uses only the stored observation, action and next observation and the
scenario's constants, with the formulas written out here (not the environment's code):
moves (two cells, clipped), AoI (eq. (27)), transmit power (eqs. (28)-(29)), and the risk
penalty; the reward is eq. (30) plus the penalty.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from riskmarl.data import OfflineDataset, collect_dataset, load_dataset
from riskmarl.envs import resolve

torch.set_num_threads(1)

ENV = resolve("paper-2uav", episode_length=25, risk_penalty=300.0)
MOVES = np.array([(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)])


@pytest.fixture(scope="module", params=["online-dqn", "random"])
def dataset(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> OfflineDataset:
    behaviour = request.param
    options = {"learning_starts": 50} if behaviour == "online-dqn" else {}
    out = tmp_path_factory.mktemp(behaviour) / "d.h5"
    path = collect_dataset(
        ENV, out, behaviour, fraction=0.6, start=0.2, episodes=12, seed=11, progress=False, **options
    )
    return load_dataset(path)


def test_rewards_recomputed_from_stored_transitions(dataset: OfflineDataset) -> None:
    env = dataset.env_config
    i, m = env.n_uavs, env.n_devices
    obs = dataset.observations.astype(np.float64)
    nxt = dataset.next_observations.astype(np.float64)
    acts = dataset.actions
    pos, new_pos = obs[:, : 2 * i].reshape(-1, i, 2), nxt[:, : 2 * i].reshape(-1, i, 2)  # [T, I, 2]
    aoi, new_aoi = obs[:, 2 * i :], nxt[:, 2 * i :]  # [T, M]
    device, direction = acts // 5, acts % 5  # [T, I]

    # Moves: two cells in the chosen direction, clipped to the grid.
    expected_pos = np.clip(pos + env.move_cells * MOVES[direction], 0, env.grid_size - 1)
    np.testing.assert_array_equal(new_pos, expected_pos)

    # AoI, eq. (27): every device ages by one (capped), the served ones are reset to 1.
    expected_aoi = np.minimum(aoi + 1, env.aoi_max)
    rows = np.repeat(np.arange(len(acts)), i)
    served = device.reshape(-1)
    keep = served < m
    expected_aoi[rows[keep], served[keep]] = 1
    np.testing.assert_array_equal(new_aoi, expected_aoi)
    mean_aoi = expected_aoi.mean(axis=1)
    np.testing.assert_allclose(dataset.infos["mean_aoi"], mean_aoi, rtol=1e-6)

    # Power, eqs. (28)-(29): P = (2^(E/B) - 1) sigma^2 (h^2 + (L_c d)^2) / g0 at the new cell.
    devices = np.array(env.devices, dtype=np.float64)  # [M, 2]
    safe = np.minimum(device, m - 1)
    d2 = ((new_pos - devices[safe]) ** 2).sum(axis=-1)  # [T, I] cells^2
    factor = (2.0 ** (env.packet_bits / env.bandwidth_hz) - 1.0) * env.noise_power_w / env.channel_gain_1m
    power_w = np.where(device < m, factor * (env.uav_height_m**2 + env.cell_size_m**2 * d2), 0.0)  # [T, I]
    np.testing.assert_allclose(dataset.infos["sum_power_w"], power_w.sum(axis=1), rtol=1e-6)
    sum_power = env.power_weight * power_w.sum(axis=1)
    np.testing.assert_allclose(dataset.infos["sum_power"], sum_power, rtol=1e-6)

    # Penalty: what is left of the reward is P_risk per UAV that drew a risk event, and a UAV
    # can draw one only inside the risk region.
    in_risk = np.zeros((env.grid_size, env.grid_size), bool)
    for x, y in env.risk_cells:
        in_risk[x, y] = True
    uav_in_risk = in_risk[new_pos[..., 0].astype(int), new_pos[..., 1].astype(int)]  # [T, I]
    np.testing.assert_array_equal(dataset.infos["in_risk_region"], uav_in_risk)
    residual = -dataset.rewards.astype(np.float64) - mean_aoi - sum_power  # [T]
    n_events = np.round(residual / env.risk_penalty)
    np.testing.assert_allclose(residual, n_events * env.risk_penalty, atol=1e-3 * np.abs(dataset.rewards).max())
    assert np.all(n_events >= 0) and np.all(n_events <= uav_in_risk.sum(axis=1))
    np.testing.assert_array_equal(n_events, dataset.infos["risk_event"].sum(axis=1))
    assert not (dataset.infos["risk_event"] & ~uav_in_risk).any()
    assert n_events.sum() > 0, "the seeded data should hold risk events, or the penalty is untested"
    penalty = env.risk_penalty * n_events
    np.testing.assert_allclose(dataset.infos["penalty"], penalty, rtol=1e-6)

    # The reward (eq. (30) plus penalties) and the paper's test-return term.
    reward = -mean_aoi - (sum_power + penalty)
    np.testing.assert_allclose(dataset.rewards, reward, rtol=1e-6)
    np.testing.assert_allclose(dataset.infos["test_reward"], -mean_aoi - (sum_power + penalty) / i, rtol=1e-6)


def test_transitions_chain_and_episode_ends(dataset: OfflineDataset) -> None:
    """s' of a row is s of the next row within an episode; at an end, s' is the true final state."""
    done = dataset.terminals | dataset.truncations
    inside = ~done[:-1]
    np.testing.assert_array_equal(dataset.next_observations[:-1][inside], dataset.observations[1:][inside])
    i = dataset.env_config.n_uavs
    # An episode starts with every AoI at 1; the final state's AoI is not all ones.
    starts = np.flatnonzero(done[:-1]) + 1
    assert starts.size > 0
    assert np.all(dataset.observations[starts, 2 * i :] == 1)
    ends = np.flatnonzero(done)
    assert np.all(dataset.next_observations[ends, 2 * i :].max(axis=1) > 1)
    assert dataset.terminals[ends].all()  # time_limit_is_terminal=True: ends are terminations


def test_truncation_when_the_time_limit_is_not_terminal(tmp_path: Path) -> None:
    env = ENV.replace(time_limit_is_terminal=False)
    ds = load_dataset(collect_dataset(env, tmp_path / "t.h5", "random", 1.0, 0.0, episodes=3, progress=False))
    assert not ds.terminals.any()
    np.testing.assert_array_equal(np.flatnonzero(ds.truncations), [24, 49, 74])
