"""Measure training protocols: how far the learned values are from the data's returns, and the policy.

Each run trains one preset (``--algo``) on one dataset with the learner fields of one named
variant (``VARIANTS`` below, or ``--set FIELD=VALUE``) for a number of gradient steps, then
measures, at the end only (no evaluation per epoch):

- the greedy policy's test metrics on ``--episodes`` fixed test episodes (the training's test seed);
- the value check on the data: the mean learned joint value of the data's actions against the
  data's discounted return-to-go (ratio, correlation; :mod:`riskmarl.diagnostics`);
- the start-state check: the learned joint value of the greedy joint action at each test episode's
  start state against that episode's discounted return (gamma of the learner, training rewards);
- the tail check at the transitions in the risk region.

One JSON line per run is appended to ``--out``. docs/protocols.md gives the table these runs made
and the command that made it::

    python scripts/protocol_study.py --dataset pub.h5 --algo ma-ccqr --variant paper --seeds 0-4 --out study.jsonl
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from riskmarl.algos import get_algorithm
from riskmarl.data import load_dataset
from riskmarl.evaluate import TEST_SEED, rollout, torch_threads
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.protocols import PROTOCOLS, apply_protocol
from riskmarl.value_checks import (
    diagnostic_taus,
    joint_values,
    returns_to_go,
    risk_flags,
    tail_check,
    value_check,
)


def parse_seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text


def run_one(dataset: Any, algo: str, overrides: dict[str, Any], steps: int, seed: int, episodes: int) -> dict[str, Any]:
    config = get_algorithm(algo).config.replace(**overrides)
    learner = OfflineLearner.for_env(config, dataset.env_config, seed=seed)
    data = transitions_from(dataset)
    rng = np.random.default_rng(seed)
    per_epoch = math.ceil(len(data) / config.batch_size)
    epochs = max(1, math.ceil(steps / per_epoch))
    t0 = time.perf_counter()
    with torch_threads(1):
        for _ in range(epochs):
            learner.train_epoch(data, rng)
        train_s = time.perf_counter() - t0
        learner.net.eval()
        actor = learner.actor()
        rec = rollout(actor, dataset.env_config, episodes=episodes, seed=TEST_SEED)
        metrics = rec.metrics()
        # the start-state check: the learned value of the greedy joint action at the start states
        start = _start_states(dataset.env_config, episodes)
        obs = torch.as_tensor(start, dtype=torch.float32)
        greedy = torch.as_tensor(actor(start), dtype=torch.int64)
        fake = type(data)(obs, greedy, torch.zeros(len(obs)), obs, torch.zeros(len(obs)))
        z0 = joint_values(learner, fake).mean(axis=1)
    discounts = config.gamma ** np.arange(rec.rewards.shape[0])
    g0 = (rec.rewards * discounts[:, None]).sum(axis=0)
    z = joint_values(learner, data)
    ends = np.asarray(dataset.terminals, dtype=bool) | np.asarray(dataset.truncations, dtype=bool)
    returns, complete = returns_to_go(dataset.rewards, ends, config.gamma)
    on_data = value_check(z.mean(axis=1), returns, complete)
    at_start = value_check(z0, g0, np.ones_like(g0, dtype=bool))
    out: dict[str, Any] = {
        "algo": algo,
        "overrides": overrides,
        "seed": seed,
        "steps": learner.updates,
        "epochs": epochs,
        "train_s": round(train_s, 2),
        "return_avg": metrics["return_avg"],
        "return_cvar": metrics["return_cvar"],
        "violations_pct": metrics["violations_pct"],
        "ratio_data": on_data.ratio,
        "corr_data": on_data.correlation,
        "ratio_start": at_start.ratio,
        "corr_start": at_start.correlation,
        "value_start": at_start.value_mean,
        "return_start": at_start.return_mean,
    }
    flags = risk_flags(dataset)
    if flags is not None and z.shape[1] > 1:
        tail = tail_check(z, diagnostic_taus(learner).double().numpy(), dataset.rewards, flags)
        out["tail_held"] = list(tail.held)
        out["tail_learned"] = list(tail.learned_spread)
    return out


def _start_states(env_config: Any, episodes: int) -> np.ndarray:
    """The observations at reset of test episodes ``TEST_SEED + b``, as the rollout meets them."""
    from riskmarl.envs.uav import VectorUAVEnv  # lazy: only the UAV world's start states here

    env = VectorUAVEnv(env_config, episodes)
    return np.asarray(env.reset(seed=TEST_SEED)[0], dtype=np.float32).copy()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--algo", default="ma-ccqr")
    parser.add_argument("--protocol", default="paper", choices=sorted(PROTOCOLS))
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="learner override")
    parser.add_argument(
        "--steps", type=int, default=None, help="gradient steps (default: the protocol's; the paper's: --epochs)"
    )
    parser.add_argument("--epochs", type=int, default=50, help="epochs where the protocol keeps them (default 50)")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--label", default="")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    dataset = load_dataset(args.dataset)
    base = get_algorithm(args.algo).config
    plan = apply_protocol(args.protocol, base, dataset.rewards)
    overrides = dict(plan.overrides)
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = parse_value(value)
    steps = args.steps if args.steps is not None else plan.updates
    if steps is None:  # the paper's protocol: its epochs of the dataset's mini-batches
        steps = args.epochs * math.ceil(len(dataset.rewards) / base.batch_size)
    for seed in parse_seeds(args.seeds):
        row = run_one(dataset, args.algo, overrides, steps, seed, args.episodes)
        row["protocol"] = args.protocol
        row["label"] = args.label
        with Path(args.out).open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(row) + "\n")
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
