"""One step of the UAV / IoT grid world as a pure function of arrays (Sec. VI-A of the paper).

:func:`transition` is the environment's model, written once: :class:`~riskmarl.envs.VectorUAVEnv`
steps with it, and the importer of the published code's CSV datasets
(:mod:`riskmarl.data.published`) checks every row with it. It holds no state: the tables it reads
(:class:`UAVTables`, built once from an :class:`~riskmarl.envs.EnvConfig`) are read-only, its
inputs are never written, and its outputs (:class:`Transition`) are new arrays.

One step, in the order of the published experiments, for a batch of ``B`` transitions with ``I``
UAVs and ``M`` devices:

1. every device's age of information grows, ``A^m <- min(A^m + 1, A_max)`` (eq. (27),
   ``AoI_update``);
2. every UAV moves ``move_cells`` cells in its direction, clipped to the grid;
3. a UAV whose new cell is in the risk region suffers a risk event when its uniform draw is below
   ``p_risk`` (each UAV draws on its own), or as observed (``risk_event``);
4. the device a UAV serves transmits with power ``P = (2^(E/B) - 1) sigma^2 (h^2 + (L_c d)^2) / g_0``
   (eq. (29), ``Tx_P_1``, with the line-of-sight gain of eq. (28), ``ch_gain_d``), ``d`` the
   Euclidean distance in cells between the UAV's new cell and the device, and its AoI is set to 1
   (eq. (27)); several UAVs may serve one device, each paying its own power;
5. the team reward is ``r = -mean_m A^m - (lambda sum P + k P_risk)`` (eq. (30), ``Reward_fn``,
   plus the risk penalty of its text, per UAV as in the published code; ``k`` the risk events of
   the step), and the paper's test-return term is ``-mean_m A^m - (lambda sum P + k P_risk) / I``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from riskmarl.envs.config import DIRECTIONS, N_DIRECTIONS, EnvConfig


def power_table(config: EnvConfig) -> np.ndarray:
    """Transmit power in watts of device m served from cell (x, y): array ``[G, G, M + 1]``.

    Eq. (29) with the LoS gain of eq. (28): ``P = (2^(E/B) - 1) sigma^2 (h^2 + (L_c d)^2) / g_0``.
    The last column (the "no device" action) is 0.
    """
    g = config.grid_size
    xs, ys = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")  # [G, G]
    dev = np.asarray(config.devices, dtype=np.float64)  # [M, 2]
    d2 = (xs[..., None] - dev[:, 0]) ** 2 + (ys[..., None] - dev[:, 1]) ** 2  # [G, G, M] cells^2
    power = config.power_factor * (config.uav_height_m**2 + config.cell_size_m**2 * d2)
    return np.concatenate([power, np.zeros((g, g, 1))], axis=-1)


def risk_mask(config: EnvConfig) -> np.ndarray:
    """``[G, G]`` bool: the cells of the risk region."""
    mask = np.zeros((config.grid_size, config.grid_size), dtype=bool)
    for x, y in config.risk_cells:
        mask[x, y] = True
    return mask


@dataclass(frozen=True, eq=False)
class UAVTables:
    """What :func:`transition` needs of a scenario, computed once (:meth:`from_config`); the arrays
    are read-only."""

    power: np.ndarray
    """``[G, G, M + 1]`` float64: the power in watts of each device served from each cell
    (:func:`power_table`); the last column, "no device", is 0."""
    risk_mask: np.ndarray
    """``[G, G]`` bool: the cells of the risk region."""
    moves: np.ndarray
    """``[5, 2]`` int64: the move of each direction in cells (``DIRECTIONS * move_cells``)."""
    n_uavs: int
    """I."""
    n_devices: int
    """M."""
    grid_max: int
    """``grid_size - 1``, the largest cell coordinate."""
    aoi_max: int
    """A_max."""
    power_weight: float
    """lambda."""
    risk_penalty: float
    """P_risk."""
    p_risk: float
    """The probability of a risk event of a UAV in the risk region."""

    @classmethod
    def from_config(cls, config: EnvConfig) -> UAVTables:
        arrays = (
            power_table(config),
            risk_mask(config),
            np.asarray(DIRECTIONS, dtype=np.int64) * config.move_cells,
        )
        for a in arrays:
            a.setflags(write=False)
        return cls(
            *arrays,
            n_uavs=config.n_uavs,
            n_devices=config.n_devices,
            grid_max=config.grid_size - 1,
            aoi_max=config.aoi_max,
            power_weight=config.power_weight,
            risk_penalty=config.risk_penalty,
            p_risk=config.p_risk,
        )


class Transition(NamedTuple):
    """The outcome of one step of ``B`` transitions (:func:`transition`), immutable (a named tuple:
    it is built at every step of the environment, and a tuple is the cheapest record to build)."""

    pos: np.ndarray
    """``[B, I, 2]`` int64: the UAVs' new cells (x, y)."""
    aoi: np.ndarray
    """``[B, M + 1]`` int64: the new AoI; column M belongs to the "no device" action and means nothing."""
    in_risk: np.ndarray
    """``[B, I]`` bool: the UAV's new cell is in the risk region."""
    risk_event: np.ndarray
    """``[B, I]`` bool: the UAV suffered a risk event."""
    sum_power_w: np.ndarray
    """``[B]`` float64: the sum of the served devices' powers in watts (eq. (29))."""
    sum_power: np.ndarray
    """``[B]`` float64: lambda times ``sum_power_w``."""
    penalty: np.ndarray
    """``[B]`` float64: ``P_risk`` times the number of risk events."""
    mean_aoi: np.ndarray
    """``[B]`` float64: the mean of the M new AoI."""
    reward: np.ndarray
    """``[B]`` float64: the team reward ``-mean_aoi - (sum_power + penalty)`` (eq. (30) with the penalty)."""
    test_reward: np.ndarray
    """``[B]`` float64: the paper's test-return term ``-mean_aoi - (sum_power + penalty) / I``."""


def transition(
    tables: UAVTables,
    pos: np.ndarray,
    aoi: np.ndarray,
    actions: np.ndarray,
    *,
    risk_draws: np.ndarray | None = None,
    risk_event: np.ndarray | None = None,
) -> Transition:
    """One step of every row (the module docstring; eqs. (27)-(30)).

    Args:
        tables: the scenario's :class:`UAVTables`.
        pos: ``[B, I, 2]`` int64, the UAVs' cells before the step, each in the grid.
        aoi: ``[B, M + 1]`` int64, the AoI before the step, each in ``[1, A_max]`` (column M is
            the "no device" action's and means nothing).
        actions: ``[B, I]`` int64, each in ``[0, 5 (M + 1))``: device ``a // 5``, direction ``a % 5``.
        risk_draws: ``[B, I]`` uniform numbers in [0, 1): a UAV in the risk region suffers a risk
            event where its draw is below ``p_risk`` (how the environment steps).
        risk_event: ``[B, I]`` bool, the observed risk events instead of draws (each UAV flagged
            must be in the risk region after the move; not checked).

    Exactly one of ``risk_draws`` and ``risk_event`` is given. The inputs are trusted (the
    environment and the importer check them first) and never written.
    """
    if risk_draws is not None and risk_event is not None:
        raise TypeError("transition(): give one of risk_draws and risk_event, not both")
    device = actions // N_DIRECTIONS  # [B, I]; value M = no device
    direction = actions % N_DIRECTIONS  # [B, I]

    new_aoi = aoi + 1  # [B, M + 1]
    np.minimum(new_aoi, tables.aoi_max, out=new_aoi)
    new_pos = pos + tables.moves[direction]  # [B, I, 2]
    np.clip(new_pos, 0, tables.grid_max, out=new_pos)
    x, y = new_pos[..., 0], new_pos[..., 1]

    in_risk = tables.risk_mask[x, y]  # [B, I]
    if risk_draws is not None:
        risk_event = in_risk & (risk_draws < tables.p_risk)
    elif risk_event is None:
        raise TypeError("transition(): give one of risk_draws and risk_event")
    sum_power_w = tables.power[x, y, device].sum(axis=1)  # [B] watts
    new_aoi[_rows(len(new_aoi)), device] = 1
    mean_aoi = new_aoi[:, : tables.n_devices].mean(axis=1)  # [B]
    sum_power, penalty, reward, test_reward = _rewards(tables, mean_aoi, sum_power_w, risk_event)
    return Transition(
        new_pos, new_aoi, in_risk, risk_event, sum_power_w, sum_power, penalty, mean_aoi, reward, test_reward
    )


def with_risk_events(tables: UAVTables, step: Transition, risk_event: np.ndarray) -> Transition:
    """``step`` with other risk events ``[B, I]`` bool: the penalty and both rewards recomputed
    (eq. (30) with the penalty), the rest unchanged. The importer uses it for the events it infers
    from the rewards of a step first computed without events."""
    sum_power, penalty, reward, test_reward = _rewards(tables, step.mean_aoi, step.sum_power_w, risk_event)
    return step._replace(
        risk_event=risk_event, sum_power=sum_power, penalty=penalty, reward=reward, test_reward=test_reward
    )


@functools.lru_cache(maxsize=16)
def _rows(b: int) -> np.ndarray:
    """``[b, 1]`` int64 ``0 .. b - 1`` (read-only), the row index of a batch's fancy indexing; built once
    per batch size, since the environment steps the same batch size every time."""
    rows = np.arange(b)[:, None]
    rows.setflags(write=False)
    return rows


def _rewards(
    tables: UAVTables, mean_aoi: np.ndarray, sum_power_w: np.ndarray, risk_event: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(sum_power, penalty, reward, test_reward)``: eq. (30) with the risk penalty, and the
    paper's test-return term (the cost divided by I)."""
    sum_power = tables.power_weight * sum_power_w  # [B]
    penalty = tables.risk_penalty * risk_event.sum(axis=1)  # [B]
    cost = sum_power + penalty
    return sum_power, penalty, -mean_aoi - cost, -mean_aoi - cost / tables.n_uavs


__all__ = ["Transition", "UAVTables", "power_table", "risk_mask", "transition", "with_risk_events"]
