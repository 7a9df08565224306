"""Strict JSON from the commands on a PettingZoo env without a violation key (whose violations are
not a number): `train --json`, the run's summary.json and `evaluate --json` hold no NaN."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from riskmarl.cli import main


def _refuse(token: str) -> Any:
    raise AssertionError(f"not strict JSON: {token}")


def strict_loads(text: str) -> Any:
    return json.loads(text, parse_constant=_refuse)


def _no_number_is_nan(value: Any) -> None:
    if isinstance(value, dict):
        for item in value.values():
            _no_number_is_nan(item)
    elif isinstance(value, list):
        for item in value:
            _no_number_is_nan(item)
    else:
        assert not (isinstance(value, float) and value != value)


@pytest.fixture(autouse=True)
def _flag_env_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).parent))


def test_train_summary_and_evaluate_json_are_strict(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, run = tmp_path / "f.h5", tmp_path / "run"
    collect = ["collect", "--env", "flag_env:FlagEnv", "--behaviour", "random", "--episodes", "6", "--fraction", "1"]
    assert main([*collect, "--start", "0", "--out", str(data), "--no-progress"]) == 0
    capsys.readouterr()
    train = ["train", "--algo", "ma-ccql", "--dataset", str(data), "--out", str(run), "--epochs", "1"]
    assert main([*train, "--eval-episodes", "2", "--no-progress", "--no-tensorboard", "--json"]) == 0
    printed = strict_loads(capsys.readouterr().out)
    summary_text = (run / "summary.json").read_text()
    summary = strict_loads(summary_text)
    assert "NaN" not in summary_text
    _no_number_is_nan(printed)
    _no_number_is_nan(summary)
    # without a violation key the violations are not a number: null (or left out), never NaN
    assert summary["final"].get("violations_pct") is None
    assert main(["evaluate", str(run), "--episodes", "2", "--json"]) == 0
    scored = strict_loads(capsys.readouterr().out)
    assert scored.get("violations_pct") is None and isinstance(scored["return_avg"], float)
