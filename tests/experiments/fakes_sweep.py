"""Picklable stand-ins for the dataset collector and the learner, for the sweep tests.

They write the same files as the real ones (a dataset file, ``metrics.csv``, ``checkpoints/last.pt``,
``summary.json``), log every call, and fail or get interrupted on request (a marker file).
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from riskmarl.experiments.spec import CellSpec


def fake_collect(env_config: Any, out: Path, **kwargs: Any) -> Path:
    out = Path(out)
    root = out.parent.parent  # DIR/datasets
    with open(root / "collect_calls.txt", "a") as handle:
        handle.write(json.dumps({"power_weight": env_config.power_weight, **kwargs}) + "\n")
    time.sleep(float(kwargs.get("sleep", 0.0)))
    out.write_text(json.dumps({"env": env_config.to_dict(), "seed": kwargs["seed"]}))
    return out


def slow_collect(env_config: Any, out: Path, **kwargs: Any) -> Path:
    time.sleep(1.0)
    return fake_collect(env_config, out, **kwargs)


def metric_value(cell: CellSpec, epoch: int) -> float:
    return -1.0 - 0.1 * cell.seed + 0.01 * epoch - cell.env.get("power_weight", 500) / 1e4


@dataclass
class FakeTrainer:
    """Trains for ``cell.learner['epochs']`` (default 3) fake epochs, one checkpoint per epoch.

    Marker files in the sweep folder: ``fail-<cell name>`` makes it raise, ``die-<cell name>`` kills
    its worker process, ``interrupt-<cell name>``
    makes it raise KeyboardInterrupt after epoch 2 (the marker is removed, so the next run goes on).
    """

    def train(self, cell: CellSpec, dataset: Path, run_dir: Path, resume: bool) -> None:
        out = run_dir.parent.parent
        assert Path(dataset).is_file()
        ckpt = run_dir / "checkpoints" / "last.pt"
        start = json.loads(ckpt.read_text())["epoch"] if resume else 0
        with open(run_dir / "calls.txt", "a") as handle:
            handle.write(json.dumps({"resume": resume, "start": start}) + "\n")
        if (out / f"fail-{cell.name}").exists():
            raise RuntimeError(f"planned failure of {cell.name}")
        if (out / f"die-{cell.name}").exists():
            os._exit(3)  # the worker process dies (as if killed or out of memory)
        rows: list[dict[str, float]] = []
        metrics = run_dir / "metrics.csv"
        if resume and metrics.is_file():
            with open(metrics, newline="") as handle:
                rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(handle)][:start]
        for epoch in range(start + 1, int(cell.learner.get("epochs", 3)) + 1):
            value = metric_value(cell, epoch)
            rows.append(
                {
                    "epoch": epoch,
                    "loss": 1.0 / epoch,
                    "return_avg": value,
                    "return_cvar": value - 0.5,
                    "violations_pct": 10.0 + cell.seed,
                    "sum_aoi": 50.0 + epoch,
                    "sum_power_w": 0.01 * epoch,
                }
            )
            with open(metrics, "w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)
            ckpt.parent.mkdir(parents=True, exist_ok=True)
            ckpt.write_text(json.dumps({"epoch": epoch}))
            marker = out / f"interrupt-{cell.name}"
            if epoch == 2 and marker.exists():
                marker.unlink()
                raise KeyboardInterrupt
        (run_dir / "summary.json").write_text(json.dumps({"final": rows[-1]}))

    def behaviour(self, cell: CellSpec, dataset: Path, run_dir: Path) -> None:
        with open(run_dir / "metrics.csv", "w", newline="") as handle:
            handle.write("epoch,return_avg\n0,-1.5\n")
        (run_dir / "summary.json").write_text("{}")


def tiny_reproduce_args(seeds: int = 2, epochs: int = 2) -> list[str]:
    """Arguments of a tiny ``riskmarl reproduce --quick`` run (4 test episodes, 10 collection episodes,
    2 workers, no progress bar) for the end-to-end tests."""
    return [
        "--quick", "--seeds", str(seeds), "--epochs", str(epochs), "--eval-episodes", "4",
        "--collect-episodes", "10", "--workers", "2", "--no-progress",
    ]
