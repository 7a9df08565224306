"""Command-line flags generated from frozen config dataclasses.

Each field of a config dataclass becomes a flag ``--field-name`` whose help text is the field's
docstring (read from the source), so the CLI cannot drift from the configs. Only the flags a user
gives become overrides; the rest keep the config's (or preset's) values.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import json
import math
import textwrap
import types
import typing
from functools import cache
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
        raise argparse.ArgumentTypeError(f"{text!r} is not valid JSON ({exc.msg})") from None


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
        import difflib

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
    parser: argparse.ArgumentParser, cls: type, title: str, exclude: tuple[str, ...] = (), prefix: str = ""
) -> None:
    """Add one ``--flag`` per field of ``cls`` (defaults suppressed: only given flags override)."""
    group = parser.add_argument_group(title)
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        conv, choices = converter(hints[f.name])
        default = defaults[f.name]
        shown = json.dumps(default) if isinstance(default, tuple) else repr(default)
        help_text = docs.get(f.name, "").replace("%", "%%")
        if len(shown) <= 40:
            help_text += f" (default {shown})".replace("%", "%%")
        group.add_argument(
            "--" + prefix + f.name.replace("_", "-"),
            dest=prefix.replace("-", "_") + f.name,
            type=conv,
            choices=choices,
            default=argparse.SUPPRESS,
            metavar="JSON" if conv is _parse_json else "{true,false}" if conv is parse_bool else None,
            help=help_text,
        )


def overrides_from_args(args: argparse.Namespace, cls: type, prefix: str = "") -> dict[str, Any]:
    """The fields of ``cls`` that were given on the command line, by field name."""
    out = {}
    for f in dataclasses.fields(cls):
        key = prefix.replace("-", "_") + f.name
        if hasattr(args, key):
            out[f.name] = getattr(args, key)
    return out
