"""This checkout's hot paths against another commit's, side by side in one run.

A change that must keep riskmarl's speed is measured here: the other commit is checked out in a
temporary git worktree, and each workload runs in a fresh process on one tree, then on the other,
``--rounds`` times alternately (so a machine that speeds up or slows down over the run affects
both sides alike). Printed: the median time of each side and their ratio (this / base; 1.00 =
the same speed, above 1 = slower).

Workloads (all on ``paper-2uav``, one torch thread, the same seeds on both sides):

* ``env-b1`` / ``env-b100``: 20,000 episode-steps of the batched core at B = 1 and B = 100;
* ``train``: one training epoch of ``ma-ccqr`` (fixed quantile head) on a 4,800-row random
  dataset, and ``train-ciql`` the same for ``ma-ciql`` (from each run's ``metrics.csv`` ``train_s``:
  the gradient steps alone);
* ``eval``: the 100-episode greedy evaluation after an epoch (``metrics.csv``'s ``eval_s``);
* ``collect``: ``riskmarl collect`` of 20 online-DQN episodes (the process's wall time less the
  same process's time to import riskmarl).

Usage::

    .venv/bin/python benchmarks/against.py --base main [--rounds 3] [--only env-b1,train]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_ENV = """
import json, sys, time
import numpy as np
from riskmarl.envs import make_vector
b = int(sys.argv[1])
env = make_vector("paper-2uav", num_envs=b)
env.reset(seed=0)
actions = np.random.default_rng(0).integers(0, env.n_actions, size=(64, b, env.n_uavs))
steps = 20_000 // b
for k in range(64):
    env.step(actions[k])
t = time.perf_counter()
for k in range(steps):
    env.step(actions[k % 64])
print(json.dumps({"seconds": time.perf_counter() - t}))
"""

_IMPORT = """
import json, time
t = time.perf_counter()
import riskmarl.cli, riskmarl.data, riskmarl.learner
print(json.dumps({"seconds": time.perf_counter() - t}))
"""


def _run(tree: Path, args: list[str], cwd: Path) -> tuple[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), PYTHONHASHSEED="0")
    start = time.perf_counter()
    done = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(args[:3])} failed:\n{done.stderr[-2000:]}")
    return done.stdout, wall


def _seconds(stdout: str) -> float:
    return float(json.loads(stdout.strip().splitlines()[-1])["seconds"])


def _metrics(run_dir: Path) -> dict[str, float]:
    with open(run_dir / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {"train_s": float(rows[-1]["train_s"]), "eval_s": float(rows[-1]["eval_s"])}


def workloads(work: Path, dataset: Path) -> dict[str, Callable[[Path, str], float]]:
    def env(b: int) -> Callable[[Path, str], float]:
        return lambda tree, tag: _seconds(_run(tree, ["-c", _ENV, str(b)], work)[0])

    def train(algo: str, key: str) -> Callable[[Path, str], float]:
        def go(tree: Path, tag: str) -> float:
            out = work / f"run-{algo}-{tag}-{time.monotonic_ns()}"
            args = ["-m", "riskmarl.cli", "train", "--algo", algo, "--dataset", str(dataset), "--out", str(out),
                    "--epochs", "2", "--no-progress", "--no-tensorboard", "--threads", "1"]
            _run(tree, args, work)
            return _metrics(out)[key]

        return go

    def collect(tree: Path, tag: str) -> float:
        out = work / f"collect-{tag}-{time.monotonic_ns()}.h5"
        args = ["-m", "riskmarl.cli", "collect", "--scenario", "paper-2uav", "--out", str(out), "--episodes", "20",
                "--seed", "3", "--no-progress"]
        _, wall = _run(tree, args, work)
        return wall - _seconds(_run(tree, ["-c", _IMPORT], work)[0])

    return {
        "env-b1": env(1),
        "env-b100": env(100),
        "train": train("ma-ccqr", "train_s"),
        "train-ciql": train("ma-ciql", "train_s"),
        "eval": train("ma-ccqr", "eval_s"),
        "collect": collect,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="the commit to compare against (e.g. main, HEAD~3)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds per workload (default 3)")
    ap.add_argument("--only", help="comma-separated workloads (default: all)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="riskmarl-against-") as tmp:
        work = Path(tmp)
        base = work / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base), args.base], check=True)
        try:
            dataset = work / "random-16pct.h5"
            _run(base, ["-m", "riskmarl.cli", "collect", "--scenario", "paper-2uav", "--out", str(dataset),
                        "--behaviour", "random", "--episodes", "300", "--fraction", "0.16", "--seed", "0",
                        "--no-progress"], work)
            table = workloads(work, dataset)
            names = args.only.split(",") if args.only else list(table)
            unknown = sorted(set(names) - set(table))
            if unknown:
                raise SystemExit(f"--only: unknown workloads {unknown}; allowed: {', '.join(table)}")
            print(f"base {args.base}, this checkout {ROOT}; {args.rounds} alternating rounds, median seconds")
            print(f"{'workload':<12} {'base':>9} {'this':>9} {'this/base':>10}")
            for name in names:
                times: dict[str, list[float]] = {"base": [], "this": []}
                for _ in range(args.rounds):
                    times["base"].append(table[name](base, "base"))
                    times["this"].append(table[name](ROOT, "this"))
                b, t = statistics.median(times["base"]), statistics.median(times["this"])
                print(f"{name:<12} {b:>9.3f} {t:>9.3f} {t / b:>9.2f}x", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)


if __name__ == "__main__":
    main()
