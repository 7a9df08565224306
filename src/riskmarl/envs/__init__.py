"""The UAV / IoT grid world: a batched numpy core and a PettingZoo ``ParallelEnv`` adapter."""

from __future__ import annotations

from riskmarl.envs.config import EnvConfig
from riskmarl.envs.parallel import UAVParallelEnv
from riskmarl.envs.presets import PRESETS, get_preset, resolve
from riskmarl.envs.uav import VectorUAVEnv, power_table


def make_vector(
    scenario: str | EnvConfig = "paper-2uav", num_envs: int = 1, autoreset: bool = True, **overrides: object
) -> VectorUAVEnv:
    """``num_envs`` episodes of a scenario (a preset name or a config), stepped as one batch.

    ``overrides`` replace fields of the scenario's :class:`EnvConfig` (validated). Episodes
    auto-reset in Gymnasium's same-step mode (see :mod:`riskmarl.envs.uav`).
    """
    return VectorUAVEnv(resolve(scenario, **overrides), num_envs=num_envs, autoreset=autoreset)


def make(
    scenario: str | EnvConfig = "paper-2uav", render_mode: str | None = None, **overrides: object
) -> UAVParallelEnv:
    """One episode of a scenario as a PettingZoo ``ParallelEnv`` (agents ``uav_0 ... uav_{I-1}``)."""
    return UAVParallelEnv(resolve(scenario, **overrides), render_mode=render_mode)


__all__ = [
    "PRESETS",
    "EnvConfig",
    "UAVParallelEnv",
    "VectorUAVEnv",
    "get_preset",
    "make",
    "make_vector",
    "power_table",
    "resolve",
]
