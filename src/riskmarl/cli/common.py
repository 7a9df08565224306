"""Flags and helpers shared by several sub-commands."""

from __future__ import annotations

import argparse
from typing import Any

from riskmarl.configs import add_config_arguments, overrides_from_args
from riskmarl.envs import PRESETS, EnvConfig, resolve


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """``--scenario NAME`` plus one flag per :class:`EnvConfig` field (environment overrides)."""
    parser.add_argument(
        "--scenario",
        default="paper-2uav",
        help=f"scenario preset; known: {', '.join(PRESETS)} (default paper-2uav)",
    )
    add_config_arguments(parser, EnvConfig, "environment overrides (fields of EnvConfig)")


def scenario_from_args(args: argparse.Namespace) -> EnvConfig:
    overrides: dict[str, Any] = overrides_from_args(args, EnvConfig)
    return resolve(args.scenario, **overrides)
