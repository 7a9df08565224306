"""``riskmarl plot``: learning curves of run folders and sweeps (:mod:`riskmarl.curves`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from riskmarl.text import printable


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "plot",
        help="draw learning curves (a metric of metrics.csv per epoch) of runs and sweeps",
        description=(
            "Draw the learning curves of run folders (RUN/metrics.csv, one row per epoch) on one axis, one panel "
            "per --metric. A sweep or reproduce output folder (or any folder) is searched for its run folders. "
            "Runs that differ only in their training seed (a sweep's cells of one group; other runs with the "
            "same config.json but the seed, on the same dataset) are one line: the mean over the runs, up to "
            "the last epoch they all have, with a band: the 95 % bootstrap interval of the mean (--band ci) or "
            "the min-max over the runs (--band range). Returns are in the env's units: the UAV world's in the "
            "paper's (test return / 1000), a PettingZoo env's as the env gives them. "
            "Without --out the figure goes to learning-curves-METRIC.png in the current directory."
        ),
    )
    p.add_argument("paths", nargs="+", metavar="RUN_OR_SWEEP", help="run folder, sweep folder or metrics.csv")
    p.add_argument(
        "--metric",
        action="append",
        default=None,
        help="numeric column of metrics.csv to draw, one panel each; repeat for several (default return_avg)",
    )
    p.add_argument(
        "--band",
        choices=("ci", "range"),
        default="ci",
        help="the band around the mean: ci (95 %% bootstrap interval of the mean over seeds) or range (min-max) "
        "(default ci)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="image file to write (.png, .pdf, .svg, ...; default learning-curves-METRIC.png in the current directory)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: import cost: matplotlib only for this command
    from riskmarl.curves import (
        DEFAULT_METRIC,
        check_output,
        curves_figure,
        default_output,
        learning_curves,
        save_figure,
    )

    metrics = args.metric or [DEFAULT_METRIC]
    out = check_output(args.out if args.out is not None else default_output(metrics))
    curves = learning_curves(args.paths, metrics, band=args.band)
    path = save_figure(curves_figure(curves, args.band), out)
    for metric, groups in curves.items():
        for c in groups:
            seeds = ", ".join(printable(s, 20) for s in c.seeds if s is not None) or "unknown"
            last = f"epoch {int(c.epochs[-1])}" if c.epochs.size else "no epoch"
            print(
                f"{metric}: {printable(c.label, 200)}: {c.n} run{'s' if c.n != 1 else ''} (seeds {seeds}), up to {last}"
            )
    print(f"wrote {path}")
    return 0
