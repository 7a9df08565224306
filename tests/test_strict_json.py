"""Strict JSON (RFC 8259) everywhere riskmarl writes JSON: non-finite numbers become null in the one
encoder (riskmarl.io.json_text, used by atomic_write_json and every --json output), and the readers
that compute with such a number read null back as NaN."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from riskmarl.experiments.outputs import TAIL_ARRAYS_FILE, TAIL_FILE
from riskmarl.experiments.tails import TAIL_CVAR_KEYS, read_tail
from riskmarl.io import atomic_write_json, json_text, number_or_nan, strict_json_value


def _refuse(token: str) -> Any:
    raise AssertionError(f"not strict JSON: {token}")


def strict_loads(text: str) -> Any:
    """``json.loads`` that fails on ``NaN``, ``Infinity`` and ``-Infinity``."""
    return json.loads(text, parse_constant=_refuse)


def test_non_finite_numbers_become_null_at_any_depth() -> None:
    data = {
        "nan": math.nan,
        "inf": -math.inf,
        "np32": np.float32("nan"),
        "np64": np.float64("inf"),
        "fine": np.float32(0.5),
        "int": np.int64(3),
        "flag": np.bool_(True),
        "nested": [{"t": (1.0, math.nan)}, np.array([2.0, np.inf])],
        "path": Path("a/b"),
    }
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        json.dumps(data, allow_nan=False, default=str)  # what json_text has to take care of
    back = strict_loads(json_text(data))
    assert back == {
        "nan": None,
        "inf": None,
        "np32": None,
        "np64": None,
        "fine": 0.5,
        "int": 3,
        "flag": True,
        "nested": [{"t": [1.0, None]}, [2.0, None]],
        "path": "a/b",
    }
    assert strict_json_value((math.inf,)) == [None]


def test_atomic_write_json_round_trip(tmp_path: Path) -> None:
    path = atomic_write_json(tmp_path / "s.json", {"violations_pct": math.nan, "return_avg": -1.25})
    text = path.read_text()
    assert "NaN" not in text and text.endswith("\n")
    back = strict_loads(text)
    assert back["violations_pct"] is None
    assert math.isnan(number_or_nan(back["violations_pct"])) and number_or_nan(back["return_avg"]) == -1.25


def test_a_tail_record_with_a_non_finite_cvar_reads_back_as_nan(tmp_path: Path) -> None:
    info = {key: 0.5 for key in TAIL_CVAR_KEYS}
    first = TAIL_CVAR_KEYS[0]
    info[first] = math.nan
    atomic_write_json(tmp_path / TAIL_FILE, info)
    np.savez(tmp_path / TAIL_ARRAYS_FILE, episode_returns=np.zeros(3), visit_counts=np.zeros((2, 2), np.int64))
    assert strict_loads((tmp_path / TAIL_FILE).read_text())[first] is None
    record = read_tail(tmp_path)
    assert record is not None and math.isnan(record.metrics[first]) and record.metrics[TAIL_CVAR_KEYS[1]] == 0.5
