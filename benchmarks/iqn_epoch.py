"""The implicit quantile head's training cost against the fixed head's, measured side by side.

One epoch = one pass over a 4,800-transition dataset (the paper's 16 % ``paper-2uav`` slice) in
mini-batches of 128, gradient steps only (no evaluation). The algorithms run interleaved, repeat
after repeat, so that the machine's drift touches them alike; the median epoch of each is printed
with its ratio to the fixed-head preset of the same mixing:

* ``ma-ccqr`` (fixed head, 8 quantiles, VDN) vs ``ma-ccqr-iqn`` with fractions drawn once per
  mini-batch (the default) and per transition (``fraction_sampling transition``, IQN's choice);
* ``ma-ciqr`` vs ``ma-ciqr-iqn`` (independent), the same two ways.

Also timed: a greedy 1000-episode evaluation of each head (the measure folded into the output layer).

Target (issue "risk you can see and steer"): a ``ma-ccqr-iqn`` epoch costs at most 2x a ``ma-ccqr``
epoch.

Usage::

    .venv/bin/python benchmarks/iqn_epoch.py [--dataset FILE.h5] [--repeats 7] [--threads 1]

Without ``--dataset`` it collects a random-behaviour dataset of 4,800 transitions of ``paper-2uav``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from riskmarl.algos import learner_config
from riskmarl.evaluate import evaluate_policy
from riskmarl.learner import OfflineLearner, transitions_from
from train_epoch import get_dataset  # a sibling script: benchmarks/ is on the path

#: (label, preset, overrides, the fixed-head preset it is compared with)
VARIANTS: tuple[tuple[str, str, dict[str, Any], str], ...] = (
    ("ma-ccqr", "ma-ccqr", {}, "ma-ccqr"),
    ("ma-ccqr-iqn (batch)", "ma-ccqr-iqn", {}, "ma-ccqr"),
    ("ma-ccqr-iqn (transition)", "ma-ccqr-iqn", {"fraction_sampling": "transition"}, "ma-ccqr"),
    ("ma-ciqr", "ma-ciqr", {}, "ma-ciqr"),
    ("ma-ciqr-iqn (batch)", "ma-ciqr-iqn", {}, "ma-ciqr"),
    ("ma-ciqr-iqn (transition)", "ma-ciqr-iqn", {"fraction_sampling": "transition"}, "ma-ciqr"),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", help="dataset file (default: collect a random 4,800-row paper-2uav dataset)")
    ap.add_argument("--repeats", type=int, default=7, help="timed epochs per variant (default 7)")
    ap.add_argument("--eval-episodes", type=int, default=1000, help="episodes of the timed evaluation (default 1000)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        data = get_dataset(args.dataset, Path(tmp))
        env = data.env_config
        trans = transitions_from(data)
        print(f"dataset: {len(trans)} rows, {env.n_uavs} UAVs, torch {torch.__version__}, threads {args.threads}")
        learners = {
            label: OfflineLearner.for_env(learner_config(algo, **kw), env, seed=0) for label, algo, kw, _ in VARIANTS
        }
        rngs = {label: np.random.default_rng(0) for label in learners}
        for label, learner in learners.items():  # warm-up
            learner.train_epoch(trans, rngs[label])
        times: dict[str, list[float]] = {label: [] for label in learners}
        for _ in range(args.repeats):
            for label, learner in learners.items():
                t = time.perf_counter()
                learner.train_epoch(trans, rngs[label])
                times[label].append(time.perf_counter() - t)
        evals: dict[str, float] = {}
        for label, learner in learners.items():
            if "transition" in label:
                continue  # the same network as the batch variant
            evaluate_policy(learner.actor(), env, episodes=100)  # warm-up
            t = time.perf_counter()
            evaluate_policy(learner.actor(), env, episodes=args.eval_episodes)
            evals[label] = time.perf_counter() - t
        median = {label: statistics.median(ts) for label, ts in times.items()}
        print()
        print(f"{'variant':<26} {'epoch s':>8} {'min':>7} {'max':>7} {'x fixed':>8} {'eval s':>8}")
        for label, _algo, _kw, base in VARIANTS:
            ratio = median[label] / median[base]
            ev = f"{evals[label]:>8.3f}" if label in evals else f"{'':>8}"
            print(
                f"{label:<26} {median[label]:>8.3f} {min(times[label]):>7.3f} {max(times[label]):>7.3f} "
                f"{ratio:>8.2f} {ev}"
            )
        ratio = median["ma-ccqr-iqn (batch)"] / median["ma-ccqr"]
        print()
        print(f"target: ma-ccqr-iqn epoch <= 2x ma-ccqr epoch: measured {ratio:.2f}x "
              f"({'met' if ratio <= 2.0 else 'NOT met'}); eval s: {args.eval_episodes} greedy test episodes")


if __name__ == "__main__":
    main()
