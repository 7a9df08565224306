"""`riskmarl evaluate` and the datasets it compares with: a run folder's config.json does not make
it open a path of the file's choosing, and a --dataset of another scenario is refused."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import pytest
import torch

import riskmarl.data
from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.data import collect_dataset, load_dataset
from riskmarl.envs import EnvConfig, get_preset
from riskmarl.nets import NetSpec, make_net
from riskmarl.policy import QPolicy


def _uav_run(folder: Path, env: EnvConfig, config: dict[str, Any]) -> Path:
    """A run folder: an untrained policy of ``env`` and the given config.json."""
    torch.manual_seed(0)
    net = make_net(NetSpec(env.n_uavs, env.state_dim, env.n_actions, 4, (8,)))
    folder.mkdir(parents=True)
    QPolicy(net, env, 1.0, {"algo": "ma-ccqr", "seed": 0}).save(folder / "policy.pt")
    (folder / "config.json").write_text(json.dumps(config))
    return folder


@pytest.fixture
def opened(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Every path h5py opens and every dataset fully loaded while the test runs."""
    paths: list[str] = []
    real_file, real_load = h5py.File, riskmarl.data.load_dataset

    def file(name: Any, *args: Any, **kwargs: Any) -> Any:
        paths.append(str(name))
        return real_file(name, *args, **kwargs)

    def load(path: Any, *args: Any, **kwargs: Any) -> Any:
        paths.append("load:" + str(path))
        return real_load(path, *args, **kwargs)

    monkeypatch.setattr(h5py, "File", file)
    monkeypatch.setattr(riskmarl.data, "load_dataset", load)
    return paths


def test_a_config_json_naming_any_file_does_not_make_evaluate_open_it(
    tmp_path: Path, tiny_env: EnvConfig, tiny_dataset_file: Path, opened: list[str],
    capsys: pytest.CaptureFixture[str],
) -> None:
    secret = tmp_path / "secret.txt"
    secret.write_text("not yours to read")
    run = _uav_run(tmp_path / "run", tiny_env, {"train": {"dataset": str(secret)}, "dataset_sha256": "0" * 64})
    assert main(["evaluate", str(run), "--episodes", "2", "--json"]) == 0
    assert "worse_than_data" not in json.loads(capsys.readouterr().out)
    assert not any(str(secret) in p for p in opened)
    # a real dataset file with another checksum than the run recorded: its metadata is read, never its arrays
    other = {"train": {"dataset": str(tiny_dataset_file)}, "dataset_sha256": "0" * 64}
    (run / "config.json").write_text(json.dumps(other))
    assert main(["evaluate", str(run), "--episodes", "2", "--json"]) == 0
    assert "worse_than_data" not in json.loads(capsys.readouterr().out)
    assert not any(p.startswith("load:") for p in opened)
    # the run's own dataset, recorded with its checksum, is still found (as training records it)
    sha = load_dataset(tiny_dataset_file).metadata["sha256"]
    (run / "config.json").write_text(json.dumps({"train": {"dataset": str(tiny_dataset_file)}, "dataset_sha256": sha}))
    assert main(["evaluate", str(run), "--episodes", "2", "--json"]) == 0
    assert "worse_than_data" in json.loads(capsys.readouterr().out)


def test_evaluate_refuses_a_dataset_of_another_scenario(
    tmp_path: Path, tiny_env: EnvConfig, tiny_dataset_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _uav_run(tmp_path / "run", tiny_env, {})
    three = collect_dataset(
        get_preset("paper-3uav").replace(episode_length=5), tmp_path / "three.h5", behaviour="random",
        fraction=1.0, start=0.0, episodes=2, seed=0, progress=False,
    )
    assert main(["evaluate", str(run), "--episodes", "2", "--dataset", str(three)]) == 2
    line = error_line(capsys)
    assert "--dataset: " in line and "env_config.n_uavs: expected 2, found 3" in line
    assert main(["evaluate", str(run), "--episodes", "2", "--dataset", str(tiny_dataset_file), "--json"]) == 0
    assert "worse_than_data" in json.loads(capsys.readouterr().out)  # its own scenario: compared
