"""Time one training epoch of the offline learner, phase by phase, against the FLOP floor.

One epoch = one pass over a 4,800-transition dataset (the paper's 16 % ``paper-2uav`` slice) in
mini-batches of 128, plus the greedy evaluation on 100 test episodes of 100 steps (all as one
batch). Printed per algorithm (default ``ma-ccqr-cvar`` and ``ma-ciql``):

* ``train``: the gradient steps of one epoch (median of ``--repeats`` epochs);
* ``eval``: the 100-episode evaluation;
* ``io``: writing the checkpoints and the metrics file, from a short end-to-end ``train()`` run
  (its wall time per epoch minus the two phases above; so it also holds the run's one-off work,
  spread over its epochs: the dataset's validation, the initial loss, ``config.json``, ``policy.pt``);
* the floor: the MLPs' FLOPs of the phase divided by this machine's measured batched-matmul rate
  (forward F per sample; training costs F (online forward) + 2 F (backward) + F (target forward)
  per transition; evaluation uses the greedy actor's folded head).

Targets: at most 0.5 s per epoch in all, evaluation under 20 % of that.

Usage::

    .venv/bin/python benchmarks/train_epoch.py [--dataset FILE.h5] [--algos ma-ccqr-cvar ma-ciql]
        [--repeats 5] [--threads 1]

Without ``--dataset`` it collects a random-behaviour dataset of 4,800 transitions of
``paper-2uav`` with ``riskmarl.data.collect_dataset``.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from riskmarl.algos import learner_config
from riskmarl.data import collect_dataset, load_dataset
from riskmarl.envs import get_preset
from riskmarl.evaluate import GreedyActor, evaluate_policy
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.training import train, train_config


def get_dataset(path: str | None, workdir: Path) -> Any:
    """The given dataset file, or a random-behaviour 16 % ``paper-2uav`` dataset (4,800 rows)."""
    if path:
        return load_dataset(path)
    env = get_preset("paper-2uav")
    out = collect_dataset(env, workdir / "random-16pct.h5", behaviour="random", fraction=0.16, progress=False)
    return load_dataset(out)


def matmul_rate(n_agents: int, batch: int, width: int, repeats: int = 300) -> float:
    """Measured FLOP/s of ``torch.baddbmm`` on ``[I, B, W] x [I, W, W]`` (the hidden layer's shape)."""
    x, w, b = torch.randn(n_agents, batch, width), torch.randn(n_agents, width, width), torch.randn(n_agents, 1, width)
    for _ in range(20):
        torch.baddbmm(b, x, w)
    t = time.perf_counter()
    for _ in range(repeats):
        torch.baddbmm(b, x, w)
    dt = (time.perf_counter() - t) / repeats
    return 2.0 * n_agents * batch * width * width / dt


def folded_flops_per_sample(spec: Any) -> int:
    dims = (spec.in_dim, *spec.hidden, spec.n_actions)
    return 2 * spec.n_agents * sum(a * b for a, b in itertools.pairwise(dims))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", help="dataset file (default: collect a random 4,800-row paper-2uav dataset)")
    ap.add_argument("--algos", nargs="+", default=["ma-ccqr-cvar", "ma-ciql"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        data = get_dataset(args.dataset, workdir)
        env = data.env_config
        trans = transitions_from(data)
        rows = len(trans)
        rate = matmul_rate(env.n_uavs, 128, 256)
        print(f"dataset: {rows} transitions, {env.n_uavs} UAVs, state {env.state_dim}, {env.n_actions} actions")
        print(f"torch {torch.__version__}, {args.threads} thread(s); batched matmul rate {rate / 1e9:.1f} GFLOP/s")
        print()
        head = (
            f"{'algorithm':<14} {'train s':>8} {'floor':>7} {'x':>5} | {'eval s':>7} {'floor':>7} {'x':>5} | "
            f"{'io s':>6} | {'epoch s':>7} {'eval/ep':>7} {'eval/0.5s':>9}"
        )
        print(head)
        print("-" * len(head))
        for algo in args.algos:
            cfg = learner_config(algo)
            learner = OfflineLearner.for_env(cfg, env, seed=0)
            rng = np.random.default_rng(0)
            learner.train_epoch(trans, rng)  # warm-up
            train_times = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                learner.train_epoch(trans, rng)
                train_times.append(time.perf_counter() - t)
            eval_times = []
            evaluate_policy(learner.actor(), env, episodes=args.episodes)  # warm-up
            for _ in range(args.repeats):
                t = time.perf_counter()
                evaluate_policy(GreedyActor(learner.net), env, episodes=args.episodes)
                eval_times.append(time.perf_counter() - t)
            t_train, t_eval = statistics.median(train_times), statistics.median(eval_times)

            # end to end (checkpoint + metrics I/O included), a few epochs
            tc = train_config(algo, "benchmark", epochs=args.repeats, eval_episodes=args.episodes,
                              threads=args.threads, tensorboard=False)
            t = time.perf_counter()
            summary = train(tc, workdir / algo, dataset=data, progress=False, overwrite=True)
            wall = (time.perf_counter() - t) / args.repeats
            io = max(0.0, wall - (summary["train_s_total"] + summary["eval_s_total"]) / args.repeats)

            fwd = learner.net.flops_per_sample()
            floor_train = 4 * fwd * rows / rate
            floor_eval = folded_flops_per_sample(learner.spec) * args.episodes * env.episode_length / rate
            epoch = t_train + t_eval + io
            print(
                f"{algo:<14} {t_train:>8.3f} {floor_train:>7.3f} {t_train / floor_train:>5.1f} | "
                f"{t_eval:>7.3f} {floor_eval:>7.3f} {t_eval / floor_eval:>5.1f} | {io:>6.3f} | "
                f"{epoch:>7.3f} {100 * t_eval / epoch:>6.1f}% {100 * t_eval / 0.5:>8.1f}%"
            )
        print()
        print("x = measured / floor. Floor: MLP FLOPs (train: 4 forward-equivalents per transition; eval: the")
        print("folded greedy head) / the measured matmul rate; env stepping and Python overhead are not in it.")
        print("Targets: epoch <= 0.5 s; evaluation < 20 % of the 0.5 s budget (eval/0.5s). eval/ep is the share")
        print("of the measured epoch: for N = 1 learners even the floors give eval/ep ~ 1/3 (cheap training).")


if __name__ == "__main__":
    main()
