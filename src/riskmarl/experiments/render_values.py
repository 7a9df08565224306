"""The value diagnostics in every section of a reproduction's report (:func:`value_section`).

A table of means hides whether the learners hold values at all (``docs/diagnostics.md``): per
algorithm and setting, the ratio of the learned value of the data's actions to the data's
discounted return-to-go, their correlation, the effective Bellman iterations and how much of the
one-step reward's lower spread the learned tail holds at the risk-region transitions (mean and
95 % interval over seeds). Read from each finished cell's ``diagnostics.json`` (written at the end
of training) or, for a run written before it, the last row of its ``metrics.csv`` (ratio,
correlation and Bellman iterations on the probe's subset, no tail); no learner is loaded here.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from riskmarl.experiments import report as rp
from riskmarl.experiments.cell import METRICS_FILE, run_dir_of
from riskmarl.experiments.render_parts import Artifact, Context, CsvArtifact, _label, _matches, _setting_value
from riskmarl.io import read_metrics_csv
from riskmarl.stats import estimate

#: A run's value diagnostics file (:data:`riskmarl.runfolder.DIAGNOSTICS_FILE`).
DIAGNOSTICS_FILE = "diagnostics.json"
#: The diagnostics of one run, as :func:`cell_values` gives them, in table order.
VALUE_KEYS = ("value_ratio", "value_corr", "bellman_iters", "tail_held_05", "tail_held_10", "tail_held_25")
VALUE_LABELS = {
    "value_ratio": "value ratio",
    "value_corr": "correlation",
    "bellman_iters": "Bellman iterations",
    "tail_held_05": "tail held 0.05",
    "tail_held_10": "tail held 0.1",
    "tail_held_25": "tail held 0.25",
}
SETTING_KEYS = ("scenario", "fraction", "power_weight", "risk_penalty")
_DIGITS = {"value_ratio": 3, "value_corr": 3, "bellman_iters": 1}


def _number(value: Any) -> float:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else math.nan


def cell_values(run_dir: Path) -> dict[str, float] | None:
    """The value diagnostics of the run in ``run_dir`` (:data:`VALUE_KEYS`, NaN where it has none):
    from its ``diagnostics.json``, else the last row of its ``metrics.csv``; None if neither holds them."""
    try:
        record = json.loads((run_dir / DIAGNOSTICS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        record = None
    if isinstance(record, dict) and isinstance(record.get("value"), dict):
        tail = record.get("tail")
        found = tail.get("held") if isinstance(tail, dict) else None
        held = [*(found if isinstance(found, list) else []), math.nan, math.nan, math.nan][:3]
        value = record["value"]
        numbers = (value.get("ratio"), value.get("correlation"), record.get("bellman_iterations"), *held)
        return dict(zip(VALUE_KEYS, (_number(v) for v in numbers), strict=True))
    try:
        rows = read_metrics_csv(run_dir / METRICS_FILE, missing_ok=True)
    except (OSError, ValueError):
        return None
    if not rows or "value_ratio" not in rows[-1]:
        return None
    return {k: _number(rows[-1].get(k)) for k in VALUE_KEYS}


def value_cells(records: Sequence[Mapping[str, float]]) -> list[str]:
    """The table cells of one group of runs: mean ± half the 95 % bootstrap interval of each key."""
    return [estimate(r[k] for r in records).format(_DIGITS.get(k, 2)) for k in VALUE_KEYS]


def value_table_columns(keys: Sequence[str] = ()) -> list[str]:
    return ["algorithm", *keys, *(VALUE_LABELS[k] for k in VALUE_KEYS), "n"]


CAPTION = (
    "Value diagnostics of the final learners (docs/diagnostics.md): value ratio = mean learned value of the "
    "data's actions / mean discounted return-to-go of the data (1 = on the data's scale; the paper's "
    "protocol leaves it near 0), correlation = their Pearson correlation over the data's transitions, "
    "Bellman iterations = gradient steps x target_tau, tail held = the learned spread below the median at "
    "the risk-region transitions / the one-step reward's spread there (1 = the tail holds the penalty; n/a "
    "for N = 1 learners and data without the risk flag). Mean ± half-width of the 95 % bootstrap interval "
    "over training seeds; n = seeds with diagnostics."
)


def value_section(ctx: Context) -> tuple[list[rp.Block], list[Artifact]]:
    """The value diagnostics of an experiment: a heading and the table of the module docstring
    (also ``<exp>/values/<exp>_values.csv``); a cell without them is counted, not fatal."""
    settings = ctx.exp.settings(ctx.profile)
    keys = [k for k in SETTING_KEYS if len({getattr(s, k) for s in settings}) > 1]
    blocks: list[rp.Block] = [rp.Heading(f"{ctx.exp.paper}: value diagnostics", 3)]
    rows_md: list[list[str]] = []
    csv_rows: list[dict[str, Any]] = []
    without = 0
    for s in settings:
        for algo in ctx.exp.algos:
            records = []
            for cell, row in zip(ctx.cells, ctx.rows, strict=True):
                if cell.algo != algo or not _matches(cell, s) or row["status"] != "done":
                    continue
                values = cell_values(run_dir_of(ctx.out, cell))
                if values is None:
                    without += 1
                else:
                    records.append(values)
            if not records:
                continue
            rows_md.append([_label(algo), *(_setting_value(s, k) for k in keys), *value_cells(records),
                            str(len(records))])
            for r in records:
                csv_rows.append({"algo": algo, **{k: getattr(s, k) for k in SETTING_KEYS}, **r})
    if not rows_md:
        blocks.append(rp.Para("No finished cell of this experiment has value diagnostics (`diagnostics.json`) yet."))
        return blocks, []
    path = f"{ctx.folder}/values/{ctx.exp.name}_values.csv"
    blocks.append(rp.Table(value_table_columns(keys), rows_md, caption=f"{CAPTION} One row per run in `{path}`."))
    if without:
        blocks.append(rp.Para(f"{without} finished cell(s) without value diagnostics (trained before riskmarl "
                              "wrote them) are left out."))
    return blocks, [CsvArtifact(path, csv_rows)]


__all__ = [
    "CAPTION",
    "DIAGNOSTICS_FILE",
    "VALUE_KEYS",
    "VALUE_LABELS",
    "cell_values",
    "value_cells",
    "value_section",
    "value_table_columns",
]
