"""Stacked runs against the same runs trained one by one, side by side in one process.

For each R in ``--runs`` (default 1 2 5 10), R seeds of one cell (default: Table III's, ``ma-ccqr``
on paper-3uav, the 6 % slice of a random-behaviour dataset, 1,800 rows) are trained for
``--epochs`` epochs twice: R calls of :func:`riskmarl.training.train` (one run folder each), then one
call of :func:`riskmarl.stacked.train_stacked` (the same R folders' worth, one batched model).
Both write every file a sweep cell writes (checkpoints, ``metrics.csv``, ``policy.pt``), so the
times are whole-epoch times: gradient steps, the 100-episode evaluation and the epoch's files.

Both paths are warmed up first (one run of each). Printed per R: seconds per run-epoch of each
path, the ratio, and the split of the stacked path's epoch into gradient steps (``train_s``),
evaluation (``eval_s``) and the rest (the files, the actors' construction, each run's one-off
setup spread over its epochs). The two paths' ``metrics.csv`` are compared (timing columns aside):
the line says whether they are identical. The device the networks ran on is printed first
(``--device``: cpu, cuda or auto; the environment always steps on the CPU).

    python benchmarks/stacked.py [--runs 1 2 5 10] [--epochs 5] [--algo ma-ccqr] [--device cpu]
"""

from __future__ import annotations

import argparse
import csv
import platform
import tempfile
import time
from pathlib import Path

import torch

from riskmarl.data import collect_dataset, load_dataset
from riskmarl.envs import get_preset
from riskmarl.stacked import train_stacked
from riskmarl.training import resolve_device, train, train_config

TIMINGS = ("train_s", "eval_s")


def metrics(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, nargs="+", default=[1, 2, 5, 10])
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--algo", default="ma-ccqr")
    ap.add_argument("--scenario", default="paper-3uav")
    ap.add_argument("--fraction", type=float, default=0.06)
    ap.add_argument("--device", default="cpu", help="cpu, cuda or auto (default cpu)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or platform.machine()
    print(f"device {device} ({name}), torch {torch.__version__}, {args.threads} thread(s)")
    work = Path(tempfile.mkdtemp(prefix="riskmarl-stacked-"))
    env = get_preset(args.scenario)
    path = collect_dataset(env, work / "d.h5", behaviour="random", fraction=args.fraction, progress=False)
    dataset = load_dataset(path)
    print(f"{args.algo} on {args.scenario}, {len(dataset.rewards)} transitions, {args.epochs} epochs per run")
    warm = train_config(args.algo, path, epochs=1, seed=99, tensorboard=False, device=args.device)
    train(warm, work / "warm-up", dataset=dataset, progress=False)  # the process's first run pays one-off costs
    train_stacked([warm, warm.replace(seed=98)], [work / "warm-a", work / "warm-b"], dataset=dataset, progress=False)
    print(f"{'R':>3} {'alone s/run-epoch':>18} {'stacked':>8} {'ratio':>6}   stacked split (train / eval / rest)  same")
    for r in args.runs:
        configs = [
            train_config(args.algo, path, epochs=args.epochs, seed=s, tensorboard=False, device=args.device)
            for s in range(r)
        ]
        t0 = time.perf_counter()
        for c in configs:
            train(c, work / f"alone-{r}-{c.seed}", dataset=dataset, progress=False)
        alone = (time.perf_counter() - t0) / (r * args.epochs)
        t0 = time.perf_counter()
        train_stacked(configs, [work / f"stack-{r}-{c.seed}" for c in configs], dataset=dataset, progress=False)
        stacked = (time.perf_counter() - t0) / (r * args.epochs)
        rows = [metrics(work / f"stack-{r}-{c.seed}") for c in configs]
        train_s = sum(float(row["train_s"]) for rs in rows for row in rs) / (r * args.epochs)
        eval_s = sum(float(row["eval_s"]) for rs in rows for row in rs) / (r * args.epochs)
        same = all(
            [{k: v for k, v in x.items() if k not in TIMINGS} for x in metrics(work / f"alone-{r}-{c.seed}")]
            == [{k: v for k, v in x.items() if k not in TIMINGS} for x in rs]
            for c, rs in zip(configs, rows, strict=True)
        )
        rest = stacked - train_s - eval_s
        print(
            f"{r:>3} {alone:>18.3f} {stacked:>8.3f} {alone / stacked:>5.2f}x   "
            f"{train_s:.3f} / {eval_s:.3f} / {rest:.3f} s          {'identical' if same else 'DIFFERENT'}"
        )


if __name__ == "__main__":
    main()
