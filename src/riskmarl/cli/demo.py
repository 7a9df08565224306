"""``riskmarl demo``: one short episode of the environment, printed as a table.

Each UAV's action ``a`` is shown as what it does (:func:`action_text`): the device it serves,
``d<k>`` for device ``k = a // 5`` or ``none``, then its move ``a % 5`` (hover, +x, -x, +y, -y by
``move_cells`` cells), e.g. ``d9:+x`` or ``none:hover``; a legend above the table says so.
"""

from __future__ import annotations

import argparse

import numpy as np

from riskmarl.cli.common import add_scenario_arguments, scenario_from_args
from riskmarl.envs import EnvConfig, VectorUAVEnv
from riskmarl.envs.config import DIRECTIONS, N_DIRECTIONS
from riskmarl.validation import check_int, check_seed


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "demo",
        help="run a short demo episode with uniform random actions and print it as a table",
        description=(
            "Run a short episode of the grid world with uniform random actions and print every step. An action "
            "is shown as the device the UAV serves (dK: device K; none: no device) and its move (hover, +x, -x, "
            "+y, -y by the scenario's move_cells), e.g. d9:+x."
        ),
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
    act_width = max(16, config.n_uavs * (max(len("none"), len(f"d{config.n_devices - 1}")) + 7) - 1)
    head = (
        f"{'t':>3} | {'positions':<24} | {'actions':<{act_width}} | {'mean AoI':>8} | {'λ·ΣP':>7} | "
        f"{'penalty':>7} | {'reward':>9}"
    )
    print(f"scenario: {args.scenario}, {config.n_uavs} UAVs, {config.n_devices} devices, seed {args.seed}")
    print(action_legend(config))
    print(head)
    print("-" * len(head))
    total = 0.0
    for t in range(min(args.steps, config.episode_length)):
        actions = rng.integers(0, config.n_actions, size=(1, config.n_uavs))
        _, reward, _, _, info = env.step(actions)
        pos = " ".join(f"({x},{y})" for x, y in env.positions[0])
        acts = " ".join(action_text(int(a), config) for a in actions[0])
        total += float(reward[0])
        print(
            f"{t + 1:>3} | {pos:<24} | {acts:<{act_width}} | {info['mean_aoi'][0]:>8.2f} | "
            f"{info['sum_power'][0]:>7.3f} |"
            f" {info['penalty'][0]:>7.1f} | {reward[0]:>9.3f}"
        )
    print(f"return over {min(args.steps, config.episode_length)} steps: {total:.3f}")
    return 0


#: The moves of an action, by its index ``a % 5`` (:data:`riskmarl.envs.config.DIRECTIONS`).
MOVE_NAMES = tuple(
    "hover" if (dx, dy) == (0, 0) else ("+" if dx + dy > 0 else "-") + ("x" if dx else "y") for dx, dy in DIRECTIONS
)


def action_text(action: int, config: EnvConfig) -> str:
    """One UAV's action as what it does: ``d<k>:<move>`` (serves device k) or ``none:<move>``."""
    device, move = divmod(action, N_DIRECTIONS)
    served = "none" if device == config.n_devices else f"d{device}"
    return f"{served}:{MOVE_NAMES[move]}"


def action_legend(config: EnvConfig) -> str:
    """The legend of :func:`action_text` for ``config``."""
    cells = "cell" if config.move_cells == 1 else "cells"
    return (
        f"actions, one per UAV: dK = serves device K (0 .. {config.n_devices - 1}), none = serves no device;\n"
        f"  then the move: {', '.join(MOVE_NAMES)} (by {config.move_cells} {cells}, clipped to the grid)"
    )
