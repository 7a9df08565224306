"""``riskmarl scenario save|show|groundtruth``: a scenario as a human-editable TOML file, and back;
and the exact ground truth of a small one.

``save NAME FILE.toml`` writes the scenario ``NAME`` (a preset or a scenario file), with any
environment overrides given as flags, to ``FILE.toml``: every field of :class:`EnvConfig` with
its documentation as a comment, the devices as ``[x, y]`` cells and the risk region as a
rectangle (or its cells). ``show NAME|FILE`` prints the same text (or ``--json`` the fields).
Every command that takes ``--scenario NAME`` takes ``--scenario FILE.toml`` as well
(:func:`riskmarl.envs.presets.resolve`); ``docs/config-files.md`` describes the format.
``groundtruth NAME`` solves a small scenario exactly by dynamic programming
(:mod:`riskmarl.groundtruth`, ``docs/groundtruth.md``) and prints each objective's optimal policy's
return, violations and risk events (``--json``: the rows of :func:`riskmarl.groundtruth.ground_truth`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from riskmarl.cli.common import SCENARIO_HELP
from riskmarl.configs import add_config_arguments, overrides_from_args
from riskmarl.envs import EnvConfig, resolve
from riskmarl.envs.presets import SCENARIO_SUFFIX, is_scenario_file, preset_and_overrides, scenario_toml
from riskmarl.errors import ConfigError
from riskmarl.groundtruth import DEFAULT_GAMMA, HORIZONS, ground_truth
from riskmarl.io import atomic_write_text, json_text
from riskmarl.validation import check_int, check_seed

OVERRIDES_TITLE = "environment overrides (fields of EnvConfig; default: the value of the scenario NAME)"


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "scenario",
        help="write a scenario to a TOML file to edit (save), print one (show), or solve a small one (groundtruth)",
        description=(
            "Write a scenario (a preset, or a scenario file, with any environment overrides) to a TOML file "
            "that lists every field with its documentation, the devices and the risk region (save), or print "
            "it (show). Edit the file and pass it wherever a scenario is asked for: --scenario FILE.toml, or "
            'name = "FILE.toml" in a config file\'s [scenario] table (see docs/config-files.md).'
        ),
    )
    actions = p.add_subparsers(dest="scenario_command", metavar="ACTION", required=True)

    save = actions.add_parser(
        "save",
        help="write a scenario to a TOML file",
        description=(
            "Write the scenario NAME, with the environment overrides given, to FILE (which must end in .toml). "
            "Each field is written with its documentation as a comment; the risk region as a rectangle "
            "{x = [x_min, x_max], y = [y_min, y_max]} where it is one, otherwise as its cells. An existing FILE "
            "is refused unless --overwrite is given."
        ),
    )
    save.add_argument("name", metavar="NAME", help=f"the scenario: {SCENARIO_HELP}")
    save.add_argument("file", metavar="FILE", type=Path, help="the scenario file to write (FILE.toml)")
    save.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    add_config_arguments(save, EnvConfig, OVERRIDES_TITLE, show_defaults=False)
    save.set_defaults(func=run_save)

    show = actions.add_parser(
        "show",
        help="print a scenario as its TOML file (or as JSON)",
        description=(
            "Print the scenario NAME (a preset or a scenario file), with the environment overrides given, as the "
            "TOML text `riskmarl scenario save` would write, or with --json as one JSON object of its fields."
        ),
    )
    show.add_argument("name", metavar="NAME|FILE", help=f"the scenario: {SCENARIO_HELP}")
    show.add_argument("--json", action="store_true", help="print the fields as JSON (EnvConfig.to_dict) instead")
    add_config_arguments(show, EnvConfig, OVERRIDES_TITLE, show_defaults=False)
    show.set_defaults(func=run_show)

    truth = actions.add_parser(
        "groundtruth",
        help="the exact mean- and CVaR-optimal policies of a small scenario (dynamic programming)",
        description=(
            "Enumerate the reachable states of the scenario NAME (positions x AoI vectors: 1-2 UAVs, a small grid "
            "and aoi_max) and solve each objective exactly: mean (the discounted team reward) and cvar:ALPHA (the "
            "nested, time-consistent CVaR of each step's reward plus the next state's value). Prints each optimal "
            "policy's discounted return, test return / 1000 and its CVaR_0.15, violations (steps with a UAV in the "
            "risk region) and risk events per episode, exact over the env's start distribution; --episodes N adds "
            "the same from N episodes of the real env. See docs/groundtruth.md."
        ),
    )
    truth.add_argument("name", metavar="NAME|FILE", help=f"the scenario: {SCENARIO_HELP}")
    truth.add_argument(
        "--objective",
        action="append",
        default=None,
        metavar="RISK",
        help="an objective, mean or cvar:ALPHA; repeat for several (default: mean and cvar:0.1)",
    )
    truth.add_argument("--gamma", type=float, default=DEFAULT_GAMMA, help=f"discount (default {DEFAULT_GAMMA})")
    truth.add_argument(
        "--horizon",
        choices=HORIZONS,
        default="episode",
        help="episode: backward induction over the episode's steps (a policy per step); infinite: stationary "
        "value iteration (default episode)",
    )
    truth.add_argument(
        "--episodes", type=int, default=0, help="also simulate this many episodes of the real env (default 0: none)"
    )
    truth.add_argument("--seed", type=int, default=0, help="seed of the simulated episodes (default 0)")
    truth.add_argument("--json", action="store_true", help="print the results as one JSON object")
    add_config_arguments(truth, EnvConfig, OVERRIDES_TITLE, show_defaults=False)
    truth.set_defaults(func=run_groundtruth)


def scenario_of(args: argparse.Namespace) -> tuple[EnvConfig, str, str]:
    """The scenario ``args.name`` with the overrides, the preset it starts from, and a title naming
    where it came from (``paper-3uav with risk_penalty = 300``)."""
    overrides: dict[str, Any] = overrides_from_args(args, EnvConfig)
    env = resolve(args.name, **overrides)
    preset = preset_and_overrides(args.name)[0]
    title = args.name if not is_scenario_file(args.name) else f"{args.name} (from the preset {preset})"
    if overrides:
        values = env.to_dict()
        title += " with " + ", ".join(_change(k, values[k]) for k in values if k in overrides)
    return env, preset, title


def _change(key: str, value: Any) -> str:
    """``risk_penalty = 300.0``, or for a list of cells ``devices (14 cells)``."""
    return f"{key} ({len(value)} cells)" if isinstance(value, list) else f"{key} = {json.dumps(value)}"


def run_save(args: argparse.Namespace) -> int:
    target: Path = args.file
    if target.suffix != SCENARIO_SUFFIX:
        raise ConfigError(
            f"FILE: {target} does not end in {SCENARIO_SUFFIX}; allowed: a path such as "
            f"{target.with_suffix(SCENARIO_SUFFIX)} (--scenario knows a file by its suffix)"
        )
    if target.is_dir():
        raise ConfigError(f"FILE: {target} is a folder; allowed: a file path such as {target / 'scenario.toml'}")
    if not target.parent.is_dir():
        raise ConfigError(f"FILE: the folder {target.parent} does not exist; allowed: a file in an existing folder")
    if target.exists() and not args.overwrite:
        raise ConfigError(f"FILE: {target} exists; allowed: a new path, or pass --overwrite")
    env, preset, title = scenario_of(args)
    atomic_write_text(target, scenario_toml(env, preset, title))
    print(
        f"wrote {target}: {title}; {env.n_uavs} UAVs, {env.n_devices} devices, {env.grid_size}x{env.grid_size} grid, "
        f"{len(set(env.risk_cells))} risk cells"
    )
    print(f"edit it, then pass it as --scenario {target} (`riskmarl scenario show {target}` prints it)")
    return 0


def run_show(args: argparse.Namespace) -> int:
    env, preset, title = scenario_of(args)
    if args.json:
        print(json_text(env.to_dict()))
    else:
        print(scenario_toml(env, preset, title), end="")
    return 0


#: The columns of the ground-truth table: key, header, format.
_COLUMNS = (
    ("discounted_return", "discounted return", ".2f"),
    ("return_avg", "test return / 1000", ".4f"),
    ("return_cvar", "CVaR_0.15", ".4f"),
    ("violations_pct", "violations %", ".2f"),
    ("risk_events_per_episode", "risk events / episode", ".3f"),
)


def run_groundtruth(args: argparse.Namespace) -> int:
    check_int("--episodes", args.episodes, 0, 10**6)
    check_seed("--seed", args.seed, max(args.episodes, 1))
    env, _, title = scenario_of(args)
    objectives = tuple(args.objective or ("mean", "cvar:0.1"))
    out = ground_truth(env, objectives, gamma=args.gamma, horizon=args.horizon, episodes=args.episodes, seed=args.seed)
    if args.json:
        print(json_text({"scenario": title, **out}))
        return 0
    print(
        f"ground truth of {title}: {out['states']} states x {out['joint_actions']} joint actions, "
        f"gamma {args.gamma:g}, horizon {args.horizon}; exact over the start distribution (dynamic programming)"
    )
    width = max(len("objective"), *(len(r["objective"]) for r in out["policies"]))
    heads = [h for _, h, _ in _COLUMNS]
    print("  ".join([f"{'objective':<{width}}", *heads]))
    for row in out["policies"]:
        print(_table_row(row["objective"], row, width))
        if "simulated" in row:
            print(_table_row(f"{'simulated':>{width}}", row["simulated"], width))
    if args.episodes:
        print(f"simulated: {args.episodes} episodes of the real env (seed {args.seed}); their CVaR is not estimated")
    return 0


def _table_row(label: str, values: dict[str, Any], width: int) -> str:
    """One line of the table: ``label``, then each column's value (blank where ``values`` lacks it)."""
    cells = [format(values[k], f).rjust(len(h)) if k in values else " " * len(h) for k, h, f in _COLUMNS]
    return "  ".join([label.ljust(width), *cells])
