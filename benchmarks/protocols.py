"""Wall time of one training run under the paper's protocol and under the converged one, side by side.

A run's wall time is its epochs times (one epoch's gradient steps + one evaluation), the way
``riskmarl train`` spends it. This benchmark measures, for each protocol
(:mod:`riskmarl.protocols`) on the same dataset and preset, interleaved round by round, the median
time of one epoch's gradient steps and of one 100-episode evaluation, and prints the run's wall
time they make, the protocols' epochs and gradient steps, and the ratio converged / paper.

Usage::

    .venv/bin/python benchmarks/protocols.py [--dataset FILE.h5] [--algo ma-ccqr] [--rounds 3] [--epochs 50]

``--epochs``: the paper protocol's epochs (the published 2-UAV runs: 50; Table II: 150). Without
``--dataset`` a random-behaviour dataset of 4,800 transitions of ``paper-2uav`` is collected.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from riskmarl.data import collect_dataset, load_dataset
from riskmarl.envs import get_preset
from riskmarl.evaluate import evaluate_policy, torch_threads
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.protocols import resolve_protocol
from riskmarl.training import train_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", default=None)
    parser.add_argument("--algo", default="ma-ccqr")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--epochs", type=int, default=50)
    parser.add_argument("--eval-episodes", type=int, default=100)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.dataset
        if path is None:
            env = get_preset("paper-2uav")
            path = collect_dataset(env, Path(tmp) / "random.h5", behaviour="random", fraction=0.16, progress=False)
        dataset = load_dataset(path)
        configs = {}
        for protocol in ("paper", "converged"):
            base = train_config(args.algo, path, epochs=args.epochs, protocol=protocol)
            fixed = {"epochs"} if protocol == "paper" else set()
            configs[protocol] = resolve_protocol(base, np.asarray(dataset.rewards), fixed)
        data = transitions_from(dataset)
        times: dict[str, dict[str, list[float]]] = {p: {"train": [], "eval": []} for p in configs}
        with torch_threads(1):
            for _ in range(args.rounds):
                for protocol, config in configs.items():
                    learner = OfflineLearner.for_env(config.learner, dataset.env_config, seed=0)
                    rng = np.random.default_rng(0)
                    start = time.perf_counter()
                    learner.train_epoch(data, rng)
                    times[protocol]["train"].append(time.perf_counter() - start)
                    start = time.perf_counter()
                    evaluate_policy(learner.actor(), dataset.env_config, args.eval_episodes)
                    times[protocol]["eval"].append(time.perf_counter() - start)
    walls = {}
    print(f"{args.algo} on {len(data)} transitions, medians of {args.rounds} interleaved rounds (one thread)")
    for protocol, config in configs.items():
        train_s, eval_s = (statistics.median(times[protocol][k]) for k in ("train", "eval"))
        steps = config.epochs * math.ceil(len(data) / config.learner.batch_size)
        walls[protocol] = config.epochs * (train_s + eval_s)
        print(
            f"  {protocol:9s} {config.epochs:4d} epochs, {steps:6d} gradient steps: epoch {train_s:.3f} s + "
            f"evaluation {eval_s:.3f} s -> run {walls[protocol]:.1f} s"
        )
    print(f"  ratio converged / paper: {walls['converged'] / walls['paper']:.2f}x")


if __name__ == "__main__":
    main()
