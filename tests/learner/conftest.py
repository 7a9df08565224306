"""Fixtures of the learner tests: small datasets of random behaviour, collected by riskmarl.data."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from riskmarl.data import OfflineDataset, collect_dataset, load_dataset
from riskmarl.envs import EnvConfig, get_preset


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """The machine is shared: every learner test runs torch on one thread."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tiny_env() -> EnvConfig:
    """The 2-UAV scenario with 20-step episodes (fast rollouts)."""
    return get_preset("paper-2uav").replace(episode_length=20)


@pytest.fixture(scope="session")
def tiny_dataset_file(tiny_env: EnvConfig, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """300 random transitions (15 episodes of 20 steps) of the tiny scenario, as a file."""
    return collect_dataset(
        tiny_env, tmp_path_factory.mktemp("tiny") / "random-3.h5", behaviour="random", fraction=1.0, start=0.0,
        episodes=15, seed=3, progress=False,
    )


@pytest.fixture(scope="session")
def tiny_dataset(tiny_dataset_file: Path) -> OfflineDataset:
    """The dataset of :func:`tiny_dataset_file`, loaded."""
    return load_dataset(tiny_dataset_file)
