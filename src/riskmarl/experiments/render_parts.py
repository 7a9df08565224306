"""The renderers' shared parts: the artifacts, the :class:`Context` of an experiment, the summary
table and the registry of renderers (:data:`RENDERERS`).

Every renderer module (:mod:`~riskmarl.experiments.render_paper`, :mod:`~riskmarl.experiments.render_tail`,
:mod:`~riskmarl.experiments.render_frontier`, :mod:`~riskmarl.experiments.render_ablation`) builds on
this module and registers itself in :data:`RENDERERS`; :mod:`riskmarl.experiments.render` assembles the
report from them. (The report sits above the renderers, the renderers above these parts: no cycle.)
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from riskmarl.experiments import report as rp
from riskmarl.experiments.aggregate import Curve
from riskmarl.experiments.cell import run_dir_of
from riskmarl.experiments.groups import paper_name
from riskmarl.experiments.outputs import METRICS_FILE, TAIL_FILE
from riskmarl.experiments.plots import (
    figure_paths,
)
from riskmarl.experiments.registry import EXPERIMENT_DEFS, Experiment, Profile, Setting
from riskmarl.experiments.spec import CellSpec
from riskmarl.experiments.sweep import table_rows
from riskmarl.experiments.tails import (
    TailGroup,
    read_tail,
)
from riskmarl.io import read_metrics_csv
from riskmarl.stats import Estimate, aggregate, estimate_of

#: Metrics aggregated over seeds in every table.
METRICS = ("return_avg", "return_cvar", "violations_pct", "sum_aoi", "sum_power_w", "mean_aoi", "sum_power")
GROUP_KEYS = ("algo", "kind", "scenario", "fraction", "power_weight", "risk_penalty")
TITLE = "riskmarl: reproduction of the paper's experiments"

# ================================================================================ artifacts
@dataclass(frozen=True)
class FigureArtifact:
    """A figure to save as ``<stem>.png`` and ``<stem>.pdf`` (``stem`` relative to the folder)."""

    stem: str
    figure: Figure

    @property
    def files(self) -> list[str]:
        return [p.as_posix() for p in figure_paths(Path(self.stem))]


@dataclass(frozen=True)
class TextArtifact:
    """A text file (a Markdown table), ``path`` relative to the folder."""

    path: str
    text: str


@dataclass(frozen=True)
class CsvArtifact:
    """A CSV table (columns: the union of the rows' keys), ``path`` relative to the folder."""

    path: str
    rows: list[dict[str, Any]]


Artifact = FigureArtifact | TextArtifact | CsvArtifact


@dataclass
class Rendered:
    """What a renderer returns: the section's blocks, its artifacts and its Markdown table (the
    one the command prints)."""

    blocks: list[rp.Block]
    artifacts: list[Artifact] = field(default_factory=list)
    table: str = ""


# ================================================================================ context
@dataclass
class Context:
    """What a renderer reads: the folder, the experiment, its cells and their table rows."""

    out: Path
    exp: Experiment
    profile: Profile
    seeds: int
    cells: list[CellSpec]
    rows: list[dict[str, Any]]
    idle_cells: list[CellSpec] = field(default_factory=list)
    idle_rows: list[dict[str, Any]] = field(default_factory=list)

    @property
    def folder(self) -> str:
        """The experiment's output folder, relative to :attr:`out`."""
        return self.exp.name

    @functools.cached_property
    def _summary(self) -> list[dict[str, Any]]:
        return aggregate(self.rows, GROUP_KEYS, METRICS)

    def summary(self) -> list[dict[str, Any]]:
        """One row per (algo, setting): n and mean / CI of every metric over the seeds."""
        return self._summary

    def runs(self, algo: str, setting: Setting) -> list[list[dict[str, Any]]]:
        """The metrics.csv rows of every finished seed of ``algo`` at ``setting``."""
        out = []
        for cell, row in zip(self.cells, self.rows, strict=True):
            if cell.algo == algo and _matches(cell, setting) and row["status"] == "done":
                out.append(read_metrics_csv(run_dir_of(self.out, cell) / METRICS_FILE, missing_ok=True))
        return out

    def tail_group(self, algo: str, setting: Setting) -> TailGroup:
        """The tail evaluations of ``algo``'s cells at ``setting`` (every seed that has one), and
        the cells without one, with why."""
        records, missing = [], []
        for cell, row in zip(self.cells, self.rows, strict=True):
            if cell.algo != algo or not _matches(cell, setting):
                continue
            record = read_tail(run_dir_of(self.out, cell)) if row["status"] == "done" else None
            if record is not None:
                records.append(record)
            else:
                missing.append((cell.name, _why_no_tail(row, run_dir_of(self.out, cell))))
        return TailGroup(algo, records, missing)

    def idle_point(self, scenario: str) -> tuple[float, float] | None:
        """(sum-power in W, sum-AoI) that the idle cell of ``scenario`` measured; None if it is not done."""
        for cell, row in zip(self.idle_cells, self.idle_rows, strict=True):
            if cell.scenario == scenario and row["status"] == "done":
                metrics = read_metrics_csv(run_dir_of(self.out, cell) / METRICS_FILE, missing_ok=True)
                if metrics:
                    return float(metrics[-1]["sum_power_w"]), float(metrics[-1]["sum_aoi"])
        return None


def context(out: Path, name: str, profile: Profile, seeds: int) -> Context:
    exp = EXPERIMENT_DEFS[name]
    cells = exp.cells(profile, seeds)
    idle = exp.idle_cells(profile)
    return Context(out, exp, profile, seeds, cells, table_rows(out, cells), idle, table_rows(out, idle))


def _at(s: Setting, scenario: str, fraction: Any, power_weight: Any, risk_penalty: Any) -> bool:
    """Whether the parameters are the setting ``s``'s."""
    return (
        scenario == s.scenario
        and math.isclose(float(fraction), s.fraction)
        and math.isclose(float(power_weight), s.power_weight)
        and math.isclose(float(risk_penalty), s.risk_penalty)
    )


def _why_no_tail(row: dict[str, Any], run_dir: Path) -> str:
    if row["status"] == "failed":
        return f"the cell failed ({row['error']})" if row.get("error") else "the cell failed"
    if row["status"] != "done":
        return "the cell has not finished"
    if (run_dir / TAIL_FILE).is_file():
        return f"its {TAIL_FILE} / tail.npz is missing or unreadable: delete both and run the same command again"
    return (
        f"the cell finished without {TAIL_FILE} (a run folder from an older version, or a trainer that saved "
        "no policy): run the same command again to compute it without retraining"
    )


def _matches(cell: CellSpec, s: Setting) -> bool:
    return _at(s, cell.scenario, cell.data["fraction"], cell.env["power_weight"], cell.env["risk_penalty"])


def _find(summary: Sequence[dict[str, Any]], algo: str, s: Setting) -> dict[str, Any] | None:
    """The :func:`aggregate` row of ``algo`` at ``s`` (None if no seed of it finished)."""
    for row in summary:
        if row["algo"] == algo and _at(s, row["scenario"], row["fraction"], row["power_weight"], row["risk_penalty"]):
            return row
    return None


def _label(algo: str) -> str:
    return paper_name(algo)


def _est(row: dict[str, Any] | None, metric: str) -> Estimate:
    if row is None:
        return Estimate(math.nan, math.nan, math.nan, 0)
    return estimate_of(row, metric)


def _summary_table(
    ctx: Context, settings: Sequence[Setting], extra_keys: Sequence[str] = ()
) -> tuple[rp.Table, list[Artifact]]:
    """Final-epoch metrics per algorithm (and setting), mean ± CI; also as CSV and Markdown files."""
    summary = ctx.summary()
    columns = [
        "algorithm",
        *extra_keys,
        "average return / 1000",
        "CVaR_0.15 return / 1000",
        "violations %",
        "sum-AoI",
        "sum-power (W)",
        "n",
    ]
    rows_md: list[list[str]] = []
    csv_rows: list[dict[str, Any]] = []
    for s in settings:
        for algo in ctx.exp.algos:
            row = _find(summary, algo, s)
            keys = [_setting_value(s, k) for k in extra_keys]
            rows_md.append(
                [
                    _label(algo),
                    *keys,
                    _est(row, "return_avg").format(4),
                    _est(row, "return_cvar").format(4),
                    _est(row, "violations_pct").format(2),
                    _est(row, "sum_aoi").format(1),
                    _est(row, "sum_power_w").format(4),
                    str(row["n"] if row else 0),
                ]
            )
            if row is not None:
                csv_rows.append({"algorithm": _label(algo), **row})
    name = ctx.exp.name
    table = rp.Table(
        columns,
        rows_md,
        caption=f"Final-epoch test metrics (returns / 1000). Also in `{name}/{name}.csv`.",
    )
    artifacts: list[Artifact] = [
        CsvArtifact(f"{ctx.folder}/{name}.csv", csv_rows),
        TextArtifact(f"{ctx.folder}/{name}.md", rp.markdown_table(columns, rows_md) + "\n"),
    ]
    return table, artifacts


def _setting_value(s: Setting, key: str) -> str:
    if key == "fraction":
        return f"{100 * s.fraction:g} %"
    if key == "power_weight":
        return f"{s.power_weight:g}"
    if key == "risk_penalty":
        return f"{s.risk_penalty:g}"
    return str(getattr(s, key))


def _figure(
    ctx: Context, figure: Figure, caption: str, stem: str | None = None
) -> tuple[rp.Image, FigureArtifact]:
    """The figure as an artifact ``<stem>.png / .pdf`` (default stem ``<exp>/<exp>``) and the block
    that shows it."""
    artifact = FigureArtifact(stem or f"{ctx.folder}/{ctx.exp.name}", figure)
    png = next(p for p in artifact.files if p.endswith(".png"))
    return rp.Image(png, caption, links=artifact.files), artifact


def convergence_epoch(c: Curve, tolerance: float = 0.05) -> float:
    """First epoch from which the mean curve stays within ``tolerance`` x (its range) of its final
    level (the mean of its last 10 % of epochs). NaN for an empty curve."""
    if c.epochs.size == 0:
        return math.nan
    tail = max(1, c.epochs.size // 10)
    final = float(np.mean(c.mean[-tail:]))
    span = float(np.max(c.mean) - np.min(c.mean))
    if span == 0.0:
        return float(c.epochs[0])
    inside = np.abs(c.mean - final) <= tolerance * span
    # The last epoch from which every later point is inside.
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return float(c.epochs[min(first, c.epochs.size - 1)])


#: The renderer of each :attr:`Experiment.renderer` name; filled by the renderer modules
#: (:func:`load_renderers` imports them all).
RENDERERS: dict[str, Callable[[Context], Rendered]] = {}


