"""``riskmarl summarize DIR``: aggregate a sweep's cells across training seeds."""

from __future__ import annotations

import argparse
import os


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "summarize",
        help="aggregate a sweep folder across seeds: mean and 95 %% bootstrap CI per cell group",
        description=(
            "Aggregate every cell under DIR/runs across training seeds: for each group of cells that differ "
            "only in their seed, the mean and the 95 % percentile-bootstrap interval (10,000 resamples, seed 0) "
            "of each metric at the last epoch. Writes DIR/summary.csv and DIR/summary.md and prints the table."
        ),
    )
    p.add_argument("dir", metavar="DIR", help="the --out folder of a sweep or a reproduction")
    p.add_argument(
        "--metrics",
        default=None,
        help="comma-separated metric columns (default return_avg,return_cvar,violations_pct,sum_aoi,sum_power_w)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: import cost: the experiments only for this command
    from riskmarl.experiments.summary import DEFAULT_METRICS, summarize

    metrics = tuple(m.strip() for m in args.metrics.split(",") if m.strip()) if args.metrics else DEFAULT_METRICS
    _, text = summarize(args.dir, metrics)
    print(text)
    print(f"summary: {os.path.join(args.dir, 'summary.csv')} and summary.md")
    return 0
