"""The paper's scenarios by name.

Both presets follow the published experiments: two-cell moves, g_0 = -30 dB, sigma^2 = 1e-12 W,
lambda = 500, A_max = 100, 100-step episodes, the risk region x in 3..6, y in 2..6 and
p_risk = 0.1 (``docs/environment.md`` lists where these differ from the paper's text).
Experiments that use another risk penalty or power weight override those fields.
"""

from __future__ import annotations

import difflib

import numpy as np

from riskmarl.envs.config import Cell, EnvConfig
from riskmarl.errors import ConfigError

#: The published 10 devices of the 2-UAV experiments, as (x, y) cells.
PAPER_2UAV_DEVICES: tuple[Cell, ...] = (
    (3, 1), (7, 2), (6, 7), (1, 6), (7, 5), (8, 5), (9, 1), (6, 1), (4, 7), (2, 3),
)

#: Seed of the 3-UAV placement (the paper does not publish it); see :func:`seeded_placement`.
PAPER_3UAV_PLACEMENT_SEED = 2024

#: The 15 devices of the 3-UAV scenario: ``seeded_placement(15, 10, 2024)``, written out so that
#: the preset does not depend on numpy's generator staying the same.
PAPER_3UAV_DEVICES: tuple[Cell, ...] = (
    (4, 7), (6, 1), (3, 1), (7, 0), (0, 2), (6, 8), (4, 9), (3, 8),
    (0, 9), (8, 9), (8, 5), (9, 1), (8, 2), (5, 8), (8, 0),
)


def seeded_placement(n_devices: int, grid_size: int, seed: int) -> tuple[Cell, ...]:
    """``n_devices`` distinct cells drawn uniformly from the grid: cell index c -> (c % G, c // G)."""
    cells = np.random.default_rng(seed).choice(grid_size * grid_size, n_devices, replace=False)
    return tuple((int(c % grid_size), int(c // grid_size)) for c in cells)


PRESETS: dict[str, EnvConfig] = {
    # Fig. 4 uses P_risk = 100 on this scenario; Fig. 5 uses lambda / 4.
    "paper-2uav": EnvConfig(n_uavs=2, devices=PAPER_2UAV_DEVICES, risk_penalty=100.0),
    # Table III and Fig. 8 use P_risk = lambda / 2.5 = 200; Fig. 7 uses 300.
    "paper-3uav": EnvConfig(n_uavs=3, devices=PAPER_3UAV_DEVICES, risk_penalty=200.0),
}


def get_preset(name: str) -> EnvConfig:
    """The preset config called ``name``; an unknown name lists the known ones."""
    if name not in PRESETS:
        close = difflib.get_close_matches(name, list(PRESETS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"scenario: unknown name {name!r}{hint}; known: {', '.join(PRESETS)}")
    return PRESETS[name]


def resolve(scenario: str | EnvConfig = "paper-2uav", **overrides: object) -> EnvConfig:
    """A preset (by name) or a given config, with ``overrides`` applied and validated."""
    base = scenario if isinstance(scenario, EnvConfig) else get_preset(scenario)
    return base.replace(**overrides) if overrides else base
