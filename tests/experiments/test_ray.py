"""The Ray backend gives the same numbers as the local process pool for the same cells and seeds.

Skipped only where ray is not installed *and* the CI variable is unset: CI installs the
``riskmarl[ray]`` extra, so there it must run.
"""

from __future__ import annotations

import csv
import importlib.util
import os
from pathlib import Path

import pytest
import torch

from riskmarl.experiments.spec import expand_grid
from riskmarl.experiments.sweep import run_sweep

torch.set_num_threads(1)

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None and not os.environ.get("CI"),
    reason="ray is not installed (pip install riskmarl[ray]); in CI this test always runs",
)

METRICS = (
    "epochs_done",
    "loss",
    "return_avg",
    "return_cvar",
    "violations_pct",
    "mean_aoi",
    "sum_aoi",
    "sum_power_w",
    "sum_power",
)


def rows(out: Path) -> dict[str, dict[str, str]]:
    with open(out / "cells.csv", newline="") as handle:
        return {r["name"]: r for r in csv.DictReader(handle)}


def test_ray_equals_local(tmp_path: Path) -> None:
    cells = expand_grid(
        ["ma-ccqr"],
        [0, 1],
        [("data", "episodes", [10])],
        scenario="paper-2uav",
        fixed_learner={"epochs": 2, "eval_episodes": 4},
    )
    assert len(cells) == 2
    local = run_sweep(cells, tmp_path / "local", backend="local", workers=2, progress=False)
    ray_run = run_sweep(cells, tmp_path / "ray", backend="ray", workers=2, progress=False)
    assert local.failed == [] and ray_run.failed == []
    a, b = rows(tmp_path / "local"), rows(tmp_path / "ray")
    assert sorted(a) == sorted(b) == sorted(c.name for c in cells)
    for name in a:
        assert a[name]["status"] == b[name]["status"] == "done"
        for metric in METRICS:
            assert a[name][metric] == b[name][metric], (name, metric)  # exactly, as written
