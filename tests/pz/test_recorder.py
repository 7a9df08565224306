"""The rollout recorder (riskmarl.evaluate) on PettingZoo envs: episodes of different lengths,
violations only with a key, returns computed by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from riskmarl.envs.batch import make_batch_env
from riskmarl.envs.pz import spec_from_cli
from riskmarl.envs.record import INITIAL_STEPS
from riskmarl.evaluate import record_episodes, rollout, rollout_many


@pytest.fixture(autouse=True)
def _flag_env_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).parent))


def unsafe_at_step_one(obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """p takes action 2 (unsafe, reward -2) at t = 1, else 1; q always 1 (observation [t, i])."""
    p = np.where(obs[:, 0, 0] == 1, 2, 1)
    return np.stack([p, np.ones_like(p)], axis=1).astype(np.int64)


def test_episodes_of_different_lengths_are_recorded_to_their_own_end() -> None:
    spec = spec_from_cli("flag_env:RaggedFlagEnv")  # seed s: 1 + s % 3 steps; q leaves after step 1
    r = rollout(unsafe_at_step_one, spec, episodes=3, seed=0, violation_key="unsafe")
    assert r.lengths.tolist() == [1, 2, 3] and r.rewards.shape == (3, 3)
    # step 1: p -1, q -1; step 2: p -2 (q has left); step 3: p -1
    assert r.episode_returns().tolist() == [-2.0, -4.0, -5.0]
    assert r.report_rewards[1:, 0].tolist() == [0.0, 0.0]  # after its end: zeros
    m = r.metrics()
    assert list(m) == ["return_avg", "return_cvar", "violations_pct"]  # no UAV metrics
    assert m["return_avg"] == pytest.approx(-11 / 3) and m["return_cvar"] == -5.0  # ceil(0.15 * 3) = 1 worst
    # violations at step 2 of episodes 1 and 2: 2 of the 6 steps the episodes ran (not of 3 x 3 rows)
    assert m["violations_pct"] == pytest.approx(100 * 2 / 6)
    tail = r.tail_metrics(dataset_worst=-4.5)
    assert tail["worse_than_data"] == 1.0 and "stuck_pct" not in tail


def test_violations_are_left_out_without_a_key() -> None:
    spec = spec_from_cli("flag_env:FlagEnv")
    r = rollout(unsafe_at_step_one, spec, episodes=2, seed=0)
    assert r.violation is None and "violations_pct" not in r.metrics()
    keyed = rollout(unsafe_at_step_one, spec, episodes=2, seed=0, violation_key="unsafe")
    assert keyed.violation is not None and keyed.metrics()["violations_pct"] == 25.0  # step 2 of 4
    assert keyed.episode_returns().tolist() == r.episode_returns().tolist() == [-9.0, -9.0]


def test_rollout_many_on_a_pettingzoo_env_equals_one_rollout_per_policy() -> None:
    spec = spec_from_cli("flag_env:RaggedFlagEnv")

    def always(a: int):  # type: ignore[no-untyped-def]
        return lambda obs, mask: np.full(mask.shape[:2], a, dtype=np.int64)

    acts = [always(0), unsafe_at_step_one, always(2)]
    many = rollout_many(acts, spec, episodes=4, seed=3, violation_key="unsafe")
    for act, got in zip(acts, many, strict=True):
        alone = rollout(act, spec, episodes=4, seed=3, violation_key="unsafe")
        assert got.lengths.tolist() == alone.lengths.tolist() == [1, 2, 3, 1]
        np.testing.assert_array_equal(got.report_rewards, alone.report_rewards)
        assert got.metrics() == alone.metrics()


def test_the_recorder_runs_on_a_batch_env_given_directly() -> None:
    env = make_batch_env(spec_from_cli("flag_env:RaggedFlagEnv"), 2)
    r = record_episodes(env, unsafe_at_step_one, np.array([2, 0]), seed=7)
    assert r.seed == 7 and r.lengths.tolist() == [3, 1] and r.episode_returns().tolist() == [-5.0, -2.0]
    assert r.actions.dtype == np.int64 and r.rewards.dtype == np.float64


def test_episodes_longer_than_the_first_records_grow_and_keep_every_step() -> None:
    # a PettingZoo env's episode length is not known in advance: the records start at INITIAL_STEPS
    # rows and double; every step must survive the doubling (twice here)
    steps = 2 * INITIAL_STEPS + 5
    spec = spec_from_cli("flag_env:FlagEnv", f'{{"length": {steps}}}')
    r = rollout(unsafe_at_step_one, spec, episodes=2, seed=0, violation_key="unsafe")
    assert r.lengths.tolist() == [steps, steps] and r.rewards.shape == (steps, 2)
    assert r.actions.shape == (steps, 2, 2) and r.violation is not None and r.violation.shape == (steps, 2, 2)
    # p takes 2 at t = 1 (reward -2, a violation), else 1; q always 1: -(steps + 1) - steps per episode
    assert r.episode_returns().tolist() == [-(2 * steps + 1.0)] * 2
    assert r.violation[1, :, 0].all() and r.violation.sum() == 2
    assert (r.actions[2:, :, 0] == 1).all() and (r.actions[1, :, 0] == 2).all()
