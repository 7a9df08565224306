"""Where one cell's time goes: data, forward, backward, optimiser, evaluation, IO.

One cell of a sweep is a :func:`riskmarl.training.train` run: per epoch, a pass over the dataset in
mini-batches of 128 (each one :meth:`OfflineLearner.update`), a greedy evaluation on 100 test
episodes, and the epoch's files. This benchmark runs the same steps with a timer around each
phase, using the learner's own methods (nothing re-implemented):

* ``data``: ``Transitions.batch(index)``, the mini-batch gathered from the dataset's tensors;
* ``forward``: ``OfflineLearner.loss(batch)``: the online and target networks' forward passes and
  the loss (eq. (25)-(26) for ``ma-ccqr``);
* ``backward``: ``loss.backward()``;
* ``optimiser``: the per-agent gradient clipping, the Adam step and the soft target update;
* ``eval``: :func:`riskmarl.evaluate.evaluate_policy` on 100 test episodes;
* ``io``: what :meth:`riskmarl.runfolder.RunFolder.save_epoch` writes each epoch: ``last.pt`` (and
  ``best.pt``, counted every epoch here: the worst case; the checkpoint is serialised once and
  written to both) and ``metrics.csv``.

``--stack R`` profiles R seeds trained as one stacked model (:class:`riskmarl.stacked.StackedLearner`)
instead, with the same phases: ``data`` the runs' mini-batches gathered as ``[R, B, ...]``,
``forward`` the vmapped loss of all R runs, ``backward`` one backward pass (and each run's slice of
the gradient), ``optimiser`` each run's own clip, Adam and soft update, ``eval`` the R policies'
test episodes as one env batch (:func:`riskmarl.evaluate.rollout_many`), ``io`` R runs' files;
every phase is printed per run-epoch (divided by R), so the two profiles compare directly.

It also prints the FLOP floor of the gradient steps (forward F, backward 2 F, target F per
transition, at this machine's measured batched-matmul rate): the rest of ``data + forward +
backward + optimiser`` is the loss's own arithmetic (the N x N quantile pairs), small kernels and
dispatch, the part that stacking runs into one module can amortise best.

Usage::

    .venv/bin/python benchmarks/profile_cell.py [--algo ma-ccqr] [--scenario paper-3uav]
        [--fraction 0.06] [--epochs 5] [--threads 1] [--stack R]

It collects a random-behaviour dataset of the setting first (300 episodes, the slice of
``--fraction``), as the training cost does not depend on the behaviour.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from riskmarl.algos import learner_config
from riskmarl.data import collect_dataset, load_dataset
from riskmarl.envs import get_preset
from riskmarl.evaluate import evaluate_policy, rollout_many
from riskmarl.io import atomic_write_bytes, torch_bytes, write_metrics_csv
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.runfolder import METRICS_COLUMNS
from riskmarl.stacked import StackedLearner
from train_epoch import matmul_rate  # the same measured rate as the epoch benchmark (benchmarks/ is on sys.path)

PHASES = ("data", "forward", "backward", "optimiser", "eval", "io")


def profile(algo: str, scenario: str, fraction: float, epochs: int, workdir: Path, stack: int = 1) -> dict[str, float]:
    """Seconds per run-epoch of each phase (median over ``epochs`` epochs after one warm-up epoch);
    ``stack`` > 1: R = ``stack`` seeds as one stacked model, each phase divided by R."""
    env = get_preset(scenario)
    path = collect_dataset(env, workdir / "d.h5", behaviour="random", fraction=fraction, progress=False)
    data = transitions_from(load_dataset(path))
    learners = [OfflineLearner.for_env(learner_config(algo), env, seed=s) for s in range(stack)]
    stacked = StackedLearner(learners) if stack > 1 else None
    cfg = learners[0].config
    rngs = [np.random.default_rng(s) for s in range(stack)]
    per_epoch: dict[str, list[float]] = defaultdict(list)
    histories: list[list[dict[str, float]]] = [[] for _ in range(stack)]
    for epoch in range(epochs + 1):
        sums = dict.fromkeys(PHASES, 0.0)
        orders = torch.stack([torch.from_numpy(rng.permutation(len(data))) for rng in rngs])  # [R, T]
        for start in range(0, len(data), cfg.batch_size):
            t0 = time.perf_counter()
            if stacked is None:
                batch = data.batch(orders[0, start : start + cfg.batch_size])
            else:
                fields = stacked.batch(data, orders[:, start : start + cfg.batch_size])
            t1 = time.perf_counter()
            if stacked is None:
                terms = learners[0].loss(batch)
                total = terms.total
            else:
                for t in stacked.stacked.values():
                    t.grad = None
                total = stacked.loss(fields).total.sum()
            t2 = time.perf_counter()
            if stacked is None:
                learners[0].optimizer.zero_grad(set_to_none=True)
            total.backward()
            if stacked is not None:
                stacked.share_gradients()
            t3 = time.perf_counter()
            for learner in learners:
                learner.apply_gradients()  # the per-agent clip, the Adam step, the soft target update
            t4 = time.perf_counter()
            sums["data"] += t1 - t0
            sums["forward"] += t2 - t1
            sums["backward"] += t3 - t2
            sums["optimiser"] += t4 - t3
        t5 = time.perf_counter()
        if stacked is None:
            results = [evaluate_policy(learners[0].actor(), env, 100)]
        else:
            results = [r.metrics() for r in rollout_many([learner.actor() for learner in learners], env, 100)]
        t6 = time.perf_counter()
        for r, (learner, metrics) in enumerate(zip(learners, results, strict=True)):
            histories[r].append({"epoch": epoch + 1, "loss": 0.0, "td_loss": 0.0, "cql_loss": 0.0, **metrics,
                                 "train_s": 0.0, "eval_s": 0.0})
            blob = torch_bytes({"learner": learner.state_dict(), "history": histories[r]})
            atomic_write_bytes(workdir / f"best{r}.pt", blob)
            atomic_write_bytes(workdir / f"last{r}.pt", blob)
            write_metrics_csv(workdir / f"metrics{r}.csv", METRICS_COLUMNS, histories[r])
        t7 = time.perf_counter()
        sums["eval"], sums["io"] = t6 - t5, t7 - t6
        if epoch > 0:  # the first epoch warms up
            for key, value in sums.items():
                per_epoch[key].append(value / stack)
    out = {key: statistics.median(values) for key, values in per_epoch.items()}
    steps = -(-len(data) // cfg.batch_size)
    flops = learners[0].net.flops_per_sample() * len(data) * 4  # forward, 2 x backward, target forward
    out["floor"] = flops / matmul_rate(env.n_uavs, cfg.batch_size, cfg.hidden[0])
    out["steps"] = float(steps)
    out["transitions"] = float(len(data))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", default="ma-ccqr")
    parser.add_argument("--scenario", default="paper-3uav")
    parser.add_argument("--fraction", type=float, default=0.06)
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--stack", type=int, default=1, help="R seeds as one stacked model (default 1: one run)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        result = profile(args.algo, args.scenario, args.fraction, args.epochs, Path(tmp), args.stack)
    total = sum(result[p] for p in PHASES)
    steps = int(result["steps"])
    print(
        f"{args.algo} on {args.scenario} ({int(result['transitions'])} transitions, {steps} gradient steps per epoch), "
        f"torch {torch.__version__}, device cpu, {args.threads} thread(s); "
        f"median of {args.epochs} epochs after a warm-up"
        + (f"; {args.stack} runs stacked, per run-epoch" if args.stack > 1 else "")
    )
    print(f"{'phase':<12}{'s / epoch':>11}{'share':>8}{'ms / step':>11}")
    for phase in PHASES:
        per_step = f"{1000 * result[phase] / steps:.3f}" if phase not in ("eval", "io") else "-"
        print(f"{phase:<12}{result[phase]:>11.4f}{100 * result[phase] / total:>7.1f}%{per_step:>11}")
    print(f"{'total':<12}{total:>11.4f}")
    grad = sum(result[p] for p in ("data", "forward", "backward", "optimiser"))
    print(
        f"gradient steps {grad:.4f} s against a FLOP floor of {result['floor']:.4f} s ({grad / result['floor']:.1f}x): "
        f"{100 * (grad - result['floor']) / total:.0f} % of the epoch lies beyond the networks' matmul floor "
        "(the loss's own arithmetic, small kernels, dispatch)"
    )


if __name__ == "__main__":
    main()
