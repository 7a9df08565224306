"""Flags and helpers shared by several sub-commands, among them the config files (``--config``).

**Config files.** :func:`add_config_file` gives a sub-command a ``--config FILE`` flag: a TOML
file whose tables (``[scenario]``, ``[learner]``, ``[train]``, ``[collect]``, ``[dqn]``,
``[sweep]``, ``[reproduce]``, as the command takes them) set the command's flags. A flag given on
the command line wins over the file, the file over the defaults. ``riskmarl train`` also reads a
run folder's ``config.json`` and ``riskmarl sweep`` / ``riskmarl reproduce`` the ``sweep.json`` of
an output folder (the command it records). ``docs/config-files.md`` describes the format.

How the precedence is kept: the parser of the sub-command parses its arguments a first time with
every default removed, which gives exactly the flags that were typed (abbreviations and ``--flag=V``
included) and the ``--config`` file; then it parses them as usual and sets each file value whose
flag was not typed. A value of the wrong type, an unknown key and a key of another command are one
line naming the file, the table and the key (exit status 2); a value that a config refuses later
(e.g. ``epochs = 0``) is named with its file and table as well.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import shlex
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from riskmarl.configs import add_config_arguments, check_value, overrides_from_args, read_config_file
from riskmarl.envs import PRESETS, EnvConfig, resolve
from riskmarl.envs.presets import (
    DEFAULT_PRESET,
    NAME_KEY,
    RECTANGLES_KEY,
    SCENARIO_TABLE,
    TRADEOFF_PRESETS,
    scenario_table,
)
from riskmarl.errors import ConfigError, RiskmarlError
from riskmarl.text import printable

#: The default of ``--scenario``; the environment flags' help shows this preset's values.
DEFAULT_SCENARIO = DEFAULT_PRESET

#: What ``--scenario`` takes, for its help.
SCENARIO_HELP = (
    f"a preset ({', '.join(PRESETS)}; the trade-off scenarios {', '.join(TRADEOFF_PRESETS)}) or a scenario file "
    "FILE.toml (`riskmarl scenario save` writes one)"
)


def add_scenario_arguments(
    parser: argparse.ArgumentParser, scenario_help: str | None = None, overrides_title: str | None = None
) -> None:
    """``--scenario NAME|FILE.toml`` plus one flag per :class:`EnvConfig` field (environment overrides)."""
    parser.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        metavar="NAME|FILE.toml",
        help=f"{scenario_help or 'scenario: ' + SCENARIO_HELP} (default {DEFAULT_SCENARIO})",
    )
    add_config_arguments(
        parser,
        EnvConfig,
        overrides_title
        or (
            "environment overrides (fields of EnvConfig; default: the --scenario preset's value, shown: "
            f"{DEFAULT_SCENARIO}'s)"
        ),
    )


def scenario_from_args(args: argparse.Namespace) -> EnvConfig:
    """The scenario of ``--scenario`` (a preset or a scenario file) with the environment overrides."""
    overrides: dict[str, Any] = overrides_from_args(args, EnvConfig)
    return resolve(args.scenario, **overrides)


def override_report(overrides: Mapping[str, Any], base: Any, base_key: str) -> dict[str, dict[str, Any]]:
    """Each override with the value it replaces: ``{field: {"value": given, base_key: base's}}``
    (``base``: the config the overrides apply to, e.g. a policy's scenario with ``base_key``
    ``"policy"``)."""
    return {name: {"value": value, base_key: getattr(base, name)} for name, value in overrides.items()}


def _shown(value: Any) -> str:
    text = f"{value:g}" if isinstance(value, float) else json.dumps(value) if isinstance(value, tuple) else str(value)
    return printable(text, 60)


def print_overrides(action: str, report: Mapping[str, Mapping[str, Any]], base_key: str, whose: str) -> None:
    """One line on stderr naming every override of :func:`override_report` and the value it
    replaces, e.g. ``riskmarl: evaluating with overrides: p_risk 0.5 (policy's scenario: 0.1)``;
    nothing without overrides."""
    if not report:
        return
    parts = [f"{name} {_shown(r['value'])} ({whose}: {_shown(r[base_key])})" for name, r in report.items()]
    print(f"riskmarl: {action} with overrides: {', '.join(parts)}", file=sys.stderr)


# ------------------------------------------------------------------------------ config files
#: One entry of a table of :func:`add_config_file`: a flag by its name without dashes (``"epochs"``,
#: ``"set"`` for ``--set``, or a positional's name), a config class (each field that has a flag), or
#: a config class with the prefix of its flags (``(OnlineDQNConfig, "dqn-")``).
TableEntry = str | type | tuple[type, str]

#: Which JSON records a command's ``--config`` reads besides the tables: a run folder's config.json
#: (``"run"``) or an output folder's sweep.json (``"sweep"``, the command it records).
_RECORDS = {"train": "run", "sweep": "sweep", "reproduce": "sweep"}

#: Why a command takes no table that others take.
_WHY_NOT = {
    ("train", SCENARIO_TABLE): "training and its test episodes use the dataset's scenario",
    ("reproduce", SCENARIO_TABLE): "each experiment fixes its scenarios",
}

#: The tables of each command's config file, by command (filled by :func:`add_config_file`; used
#: to say which command a misplaced table or key belongs to).
CONFIG_TABLES: dict[str, dict[str, dict[str, _Key]]] = {}

#: Attributes :func:`add_config_file` sets on the parsed namespace.
_SOURCES, _ERROR = "config_sources", "config_error"


@dataclass(frozen=True)
class _Key:
    """One key of a table: the flag it sets, and the config class and field it is (None: a plain flag)."""

    dest: str
    action: argparse.Action
    cls: type | None = None
    field: str = ""


#: Where a config file gave a value, for error messages: the text an error starts with (a field
#: ``epochs``, a flag ``--algos``, ``--set KEY``) -> (the destination it sets, the replacement
#: ``FILE: [train] epochs``). A ``--set KEY`` entry's destination is ``sets=KEY``.
Sources = dict[str, tuple[str, str]]


def add_config_file(parser: argparse.ArgumentParser, command: str, tables: Mapping[str, Sequence[TableEntry]]) -> None:
    """Give ``parser`` (the sub-command ``command``) a ``--config FILE`` flag whose tables set its flags.

    ``tables`` maps each table of the file to its keys (:data:`TableEntry`). The table
    ``scenario`` takes ``name`` (``--scenario``), the :class:`EnvConfig` fields and
    ``risk_rectangles``. Call it last in ``register``, after ``set_defaults(func=...)``: the
    command's function is wrapped so that a value refused while it runs is named with its file.
    """
    record = _RECORDS.get(command)
    also = {"run": "; or a run folder's config.json", "sweep": "; or the sweep.json of an output folder"}
    parser.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help=(
            f"read settings from this TOML file (tables {', '.join(f'[{t}]' for t in tables)}; docs/config-files.md)"
            f"{also.get(record or '', '')}; flags given here override it"
        ),
    )
    schema = _schema(parser, tables)
    CONFIG_TABLES[command] = schema
    original = parser.parse_known_args
    func: Callable[[argparse.Namespace], Any] = parser.get_default("func")

    def parse_known_args(
        args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        return _parse_with_config(parser, original, command, schema, args, namespace)

    def run(args: argparse.Namespace) -> Any:
        error = getattr(args, _ERROR, None)
        if error is not None:
            raise error
        try:
            return func(args)
        except ConfigError as exc:
            raise _located(exc, getattr(args, _SOURCES, {})) from None

    parser.parse_known_args = parse_known_args  # type: ignore[method-assign, assignment]
    parser.set_defaults(func=run)


def _schema(parser: argparse.ArgumentParser, tables: Mapping[str, Sequence[TableEntry]]) -> dict[str, dict[str, _Key]]:
    """Each table's keys with the flag each sets."""
    flags = parser._option_string_actions
    positionals = {a.dest: a for a in parser._actions if not a.option_strings}
    schema: dict[str, dict[str, _Key]] = {}
    for table, entries in tables.items():
        keys: dict[str, _Key] = {}
        if table == SCENARIO_TABLE:
            keys[NAME_KEY] = _Key("scenario", flags["--scenario"])
            entries = [*entries, EnvConfig] if EnvConfig not in entries else entries
        for entry in entries:
            if isinstance(entry, str):
                action = flags.get("--" + entry.replace("_", "-")) or positionals.get(entry)
                if action is None:
                    raise ValueError(f"{table}.{entry}: the parser has no such flag")
                keys[entry] = _Key(action.dest, action)
                continue
            cls, prefix = entry if isinstance(entry, tuple) else (entry, "")
            for f in dataclasses.fields(cls):
                action = flags.get("--" + prefix + f.name.replace("_", "-"))
                if action is not None and f.name not in keys:
                    keys[f.name] = _Key(action.dest, action, cls, f.name)
        if table == SCENARIO_TABLE:
            keys[RECTANGLES_KEY] = keys["risk_cells"]
        schema[table] = keys
    return schema


class _ProbeFailed(Exception):
    """The arguments do not parse (the message argparse would print)."""


@contextmanager
def _relaxed(parser: argparse.ArgumentParser, probe: bool = False) -> Iterator[None]:
    """Within: no flag, positional or group of flags is required (a config file may give them);
    with ``probe``, also no defaults, no help action and an error raises :class:`_ProbeFailed`, so
    that a parse yields exactly the flags that were typed."""
    actions = list(parser._actions)
    saved = [(a, a.default, a.required) for a in actions]
    groups = [(g, g.required) for g in parser._mutually_exclusive_groups]
    helps = {s: a for s, a in parser._option_string_actions.items() if isinstance(a, argparse._HelpAction)}
    try:
        for action in actions:
            action.required = False
            if probe:
                action.default = argparse.SUPPRESS
        for group, _ in groups:
            group.required = False
        if probe:
            for option in helps:
                del parser._option_string_actions[option]

            def error(message: str) -> Any:
                raise _ProbeFailed(message)

            parser.error = error  # type: ignore[method-assign]
        yield
    finally:
        for action, default, required in saved:
            action.default, action.required = default, required
        for group, required in groups:
            group.required = required
        parser._option_string_actions.update(helps)
        if probe:
            del parser.error


def _probe(
    parser: argparse.ArgumentParser, original: Callable[..., tuple[argparse.Namespace, list[str]]], argv: list[str]
) -> tuple[dict[str, Any], list[str]]:
    """The values of the flags typed in ``argv`` (by destination) and what did not parse;
    :class:`_ProbeFailed` if ``argv`` has an error."""
    with _relaxed(parser, probe=True):
        namespace, extras = original(argv, None)
    dests = {a.dest for a in parser._actions}
    return {k: v for k, v in vars(namespace).items() if k in dests}, extras


def _asks_for_help(extras: Sequence[str]) -> bool:
    return any(t == "-h" or (len(t) > 2 and "--help".startswith(t)) for t in extras)


def _parse_with_config(
    parser: argparse.ArgumentParser,
    original: Callable[..., tuple[argparse.Namespace, list[str]]],
    command: str,
    schema: dict[str, dict[str, _Key]],
    args: Sequence[str] | None,
    namespace: argparse.Namespace | None,
) -> tuple[argparse.Namespace, list[str]]:
    """``parser.parse_known_args`` with the values of a ``--config`` file for the flags not typed."""
    argv = list(sys.argv[1:] if args is None else args)
    if not any(t.startswith("--c") for t in argv):  # no --config (nor an abbreviation of it)
        return original(argv, namespace)
    try:
        typed, extras = _probe(parser, original, argv)
    except _ProbeFailed:
        return original(argv, namespace)  # argparse names the error
    path = typed.get("config")
    if path is None or _asks_for_help(extras):
        return original(argv, namespace)
    error: RiskmarlError | None = None
    try:
        values, sources = _config_values(parser, original, command, schema, Path(path))
    except RiskmarlError as exc:
        values, sources, error = {}, {}, exc
    values, sources = _without_typed(parser, values, typed, sources)
    with _relaxed(parser):
        result, rest = original(argv, namespace)
    for dest, value in values.items():
        setattr(result, dest, value)
    setattr(result, _SOURCES, sources)
    if error is not None:
        setattr(result, _ERROR, error)  # raised as one line when the command runs
        return result, rest
    given = set(typed) | set(values)
    missing = [a for a in parser._actions if a.required and a.dest not in given]
    if missing:
        names = ", ".join("/".join(a.option_strings) or (a.metavar or a.dest) for a in missing)  # type: ignore[misc]
        parser.error(f"the following arguments are required: {names} (as a flag or in {path})")
    for group in parser._mutually_exclusive_groups:
        if group.required and not any(a.dest in given for a in group._group_actions):
            names = " ".join(a.option_strings[0] for a in group._group_actions)
            parser.error(f"one of the arguments {names} is required (as a flag or in {path})")
    return result, rest


def _without_typed(
    parser: argparse.ArgumentParser, values: dict[str, Any], typed: Mapping[str, Any], sources: Sources
) -> tuple[dict[str, Any], Sources]:
    """The file's values that no typed flag overrides (and their sources): a typed flag drops the
    file's value for it and for the flags it excludes (``--out`` drops the file's ``name``);
    ``--set KEY=...`` replaces the file's entry for KEY only."""
    out = dict(values)
    dropped: set[str] = set()
    for dest in typed:
        if dest not in out:
            continue
        if _is_append(parser, dest):
            keys = {_set_key(t) for t in typed[dest]}
            out[dest] = [t for t in out[dest] if _set_key(t) not in keys] + list(typed[dest])
            dropped |= {f"{dest}={key}" for key in keys}
        else:
            del out[dest]
            dropped.add(dest)
    for group in parser._mutually_exclusive_groups:
        members = [a.dest for a in group._group_actions]
        if any(m in typed for m in members):
            for m in members:
                if m not in typed and m in out:
                    del out[m]
                    dropped.add(m)
    return out, {prefix: src for prefix, src in sources.items() if src[0] not in dropped}


def _is_append(parser: argparse.ArgumentParser, dest: str) -> bool:
    return any(isinstance(a, argparse._AppendAction) and a.dest == dest for a in parser._actions)


def _set_key(text: str) -> str:
    return text.partition("=")[0].strip().replace("-", "_")


def _located(exc: ConfigError, sources: Sources) -> ConfigError:
    """``exc`` with its leading field (``epochs: ...``, ``devices[3]: ...``, ``--algos: ...``,
    ``--set power_weight: ...``) replaced by where a config file gave it, if it did."""
    text = str(exc)
    for prefix in sorted(sources, key=len, reverse=True):
        if text.startswith(prefix) and text[len(prefix) : len(prefix) + 1] in (":", "["):
            return ConfigError(sources[prefix][1] + text[len(prefix) :])
    return exc


def _config_values(
    parser: argparse.ArgumentParser,
    original: Callable[..., tuple[argparse.Namespace, list[str]]],
    command: str,
    schema: dict[str, dict[str, _Key]],
    path: Path,
) -> tuple[dict[str, Any], Sources]:
    """The flag values a config file sets (by destination) and, for error messages, where each
    came from (by the field or flag an error message starts with)."""
    data = read_config_file(path)
    if path.suffix == ".json" and _is_run_record(data):
        if _RECORDS.get(command) != "run":
            raise ConfigError(
                f"{path}: a run folder's config.json (the settings of one training run); allowed here: a TOML "
                f"file of riskmarl {command}'s settings, or use it with riskmarl train --config {path}"
            )
        train = data.get("train")
        if not isinstance(train, dict) or not isinstance(train.get("learner"), dict):
            raise ConfigError(f"{path}: train: missing or not an object; allowed: a run folder's config.json")
        train = dict(train)
        tables: dict[str, Any] = {"train": train, "learner": train.pop("learner")}
        label = {"train": f"{path}: train.", "learner": f"{path}: train.learner."}
        return _table_values(parser, command, schema, path, tables, label)
    if path.suffix == ".json" and {"command", "cells"} <= set(data):
        if _RECORDS.get(command) != "sweep":
            raise ConfigError(
                f"{path}: the sweep.json of a sweep or reproduce output folder; allowed here: a TOML file of "
                f"riskmarl {command}'s settings"
            )
        return _recorded_values(parser, original, command, path, data["command"])
    label = {table: f"{path}: [{table}] " for table in data}
    return _table_values(parser, command, schema, path, data, label)


def _is_run_record(data: Mapping[str, Any]) -> bool:
    # lazy: import cost: torch only for this command, not for the parser
    from riskmarl.runfolder import RUN_FORMAT

    return data.get("format") == RUN_FORMAT


def _table_values(
    parser: argparse.ArgumentParser,
    command: str,
    schema: dict[str, dict[str, _Key]],
    path: Path,
    tables: Mapping[str, Any],
    label: Mapping[str, str],
) -> tuple[dict[str, Any], Sources]:
    values: dict[str, Any] = {}
    sources: Sources = {}
    for table, content in tables.items():
        if not isinstance(content, dict):
            owner = [t for t, keys in schema.items() if table in keys]
            hint = f" (did you mean [{owner[0]}] {table}?)" if owner else ""
            raise ConfigError(
                f"{path}: {table}: a key outside any table{hint}; allowed: the tables "
                f"{', '.join(f'[{t}]' for t in schema)}"
            )
        if table not in schema:
            others = [c for c, t in CONFIG_TABLES.items() if table in t and c != command]
            if (command, table) in _WHY_NOT:
                raise ConfigError(
                    f"{path}: [{table}]: not a table of riskmarl {command} ({_WHY_NOT[command, table]}); allowed: "
                    f"{', '.join(f'[{t}]' for t in schema)}"
                )
            close = difflib.get_close_matches(table, list(schema), n=1)
            hint = (
                f" (riskmarl {' / '.join(others)} takes it)"
                if others
                else f" (did you mean [{close[0]}]?)"
                if close
                else ""
            )
            raise ConfigError(
                f"{path}: [{table}]: not a table of riskmarl {command}{hint}; allowed: "
                f"{', '.join(f'[{t}]' for t in schema)}"
            )
        keys = schema[table]
        where = label[table]
        for key in content:
            if key not in keys:
                raise ConfigError(
                    f"{where}{key}: {_misplaced(command, schema, table, key)}; allowed: {', '.join(keys)}"
                )
        if table == SCENARIO_TABLE:
            name, fields = scenario_table(content, where.rstrip())
            if name is not None:
                values[keys[NAME_KEY].dest] = name
                sources["scenario"] = ("scenario", where + NAME_KEY)
            for field, value in fields.items():
                values[keys[field].dest] = value
                shown = field if field in content or field != "risk_cells" else RECTANGLES_KEY
                sources[field] = (keys[field].dest, where + shown)
            continue
        for key, value in content.items():
            spec = keys[key]
            values[spec.dest] = _flag_value(spec, value, where + key)
            sources[spec.field or key] = (spec.dest, where + key)
            for option in spec.action.option_strings:
                sources[option] = (spec.dest, where + key)
            if isinstance(spec.action, argparse._AppendAction):
                for text in values[spec.dest]:
                    sources[f"{option} {_set_key(text)}"] = (
                        f"{spec.dest}={_set_key(text)}",
                        f"{where}{key} {_set_key(text)}",
                    )
    _check_exclusive(parser, schema, values, path)
    return values, sources


def _misplaced(command: str, schema: dict[str, dict[str, _Key]], table: str, key: str) -> str:
    """Why ``key`` is not a key of ``[table]``, and where it belongs if it belongs somewhere."""
    if key in schema:
        return f"a table inside [{table}]; allowed: [{key}] as a table of its own"
    here = [t for t, keys in schema.items() if key in keys]
    if here:
        return f"not a key of [{table}] (did you mean [{here[0]}] {key}?)"
    elsewhere = [
        f"[{t}] of riskmarl {c}" for c, tables in CONFIG_TABLES.items() for t, keys in tables.items() if key in keys
    ]
    if elsewhere:
        return f"not a setting of riskmarl {command} (it belongs in {' or '.join(elsewhere)})"
    close = difflib.get_close_matches(key, list(schema[table]), n=1)
    return "unknown key" + (f" (did you mean {close[0]!r}?)" if close else "")


def _check_exclusive(
    parser: argparse.ArgumentParser, schema: dict[str, dict[str, _Key]], values: Mapping[str, Any], path: Path
) -> None:
    """A file must not set two flags that exclude each other (``out`` and ``name`` of collect)."""
    given = [(table, key, spec.action) for table, keys in schema.items() for key, spec in keys.items()]
    for group in parser._mutually_exclusive_groups:
        found = [(t, k) for t, k, a in given if a in group._group_actions and a.dest in values]
        if len(found) > 1:
            (t1, k1), (t2, k2) = found[:2]
            raise ConfigError(f"{path}: [{t1}] {k1} and [{t2}] {k2} exclude each other; allowed: one of them")


def _flag_value(spec: _Key, value: Any, where: str) -> Any:
    """A file value as its flag would give it, checked against the flag's type and choices."""
    action = spec.action
    if spec.cls is not None:
        try:
            return check_value(spec.cls, spec.field, value)
        except ConfigError as exc:
            raise ConfigError(where + str(exc).removeprefix(spec.field)) from None
    if value is None and action.default is None:
        return None
    if isinstance(action, argparse._AppendAction):
        return _set_texts(value, where)
    if action.nargs == 0:  # store_true, --flag / --no-flag
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {value!r} is not a boolean; allowed: true or false")
        return value
    kind = getattr(action.type, "__name__", "")
    if kind in ("int", "parse_int"):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: {value!r} is not an integer")
    elif action.type is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: {value!r} is not a number")
        value = float(value)
    else:
        if isinstance(value, list) and all(isinstance(v, str | int) and not isinstance(v, bool) for v in value):
            value = ",".join(map(str, value))  # a comma-separated flag: algos = ["a", "b"], seeds = [0, 1]
        elif isinstance(value, int) and not isinstance(value, bool):
            value = str(value)
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {value!r} is not a string")
        if action.type is Path:
            value = Path(value)
    if action.choices is not None and value not in action.choices:
        raise ConfigError(f"{where}: {value!r} is not allowed; allowed: {', '.join(map(str, action.choices))}")
    return value


def _set_texts(value: Any, where: str) -> list[str]:
    """``set = {power_weight = [100, 500], fraction = 0.06}`` as the texts of ``--set`` flags
    (``["power_weight=100,500", "fraction=0.06"]``): each key's value is the list of values swept
    (a single value is a list of one). A list of ``"KEY=V1,V2"`` strings is taken as it is."""
    if isinstance(value, list) and all(isinstance(t, str) for t in value):
        return list(value)
    if not isinstance(value, dict):
        raise ConfigError(
            f"{where}: {value!r} is not a table; allowed: {{KEY = [VALUE, ...], ...}}, "
            "e.g. {power_weight = [100, 500]}"
        )
    texts = []
    for key, values in value.items():
        items = values if isinstance(values, list) else [values]
        if not items:
            raise ConfigError(f"{where}.{key}: no value; allowed: a list of the values to sweep")
        parts = [v if isinstance(v, str) else json.dumps(v, separators=(",", ":")) for v in items]
        joiner = ";" if any(isinstance(v, list | dict) for v in items) else ","
        texts.append(f"{key}={joiner.join(parts)}")
    return texts


def _recorded_values(
    parser: argparse.ArgumentParser,
    original: Callable[..., tuple[argparse.Namespace, list[str]]],
    command: str,
    path: Path,
    recorded: Any,
) -> tuple[dict[str, Any], Sources]:
    """The flags of the command a sweep.json records (``riskmarl sweep ...`` or ``riskmarl reproduce ...``)."""
    try:
        tokens = shlex.split(recorded) if isinstance(recorded, str) else []
    except ValueError:
        tokens = []
    if len(tokens) < 2 or Path(tokens[0]).name != "riskmarl" or tokens[1] != command:
        found = f"a `{printable(' '.join(tokens[:2]), 60)}` command" if tokens else printable(repr(recorded), 60)
        hint = f" (use riskmarl {tokens[1]} --config {path})" if len(tokens) > 1 and tokens[1] in _RECORDS else ""
        raise ConfigError(
            f"{path}: command: {found}, not a `riskmarl {command}` one{hint}; allowed: the sweep.json of an "
            f"output folder of riskmarl {command}"
        )
    try:
        values, extras = _probe(parser, original, tokens[2:])
    except _ProbeFailed as exc:
        raise ConfigError(f"{path}: command: does not parse ({exc})") from None
    if extras or "config" in values:
        bad = extras[0] if extras else "--config"
        raise ConfigError(f"{path}: command: {printable(bad, 80)} is not a flag of riskmarl {command} here")
    sources: Sources = {}
    for action in parser._actions:
        if action.dest in values:
            flag = (action.option_strings or [action.dest])[0]
            for prefix in (*action.option_strings, action.dest):
                sources[prefix] = (action.dest, f"{path}: command {flag}")
    return values, sources
