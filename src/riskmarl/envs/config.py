"""The parameters of the UAV / IoT grid world (Sec. VI-A of the paper).

Every constant behind the paper's figures is a named, documented field of :class:`EnvConfig`.
The presets in :mod:`riskmarl.envs.presets` fill them with the values of the published
experiments; ``docs/environment.md`` lists where those differ from the paper's text.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from dataclasses import dataclass
from typing import Any

from riskmarl.errors import ConfigError
from riskmarl.validation import check_int, check_number, replace_config

Cell = tuple[int, int]

#: Directions of the movement part of an action: index -> (dx, dy) in cells (before scaling by
#: :attr:`EnvConfig.move_cells`). 0 = hover, 1 = +x, 2 = -x, 3 = +y, 4 = -y.
DIRECTIONS: tuple[Cell, ...] = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1))
N_DIRECTIONS = len(DIRECTIONS)

# ---- bounds of the fields (``docs/environment.md``, "Bounds"). Each field's docstring states its own.
MAX_UAVS = 64
MAX_DEVICES = 1000
MAX_GRID_SIZE = 1000
#: Entries of ``risk_cells`` (before the grid check): the cells of the largest grid.
MAX_RISK_CELLS = MAX_GRID_SIZE**2
MAX_AOI = 10**6
MAX_EPISODE_LENGTH = 100_000
MAX_CELL_SIZE_M = 1e4
MAX_UAV_HEIGHT_M = 2e4
MIN_CHANNEL_GAIN, MAX_CHANNEL_GAIN = 1e-12, 1.0
MAX_NOISE_POWER_W = 1e-3
MIN_BANDWIDTH_HZ, MAX_BANDWIDTH_HZ = 1.0, 1e12
MIN_PACKET_BITS, MAX_PACKET_BITS = 1.0, 1e12
#: E / B, the spectral efficiency a transmission needs (bits per hertz per step): the power grows
#: as 2^(E/B) - 1, so more than 64 is beyond any physical link and overflows the power.
MAX_BITS_PER_HZ = 64.0
MAX_POWER_WEIGHT = 1e9
MAX_RISK_PENALTY = 1e12
#: Entries of the precomputed power table ``grid_size^2 x (M + 1)`` (float64): 2^26 = 512 MiB.
MAX_POWER_TABLE_ENTRIES = 2**26
#: The worst cost of one step must stay below this, so that rewards (float32 in datasets) and
#: their episode sums (up to MAX_EPISODE_LENGTH steps) are finite: 1e30 x 1e5 < 3.4e38.
MAX_STEP_COST = 1e30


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
    """I, the number of UAVs (agents). Unit: count, 1 .. 64."""

    devices: tuple[Cell, ...] = ((3, 1), (7, 2), (6, 7), (1, 6), (7, 5), (8, 5), (9, 1), (6, 1), (4, 7), (2, 3))
    """Cells (x, y) of the M IoT devices, fixed for the scenario: 1 .. 1000 distinct cells of the grid,
    with grid_size^2 x (M + 1) <= 2^26 (the power table). Unit: grid cells."""

    grid_size: int = 10
    """Side of the square grid; cells have integer coordinates 0 .. grid_size - 1. Unit: cells, 1 .. 1000."""

    cell_size_m: float = 100.0
    """L_c, the side of one cell. Unit: metres, in (0, 10000]."""

    uav_height_m: float = 100.0
    """h, the flying height of every UAV. Unit: metres, in [0, 20000] (high-altitude platforms fly at 20 km)."""

    channel_gain_1m: float = 1e-3
    """g_0, the channel gain at the reference distance of 1 m (eq. (28)). Linear, in [1e-12, 1]
    (-120 dB .. 0 dB); 1e-3 is -30 dB."""

    noise_power_w: float = 1e-12
    """sigma^2, the receiver noise power (eq. (29)). Unit: watts, in [0, 1e-3] (at most 0 dBm)."""

    bandwidth_hz: float = 1e6
    """B, the uplink bandwidth (eq. (29)). Unit: hertz, in [1, 1e12]; packet_bits / bandwidth_hz <= 64."""

    packet_bits: float = 5e6
    """E, the size of one status update (eq. (29)). Unit: bits, in [1, 1e12]; packet_bits / bandwidth_hz <= 64."""

    power_weight: float = 500.0
    """lambda, the weight of the transmit powers in the reward (eq. (30)). Unit: 1 / watt, in [0, 1e9]."""

    aoi_max: int = 100
    """A_max, the cap of every device's age of information (eq. (27)). Unit: time steps, 1 .. 10^6."""

    episode_length: int = 100
    """Steps per episode; the last step ends the episode. Unit: time steps, 1 .. 100000."""

    risk_cells: tuple[Cell, ...] = rectangle(3, 6, 2, 6)
    """Cells (x, y) of the risk region, inside the grid, leaving at least one cell outside (at most
    grid_size^2 - 1 distinct ones, 1000^2 entries). UAVs never start in it. Unit: grid cells."""

    p_risk: float = 0.1
    """p_risk, the probability that a UAV in the risk region draws the penalty, per UAV and step, in [0, 1]."""

    risk_penalty: float = 100.0
    """P_risk, added to the power term for each penalty drawn (not multiplied by lambda), in [0, 1e12]."""

    move_cells: int = 2
    """Cells travelled by one move action, 0 .. grid_size. The published experiments use 2; the paper's text 1."""

    time_limit_is_terminal: bool = True
    """If true (as published), the last step of an episode is a termination (no bootstrapping);
    if false, it is a truncation."""

    def __post_init__(self) -> None:
        # Scalars first, so that nothing is built from an out-of-range value (a huge grid or
        # UAV count); then the cells (JSON gives lists: normalised so that the config is hashable).
        self._validate_scalars()
        object.__setattr__(self, "devices", _as_cells("devices", self.devices, MAX_DEVICES, str(MAX_DEVICES)))
        object.__setattr__(self, "risk_cells", _as_cells("risk_cells", self.risk_cells, MAX_RISK_CELLS, "1000^2"))
        self._validate_cells()
        self._validate_combined()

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
    def _validate_scalars(self) -> None:
        check_int("n_uavs", self.n_uavs, 1, MAX_UAVS)
        check_int("grid_size", self.grid_size, 1, MAX_GRID_SIZE)
        check_int("aoi_max", self.aoi_max, 1, MAX_AOI)
        check_int("episode_length", self.episode_length, 1, MAX_EPISODE_LENGTH)
        try:
            check_int("move_cells", self.move_cells, 0, self.grid_size)
        except ConfigError as exc:
            raise ConfigError(f"{exc} (at most grid_size)") from None
        check_number("cell_size_m", self.cell_size_m, 0.0, MAX_CELL_SIZE_M, low_open=True)
        check_number("uav_height_m", self.uav_height_m, 0.0, MAX_UAV_HEIGHT_M)
        check_number("channel_gain_1m", self.channel_gain_1m, MIN_CHANNEL_GAIN, MAX_CHANNEL_GAIN)
        check_number("noise_power_w", self.noise_power_w, 0.0, MAX_NOISE_POWER_W)
        check_number("bandwidth_hz", self.bandwidth_hz, MIN_BANDWIDTH_HZ, MAX_BANDWIDTH_HZ)
        check_number("packet_bits", self.packet_bits, MIN_PACKET_BITS, MAX_PACKET_BITS)
        check_number("power_weight", self.power_weight, 0.0, MAX_POWER_WEIGHT)
        check_number("risk_penalty", self.risk_penalty, 0.0, MAX_RISK_PENALTY)
        check_number("p_risk", self.p_risk, 0.0, 1.0)
        if not isinstance(self.time_limit_is_terminal, bool):
            raise ConfigError(f"time_limit_is_terminal: {self.time_limit_is_terminal!r} is not a boolean")

    def _validate_cells(self) -> None:
        if self.n_devices == 0:
            raise ConfigError("devices: the scenario has no device; allowed: at least one (x, y) cell")
        for name in ("devices", "risk_cells"):
            cells = getattr(self, name)
            for i, (x, y) in enumerate(cells):
                if not (0 <= x < self.grid_size and 0 <= y < self.grid_size):
                    g = self.grid_size
                    raise ConfigError(
                        f"{name}[{i}]: cell ({_short(x)}, {_short(y)}) is outside the {g}x{g} grid; "
                        f"allowed: 0 <= x, y <= {g - 1}"
                    )
        if len(set(self.devices)) != len(self.devices):
            dup = next(c for c in self.devices if self.devices.count(c) > 1)
            raise ConfigError(f"devices: cell {dup} holds more than one device; allowed: distinct cells")
        if len(set(self.risk_cells)) >= self.grid_size**2:
            raise ConfigError(
                f"risk_cells: the risk region covers all {self.grid_size**2} cells, so no UAV can start "
                "outside it; allowed: leave at least one cell outside the region"
            )

    def _validate_combined(self) -> None:
        """Bounds that join fields: the needed spectral efficiency, the power table, the step cost."""
        ratio = self.packet_bits / self.bandwidth_hz
        if ratio > MAX_BITS_PER_HZ:
            raise ConfigError(
                f"packet_bits / bandwidth_hz: {ratio:g} bits per hertz is out of range; allowed: at most "
                f"{MAX_BITS_PER_HZ:g} (the power grows as 2^(E/B) - 1)"
            )
        entries = self.grid_size**2 * (self.n_devices + 1)
        if entries > MAX_POWER_TABLE_ENTRIES:
            raise ConfigError(
                f"grid_size x grid_size x (M + 1): {self.grid_size} x {self.grid_size} x {self.n_devices + 1} "
                f"power-table entries = {entries} is out of range; allowed: at most 2^26 = {MAX_POWER_TABLE_ENTRIES} "
                "(fewer devices or a smaller grid)"
            )
        cost = self.worst_step_cost
        if not cost <= MAX_STEP_COST:
            raise ConfigError(
                f"worst step cost lambda I P_max + I P_risk + A_max = {cost:.3g} is out of range; allowed: at most "
                f"{MAX_STEP_COST:g} (so that rewards stay finite in float32): lower power_weight, risk_penalty, "
                "uav_height_m, cell_size_m, noise_power_w or packet_bits / bandwidth_hz, or raise channel_gain_1m"
            )

    @property
    def worst_step_cost(self) -> float:
        """An upper bound of one step's cost: every UAV serves a device across the grid's diagonal
        (``P_max = power_factor (h^2 + L_c^2 2 (G - 1)^2)``) and draws the penalty, with every AoI at A_max."""
        d2 = 2.0 * (self.grid_size - 1) ** 2
        p_max = self.power_factor * (self.uav_height_m**2 + self.cell_size_m**2 * d2)
        return self.n_uavs * (self.power_weight * p_max + self.risk_penalty) + self.aoi_max


def _short(v: int) -> str:
    text = str(v)
    return text if len(text) <= 24 else f"{text[:12]}...({len(text)} digits)"


def _as_cells(name: str, value: Any, limit: int, limit_text: str) -> tuple[Cell, ...]:
    """``value`` as a tuple of integer ``(x, y)`` cells; at most ``limit`` of them, every coordinate finite."""
    try:
        items = value if isinstance(value, list | tuple) else tuple(value)
    except TypeError:
        raise ConfigError(f"{name}: {value!r} is not a list of (x, y) cells") from None
    if len(items) > limit:
        what = "devices" if name == "devices" else "cells"
        raise ConfigError(f"{name}: {len(items)} {what}; allowed: at most {limit_text}")
    try:
        if any(len(c) != 2 for c in items):
            raise ValueError
        cells = tuple((c[0], c[1]) for c in items)
    except (TypeError, ValueError, IndexError, KeyError):
        raise ConfigError(f"{name}: {str(value)[:200]} is not a list of (x, y) cells") from None
    for i, cell in enumerate(cells):
        for v in cell:
            integral = isinstance(v, numbers.Integral) or (
                isinstance(v, numbers.Real) and math.isfinite(v) and float(v).is_integer()
            )
            if isinstance(v, bool) or not integral:
                raise ConfigError(f"{name}[{i}]: {items[i]!r} is not a pair of finite integer cell coordinates")
    return tuple((int(x), int(y)) for x, y in cells)


__all__ = ["DIRECTIONS", "N_DIRECTIONS", "Cell", "EnvConfig", "rectangle"]
