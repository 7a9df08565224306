"""The batch env interface (riskmarl.envs.batch): the UAV world natively, PettingZoo envs through
the adapter, the same arrays from both."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from riskmarl.envs import get_preset, make_vector
from riskmarl.envs.batch import (
    Batch,
    BatchEnv,
    PZBatchEnv,
    UAVBatchEnv,
    episode_size,
    make_batch_env,
    shared_view,
)
from riskmarl.envs.pz import spec_from_cli
from riskmarl.errors import ConfigError

PZ_TESTS = Path(__file__).parents[1] / "pz"


@pytest.fixture(autouse=True)
def _flag_env_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(PZ_TESTS))


def test_uav_batch_env_steps_the_vector_env_and_shares_the_state() -> None:
    config = get_preset("paper-2uav").replace(episode_length=3)
    env = make_batch_env(config, 4)
    assert isinstance(env, UAVBatchEnv) and isinstance(env, BatchEnv)
    assert env.meta.violation_key == "in_risk_region" and env.shared_obs
    ref = make_vector(config, num_envs=4, autoreset=False)
    batch = env.reset(7)
    state, _ = ref.reset(seed=7)
    assert batch.obs.shape == (4, 2, config.state_dim) and batch.mask is None and batch.active is None
    assert np.shares_memory(batch.obs, batch.state) and not batch.obs.flags.writeable  # a view, no copy
    np.testing.assert_array_equal(batch.obs[:, 1], state)
    rng = np.random.default_rng(0)
    for _ in range(config.episode_length):
        assert not env.done.any()
        actions = rng.integers(0, config.n_actions, (4, 2))
        res = env.step(actions)
        state, rewards, term, trunc, info = ref.step(actions)
        np.testing.assert_array_equal(res.batch.state, state)
        np.testing.assert_array_equal(res.rewards, rewards)
        np.testing.assert_array_equal(res.report_rewards, info["test_reward"])
        assert res.violation is not None
        np.testing.assert_array_equal(res.violation, info["in_risk_region"])
        assert set(res.metrics) == {"mean_aoi", "sum_power", "sum_power_w", "penalty", "risk_event"}
        np.testing.assert_array_equal(res.terminated | res.truncated, term | trunc)
        np.testing.assert_array_equal(env.positions(), ref.positions)
    assert env.done.all()
    assert [m.name for m in env.step_metrics] == ["mean_aoi", "sum_aoi", "sum_power_w", "sum_power"]


def test_uav_batch_env_refuses_a_pettingzoo_violation_key() -> None:
    with pytest.raises(ConfigError, match="PettingZoo"):
        make_batch_env(get_preset("paper-2uav"), 2, violation_key="unsafe")
    with pytest.raises(ConfigError, match="not a UAV scenario"):
        make_batch_env("paper-2uav", 2)  # type: ignore[arg-type]


def test_pz_batch_env_reports_violations_only_with_a_key() -> None:
    spec = spec_from_cli("flag_env:FlagEnv")
    plain = make_batch_env(spec, 3)
    assert isinstance(plain, PZBatchEnv) and not plain.meta.has_violations and not plain.shared_obs
    plain.reset(0)
    res = plain.step(np.tile([2, 1], (3, 1)))
    assert res.violation is None and res.metrics == {}
    assert res.rewards.tolist() == res.report_rewards.tolist() == [-3.0, -3.0, -3.0]  # team reward: the sum
    keyed = make_batch_env(spec, 3, violation_key="unsafe")
    keyed.reset(0)
    res = keyed.step(np.array([[2, 0], [0, 0], [0, 2]]))
    assert res.violation is not None and res.violation.tolist() == [[True, False], [False, False], [False, True]]
    assert keyed.meta.violation_key == "unsafe" and keyed.positions() is None


def test_pz_batch_env_episodes_end_at_their_own_step_and_leavers_act_on_zeros() -> None:
    env = make_batch_env(spec_from_cli("flag_env:RaggedFlagEnv"), 3)
    batch = env.reset(0)  # copies run 1, 2 and 3 steps
    steps = 0
    while not env.done.all():
        assert batch.acting().obs.shape == (3, 2, 2)
        res = env.step(np.ones((3, 2), dtype=np.int64))
        steps += 1
        batch = res.batch
        if steps == 1:
            assert env.done.tolist() == [True, False, False]
            assert res.batch.active is not None and res.batch.active[1:].tolist() == [[True, False]] * 2
            gone = res.batch.acting()
            assert gone.mask is not None and gone.mask[1, 1].tolist() == [True, False, False]
            assert not gone.obs[1, 1].any() and gone.obs[1, 0].any()
    assert steps == 3


def test_pz_reset_takes_one_seed_per_copy() -> None:
    env = make_batch_env(spec_from_cli("flag_env:RaggedFlagEnv"), 3)
    env.reset(np.array([2, 2, 0]))
    env.step(np.zeros((3, 2), dtype=np.int64))
    assert env.done.tolist() == [False, False, True]
    with pytest.raises(Exception, match="one per copy"):
        env.reset([1, 2])


def test_episode_size_knows_the_uav_length_only() -> None:
    assert episode_size(get_preset("paper-2uav")).steps == 100
    assert episode_size(spec_from_cli("flag_env:FlagEnv")).steps is None


def test_a_shared_batch_builds_its_observations_once_when_read() -> None:
    state = np.arange(12, dtype=np.float32).reshape(3, 4)
    batch = Batch(None, state, agents=2)
    obs = batch.obs
    assert obs is batch.obs and obs.shape == (3, 2, 4) and not obs.flags.writeable
    np.testing.assert_array_equal(obs[:, 0], state)
    np.testing.assert_array_equal(obs[:, 1], state)
    strided = state[:, ::2]  # not contiguous: the broadcast view of numpy
    np.testing.assert_array_equal(shared_view(strided, 3)[:, 2], strided)
    assert Batch(obs, state).obs is obs  # given observations are kept as they are
