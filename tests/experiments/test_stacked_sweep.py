"""``riskmarl sweep --stack``: cells that differ only in their seed (or lr) train as one stacked
task, and every cell's run folder holds the numbers the unstacked sweep gives it. A stacked sweep
killed while it trains resumes to the same numbers (slow)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from riskmarl.cli import main
from riskmarl.errors import ConfigError
from riskmarl.experiments.cell import cell_stack_key
from riskmarl.experiments.spec import CellSpec
from riskmarl.experiments.sweep import _take_group

ARGS = ["--set", "episodes=10", "--epochs", "3", "--eval-episodes", "10", "--workers", "1", "--no-progress"]
TIMINGS = ("train_s", "eval_s")


def runs(out: Path) -> dict[str, list[dict[str, str]]]:
    found = {}
    for run in sorted((out / "runs").iterdir()):
        with open(run / "metrics.csv", newline="") as handle:
            found[run.name] = [{k: v for k, v in r.items() if k not in TIMINGS} for r in csv.DictReader(handle)]
    return found


def test_a_stacked_sweep_gives_every_cell_its_unstacked_numbers(tmp_path: Path) -> None:
    common = ["sweep", "--algos", "ma-ciqr,ma-ccql", "--seeds", "0-2", "--set", "lr=0.0001,0.001", *ARGS]
    assert main([*common, "--out", str(tmp_path / "alone")]) == 0
    assert main([*common, "--out", str(tmp_path / "stacked"), "--stack", "8"]) == 0
    alone, stacked = runs(tmp_path / "alone"), runs(tmp_path / "stacked")
    assert len(alone) == 12 and alone.keys() == stacked.keys()
    assert alone == stacked
    command = json.loads((tmp_path / "stacked" / "sweep.json").read_text())["command"]
    assert "--stack 8" in command


def test_groups_share_a_key_and_split_over_the_free_workers() -> None:
    cells = [CellSpec(algo=a, seed=s, learner={"epochs": 2}) for a in ("ma-ccqr", "ma-ccql") for s in range(5)]
    cells.append(CellSpec(algo="ma-cfcql", seed=0))  # CFCQL's behaviour estimate does not stack
    cells.append(CellSpec(algo="online-dqn", seed=0, kind="behaviour"))
    assert cell_stack_key(cells[0]) == cell_stack_key(cells[4]) != cell_stack_key(cells[5])
    assert cell_stack_key(cells[-2]) is None and cell_stack_key(cells[-1]) is None
    other_lr = CellSpec(algo="ma-ccqr", seed=0, learner={"epochs": 2, "lr": 0.01, "cql_alpha": 2.0})
    cvar = CellSpec(algo="ma-ccqr-cvar", seed=0, learner={"epochs": 2})
    other_n = CellSpec(algo="ma-ccqr", seed=0, learner={"epochs": 2, "n_quantiles": 4})
    assert cell_stack_key(other_lr) == cell_stack_key(cells[0]) == cell_stack_key(cvar) != cell_stack_key(other_n)
    ready, keys = list(cells), {}
    first = _take_group(ready, 8, 2, keys)  # 5 cells of ma-ccqr, 2 free workers: 3 now, 2 for the other
    assert [c.seed for c in first] == [0, 1, 2] and {c.algo for c in first} == {"ma-ccqr"}
    second = _take_group(ready, 8, 1, keys)
    assert [c.seed for c in second] == [3, 4]
    third = _take_group(ready, 2, 1, keys)  # the --stack limit
    assert [(c.algo, c.seed) for c in third] == [("ma-ccql", 0), ("ma-ccql", 1)]
    assert _take_group(ready, 1, 2, keys) == [cells[7]]  # stack 1: one cell per task
    assert len(ready) == 4
    ready = [cells[-2], cells[0]]
    assert _take_group(ready, 8, 1, keys) == [cells[-2]]  # a cell that does not stack goes alone


@pytest.mark.slow
def test_a_killed_stacked_sweep_resumes_to_the_same_numbers(tmp_path: Path) -> None:
    args = ["sweep", "--algos", "ma-ciqr", "--seeds", "0-2", "--set", "episodes=10", "--epochs", "12",
            "--eval-episodes", "20", "--workers", "1", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "reference")]) == 0
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "riskmarl.cli", *args, "--stack", "3", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline, seen = time.time() + 300, False
    while time.time() < deadline and proc.poll() is None:
        found = list((out / "runs").glob("*/metrics.csv")) if (out / "runs").is_dir() else []
        if len(found) == 3 and all(len(f.read_text().splitlines()) >= 4 for f in found):
            seen = True
            break
        time.sleep(0.2)
    assert seen, "the stacked sweep never reached epoch 3"
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(timeout=60)
    cut = runs(out)
    assert all(len(rows) < 12 for rows in cut.values())  # it was killed mid-training
    assert subprocess.run(cmd, capture_output=True, timeout=600).returncode == 0
    assert runs(out) == runs(tmp_path / "reference")


def test_a_stacked_task_fails_only_the_cell_that_stops(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from riskmarl.experiments.cell import cell_status, execute_group, run_dir_of
    from riskmarl.training import RunState

    original = RunState.check_loss

    def diverges(self: RunState, losses: dict[str, float]) -> None:
        if self.config.seed == 1:
            raise ConfigError("loss: became nan in epoch 1; allowed: a finite loss (try a smaller lr)")
        original(self, losses)

    monkeypatch.setattr(RunState, "check_loss", diverges)
    data = {"episodes": 10, "behaviour": "random"}
    cells = [CellSpec(algo="ma-ciqr", seed=s, data=data, learner={"epochs": 2, "eval_episodes": 5}) for s in range(3)]
    results = execute_group([c.to_dict() for c in cells], str(tmp_path))
    assert [r["status"] for r in results] == ["done", "failed", "done"]
    assert "nan" in results[1]["error"]
    assert cell_status(run_dir_of(tmp_path, cells[1]))["status"] == "failed"
    assert (run_dir_of(tmp_path, cells[0]) / "summary.json").is_file()
