"""``riskmarl sweep``: train a grid of algorithms x parameters x seeds, here or on Ray."""

from __future__ import annotations

import argparse
import json
import os
import shlex
from pathlib import Path
from typing import Any

from riskmarl.cli.common import DEFAULT_SCENARIO, SCENARIO_HELP, add_config_file, add_scenario_arguments
from riskmarl.cli.owned import check_sweep_outputs
from riskmarl.cli.trust import TRUST_HELP, trust_stored_env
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

--env MODULE:CALLABLE (with --env-kwargs JSON) runs every cell in a PettingZoo ParallelEnv instead of
a UAV scenario (e.g. mpe2.simple_spread_v4:parallel_env): its datasets are collected by the PettingZoo
collector (`riskmarl collect --env`), and --set takes dataset and learner keys. --dataset FILE|NAME
trains every cell on a given dataset (a file or a registered name) instead of collecting one; the
dataset's env (UAV scenario or PettingZoo env) is the cells' env, and --set takes learner keys only.
Returns are reported in the env's own units (the UAV world's divided by 1000, as in the paper).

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
    p.add_argument(
        "--env",
        default=None,
        metavar="MODULE:CALLABLE",
        help="a PettingZoo ParallelEnv with discrete actions instead of the UAV scenario, e.g. "
        "mpe2.simple_spread_v4:parallel_env (docs/environments.md); with --dataset: the dataset's env, named by "
        "you (checked against the file's before it is imported)",
    )
    p.add_argument(
        "--env-kwargs",
        default=None,
        metavar="JSON",
        help="keyword arguments of --env as a JSON object, e.g. '{\"N\": 2, \"continuous_actions\": false}'",
    )
    p.add_argument(
        "--dataset",
        default=None,
        metavar="FILE|NAME",
        help="train every cell on this dataset (a file or a registered name) instead of collecting one; "
        "its env is the cells' env (a PettingZoo dataset's env is imported only when named with --env or "
        "--trust-env)",
    )
    p.add_argument("--trust-env", action="store_true", help=TRUST_HELP)
    p.add_argument("--epochs", type=int, default=None, help="epochs per cell (default: the learner's, 150)")
    p.add_argument(
        "--protocol",
        choices=("paper", "converged"),
        default=None,
        help="training protocol of every cell (docs/protocols.md): paper (default: the presets as they are) or "
        "converged (rewards scaled in the loss, hard target copies, more gradient steps; --epochs and --set "
        "learner fields win)",
    )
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
    where = sweep_env(args)
    scenario, fixed_env = sweep_scenario(args) if not where else (DEFAULT_SCENARIO, {})
    classes = learner_classes()
    grid = []
    for text in args.sets:
        key, values = split_set(text)
        grid.append(parse_set_values(key, values, classes))
    _refuse_sets(args, grid)
    fixed: dict[str, Any] = {}
    for flag, name in (
        ("epochs", "epochs"), ("eval_episodes", "eval_episodes"), ("device", "device"), ("protocol", "protocol")
    ):
        value = getattr(args, flag, None)
        if value is not None:
            if flag in ("epochs", "eval_episodes"):
                check_int(f"--{flag.replace('_', '-')}", value, 1)
            if any(field == name for _, field, _ in grid):
                raise ConfigError(f"--{flag.replace('_', '-')}: also given with --set {name}; allowed: one of them")
            fixed[name] = value
    return expand_grid(
        algos, parse_seeds(args.seeds), grid, scenario=scenario, fixed_env=fixed_env, fixed_learner=fixed, **where
    )


def sweep_env(args: argparse.Namespace) -> dict[str, Any]:
    """The cells' env when it is not a UAV scenario: ``{"pz_env": EnvRef.to_dict()}`` of ``--env``
    (probed, so a bad env is refused before any work), ``{"dataset": path}`` of ``--dataset``, or
    ``{}``. Refuses, in one line, the flags that contradict it: --env with --dataset, and a
    --scenario or environment override that is not the dataset's env (or, with --env, any)."""
    # lazy: import cost: gymnasium and PettingZoo only where an env is built
    from riskmarl.envs import resolve
    from riskmarl.envs.pz import EnvRef

    env_text, kwargs, dataset = getattr(args, "env", None), getattr(args, "env_kwargs", None), args_dataset(args)
    if kwargs is not None and env_text is None:
        raise ConfigError("--env-kwargs: only with --env MODULE:CALLABLE (a PettingZoo env)")
    if env_text is None and dataset is None:
        return {}
    overrides = overrides_from_args(args, EnvConfig)
    scenario_given = args.scenario != DEFAULT_SCENARIO
    if dataset is None and env_text is not None:
        if scenario_given or overrides:
            found = ", ".join(["--scenario"] * scenario_given + ["--" + k.replace("_", "-") for k in overrides])
            raise ConfigError(f"{found}: flags of the UAV scenario; found them with --env (a PettingZoo env)")
        ref = EnvRef.parse(env_text, kwargs)
        # lazy: import cost: gymnasium and PettingZoo only where an env is built
        from riskmarl.envs.pz import probe_env

        probe_env(ref)
        return {"pz_env": ref.to_dict()}
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data.registry import resolve_dataset
    from riskmarl.envs.meta import env_meta
    from riskmarl.experiments.spec import dataset_env

    assert dataset is not None

    path = str(resolve_dataset(dataset).absolute())
    env = dataset_env(path)
    if env_text is not None and isinstance(env, EnvConfig):
        raise ConfigError("--env: the cells' env is the --dataset's own; allowed: --env or --dataset, not both")
    # the dataset's env is imported (by the workers too) only when the user named it: --env or --trust-env
    trust_stored_env(args, None if isinstance(env, EnvConfig) else env, dataset)
    if scenario_given or overrides:
        given = resolve(args.scenario, **overrides)
        if not isinstance(env, EnvConfig) or given.to_dict() != env.to_dict():
            flags = ", ".join(["--scenario"] * scenario_given + ["--" + k.replace("_", "-") for k in overrides])
            raise ConfigError(
                f"{flags}: not the env of --dataset {dataset} ({env_meta(env).name}); the dataset fixes the cells' "
                "env: leave them out"
            )
    return {"dataset": path}


def args_dataset(args: argparse.Namespace) -> str | None:
    value = getattr(args, "dataset", None)
    return None if value is None else str(value)


def _refuse_sets(args: argparse.Namespace, grid: list[tuple[str, str, list[Any]]]) -> None:
    """--set keys that contradict --env / --dataset: scenario fields (the env is not a UAV scenario
    of its own) and, with --dataset, dataset parameters (the dataset is given as it is)."""
    env_text, dataset = getattr(args, "env", None), args_dataset(args)
    if env_text is None and dataset is None:
        return
    for group, name, _ in grid:
        if group == "env":
            whose = "--env (a PettingZoo env)" if env_text is not None else f"--dataset {dataset} (its env is fixed)"
            raise ConfigError(f"--set {name}: a field of the UAV scenario; found it with {whose}")
        if group == "data" and dataset is not None:
            raise ConfigError(
                f"--set {name}: a dataset parameter; --dataset {dataset} trains on the given dataset as it is "
                "(no dataset-size or collection sweep); allowed: learner keys"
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
    parts += ["--out", args.out]
    env_text, dataset = getattr(args, "env", None), args_dataset(args)
    if env_text is not None:
        parts += ["--env", env_text] + (["--env-kwargs", args.env_kwargs] if args.env_kwargs is not None else [])
    if dataset is not None:
        parts += ["--dataset", dataset]
    scenario, fixed_env = sweep_scenario(args) if env_text is None and dataset is None else ("", {})
    if scenario:
        parts += ["--scenario", scenario]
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
    check_sweep_outputs(Path(args.out))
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
