"""The `riskmarl algos`, `riskmarl train` and `riskmarl evaluate` commands."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from riskmarl.algos import ALGORITHMS
from riskmarl.cli import main
from riskmarl.io import read_metrics_csv
from riskmarl.training import train, train_config


def test_algos_lists_all_ten_with_full_configs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["algos", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert list(listed) == list(ALGORITHMS)
    for name, entry in listed.items():
        assert entry["config"] == ALGORITHMS[name].config.to_dict()
    assert main(["algos"]) == 0
    table = capsys.readouterr().out
    assert all(name in table for name in ALGORITHMS)
    assert "MA-CCQR-CVaR" in table and "0.15" in table


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--algo", "ma-ccqr-cvr"], "did you mean 'ma-ccqr-cvar'"),
        (["--algo", "ma-ciql", "--epochs", "0"], "epochs: 0 is out of range"),
        (["--algo", "ma-ciql", "--lr", "-0.001"], "lr: -0.001 is out of range"),
        (["--algo", "ma-ciql", "--lr", "2"], "lr: 2.0 is out of range; allowed: a number in (0, 1]"),
        (["--algo", "ma-ciqr-cvar", "--risk-level", "0"], "risk_level: 0.0 is out of range; allowed: a number in (0"),
        (["--algo", "ma-ciqr-cvar", "--risk-level", "1.2"], "risk_level: 1.2 is out of range"),
        (["--algo", "ma-ciqr", "--mixing", "vdn", "--cql-alpha", "-1"], "cql_alpha: -1.0 is out of range"),
    ],
)
def test_train_bad_flags_give_one_line_errors(
    flags: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["train", "--dataset", str(tmp_path / "none.h5"), "--out", str(tmp_path / "run"), *flags])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert err.count("\n") == 1 and err.startswith("riskmarl: error: ")
    assert not (tmp_path / "run").exists()


def test_evaluate_a_run_folder_a_policy_and_a_checkpoint(
    tmp_path: Path, tiny_dataset: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = train_config("ma-ciql", "memory.h5", epochs=1, eval_episodes=8, tensorboard=False, hidden=(32, 32))
    train(cfg, tmp_path / "run", dataset=tiny_dataset, progress=False)
    last = read_metrics_csv(tmp_path / "run" / "metrics.csv")[-1]
    assert main(["evaluate", str(tmp_path / "run"), "--episodes", "8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["return_avg"] == last["return_avg"] and out["violations_pct"] == last["violations_pct"]
    assert out["algo"] == "ma-ciql"
    assert main(["evaluate", str(tmp_path / "run" / "checkpoints" / "best.pt"), "--episodes", "8", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["return_avg"] == last["return_avg"]
    npz = tmp_path / "roll.npz"
    assert main(["evaluate", str(tmp_path / "run" / "policy.pt"), "--episodes", "3", "--save-rollout", str(npz)]) == 0
    text = capsys.readouterr().out
    assert "average return / 1000" in text and "violations" in text
    import numpy as np

    with np.load(npz) as z:
        assert z["positions"].shape == (21, 3, 2, 2) and z["episode_returns"].shape == (3,)
    # an environment override (another risk penalty) changes the scenario, not the policy
    assert main(["evaluate", str(tmp_path / "run"), "--episodes", "8", "--risk-penalty", "300", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["violations_pct"] == last["violations_pct"]


def test_evaluate_refuses_foreign_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"not a policy")
    assert main(["evaluate", str(bad)]) == 2
    assert "not a riskmarl policy file" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path)]) == 2
    assert "without policy.pt" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "missing.pt")]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small random-behaviour dataset file written by riskmarl.data (10 episodes of 20 steps)."""
    from riskmarl.data import collect_dataset
    from riskmarl.envs import get_preset

    env = get_preset("paper-2uav").replace(episode_length=20)
    out = tmp_path_factory.mktemp("data") / "random.h5"
    return collect_dataset(env, out, behaviour="random", fraction=1.0, start=0.0, episodes=10, seed=0, progress=False)


def test_train_resume_and_evaluate_through_the_cli(
    dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    common = ["train", "--algo", "ma-ccqr-cvar", "--dataset", str(dataset_file), "--out", str(run),
              "--hidden", "[32, 32]", "--eval-episodes", "5", "--no-progress", "--no-tensorboard"]
    assert main([*common, "--epochs", "2"]) == 0
    assert "run: " in capsys.readouterr().out
    info = json.loads((run / "config.json").read_text())
    from riskmarl.data import load_dataset

    assert info["dataset_sha256"] == load_dataset(dataset_file).metadata["sha256"]
    assert info["train"]["learner"]["hidden"] == [32, 32] and info["train"]["learner"]["risk_level"] == 0.15
    # the folder holds a run: refused without --resume / --overwrite
    assert main([*common, "--epochs", "3"]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main([*common, "--epochs", "3", "--resume"]) == 0
    assert [r["epoch"] for r in read_metrics_csv(run / "metrics.csv")] == [1, 2, 3]
    capsys.readouterr()
    assert main(["evaluate", str(run), "--episodes", "5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["return_avg"] == read_metrics_csv(run / "metrics.csv")[-1]["return_avg"]


def test_train_refuses_a_corrupt_dataset(
    dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.h5"
    data = bytearray(dataset_file.read_bytes())
    bad.write_bytes(bytes(data[: len(data) // 2]))
    code = main(["train", "--algo", "ma-ciql", "--dataset", str(bad), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("riskmarl: error: ") and str(bad) in err and err.count("\n") == 1


def test_evaluate_the_collectors_behaviour_policy(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from riskmarl.data import behaviour_policy_path, collect_dataset
    from riskmarl.envs import get_preset
    from riskmarl.evaluate import evaluate_policy
    from riskmarl.policy import load_policy

    env = get_preset("paper-2uav").replace(episode_length=20)
    data = collect_dataset(
        env, tmp_path / "dqn.h5", behaviour="online-dqn", episodes=4, fraction=1.0, start=0.0, seed=0,
        progress=False, learning_starts=20, hidden=[32, 32],
    )
    policy_file = behaviour_policy_path(data)
    assert main(["evaluate", str(policy_file), "--episodes", "6", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    policy = load_policy(policy_file)
    assert out["return_avg"] == evaluate_policy(policy, env, episodes=6)["return_avg"]
