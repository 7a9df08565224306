"""The ``riskmarl`` command-line tool.

Thin: each sub-command lives in its own module of this package, parses and validates its flags,
and calls the library. A :class:`~riskmarl.errors.RiskmarlError` becomes one line on stderr and
exit status 2.

A reader that closes the pipe early (``riskmarl dataset info FILE --json | head``) ends the
command quietly with exit status 0, for every command: the reader has what it asked for, and a
shell pipeline with ``set -o pipefail`` does not fail for it. Following the recipe of Python's
documentation of SIGPIPE, stdout is then pointed at ``os.devnull``, so that the interpreter's
final flush does not print a second error.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from riskmarl import __version__
from riskmarl.errors import RiskmarlError
from riskmarl.text import printable

#: The longest error line printed (a message quoting a long value is cut, with a note).
ERROR_LIMIT = 4000

#: Sub-command modules, in the order ``--help`` lists them. Each defines ``register(subparsers)``.
COMMAND_MODULES = (
    "demo",
    "scenario",
    "collect",
    "dataset",
    "train",
    "evaluate",
    "diagnose",
    "frontier",
    "algos",
    "sweep",
    "reproduce",
    "summarize",
    "plot",
    "render",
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


#: The exit status when stdout's reader closed the pipe early (see the module docstring).
CLOSED_PIPE_STATUS = 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        try:
            code = _run(argv)
        except SystemExit:  # --help, --version, usage errors: their output may meet a closed pipe too
            sys.stdout.flush()
            raise
        sys.stdout.flush()  # inside the try: output still buffered may meet a closed pipe too
    except BrokenPipeError:
        _stdout_to_devnull()
        return CLOSED_PIPE_STATUS
    return code


def _run(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except RiskmarlError as exc:
        # one line, safe for a terminal: escape codes and newlines from file names or file contents are
        # shown escaped (riskmarl.text.printable), never sent to the terminal raw
        print(f"riskmarl: error: {printable(str(exc), ERROR_LIMIT)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("riskmarl: interrupted", file=sys.stderr)
        return 130


def _stdout_to_devnull() -> None:
    """Point file descriptor 1 at ``os.devnull``: what is still buffered for the closed pipe is
    dropped at exit instead of raising again (a stdout without a descriptor is left alone)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is an OSError and a ValueError
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)


if __name__ == "__main__":
    sys.exit(main())
