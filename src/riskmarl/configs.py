"""Command-line flags generated from frozen config dataclasses.

Each field of a config dataclass becomes a flag ``--field-name`` whose help text is the field's
docstring (read from the source), so the CLI cannot drift from the configs. A boolean field becomes
a pair ``--field-name`` / ``--no-field-name`` (:class:`argparse.BooleanOptionalAction`); ``--set
field=false`` of the sweeps reads its value with :func:`parse_value` instead. Only the flags a user
gives become overrides; the rest keep the config's (or preset's, policy's, dataset's) values.

The same fields can come from a config file (``--config FILE.toml``, ``docs/config-files.md``):
:func:`read_config_file` reads a TOML or JSON file, :func:`check_value` checks a value read from
it against the field's type (converting it as the flag would), and :func:`toml_value` writes a
value back as TOML (``riskmarl scenario save``).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import difflib
import inspect
import itertools
import json
import math
import os
import stat
import textwrap
import tomllib
import types
import typing
from functools import cache
from pathlib import Path
from typing import Any, Literal

from riskmarl.errors import ConfigError


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring written under each field of a dataclass, by field name."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    docs: dict[str, str] = {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    for node, nxt in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def parse_bool(text: str) -> bool:
    low = text.strip().lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not a boolean; allowed: true or false")


def parse_int(text: str) -> int:
    """An integer flag: ``12``, or an integral number in exponent form such as ``1e6``, so that
    a huge value like ``1e20`` reaches the field's range check (one line) instead of argparse."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not math.isfinite(value) or not value.is_integer():
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
    return int(value)


def _parse_json(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"{text[:80]!r} is not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise argparse.ArgumentTypeError(f"{text[:80]!r}...: JSON nested too deeply") from None


def converter(annotation: Any) -> tuple[Any, list[Any] | None]:
    """(argparse type, choices) for a field annotation."""
    origin = typing.get_origin(annotation)
    if origin is Literal:
        values = list(typing.get_args(annotation))
        return type(values[0]), values
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return converter(args[0])
    if annotation is bool:
        return parse_bool, None
    if annotation is int:
        return parse_int, None
    if annotation in (float, str):
        return annotation, None
    return _parse_json, None


_TYPE_NAMES: dict[Any, str] = {parse_int: "int", parse_bool: "bool", _parse_json: "JSON"}


def parse_value(cls: type, name: str, text: str) -> Any:
    """Convert ``text`` to the type of field ``name`` of ``cls`` (for ``--set name=value``)."""
    hints = typing.get_type_hints(cls)
    if name not in hints:
        close = difflib.get_close_matches(name, list(hints), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"{name}: unknown field of {cls.__name__}{hint}")
    conv, choices = converter(hints[name])
    try:
        value = conv(text)
    except (argparse.ArgumentTypeError, ValueError) as exc:
        what = _TYPE_NAMES.get(conv, getattr(conv, "__name__", str(conv)))
        raise ConfigError(f"{name}: {text!r} cannot be read as {what} ({exc})") from None
    if choices is not None and value not in choices:
        raise ConfigError(f"{name}: {value!r} is not allowed; allowed: {', '.join(map(str, choices))}")
    return value


def add_config_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    title: str,
    exclude: tuple[str, ...] = (),
    prefix: str = "",
    show_defaults: bool = True,
) -> None:
    """Add one ``--flag`` per field of ``cls`` (defaults suppressed: only given flags override).

    A boolean field becomes ``--flag`` / ``--no-flag``. ``show_defaults``: end each help text with
    the field's default; pass False where a flag's real default is another object's value (the
    policy's scenario, the chosen preset's learner), so that help shows no misleading number, and
    say in ``title`` where the default comes from.
    """
    group = parser.add_argument_group(title)
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        conv, choices = converter(hints[f.name])
        help_text = docs.get(f.name, "").replace("%", "%%")
        if show_defaults:
            shown = _default_text(f.default, conv is parse_bool)
            if len(shown) <= 40:
                help_text += f" (default {shown})".replace("%", "%%")
        flag, dest = "--" + prefix + f.name.replace("_", "-"), prefix.replace("-", "_") + f.name
        if conv is parse_bool:
            group.add_argument(
                flag, dest=dest, action=argparse.BooleanOptionalAction, default=argparse.SUPPRESS, help=help_text
            )
            continue
        group.add_argument(
            flag,
            dest=dest,
            type=conv,
            choices=choices,
            default=argparse.SUPPRESS,
            metavar="JSON" if conv is _parse_json else None,
            help=help_text,
        )


def _default_text(default: Any, boolean: bool) -> str:
    """A field's default as help shows it: ``on`` / ``off`` for a boolean flag pair, JSON for a tuple."""
    if boolean and isinstance(default, bool):
        return "on" if default else "off"
    return json.dumps(default) if isinstance(default, tuple) else repr(default)


def overrides_from_args(args: argparse.Namespace, cls: type, prefix: str = "") -> dict[str, Any]:
    """The fields of ``cls`` that were given on the command line, by field name."""
    out = {}
    for f in dataclasses.fields(cls):
        key = prefix.replace("-", "_") + f.name
        if hasattr(args, key):
            out[f.name] = getattr(args, key)
    return out


# ------------------------------------------------------------------------------ config files
#: The suffixes :func:`read_config_file` reads.
CONFIG_SUFFIXES = (".toml", ".json")
#: The largest config file :func:`read_config_file` reads (a file of settings is a few kB).
MAX_CONFIG_BYTES = 1 << 20


def read_config_file(path: str | os.PathLike[str], what: str = "config file") -> dict[str, Any]:
    """The content of a TOML (``.toml``, Python's :mod:`tomllib`) or JSON (``.json``) file, whose
    top level must be a table. A missing, unreadable or invalid file raises :class:`ConfigError`
    naming it (``what`` says what the file was meant to be, e.g. ``"scenario file"``)."""
    p = Path(path)
    if p.suffix not in CONFIG_SUFFIXES:
        raise ConfigError(f"{what} {p}: unknown suffix {p.suffix or '(none)'!r}; allowed: a .toml or .json file")
    try:
        info = p.stat()
    except FileNotFoundError:
        raise ConfigError(f"{what} {p}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{what} {p}: cannot be read ({_one_line(exc)})") from None
    if not stat.S_ISREG(info.st_mode):  # a FIFO or a device would block or never end
        raise ConfigError(f"{what} {p}: not a regular file; allowed: a .toml or .json file")
    if info.st_size > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"{what} {p}: {info.st_size:,} bytes; allowed: at most {MAX_CONFIG_BYTES:,} (a file of settings)"
        )
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{what} {p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{what} {p}: cannot be read ({_one_line(exc)})") from None
    kind = "JSON" if p.suffix == ".json" else "TOML"
    try:
        data = json.loads(text) if p.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{what} {p}: not valid {kind} ({_one_line(exc)})") from None
    except RecursionError:
        raise ConfigError(f"{what} {p}: {kind} nested too deeply; allowed: a table of settings") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {p}: found a {type(data).__name__} at the top; allowed: a table of settings")
    return data


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:300]


def check_value(cls: type, name: str, value: Any) -> Any:
    """``value`` for field ``name`` of ``cls`` as read from a config file, checked against the field's
    type and converted as its flag would convert it: an integer for a float field becomes a float,
    a whole float for an integer field an int, a list stays a list (the config normalises it).
    A value of the wrong type raises :class:`ConfigError` starting with ``name:``."""
    hints = typing.get_type_hints(cls)
    if name not in hints:
        raise ConfigError(f"{name}: unknown field of {cls.__name__}")
    return _typed(name, hints[name], value)


def _typed(name: str, annotation: Any, value: Any) -> Any:
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is Literal:
        if value not in args or isinstance(value, bool) != isinstance(args[0], bool):
            raise ConfigError(f"{name}: {value!r} is not allowed; allowed: {', '.join(map(str, args))}")
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return _typed(name, inner[0], value)
        for candidate in inner:  # the first member that takes the value
            try:
                return _typed(name, candidate, value)
            except ConfigError:
                continue
        raise ConfigError(f"{name}: {value!r} is not allowed; allowed: {' or '.join(map(_type_text, inner))}")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{name}: {_shown(value)} is not a list; allowed: {_type_text(annotation)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return [_typed(f"{name}[{i}]", args[0], v) for i, v in enumerate(value)]
        if len(value) != len(args):
            raise ConfigError(f"{name}: {_shown(value)} has {len(value)} entries; allowed: {_type_text(annotation)}")
        return [_typed(f"{name}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value, strict=True))]
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: {_shown(value)} is not a boolean; allowed: true or false")
        return value
    if annotation is int:
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: {_shown(value)} is not an integer")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{name}: {_shown(value)} is not a number")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: {_shown(value)} is not a string")
        return value
    return value  # another type: the config validates it


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _type_text(annotation: Any) -> str:
    """``a list of integers``, ``a number``, ... for an error's ``allowed:`` part."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_type_text(args[0]).removeprefix('a ').removeprefix('an ')}s"
        return f"a list of {len(args)} ({', '.join(_type_text(a) for a in args)})"
    if origin is Literal:
        return " or ".join(map(repr, args))
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(annotation, str(annotation))


def toml_value(value: Any) -> str:
    """``value`` (a bool, number, string, or list of them) written as TOML, on one line."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return ("-" if value < 0 else "") + ("nan" if math.isnan(value) else "inf")
        short = f"{value:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")
        exact = ("e" in short or "." in short) and float(short) == value
        return short if exact else repr(value)  # 1e6 rather than 1000000.0; 100.0 stays 100.0
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"{type(value).__name__} has no TOML form")
