"""``riskmarl sweep``: train a grid of algorithms x parameters x seeds, here or on Ray."""

from __future__ import annotations

import argparse
import json
import os
import shlex
from typing import Any

from riskmarl.cli.common import SCENARIO_HELP, add_config_file, add_scenario_arguments
from riskmarl.configs import overrides_from_args
from riskmarl.envs import EnvConfig
from riskmarl.envs.presets import preset_and_overrides
from riskmarl.errors import ConfigError

HELP = """\
Each cell (one algorithm, one combination of the --set values, one training seed) is a run folder
DIR/runs/algo=A__KEY=V...__seed=S. Datasets are cached in DIR/datasets/: the online DQN runs once
per distinct (scenario, behaviour, episodes, data seed), and every fraction / start is cut from
that run. The progress bar shows each collection's episodes and, once a cell has finished, the
time left. Run the same command again after a failure or an interruption: finished cells are
skipped, unfinished ones resume from their last checkpoint, and DIR/cells.csv gets one row per cell.
The exit status is 1 if a cell failed (its error is in DIR/runs/<cell>/error.txt).

--set keys: fields of the scenario (EnvConfig, e.g. power_weight, risk_penalty, n_uavs), dataset
parameters (fraction, start, episodes, behaviour, data_seed) or learner fields (e.g. epochs,
eval_episodes, lr, cql_alpha, n_quantiles). The training seed varies per cell (--seeds); the dataset
seed data_seed (default 0) is separate, so several seeds train on one dataset, as in the paper.
The environment flags (e.g. --risk-penalty 300) fix a field for every cell instead; --scenario
takes a preset or a scenario file FILE.toml (whose fields are fixed for every cell too).

--config FILE.toml reads these settings from a file (tables [sweep], [scenario], [train]; flags
override it; docs/config-files.md); --config DIR/sweep.json repeats the sweep recorded in DIR.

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
    p.add_argument("--epochs", type=int, default=None, help="epochs per cell (default: the learner's, 150)")
    p.add_argument(
        "--eval-episodes", type=int, default=None, help="test episodes after every epoch (default: the learner's, 100)"
    )
    add_backend_arguments(p)
    p.add_argument("--summary", action="store_true", help="also aggregate across seeds (as `riskmarl summarize DIR`)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_scenario_arguments(
        p,
        f"the scenario the --set env fields apply to: {SCENARIO_HELP}",
        "environment overrides, fixed for every cell (fields of EnvConfig; default: the --scenario preset's value, "
        "shown: paper-2uav's)",
    )
    p.set_defaults(func=run)
    add_config_file(
        p,
        "sweep",
        {
            "sweep": ("algos", "seeds", "set", "out", "backend", "workers", "address", "stack", "device", "summary"),
            "scenario": (EnvConfig,),
            "train": ("epochs", "eval_episodes"),
        },
    )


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
    p.add_argument(
        "--stack",
        type=int,
        default=1,
        help="train up to K cells that differ only in seed, lr, target_tau, cql_alpha, risk_level or risk as "
        "one batched model (one task, a leading run dimension; each keeps its own run folder and gives the "
        "numbers it gives alone); 1 = one cell per task (default 1)",
    )
    p.add_argument(
        "--device",
        default=None,
        help="where the cells' networks train and act: cpu, cuda, cuda:N or auto (default cpu; the env stays "
        "numpy on the CPU)",
    )


def build_cells(args: argparse.Namespace) -> list[Any]:
    # lazy: import cost: torch only for this command, not for the parser
    from riskmarl.algos import get_algorithm
    from riskmarl.experiments.cell import learner_classes
    from riskmarl.experiments.spec import BEHAVIOUR_ALGO, expand_grid, parse_seeds, parse_set_values, split_set
    from riskmarl.validation import check_int

    algos = [a.strip() for a in args.algos.split(",") if a.strip()]
    if not algos:
        raise ConfigError(f"--algos: {args.algos!r} names no algorithm; allowed: comma-separated presets")
    algos = [a if a == BEHAVIOUR_ALGO else get_algorithm(a).name for a in algos]
    scenario, fixed_env = sweep_scenario(args)
    classes = learner_classes()
    grid = []
    for text in args.sets:
        key, values = split_set(text)
        grid.append(parse_set_values(key, values, classes))
    fixed: dict[str, Any] = {}
    for flag, name in (("epochs", "epochs"), ("eval_episodes", "eval_episodes"), ("device", "device")):
        value = getattr(args, flag)
        if value is not None:
            if flag != "device":
                check_int(f"--{flag.replace('_', '-')}", value, 1)
            if any(field == name for _, field, _ in grid):
                raise ConfigError(f"--{flag.replace('_', '-')}: also given with --set {name}; allowed: one of them")
            fixed[name] = value
    return expand_grid(
        algos, parse_seeds(args.seeds), grid, scenario=scenario, fixed_env=fixed_env, fixed_learner=fixed
    )


def sweep_scenario(args: argparse.Namespace) -> tuple[str, dict[str, Any]]:
    """The preset of the cells and the environment fields fixed for every cell: a scenario file's
    changes to its preset (but the fields swept with --set), then the environment flags (refused
    for a field that --set sweeps)."""
    # lazy: import cost: the experiments only for this command
    from riskmarl.experiments.spec import split_set

    name, fixed = preset_and_overrides(args.scenario)
    swept = {split_set(text)[0].rpartition(".")[2] for text in args.sets}
    fixed = {k: v for k, v in fixed.items() if k not in swept}
    for key, value in overrides_from_args(args, EnvConfig).items():
        if key in swept:
            raise ConfigError(
                f"{key}: fixed for every cell (--{key.replace('_', '-')}) and swept (--set {key}); allowed: one of them"
            )
        fixed[key] = value
    return name, fixed


def command_line(args: argparse.Namespace) -> str:
    """The command as a user would type it again (recorded in DIR/sweep.json)."""
    parts = ["riskmarl", "sweep", "--algos", args.algos, "--seeds", args.seeds]
    for text in args.sets:
        parts += ["--set", text]
    scenario, fixed_env = sweep_scenario(args)
    parts += ["--out", args.out, "--scenario", scenario]
    for key, value in fixed_env.items():
        flag = "--" + key.replace("_", "-")
        if isinstance(value, bool):
            parts.append(flag if value else "--no-" + flag[2:])
        else:
            parts += [flag, json.dumps(value, separators=(",", ":")) if isinstance(value, list) else str(value)]
    for flag in ("epochs", "eval_episodes", "workers", "address", "device"):
        value = getattr(args, flag)
        if value is not None:
            parts += ["--" + flag.replace("_", "-"), str(value)]
    if args.stack != 1:
        parts += ["--stack", str(args.stack)]
    if args.backend != "local":
        parts += ["--backend", args.backend]
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    # lazy: import cost: the experiments only for this command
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
        stack=args.stack,
    )
    done = sum(r["status"] == "done" for r in result.rows)
    print(
        f"{done} of {len(result.rows)} cells done, {len(result.failed)} failed in {result.wall_s:.1f} s; "
        f"table: {result.table_path}"
    )
    if args.summary:
        # lazy: import cost: the experiments only for this command
        from riskmarl.experiments.summary import summarize

        _, text = summarize(args.out, cells=cells)
        print(text)
        print(f"summary: {os.path.join(args.out, 'summary.csv')} and summary.md")
    return 1 if result.failed else 0
