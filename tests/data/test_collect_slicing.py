"""The dataset slice: arithmetic at the published sizes, validation, and the rows it keeps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from riskmarl.data import behaviour_policy_path, collect_dataset, load_dataset, slice_rows
from riskmarl.data.collect import rollout
from riskmarl.envs import resolve
from riskmarl.errors import ConfigError

torch.set_num_threads(1)


def test_published_sizes() -> None:
    # 300 episodes x 100 steps = 30,000 transitions, slices from the midpoint.
    assert slice_rows(30_000, 0.16, 0.5) == (15_000, 4_800)
    assert slice_rows(30_000, 0.06, 0.5) == (15_000, 1_800)
    assert slice_rows(30_000, 1.0, 0.0) == (0, 30_000)
    assert slice_rows(30_000, 0.5, 0.5) == (15_000, 15_000)  # exactly fits


@pytest.mark.parametrize(
    ("fraction", "start", "message"),
    [
        (0.0, 0.5, r"fraction: 0.0 is out of range; allowed: a number in \(0, 1\]"),
        (1.2, 0.0, r"fraction: 1.2 is out of range"),
        (0.16, 1.0, r"start: 1.0 is out of range; allowed: a number in \[0, 1\)"),
        (0.16, -0.1, r"start: -0.1 is out of range"),
        (0.6, 0.5, r"needs rows 15000 .. 32999 but the run has 30000 transitions"),
        (1e-6, 0.5, r"is 0.03 rows; allowed: at least 1 row"),
        (float("nan"), 0.5, r"fraction: nan is not a finite number"),
    ],
)
def test_invalid_slices(fraction: float, start: float, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        slice_rows(30_000, fraction, start)


def test_collect_validates_before_running(tmp_path: Path) -> None:
    env = resolve("paper-2uav", episode_length=10)
    with pytest.raises(ConfigError, match="fraction"):
        collect_dataset(env, tmp_path / "x.h5", fraction=0.9, start=0.5, episodes=2, progress=False)
    with pytest.raises(ConfigError, match="replay keeps the whole run"):
        collect_dataset(env, tmp_path / "x.h5", "replay", fraction=0.16, episodes=2, progress=False)
    with pytest.raises(ConfigError, match="behaviour: 'offline' is not known"):
        collect_dataset(env, tmp_path / "x.h5", "offline", episodes=2, progress=False)
    with pytest.raises(ConfigError, match="episodes"):
        collect_dataset(env, tmp_path / "x.h5", episodes=0, progress=False)
    with pytest.raises(ConfigError, match="learning_rate: unknown option of behaviour online-dqn"):
        collect_dataset(env, tmp_path / "x.h5", episodes=2, progress=False, learning_rate=1e-3)
    with pytest.raises(ConfigError, match="epsilon: unknown option of behaviour random"):
        collect_dataset(env, tmp_path / "x.h5", "random", episodes=2, progress=False, epsilon=0.1)
    with pytest.raises(ConfigError, match="policy: missing"):
        collect_dataset(env, tmp_path / "x.h5", "expert", episodes=2, progress=False)
    with pytest.raises(ConfigError, match=r"gamma: 1\.5 is out of range"):
        collect_dataset(env, tmp_path / "x.h5", episodes=2, progress=False, gamma=1.5)
    assert list(tmp_path.iterdir()) == []


def test_the_slice_is_the_run_rows(tmp_path: Path) -> None:
    """The kept rows are exactly rows [first, first + n) of the whole run (random tier: replayable)."""
    env = resolve("paper-2uav", episode_length=10)
    whole = rollout(env, None, 8, seed=5, epsilon=1.0, progress=False)
    ds = load_dataset(collect_dataset(env, tmp_path / "s.h5", "random", 0.25, 0.35, episodes=8, seed=5, progress=False))
    first, n = slice_rows(80, 0.25, 0.35)
    assert (first, n) == (28, 20)
    np.testing.assert_array_equal(ds.observations, whole.observations[28:48])
    np.testing.assert_array_equal(ds.actions, whole.actions[28:48])
    np.testing.assert_array_equal(ds.infos["test_reward"], whole.infos["test_reward"][28:48])
    assert ds.metadata["slice"]["first_row_starts_episode"] is False
    # 28 .. 47: rows 28, 29 end episode 2 (partial), 30 .. 39 one complete episode, 40 .. 47 partial.
    assert ds.episodes() == [(0, 2, False), (2, 12, True), (12, 20, False)]


def test_replay_keeps_everything_and_saves_the_policy(tmp_path: Path) -> None:
    env = resolve("paper-2uav", episode_length=10)
    out = tmp_path / "replay.h5"
    ds = load_dataset(collect_dataset(env, out, "replay", episodes=4, progress=False, learning_starts=20))
    assert ds.n_transitions == 40  # all 4 x 10 rows
    assert behaviour_policy_path(out).is_file()


def test_behaviour_policy_path() -> None:
    assert behaviour_policy_path("runs/d16.h5") == Path("runs/d16.policy.pt")
    assert behaviour_policy_path("runs/d.v2.hdf5") == Path("runs/d.v2.policy.pt")
    assert behaviour_policy_path("runs/data") == Path("runs/data.policy.pt")
