"""Helpers of the learner tests (imported by their conftest and tests)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from riskmarl.data import OfflineDataset, arrays_sha256, collect_dataset, load_dataset
from riskmarl.envs import EnvConfig


def random_dataset(env: EnvConfig, episodes: int, seed: int, folder: Path) -> OfflineDataset:
    """``episodes`` whole episodes of uniformly random joint actions (a validated dataset)."""
    path = collect_dataset(
        env, folder / f"random-{seed}.h5", behaviour="random", fraction=1.0, start=0.0, episodes=episodes,
        seed=seed, progress=False,
    )
    return load_dataset(path)


def variant(dataset: OfflineDataset, **arrays: np.ndarray) -> OfflineDataset:
    """A copy of ``dataset`` with some arrays replaced and its checksum recomputed (so that the
    dataset's validation gets past the checksum to the arrays' values)."""
    out = dataclasses.replace(dataset, metadata=dict(dataset.metadata), **arrays)
    out.metadata["sha256"] = arrays_sha256(out.arrays())
    return out
