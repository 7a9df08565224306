"""``riskmarl reproduce EXPERIMENT``: the paper's Figs. 4-8 and Table III (and the risk frontier and the
published-code ablation), with a report."""

from __future__ import annotations

import argparse
import shlex
import textwrap
from collections.abc import Callable

from riskmarl.cli.common import add_config_file
from riskmarl.cli.sweep import add_backend_arguments
from riskmarl.data.online_dqn import OnlineDQNConfig
from riskmarl.experiments.registry import (
    EXPERIMENT_DEFS,
    EXPERIMENTS,
    FRONTIER_EPISODES,
    FRONTIER_EPISODES_FACTOR,
    FRONTIER_MEASURES,
    FULL,
    QUICK,
    Profile,
    Setting,
    frontier_episodes,
)

EXPERIMENTS_HELP = f"""\
experiments (Sec. VI of the paper, and two beyond it; dataset fractions as the paper's, which
--quick scales, see profiles below):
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
            {FRONTIER_EPISODES_FACTOR} x the per-epoch test episodes (at most {FRONTIER_EPISODES}; each profile's
            below) per run and measure, rolled out by each cell after training into its run folder's
            frontier.csv (joined in DIR/frontier/frontier.csv)
  ablation  beyond the paper, the published code's defects: MA-CCQR and MA-CCQR-CVaR on Table III's
            setting and on paper-2uav (16 %, P_risk 300), six learner variants each: the paper's
            equations, quantile_loss=published-code, central_reward=per-agent,
            optimizer_reset_per_batch=true, all three, and riskmarl's clip_observations=true.
            DIR/ablation/ablation.csv (mean and 95 % interval per setting, algorithm and variant), a
            figure, a table, and each switch's effect on average return, CVaR_0.15 and violations
            (difference from the paper's equations)
  all       every one of them (cells that several experiments share run once)
  mpe       beyond the paper and not in all: offline MARL baselines on mpe2's simple_spread (3 agents,
            discrete actions; pip install 'riskmarl[mpe]'): a medium dataset around an online
            independent DQN, then MA-BC, MA-CCQL, MA-QMIX-CQL, MA-CCQR, MA-CCQR-IQN and CFCQL with the
            seeds, and the behaviour policy; DIR/mpe/mpe.csv, mpe.md (mean and 95 % interval of the
            average return and CVaR_0.15, in the env's units) and report.md, on the same backends;
            --collect-episodes sets the online DQN's episodes
"""

OUTPUTS_HELP = """\
Outputs: DIR/<experiment>/ (PNG + PDF figure, CSV + Markdown table), DIR/report.md and
DIR/report.html. Run the command again to resume an interrupted reproduction, or pass
--config DIR/sweep.json (the command it records); --config FILE.toml reads the flags from the
tables [reproduce] and [train] of a file (flags override it; docs/config-files.md).

examples:
  riskmarl reproduce table3 --quick
  riskmarl reproduce frontier --quick --out results/frontier
  riskmarl reproduce all --seeds 5 --out results/full --workers 2
"""


#: What each :class:`Profile` field means in the help's "profiles" section: a function of the
#: profile giving the text (tests/test_cli_rough_edges.py checks that every field has one).
PROFILE_TEXT: dict[str, Callable[[Profile], str]] = {
    "epochs": lambda p: f"{p.epochs} epochs",
    "eval_episodes": lambda p: f"{p.eval_episodes} test episodes after each",
    "seeds": lambda p: f"{p.seeds} training seeds",
    "collect_episodes": lambda p: f"datasets sliced from {p.collect_episodes} episodes of online-DQN experience",
    "epsilon_decay_steps": lambda p: (
        f"whose exploration decays over {p.epsilon_decay_steps:,} steps"
        if p.epsilon_decay_steps is not None
        else f"whose exploration decays over {OnlineDQNConfig().epsilon_decay_steps:,} steps (the DQN's default)"
    ),
    "fraction_scale": lambda p: (
        f"the settings' dataset fractions ({_fraction_examples(p)})"
        if p.fraction_scale == 1.0
        else f"dataset fractions x {p.fraction_scale:g}{_fraction_cap(p)} ({_fraction_examples(p)})"
    ),
    "power_weights": lambda p: f"lambda of Figs. 5 and 8: {', '.join(f'{w:g}' for w in p.power_weights)}",
}


def _pct(fraction: float) -> str:
    return f"{100 * fraction:g} %"


def _fraction_cap(profile: Profile) -> str:
    """``, at most 50 %`` where :meth:`Profile.adapt` caps a scaled fraction (the slice starts at the
    midpoint), else nothing."""
    cap = profile.adapt(Setting("", 1.0, 0.0, 0.0)).fraction
    return f", at most {_pct(cap)} as the slice starts at the midpoint" if cap < profile.fraction_scale else ""


def _fraction_examples(profile: Profile) -> str:
    """The experiments' dataset fractions and what ``profile`` makes of them: ``6 % -> 30 %, 16 % -> 50 %``."""
    fractions = sorted({s.fraction for e in EXPERIMENT_DEFS.values() for s in e.base_settings(profile)})
    if profile.fraction_scale == 1.0:
        return ", ".join(_pct(f) for f in fractions)
    return ", ".join(f"{_pct(f)} -> {_pct(profile.adapt(Setting('', f, 0.0, 0.0)).fraction)}" for f in fractions)


def profile_text(profile: Profile) -> str:
    """One sentence of everything ``profile`` sets (every field but its name, by :data:`PROFILE_TEXT`,
    and the frontier's test episodes that follow from it)."""
    parts = [describe(profile) for describe in PROFILE_TEXT.values()]
    return ", ".join(parts) + f"; the frontier: {frontier_episodes(profile)} test episodes per run and measure"


def _profile_entry(label: str, text: str) -> str:
    """``text`` wrapped under ``label``; a number and its ``%`` stay on one line."""
    wrapped = textwrap.fill(
        text.replace(" %", "\0%"), width=100, initial_indent=f"  {label:<10}", subsequent_indent=" " * 12
    )
    return wrapped.replace("\0%", " %")


def epilog(full: Profile = FULL, quick: Profile = QUICK) -> str:
    """The text after the flags in ``riskmarl reproduce --help``; every number of the profiles
    comes from ``full`` and ``quick``."""
    return (
        EXPERIMENTS_HELP
        + "\nprofiles (--quick: the same code paths, shorter; --epochs, --eval-episodes, --collect-episodes\n"
        + "and --seeds override a profile's value):\n"
        + _profile_entry("full", "the paper's (the default): " + profile_text(full))
        + "\n"
        + _profile_entry("--quick", profile_text(quick))
        + "\n\n"
        + OUTPUTS_HELP
    )


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's figures and Table III, and the risk frontier (figures, tables, report.md / .html)",
        description="Reproduce an experiment of the paper's Sec. VI and write its figure, table and report.",
        epilog=epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "experiment",
        metavar="EXPERIMENT",
        choices=(*EXPERIMENTS, "all", "mpe"),
        help=f"{', '.join(EXPERIMENTS)} or all; mpe (not in all)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help=f"number of training seeds, 0 .. N-1 (default {FULL.seeds}; with --quick {QUICK.seeds})",
    )
    p.add_argument("--out", default=None, help="output folder (default results/quick with --quick, else results/full)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="the small profile (see profiles below; table3 takes about 3 minutes on 2 cores)",
    )
    p.add_argument("--epochs", type=int, default=None, help="override the profile's epochs per cell")
    p.add_argument("--eval-episodes", type=int, default=None, help="override the profile's test episodes per epoch")
    p.add_argument(
        "--collect-episodes",
        type=int,
        default=None,
        help="override the profile's episodes of online-DQN experience per dataset",
    )
    p.add_argument(
        "--protocol",
        choices=("paper", "converged"),
        default="paper",
        help="training protocol of every cell (docs/protocols.md): paper (default: the paper's, the numbers "
        "the reports compare with the paper) or converged (beyond the paper; its epochs unless --epochs is given)",
    )
    add_backend_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    add_config_file(
        p,
        "reproduce",
        {
            "reproduce": (
                "experiment", "seeds", "quick", "out", "collect_episodes", "backend", "workers", "address", "stack",
                "device", "protocol",
            ),
            "train": ("epochs", "eval_episodes"),
        },
    )


def command_line(args: argparse.Namespace, out: str) -> str:
    """The command as a user would type it again (for the report)."""
    parts = ["riskmarl", "reproduce", args.experiment]
    if args.quick:
        parts.append("--quick")
    if args.seeds is not None:
        parts += ["--seeds", str(args.seeds)]
    parts += ["--out", out]
    for flag in ("epochs", "eval_episodes", "collect_episodes", "workers", "address", "device"):
        value = getattr(args, flag)
        if value is not None:
            parts += ["--" + flag.replace("_", "-"), str(value)]
    if args.stack != 1:
        parts += ["--stack", str(args.stack)]
    if args.protocol != "paper":
        parts += ["--protocol", args.protocol]
    if args.backend != "local":
        parts += ["--backend", args.backend]
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    # lazy: import cost: the experiments only for this command
    from riskmarl.experiments.reproduce import reproduce

    out = args.out or ("results/quick" if args.quick else "results/full")
    if args.experiment == "mpe":
        return _run_mpe(args, out)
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
        stack=args.stack,
        device=args.device,
        protocol=args.protocol,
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


def _run_mpe(args: argparse.Namespace, out: str) -> int:
    """``reproduce mpe`` (:func:`riskmarl.experiments.reproduce.reproduce_mpe`): the registry's mpe
    cells as one sweep on ``--backend`` (local or ray, as every other entry)."""
    # lazy: import cost: the experiments only for this command
    from riskmarl.experiments.reproduce import reproduce_mpe

    result = reproduce_mpe(
        out,
        seeds=args.seeds,
        dqn_episodes=args.collect_episodes,
        quick=args.quick,
        workers=args.workers,
        epochs=args.epochs,
        eval_episodes=args.eval_episodes,
        progress=not args.no_progress,
        backend=args.backend,
        address=args.address,
    )
    if result["failed"]:
        print(f"{len(result['failed'])} cells failed; see DIR/mpe/runs/<cell>/error.txt")
    print(f"wall time {result['wall_s']:.1f} s")
    print(f"report: {result['report']} (table {result['markdown']}, rows {result['csv']})")
    return 1 if result["failed"] else 0
