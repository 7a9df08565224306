"""``riskmarl collect``: run a behaviour policy and write an offline dataset file, at a path
(``--out``) or under a name in the local registry (``--name``, :mod:`riskmarl.data.registry`).
With ``--env MODULE:CALLABLE`` (and ``--env-kwargs JSON``) the env is a PettingZoo ``ParallelEnv``
(:mod:`riskmarl.envs.pz`, :mod:`riskmarl.data.pz_collect`) instead of the UAV grid world."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from riskmarl.cli.common import DEFAULT_SCENARIO, add_config_file, add_scenario_arguments, scenario_from_args
from riskmarl.configs import add_config_arguments, overrides_from_args
from riskmarl.data import BEHAVIOURS, behaviour_policy_path, collect_dataset, dataset_card, format_card, load_dataset
from riskmarl.data.collect import DEFAULT_EPSILON, MAX_COLLECT_BYTES, POLICY_TIERS, max_collect_episodes
from riskmarl.data.dataset import FORMAT_NAME, is_riskmarl_dataset
from riskmarl.data.online_dqn import OnlineDQNConfig
from riskmarl.data.pz_collect import collect_pz_dataset
from riskmarl.data.registry import dataset_root, parse_name, registered_path
from riskmarl.envs import EnvConfig, get_preset
from riskmarl.envs.pz import MAX_EPISODE_STEPS, EnvSpecError, spec_from_cli
from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.policy import POLICY_FORMAT, read_format_tag
from riskmarl.text import memory_text, printable

DQN_PREFIX = "dqn-"
#: The keys of a config file's [collect] table (docs/config-files.md).
COLLECT_KEYS = (
    "out",
    "name",
    "behaviour",
    "episodes",
    "fraction",
    "start",
    "seed",
    "policy",
    "epsilon",
    "env",
    "env_kwargs",
    "num_envs",
    "updates_per_step",
)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "collect",
        help="collect an offline dataset with a behaviour policy (default: the paper's online DQN)",
        description=(
            "Run a behaviour policy in the grid world and write a slice of its transitions as an HDF5 "
            "dataset (Minari / D4RL array names), then print the dataset's card. The paper's datasets: "
            "--behaviour online-dqn --episodes 300 --fraction 0.16 (or 0.06) --start 0.5. The same seed "
            "gives the same arrays, byte for byte. An existing dataset, or (online-dqn, replay) an existing "
            "behaviour policy file FILE.policy.pt beside it, is refused unless --overwrite is given; the dataset "
            "is written first, the policy second, so a failure leaves neither new file. With --name instead of "
            "--out the dataset is stored in the local registry ($RISKMARL_DATASETS, default ~/.riskmarl/datasets) "
            "and every command that reads a dataset file accepts the name. See docs/datasets.md."
        ),
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=Path, help="dataset file to write (HDF5, e.g. data/d16.h5)")
    where.add_argument(
        "--name",
        help=(
            "store the dataset in the local registry under this name instead: NAMESPACE/NAME-vN, e.g. "
            "paper-3uav/online-dqn-6pct-v0 (see `riskmarl dataset list`)"
        ),
    )
    p.add_argument(
        "--behaviour",
        choices=BEHAVIOURS,
        default="online-dqn",
        help=(
            "behaviour policy: online-dqn (the paper's: independent DQN trained while it acts; its final "
            "networks are saved as FILE.policy.pt), replay (all experience of that run), random (uniform "
            "actions), expert / medium (epsilon-greedy rollouts of --policy), mixed (rollouts of --policy whose "
            "exploration rate is drawn per episode, uniform in [0, --epsilon]: from the policy's own choices to "
            "uniform random ones) (default online-dqn)"
        ),
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=300,
        help=(
            f"episodes the behaviour policy runs (default 300); the run is kept in memory, so at most "
            f"{max_collect_episodes(get_preset('paper-2uav')):,} for paper-2uav ({memory_text(MAX_COLLECT_BYTES)})"
        ),
    )
    p.add_argument(
        "--fraction",
        type=float,
        default=None,
        help="share of all transitions kept, in (0, 1] (default 0.16; replay keeps everything)",
    )
    p.add_argument(
        "--start",
        type=float,
        default=None,
        help="where the kept slice starts, as a share of all transitions, in [0, 1) (default 0.5; replay 0)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of everything (default 0)")
    p.add_argument("--policy", type=Path, default=None, help="policy file rolled out by expert / medium / mixed")
    p.add_argument(
        "--epsilon",
        type=float,
        default=None,
        help=(
            "exploration rate of expert / medium rollouts, the largest per-episode rate of mixed, in [0, 1] (default "
            + ", ".join(f"{k} {v:g}" for k, v in DEFAULT_EPSILON.items())
            + ")"
        ),
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help=(
            "replace --out, and the behaviour policy file beside it (FILE.policy.pt), if they exist; with --name, "
            "replace the dataset registered under that name (and its behaviour policy); only riskmarl's own files "
            "(a riskmarl dataset, a riskmarl policy file: their format tags) are replaced, anything else is refused"
        ),
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--env",
        default=None,
        metavar="MODULE:CALLABLE",
        help=(
            "collect in a PettingZoo ParallelEnv with Discrete actions instead of the UAV grid world, e.g. "
            "mpe2.simple_spread_v4:parallel_env (docs/environments.md); the --scenario flags do not apply; "
            f"each episode must end within {MAX_EPISODE_STEPS:,} steps (longer ones are refused)"
        ),
    )
    p.add_argument(
        "--env-kwargs",
        default=None,
        metavar="JSON",
        help='keyword arguments of --env as a JSON object, e.g. \'{"N": 3, "continuous_actions": false}\'',
    )
    p.add_argument(
        "--num-envs",
        type=int,
        default=None,
        help="with --env: copies of the env stepped together, one forward pass for all (default 16)",
    )
    p.add_argument(
        "--updates-per-step",
        type=int,
        default=None,
        help="with --env, online-dqn / replay: gradient steps per step of the --num-envs copies (default 1)",
    )
    add_scenario_arguments(p)
    add_config_arguments(p, OnlineDQNConfig, "online DQN behaviour policy (online-dqn and replay)", prefix=DQN_PREFIX)
    p.set_defaults(func=run)
    add_config_file(
        p, "collect", {"scenario": (EnvConfig,), "collect": COLLECT_KEYS, "dqn": ((OnlineDQNConfig, DQN_PREFIX),)}
    )


def _target(args: argparse.Namespace) -> tuple[Path, str | None]:
    """The dataset file to write and, for ``--name``, the (validated) name; refuses existing files
    without ``--overwrite``."""
    name: str | None = None
    if args.name is None:
        out: Path = args.out
        if out.is_dir():
            raise ConfigError(f"--out: {out} is a folder; allowed: a file path such as {out / 'dataset.h5'}")
        if out.exists() and not args.overwrite:
            raise ConfigError(f"--out: {out} exists; allowed: a new path, or pass --overwrite")
        flag, other = "--out", "a new --out path"
    else:
        name = str(parse_name(args.name, "--name"))
        out = registered_path(name)
        if out.parent.exists() and not out.parent.is_dir():
            raise ConfigError(
                f"--name: the dataset goes to the folder {out.parent}, which is a file; allowed: another name"
            )
        if out.is_dir():
            raise ConfigError(f"--name: the dataset goes to {out}, which is a folder; allowed: another name")
        if out.exists() and not args.overwrite:
            raise ConfigError(
                f"--name: {name} is already registered ({out}); allowed: a new name or version "
                "(e.g. -v1), or pass --overwrite to replace it"
            )
        flag, other = "--name", "another name"
    if out.exists():
        _refuse_foreign(flag, out, "dataset", other)
    if args.behaviour in ("online-dqn", "replay"):
        policy = behaviour_policy_path(out)
        if policy.is_dir():
            raise ConfigError(f"{flag}: the behaviour policy goes to {policy}, which is a folder; allowed: {other}")
        if policy.exists() and not args.overwrite:
            raise ConfigError(
                f"{flag}: the behaviour policy file {policy} (saved beside the dataset) exists; allowed: {other}, "
                "or pass --overwrite to replace it too"
            )
        if policy.exists():
            _refuse_foreign(flag, policy, "policy file", other)
    return out, name


def _refuse_foreign(flag: str, path: Path, what: str, other: str) -> None:
    """``--overwrite`` replaces only riskmarl's own files: a dataset (its HDF5 format tag) or a
    policy file (its format tag); anything else at ``path`` is refused in one line and kept."""
    if what == "dataset":
        ours, tag = is_riskmarl_dataset(path), FORMAT_NAME
    else:
        try:
            ours = read_format_tag(path, "policy file") == POLICY_FORMAT
        except CheckpointError:
            ours = False
        tag = POLICY_FORMAT
    if not ours:
        raise ConfigError(
            f"{flag}: {printable(path, 400)} exists and is not a riskmarl {what} (no {tag!r} format tag); "
            f"--overwrite replaces only riskmarl's own files; allowed: {other}, or move the file away"
        )


def run(args: argparse.Namespace) -> int:
    if args.env is not None:
        return _run_pz(args)
    if args.env_kwargs is not None:
        raise EnvSpecError("--env-kwargs: only with --env MODULE:CALLABLE (a PettingZoo env)")
    for flag, value in (("--num-envs", args.num_envs), ("--updates-per-step", args.updates_per_step)):
        if value is not None:
            raise ConfigError(f"{flag}: only with --env (a PettingZoo env); the UAV env batches its own rollouts")
    env = scenario_from_args(args)
    out, name = _target(args)
    path = collect_dataset(env, out, **_collect_arguments(args, _behaviour_options(args, pettingzoo=False)))
    _report(args, path, name, load_dataset(path), "MA-DQN online")
    return 0


def _run_pz(args: argparse.Namespace) -> int:
    """``collect --env``: the behaviours of :mod:`riskmarl.data.pz_collect` in a PettingZoo env."""
    if args.scenario != DEFAULT_SCENARIO or overrides_from_args(args, EnvConfig):
        raise ConfigError("--scenario/environment overrides: only for the UAV env; found them with --env")
    spec = spec_from_cli(args.env, args.env_kwargs)
    out, name = _target(args)
    path = collect_pz_dataset(spec, out, **_collect_arguments(args, _behaviour_options(args, pettingzoo=True)))
    _report(args, path, name, load_dataset(path, expected_env=spec), "independent DQN, online")
    return 0


def _behaviour_options(args: argparse.Namespace, pettingzoo: bool) -> dict[str, Any]:
    """The behaviour's own options from the flags; a flag of another behaviour is refused (one line).
    ``pettingzoo``: also ``--num-envs`` and (online-dqn, replay) ``--updates-per-step``."""
    options: dict[str, Any] = {}
    if pettingzoo and args.num_envs is not None:
        options["num_envs"] = args.num_envs
    dqn = overrides_from_args(args, OnlineDQNConfig, prefix=DQN_PREFIX)
    updates = args.updates_per_step if pettingzoo else None
    if args.behaviour in ("online-dqn", "replay"):
        options.update(dqn)
        if updates is not None:
            options["updates_per_step"] = updates
    elif dqn or updates is not None:
        flags = f"--{DQN_PREFIX}*" + ("/--updates-per-step" if pettingzoo else "")
        raise ConfigError(f"{flags}: only for online-dqn and replay, found them with {args.behaviour}")
    if args.behaviour in POLICY_TIERS:
        if args.policy is None:
            raise ConfigError(f"--policy: missing; --behaviour {args.behaviour} rolls out a policy file")
        options["policy"] = args.policy
        if args.epsilon is not None:
            options["epsilon"] = args.epsilon
    elif args.policy is not None or args.epsilon is not None:
        raise ConfigError(f"--policy/--epsilon: only for expert, medium and mixed, found them with {args.behaviour}")
    return options


def _collect_arguments(args: argparse.Namespace, options: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments common to both collectors, and the behaviour's ``options``."""
    return {
        "behaviour": args.behaviour,
        "fraction": args.fraction,
        "start": args.start,
        "episodes": args.episodes,
        "seed": args.seed,
        "progress": not args.no_progress,
        **options,
    }


def _report(args: argparse.Namespace, path: Path, name: str | None, dataset: Any, dqn_label: str) -> None:
    """Print the dataset's card, where the behaviour policy went and the registered name; a named
    dataset of a behaviour that saves no policy drops the policy file of the entry it replaced."""
    policy_path = behaviour_policy_path(path)
    if name is not None and args.behaviour not in ("online-dqn", "replay"):
        policy_path.unlink(missing_ok=True)  # a replaced entry's policy belongs to its old data
    print(format_card(dataset_card(dataset), title=f"wrote {path}"))
    if args.behaviour in ("online-dqn", "replay"):
        print(f"behaviour policy ({dqn_label}): {policy_path}")
    if name is not None:
        print(f"registered as {name} (in {dataset_root()}); use the name wherever a dataset file is expected")
