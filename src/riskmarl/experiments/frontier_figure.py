"""The risk frontier's figure and outputs: the two panels, the strict JSON rows, the output folder.

:func:`frontier_figure` draws the rows of :func:`riskmarl.experiments.frontier.summarise`: average
return and CVaR_0.15 of the return against violations, a group's measures connected in the order
given, with the 95 % percentile-bootstrap intervals over the runs on both axes; reference runs as
single points. An env that defines no violations gets each return against the risk measure
instead. :func:`write_frontier` writes ``frontier.csv``
(:func:`~riskmarl.experiments.frontier.write_frontier_csv`) and the figure into a folder;
:func:`frontier_json` gives the rows as strict JSON values (``riskmarl frontier --json``).

Layers: above :mod:`riskmarl.experiments.frontier` (the rows and their statistics) and the figure
writer :mod:`~riskmarl.experiments.plots`, below the cells and renderers of
``riskmarl reproduce frontier``; the CLI (``riskmarl frontier``) sits above it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from riskmarl.envs.meta import UAV_VIOLATION_KEY
from riskmarl.errors import ConfigError
from riskmarl.experiments.frontier import COLUMNS, _label, point, summarise, write_frontier_csv
from riskmarl.risk import RiskMeasure, parse_risk
from riskmarl.stats import Estimate, estimate_of

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn, not with the CLI's parser
    from matplotlib.figure import Figure

    from riskmarl.envs.meta import EnvMeta

#: The files :func:`write_frontier` writes into its folder.
CSV_FILE = "frontier.csv"
FIGURE_STEM = "frontier"

#: The panels' metrics and what their axes say (the unit is added: :meth:`EnvMeta.return_label`).
PANELS = (("return_avg", "average return"), ("return_cvar", "CVaR$_{0.15}$ of the return"))
#: The return unit of a figure drawn without an env's metadata: the UAV world's (the paper's figures).
UAV_RETURN_UNIT = "/ 1000"


def has_violations(summary: Sequence[Mapping[str, Any]]) -> bool:
    """Whether any point of a :func:`summarise` table has a violation rate (an env that defines
    violations: the UAV world, or a PettingZoo env with ``--violation-info``)."""
    return any(estimate_of(r, "violations_pct").n > 0 for r in summary)


def violations_label(meta: EnvMeta | None) -> str:
    """The violation axis: the UAV world's risk region, or the info key that flags a violation."""

    key = UAV_VIOLATION_KEY if meta is None else meta.violation_key
    if key in (None, UAV_VIOLATION_KEY):
        return "violations (% of time steps with a UAV in the risk region)"
    return f"violations (% of time steps at which infos[agent][{key!r}] is true for some agent)"


def _return_label(meta: EnvMeta | None, what: str) -> str:
    return f"{what} {UAV_RETURN_UNIT}" if meta is None else meta.return_label(what)


def _errors(est: Estimate) -> list[list[float]]:
    """``[[below], [above]]`` for matplotlib's errorbar (0 where there is no interval)."""
    if est.n < 2 or math.isnan(est.low) or math.isnan(est.high):
        return [[0.0], [0.0]]
    return [[max(est.mean - est.low, 0.0)], [max(est.high - est.mean, 0.0)]]


def _style(algo: str, index: int) -> dict[str, Any]:
    # lazy: plotting only (plots imports matplotlib)
    from riskmarl.algos import ALGORITHMS
    from riskmarl.experiments.plots import style_of

    if algo in ALGORITHMS:
        return dict(style_of(algo))
    return {"color": f"C{index % 10}", "linestyle": "-"}


def frontier_figure(
    summary: Sequence[Mapping[str, Any]],
    measures: Sequence[RiskMeasure | str],
    title: str = "",
    meta: EnvMeta | None = None,
) -> Figure:
    """Two panels: average return and CVaR_0.15 of the return against violations. Per group, the
    mean over its runs at each measure (95 % bootstrap intervals over the runs on both axes),
    connected in the order of ``measures`` and labelled with the measure; reference points as stars.

    ``meta``: the env's metadata, for the axes' units and the violation axis (None: the UAV world's,
    returns / 1000). When no point has a violation rate (an env that defines none), the panels show
    each return against the risk measure instead (:func:`has_violations`)."""
    from matplotlib.figure import Figure  # lazy: plotting only (import cost)

    order = [parse_risk(m).spec for m in measures]
    fig = Figure(figsize=(13.0, 5.2))
    axes = fig.subplots(1, 2)
    groups = list(dict.fromkeys(str(r["algo"]) for r in summary if r["role"] == "frontier"))
    refs = [r for r in summary if r["role"] == "reference"]
    against_violations = has_violations(summary)
    ticks = list(dict.fromkeys([*order, *(str(r["risk"]) for r in refs)]))

    def x_of(p: Mapping[str, Any]) -> Estimate:
        if against_violations:
            return estimate_of(p, "violations_pct")
        return Estimate(float(ticks.index(str(p["risk"]))), math.nan, math.nan, 1)

    for ax, (metric, what) in zip(axes, PANELS, strict=True):
        for index, algo in enumerate(groups):
            style = _style(algo, index)
            pts = [p for spec in order if (p := point(summary, algo, spec)) is not None]
            xs = [x_of(p) for p in pts]
            ys = [estimate_of(p, metric) for p in pts]
            n = max((int(p["n"]) for p in pts), default=0)
            ax.plot(
                [e.mean for e in xs], [e.mean for e in ys], marker="o", label=f"{_label(algo)} (n = {n})", **style
            )
            for p, ex, ey in zip(pts, xs, ys, strict=True):
                ax.errorbar(
                    [ex.mean], [ey.mean], xerr=_errors(ex), yerr=_errors(ey), color=style["color"], capsize=2,
                    linewidth=0.8, linestyle="none",
                )
                ax.annotate(
                    str(p["risk"]), (ex.mean, ey.mean), textcoords="offset points", xytext=(4, 4), fontsize=7,
                    color=style["color"],
                )
        for index, ref in enumerate(refs):
            style = _style(str(ref["algo"]), len(groups) + index)
            ex, ey = x_of(ref), estimate_of(ref, metric)
            ax.errorbar(
                [ex.mean], [ey.mean], xerr=_errors(ex), yerr=_errors(ey), color=style["color"], marker="*",
                markersize=13, capsize=2, linestyle="none",
                label=f"{_label(str(ref['algo']))} on its own {ref['risk']} (reference, n = {ref['n']})",
            )
        if against_violations:
            ax.set_xlabel(violations_label(meta))
        else:
            ax.set_xticks(range(len(ticks)), ticks)
            ax.set_xlim(-0.5, len(ticks) - 0.5)
            ax.set_xlabel("risk measure the policy acts on (no violations defined for this env)")
        ax.set_ylabel(_return_label(meta, what))
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    against = "against violations" if against_violations else "at each risk measure"
    axes[0].set_title(f"average return {against}")
    axes[1].set_title(f"CVaR$_{{0.15}}$ of the return {against}")
    if title:
        fig.suptitle(title)
    return fig


def frontier_json(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The rows (:data:`COLUMNS`) as strict JSON values: a metric without a value (missing or NaN:
    violations of an env that defines none, the UAV-only metrics of other envs) is left out, never NaN."""
    return [
        {c: row[c] for c in COLUMNS if c in row and not (isinstance(row[c], float) and not math.isfinite(row[c]))}
        for row in rows
    ]


def write_frontier(
    out: str | os.PathLike[str],
    rows: Sequence[Mapping[str, Any]],
    measures: Sequence[RiskMeasure | str],
    title: str = "",
    meta: EnvMeta | None = None,
) -> list[Path]:
    """Write ``out/frontier.csv``, ``out/frontier.png`` and ``out/frontier.pdf`` (each atomically;
    the folder is made if missing, an existing one is fine); returns the three paths. ``meta``:
    the env's metadata for the figure's axes (:func:`frontier_figure`)."""
    from riskmarl.experiments.plots import save  # lazy: plotting only (plots imports matplotlib)

    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--out: {folder} is a file; allowed: a folder (new or existing)")
    folder.mkdir(parents=True, exist_ok=True)
    csv_path = write_frontier_csv(folder / CSV_FILE, rows)
    figure = frontier_figure(summarise(rows), measures, title, meta)
    return [csv_path, *save(figure, folder / FIGURE_STEM)]


__all__ = [
    "CSV_FILE",
    "FIGURE_STEM",
    "PANELS",
    "UAV_RETURN_UNIT",
    "frontier_figure",
    "frontier_json",
    "has_violations",
    "violations_label",
    "write_frontier",
]
