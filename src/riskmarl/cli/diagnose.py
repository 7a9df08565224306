"""``riskmarl diagnose``: are a run's learned values on its data's scale, and does their tail hold the data's?"""

from __future__ import annotations

import argparse
from typing import Any

from riskmarl.diagnostics import TAIL_FRACTIONS, diagnose, greedy_start_states, learner_from_run
from riskmarl.errors import ConfigError
from riskmarl.fqe import FQE_ITERATIONS, FQE_SEED, FQE_STEPS
from riskmarl.io import json_text


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "diagnose",
        help="check a run's learned values against its dataset: scale, correlation, tail, Bellman iterations",
        description=(
            "Read a run folder's last checkpoint and its dataset, and print: the learned value of the data's "
            "actions (the joint value: the agents' mean for independent learners, their sum for VDN, the mixer "
            "for QMIX) against the data's discounted return-to-go (their ratio, 1 = on the data's scale, and "
            "their correlation); at the transitions that enter the risk region, how far the learned distribution "
            "spreads below its median against how far the one-step reward does (held = their ratio: 1 = the "
            "learned tail holds the step's own penalty, near 0 = none of it); and the effective Bellman "
            "iterations (gradient steps x target_tau). Then the start states: at the first observations of the "
            "run's test episodes (its eval seed), the learned value of the greedy policy's action against the "
            "episodes' measured discounted returns; and a fitted-Q evaluation (FQE) of the greedy policy on the "
            "data, beside that measured return. docs/diagnostics.md has the equations. Nothing is written."
        ),
    )
    p.add_argument("run", metavar="RUN", help="run folder (from `riskmarl train` or a sweep cell)")
    p.add_argument(
        "--dataset",
        metavar="FILE",
        required=True,
        help="the dataset the run was trained on (a file or a registered name; its checksum must match the run's)",
    )
    p.add_argument("--gamma", type=float, default=None, help="discount of the return-to-go (default: the run's)")
    p.add_argument(
        "--eval-episodes", type=int, default=None, metavar="N",
        help="test episodes of the start-state check (default: the run's eval_episodes; 0: no start-state check)",
    )
    p.add_argument(
        "--fqe-iterations", type=int, default=FQE_ITERATIONS, metavar="K",
        help=f"FQE iterations Q_k -> Q_(k+1) (default {FQE_ITERATIONS}; 0: no FQE)",
    )
    p.add_argument("--fqe-steps", type=int, default=FQE_STEPS, metavar="M",
                   help=f"Adam steps per FQE iteration (default {FQE_STEPS})")
    p.add_argument("--fqe-seed", type=int, default=FQE_SEED,
                   help=f"seed of FQE's weights and batches (default {FQE_SEED})")
    p.add_argument("--json", action="store_true", help="print the checks as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data.dataset import load_dataset
    from riskmarl.evaluate import torch_threads

    dataset = load_dataset(args.dataset)
    learner, config = learner_from_run(args.run, dataset)
    with torch_threads(config.threads):  # the run's own thread count (1 by default), as in training
        result = _checks(args, dataset, learner, config)
    print(json_text(result) if args.json else _text(result))
    return 0


def _checks(args: argparse.Namespace, dataset: Any, learner: Any, config: Any) -> dict[str, Any]:
    """The checks the flags ask for (the run's test episodes and seed for the start states)."""
    for name, low in (("eval_episodes", 0), ("fqe_iterations", 0), ("fqe_steps", 1)):
        value = getattr(args, name)
        if value is not None and value < low:
            raise ConfigError(f"--{name.replace('_', '-')}: {value}; allowed: an integer >= {low}")
    gamma = learner.config.gamma if args.gamma is None else args.gamma
    episodes = config.eval_episodes if args.eval_episodes is None else args.eval_episodes
    env = dataset.env_config if dataset.env_spec is None else dataset.env_spec
    start = None
    if episodes:
        start = greedy_start_states(learner, env, episodes, config.eval_seed, config.violation_info, gamma)
    fqe = None
    if args.fqe_iterations:
        fqe = {"iterations": args.fqe_iterations, "steps": args.fqe_steps, "seed": args.fqe_seed}
    return diagnose(learner, dataset, args.gamma, start=start, fqe=fqe)


def _num(value: Any, fmt: str = ".4g") -> str:
    return "n/a" if value is None else format(value, fmt)


def _text(result: dict[str, Any]) -> str:
    v = result["value"]
    lines = [
        f"value of the data's actions  {_num(v['value_mean'])} (mean over {v['transitions']:,} transitions)",
        f"data's return-to-go          {_num(v['return_mean'])} (gamma {result['gamma']:g})",
        f"ratio                        {_num(v['ratio'], '.3f')} (1 = on the data's scale)",
        f"correlation                  {_num(v['correlation'], '.3f')}",
        f"Bellman iterations           {_num(result['bellman_iterations'], '.1f')} "
        f"({result['updates']:,} gradient steps x target_tau)",
    ]
    tail = result.get("tail")
    if tail is None:
        lines.append("tail                         n/a (a fixed-head N = 1 learner, or no risk flag in the dataset)")
    else:
        lines.append(f"tail at {tail['transitions']:,} risk-region transitions (spread below the median):")
        for k, level in enumerate(TAIL_FRACTIONS):
            lines.append(
                f"  tau {level:<5g} learned {_num(tail['learned_spread'][k], '9.3f')}  "
                f"reward {_num(tail['reward_spread'][k], '9.3f')}  held {_num(tail['held'][k], '.2f')}"
            )
    start = result.get("start")
    if start is not None:
        lines += [
            f"start states ({start['episodes']:,} test episodes, seed {start['seed']}):",
            f"  learned value                 {_num(start['value_mean'])}",
            f"  measured discounted return    {_num(start['return_mean'])}",
            f"  ratio {_num(start['ratio'], '.3f')}, correlation {_num(start['correlation'], '.3f')}",
        ]
    fqe = result.get("fqe")
    if fqe is not None:
        lines += [
            f"fitted-Q evaluation ({fqe['iterations']} iterations x {fqe['steps']} steps, seed {fqe['seed']}):",
            f"  at the data's episode starts  {_num(fqe['start_value'])} ({fqe['start_states']:,} starts)",
            f"  over the data                 {_num(fqe['data_value'])}",
        ]
        if "test_start_value" in fqe:
            lines.append(
                f"  at the test start states      {_num(fqe['test_start_value'])} against the measured "
                f"{_num(fqe['test_return'])} (ratio {_num(fqe['test_ratio'], '.3f')})"
            )
    return "\n".join(lines)
