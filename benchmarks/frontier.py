"""Time ``riskmarl frontier`` end to end: 6 risk measures x 5 runs x 1000 test episodes.

The runs are small but real: ``--runs`` policy files of the ``paper-2uav`` scenario shaped like
the ``ma-ccqr-iqn`` preset (implicit quantile head, two hidden layers of 256, 64 cosines, 32 acting
fractions), with the weights of ``riskmarl.nets`` at seeds 0 .. runs - 1, saved with
``riskmarl.policy.save_policy`` (untrained: training changes the weights, not the cost of acting).
The command timed is ``python -m riskmarl.cli frontier ...`` in a fresh process: its imports,
loading and hashing the policies, one batched greedy rollout of ``--episodes`` episodes (100
steps) per run and measure, ``frontier.csv`` and the two-panel figure (PNG and PDF).

Printed: the wall time of the whole command and its ratio to the 60 s target; the command's own
time for its rollouts (the rest is imports, files and the figure); and, measured in the same run,
one rollout alone and its floor (the folded greedy head's MLP FLOPs over the machine's measured
batched-matmul rate; env stepping is not in it).

Usage::

    .venv/bin/python benchmarks/frontier.py [--runs 5] [--episodes 1000] [--threads 1]
        [--risk mean,cvar:0.5,cvar:0.25,cvar:0.1,cvar:0.05,wang:-0.75]
"""

from __future__ import annotations

import argparse
import itertools
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from riskmarl.algos import ALGORITHMS
from riskmarl.envs import get_preset
from riskmarl.evaluate import rollout
from riskmarl.experiments.frontier import DEFAULT_MEASURES
from riskmarl.nets import NetSpec, make_net
from riskmarl.policy import load_policy, save_policy
from riskmarl.risk import parse_risk_list
from train_epoch import matmul_rate  # a sibling script: benchmarks/ is on the path

TARGET_S = 60.0


def make_runs(folder: Path, n_runs: int, algo: str = "ma-ccqr-iqn") -> list[Path]:
    """``n_runs`` policy files of paper-2uav shaped like ``algo`` (weights from torch seeds 0 ..)."""
    env = get_preset("paper-2uav")
    c = ALGORITHMS[algo].config
    spec = NetSpec(env.n_uavs, env.state_dim, env.n_actions, c.n_quantiles, c.hidden, c.quantile_head, c.embedding_dim)
    paths = []
    for seed in range(n_runs):
        torch.manual_seed(seed)
        path = folder / f"{algo}-seed{seed}" / "policy.pt"
        path.parent.mkdir(parents=True)
        meta = {"algo": algo, "seed": seed, "epoch": 0}
        save_policy(path, make_net(spec), env, c.risk_level, meta, c.risk, c.n_acting_fractions)
        paths.append(path.parent)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="policies (default 5)")
    ap.add_argument("--episodes", type=int, default=1000, help="test episodes per run and measure (default 1000)")
    ap.add_argument("--risk", default=DEFAULT_MEASURES, help=f"measures (default {DEFAULT_MEASURES})")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads of the rollouts, the command's --threads (default 1; 0 = torch's default)",
    )
    args = ap.parse_args()
    if args.threads > 0:  # 0: torch's default, as the command's --threads 0
        torch.set_num_threads(args.threads)
    measures = parse_risk_list(args.risk)
    n_rollouts = len(measures) * args.runs

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        runs = make_runs(folder, args.runs)
        env = get_preset("paper-2uav")
        print(
            f"{args.runs} runs (ma-ccqr-iqn shape, paper-2uav) x {len(measures)} measures x {args.episodes} "
            f"episodes of {env.episode_length} steps = {n_rollouts} rollouts; torch {torch.__version__}, "
            f"{torch.get_num_threads()} thread(s), {os.cpu_count()} cores"
        )
        argv = ["frontier", *map(str, runs), "--risk", args.risk, "--episodes", str(args.episodes)]
        argv += ["--out", str(folder / "out"), "--threads", str(args.threads), "--no-progress"]
        t = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "riskmarl.cli", *argv], capture_output=True, text=True)
        wall = time.perf_counter() - t
        if done.returncode != 0:
            raise SystemExit(f"riskmarl frontier exited {done.returncode}: {done.stderr.strip()}")

        # one rollout alone, measured in the same run, and its FLOP floor
        policy = load_policy(runs[0] / "policy.pt").with_risk(measures[-1])
        rollout(policy, env, episodes=args.episodes)  # warm-up
        t = time.perf_counter()
        rollout(policy, env, episodes=args.episodes)
        one = time.perf_counter() - t
        spec = policy.net.spec
        dims = (spec.in_dim, *spec.hidden, spec.n_actions)
        flops = 2 * spec.n_agents * sum(a * b for a, b in itertools.pairwise(dims)) * args.episodes * env.episode_length
        floor = flops / matmul_rate(spec.n_agents, args.episodes, spec.hidden[-1], repeats=100)

    own = next((line for line in done.stdout.splitlines() if "rollouts of" in line), "")
    found = re.search(r" in ([0-9.]+) s;", own)
    inside = float(found.group(1)) if found else float("nan")
    print()
    print(f"riskmarl frontier, whole command:  {wall:7.2f} s   target {TARGET_S:.0f} s   ratio {wall / TARGET_S:.2f}")
    print(f"  its {n_rollouts} rollouts (its own count): {inside:7.2f} s   ({inside / n_rollouts:.3f} s each)")
    print(f"  the rest (imports, loading, CSV, figure): {wall - inside:.2f} s")
    print(f"one rollout of {args.episodes} episodes alone:  {one:7.3f} s")
    print(f"its floor (folded head MLP FLOPs):  {floor:7.3f} s   measured / floor {one / floor:.1f}")

if __name__ == "__main__":
    main()
