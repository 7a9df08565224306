"""``riskmarl collect`` and ``riskmarl dataset info|check``: output, exit status, one-line errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import pytest
import torch

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.data import behaviour_policy_path, load_dataset

torch.set_num_threads(1)

SMALL = ["--episode-length", "20", "--episodes", "10", "--no-progress"]


@pytest.fixture(scope="module")
def collected(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "d.h5"
    args = ["collect", "--scenario", "paper-2uav", "--risk-penalty", "300", "--fraction", "0.5", "--seed", "0"]
    assert main([*args, *SMALL, "--dqn-learning-starts", "50", "--out", str(out)]) == 0
    return out


def test_collect_writes_dataset_policy_and_card(collected: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ds = load_dataset(collected)
    assert ds.env_config.risk_penalty == 300.0 and ds.env_config.episode_length == 20
    assert ds.n_transitions == 100 and ds.metadata["slice"]["first_row"] == 100
    assert ds.metadata["behaviour"]["config"]["learning_starts"] == 50
    assert behaviour_policy_path(collected).is_file()


def test_info_text_and_json(collected: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dataset", "info", str(collected)]) == 0
    text = capsys.readouterr().out
    for word in ("transitions     100", "CVaR_0.15", "violation rate", "action coverage", "online-dqn"):
        assert word in text
    assert main(["dataset", "info", str(collected), "--json"]) == 0
    card = json.loads(capsys.readouterr().out)
    assert card["transitions"] == 100
    assert card["episodes"] == {"complete": 5, "partial": 0}
    assert set(card["behaviour_return"]) >= {"mean", "cvar_0.15", "min", "max"}
    assert 0.0 <= card["violation_rate"] <= 1.0
    assert card["action_coverage"]["joint_actions"] == 55**2


def test_check_ok_and_scenario(collected: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dataset", "check", str(collected)]) == 0
    assert capsys.readouterr().out.startswith(f"OK: {collected}")
    args = ["dataset", "check", str(collected), "--scenario", "paper-2uav", "--risk-penalty", "300"]
    assert main([*args, "--episode-length", "20"]) == 0
    assert "matches scenario paper-2uav" in capsys.readouterr().out
    assert main(["dataset", "check", str(collected), "--scenario", "paper-3uav"]) == 2
    line = error_line(capsys)
    assert str(collected) in line and "env_config.n_uavs: expected 3, found 2" in line


def test_check_corrupted_files(collected: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(collected.read_bytes()[:3000])
    assert main(["dataset", "check", str(truncated)]) == 2
    assert str(truncated) in error_line(capsys)

    flipped = tmp_path / "flipped.h5"
    shutil.copy(collected, flipped)
    with h5py.File(flipped, "r") as f:
        offset = f["actions"].id.get_offset()
    raw = bytearray(flipped.read_bytes())
    raw[offset] ^= 0x01  # action 2k <-> 2k + 1: still a valid action
    flipped.write_bytes(bytes(raw))
    assert main(["dataset", "check", str(flipped)]) == 2
    assert "sha256" in error_line(capsys)
    assert main(["dataset", "info", str(flipped)]) == 2
    assert "sha256" in error_line(capsys)

    missing = tmp_path / "missing.h5"
    shutil.copy(collected, missing)
    with h5py.File(missing, "a") as f:
        del f["rewards"]
    assert main(["dataset", "check", str(missing)]) == 2
    assert "rewards: expected an array, found missing" in error_line(capsys)


def test_collect_flag_errors(collected: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["collect", "--out", str(collected), *SMALL]) == 2
    assert "exists" in error_line(capsys)
    out = str(tmp_path / "x.h5")
    assert main(["collect", "--out", out, "--fraction", "0.7", *SMALL]) == 2
    assert "fraction + start <= 1" in error_line(capsys)
    assert main(["collect", "--out", out, "--behaviour", "expert", *SMALL]) == 2
    assert "--policy" in error_line(capsys)
    assert main(["collect", "--out", out, "--behaviour", "random", "--dqn-lr", "0.1", *SMALL]) == 2
    assert "only for online-dqn and replay" in error_line(capsys)
    assert main(["collect", "--out", out, "--dqn-gamma", "2", *SMALL]) == 2
    assert "gamma: 2.0 is out of range" in error_line(capsys)
    assert not Path(out).exists()


def test_collect_random_and_medium_tiers(collected: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.h5"
    assert main(["collect", "--behaviour", "random", "--risk-penalty", "300", "--out", str(out), *SMALL]) == 0
    assert load_dataset(out).metadata["behaviour"]["name"] == "random"
    med = tmp_path / "m.h5"
    policy = str(behaviour_policy_path(collected))
    args = ["collect", "--behaviour", "medium", "--policy", policy, "--epsilon", "0.5", "--out", str(med)]
    assert main([*args, *SMALL]) == 0
    behaviour = load_dataset(med).metadata["behaviour"]
    assert behaviour["name"] == "medium" and behaviour["epsilon"] == 0.5 and behaviour["policy_file"] == "d.policy.pt"
