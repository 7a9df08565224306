"""What an environment declares about itself, so that nothing above the env layer branches on its kind.

Every environment riskmarl works with, the UAV grid world (:class:`~riskmarl.envs.EnvConfig`) and
any PettingZoo ``ParallelEnv`` (:class:`~riskmarl.envs.pz.PZEnvSpec`), is described by one
:class:`EnvMeta` (:func:`env_meta`):

- ``agents``: the agents' names, in the order of the arrays' agent axis (``uav_0 .. uav_{I-1}``,
  or the env's ``possible_agents``);
- ``return_scale`` and ``return_unit``: reports divide an episode's return by ``return_scale`` and
  write ``return_unit`` beside it. The UAV world reports as the paper's figures and Table III do,
  ``/ 1000``; every other env in its own units (scale 1, no unit);
- ``violation_key``: the per-step, per-agent flag whose truth is a *violation* (a step at which at
  least one agent has it). The UAV world's is ``in_risk_region`` (Table III's violations); a
  PettingZoo env has one only where the user names an info key (``--violation-info KEY``).
  Without one, reports leave violations out: they are not computed, not NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from riskmarl.envs.config import EnvConfig
from riskmarl.envs.pz import PZEnvSpec
from riskmarl.errors import ConfigError

#: The UAV world's returns are reported divided by this (the paper's figures and Table III).
UAV_RETURN_SCALE = 1000.0
#: The UAV world's violation flag: a UAV in the risk region (Table III).
UAV_VIOLATION_KEY = "in_risk_region"


@dataclass(frozen=True)
class EnvMeta:
    """An environment's self-description (module docstring)."""

    kind: str  # "uav" or "pettingzoo": for messages and file metadata, never for branching above envs/
    name: str  # one line naming the env in messages and reports
    agents: tuple[str, ...]
    return_scale: float = 1.0
    return_unit: str = ""
    violation_key: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "agents", tuple(self.agents))
        if not self.agents or not all(isinstance(a, str) and a for a in self.agents):
            raise ConfigError(f"env.agents: {list(self.agents)!r} is not a non-empty list of agent names")
        if not (isinstance(self.return_scale, int | float) and math.isfinite(self.return_scale)) or not (
            self.return_scale > 0
        ):
            raise ConfigError(f"env.return_scale: {self.return_scale!r}; allowed: a finite number > 0")
        if self.violation_key is not None and (not isinstance(self.violation_key, str) or not self.violation_key):
            raise ConfigError(f"violation key: {self.violation_key!r} is not an info key; allowed: a non-empty string")

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    @property
    def has_violations(self) -> bool:
        """Whether violations are defined (and so computed and reported) for this env."""
        return self.violation_key is not None

    def return_label(self, what: str = "average return") -> str:
        """``what`` with the unit: ``"average return / 1000"`` for the UAV world, else ``what``."""
        return f"{what} {self.return_unit}" if self.return_unit else what

    def scaled(self, episode_return: float) -> float:
        """An episode's return in report units (divided by :attr:`return_scale`)."""
        return float(episode_return) / self.return_scale

    def with_violation_key(self, key: str | None) -> EnvMeta:
        """The same env with ``key`` as its violation flag (None: keep the env's own)."""
        return self if key is None else replace(self, violation_key=key)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "name": self.name,
            "agents": list(self.agents),
            "return_scale": self.return_scale,
            "return_unit": self.return_unit,
            "violation_key": self.violation_key,
        }


def uav_agents(n_uavs: int) -> tuple[str, ...]:
    """The UAV world's agent names, ``uav_0 .. uav_{I-1}``."""
    return tuple(f"uav_{i}" for i in range(int(n_uavs)))


def env_meta(env: EnvConfig | PZEnvSpec, violation_key: str | None = None) -> EnvMeta:
    """The :class:`EnvMeta` of a UAV scenario or a PettingZoo env spec. ``violation_key`` names a
    PettingZoo env's violation flag (an info key); for the UAV world it must be None or its own."""
    if isinstance(env, EnvConfig):
        if violation_key not in (None, UAV_VIOLATION_KEY):
            raise ConfigError(
                f"violation key: {violation_key!r} is for PettingZoo envs; the UAV world's violations are "
                f"its own ({UAV_VIOLATION_KEY!r})"
            )
        return EnvMeta(
            kind="uav",
            name=f"UAV grid world ({env.n_uavs} UAVs, {env.n_devices} devices)",
            agents=uav_agents(env.n_uavs),
            return_scale=UAV_RETURN_SCALE,
            return_unit=f"/ {UAV_RETURN_SCALE:g}",
            violation_key=UAV_VIOLATION_KEY,
        )
    if isinstance(env, PZEnvSpec):
        return EnvMeta(kind="pettingzoo", name=env.ref.text(), agents=env.agents, violation_key=violation_key)
    raise ConfigError(f"env: {type(env).__name__} is not a UAV scenario or a PettingZoo env spec")


__all__ = ["UAV_RETURN_SCALE", "UAV_VIOLATION_KEY", "EnvMeta", "env_meta", "uav_agents"]
