"""The ``riskmarl`` command-line tool.

Thin: each sub-command lives in its own module of this package, parses and validates its flags,
and calls the library. A :class:`~riskmarl.errors.RiskmarlError` becomes one line on stderr and
exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from riskmarl import __version__
from riskmarl.errors import RiskmarlError

#: Sub-command modules, in the order ``--help`` lists them. Each defines ``register(subparsers)``.
COMMAND_MODULES = (
    "demo",
    "collect",
    "dataset",
    "train",
    "evaluate",
    "frontier",
    "algos",
    "sweep",
    "reproduce",
    "summarize",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="riskmarl",
        description=(
            "Risk-aware offline multi-agent reinforcement learning on the UAV / IoT grid world: "
            "collect datasets, train the paper's ten offline algorithms, evaluate them and "
            "reproduce the paper's figures."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"riskmarl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"riskmarl.cli.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except RiskmarlError as exc:
        print(f"riskmarl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("riskmarl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
