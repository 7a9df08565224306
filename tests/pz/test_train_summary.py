"""The end of `riskmarl train` on a PettingZoo env: returns in the env's own units (no "/ 1000"),
only the metrics the env defines, summary.json naming the unit, --json strict."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pz_policy_helpers import SPREAD, SPREAD_KWARGS

from riskmarl.cli import main
from riskmarl.cli.train import summary_text
from riskmarl.io import strict_json_value as strict_json


def test_train_on_mpe2_labels_returns_in_the_envs_units(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, run = tmp_path / "d.h5", tmp_path / "run"
    collect = ["collect", "--env", SPREAD, "--env-kwargs", SPREAD_KWARGS, "--behaviour", "random", "--episodes", "6"]
    assert main([*collect, "--fraction", "1", "--start", "0", "--out", str(data), "--no-progress"]) == 0
    train = ["train", "--algo", "ma-ccqr", "--dataset", str(data), "--out", str(run), "--epochs", "1"]
    train += ["--eval-episodes", "2", "--hidden", "[8]", "--no-tensorboard", "--no-progress"]
    capsys.readouterr()
    assert main(train) == 0
    text = capsys.readouterr().out
    assert "/ 1000" not in text and "nan" not in text.lower()
    header = next(line for line in text.splitlines() if "test metrics" in line)
    assert header.split()[2:] == ["return", "CVaR_0.15"]  # no violations, AoI or power: the env has none
    summary = json.loads((run / "summary.json").read_text())
    assert (summary["return_unit"], summary["return_label"]) == ("", "return")
    assert f"{summary['final']['return_avg']:.4f}" in text
    assert main([*train, "--resume", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out, parse_constant=lambda name: pytest.fail(f"{name} in --json"))
    assert printed["final"].get("violations_pct") is None and printed["return_label"] == "return"


def test_the_summary_text_follows_the_units_of_the_summary() -> None:
    row = {"epoch": 3, "return_avg": -1.25, "return_cvar": -2.5, "violations_pct": 4.0, "mean_aoi": 7.0,
           "sum_power_w": 12.0}
    uav = {"algo": "ma-ccqr", "paper_name": "MA-CCQR", "seed": 0, "epochs": 3, "dataset": "d.h5", "final": row,
           "best": row, "select_by": "return_avg", "train_s_total": 1.0, "eval_s_total": 1.0, "out_dir": "run",
           "return_unit": "/ 1000"}
    text = summary_text(uav)
    assert "return / 1000" in text and "CVaR_0.15 / 1000" in text and "violations" in text and "mean AoI" in text
    old = {k: v for k, v in uav.items() if k != "return_unit"}  # a summary.json written before the unit
    assert summary_text(old) == text
    pz_row = {**row, "violations_pct": math.nan, "mean_aoi": math.nan, "sum_power_w": math.nan}
    pz = {**uav, "final": pz_row, "best": pz_row, "return_unit": "", "env": "m:f {}"}
    text = summary_text(pz)
    assert "/ 1000" not in text and "violations" not in text and "AoI" not in text and "nan" not in text
    assert strict_json({"a": [math.nan, 1.0], "b": math.inf}) == {"a": [None, 1.0], "b": None}
