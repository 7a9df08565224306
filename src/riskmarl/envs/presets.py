"""The paper's scenarios by name.

Both presets follow the published experiments: two-cell moves, g_0 = -30 dB, sigma^2 = 1e-12 W,
lambda = 500, A_max = 100, 100-step episodes, the risk region x in 3..6, y in 2..6 and
p_risk = 0.1 (``docs/environment.md`` lists where these differ from the paper's text).
Experiments that use another risk penalty or power weight override those fields.

A scenario can also be a TOML file (``riskmarl scenario save NAME FILE.toml`` writes one, with a
comment per field): its ``[scenario]`` table names the preset it starts from (``name``) and sets any
:class:`EnvConfig` field, the risk region as cells (``risk_cells``) and / or rectangles
(``risk_rectangles``). :func:`resolve` takes such a file wherever it takes a preset name (a name
ending in ``.toml``); :func:`scenario_toml` writes one. ``docs/config-files.md`` describes the format.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import textwrap
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from riskmarl.configs import check_value, field_docs, read_config_file, toml_value
from riskmarl.envs.config import MAX_GRID_SIZE, MAX_RISK_CELLS, Cell, EnvConfig, rectangle
from riskmarl.errors import ConfigError
from riskmarl.io import atomic_write_text

# fmt: off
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
# fmt: on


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


# ------------------------------------------------------------------------------ trade-off scenarios
#: The CVaR level at which the trade-off scenarios are built to disagree with the mean (``cvar:0.1``).
TRADEOFF_CVAR_LEVEL = 0.1

#: Scenarios beyond the paper in which entering the risk region pays in the mean but not in the
#: tail: the saving ``s`` of a step in the region lies between its expected penalty ``p_risk P_risk``
#: and its CVaR_a penalty ``P_risk min(p_risk, a) / a`` (a = :data:`TRADEOFF_CVAR_LEVEL`). The
#: arithmetic of each is in ``docs/scenarios.md``; :mod:`riskmarl.groundtruth` solves the two
#: small ones exactly. Kept apart from :data:`PRESETS` (the paper's scenarios);
#: :func:`get_preset` and :func:`resolve` know both.
TRADEOFF_PRESETS: dict[str, EnvConfig] = {
    # One UAV, 5 x 5 grid, one-cell moves, a three-cell wall x = 2, y in 1..3 between the devices
    # (0, 2) and (4, 2). lambda' = lambda (2^(E/B) - 1) sigma^2 L_c^2 / g_0 = 2000 x 3.1e-4 = 0.62 per
    # cell^2 (and per unit of (h / L_c)^2 = 1): serving the far device from the wall's centre (2, 2),
    # distance 2, costs 5 lambda' = 3.1; from the near side (1, 2), distance 3, 10 lambda' = 6.2. So
    # s = 3.1 per step in the wall, p P = 1 < s < P min(p, a) / a = 10. Small enough to enumerate.
    "tradeoff-1uav-small": EnvConfig(
        n_uavs=1,
        devices=((0, 2), (4, 2)),
        grid_size=5,
        power_weight=2000.0,
        aoi_max=8,
        episode_length=50,
        risk_cells=rectangle(2, 2, 1, 3),
        p_risk=0.1,
        risk_penalty=10.0,
        move_cells=1,
    ),
    # Two UAVs, 5 x 5 grid, one-cell moves, the region the centre 3 x 3 (x, y in 1..3) with a device
    # at its centre (2, 2) and one at the corner (0, 0). lambda' = 0.62: the centre device costs
    # lambda' from its own cell, 2 lambda' = 1.24 from (2, 1) next to it (both in the region) and
    # 5 lambda' = 3.1 from the nearest outside cells (distance 2): s >= 1.86 per serve from the region,
    # p P = 1.5 < s < P min(p, a) / a = 15. Small enough to enumerate (15,625 states x 225 actions).
    "tradeoff-2uav-small": EnvConfig(
        n_uavs=2,
        devices=((2, 2), (0, 0)),
        grid_size=5,
        power_weight=2000.0,
        aoi_max=5,
        episode_length=50,
        risk_cells=rectangle(1, 3, 1, 3),
        p_risk=0.1,
        risk_penalty=15.0,
        move_cells=1,
    ),
    # The paper's 2-UAV scenario (10 x 10, its region x 3..6, y 2..6, two-cell moves, A_max 100,
    # 100 steps) with two more devices inside the region, (4, 4) and (5, 4), lambda = 2000 and
    # P_risk = 10: from on top a region device costs lambda' = 0.62, from the nearest outside cell
    # (distance 2) 5 lambda' = 3.1, so s = 2.48 per serve, p P = 1 < s < P min(p, a) / a = 10.
    "tradeoff-2uav": EnvConfig(
        n_uavs=2,
        devices=(*PAPER_2UAV_DEVICES, (4, 4), (5, 4)),
        power_weight=2000.0,
        p_risk=0.1,
        risk_penalty=10.0,
    ),
}


def named_scenarios() -> dict[str, EnvConfig]:
    """Every scenario known by name: the paper's :data:`PRESETS`, then :data:`TRADEOFF_PRESETS`."""
    return {**PRESETS, **TRADEOFF_PRESETS}


def _unknown_hint(name: str) -> str:
    close = difflib.get_close_matches(name, list(named_scenarios()), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


#: The preset a scenario starts from when nothing names one (``--scenario``'s default).
DEFAULT_PRESET = "paper-2uav"


def get_preset(name: str) -> EnvConfig:
    """The preset config called ``name`` (a paper preset or a trade-off scenario); an unknown name
    lists the known ones."""
    known = named_scenarios()
    if name not in known:
        raise ConfigError(
            f"scenario: unknown name {name!r}{_unknown_hint(name)}; known: {', '.join(PRESETS)}, or a scenario file "
            f"FILE.toml (see `riskmarl scenario save`), or a trade-off scenario ({', '.join(TRADEOFF_PRESETS)})"
        )
    return known[name]


def resolve(scenario: str | os.PathLike[str] | EnvConfig = DEFAULT_PRESET, **overrides: object) -> EnvConfig:
    """A preset (by name), a scenario file (a name ending in ``.toml``, :func:`load_scenario_file`)
    or a given config, with ``overrides`` applied and validated."""
    if isinstance(scenario, EnvConfig):
        base = scenario
    elif is_scenario_file(scenario):
        base = load_scenario_file(scenario)
    else:
        base = get_preset(str(scenario))
    return base.replace(**overrides) if overrides else base


# ------------------------------------------------------------------------------ scenario files
#: The table of a scenario file (and of a config file, ``docs/config-files.md``) holding the scenario.
SCENARIO_TABLE = "scenario"
#: The key of that table naming the preset its fields start from.
NAME_KEY = "name"
#: The key of that table giving (part of) the risk region as rectangles ``{x = [lo, hi], y = [lo, hi]}``.
RECTANGLES_KEY = "risk_rectangles"
#: The suffix of a scenario file.
SCENARIO_SUFFIX = ".toml"


def is_scenario_file(scenario: str | os.PathLike[str]) -> bool:
    """Whether ``scenario`` names a scenario file (a path, or a name ending in ``.toml``) rather than a preset."""
    return isinstance(scenario, os.PathLike) or str(scenario).endswith(SCENARIO_SUFFIX)


def scenario_keys() -> list[str]:
    """The keys a ``[scenario]`` table takes: ``name``, every :class:`EnvConfig` field, ``risk_rectangles``."""
    return [NAME_KEY, *(f.name for f in dataclasses.fields(EnvConfig)), RECTANGLES_KEY]


def scenario_table(table: Any, where: str) -> tuple[str | None, dict[str, Any]]:
    """The preset or file name (None if not given) and the :class:`EnvConfig` overrides of a
    ``[scenario]`` table, each value checked against its field's type; ``risk_rectangles`` become
    ``risk_cells`` (after any ``risk_cells`` of the table, each cell once). ``where`` starts every
    error message, e.g. ``"scen.toml: [scenario]"``."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: found {type(table).__name__} {table!r}; allowed: a table of scenario fields")
    keys = scenario_keys()
    name: str | None = None
    fields: dict[str, Any] = {}
    rectangles: list[Cell] | None = None
    for key, value in table.items():
        if key not in keys:
            close = difflib.get_close_matches(key, keys, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"{where} {key}: unknown key{hint}; allowed: {', '.join(keys)}")
        if key == NAME_KEY:
            if not isinstance(value, str) or not value:
                raise ConfigError(
                    f"{where} {key}: {value!r} is not a name; allowed: a preset ({', '.join(PRESETS)}) or FILE.toml"
                )
            name = value
        elif key == RECTANGLES_KEY:
            rectangles = _rectangle_cells(value, f"{where} {key}")
        else:
            try:
                fields[key] = check_value(EnvConfig, key, value)
            except ConfigError as exc:
                raise ConfigError(f"{where} {exc}") from None
    if rectangles is not None:
        given = [tuple(c) for c in fields.get("risk_cells", [])]
        fields["risk_cells"] = [list(c) for c in dict.fromkeys([*given, *rectangles])]
    return name, fields


def _rectangle_cells(value: Any, where: str) -> list[Cell]:
    """The cells of a list of rectangles ``{x = [x_min, x_max], y = [y_min, y_max]}``, row by row."""
    form = "a list of rectangles {x = [x_min, x_max], y = [y_min, y_max]}"
    if not isinstance(value, list):
        raise ConfigError(f"{where}: {value!r} is not a list; allowed: {form}")
    cells: list[Cell] = []
    for i, rect in enumerate(value):
        if not isinstance(rect, Mapping) or set(rect) != {"x", "y"}:
            raise ConfigError(f"{where}[{i}]: {rect!r} is not a rectangle; allowed: {form}")
        bounds = []
        for axis in ("x", "y"):
            pair = rect[axis]
            ok = (
                isinstance(pair, list)
                and len(pair) == 2
                and all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < MAX_GRID_SIZE for v in pair)
                and pair[0] <= pair[1]
            )
            if not ok:
                raise ConfigError(
                    f"{where}[{i}].{axis}: {pair!r} is not a range of cells; allowed: [low, high] with integers "
                    f"0 <= low <= high <= {MAX_GRID_SIZE - 1}"
                )
            bounds += pair
        x_lo, x_hi, y_lo, y_hi = bounds
        if len(cells) + (x_hi - x_lo + 1) * (y_hi - y_lo + 1) > MAX_RISK_CELLS:
            raise ConfigError(f"{where}: more than {MAX_RISK_CELLS} cells in all; allowed: at most 1000^2")
        cells += rectangle(x_lo, x_hi, y_lo, y_hi)
    return cells


def _read_scenario_file(path: str | os.PathLike[str]) -> tuple[str, EnvConfig]:
    """The preset a scenario file starts from and the scenario it describes (validated)."""
    data = read_config_file(path, "scenario file")
    for key in data:
        if key != SCENARIO_TABLE:
            raise ConfigError(
                f"{path}: {key}: not part of a scenario file; allowed: only the table [{SCENARIO_TABLE}] "
                "(see `riskmarl scenario save`)"
            )
    if SCENARIO_TABLE not in data:
        raise ConfigError(f"{path}: no [{SCENARIO_TABLE}] table; allowed: a file written by `riskmarl scenario save`")
    where = f"{path}: [{SCENARIO_TABLE}]"
    name, fields = scenario_table(data[SCENARIO_TABLE], where)
    name = name or DEFAULT_PRESET
    known = named_scenarios()
    if name not in known:
        raise ConfigError(
            f"{where} {NAME_KEY}: {name!r} is not a preset{_unknown_hint(name)}; allowed in a scenario file: "
            f"{', '.join(known)}"
        )
    try:
        return name, known[name].replace(**fields)
    except ConfigError as exc:
        raise ConfigError(f"{where} {exc}") from None


def load_scenario_file(path: str | os.PathLike[str]) -> EnvConfig:
    """The scenario of a scenario file: the ``[scenario]`` table's preset (``name``, default
    paper-2uav) with the table's fields. Every error names the file and the field."""
    return _read_scenario_file(path)[1]


def preset_and_overrides(scenario: str | os.PathLike[str]) -> tuple[str, dict[str, Any]]:
    """A scenario as a preset name and the fields in which it differs from that preset (JSON-ready,
    cells as lists): a preset gives ``(name, {})``, a scenario file its preset and its changes. For
    callers that record a scenario by preset name, such as the cells of a sweep."""
    if not is_scenario_file(scenario):
        get_preset(str(scenario))
        return str(scenario), {}
    name, env = _read_scenario_file(scenario)
    base, values = named_scenarios()[name], env.to_dict()
    return name, {
        f.name: values[f.name] for f in dataclasses.fields(EnvConfig) if getattr(env, f.name) != getattr(base, f.name)
    }


#: Cells per line of a written list of cells.
_CELLS_PER_LINE = 6


def scenario_toml(env: EnvConfig, name: str, title: str) -> str:
    """The text of a scenario file for ``env`` starting from the preset ``name``: a header naming
    ``title``, then every field of :class:`EnvConfig` with its documentation as a comment; the risk
    region as one rectangle where it is exactly one (row by row, as :func:`rectangle` lists it),
    otherwise as its cells. :func:`load_scenario_file` reads it back to ``env``."""
    get_preset(name)
    docs = field_docs(EnvConfig)
    lines = [
        *_comment(f"riskmarl scenario: {title}"),
        "#",
        "# Pass this file wherever a scenario is asked for: `--scenario FILE.toml` (riskmarl collect, demo,",
        '# sweep, dataset check / import) or `name = "FILE.toml"` in a config file\'s [scenario] table.',
        "# Every field is written out; a field left out keeps the value of the preset `name`. Cells are",
        "# [x, y] with 0 <= x, y <= grid_size - 1. Units and bounds: docs/environment.md.",
        "",
        f"[{SCENARIO_TABLE}]",
        "# The preset the fields below start from.",
        f"{NAME_KEY} = {toml_value(name)}",
    ]
    values = env.to_dict()
    for f in dataclasses.fields(EnvConfig):
        lines.append("")
        if f.name == "risk_cells" and env.risk_cells and env.risk_cells == _bounding_rectangle(env.risk_cells):
            xs, ys = [c[0] for c in env.risk_cells], [c[1] for c in env.risk_cells]
            lines += _comment(docs.get(f.name, ""))
            lines += _comment(
                f"Written as {RECTANGLES_KEY}: each {{x = [x_min, x_max], y = [y_min, y_max]}} adds every cell of "
                "the rectangle, row by row; risk_cells = [[x, y], ...] lists single cells instead (both may be "
                "given: the cells first, then the rectangles')."
            )
            rect = {"x": [min(xs), max(xs)], "y": [min(ys), max(ys)]}
            lines += [f"{RECTANGLES_KEY} = [", f"    {toml_value(rect)},", "]"]
            continue
        lines += _comment(docs.get(f.name, ""))
        if f.name in ("devices", "risk_cells"):
            lines += _cells_lines(f.name, values[f.name])
        else:
            lines.append(f"{f.name} = {toml_value(values[f.name])}")
    return "\n".join(lines) + "\n"


def _bounding_rectangle(cells: tuple[Cell, ...]) -> tuple[Cell, ...]:
    xs, ys = [c[0] for c in cells], [c[1] for c in cells]
    return rectangle(min(xs), max(xs), min(ys), max(ys))


def _comment(text: str) -> list[str]:
    """``text`` as comment lines; a range ``1 .. 64`` stays on one line."""
    lines = textwrap.wrap(text.replace(" .. ", "\0..\0"), width=100, initial_indent="# ", subsequent_indent="# ")
    return [line.replace("\0", " ") for line in lines]


def _cells_lines(key: str, cells: list[list[int]]) -> list[str]:
    if not cells:
        return [f"{key} = []"]
    rows = [cells[i : i + _CELLS_PER_LINE] for i in range(0, len(cells), _CELLS_PER_LINE)]
    return [f"{key} = [", *("    " + ", ".join(toml_value(c) for c in row) + "," for row in rows), "]"]


def write_scenario_file(path: str | os.PathLike[str], env: EnvConfig, name: str, title: str) -> Path:
    """Write :func:`scenario_toml` to ``path`` atomically; returns the path."""
    target = Path(path)
    atomic_write_text(target, scenario_toml(env, name, title))
    return target
