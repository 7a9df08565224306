"""An environment by name: an import path ``MODULE:CALLABLE`` and the keyword arguments it is
called with (:class:`EnvRef`), the one-line error of an env that cannot be used
(:class:`EnvSpecError`), and the package that provides an env (:func:`package_version`).

Split from :mod:`riskmarl.envs.pz`, which builds and steps the env an :class:`EnvRef` names.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pettingzoo import AECEnv

from riskmarl.errors import ConfigError

_IMPORT_PATH = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")
_EXAMPLE = "mpe2.simple_spread_v4:parallel_env"


class EnvSpecError(ConfigError):
    """A PettingZoo env named on the command line cannot be used (one line; CLI exit status 2)."""


def _short(exc: BaseException, limit: int = 160) -> str:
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
        if not isinstance(data, dict) or set(data) != {"import_path", "kwargs"}:
            raise EnvSpecError(f"env.ref: {str(data)[:100]} is not an object with import_path and kwargs")
        return cls(data["import_path"], data["kwargs"])

    def resolve(self) -> Callable[..., Any]:
        """Import the module and look the callable up; :class:`EnvSpecError` if either fails."""
        module_name, attr = self.import_path.split(":", 1)
        try:
            obj: Any = importlib.import_module(module_name)
        except Exception as exc:  # an import runs arbitrary code: any failure means "does not resolve"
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
        except Exception as exc:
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
