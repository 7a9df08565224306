"""`riskmarl evaluate`: test episodes worse than the dataset's worst episode (the run's own
dataset found through its config.json, or --dataset)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from riskmarl.cli import main
from riskmarl.data import dataset_card, load_dataset
from riskmarl.evaluate import rollout
from riskmarl.policy import load_policy
from riskmarl.training import train, train_config


def test_worse_than_data_is_counted_against_the_run_dataset(
    tmp_path: Path, tiny_dataset_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data_file = tmp_path / "data.h5"
    shutil.copy(tiny_dataset_file, data_file)
    cfg = train_config("ma-ccqr-iqn", data_file, epochs=1, eval_episodes=4, tensorboard=False, hidden=(8, 8))
    train(cfg, tmp_path / "run", progress=False)
    worst = float(dataset_card(load_dataset(data_file))["behaviour_return"]["min"])
    policy = load_policy(tmp_path / "run" / "policy.pt")
    returns = rollout(policy, policy.env_config, episodes=30).episode_returns() / 1000.0
    expected = int(np.sum(returns < worst))
    assert 0 < expected < 30  # the count is informative on this data

    assert main(["evaluate", str(tmp_path / "run"), "--episodes", "30", "--json"]) == 0
    out: dict[str, Any] = json.loads(capsys.readouterr().out)
    assert out["dataset_worst"] == pytest.approx(worst) and out["worse_than_data"] == expected
    assert out["dataset"] == str(data_file)

    data_file.rename(tmp_path / "moved.h5")  # the run's dataset is gone: no count unless --dataset
    assert main(["evaluate", str(tmp_path / "run"), "--episodes", "30", "--json"]) == 0
    assert "worse_than_data" not in json.loads(capsys.readouterr().out)
    assert main(["evaluate", str(tmp_path / "run"), "--episodes", "30", "--dataset", str(tmp_path / "moved.h5")]) == 0
    text = capsys.readouterr().out
    assert f"{expected} of 30 test episodes returned less than the dataset's worst episode" in text
