"""``riskmarl sweep``: train a grid of algorithms x parameters x seeds, here or on Ray."""

from __future__ import annotations

import argparse
import os
from typing import Any

from riskmarl.errors import ConfigError

HELP = """\
Each cell (one algorithm, one combination of the --set values, one training seed) is a run folder
DIR/runs/algo=A__KEY=V...__seed=S. Datasets are collected once per distinct (scenario, collection
parameters, data seed) into DIR/datasets/. Run the same command again after a failure or an
interruption: finished cells are skipped, unfinished ones resume from their last checkpoint, and
DIR/cells.csv gets one row per cell. The exit status is 1 if a cell failed (its error is in
DIR/runs/<cell>/error.txt).

--set keys: fields of the scenario (EnvConfig, e.g. power_weight, risk_penalty, n_uavs), dataset
parameters (fraction, start, episodes, behaviour, data_seed) or learner fields (e.g. epochs,
eval_episodes, lr, cql_alpha, n_quantiles). The training seed varies per cell (--seeds); the dataset
seed data_seed (default 0) is separate, so several seeds train on one dataset, as in the paper.

example:
  riskmarl sweep --algos ma-ccqr,ma-ccqr-cvar --seeds 0-4 --set power_weight=100,500,1000 \\
      --set fraction=0.06,0.16 --out results/sweep --summary
"""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "sweep",
        help="train a grid of algorithms x parameters x seeds (local process pool or Ray), resumably",
        description="Train a grid of algorithms x parameters x seeds and tabulate the final test metrics.",
        epilog=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--algos",
        required=True,
        help="comma-separated algorithm presets, e.g. ma-ccqr,ma-ccqr-cvar "
        "(online-dqn evaluates the dataset's behaviour policy instead of training)",
    )
    p.add_argument("--seeds", default="0", help="training seeds: a range 0-4, a list 0,1,2 or one seed (default 0)")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="a swept parameter and its values (repeatable; JSON values separated by ';')",
    )
    p.add_argument("--out", required=True, help="sweep folder (created; reused to resume)")
    p.add_argument(
        "--scenario", default="paper-2uav", help="scenario preset the --set env fields apply to (default paper-2uav)"
    )
    p.add_argument("--epochs", type=int, default=None, help="epochs per cell (default: the learner's, 150)")
    p.add_argument(
        "--eval-episodes", type=int, default=None, help="test episodes after every epoch (default: the learner's, 100)"
    )
    add_backend_arguments(p)
    p.add_argument("--summary", action="store_true", help="also aggregate across seeds (as `riskmarl summarize DIR`)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def add_backend_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--backend",
        default="local",
        choices=("local", "ray"),
        help="local: a process pool on this machine; ray: Ray tasks (pip install riskmarl[ray]) (default local)",
    )
    p.add_argument(
        "--workers", type=int, default=None, help=f"cells run at once (default: the number of cores, {os.cpu_count()})"
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (with --backend ray; default: start a local Ray for the sweep)",
    )


def build_cells(args: argparse.Namespace) -> list[Any]:
    from riskmarl.algos import get_algorithm
    from riskmarl.envs import get_preset
    from riskmarl.experiments.cell import learner_classes
    from riskmarl.experiments.spec import BEHAVIOUR_ALGO, expand_grid, parse_seeds, parse_set_values, split_set
    from riskmarl.validation import check_int

    algos = [a.strip() for a in args.algos.split(",") if a.strip()]
    if not algos:
        raise ConfigError(f"--algos: {args.algos!r} names no algorithm; allowed: comma-separated presets")
    algos = [a if a == BEHAVIOUR_ALGO else get_algorithm(a).name for a in algos]
    get_preset(args.scenario)
    classes = learner_classes()
    grid = []
    for text in args.sets:
        key, values = split_set(text)
        grid.append(parse_set_values(key, values, classes))
    fixed: dict[str, Any] = {}
    for flag, name in (("epochs", "epochs"), ("eval_episodes", "eval_episodes")):
        value = getattr(args, flag)
        if value is not None:
            check_int(f"--{flag.replace('_', '-')}", value, 1)
            if any(field == name for _, field, _ in grid):
                raise ConfigError(f"--{flag.replace('_', '-')}: also given with --set {name}; allowed: one of them")
            fixed[name] = value
    return expand_grid(algos, parse_seeds(args.seeds), grid, scenario=args.scenario, fixed_learner=fixed)


def command_line(args: argparse.Namespace) -> str:
    """The command as a user would type it again (recorded in DIR/sweep.json)."""
    import shlex

    parts = ["riskmarl", "sweep", "--algos", args.algos, "--seeds", args.seeds]
    for text in args.sets:
        parts += ["--set", text]
    parts += ["--out", args.out, "--scenario", args.scenario]
    for flag in ("epochs", "eval_episodes", "workers", "address"):
        value = getattr(args, flag)
        if value is not None:
            parts += ["--" + flag.replace("_", "-"), str(value)]
    if args.backend != "local":
        parts += ["--backend", args.backend]
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    from riskmarl.experiments.sweep import run_sweep

    cells = build_cells(args)
    command = command_line(args)
    result = run_sweep(
        cells,
        args.out,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        progress=not args.no_progress,
        command=command,
    )
    done = sum(r["status"] == "done" for r in result.rows)
    print(
        f"{done} of {len(result.rows)} cells done, {len(result.failed)} failed in {result.wall_s:.1f} s; "
        f"table: {result.table_path}"
    )
    if args.summary:
        from riskmarl.experiments.summary import summarize

        _, text = summarize(args.out, cells=cells)
        print(text)
        print(f"summary: {os.path.join(args.out, 'summary.csv')} and summary.md")
    return 1 if result.failed else 0
