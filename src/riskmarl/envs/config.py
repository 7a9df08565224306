"""The parameters of the UAV / IoT grid world (Sec. VI-A of the paper).

Every constant behind the paper's figures is a named, documented field of :class:`EnvConfig`.
The presets in :mod:`riskmarl.envs.presets` fill them with the values of the published
experiments; ``docs/environment.md`` lists where those differ from the paper's text.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from riskmarl.errors import ConfigError
from riskmarl.validation import check_int, check_number, replace_config

Cell = tuple[int, int]

#: Directions of the movement part of an action: index -> (dx, dy) in cells (before scaling by
#: :attr:`EnvConfig.move_cells`). 0 = hover, 1 = +x, 2 = -x, 3 = +y, 4 = -y.
DIRECTIONS: tuple[Cell, ...] = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1))
N_DIRECTIONS = len(DIRECTIONS)


def rectangle(x_min: int, x_max: int, y_min: int, y_max: int) -> tuple[Cell, ...]:
    """All cells (x, y) with x_min <= x <= x_max and y_min <= y <= y_max, row by row."""
    return tuple((x, y) for y in range(y_min, y_max + 1) for x in range(x_min, x_max + 1))


@dataclass(frozen=True)
class EnvConfig:
    """One scenario of the grid world. Frozen and validated on construction.

    The action of one UAV is an integer ``a`` in ``[0, 5 (M + 1))``: it serves device ``a // 5``
    (device ``M`` means "serve no device") and moves in direction ``a % 5``
    (0 = hover, 1 = +x, 2 = -x, 3 = +y, 4 = -y) by :attr:`move_cells` cells, clipped to the grid.
    """

    n_uavs: int = 2
    """I, the number of UAVs (agents). Unit: count, >= 1."""

    devices: tuple[Cell, ...] = ((3, 1), (7, 2), (6, 7), (1, 6), (7, 5), (8, 5), (9, 1), (6, 1), (4, 7), (2, 3))
    """Cells (x, y) of the M IoT devices, fixed for the scenario. Unit: grid cells."""

    grid_size: int = 10
    """Side of the square grid; cells have integer coordinates 0 .. grid_size - 1. Unit: cells."""

    cell_size_m: float = 100.0
    """L_c, the side of one cell. Unit: metres."""

    uav_height_m: float = 100.0
    """h, the flying height of every UAV. Unit: metres."""

    channel_gain_1m: float = 1e-3
    """g_0, the channel gain at the reference distance of 1 m (eq. (28)). Linear; 1e-3 is -30 dB."""

    noise_power_w: float = 1e-12
    """sigma^2, the receiver noise power (eq. (29)). Unit: watts."""

    bandwidth_hz: float = 1e6
    """B, the uplink bandwidth (eq. (29)). Unit: hertz."""

    packet_bits: float = 5e6
    """E, the size of one status update (eq. (29)). Unit: bits."""

    power_weight: float = 500.0
    """lambda, the weight of the transmit powers in the reward (eq. (30)). Unit: 1 / watt."""

    aoi_max: int = 100
    """A_max, the cap of every device's age of information (eq. (27)). Unit: time steps."""

    episode_length: int = 100
    """Steps per episode; the last step ends the episode. Unit: time steps."""

    risk_cells: tuple[Cell, ...] = rectangle(3, 6, 2, 6)
    """Cells (x, y) of the risk region. UAVs never start in it. Unit: grid cells."""

    p_risk: float = 0.1
    """p_risk, the probability that a UAV in the risk region draws the penalty, per UAV and step."""

    risk_penalty: float = 100.0
    """P_risk, added to the power term for each penalty drawn (not multiplied by lambda)."""

    move_cells: int = 2
    """Cells travelled by one move action. The published experiments use 2; the paper's text 1."""

    time_limit_is_terminal: bool = True
    """If true (as published), the last step of an episode is a termination (no bootstrapping);
    if false, it is a truncation."""

    def __post_init__(self) -> None:
        # Normalise sequences (JSON gives lists) so that the frozen config is hashable.
        object.__setattr__(self, "devices", _as_cells("devices", self.devices))
        object.__setattr__(self, "risk_cells", _as_cells("risk_cells", self.risk_cells))
        self._validate()

    # ------------------------------------------------------------------ derived quantities
    @property
    def n_devices(self) -> int:
        """M, the number of devices."""
        return len(self.devices)

    @property
    def n_actions(self) -> int:
        """Actions per UAV: 5 directions x (M devices + "no device")."""
        return N_DIRECTIONS * (self.n_devices + 1)

    @property
    def state_dim(self) -> int:
        """Length of the state vector [x_1, y_1, ..., x_I, y_I, A_1, ..., A_M] = 2 I + M."""
        return 2 * self.n_uavs + self.n_devices

    @property
    def power_factor(self) -> float:
        """(2^(E/B) - 1) sigma^2 / g_0, so that P = power_factor * (h^2 + (L_c d)^2) (eq. (29))."""
        return (2.0 ** (self.packet_bits / self.bandwidth_hz) - 1.0) * self.noise_power_w / self.channel_gain_1m

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of every field (cells as lists)."""
        out = dataclasses.asdict(self)
        out["devices"] = [list(c) for c in self.devices]
        out["risk_cells"] = [list(c) for c in self.risk_cells]
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        """Build a config from :meth:`to_dict` output; unknown keys raise :class:`ConfigError`."""
        return replace_config(cls(), **data)

    def replace(self, **overrides: Any) -> EnvConfig:
        """A copy with some fields changed, validated; unknown names raise :class:`ConfigError`."""
        return replace_config(self, **overrides)

    # ------------------------------------------------------------------ validation
    def _validate(self) -> None:
        check_int("n_uavs", self.n_uavs, minimum=1)
        check_int("grid_size", self.grid_size, minimum=1)
        check_int("aoi_max", self.aoi_max, minimum=1)
        check_int("episode_length", self.episode_length, minimum=1)
        check_int("move_cells", self.move_cells, minimum=0)
        for name in ("cell_size_m", "channel_gain_1m", "bandwidth_hz", "packet_bits"):
            check_number(name, getattr(self, name), 0.0, low_open=True)
        for name in ("uav_height_m", "noise_power_w", "power_weight", "risk_penalty"):
            check_number(name, getattr(self, name), 0.0)
        check_number("p_risk", self.p_risk, 0.0)
        if not 0.0 <= float(self.p_risk) <= 1.0:
            raise ConfigError(f"p_risk: {self.p_risk!r} is not a probability; allowed: a number in [0, 1]")
        if not isinstance(self.time_limit_is_terminal, bool):
            raise ConfigError(f"time_limit_is_terminal: {self.time_limit_is_terminal!r} is not a boolean")
        if self.n_devices == 0:
            raise ConfigError("devices: the scenario has no device; allowed: at least one (x, y) cell")
        for name in ("devices", "risk_cells"):
            cells = getattr(self, name)
            for i, (x, y) in enumerate(cells):
                if not (0 <= x < self.grid_size and 0 <= y < self.grid_size):
                    raise ConfigError(
                        f"{name}[{i}]: cell ({x}, {y}) is outside the {self.grid_size}x{self.grid_size} grid; "
                        f"allowed: 0 <= x, y <= {self.grid_size - 1}"
                    )
        if len(set(self.devices)) != len(self.devices):
            dup = next(c for c in self.devices if self.devices.count(c) > 1)
            raise ConfigError(f"devices: cell {dup} holds more than one device; allowed: distinct cells")
        if len(set(self.risk_cells)) >= self.grid_size**2:
            raise ConfigError(
                f"risk_cells: the risk region covers all {self.grid_size**2} cells, so no UAV can start "
                "outside it; allowed: leave at least one cell outside the region"
            )


def _as_cells(name: str, value: Any) -> tuple[Cell, ...]:
    try:
        cells = tuple((c[0], c[1]) for c in value)
        if any(len(c) != 2 for c in value):
            raise ValueError
    except (TypeError, ValueError, IndexError, KeyError):
        raise ConfigError(f"{name}: {value!r} is not a list of (x, y) cells") from None
    for i, (x, y) in enumerate(cells):
        for v in (x, y):
            if isinstance(v, bool) or not isinstance(v, int | float) or float(v) != int(v):
                raise ConfigError(f"{name}[{i}]: {value[i]!r} is not a pair of integer cell coordinates")
    return tuple((int(x), int(y)) for x, y in cells)


__all__ = ["DIRECTIONS", "N_DIRECTIONS", "Cell", "EnvConfig", "rectangle"]
