"""The whole pipeline (collect, dataset check, train, evaluate, frontier) through the same commands
on mpe2's simple_spread and on the UAV env; violations from an info key; the one-line refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.envs.pz import spec_from_cli
from riskmarl.evaluate import rollout

SPREAD_KWARGS = '{"N": 2, "continuous_actions": false, "max_cycles": 5}'
SPREAD = ["--env", "mpe2.simple_spread_v4:parallel_env", "--env-kwargs", SPREAD_KWARGS]
UAV = ["--scenario", "paper-2uav", "--episode-length", "5"]


@pytest.fixture(autouse=True)
def _flag_env_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).parent))


@pytest.mark.parametrize("env", [SPREAD, UAV], ids=["simple_spread", "uav"])
def test_collect_check_train_evaluate_frontier(
    env: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data, run = tmp_path / "d.h5", tmp_path / "run"
    collect = ["collect", *env, "--behaviour", "random", "--episodes", "8", "--fraction", "1", "--start", "0"]
    assert main([*collect, "--out", str(data), "--no-progress"]) == 0
    assert main(["dataset", "check", str(data)]) == 0
    train = ["train", "--algo", "ma-ccqr", "--dataset", str(data), "--out", str(run), "--epochs", "2"]
    assert main([*train, "--eval-episodes", "3", "--no-progress", "--no-tensorboard", "--json"]) == 0
    capsys.readouterr()
    metrics = (run / "metrics.csv").read_text().splitlines()
    assert len(metrics) == 3  # header and 2 epochs
    assert main(["evaluate", str(run), "--episodes", "4", "--json"]) == 0
    scored = json.loads(capsys.readouterr().out)
    assert np.isfinite(scored["return_avg"]) and scored["return_cvar"] <= scored["return_avg"]
    out = tmp_path / "fr"
    assert main(["frontier", str(run), "--risk", "mean,cvar:0.5", "--episodes", "4", "--out", str(out)]) == 0
    assert (out / "frontier.csv").is_file()


def test_violation_info_counts_steps_where_some_agent_flags(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = spec_from_cli("flag_env:FlagEnv")
    # agent p always 2 (unsafe), q always 0: every step is a violation; both 0: none
    def const(a: int, b: int):  # type: ignore[no-untyped-def]
        return lambda obs, mask: np.tile([a, b], (obs.shape[0], 1))

    always = rollout(const(2, 0), spec, 3, seed=0, violation_key="unsafe")
    assert always.metrics()["violations_pct"] == 100.0
    assert always.episode_returns().tolist() == [-8.0, -8.0, -8.0]  # 4 steps of -2 (team reward: the sum)
    never = rollout(const(0, 0), spec, 3, 0, violation_key="unsafe")
    assert never.metrics()["violations_pct"] == 0.0
    # unsafe every other step (t = 0, 2 of 4): 50 %
    def every_other(obs, mask):  # type: ignore[no-untyped-def]
        return np.where(obs[:, :1, 0] % 2 == 0, 2, 0).repeat(2, 1)

    half = rollout(every_other, spec, 2, 0, violation_key="unsafe")
    assert half.metrics()["violations_pct"] == 50.0
    assert "violations_pct" not in rollout(const(0, 0), spec, 2, 0).metrics()  # no key: left out, not NaN
    # through the CLI: train with --violation-info, then evaluate with it
    data, run = tmp_path / "f.h5", tmp_path / "run"
    collect = ["collect", "--env", "flag_env:FlagEnv", "--behaviour", "random", "--episodes", "8", "--fraction", "1"]
    assert main([*collect, "--start", "0", "--out", str(data), "--no-progress"]) == 0
    train = ["train", "--algo", "ma-ccql", "--dataset", str(data), "--out", str(run), "--epochs", "1"]
    assert main([*train, "--eval-episodes", "2", "--violation-info", "unsafe", "--no-progress", "--json"]) == 0
    capsys.readouterr()
    row = (run / "metrics.csv").read_text().splitlines()
    assert row[1].split(",")[row[0].split(",").index("violations_pct")] not in ("", "nan")
    assert main(["evaluate", str(run), "--episodes", "2", "--violation-info", "unsafe", "--json"]) == 0
    assert 0.0 <= json.loads(capsys.readouterr().out)["violations_pct"] <= 100.0


def test_pettingzoo_refusals_are_one_line_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data, run = tmp_path / "d.h5", tmp_path / "run"
    collect = ["collect", *SPREAD, "--behaviour", "random", "--episodes", "4", "--fraction", "1", "--start", "0"]
    assert main([*collect, "--out", str(data), "--no-progress"]) == 0
    train = ["train", "--algo", "ma-ccqr", "--dataset", str(data), "--out", str(run), "--epochs", "1"]
    assert main([*train, "--eval-episodes", "2", "--no-progress", "--json"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(run), "--p-risk", "0.5"]) == 2
    assert "UAV scenario flags" in error_line(capsys)
    assert main(["evaluate", str(run), "--save-rollout", str(tmp_path / "r.npz")]) == 2
    assert "--save-rollout" in error_line(capsys)
    # a UAV dataset's run refuses --violation-info
    uav = tmp_path / "u.h5"
    assert main(["collect", *UAV, "--behaviour", "random", "--episodes", "4", "--out", str(uav), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(run), "--episodes", "2", "--dataset", str(uav)]) == 2  # a dataset of another env
    assert "u.h5" in error_line(capsys)
    bad = ["train", "--algo", "ma-ccqr", "--dataset", str(uav), "--out", str(tmp_path / "u"), "--epochs", "1"]
    assert main([*bad, "--violation-info", "unsafe", "--no-progress"]) == 2
    assert "violation_info" in error_line(capsys)
    # the mixing and baselines presets run on the per-agent data
    for algo in ("ma-qmix-cqr", "ma-bc", "ma-cfcql"):
        out = tmp_path / algo
        args = ["train", "--algo", algo, "--dataset", str(data), "--out", str(out), "--epochs", "1"]
        assert main([*args, "--eval-episodes", "2", "--no-progress", "--json"]) == 0, algo
