"""Import the published code's CSV datasets as checked riskmarl datasets.

The authors' code (Eslam211/Conservative-and-Distributional-MARL) writes its offline datasets as a
pandas CSV: a header ``,0,1,...,K-1``, then one line per transition with the row index of the
run's experience and ``K = 2 S + I + 2`` numbers (``S = 2 I + M``)::

    index, x_1, y_1, ..., x_I, y_I, A_1 .. A_M,  a_1 .. a_I,  r,  x'_1 .. A'_M,  done

:func:`import_published_csv` reads such a file and checks **every row** against the model of the
environment, :func:`riskmarl.envs.dynamics.transition` (the function the environment steps with), for
the given scenario (``docs/datasets.md``, "Importing the published
code's datasets"):

- the cells are numbers (``[+-]digits[.digits][e[+-]digits]``: no ``nan``, ``inf`` or ``1_0``),
  the index is consecutive integers, states are integer cells of the grid and integer AoI in
  ``[1, A_max]``, actions integers in ``[0, 5 (M + 1))``, ``done`` 0 or 1;
- the next state follows from the state and the joint action: every UAV moves ``move_cells`` cells
  in its direction, clipped to the grid; every AoI becomes ``min(A + 1, A_max)``, then 1 for the
  devices served;
- the reward is the deterministic part ``-mean AoI' - lambda sum P`` minus ``k P_risk`` for an
  integer ``k`` between 0 and the number of UAVs whose new cell is in the risk region (the risk
  events are random; ``k`` is inferred), within :data:`REWARD_RTOL` ``* max(1, |r|)``;
- episodes are consistent with ``done``: within an episode the next state is the next row's state,
  the row after ``done`` is a start state (every AoI 1, no UAV in the risk region), and every
  episode that starts inside the file has exactly ``episode_length`` rows.

The first failure raises :class:`~riskmarl.errors.DatasetError` with one line
``FILE: row INDEX (line L): FIELD: expected ..., found ...`` (``INDEX`` is the CSV's row index);
with several failing rows, the earliest row is named.

The infos are the model's (as :class:`~riskmarl.envs.VectorUAVEnv` reports them), with the inferred
risk events: ``penalty = k P_risk`` and ``test_reward = -mean AoI' - (lambda sum P + penalty) / I``. The CSV
knows only the *number* ``k`` of risk events of a row, not which UAV drew them: ``risk_event``
flags the first ``k`` UAVs (in UAV order) whose new cell is in the risk region, so that its row sums
are the counts. The provenance (source file and its SHA-256, format, rows, scenario and overrides,
what was inferred) goes to ``metadata["source"]``.
"""

from __future__ import annotations

import array
import csv
import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple, get_args

import numpy as np

from riskmarl import __version__
from riskmarl.data.dataset import (
    FORMAT_NAME,
    FORMAT_VERSION,
    OfflineDataset,
    arrays_sha256,
    validate_dataset,
)
from riskmarl.envs import EnvConfig, resolve
from riskmarl.envs.config import N_DIRECTIONS
from riskmarl.envs.dynamics import Transition, UAVTables, transition, with_risk_events
from riskmarl.errors import ConfigError, DatasetError
from riskmarl.io import file_sha256
from riskmarl.text import printable

ImportFormat = Literal["published-csv"]
IMPORT_FORMATS: tuple[str, ...] = get_args(ImportFormat)

#: Where the files of the ``published-csv`` format come from.
PUBLISHED_CODE = "published code (Eslam211/Conservative-and-Distributional-MARL)"

#: Relative tolerance of the reward check: ``|r - (deterministic part - k P_risk)| <= REWARD_RTOL *
#: max(1, |r|)``. The published code writes rewards with Python's ``repr`` (17 significant digits,
#: the exact float64); its float64 arithmetic differs from ours by at most 1.2e-13 (5.8e-16
#: relative) on the real 4,800-row file. 1e-6 also admits rewards that went through float32
#: (relative rounding 6e-8) or were written with 7 significant digits, and is far below what a
#: wrong row changes: in the paper's scenarios one AoI step moves the reward by 1 / M = 0.1 and one
#: cell of distance (d^2 by 1) moves lambda P by 0.155.
REWARD_RTOL = 1e-6

#: Largest CSV file the importer reads (it keeps the rows in memory): 1 GiB, about 7 million rows
#: of paper-2uav (the published datasets have 1,800 and 4,800).
MAX_IMPORT_BYTES = 2**30

CREATED_BY = "riskmarl.data.import_published_csv"

RISK_EVENT_FLAGS = (
    "the CSV holds only the number k of risk events of a row (inferred from the reward); "
    "risk_event flags the first k UAVs, in UAV order, whose new cell is in the risk region"
)

#: What each direction does, as the next-state errors say it.
_MOVES = ("hovers", *(f"moves {d} by {{n}} cells, clipped to the grid" for d in ("+x", "-x", "+y", "-y")))

_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")


# ---------------------------------------------------------------------------------------- layout
def published_columns(env: EnvConfig) -> list[str]:
    """Names of the ``2 S + I + 2`` numbers of a row (after the index), in the file's order."""
    i, m = env.n_uavs, env.n_devices
    state = [f"{c}{u + 1}" for u in range(i) for c in ("x", "y")] + [f"A{d + 1}" for d in range(m)]
    return [
        *(f"state {name}" for name in state),
        *(f"action of UAV {u + 1}" for u in range(i)),
        "reward",
        *(f"next state {name}" for name in state),
        "done",
    ]


class _Layout(NamedTuple):
    """Column positions in the parsed array (column 0 is the index): :func:`_layout`."""

    s: int  # state_dim
    i: int  # n_uavs
    state: slice
    actions: slice
    reward: int
    next_state: slice
    done: int
    n_columns: int  # cells per line, the index included


def _layout(s: int, i: int) -> _Layout:
    """The columns of a scenario with state_dim ``s`` and ``i`` UAVs."""
    a = 1 + s + i  # the reward's column
    return _Layout(s, i, slice(1, 1 + s), slice(1 + s, a), a, slice(a + 1, a + 1 + s), a + 1 + s, a + 2 + s)


# ---------------------------------------------------------------------------------------- reading
def _fail(source: str, where: str, field: str, expected: object, found: object) -> DatasetError:
    text = f"{printable(source, 4096)}: {where}: {field}: expected {printable(expected)}, found {printable(found)}"
    return DatasetError(" ".join(text.split()))


def _columns_text(env: EnvConfig, layout: _Layout) -> str:
    return (
        f"{layout.n_columns} columns (the index, the state of {layout.s} = 2 I + M values, {layout.i} actions, "
        f"the reward, the next state, done; I = {env.n_uavs}, M = {env.n_devices})"
    )


def _read_csv(source: str, path: Path, env: EnvConfig, layout: _Layout) -> tuple[np.ndarray, np.ndarray]:
    """The rows as float64 ``[T, n_columns]`` (the index in column 0) and each row's line number [T]."""
    header = ["", *map(str, range(layout.n_columns - 1))]
    values = array.array("d")
    lines = array.array("q")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh, strict=True)
            first = next(reader, None)
            if first is None:
                raise _fail(
                    source, "line 1", "header", f"the header ',0,1,...,{layout.n_columns - 2}'", "an empty file"
                )
            if len(first) != layout.n_columns:
                raise _fail(source, "line 1", "header", _columns_text(env, layout), f"{len(first)} columns")
            if first != header:
                raise _fail(
                    source,
                    "line 1",
                    "header",
                    f"the published code's header ',0,1,...,{layout.n_columns - 2}'",
                    repr(",".join(first))[:80],
                )
            for cells in reader:
                line = reader.line_num
                where = _where_cells(cells, line)
                if len(cells) != layout.n_columns:
                    raise _fail(source, where, "columns", _columns_text(env, layout), f"{len(cells)} columns")
                for col, cell in enumerate(cells):
                    if _NUMBER.fullmatch(cell) is None:
                        name = "index" if col == 0 else f"{published_columns(env)[col - 1]} (column {col - 1})"
                        raise _fail(source, where, name, "a finite number", repr(cell))
                values.extend(float(cell) for cell in cells)
                lines.append(line)
    except DatasetError:
        raise
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        where = f"after line {lines[-1]}" if lines else "line 1"
        raise _fail(source, where, "file", "a readable UTF-8 CSV file", f"{type(exc).__name__}: {exc}") from None
    if not lines:
        raise _fail(source, "line 2", "rows", "at least one row after the header", "none")
    data = np.frombuffer(values, dtype=np.float64).reshape(-1, layout.n_columns)
    if not np.isfinite(data).all():  # e.g. 1e999 passes the pattern but overflows
        row, col = np.argwhere(~np.isfinite(data))[0]
        name = "index" if col == 0 else f"{published_columns(env)[col - 1]} (column {col - 1})"
        raise _fail(source, _where(data[row, 0], lines[row]), name, "a finite number", data[row, col])
    return data, np.frombuffer(lines, dtype=np.int64)


def _where_cells(cells: list[str], line: int) -> str:
    index = cells[0] if cells else ""
    return f"row {index} (line {line})" if re.fullmatch(r"\d{1,18}", index) else f"line {line}"


def _where(index: float, line: int) -> str:
    """``row INDEX (line L)``, or ``line L`` where the index is not an integer."""
    return f"row {_fmt(index)} (line {line})" if float(index).is_integer() else f"line {line}"


# ---------------------------------------------------------------------------------------- checks
@dataclass
class _Check:
    """Rows that fail one check (``bad`` [T]) and how to describe a failing row: (field, expected, found)."""

    bad: np.ndarray
    describe: Callable[[int], tuple[str, str, str]]


def _integral(a: np.ndarray) -> np.ndarray:
    return np.asarray(a == np.round(a))


def _fmt(v: float) -> str:
    return f"{v:g}" if float(v).is_integer() and abs(v) < 1e15 else repr(float(v))


@dataclass(frozen=True)
class _Model:
    """What the environment's model says about every row (float64 / int64, from sanitised inputs)."""

    step: Transition  # the step with the inferred risk events
    next_state: np.ndarray  # [T, S] float64
    deterministic: np.ndarray  # [T]: the reward without risk events, -mean AoI' - lambda sum P
    k: np.ndarray  # [T] int64: the inferred number of risk events
    k_low: np.ndarray  # [T]: the fewest risk events the model allows
    k_high: np.ndarray  # [T]: the most
    residual: np.ndarray  # [T]: |model reward - reward|


def _model(env: EnvConfig, tables: UAVTables, state: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> _Model:
    """The environment's step for every row, from clipped / rounded inputs (bad rows are reported by
    the range checks, which come first): first without risk events, then with the ``k`` events
    inferred from the reward, flagged on the first ``k`` UAVs in the risk region."""
    t, i, m, g = state.shape[0], env.n_uavs, env.n_devices, env.grid_size
    pos = np.clip(np.round(state[:, : 2 * i]), 0, g - 1).astype(np.int64).reshape(t, i, 2)  # [T, I, 2]
    aoi = np.ones((t, m + 1), dtype=np.int64)  # [T, M + 1]; column M is the "no device" action's
    aoi[:, :m] = np.clip(np.round(state[:, 2 * i :]), 1, env.aoi_max)
    acts = np.clip(np.round(actions), 0, env.n_actions - 1).astype(np.int64)  # [T, I]
    base = transition(tables, pos, aoi, acts, risk_event=np.zeros((t, i), dtype=bool))
    n_in = base.in_risk.sum(axis=1)
    k_low = n_in if env.p_risk == 1.0 else np.zeros_like(n_in)
    k_high = np.zeros_like(n_in) if env.p_risk == 0.0 else n_in
    if env.risk_penalty == 0.0:  # no penalty: the count cannot be seen in the reward
        k = k_low.copy()
    else:  # the count nearest to (deterministic - r) / P_risk within the range the model allows
        k = np.clip(np.rint((base.reward - rewards) / env.risk_penalty), k_low, k_high).astype(np.int64)
    step = with_risk_events(tables, base, base.in_risk & (np.cumsum(base.in_risk, axis=1) <= k[:, None]))
    next_state = np.concatenate([step.pos.reshape(t, 2 * i), step.aoi[:, :m]], axis=1).astype(np.float64)
    return _Model(step, next_state, base.reward, k, k_low, k_high, np.abs(step.reward - rewards))


def _start_state(env: EnvConfig, risk: np.ndarray, states: np.ndarray) -> np.ndarray:
    """[n] bool: every AoI is 1 and no UAV is in the risk region ``risk`` [G, G] (a state ``reset`` can give)."""
    i, g = env.n_uavs, env.grid_size
    pos = np.clip(np.round(states[:, : 2 * i]), 0, g - 1).astype(np.int64).reshape(-1, i, 2)
    return np.asarray((states[:, 2 * i :] == 1).all(axis=1) & ~risk[pos[..., 0], pos[..., 1]].any(axis=1))


def _episode_checks(env: EnvConfig, done: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, list[str], bool]:
    """Rows whose ``done`` flag contradicts the episode length, their messages, and whether the
    first row starts an episode (its first episode has exactly ``episode_length`` rows)."""
    t, length = done.size, env.episode_length
    bad = np.zeros(t, dtype=bool)
    why = [""] * t
    ends = np.flatnonzero(done == 1).tolist()
    first_starts = bool(ends and ends[0] + 1 == length)
    begin = 0
    for end in [*ends, None]:
        stop = t if end is None else end + 1  # the segment is rows begin .. stop - 1
        n_rows = stop - begin
        if begin == 0:
            if n_rows > length:
                row = length - 1
                bad[row] = True
                why[row] = (
                    f"1 by this row: an episode has {length} steps (episode_length), and the one of row "
                    f"{_fmt(index[0])} started there or before"
                )
        elif n_rows > length or (end is None and n_rows == length):
            row = begin + length - 1
            bad[row] = True
            why[row] = f"1 (the last of the {length} steps of the episode that starts at row {_fmt(index[begin])})"
        elif end is not None and n_rows < length:
            bad[end] = True
            why[end] = f"0 (step {n_rows} of the {length} steps of the episode that starts at row {_fmt(index[begin])})"
        if end is None:
            break
        begin = end + 1
    return bad, why, first_starts


def _state_text(v: np.ndarray) -> str:
    return "[" + ", ".join(_fmt(x) for x in v.tolist()) + "]"


def _checks(
    env: EnvConfig, tables: UAVTables, data: np.ndarray, layout: _Layout, model: _Model
) -> tuple[list[list[_Check]], bool]:
    """Every check, in two groups: those of one row (ranges, the model, the reward), then those of
    episodes (continuity, start states, lengths); within a group, in the order in which one row's
    problems are reported."""
    t, i, g, s = data.shape[0], env.n_uavs, env.grid_size, layout.s
    names = published_columns(env)
    index, state, actions = data[:, 0], data[:, layout.state], data[:, layout.actions]
    rewards, next_state, done = data[:, layout.reward], data[:, layout.next_state], data[:, layout.done]
    checks: list[_Check] = []

    # -- the index: consecutive integers -----------------------------------------------------------
    first = index[0]
    expected_index = first + np.arange(t)
    bad_index = ~_integral(index) | (index != expected_index) | (index < 0)
    checks.append(
        _Check(
            bad_index,
            lambda r: (
                "index",
                "an integer >= 0" if r == 0 else f"{_fmt(expected_index[r])} (consecutive rows of one run)",
                _fmt(index[r]),
            ),
        )
    )

    # -- states in the scenario's ranges -----------------------------------------------------------
    low = np.concatenate([np.zeros(2 * i), np.ones(env.n_devices)])
    high = np.concatenate([np.full(2 * i, g - 1), np.full(env.n_devices, env.aoi_max)])

    def range_check(block: np.ndarray, offset: int, lo: np.ndarray, hi: np.ndarray, what: Callable[[int], str]) -> None:
        bad_cells = ~_integral(block) | (block < lo) | (block > hi)

        def describe(r: int) -> tuple[str, str, str]:
            c = int(np.flatnonzero(bad_cells[r])[0])
            return f"{names[offset + c]} (column {offset + c})", what(c), _fmt(block[r, c])

        checks.append(_Check(np.asarray(bad_cells.any(axis=1)), describe))

    def state_what(c: int) -> str:
        if c < 2 * i:
            return f"an integer cell coordinate in [0, {g - 1}]"
        return f"an integer AoI in [1, {env.aoi_max}] (A_max)"

    range_check(state, 0, low, high, state_what)
    n_act = env.n_actions
    range_check(
        actions,
        s,
        np.zeros(i),
        np.full(i, n_act - 1),
        lambda c: f"an integer action in [0, {n_act}) = [0, 5 (M + 1)), M = {env.n_devices}",
    )
    range_check(done[:, None], 2 * s + i + 1, np.zeros(1), np.ones(1), lambda c: "0 or 1")

    # -- the next state follows from the model -----------------------------------------------------
    bad_next = next_state != model.next_state

    def describe_next(r: int) -> tuple[str, str, str]:
        c = int(np.flatnonzero(bad_next[r])[0])
        col = s + i + 1 + c
        want = model.next_state[r, c]
        if c < 2 * i:
            uav, axis = c // 2, "xy"[c % 2]
            a = int(np.round(actions[r, uav]))
            cell = f"({_fmt(state[r, 2 * uav])}, {_fmt(state[r, 2 * uav + 1])})"
            move = _MOVES[a % N_DIRECTIONS].format(n=env.move_cells)
            why = f"{axis} of UAV {uav + 1}: from {cell} it {move} (action {a})"
        else:
            d = c - 2 * i
            if d in np.round(actions[r]).astype(np.int64) // N_DIRECTIONS:
                why = f"device {d + 1} is served"
            else:
                why = f"min(A + 1, A_max) = min({_fmt(state[r, c])} + 1, {env.aoi_max}); device {d + 1} is not served"
        return f"{names[col]} (column {col})", f"{_fmt(want)} ({why})", _fmt(next_state[r, c])

    checks.append(_Check(bad_next.any(axis=1), describe_next))

    # -- the reward: the model's with the k risk events inferred -------------------------------------
    tolerance = REWARD_RTOL * np.maximum(1.0, np.abs(rewards))
    k_low, k_high = model.k_low, model.k_high

    def describe_reward(r: int) -> tuple[str, str, str]:
        det, n_in = model.deterministic[r], int(model.step.in_risk[r].sum())
        ks = f"k in [{k_low[r]}, {k_high[r]}]" if k_high[r] > k_low[r] else f"k = {k_low[r]}"
        want = (
            f"{det:.10g} - {env.risk_penalty:g} k for an integer {ks} ({n_in} of the {i} UAVs in the risk region; "
            f"-mean AoI' = {-model.step.mean_aoi[r]:.10g}, -lambda sum P = {-model.step.sum_power[r]:.10g}, "
            f"P_risk = {env.risk_penalty:g}), within {tolerance[r]:.2g}"
        )
        gap = det - rewards[r]
        per = ""
        if env.risk_penalty > 0:
            ratio = gap / env.risk_penalty
            if abs(ratio - round(ratio)) * env.risk_penalty <= tolerance[r]:
                per = f" = {round(ratio)} P_risk"
                if round(ratio) > k_high[r]:
                    per += ", more risk events than UAVs that can draw one: is P_risk (--risk-penalty) right?"
        col = s + i
        found = f"{float(rewards[r])!r} (deterministic part - reward = {gap:.6g}{per})"
        return f"{names[col]} (column {col})", want, found

    checks.append(_Check(~(model.residual <= tolerance), describe_reward))

    # -- episodes: continuity, start states, lengths (checked after every row passed the above) ----
    row_checks, checks = checks, []
    flags = np.round(done) == 1
    goes_on = np.zeros(t, dtype=bool)
    goes_on[:-1] = ~flags[:-1] & (next_state[:-1] != state[1:]).any(axis=1)
    checks.append(
        _Check(
            goes_on,
            lambda r: (
                "next state",
                f"the state of row {_fmt(index[r + 1])}, {_state_text(state[r + 1])} "
                "(done is 0, so the episode goes on)",
                _state_text(next_state[r]),
            ),
        )
    )
    bad_done, why_done, first_starts = _episode_checks(env, flags.astype(np.int64), index)
    starts = np.zeros(t, dtype=bool)
    starts[1:] = flags[:-1]
    starts[0] = first_starts
    not_start = starts & ~_start_state(env, tables.risk_mask, state)

    def describe_start(r: int) -> tuple[str, str, str]:
        after = f"after done at row {_fmt(index[r - 1])}" if r > 0 else f"(its episode has {env.episode_length} rows)"
        return (
            "state",
            f"the first state of an episode {after}: every AoI 1, no UAV in the risk region",
            _state_text(state[r]),
        )

    checks.append(_Check(not_start, describe_start))
    checks.append(_Check(bad_done, lambda r: (f"done (column {2 * s + i + 1})", why_done[r], _fmt(done[r]))))
    return [row_checks, checks], first_starts


def _first_failure(checks: list[_Check]) -> tuple[int, _Check] | None:
    """The earliest failing row and the first check that fails there."""
    best: tuple[int, _Check] | None = None
    for check in checks:
        rows = np.flatnonzero(check.bad)
        if rows.size and (best is None or rows[0] < best[0]):
            best = (int(rows[0]), check)
    return best


# ---------------------------------------------------------------------------------------- import
def import_published_csv(
    source: str | os.PathLike[str],
    scenario: str | EnvConfig = "paper-2uav",
    *,
    fmt: str = "published-csv",
    **overrides: Any,
) -> OfflineDataset:
    """Read a published-code CSV dataset, check every row against the scenario's model and return
    it as a validated :class:`OfflineDataset` (save it with :func:`~riskmarl.data.save_dataset`).

    Args:
        source: the CSV file (at most :data:`MAX_IMPORT_BYTES`).
        scenario: the scenario the file was produced in: a preset name or an :class:`EnvConfig`.
        fmt: the file format; only ``"published-csv"`` (:data:`IMPORT_FORMATS`).
        **overrides: :class:`EnvConfig` fields that replace the scenario's (``risk_penalty=300.0``).

    Raises:
        DatasetError: one line ``FILE: row INDEX (line L): FIELD: expected ..., found ...`` for the
            earliest row that disagrees (see the module docstring for every check).
        ConfigError: an unknown format, scenario or override.
    """
    if fmt not in IMPORT_FORMATS:
        raise ConfigError(f"format: {fmt!r} is not known; allowed: {', '.join(IMPORT_FORMATS)}")
    env = resolve(scenario, **overrides)
    text = str(source)
    path = Path(source)
    if not path.is_file():
        raise _fail(text, "file", "file", "an existing CSV file", "no such file")
    size = path.stat().st_size
    if size > MAX_IMPORT_BYTES:
        raise _fail(
            text, "file", "size", f"at most {MAX_IMPORT_BYTES} bytes (1 GiB; the rows are kept in memory)", size
        )
    layout = _layout(env.state_dim, env.n_uavs)
    data, lines = _read_csv(text, path, env, layout)
    state, actions = data[:, layout.state], data[:, layout.actions]
    rewards = data[:, layout.reward]
    tables = UAVTables.from_config(env)
    model = _model(env, tables, state, actions, rewards)
    groups, first_starts = _checks(env, tables, data, layout, model)
    for checks in groups:
        failure = _first_failure(checks)
        if failure is None:
            continue
        row, check = failure
        field, expected, found = check.describe(row)
        raise _fail(text, _where(data[row, 0], lines[row]), field, expected, found)
    return _dataset(env, path, data, layout, model, first_starts, scenario, overrides, fmt)


def _dataset(
    env: EnvConfig,
    path: Path,
    data: np.ndarray,
    layout: _Layout,
    model: _Model,
    first_starts: bool,
    scenario: str | EnvConfig,
    overrides: dict[str, Any],
    fmt: str,
) -> OfflineDataset:
    t, step, k = data.shape[0], model.step, model.k
    done = data[:, layout.done] == 1
    rewards = data[:, layout.reward]
    index = data[:, 0].astype(np.int64)
    env_dict = env.to_dict()
    metadata: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "n_transitions": t,
        "env_config": env_dict,
        "behaviour": {
            "name": "published-code",
            "algorithm": "the behaviour policy of the published code's run that wrote the file "
            "(by its defaults, online independent DQN); its settings are not in the CSV",
        },
        "slice": {
            "first_row": int(index[0]),
            "n_rows": t,
            "first_row_starts_episode": first_starts,
            "rows": "the CSV's row index (rows of the published run's experience)",
        },
        "seed": None,
        "package_version": __version__,
        "created_by": CREATED_BY,
        "source": {
            "format": fmt,
            "code": PUBLISHED_CODE,
            "file": path.name,
            "sha256": file_sha256(path),
            "bytes": path.stat().st_size,
            "rows": t,
            "index": [int(index[0]), int(index[-1])],
            "episode_ends": int(done.sum()),
            "scenario": scenario if isinstance(scenario, str) else None,
            "overrides": {name: env_dict[name] for name in sorted(overrides)},
            "checked": (
                "every row against the model: next state from the state and the joint action, reward = "
                "-mean AoI' - lambda sum P - k P_risk for an integer k in [0, UAVs in the risk region], "
                "episodes consistent with done"
            ),
            "reward_tolerance": f"{REWARD_RTOL:g} * max(1, |reward|)",
            "max_reward_residual": float(model.residual.max()),
            "inferred": {
                "risk_events": int(k.sum()),
                "rows_with_risk_events": int((k > 0).sum()),
                "risk_event": RISK_EVENT_FLAGS,
                "penalty": "P_risk times the inferred count k",
                "identifiable": env.risk_penalty > 0.0,
            },
        },
        "sha256": "",
    }
    ds = OfflineDataset(
        observations=data[:, layout.state].astype(np.float32),
        actions=np.round(data[:, layout.actions]).astype(np.int64),
        rewards=rewards.astype(np.float32),
        next_observations=data[:, layout.next_state].astype(np.float32),
        terminals=done & env.time_limit_is_terminal,
        truncations=done & (not env.time_limit_is_terminal),
        infos={
            "in_risk_region": step.in_risk.copy(),
            "risk_event": step.risk_event,
            **{
                name: getattr(step, name).astype(np.float32)
                for name in ("mean_aoi", "sum_power", "sum_power_w", "penalty", "test_reward")
            },
        },
        metadata=metadata,
    )
    ds.metadata["sha256"] = arrays_sha256(ds.arrays())
    validate_dataset(ds, str(path), env)
    json.dumps(ds.metadata, allow_nan=False)  # strict JSON, as save_dataset writes it
    return ds


__all__ = [
    "IMPORT_FORMATS",
    "MAX_IMPORT_BYTES",
    "PUBLISHED_CODE",
    "REWARD_RTOL",
    "RISK_EVENT_FLAGS",
    "ImportFormat",
    "import_published_csv",
    "published_columns",
]
