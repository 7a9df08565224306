"""Which envs a command may import: the flags ``--env`` / ``--env-kwargs`` / ``--trust-env`` of the
commands that run an env named in a file (a dataset's, a policy file's), and the check made before
anything of that env is imported (``docs/security.md``).

A file names its env by an import path (:class:`~riskmarl.envs.ref.EnvRef`); importing it runs
that module's code, so a file alone never chooses code to run. The user names the env instead:
``--env MODULE:CALLABLE`` (checked to be the file's, and with ``--env-kwargs`` its keyword
arguments too, before anything is imported), or ``--trust-env`` (import the env the file names).
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from riskmarl.errors import ConfigError
from riskmarl.text import printable

if TYPE_CHECKING:
    from riskmarl.envs.pz import PZEnvSpec

TRUST_HELP = (
    "import the PettingZoo env that the file names (a dataset's or a policy's) without naming it with --env; "
    "only for files you trust: importing an env runs its module's code"
)


def add_trust_arguments(parser: argparse.ArgumentParser, env_flags: bool = True) -> None:
    """``--trust-env`` and, with ``env_flags``, ``--env MODULE:CALLABLE`` and ``--env-kwargs JSON``:
    the env the command's file names, named by the user."""
    if env_flags:
        parser.add_argument(
            "--env",
            metavar="MODULE:CALLABLE",
            default=None,
            help=(
                "the PettingZoo env of the file (a dataset's or a policy's), named by you: riskmarl imports an "
                "env named in a file only when it is this one (checked before anything is imported) or with "
                "--trust-env"
            ),
        )
        parser.add_argument(
            "--env-kwargs",
            metavar="JSON",
            default=None,
            help="with --env: its keyword arguments, checked to be the file's too (default: the file's)",
        )
    parser.add_argument("--trust-env", action="store_true", help=TRUST_HELP)


def trust_stored_env(args: argparse.Namespace, spec: PZEnvSpec | None, where: Any) -> None:
    """Allow the env of ``spec`` (read from the file ``where``) to be imported, or refuse in one
    line: with ``--trust-env``; with ``--env`` (and ``--env-kwargs``) equal to the file's; or when the
    user already named it in this process. ``spec`` None (a UAV file): nothing to import."""
    # lazy: import cost: gymnasium and PettingZoo only where an env is built
    from riskmarl.envs.ref import EnvRef, UntrustedEnvError, is_trusted, trust_env, untrusted_message

    env_text, kwargs = getattr(args, "env", None), getattr(args, "env_kwargs", None)
    if kwargs is not None and env_text is None:
        raise ConfigError("--env-kwargs: only with --env MODULE:CALLABLE (a PettingZoo env)")
    if spec is None:
        if env_text is not None:
            raise ConfigError(f"--env: {printable(where, 400)} is of the UAV world, not of a PettingZoo env")
        return
    ref = spec.ref
    if env_text is not None:
        given = EnvRef.parse(env_text, kwargs)
        if given.import_path != ref.import_path or (kwargs is not None and given.kwargs != ref.kwargs):
            shown = given.text() if kwargs is not None else given.import_path
            mine = ref.text() if kwargs is not None else ref.import_path
            raise ConfigError(
                f"--env: {shown} is not the env of {printable(where, 400)} ({mine}); allowed: that env, "
                "or --trust-env to import the file's env"
            )
        return
    if getattr(args, "trust_env", False):
        trust_env(ref)
        return
    if not is_trusted(ref):
        raise UntrustedEnvError(untrusted_message(ref, printable(where, 400)))
