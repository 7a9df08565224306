"""``riskmarl demo``: one short episode of the environment, printed as a table."""

from __future__ import annotations

import argparse

import numpy as np

from riskmarl.cli.common import add_scenario_arguments, scenario_from_args
from riskmarl.envs import VectorUAVEnv
from riskmarl.validation import check_int, check_seed


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "demo",
        help="run a short demo episode with uniform random actions and print it as a table",
        description="Run a short episode of the grid world with uniform random actions and print every step.",
    )
    p.add_argument("--steps", type=int, default=10, help="steps to show (default 10)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    add_scenario_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_int("--steps", args.steps, 1)
    check_seed("--seed", args.seed)
    config = scenario_from_args(args)
    env = VectorUAVEnv(config, num_envs=1)
    env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    head = (
        f"{'t':>3} | {'positions':<24} | {'actions':<16} | {'mean AoI':>8} | {'λ·ΣP':>7} | "
        f"{'penalty':>7} | {'reward':>9}"
    )
    print(f"scenario: {args.scenario}, {config.n_uavs} UAVs, {config.n_devices} devices, seed {args.seed}")
    print(head)
    print("-" * len(head))
    total = 0.0
    for t in range(min(args.steps, config.episode_length)):
        actions = rng.integers(0, config.n_actions, size=(1, config.n_uavs))
        _, reward, _, _, info = env.step(actions)
        pos = " ".join(f"({x},{y})" for x, y in env.positions[0])
        acts = " ".join(f"d{a // 5}/m{a % 5}" for a in actions[0])
        total += float(reward[0])
        print(
            f"{t + 1:>3} | {pos:<24} | {acts:<16} | {info['mean_aoi'][0]:>8.2f} | {info['sum_power'][0]:>7.3f} |"
            f" {info['penalty'][0]:>7.1f} | {reward[0]:>9.3f}"
        )
    print(f"return over {min(args.steps, config.episode_length)} steps: {total:.3f}")
    return 0
