"""``riskmarl dataset info|check``: a dataset's card, and its validation."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from riskmarl.configs import add_config_arguments, overrides_from_args
from riskmarl.data import dataset_card, format_card, load_dataset
from riskmarl.data.dataset import TEXT_LIMIT, printable
from riskmarl.envs import PRESETS, EnvConfig, resolve


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "dataset",
        help="show a dataset's card (info) or validate a dataset file (check)",
        description="Inspect offline dataset files written by `riskmarl collect` (see docs/datasets.md).",
    )
    actions = p.add_subparsers(dest="dataset_command", metavar="ACTION", required=True)

    info = actions.add_parser(
        "info",
        help="print the dataset card",
        description=(
            "Print the card of a dataset: transitions and episodes, the behaviour return in the paper's "
            "units (episode sum of test_reward / 1000: mean, CVaR_0.15, min, max), the violation rate "
            "(share of steps with a UAV in the risk region) and the action coverage (share of the joint "
            "actions that occur). The file is validated first."
        ),
    )
    info.add_argument("file", type=Path, help="dataset file (HDF5)")
    info.add_argument("--json", action="store_true", help="print the card as JSON")
    info.set_defaults(func=run_info)

    check = actions.add_parser(
        "check",
        help="validate a dataset file: print OK or exactly what is wrong (exit status 2)",
        description=(
            "Validate a dataset file: format version, required arrays and metadata, shapes against each "
            "other and the stored environment config (state_dim = 2 I + M, actions in [0, 5 (M + 1))), "
            "no NaN or inf, positions and AoI in range, and the checksums. With --scenario (and any "
            "environment override) also check that the dataset was collected in that environment."
        ),
    )
    check.add_argument("file", type=Path, help="dataset file (HDF5)")
    check.add_argument(
        "--scenario",
        default=None,
        help=f"expected scenario preset; known: {', '.join(PRESETS)} (default: do not compare)",
    )
    add_config_arguments(check, EnvConfig, "expected environment overrides (fields of EnvConfig)")
    check.set_defaults(func=run_check)


def run_info(args: argparse.Namespace) -> int:
    card = dataset_card(load_dataset(args.file))
    if args.json:
        print(json.dumps(_json_ready(card), indent=2, sort_keys=True))
    else:
        print(format_card(card, title=str(args.file)))
    return 0


def run_check(args: argparse.Namespace) -> int:
    overrides = overrides_from_args(args, EnvConfig)
    expected = resolve(args.scenario or "paper-2uav", **overrides) if args.scenario or overrides else None
    ds = load_dataset(args.file, expected_env=expected)
    against = f", matches scenario {args.scenario or 'paper-2uav'}" if expected is not None else ""
    print(f"OK: {printable(args.file, 4096)}: {ds.n_transitions} transitions, sha256 {ds.metadata['sha256']}{against}")
    return 0


#: Lists of the JSON card longer than this are cut (with a note), like strings at TEXT_LIMIT.
LIST_LIMIT = 1000


def _json_ready(value: Any) -> Any:
    """NaN (no complete episode) as null, so that the output is strict JSON; strings longer than
    TEXT_LIMIT and lists longer than LIST_LIMIT (from the file's metadata) cut, with a note of
    their full length. ``json.dumps`` escapes control characters itself."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, str):
        return value if len(value) <= TEXT_LIMIT else f"{value[:TEXT_LIMIT]}... [cut, {len(value)} characters in all]"
    if isinstance(value, dict):
        out = {_json_ready(str(k)): _json_ready(v) for k, v in list(value.items())[:LIST_LIMIT]}
        if len(value) > LIST_LIMIT:
            out["..."] = f"[cut, {len(value)} keys in all]"
        return out
    if isinstance(value, list | tuple):
        items = [_json_ready(v) for v in value[:LIST_LIMIT]]
        return items + ([f"... [cut, {len(value)} items in all]"] if len(value) > LIST_LIMIT else [])
    return value
