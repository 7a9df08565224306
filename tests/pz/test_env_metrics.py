"""Metrics from the env: a metric the env does not define is left out of every file, not NaN.

On a PettingZoo env without a violation key, training's ``metrics.csv``, ``summary.json``,
``evaluate --json`` and a sweep cell's evaluation files have no violation column (and none of the
UAV world's AoI and power); with ``--violation-info`` the violation column is there. The UAV
world's columns are unchanged (``tests/learner/test_learner_train.py``)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from riskmarl.cli import main
from riskmarl.evaluate import METRIC_KEYS
from riskmarl.experiments.outputs import METRICS_FILE, SUMMARY_FILE, write_evaluation
from riskmarl.experiments.spec import CellSpec
from riskmarl.runfolder import METRICS_COLUMNS, metrics_columns
from riskmarl.training import metrics_row

NOT_THE_ENVS = ("violations_pct", "mean_aoi", "sum_aoi", "sum_power_w", "sum_power")


@pytest.fixture(autouse=True)
def _flag_env_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).parent))


def header(path: Path) -> list[str]:
    with open(path, newline="") as handle:
        return next(csv.reader(handle))


def test_metrics_rows_keep_only_what_the_env_reports() -> None:
    assert list(metrics_row({"return_cvar": -2.0, "return_avg": -1.0})) == ["return_avg", "return_cvar"]
    uav = {key: float(k) for k, key in enumerate(METRIC_KEYS)}
    assert metrics_row(uav) == uav and list(metrics_row(dict(reversed(uav.items())))) == list(METRIC_KEYS)
    assert metrics_columns([]) == METRICS_COLUMNS
    assert "violations_pct" not in metrics_columns([{"epoch": 1, "return_avg": 0.0, "return_cvar": 0.0}])


def test_training_and_evaluating_on_a_pettingzoo_env_leave_out_the_metrics_it_lacks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data, run, keyed = tmp_path / "f.h5", tmp_path / "run", tmp_path / "keyed"
    collect = ["collect", "--env", "flag_env:FlagEnv", "--behaviour", "random", "--episodes", "6", "--fraction", "1"]
    assert main([*collect, "--start", "0", "--out", str(data), "--no-progress"]) == 0
    capsys.readouterr()
    train = ["train", "--algo", "ma-ccql", "--dataset", str(data), "--epochs", "1", "--eval-episodes", "2"]
    assert main([*train, "--out", str(run), "--no-progress", "--no-tensorboard", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    columns = header(run / "metrics.csv")
    assert "return_avg" in columns and "return_cvar" in columns and "eval_s" in columns
    assert not set(NOT_THE_ENVS) & set(columns)
    summary = json.loads((run / "summary.json").read_text())
    for final in (summary["final"], printed["final"], summary["best"]):
        assert not set(NOT_THE_ENVS) & set(final)  # left out, not null
    # a resumed run reads its checkpoint's rows (without those keys) and keeps the same columns
    assert main([*train[:-4], "--epochs", "2", "--eval-episodes", "2", "--out", str(run), "--resume",
                 "--no-progress", "--no-tensorboard"]) == 0
    capsys.readouterr()
    with open(run / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["epoch"] for r in rows] == ["1", "2"] and header(run / "metrics.csv") == columns
    assert main(["evaluate", str(run), "--episodes", "2", "--json"]) == 0
    assert not set(NOT_THE_ENVS) & set(json.loads(capsys.readouterr().out))
    # with a violation key: the violation column, still no AoI or power
    assert main([*train, "--out", str(keyed), "--violation-info", "unsafe", "--no-progress", "--no-tensorboard"]) == 0
    capsys.readouterr()
    columns = header(keyed / "metrics.csv")
    assert "violations_pct" in columns and not set(NOT_THE_ENVS[1:]) & set(columns)


def test_an_evaluation_cell_on_a_pettingzoo_env_writes_only_the_envs_metrics(tmp_path: Path) -> None:
    cell = CellSpec("ma-bc", 0, pz_env={"import_path": "flag_env:FlagEnv", "kwargs": {}}, learner={"eval_episodes": 2})

    def act(obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return np.ones(mask.shape[:2], dtype=np.int64)

    write_evaluation(cell, tmp_path, "behaviour", act, {"policy": "ones"})
    assert header(tmp_path / METRICS_FILE) == ["epoch", "return_avg", "return_cvar", "train_s", "eval_s"]
    final = json.loads((tmp_path / SUMMARY_FILE).read_text())["final"]
    assert final["return_avg"] == -8.0 and not set(NOT_THE_ENVS) & set(final)  # two agents, 4 steps of -1
