"""A real sweep (collector and learner), killed with SIGTERM while a cell trains, then run again:
it resumes from the checkpoint and ends with the same metrics as an uninterrupted sweep."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ARGS = [
    "sweep",
    "--algos",
    "ma-ciqr",
    "--seeds",
    "0",
    "--set",
    "episodes=10",
    "--epochs",
    "12",
    "--eval-episodes",
    "20",
    "--workers",
    "1",
    "--no-progress",
]
COMPARED = ("epoch", "loss", "td_loss", "cql_loss", "return_avg", "return_cvar", "violations_pct", "sum_aoi")


def sweep(out: Path) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "riskmarl.cli", *ARGS, "--out", str(out)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def metrics(out: Path) -> list[dict[str, str]]:
    (run,) = (out / "runs").iterdir()
    with open(run / "metrics.csv", newline="") as handle:
        return [{k: r[k] for k in COMPARED} for r in csv.DictReader(handle)]


@pytest.mark.slow
def test_killed_sweep_resumes_to_the_same_numbers(tmp_path: Path) -> None:
    reference = tmp_path / "reference"
    assert sweep(reference).wait(timeout=600) == 0

    out = tmp_path / "killed"
    proc = sweep(out)
    deadline = time.time() + 300
    ckpt = None
    while time.time() < deadline and proc.poll() is None:
        found = list((out / "runs").glob("*/metrics.csv")) if (out / "runs").is_dir() else []
        if found and len(found[0].read_text().splitlines()) >= 4:  # header + 3 epochs
            ckpt = found[0]
            break
        time.sleep(0.2)
    assert ckpt is not None and proc.poll() is None, "the sweep ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(timeout=60)
    (run,) = (out / "runs").iterdir()
    assert not (run / "summary.json").exists()
    assert (run / "checkpoints" / "last.pt").is_file()
    done_before = len(metrics(out))
    assert 3 <= done_before < 12

    again = sweep(out)
    assert again.wait(timeout=600) == 0, again.stderr.read().decode() if again.stderr else ""
    assert metrics(out) == metrics(reference)
    with open(out / "cells.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 1 and rows[0]["status"] == "done" and rows[0]["epochs_done"] == "12"
