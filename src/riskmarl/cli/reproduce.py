"""``riskmarl reproduce EXPERIMENT``: the paper's Figs. 4-8 and Table III (and the risk frontier and the
published-code ablation), with a report."""

from __future__ import annotations

import argparse

from riskmarl.cli.sweep import add_backend_arguments
from riskmarl.experiments.registry import (
    EXPERIMENTS,
    FRONTIER_EPISODES,
    FRONTIER_EPISODES_FACTOR,
    FRONTIER_MEASURES,
    FULL,
    QUICK,
)

HELP = f"""\
experiments (Sec. VI of the paper, and one beyond it):
  fig4      return per epoch, independent algorithms (paper-2uav, P_risk 100, 16 %)
  fig5      sum-AoI vs sum-power over lambda, independent algorithms (P_risk = lambda/4, one
            dataset per lambda), with the idle point
  fig6      trajectories of MA-CIQR and MA-CIQR-CVaR on the grid with devices and risk region
  fig7      return per epoch, independent vs centralised, 16 % and 6 % (paper-3uav, P_risk 300)
  fig8      sum-AoI vs sum-power for 3 UAVs, both training styles (P_risk = lambda/2.5, 6 %)
  table3    Table III: MA-DCQN, MA-QR-DCQN, MA-CCQL, MA-CCQR, MA-CCQR-CVaR and the online MA-DQN
            (paper-3uav, P_risk = lambda/2.5 = 200, 6 %)
  frontier  beyond the paper, one model deployed at several risk levels (paper-2uav, P_risk 300,
            16 %): MA-CCQR-IQN (implicit quantile head) and MA-CCQR (xi = 1) act on
            {", ".join(FRONTIER_MEASURES)};
            the paper's MA-CCQR-CVaR (xi = 0.15) is the reference on its own cvar:0.15. Figure:
            average return and CVaR_0.15 against violations; a table; and whether two claims hold:
            cvar:0.1 cuts violations by >= 30 % at a cost of <= 10 % of the average return, and
            MA-CCQR-IQN on cvar:0.15 has a CVaR_0.15 return at least as good as MA-CCQR-CVaR's.
            {FRONTIER_EPISODES_FACTOR} x the per-epoch test episodes (at most {FRONTIER_EPISODES}, as in the full
            profile) per run and measure, rolled out by each cell after training into its run
            folder's frontier.csv (joined in DIR/frontier/frontier.csv)
  ablation  beyond the paper, the published code's defects: MA-CCQR and MA-CCQR-CVaR on Table III's
            setting and on paper-2uav (16 %, P_risk 300), five learner variants each: the paper's
            equations, quantile_loss=published-code, central_reward=per-agent,
            optimizer_reset_per_batch=true, and all three. DIR/ablation/ablation.csv (mean and 95 %
            interval per setting, algorithm and variant), a figure, a table, and each switch's
            effect on average return, CVaR_0.15 and violations (difference from the paper's equations)
  all       every one of them (cells that several experiments share run once)

The full profile is the paper's: {FULL.epochs} epochs, {FULL.eval_episodes} test episodes after each,
datasets sliced from {FULL.collect_episodes} episodes of online-DQN experience, {FULL.seeds} training seeds.
--quick is a small profile with the same code paths ({QUICK.epochs} epochs, {QUICK.eval_episodes} test
episodes, {QUICK.seeds} seeds, {QUICK.collect_episodes} collection episodes). Outputs: DIR/<experiment>/
(PNG + PDF figure, CSV + Markdown table), DIR/report.md and DIR/report.html. Run the command again
to resume an interrupted reproduction.

examples:
  riskmarl reproduce table3 --quick
  riskmarl reproduce frontier --quick --out results/frontier
  riskmarl reproduce all --seeds 5 --out results/full --workers 2
"""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's figures and Table III, and the risk frontier (figures, tables, report.md / .html)",
        description="Reproduce an experiment of the paper's Sec. VI and write its figure, table and report.",
        epilog=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "experiment",
        metavar="EXPERIMENT",
        choices=(*EXPERIMENTS, "all"),
        help=f"{', '.join(EXPERIMENTS)} or all",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help=f"number of training seeds, 0 .. N-1 (default {FULL.seeds}; with --quick {QUICK.seeds})",
    )
    p.add_argument("--out", default=None, help="output folder (default results/quick with --quick, else results/full)")
    p.add_argument("--quick", action="store_true", help="small profile (about 3 minutes for table3 on 2 cores)")
    p.add_argument("--epochs", type=int, default=None, help="override the profile's epochs per cell")
    p.add_argument("--eval-episodes", type=int, default=None, help="override the profile's test episodes per epoch")
    p.add_argument(
        "--collect-episodes",
        type=int,
        default=None,
        help="override the profile's episodes of online-DQN experience per dataset",
    )
    add_backend_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def command_line(args: argparse.Namespace, out: str) -> str:
    """The command as a user would type it again (for the report)."""
    import shlex

    parts = ["riskmarl", "reproduce", args.experiment]
    if args.quick:
        parts.append("--quick")
    if args.seeds is not None:
        parts += ["--seeds", str(args.seeds)]
    parts += ["--out", out]
    for flag in ("epochs", "eval_episodes", "collect_episodes", "workers", "address"):
        value = getattr(args, flag)
        if value is not None:
            parts += ["--" + flag.replace("_", "-"), str(value)]
    if args.backend != "local":
        parts += ["--backend", args.backend]
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    from riskmarl.experiments.reproduce import reproduce

    out = args.out or ("results/quick" if args.quick else "results/full")
    result = reproduce(
        args.experiment,
        out,
        seeds=args.seeds,
        quick=args.quick,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        epochs=args.epochs,
        eval_episodes=args.eval_episodes,
        collect_episodes=args.collect_episodes,
        progress=not args.no_progress,
        command=command_line(args, out),
    )
    for name, table in result.tables.items():
        print(f"{name}:")
        print(table)
        print()
    if result.failed:
        print(f"{len(result.failed)} cells failed; see the report and DIR/runs/<cell>/error.txt")
    print(f"wall time {result.wall_s:.1f} s")
    print(f"report: {result.report_md} (and {result.report_html.name})")
    return 1 if result.failed else 0
