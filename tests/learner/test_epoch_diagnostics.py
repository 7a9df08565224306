"""The per-epoch value diagnostics of metrics.csv: the last columns, by hand, and no effect on the others."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from riskmarl import training
from riskmarl.algos import learner_config
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.runfolder import DIAGNOSTIC_KEYS, METRICS_COLUMNS, ROW_KEYS, TIMING_KEYS, CsvLogger
from riskmarl.training import train, train_config
from riskmarl.value_checks import EpochProbe, episode_ends, joint_values, probe_rows, returns_to_go


def _rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def _train(tiny_dataset_file: Path, out: Path, algo: str = "ma-ccqr", epochs: int = 2) -> dict[str, Any]:
    config = train_config(algo, tiny_dataset_file, epochs=epochs, eval_episodes=2, tensorboard=False, hidden=(16,))
    return train(config, out, progress=False)


def test_probe_rows_are_fixed_and_few() -> None:
    complete = np.ones(10_000, dtype=bool)
    complete[-7:] = False
    rows = probe_rows(complete, limit=100)
    assert rows.size == 100 and rows[0] == 0 and rows[-1] == 10_000 - 8
    assert np.all(np.diff(rows) > 0)
    np.testing.assert_array_equal(probe_rows(complete[-57:], limit=100), np.arange(50))


def test_probe_columns_by_hand(tiny_dataset: Any) -> None:
    learner = OfflineLearner.for_env(learner_config("ma-ccqr", hidden=(16,)), tiny_dataset.env_config, seed=0)
    data = transitions_from(tiny_dataset)
    learner.updates = 40
    columns = EpochProbe(tiny_dataset, data, 0.9).columns(learner)
    assert tuple(columns) == DIAGNOSTIC_KEYS
    g, complete = returns_to_go(tiny_dataset.rewards, episode_ends(tiny_dataset), 0.9)
    q = joint_values(learner, data).mean(axis=1)[complete]  # 300 rows: all of them are probed
    assert columns["value_ratio"] == pytest.approx(q.mean() / g[complete].mean())
    assert columns["value_corr"] == pytest.approx(np.corrcoef(q, g[complete])[0, 1])
    assert columns["bellman_iters"] == pytest.approx(40 * learner.config.target_tau)


def test_columns_appended_and_nothing_else_changes(
    tiny_dataset_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _train(tiny_dataset_file, tmp_path / "with")
    header, with_rows = _rows(tmp_path / "with" / "metrics.csv")
    assert tuple(header) == METRICS_COLUMNS and tuple(header[-len(DIAGNOSTIC_KEYS) :]) == DIAGNOSTIC_KEYS
    for row in with_rows:
        assert math.isfinite(float(row["value_ratio"]))
    updates = [k * math.ceil(300 / 128) for k in (1, 2)]  # ceil(300 / 128) mini-batches per epoch
    tau = learner_config("ma-ccqr").target_tau
    assert [float(r["bellman_iters"]) for r in with_rows] == pytest.approx([u * tau for u in updates])

    class Silent:  # the probe left out: what the other columns are without it
        def __init__(self, *args: Any) -> None:
            pass

        def columns(self, learner: Any) -> dict[str, float]:
            return {}

    monkeypatch.setattr(training, "EpochProbe", Silent)
    _train(tiny_dataset_file, tmp_path / "without")
    _, without_rows = _rows(tmp_path / "without" / "metrics.csv")
    kept = [c for c in ROW_KEYS if c not in TIMING_KEYS]
    assert [{c: r[c] for c in kept} for r in with_rows] == [{c: r[c] for c in kept} for r in without_rows]
    assert all(r["value_ratio"] == "nan" for r in without_rows)  # rows without them: NaN


def test_probe_draws_no_random_number(tiny_dataset: Any) -> None:
    learner = OfflineLearner.for_env(learner_config("ma-ccqr-iqn", hidden=(16,)), tiny_dataset.env_config, seed=0)
    probe = EpochProbe(tiny_dataset, transitions_from(tiny_dataset), 0.99)
    before = torch.get_rng_state().clone(), np.random.get_state()[1].copy()  # type: ignore[index]
    state = {k: v.clone() for k, v in learner.net.state_dict().items()}
    first, second = probe.columns(learner), probe.columns(learner)
    assert torch.equal(torch.get_rng_state(), before[0])
    np.testing.assert_array_equal(np.random.get_state()[1], before[1])  # type: ignore[index]
    assert all(torch.equal(v, learner.net.state_dict()[k]) for k, v in state.items())
    assert first == pytest.approx(second, nan_ok=True)


def test_rows_without_the_columns_are_written_with_nan(tmp_path: Path) -> None:
    old = {c: 1.0 for c in ROW_KEYS} | {"epoch": 1}
    CsvLogger(tmp_path / "metrics.csv").write([old])
    header, rows = _rows(tmp_path / "metrics.csv")
    assert tuple(header) == METRICS_COLUMNS
    assert [rows[0][k] for k in DIAGNOSTIC_KEYS] == ["nan"] * len(DIAGNOSTIC_KEYS)


def test_diagnostics_json_at_the_end_of_training(tiny_dataset_file: Path, tiny_dataset: Any, tmp_path: Path) -> None:
    import json

    from riskmarl.diagnostics import diagnose, learner_from_run

    out = tmp_path / "run"
    _train(tiny_dataset_file, out)
    written = json.loads((out / "diagnostics.json").read_text())
    learner, _ = learner_from_run(out, tiny_dataset)
    assert written == diagnose(learner, tiny_dataset)
    assert written["value"]["transitions"] == 300 and "held" in written["tail"]
    last = _rows(out / "metrics.csv")[1][-1]
    assert written["bellman_iterations"] == pytest.approx(float(last["bellman_iters"]))


def test_a_behaviour_cloner_has_no_values(tiny_dataset: Any) -> None:
    from riskmarl.value_checks import final_checks

    learner = OfflineLearner.for_env(learner_config("ma-bc", hidden=(16,)), tiny_dataset.env_config, seed=0)
    data = transitions_from(tiny_dataset)
    columns = EpochProbe(tiny_dataset, data, 0.99).columns(learner)
    assert math.isnan(columns["value_ratio"]) and math.isnan(columns["value_corr"])
    assert math.isfinite(columns["bellman_iters"])
    assert final_checks(learner, tiny_dataset, data)["value"]["ratio"] is None
