"""Fixtures of the learner tests: small in-memory datasets (no dependency on riskmarl.data)."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
import torch

from riskmarl.envs import EnvConfig, get_preset, make_vector


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """The machine is shared: every learner test runs torch on one thread."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@dataclass
class MemoryDataset:
    """The arrays and metadata of an OfflineDataset, in memory (the learner reads only these)."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminals: np.ndarray
    truncations: np.ndarray
    env: EnvConfig
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def env_config(self) -> EnvConfig:
        return self.env


def random_dataset(env: EnvConfig, episodes: int, seed: int = 0) -> MemoryDataset:
    """``episodes`` whole episodes of uniformly random joint actions, rows in time order per episode."""
    vec = make_vector(env, num_envs=episodes, autoreset=False)
    obs, _ = vec.reset(seed=seed)
    rng = np.random.default_rng(seed)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "act", "rew", "next", "term", "trunc")}
    for _ in range(env.episode_length):
        act = rng.integers(0, env.n_actions, size=(episodes, env.n_uavs))
        nxt, rew, term, trunc, _info = vec.step(act)
        for k, v in zip(cols, (obs, act, rew, nxt, term, trunc), strict=True):
            cols[k].append(np.asarray(v))
        obs = nxt
        if (term | trunc).all():
            break
    # episode-major order: [E, T, ...] -> [E * T, ...]
    arr = {k: np.stack(v, axis=1).reshape(-1, *v[0].shape[1:]) for k, v in cols.items()}
    digest = hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arr.values())).hexdigest()
    return MemoryDataset(
        observations=arr["obs"].astype(np.float32),
        actions=arr["act"].astype(np.int64),
        rewards=arr["rew"].astype(np.float32),
        next_observations=arr["next"].astype(np.float32),
        terminals=arr["term"].astype(bool),
        truncations=arr["trunc"].astype(bool),
        env=env,
        metadata={"sha256": digest, "env_config": env.to_dict(), "seed": seed},
    )


@pytest.fixture(scope="session")
def tiny_env() -> EnvConfig:
    """The 2-UAV scenario with 20-step episodes (fast rollouts)."""
    return get_preset("paper-2uav").replace(episode_length=20)


@pytest.fixture(scope="session")
def tiny_dataset(tiny_env: EnvConfig) -> MemoryDataset:
    """300 random transitions (15 episodes of 20 steps) of the tiny scenario."""
    return random_dataset(tiny_env, episodes=15, seed=3)
