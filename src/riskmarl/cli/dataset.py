"""``riskmarl dataset info|check|import|list``: a dataset's card, its validation, the import of the
published code's CSV datasets, and the list of the named datasets (or of a sweep's dataset cache)."""

from __future__ import annotations

import argparse
import json
import math
import textwrap
from pathlib import Path
from typing import Any

from riskmarl.configs import add_config_arguments, overrides_from_args
from riskmarl.data import dataset_card, format_card, import_published_csv, load_dataset, save_dataset
from riskmarl.data.catalog import list_cache, list_datasets
from riskmarl.data.published import IMPORT_FORMATS, PUBLISHED_CODE, REWARD_RTOL
from riskmarl.data.registry import (
    CACHE_RECORD,
    ROOT_ENV,
    cache_folder,
    dataset_root,
    flatten,
)
from riskmarl.envs import PRESETS, EnvConfig, resolve
from riskmarl.envs.pz import spec_from_cli
from riskmarl.errors import ConfigError
from riskmarl.io import json_text
from riskmarl.text import TEXT_LIMIT, memory_text, printable


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "dataset",
        help=(
            "show a dataset's card (info), validate a dataset file (check), import a published-code CSV (import), "
            "list the named datasets or a sweep's dataset cache (list)"
        ),
        description=(
            "Inspect offline dataset files written by `riskmarl collect` or `riskmarl dataset import`, import "
            "the published code's CSV datasets, and list the named datasets (see docs/datasets.md). FILE may be "
            "a registered name (NAMESPACE/NAME-vN) wherever a dataset file is read."
        ),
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
    info.add_argument("file", type=Path, help="dataset file (HDF5) or registered name")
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
    check.add_argument("file", type=Path, help="dataset file (HDF5) or registered name")
    check.add_argument(
        "--env",
        default=None,
        metavar="MODULE:CALLABLE",
        help=(
            "expected PettingZoo env of a PettingZoo dataset, e.g. mpe2.simple_spread_v4:parallel_env: the "
            "dataset must come from it, with the same --env-kwargs and package version"
        ),
    )
    check.add_argument("--env-kwargs", default=None, metavar="JSON", help="keyword arguments of --env (JSON object)")
    check.add_argument(
        "--scenario",
        default=None,
        help=(
            f"expected scenario: a preset ({', '.join(PRESETS)}) or a scenario file FILE.toml (default: do not "
            "compare; with environment overrides only: paper-2uav)"
        ),
    )
    add_config_arguments(
        check,
        EnvConfig,
        "expected environment overrides (fields of EnvConfig; default: the --scenario preset's value)",
        show_defaults=False,
    )
    check.set_defaults(func=run_check)

    imp = actions.add_parser(
        "import",
        help="turn a published-code CSV dataset into a checked riskmarl dataset",
        description=(
            f"Read an offline dataset in the CSV format of the {PUBLISHED_CODE} and write it as a riskmarl "
            "dataset. Every row is checked against the model of --scenario (with the environment overrides, "
            "e.g. --risk-penalty 300): the next state must follow from the state and the joint action, the reward "
            "must be -mean AoI - lambda sum P - k P_risk for an integer k between 0 and the number of UAVs in the "
            f"risk region (within {REWARD_RTOL:g} * max(1, |reward|)), and the episodes must agree with done. The "
            "first row that disagrees is named in one line (exit status 2). The infos (test_reward, mean_aoi, "
            "powers, penalty, risk flags) are computed from the model; the inferred risk events, the source file "
            "and its SHA-256 go into the metadata. An existing --out is refused unless --overwrite is given."
        ),
    )
    imp.add_argument("file", type=Path, help="the CSV file to import")
    imp.add_argument(
        "--format",
        dest="import_format",
        required=True,
        choices=IMPORT_FORMATS,
        help="the file's format: published-csv (the published code's pandas CSV: index, state, actions, reward, "
        "next state, done)",
    )
    imp.add_argument(
        "--scenario",
        required=True,
        help=f"the scenario the file was produced in: a preset ({', '.join(PRESETS)}) or a scenario file "
        "FILE.toml (the published 2-UAV datasets: paper-2uav with their --risk-penalty)",
    )
    imp.add_argument("--out", required=True, type=Path, help="dataset file to write (HDF5, e.g. data/pub.h5)")
    imp.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    add_config_arguments(
        imp,
        EnvConfig,
        "environment overrides (fields of EnvConfig; default: the --scenario preset's value)",
        show_defaults=False,
    )
    imp.set_defaults(func=run_import)

    lst = actions.add_parser(
        "list",
        help="list the named datasets (or, with --cache, a sweep's dataset cache) with their card summaries",
        description=(
            "List the datasets registered by `riskmarl collect --name` in the local registry ($RISKMARL_DATASETS, "
            "default ~/.riskmarl/datasets), one line each: name, scenario, behaviour (and slice: fraction from "
            "start), transitions, complete episodes, the behaviour's test return / 1000 (mean and CVaR_0.15) and "
            "the size on disk. With --cache DIR, list the hash-named entries of the dataset cache of a sweep or "
            "reproduce output folder DIR (or of DIR/datasets itself) instead: each entry's hash, the parameters "
            "its key.json records and the same summary."
        ),
    )
    lst.add_argument(
        "--cache",
        type=Path,
        default=None,
        metavar="DIR",
        help="list this sweep / reproduce output folder's dataset cache (DIR/datasets/<hash>/) instead",
    )
    lst.add_argument("--json", action="store_true", help="print the list as JSON")
    lst.set_defaults(func=run_list)


def run_info(args: argparse.Namespace) -> int:
    card = dataset_card(load_dataset(args.file))
    if args.json:
        print(json_text(_json_ready(card), sort_keys=True))
    else:
        print(format_card(card, title=str(args.file)))
    return 0


def run_check(args: argparse.Namespace) -> int:
    overrides = overrides_from_args(args, EnvConfig)
    if args.env is not None:
        if args.scenario or overrides:
            raise ConfigError("--env: either --env (a PettingZoo env) or --scenario (the UAV env), not both")
        spec = spec_from_cli(args.env, args.env_kwargs)
        ds = load_dataset(args.file, expected_env=spec)
        print(
            f"OK: {printable(args.file, 4096)}: {ds.n_transitions} transitions, sha256 {ds.metadata['sha256']}, "
            f"matches env {printable(spec.text(), 400)}"
        )
        return 0
    if args.env_kwargs is not None:
        raise ConfigError("--env-kwargs: only with --env MODULE:CALLABLE (a PettingZoo env)")
    expected = resolve(args.scenario or "paper-2uav", **overrides) if args.scenario or overrides else None
    ds = load_dataset(args.file, expected_env=expected)
    against = f", matches scenario {args.scenario or 'paper-2uav'}" if expected is not None else ""
    print(f"OK: {printable(args.file, 4096)}: {ds.n_transitions} transitions, sha256 {ds.metadata['sha256']}{against}")
    return 0


def run_import(args: argparse.Namespace) -> int:
    out: Path = args.out
    if out.is_dir():
        raise ConfigError(f"--out: {out} is a folder; allowed: a file path such as {out / 'dataset.h5'}")
    if out.exists() and not args.overwrite:
        raise ConfigError(f"--out: {out} exists; allowed: a new path, or pass --overwrite")
    if out.exists() and args.file.exists() and out.resolve() == args.file.resolve():
        raise ConfigError(f"--out: {out} is the file being imported; allowed: another path")
    overrides = overrides_from_args(args, EnvConfig)
    ds = import_published_csv(args.file, args.scenario, fmt=args.import_format, **overrides)
    path = save_dataset(ds, out)
    src = ds.metadata["source"]
    inferred = src["inferred"]
    print(format_card(dataset_card(load_dataset(path)), title=f"wrote {path}"))
    print(
        f"imported {src['rows']} rows (CSV rows {src['index'][0]} .. {src['index'][1]}) of "
        f"{printable(args.file, 4096)}: "
        f"every next state and reward agree with scenario {printable(args.scenario)}"
        + (f" ({' '.join(_flag(k, v) for k, v in src['overrides'].items())})" if src["overrides"] else "")
        + f"; inferred {inferred['risk_events']} risk events in {inferred['rows_with_risk_events']} rows"
    )
    return 0


#: Columns of `dataset list` after the first: (header, key of the summary).
_COLUMNS: tuple[tuple[str, str], ...] = (
    ("SCENARIO", "scenario"),
    ("BEHAVIOUR", "behaviour"),
    ("TRANSITIONS", "transitions"),
    ("EPISODES", "episodes"),
    ("RETURN", "return_mean"),
    ("CVaR_0.15", "return_cvar"),
    ("SIZE", "size_bytes"),
)


def _cell(key: str, summary: dict[str, Any]) -> str:
    value = summary.get(key)
    if key == "size_bytes":
        return memory_text(value or 0)
    if key in ("return_mean", "return_cvar"):
        return "n/a" if value is None or not math.isfinite(value) else f"{value:.4f}"
    return printable(value, 60)


def _table(first: str, entries: list[dict[str, Any]], key: str) -> list[str]:
    """One aligned line per entry: ``first`` column (``entries[i][key]``), then :data:`_COLUMNS`;
    an entry that did not load shows its error instead."""
    rows = []
    for entry in entries:
        head = printable(entry[key], 120)
        if "error" in entry:
            rows.append([head, f"invalid: {printable(entry['error'], 400)}"])
        else:
            rows.append([head, *(_cell(k, entry) for _, k in _COLUMNS)])
    header = [first, *(h for h, _ in _COLUMNS)]
    full = [r for r in rows if len(r) == len(header)]
    widths = [max(len(r[i]) for r in [header, *full]) for i in range(len(header))]
    numeric = {i + 1 for i, (_, k) in enumerate(_COLUMNS) if k not in ("scenario", "behaviour")}

    def line(cells: list[str]) -> str:
        if len(cells) != len(header):
            return f"{cells[0]:<{widths[0]}}  {cells[1]}"
        return "  ".join(
            c.rjust(w) if i in numeric else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    return [line(header), *(line(r) for r in rows)]


def run_list(args: argparse.Namespace) -> int:
    if args.cache is not None:
        return _list_cache(args)
    root = dataset_root()
    entries = list_datasets(root)
    if args.json:
        print(json_text(_json_ready({"root": str(root), "datasets": entries}), sort_keys=True))
        return 0
    if not entries:
        print(
            f"no datasets registered in {printable(root, 4096)} (set by ${ROOT_ENV}); register one with "
            "`riskmarl collect --name NAMESPACE/NAME-vN ...`"
        )
        return 0
    print(f"{len(entries)} dataset{'s' if len(entries) != 1 else ''} in {printable(root, 4096)}:")
    print("\n".join(_table("NAME", entries, "name")))
    print("RETURN, CVaR_0.15: the behaviour's test return / 1000 over the complete episodes")
    return 0


def _list_cache(args: argparse.Namespace) -> int:
    entries = list_cache(args.cache)
    folder = cache_folder(args.cache)
    if args.json:
        print(json_text(_json_ready({"cache": str(folder), "entries": entries}), sort_keys=True))
        return 0
    if not entries:
        print(f"no cache entries in {printable(folder, 4096)} (no <hash>/{CACHE_RECORD})")
        return 0
    params = [flatten(e["record"]) if e.get("record") is not None else {} for e in entries]
    shared = {k: v for k, v in params[0].items() if all(k in p and p[k] == v for p in params[1:])}
    if len(entries) == 1:
        shared = {}
    print(f"{len(entries)} cache entr{'ies' if len(entries) != 1 else 'y'} in {printable(folder, 4096)}:")
    print("\n".join(_table("HASH", entries, "hash")))
    if shared:
        print(f"parameters ({CACHE_RECORD}) shared by all {len(entries)} entries:")
        print(_wrapped(shared))
    for entry, own in zip(entries, params, strict=True):
        rest = {k: v for k, v in own.items() if k not in shared}
        label = "parameters" if not shared else "other parameters"
        print(f"{printable(entry['hash'], 120)} {label} ({CACHE_RECORD}):")
        print(_wrapped(rest) if rest else "    (none)")
    print("RETURN, CVaR_0.15: the behaviour's test return / 1000 over the complete episodes")
    return 0


def _wrapped(params: dict[str, Any]) -> str:
    """``key=value`` pairs (values as JSON), wrapped at 100 columns, indented by four spaces."""
    items = [printable(f"{k}={json.dumps(_json_ready(v), separators=(',', ':'))}", 400) for k, v in params.items()]
    return textwrap.fill(
        "  ".join(items),
        width=100,
        initial_indent="    ",
        subsequent_indent="    ",
        break_long_words=False,
        break_on_hyphens=False,
    )


def _flag(name: str, value: Any) -> str:
    shown = f"{value:g}" if isinstance(value, float) else json.dumps(value)
    return printable(f"--{name.replace('_', '-')} {shown}")


#: Lists of the JSON card longer than this are cut (with a note), like strings at TEXT_LIMIT.
LIST_LIMIT = 1000


def _json_ready(value: Any) -> Any:
    """Strings longer than TEXT_LIMIT and lists longer than LIST_LIMIT (from the file's metadata)
    cut, with a note of their full length (NaN becomes null in :func:`riskmarl.io.json_text`).
    ``json.dumps`` escapes control characters itself."""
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
