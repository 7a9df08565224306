"""Time the per-epoch value diagnostics of ``metrics.csv`` against a training epoch.

The diagnostics (:class:`riskmarl.value_checks.EpochProbe`: the value ratio and correlation on at
most 512 transitions, the Bellman iterations) run once after every epoch. Printed per algorithm
(default ``ma-ccqr-cvar``, ``ma-ciql``, ``ma-ccqr-iqn``): the median over ``--repeats`` of one
training epoch (a pass over a 4,800-transition ``paper-2uav`` dataset in mini-batches of 128), of
one probe, and their ratio.

Usage::

    .venv/bin/python benchmarks/epoch_probe.py [--dataset FILE.h5] [--algos ...] [--repeats 5] [--threads 1]

Without ``--dataset`` it collects a random-behaviour dataset of 4,800 transitions of ``paper-2uav``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from riskmarl.algos import learner_config
from riskmarl.data import collect_dataset, load_dataset
from riskmarl.envs import get_preset
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.value_checks import EpochProbe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default=None)
    ap.add_argument("--algos", nargs="+", default=["ma-ccqr-cvar", "ma-ciql", "ma-ccqr-iqn"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        if args.dataset:
            dataset = load_dataset(args.dataset)
        else:
            out = collect_dataset(get_preset("paper-2uav"), Path(tmp) / "random-16pct.h5", behaviour="random",
                                  fraction=0.16, progress=False)
            dataset = load_dataset(out)
        data = transitions_from(dataset)
        for algo in args.algos:
            config = learner_config(algo)
            learner = OfflineLearner.for_env(config, dataset.env_config, seed=0)
            probe = EpochProbe(dataset, data, config.gamma)
            rng = np.random.default_rng(0)
            epochs, probes = [], []
            for _ in range(args.repeats):
                t = time.perf_counter()
                learner.train_epoch(data, rng)
                epochs.append(time.perf_counter() - t)
                t = time.perf_counter()
                probe.columns(learner)
                probes.append(time.perf_counter() - t)
            e, p = statistics.median(epochs), statistics.median(probes)
            print(f"{algo:<14} epoch {e * 1e3:8.1f} ms   probe {p * 1e3:6.1f} ms   probe / epoch {p / e:6.1%}",
                  flush=True)


if __name__ == "__main__":
    main()
