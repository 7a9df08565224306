"""Extrapolate a reduced-epoch reproduction (``riskmarl reproduce all --epochs 3``) to the full 150 epochs.

The full ``riskmarl reproduce all --seeds 5`` is 528 cells and would take hours on 2 cores, so it
is measured at a few epochs per cell and extrapolated, cell by cell:

    wall_150(c) = wall_k(c) + (150 - k) * (epoch_k(c) + overhead)

with ``wall_k(c)`` the cell's measured wall time (``cells.csv``), ``epoch_k(c)`` its mean measured
``train_s + eval_s`` per epoch (``metrics.csv``) and ``overhead`` the per-epoch time beyond them
(the epoch's files, the actors' construction), calibrated on the cells that a full 150-epoch run
(``--calibration DIR``, e.g. ``riskmarl reproduce table3 --seeds 5``) shares with the reduced one:
``((wall_150 - wall_k) - (sum of their epochs' train_s + eval_s beyond epoch k)) / (150 - k)``.
The sum over cells divided by the workers is the cells' share of the wall time (the collection
and the figures are printed as measured). The result is labelled an extrapolation wherever it is
quoted.

    python benchmarks/extrapolate_all.py --reduced DIR_ALL_3_EPOCHS --calibration DIR_TABLE3_150 [--workers 2]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

FULL_EPOCHS = 150


def cells(folder: Path) -> dict[str, dict[str, Any]]:
    out = {}
    with open(folder / "cells.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        metrics = folder / "runs" / row["name"] / "metrics.csv"
        epochs: list[dict[str, str]] = []
        if metrics.is_file():
            with open(metrics, newline="") as handle:
                epochs = list(csv.DictReader(handle))
        out[row["name"]] = {
            "wall": float(row["wall_s"] or 0.0),
            "epochs": len(epochs),
            "per_epoch": [float(e["train_s"]) + float(e["eval_s"]) for e in epochs],
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reduced", required=True, type=Path, help="folder of the reduced-epoch reproduction")
    ap.add_argument("--calibration", required=True, type=Path, help="folder of a full (150-epoch) run sharing cells")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    reduced, full = cells(args.reduced), cells(args.calibration)
    shared = [n for n in reduced if n in full and full[n]["epochs"] == FULL_EPOCHS and reduced[n]["epochs"] > 0]
    if not shared:
        raise SystemExit("no cell of the calibration run (at 150 epochs) is in the reduced run")
    overheads = []
    for name in shared:
        k = reduced[name]["epochs"]
        extra_wall = full[name]["wall"] - reduced[name]["wall"]
        extra_epochs = sum(full[name]["per_epoch"][k:])
        overheads.append((extra_wall - extra_epochs) / (FULL_EPOCHS - k))
    overhead = sum(overheads) / len(overheads)
    measured = sum(c["wall"] for c in reduced.values())
    total = 0.0
    for c in reduced.values():
        k = c["epochs"]
        if k == 0:  # idle and behaviour cells: no epochs
            total += c["wall"]
            continue
        total += c["wall"] + (FULL_EPOCHS - k) * (sum(c["per_epoch"]) / k + overhead)
    info = json.loads((args.reduced / "reproduce.json").read_text())
    first = next(iter(info.values()))
    print(f"reduced run {args.reduced}: {len(reduced)} cells, stack {first.get('stack', 1)}")
    print(
        f"calibration on {len(shared)} cells of {args.calibration}: "
        f"{1000 * overhead:.1f} ms per epoch beyond train_s + eval_s"
    )
    print(f"measured: cells {measured:.0f} s summed, sweep {first['sweep_wall_s']:.0f} s, "
          f"command {first['wall_s']:.0f} s")
    print(
        f"EXTRAPOLATED to {FULL_EPOCHS} epochs: cells {total:.0f} s summed, {total / args.workers / 60:.1f} min "
        f"on {args.workers} workers (collection and figures not included)"
    )


if __name__ == "__main__":
    main()
