"""Rewards computed by hand for scripted steps (Sec. VI-A, eqs. (27)-(30))."""

from __future__ import annotations

import numpy as np
import pytest

from riskmarl.envs import EnvConfig, VectorUAVEnv

# (2^(E/B) - 1) sigma^2 / g0 = 31 * 1e-12 / 1e-3 = 3.1e-8 W per m^2 of squared distance.
FACTOR = 31 * 1e-12 / 1e-3
H2 = 100.0**2  # h^2 in m^2
LC2 = 100.0**2  # L_c^2 in m^2 per cell^2

HOVER, PX, MX, PY, MY = range(5)


def act(device: int, direction: int) -> int:
    return 5 * device + direction


def one_uav(**kw: object) -> EnvConfig:
    base = dict(n_uavs=1, devices=((0, 0), (5, 5)), risk_cells=((9, 9),), p_risk=0.0, power_weight=500.0)
    base.update(kw)
    return EnvConfig(**base)  # type: ignore[arg-type]


def run(config: EnvConfig, start: list[list[int]], actions: list[list[int]]) -> tuple[VectorUAVEnv, list]:
    env = VectorUAVEnv(config, num_envs=1)
    env.reset(seed=0, options={"positions": np.array(start)})
    out = [env.step(np.array([a])) for a in actions]
    return env, out


@pytest.mark.parametrize(
    ("cell", "d2"),
    [((0, 0), 0), ((1, 0), 1), ((1, 1), 2), ((3, 4), 25)],
    ids=["distance-0", "distance-1", "diagonal", "distance-5"],
)
def test_power_formula(cell: tuple[int, int], d2: int) -> None:
    _, [(_, r, _, _, info)] = run(one_uav(), [list(cell)], [[act(0, HOVER)]])
    power_w = FACTOR * (H2 + LC2 * d2)
    assert info["sum_power_w"][0] == pytest.approx(power_w, rel=1e-12)
    assert info["sum_power"][0] == pytest.approx(500 * power_w, rel=1e-12)
    # Device 0 served -> AoI 1; device 1 grew from 1 to 2: mean AoI 1.5.
    assert info["mean_aoi"][0] == pytest.approx(1.5)
    assert r[0] == pytest.approx(-1.5 - 500 * power_w, rel=1e-12)


def test_power_at_distance_zero_is_hand_value() -> None:
    # 31 * 1e-12 * 100^2 / 1e-3 = 3.1e-4 W; times lambda = 500: 0.155.
    _, [(_, _, _, _, info)] = run(one_uav(), [[0, 0]], [[act(0, HOVER)]])
    assert info["sum_power"][0] == pytest.approx(0.155, rel=1e-12)


def test_aoi_growth_reset_and_cap() -> None:
    cfg = one_uav(aoi_max=3)
    none = act(2, HOVER)  # device M = 2: serve no device
    _, out = run(cfg, [[0, 0]], [[none], [none], [none], [act(1, HOVER)], [none]])
    aoi = [o[0][0, 2:].tolist() for o in out]
    assert aoi == [[2, 2], [3, 3], [3, 3], [3, 1], [3, 2]]
    assert [o[4]["mean_aoi"][0] for o in out] == [2.0, 3.0, 3.0, 2.0, 2.5]


def test_no_device_action_costs_no_power() -> None:
    _, [(_, r, _, _, info)] = run(one_uav(), [[0, 0]], [[act(2, HOVER)]])
    assert info["sum_power_w"][0] == 0.0
    assert r[0] == pytest.approx(-2.0)  # both AoIs grew to 2


def test_two_uavs_serving_one_device() -> None:
    cfg = one_uav(n_uavs=2)
    _, [(obs, r, _, _, info)] = run(cfg, [[0, 0], [1, 0]], [[act(0, HOVER), act(0, HOVER)]])
    power_w = FACTOR * (H2 + 0) + FACTOR * (H2 + LC2 * 1)
    assert obs[0, 4:].tolist() == [1, 2]
    assert info["sum_power_w"][0] == pytest.approx(power_w, rel=1e-12)
    assert r[0] == pytest.approx(-1.5 - 500 * power_w, rel=1e-12)


@pytest.mark.parametrize(
    ("start", "direction", "end"),
    [
        ((0, 4), MX, (0, 4)),
        ((1, 4), MX, (0, 4)),
        ((9, 4), PX, (9, 4)),
        ((8, 4), PX, (9, 4)),
        ((4, 0), MY, (4, 0)),
        ((4, 1), MY, (4, 0)),
        ((4, 9), PY, (4, 9)),
        ((4, 8), PY, (4, 9)),
        ((4, 4), PX, (6, 4)),
        ((4, 4), HOVER, (4, 4)),
    ],
)
def test_two_cell_moves_clip_at_every_border(start: tuple[int, int], direction: int, end: tuple[int, int]) -> None:
    env, _ = run(one_uav(), [list(start)], [[act(2, direction)]])
    assert tuple(env.positions[0, 0]) == end


def test_one_cell_moves_when_configured() -> None:
    env, _ = run(one_uav(move_cells=1), [[4, 4]], [[act(2, PY)]])
    assert tuple(env.positions[0, 0]) == (4, 5)


@pytest.mark.parametrize("p_risk", [0.0, 1.0])
def test_penalty_at_p_risk_zero_and_one(p_risk: float) -> None:
    cfg = one_uav(n_uavs=2, risk_cells=((4, 4), (4, 5)), p_risk=p_risk, risk_penalty=300.0)
    none = act(2, HOVER)
    # UAV 0 hovers in the region, UAV 1 outside it, for two steps.
    _, out = run(cfg, [[4, 4], [0, 0]], [[none, none], [none, none]])
    for _, r, _, _, info in out:
        assert info["in_risk_region"][0].tolist() == [True, False]
        assert info["risk_event"][0].tolist() == [p_risk == 1.0, False]
        assert info["penalty"][0] == 300.0 * p_risk
        assert r[0] == pytest.approx(-info["mean_aoi"][0] - 300.0 * p_risk)
        assert info["sum_power"][0] == 0.0  # penalties are not part of the power term


def test_each_uav_draws_its_own_penalty() -> None:
    cfg = one_uav(n_uavs=2, risk_cells=((4, 4),), p_risk=1.0, risk_penalty=50.0)
    _, [(_, r, _, _, info)] = run(cfg, [[4, 4], [4, 4]], [[act(2, HOVER), act(2, HOVER)]])
    assert info["penalty"][0] == 100.0
    assert r[0] == pytest.approx(-2.0 - 100.0)


def test_test_reward_divides_cost_by_number_of_uavs() -> None:
    cfg = one_uav(n_uavs=2, risk_cells=((4, 4),), p_risk=1.0, risk_penalty=50.0)
    _, [(_, r, _, _, info)] = run(cfg, [[4, 4], [0, 0]], [[act(2, HOVER), act(0, HOVER)]])
    cost = 50.0 + 500 * FACTOR * H2
    mean_aoi = 1.5
    assert r[0] == pytest.approx(-mean_aoi - cost)
    assert info["test_reward"][0] == pytest.approx(-mean_aoi - cost / 2)


def test_episode_ends_after_episode_length_steps_as_termination() -> None:
    cfg = one_uav(episode_length=3)
    env = VectorUAVEnv(cfg, num_envs=2)
    env.reset(seed=1)
    flags = [env.step(np.zeros((2, 1), dtype=np.int64))[2].tolist() for _ in range(3)]
    assert flags == [[False, False], [False, False], [True, True]]
    trunc_cfg = one_uav(episode_length=2, time_limit_is_terminal=False)
    env = VectorUAVEnv(trunc_cfg, num_envs=1)
    env.reset(seed=1)
    env.step(np.zeros((1, 1), dtype=np.int64))
    _, _, term, trunc, _ = env.step(np.zeros((1, 1), dtype=np.int64))
    assert (term[0], trunc[0]) == (False, True)
