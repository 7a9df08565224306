"""An environment by name: an import path ``MODULE:CALLABLE`` and the keyword arguments it is
called with (:class:`EnvRef`), the one-line error of an env that cannot be used
(:class:`EnvSpecError`), and the package that provides an env (:func:`package_version`).

Split from :mod:`riskmarl.envs.pz`, which builds and steps the env an :class:`EnvRef` names.

**Trust.** Importing an env runs its module's code, so riskmarl imports only the envs the user
chose. A process-wide set of trusted import paths (:func:`is_trusted`) holds every path named by
the user: an :class:`EnvRef` built in code or parsed from ``--env`` (:meth:`EnvRef.parse`) is
trusted, and so is one passed to :func:`trust_env` (``--trust-env``). A reference read from a
file (:meth:`EnvRef.from_dict`: a dataset's, a policy file's, a sweep cell's) is not: resolving it
(:meth:`EnvRef.resolve`, :meth:`EnvRef.make`) raises :class:`UntrustedEnvError` before anything
is imported, in one line naming both ways out. The set is passed on to the processes riskmarl
starts (sweep workers) through the environment variable ``RISKMARL_TRUSTED_ENVS`` (import paths
separated by commas), which a user may also set. ``docs/security.md`` describes the model.
"""

from __future__ import annotations

import contextlib
import contextvars
import importlib
import importlib.metadata
import json
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from pettingzoo import AECEnv

from riskmarl.errors import ConfigError

_IMPORT_PATH = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")
_EXAMPLE = "mpe2.simple_spread_v4:parallel_env"


class EnvSpecError(ConfigError):
    """A PettingZoo env named on the command line cannot be used (one line; CLI exit status 2)."""


class UntrustedEnvError(EnvSpecError):
    """An env named by a file (not by the user) was to be imported (one line; CLI exit status 2)."""


#: The environment variable that carries the trusted import paths to the processes riskmarl starts.
TRUST_ENV_VAR = "RISKMARL_TRUSTED_ENVS"

#: The import paths the user named in this process (:func:`is_trusted`).
_TRUSTED: set[str] = {p for p in os.environ.get(TRUST_ENV_VAR, "").split(",") if p}

#: True while :meth:`EnvRef.from_dict` builds a reference read from a file (not trusted).
_FROM_FILE: contextvars.ContextVar[bool] = contextvars.ContextVar("riskmarl_env_from_file", default=False)


def trust_env(ref: EnvRef | str) -> None:
    """Trust the env ``ref`` (an :class:`EnvRef` or an import path ``MODULE:CALLABLE``) in this
    process and the processes it starts: what ``--trust-env`` does for the env a file names."""
    path = ref.import_path if isinstance(ref, EnvRef) else EnvRef(ref).import_path
    _add_trusted(path)


def _add_trusted(path: str) -> None:
    if path not in _TRUSTED:
        _TRUSTED.add(path)
        os.environ[TRUST_ENV_VAR] = ",".join(sorted(_TRUSTED))


@contextlib.contextmanager
def reading_file() -> Iterator[None]:
    """Within: the references built (``EnvRef(...)``, :func:`trust_in_code`) are read from a file
    and gain no trust (what :meth:`EnvRef.from_dict` does; for the loaders of other records)."""
    token = _FROM_FILE.set(True)
    try:
        yield
    finally:
        _FROM_FILE.reset(token)


def trust_in_code(data: Any) -> None:
    """Trust the env of ``data`` (:meth:`EnvRef.to_dict`), an env named in code, unless it is read
    from a file (inside :func:`reading_file`); a malformed ``data`` is left to its own checks."""
    if _FROM_FILE.get() or not isinstance(data, dict):
        return
    path = data.get("import_path")
    if isinstance(path, str) and _IMPORT_PATH.match(path):
        _add_trusted(path)


def is_trusted(ref: EnvRef) -> bool:
    """Whether the import path of ``ref`` was named by the user (see the module docstring)."""
    return ref.import_path in _TRUSTED


def untrusted_message(ref: EnvRef, where: str = "a file") -> str:
    """The one line that refuses to import the env of ``ref``, read from ``where``."""
    return (
        f"{where} names the env {ref.import_path}; riskmarl imports an env named in a file only when you "
        f"name it: pass --env {ref.import_path} (checked against the file's before anything is imported) "
        "or --trust-env (only for a file you trust: importing runs the module's code)"
    )


def _short(exc: BaseException, limit: int = 160) -> str:
    if isinstance(exc, SystemExit):
        return f"it called sys.exit({exc.code!r})"
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= limit else text[:limit] + "..."


@dataclass(frozen=True)
class EnvRef:
    """An environment by name: ``import_path`` ``"MODULE:CALLABLE"`` and the keyword arguments
    the callable is called with (JSON values, kept with sorted keys)."""

    import_path: str
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.import_path, str) or not _IMPORT_PATH.match(self.import_path):
            raise EnvSpecError(
                f"--env: {self.import_path!r} is not an import path; allowed: MODULE:CALLABLE, e.g. {_EXAMPLE}"
            )
        if not isinstance(self.kwargs, dict) or not all(isinstance(k, str) for k in self.kwargs):
            raise EnvSpecError(f"--env-kwargs: {self.kwargs!r} is not a JSON object; allowed: e.g. '{{\"N\": 3}}'")
        try:
            canonical = json.loads(json.dumps(self.kwargs, sort_keys=True, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise EnvSpecError(f"--env-kwargs: not JSON values ({_short(exc)}); allowed: a JSON object") from None
        object.__setattr__(self, "kwargs", canonical)
        if not _FROM_FILE.get():
            _add_trusted(self.import_path)

    @classmethod
    def parse(cls, import_path: str, kwargs_json: str | None = None) -> EnvRef:
        """The ref of ``--env MODULE:CALLABLE --env-kwargs JSON`` (None: no keyword arguments)."""
        kwargs: Any = {}
        if kwargs_json is not None:
            try:
                kwargs = json.loads(kwargs_json, parse_constant=_refuse_constant)
            except (ValueError, RecursionError) as exc:
                raise EnvSpecError(
                    f"--env-kwargs: {kwargs_json[:80]!r} is not valid JSON ({_short(exc, 100)}); "
                    "allowed: a JSON object such as '{\"N\": 3}'"
                ) from None
            if not isinstance(kwargs, dict):
                raise EnvSpecError(
                    f"--env-kwargs: {kwargs_json[:80]!r} is a JSON {type(kwargs).__name__}, not an object; "
                    "allowed: a JSON object such as '{\"N\": 3}'"
                )
        return cls(import_path, kwargs)

    @property
    def module(self) -> str:
        return self.import_path.split(":", 1)[0]

    def text(self) -> str:
        """``MODULE:CALLABLE {"k": v}`` (one line), as messages and cards show the env."""
        return f"{self.import_path} {json.dumps(self.kwargs, sort_keys=True)}"

    def to_dict(self) -> dict[str, Any]:
        return {"import_path": self.import_path, "kwargs": dict(self.kwargs)}

    @classmethod
    def from_dict(cls, data: Any) -> EnvRef:
        """The reference of :meth:`to_dict`, as read from a file: not trusted (the module docstring)."""
        if not isinstance(data, dict) or set(data) != {"import_path", "kwargs"}:
            raise EnvSpecError(f"env.ref: {str(data)[:100]} is not an object with import_path and kwargs")
        with reading_file():
            return cls(data["import_path"], data["kwargs"])

    def with_kwargs(self, **extra: Any) -> EnvRef:
        """This env with more keyword arguments; trusted only if this one is (no trust is gained)."""
        with reading_file():
            return EnvRef(self.import_path, {**self.kwargs, **extra})

    def resolve(self) -> Callable[..., Any]:
        """Import the module and look the callable up; :class:`EnvSpecError` if either fails, and
        :class:`UntrustedEnvError` (before importing anything) if the user did not name the env."""
        if not is_trusted(self):
            raise UntrustedEnvError(untrusted_message(self))
        module_name, attr = self.import_path.split(":", 1)
        try:
            obj: Any = importlib.import_module(module_name)
        except (Exception, SystemExit) as exc:  # an import runs arbitrary code: any failure means "does not resolve"
            raise EnvSpecError(f"--env: {self.import_path!r} does not resolve ({_short(exc)})") from None
        for part in attr.split("."):
            try:
                obj = getattr(obj, part)
            except AttributeError as exc:
                raise EnvSpecError(f"--env: {self.import_path!r} does not resolve ({_short(exc)})") from None
        if not callable(obj):
            raise EnvSpecError(
                f"--env: {self.import_path!r} is a {type(obj).__name__}, not a callable; "
                f"allowed: a function or class that returns a pettingzoo.ParallelEnv, e.g. {_EXAMPLE}"
            )
        return obj  # type: ignore[no-any-return]

    def make(self) -> Any:
        """One new env: the callable called with the keyword arguments, checked to be a ParallelEnv."""
        fn = self.resolve()
        try:
            env = fn(**self.kwargs)
        except (Exception, SystemExit) as exc:
            raise EnvSpecError(
                f"--env-kwargs: {json.dumps(self.kwargs, sort_keys=True)[:120]} rejected by {self.import_path} "
                f"({_short(exc)})"
            ) from None
        if isinstance(env, AECEnv):
            raise EnvSpecError(
                f"--env: {self.import_path} returned an AEC env ({type(env).__name__}); allowed: a ParallelEnv "
                "(e.g. MODULE:parallel_env, or pettingzoo.utils.conversions.aec_to_parallel of it)"
            )
        if not all(hasattr(env, name) for name in ("possible_agents", "reset", "step", "action_space")):
            raise EnvSpecError(
                f"--env: {self.import_path} returned a {type(env).__name__}, not a pettingzoo.ParallelEnv; "
                "allowed: a callable that returns a ParallelEnv (e.g. MODULE:parallel_env, not MODULE:env)"
            )
        return env


def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not allowed in strict JSON")


def package_version(module: str) -> tuple[str, str]:
    """``(distribution, version)`` of the package that provides the top-level module of ``module``
    (``importlib.metadata``), or the module's ``__version__``, or ``(top-level name, "unknown")``."""
    top = module.split(".", 1)[0]
    try:
        dists = importlib.metadata.packages_distributions().get(top) or []
    except Exception:  # broken metadata of some unrelated package
        dists = []
    for dist in dists:
        try:
            return dist, importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    mod = importlib.import_module(top)
    version = getattr(mod, "__version__", None)
    return top, str(version) if version is not None else "unknown"
