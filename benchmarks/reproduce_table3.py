"""Wall time of ``riskmarl reproduce table3 --seeds 5`` on this machine (target: under 20 minutes).

The full run is the paper's protocol: one dataset (300 episodes of online independent DQN on
paper-3uav, P_risk = 200, the 6 % slice), 5 offline algorithms x 5 seeds x 150 epochs with a
100-episode test evaluation after every epoch, and the online MA-DQN row. The phases are timed
separately: the collection (the sweep's first phase, run here on its own so it can be timed; the
reproduction then finds the dataset in its cache) and the training sweep plus report.

    python benchmarks/reproduce_table3.py                 # the full run (about 15-20 min on 2 cores)
    python benchmarks/reproduce_table3.py --epochs 15     # reduced: 15 epochs, extrapolated to 150

``--stack K`` trains the cells stacked (``riskmarl reproduce --stack K``); ``--compare K`` runs the
training phase twice on the same collected dataset, one cell per task and then ``--stack K``, and
prints both times and their ratio (the collection is shared and counted once in each total).

A reduced run (fewer ``--epochs`` or ``--seeds``) extrapolates the training phase linearly in
epochs x seeds (cells are independent and every epoch costs the same: one pass over the same
dataset and one evaluation on the same number of test episodes) and says so in its output.
Reducing ``--eval-episodes`` or ``--collect-episodes`` is allowed but is not extrapolated: the
output then labels the estimate as a lower bound.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

FULL_EPOCHS = 150
FULL_SEEDS = 5
FULL_EVAL = 100
FULL_COLLECT = 300
TARGET_S = 20 * 60


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--epochs", type=int, default=FULL_EPOCHS, help="epochs per cell (full: 150)")
    parser.add_argument("--seeds", type=int, default=FULL_SEEDS, help="training seeds (full: 5)")
    parser.add_argument("--eval-episodes", type=int, default=FULL_EVAL, help="test episodes per epoch (full: 100)")
    parser.add_argument("--collect-episodes", type=int, default=FULL_COLLECT, help="online-DQN episodes (full: 300)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: the core count)")
    parser.add_argument("--out", default=None, help="output folder (default: a temporary folder, removed)")
    parser.add_argument("--json", default=None, help="also write the measurements to this JSON file")
    parser.add_argument("--stack", type=int, default=1, help="train up to K cells as one stacked model (default 1)")
    parser.add_argument(
        "--compare", type=int, default=None, metavar="K",
        help="time the training phase unstacked and with --stack K on the same dataset, side by side",
    )
    args = parser.parse_args()
    if args.compare is not None:
        return compare(args)

    from riskmarl import __version__
    from riskmarl.experiments.cache import ensure_dataset
    from riskmarl.experiments.registry import EXPERIMENT_DEFS, resolve_profile
    from riskmarl.experiments.reproduce import reproduce
    from riskmarl.io import atomic_write_json

    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="riskmarl-bench-"))
    profile = resolve_profile(False, args.epochs, args.eval_episodes, args.collect_episodes)
    cells = EXPERIMENT_DEFS["table3"].cells(profile, args.seeds)
    try:
        t0 = time.perf_counter()
        cell = cells[0]
        ensure_dataset(out / "datasets", cell.env_config(), cell.data_params(), progress=False)
        collect_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        result = reproduce(
            "table3",
            out,
            seeds=args.seeds,
            workers=args.workers,
            epochs=args.epochs,
            eval_episodes=args.eval_episodes,
            collect_episodes=args.collect_episodes,
            progress=False,
            command="python benchmarks/reproduce_table3.py",
            stack=args.stack,
        )
        train_s = time.perf_counter() - t1
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)
    total = collect_s + train_s
    scale = (FULL_EPOCHS / args.epochs) * (FULL_SEEDS / args.seeds)
    reduced = scale != 1.0
    lower_bound = args.eval_episodes < FULL_EVAL or args.collect_episodes < FULL_COLLECT
    estimate = collect_s + train_s * scale
    record = {
        "riskmarl": __version__,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.platform()}",
        "workers": args.workers or os.cpu_count(),
        "epochs": args.epochs,
        "seeds": args.seeds,
        "eval_episodes": args.eval_episodes,
        "collect_episodes": args.collect_episodes,
        "cells": len(cells),
        "stack": args.stack,
        "failed": len(result.failed),
        "collection_s": round(collect_s, 1),
        "sweep_and_report_s": round(train_s, 1),
        "measured_total_s": round(total, 1),
        "full_run_estimate_s": round(estimate, 1),
        "estimate_is": "measured" if not reduced else f"extrapolated (training x {scale:.1f})",
        "target_s": TARGET_S,
    }
    print(f"riskmarl {__version__} on {record['machine']}, {record['workers']} workers")
    print(
        f"run: {args.seeds} seeds x 5 algorithms x {args.epochs} epochs, {args.eval_episodes} test episodes per "
        f"epoch, dataset from {args.collect_episodes} episodes; {len(result.failed)} failed cells"
    )
    print(f"collection            {collect_s:8.1f} s")
    print(f"training + report     {train_s:8.1f} s")
    print(f"measured total        {total:8.1f} s ({total / 60:.1f} min)")
    if reduced:
        print(
            f"EXTRAPOLATED full run {estimate:8.1f} s ({estimate / 60:.1f} min): training scaled by "
            f"{FULL_EPOCHS}/{args.epochs} epochs x {FULL_SEEDS}/{args.seeds} seeds, collection as measured"
        )
    if lower_bound:
        print("NOTE: evaluation or collection was reduced and is not extrapolated: the estimate is a lower bound")
    verdict = "meets" if estimate < TARGET_S else "misses"
    print(f"target: under {TARGET_S} s (20 min) -> {verdict} it")
    if args.json:
        atomic_write_json(args.json, record, sort_keys=False)
    return 0


def compare(args: argparse.Namespace) -> int:
    """The training phase (sweep + report) one cell per task, then stacked, on one collected dataset."""
    from riskmarl.experiments.cache import ensure_dataset
    from riskmarl.experiments.registry import EXPERIMENT_DEFS, resolve_profile
    from riskmarl.experiments.reproduce import reproduce

    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="riskmarl-bench-"))
    profile = resolve_profile(False, args.epochs, args.eval_episodes, args.collect_episodes)
    cell = EXPERIMENT_DEFS["table3"].cells(profile, args.seeds)[0]
    times: dict[int, float] = {}
    tables: dict[int, str] = {}
    try:
        t0 = time.perf_counter()
        ensure_dataset(root / "shared" / "datasets", cell.env_config(), cell.data_params(), progress=False)
        collect_s = time.perf_counter() - t0
        for stack in (1, args.compare):
            out = root / f"stack{stack}"
            shutil.copytree(root / "shared" / "datasets", out / "datasets")
            t1 = time.perf_counter()
            result = reproduce(
                "table3", out, seeds=args.seeds, workers=args.workers, epochs=args.epochs,
                eval_episodes=args.eval_episodes, collect_episodes=args.collect_episodes, progress=False,
                command=f"python benchmarks/reproduce_table3.py --compare {args.compare}", stack=stack,
            )
            times[stack] = time.perf_counter() - t1
            tables[stack] = result.tables.get("table3", "")
            if result.failed:
                print(f"--stack {stack}: {len(result.failed)} cells failed")
    finally:
        if args.out is None:
            shutil.rmtree(root, ignore_errors=True)
    workers = args.workers or os.cpu_count()
    print(f"table3, {args.seeds} seeds x 5 algorithms x {args.epochs} epochs, {workers} workers")
    print(f"collection (shared)         {collect_s:8.1f} s")
    for stack, t in times.items():
        total = (t + collect_s) / 60
        print(f"training + report, stack {stack:<2} {t:8.1f} s   total with the collection {total:5.1f} min")
    unstacked, stacked = times[1], times[args.compare]
    whole = (unstacked + collect_s) / (stacked + collect_s)
    print(f"ratio (training + report): {unstacked / stacked:.2f}x; total: {whole:.2f}x")
    print(f"Table III identical: {tables[1] == tables[args.compare]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
