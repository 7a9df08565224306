"""The same seed gives the same arrays (and file bytes); another seed gives other data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from riskmarl.data import collect_dataset, load_dataset
from riskmarl.envs import resolve

torch.set_num_threads(1)

ENV = resolve("paper-2uav", episode_length=20)


def _collect(folder: Path, behaviour: str, seed: int, **options: object) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    return collect_dataset(
        ENV, folder / "d.h5", behaviour, fraction=0.5, start=0.5, episodes=8, seed=seed, progress=False, **options
    )


@pytest.mark.parametrize("behaviour", ["online-dqn", "random"])
def test_same_seed_same_bytes(tmp_path: Path, behaviour: str) -> None:
    options = {"learning_starts": 40} if behaviour == "online-dqn" else {}
    a = _collect(tmp_path / "a", behaviour, 7, **options)
    b = _collect(tmp_path / "b", behaviour, 7, **options)
    da, db = load_dataset(a), load_dataset(b)
    for name, arr in da.arrays().items():
        other = db.arrays()[name]
        assert arr.dtype == other.dtype and arr.tobytes() == other.tobytes(), name
    assert da.metadata == db.metadata
    assert a.read_bytes() == b.read_bytes()  # no timestamps in the file either
    c = _collect(tmp_path / "c", behaviour, 8, **options)
    dc = load_dataset(c)
    assert dc.metadata["sha256"] != da.metadata["sha256"]
    assert not np.array_equal(dc.actions, da.actions)


def test_global_torch_rng_is_left_alone(tmp_path: Path) -> None:
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    _collect(tmp_path / "x", "online-dqn", 1, learning_starts=40)
    np.testing.assert_array_equal(torch.rand(3).numpy(), expected.numpy())
