"""``riskmarl summarize DIR``: aggregate a sweep folder's cells across training seeds.

Every cell with a folder under ``DIR/runs`` is read (its ``cell.json`` and final metrics); cells
that differ only in their training seed form a group, and each group gets the mean and the 95 %
bootstrap interval (:mod:`riskmarl.stats`) of every metric over its finished
seeds. Written to ``DIR/summary.csv`` and ``DIR/summary.md``.

The groups are sorted by their key columns (algorithm first, then the swept parameters by name)
in natural order (:func:`natural_key`): numbers by value (100, 500, 1000, not 100, 1000, 500 as
text), and a name before its extensions (``ma-ccqr`` before ``ma-ccqr-cvar`` and ``ma-ccqr-iqn``).

**Envs and units.** Cells whose env is not a UAV scenario of their own (a PettingZoo env, a given
dataset) have an ``env`` column (:meth:`~riskmarl.experiments.spec.CellSpec.env_label`). The
returns are in each env's units (:meth:`riskmarl.envs.meta.EnvMeta.return_label`: the UAV world's
divided by 1000, as in the paper; any other env's as it is), which ``summary.md`` states under its
table. With the default metrics, a metric that no cell has (the UAV world's AoI and power in a
PettingZoo env, violations where the env defines none) is left out rather than shown as n/a.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from riskmarl.envs.meta import env_meta
from riskmarl.errors import ConfigError, RiskmarlError
from riskmarl.experiments.report import markdown_table
from riskmarl.experiments.spec import CellSpec
from riskmarl.experiments.sweep import load_sweep_cells, table_rows, write_csv
from riskmarl.io import atomic_write_text
from riskmarl.stats import aggregate, estimate_of

DEFAULT_METRICS = ("return_avg", "return_cvar", "violations_pct", "sum_aoi", "sum_power_w")


def summarize(
    out: str | os.PathLike[str], metrics: Sequence[str] = DEFAULT_METRICS, cells: Sequence[CellSpec] | None = None
) -> tuple[list[dict[str, Any]], str]:
    """Aggregate the cells of the sweep folder ``out`` (or the given ``cells``) across seeds.

    Returns the summary rows (group keys, ``n``, ``<metric>_mean / _ci_low / _ci_high / _n``,
    plus ``seeds_total`` and ``seeds_failed``) and their Markdown table; writes both files.
    """
    out = Path(out)
    if not (out / "runs").is_dir():
        raise ConfigError(f"DIR: {out} holds no sweep (no runs/ folder); allowed: the --out folder of a sweep")
    cells = list(cells) if cells is not None else load_sweep_cells(out)
    if not cells:
        raise ConfigError(f"DIR: {out}/runs holds no cell folder; allowed: the --out folder of a started sweep")
    rows = table_rows(out, cells)
    if metrics is DEFAULT_METRICS:  # the defaults: only those some cell has
        metrics = tuple(m for m in metrics if any(_finite(row.get(m)) for row in rows)) or DEFAULT_METRICS[:2]
    keys = ["algo"]
    if any(not cell.is_scenario for cell in cells):
        keys.append("env")
    for cell in cells:
        keys += [k for k in sorted(cell.name_keys) if k not in keys]
    for row in rows:
        for k in keys:
            row.setdefault(k, "")
    summary = aggregate(rows, ["group", *keys], metrics)
    by_group: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        by_group.setdefault(row["group"], []).append(row)
    for srow in summary:
        members = by_group.get(srow["group"], [])
        srow["seeds_total"] = len(members)
        srow["seeds_failed"] = sum(r["status"] == "failed" for r in members)
    # Groups with no finished seed still get a row (n = 0), so nothing silently disappears.
    seen = {s["group"] for s in summary}
    for group, members in by_group.items():
        if group not in seen:
            first = members[0]
            summary.append(
                {
                    "group": group,
                    **{k: first.get(k, "") for k in keys},
                    "n": 0,
                    "seeds_total": len(members),
                    "seeds_failed": sum(r["status"] == "failed" for r in members),
                }
            )
    summary.sort(key=lambda srow: tuple(natural_key(srow.get(k, "")) for k in keys))
    write_csv(out / "summary.csv", summary)
    columns = [*keys, "n", *metrics, "failed"]
    md_rows = []
    for srow in summary:
        values = [str(srow.get(k, "")) for k in keys] + [f"{srow['n']}/{srow['seeds_total']}"]
        for metric in metrics:
            values.append(estimate_of(srow, metric).format(4) if srow["n"] else "n/a")
        values.append(str(srow["seeds_failed"]))
        md_rows.append(values)
    text = markdown_table(columns, md_rows)
    atomic_write_text(
        out / "summary.md",
        "Mean over training seeds ± half-width of the 95 % percentile-bootstrap interval (10,000 resamples, "
        "seed 0); n = finished seeds / seeds.\n\n" + text + "\n\n" + units_text(cells) + "\n",
    )
    return summary, text


def units_text(cells: Sequence[CellSpec]) -> str:
    """The units of the returns, one sentence per distinct env of ``cells``
    (:meth:`riskmarl.envs.meta.EnvMeta.return_label`)."""

    lines: dict[str, None] = {}
    for cell in cells:
        try:
            meta = env_meta(cell.env_spec())
        except RiskmarlError:  # an env that cannot be built here: say nothing of its units
            continue
        unit = meta.return_unit or "in the env's own units"
        lines[f"Returns of {meta.name}: the episode return, {unit}."] = None
    return " ".join(lines)


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def natural_key(value: Any) -> tuple[Any, ...]:
    """A sort key of a table cell: numbers (or text that reads as one) by value first, then text
    in natural order, then empty cells (a parameter a group lacks).

    Text is compared by its parts between ``-``, ``_``, ``.``, ``=`` and spaces, so that a name
    sorts before its extensions (``ma-ccqr`` < ``ma-ccqr-cvar`` < ``ma-ccqr-iqn``), and a run of
    digits in a part by its value (``p9`` < ``p10``).
    """
    if value is None or value == "":
        return (2,)
    if not isinstance(value, bool) and isinstance(value, int | float):
        return (0, float(value)) if not math.isnan(value) else (2,)
    text = str(value)
    try:
        number = float(text)
    except ValueError:
        pass
    else:
        if math.isfinite(number):
            return (0, number)
    parts = [p for p in re.split(r"[-_.=\s]+", text.casefold()) if p]
    return (
        1,
        tuple(tuple((0, int(c), "") if c.isdigit() else (1, 0, c) for c in re.findall(r"\d+|\D+", p)) for p in parts),
        text,
    )


__all__ = ["DEFAULT_METRICS", "natural_key", "summarize", "units_text"]
