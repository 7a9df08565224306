"""``riskmarl train``: train one of the paper's offline algorithms on a dataset into a run folder."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from riskmarl.algos import ALGORITHMS, LearnerConfig, get_algorithm
from riskmarl.configs import add_config_arguments, overrides_from_args
from riskmarl.learner import DivergenceWarning, TrainConfig, train


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "train",
        help="train an offline algorithm on a dataset (writes a run folder)",
        description=(
            "Train one of the paper's offline MARL algorithms on an offline dataset. Every epoch is one "
            "pass over the shuffled dataset followed by a greedy evaluation on fixed test episodes of "
            "the dataset's scenario. The run folder receives config.json, metrics.csv, checkpoints/, "
            "policy.pt, summary.json (and TensorBoard events). See docs/training.md."
        ),
    )
    p.add_argument("--algo", required=True, help=f"algorithm preset; known: {', '.join(ALGORITHMS)}")
    p.add_argument("--dataset", required=True, help="offline dataset file (from `riskmarl collect`)")
    p.add_argument("--out", required=True, help="run folder (new or empty, unless --resume or --overwrite is given)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="continue the run in --out from checkpoints/last.pt")
    mode.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run in --out (only files riskmarl wrote; a folder that is not a run is refused)",
    )
    p.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    add_config_arguments(
        p, TrainConfig, "training (fields of TrainConfig)", exclude=("algo", "dataset", "learner")
    )
    add_config_arguments(
        p, LearnerConfig, "learner overrides (fields of LearnerConfig; defaults: the preset's, see `riskmarl algos`)"
    )
    _preset_defaults_in_help(p)
    p.set_defaults(func=run)


def _preset_defaults_in_help(parser: argparse.ArgumentParser) -> None:
    """The learner flags default to the chosen preset's values, not to LearnerConfig's: say so."""
    names = {f.name for f in dataclasses.fields(LearnerConfig)}
    for action in parser._actions:
        if action.dest in names and action.help:
            action.help = re.sub(r" \(default [^()]*\)$", "", action.help)


@contextmanager
def _divergence_warnings_as_lines() -> Iterator[None]:
    """Print a :class:`DivergenceWarning` as one line ``riskmarl: warning: ...`` on stderr."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", DivergenceWarning)
        default = warnings.showwarning

        def show(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
            if issubclass(category, DivergenceWarning):
                print(f"riskmarl: warning: {message}", file=sys.stderr)
            else:
                default(message, category, *args, **kwargs)

        warnings.showwarning = show
        yield


def run(args: argparse.Namespace) -> int:
    algo = get_algorithm(args.algo)
    learner = algo.config.replace(**overrides_from_args(args, LearnerConfig))
    train_fields = overrides_from_args(args, TrainConfig)
    train_fields = {k: v for k, v in train_fields.items() if k not in ("algo", "dataset", "learner")}
    config = TrainConfig(algo=algo.name, dataset=args.dataset, learner=learner, **train_fields)
    with _divergence_warnings_as_lines():
        summary = train(config, args.out, resume=args.resume, overwrite=args.overwrite, progress=not args.no_progress)
    final, best = summary["final"], summary["best"]
    print(f"run: {summary['out_dir']} ({summary['algo']}, seed {summary['seed']}, {summary['epochs']} epochs)")
    for label, row in (("final", final), ("best", best)):
        if row:
            print(
                f"{label:>5} (epoch {row['epoch']}): return {row['return_avg']:.4f}, "
                f"CVaR_0.15 {row['return_cvar']:.4f}, violations {row['violations_pct']:.2f} %, "
                f"mean AoI {row['mean_aoi']:.2f}, sum power {row['sum_power_w']:.4g} W"
            )
    totals = {k: round(summary[k], 3) for k in ("train_s_total", "eval_s_total")}
    print(json.dumps(totals))
    return 0
