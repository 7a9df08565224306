"""The pure transition function of the grid world (riskmarl.envs.dynamics), checked against numbers
worked out by hand (eqs. (27)-(30)), and against the environment that steps with it."""

from __future__ import annotations

import numpy as np
import pytest

from riskmarl.envs import EnvConfig, VectorUAVEnv, rng
from riskmarl.envs.dynamics import Transition, UAVTables, transition, with_risk_events

HOVER, PX, MX, PY, MY = range(5)

#: One UAV, two devices at (0, 0) and (3, 4), A_max 4, a risk region of one cell (3, 0).
TINY = EnvConfig(
    n_uavs=1,
    devices=((0, 0), (3, 4)),
    risk_cells=((3, 0),),
    p_risk=0.5,
    risk_penalty=50.0,
    power_weight=500.0,
    aoi_max=4,
)


def act(device: int, direction: int) -> int:
    return 5 * device + direction


def tiny_step(draw: float) -> Transition:
    # The UAV at (1, 0) moves +x by 2 cells to (3, 0), in the risk region, and serves device 1 at (3, 4).
    pos = np.array([[[1, 0]]])
    aoi = np.array([[4, 2, 1]])  # devices 0 and 1, and the "no device" column
    return transition(UAVTables.from_config(TINY), pos, aoi, np.array([[act(1, PX)]]), risk_draws=np.array([[draw]]))


def test_one_uav_two_devices_by_hand() -> None:
    step = tiny_step(draw=0.2)  # 0.2 < p_risk = 0.5: a risk event
    assert step.pos.tolist() == [[[3, 0]]]
    # eq. (27): device 0 grows 4 -> min(5, A_max = 4) = 4; device 1 grows 2 -> 3, is served -> 1.
    assert step.aoi[0, :2].tolist() == [4, 1]
    assert step.mean_aoi[0] == 2.5
    # eq. (29): d^2 = (3 - 3)^2 + (4 - 0)^2 = 16 cells^2;
    # P = (2^(5e6 / 1e6) - 1) * 1e-12 * (100^2 + 100^2 * 16) / 1e-3 = 31e-9 * 170000 = 5.27e-3 W.
    assert step.sum_power_w[0] == pytest.approx(5.27e-3, rel=1e-12)
    assert step.sum_power[0] == pytest.approx(500 * 5.27e-3, rel=1e-12)  # lambda P = 2.635
    assert step.in_risk.tolist() == [[True]] and step.risk_event.tolist() == [[True]]
    assert step.penalty[0] == 50.0
    # eq. (30) with the penalty: r = -2.5 - (2.635 + 50) = -55.135; with one UAV the test reward is the same.
    assert step.reward[0] == pytest.approx(-55.135, rel=1e-12)
    assert step.test_reward[0] == pytest.approx(-55.135, rel=1e-12)


def test_a_draw_at_p_risk_is_no_event() -> None:
    step = tiny_step(draw=0.5)  # the event needs draw < p_risk
    assert step.in_risk.tolist() == [[True]] and not step.risk_event.any()
    assert step.penalty[0] == 0.0
    assert step.reward[0] == pytest.approx(-2.5 - 2.635, rel=1e-12)


def test_two_uavs_test_reward_divides_the_cost_by_i() -> None:
    cfg = TINY.replace(n_uavs=2, p_risk=1.0)
    tables = UAVTables.from_config(cfg)
    # UAV 0 hovers at (3, 0) (in the region) serving device 0 (d^2 = 9 + 0 = 9); UAV 1 moves -y from
    # (0, 1), clipped at (0, 0), and serves device 0 too (d^2 = 0). Device 1 grows 1 -> 2: mean AoI 1.5.
    step = transition(
        tables,
        np.array([[[3, 0], [0, 1]]]),
        np.array([[1, 1, 1]]),
        np.array([[act(0, HOVER), act(0, MY)]]),
        risk_draws=np.array([[0.99, 0.0]]),
    )
    assert step.pos.tolist() == [[[3, 0], [0, 0]]]
    assert step.aoi[0, :2].tolist() == [1, 2]
    power_w = 31e-9 * (1e4 + 1e4 * 9) + 31e-9 * 1e4  # 3.1e-3 + 3.1e-4 W
    assert step.sum_power_w[0] == pytest.approx(power_w, rel=1e-12)
    assert step.risk_event.tolist() == [[True, False]]  # p_risk 1: the UAV in the region, whatever its draw
    cost = 500 * power_w + 50.0
    assert step.reward[0] == pytest.approx(-1.5 - cost, rel=1e-12)
    assert step.test_reward[0] == pytest.approx(-1.5 - cost / 2, rel=1e-12)


def test_observed_risk_events_and_replacing_them() -> None:
    tables = UAVTables.from_config(TINY)
    args = (tables, np.array([[[1, 0]]]), np.array([[4, 2, 1]]), np.array([[act(1, PX)]]))
    drawn = transition(*args, risk_draws=np.array([[0.2]]))
    observed = transition(*args, risk_event=np.array([[True]]))
    none = transition(*args, risk_event=np.array([[False]]))
    for name in ("pos", "aoi", "in_risk", "risk_event", "sum_power_w", "penalty", "reward", "test_reward"):
        np.testing.assert_array_equal(getattr(observed, name), getattr(drawn, name), err_msg=name)
    assert none.penalty[0] == 0.0 and none.reward[0] == pytest.approx(-2.5 - 2.635, rel=1e-12)
    again = with_risk_events(tables, none, np.array([[True]]))
    for name in ("risk_event", "penalty", "reward", "test_reward"):
        np.testing.assert_array_equal(getattr(again, name), getattr(drawn, name), err_msg=name)
    assert again.pos is none.pos and again.mean_aoi is none.mean_aoi  # the rest is the step's own


def test_one_risk_input_exactly() -> None:
    tables = UAVTables.from_config(TINY)
    args = (tables, np.array([[[1, 0]]]), np.array([[4, 2, 1]]), np.array([[0]]))
    with pytest.raises(TypeError, match="one of risk_draws and risk_event"):
        transition(*args)
    with pytest.raises(TypeError, match="not both"):
        transition(*args, risk_draws=np.zeros((1, 1)), risk_event=np.zeros((1, 1), bool))


def test_pure_inputs_are_not_written_and_tables_are_read_only() -> None:
    tables = UAVTables.from_config(TINY)
    pos, aoi, acts = np.array([[[1, 0]]]), np.array([[4, 2, 1]]), np.array([[act(1, PX)]])
    copies = [a.copy() for a in (pos, aoi, acts)]
    step = transition(tables, pos, aoi, acts, risk_draws=np.array([[0.2]]))
    for before, after in zip(copies, (pos, aoi, acts), strict=True):
        np.testing.assert_array_equal(before, after)
    assert not np.shares_memory(step.pos, pos) and not np.shares_memory(step.aoi, aoi)
    for table in (tables.power, tables.risk_mask, tables.moves):
        assert not table.flags.writeable


def test_the_environment_steps_with_the_transition_function() -> None:
    """64 episodes of paper-3uav with p_risk 0.5: every step of the env is the function's, bit for bit."""
    cfg = EnvConfig(n_uavs=3, p_risk=0.5, risk_penalty=300.0, episode_length=20)
    env = VectorUAVEnv(cfg, num_envs=64)
    obs, _ = env.reset(seed=11)
    tables = UAVTables.from_config(cfg)
    gen = np.random.default_rng(0)
    events = 0
    for t in range(cfg.episode_length):
        pos = obs[:, : 2 * cfg.n_uavs].astype(np.int64).reshape(64, cfg.n_uavs, 2)
        aoi = np.concatenate([obs[:, 2 * cfg.n_uavs :].astype(np.int64), np.ones((64, 1), np.int64)], axis=1)
        acts = gen.integers(0, cfg.n_actions, (64, cfg.n_uavs))
        draws = rng.uniform(11 + np.arange(64), np.zeros(64, np.int64), t, cfg.n_uavs, rng.PURPOSE_RISK)
        step = transition(tables, pos, aoi, acts, risk_draws=draws)
        obs, reward, _, _, info = env.step(acts)
        final = info["final_obs"]
        np.testing.assert_array_equal(final[:, : 2 * cfg.n_uavs], step.pos.reshape(64, -1))
        np.testing.assert_array_equal(final[:, 2 * cfg.n_uavs :], step.aoi[:, :-1])
        np.testing.assert_array_equal(reward, step.reward)
        for key, name in (("in_risk_region", "in_risk"), ("risk_event", "risk_event"), ("test_reward", "test_reward")):
            np.testing.assert_array_equal(info[key], getattr(step, name), err_msg=key)
        for key in ("mean_aoi", "sum_power", "sum_power_w", "penalty"):
            np.testing.assert_array_equal(info[key], getattr(step, key), err_msg=key)
        events += int(step.risk_event.sum())
    assert events > 0
