"""Figures of the reproductions, drawn with matplotlib's Agg canvas (no display, no pyplot state).

Each ``*_figure`` function only draws: it returns a :class:`~matplotlib.figure.Figure` and writes
nothing. :func:`save` writes a figure twice, as ``<stem>.png`` (150 dpi) and ``<stem>.pdf``, each
atomically (:func:`riskmarl.io.atomic_path`); ``plot_*`` draw and save. Curves show the mean over
seeds as a line and the 95 % bootstrap band (:mod:`riskmarl.experiments.aggregate`) as a shaded
area; trade-off points show the mean with the interval as error bars, and so do the per-algorithm
estimates beside the paper's values (:func:`interval_figure`, Table III). Fig. 6's trajectories
(:func:`trajectories_figure`) and the filmstrips of episodes (:mod:`riskmarl.envs.animate`) share
the environment's colours and axis labels. The tail diagnostics draw the
empirical CDF of pooled test-episode returns (:func:`ecdf_figure`) and heatmaps of the share of
visits per cell with the risk region outlined (:func:`visits_figure`). Colours and line styles come
from the algorithms' presets (:func:`riskmarl.experiments.groups.plot_family`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from riskmarl.envs import EnvConfig
from riskmarl.envs.frames import RISK_FACE, UAV_HEX, cell_axis_labels
from riskmarl.experiments.aggregate import Curve
from riskmarl.experiments.groups import centralised, plot_family
from riskmarl.io import atomic_path
from riskmarl.stats import Estimate, ecdf

#: One colour per algorithm family (independent and centralised variants share it; centralised
#: ones are dashed), so that figures are comparable.
FAMILY_COLOURS = {
    "dqn": "#7f7f7f",
    "qr-dqn": "#8c564b",
    "cql": "#1f77b4",
    "cqr": "#2ca02c",
    "cqr-cvar": "#d62728",
    "iqn": "#9467bd",
    "online": "#000000",
}
#: The UAVs' colours: those of the environment's own pictures (:mod:`riskmarl.envs.frames`).
UAV_COLOURS = UAV_HEX


def style_of(algo: str) -> dict[str, object]:
    """Colour and line style of an algorithm preset name (e.g. ``ma-ccqr-cvar``): one colour per
    family, dashed for the centralised variant."""
    return {"color": FAMILY_COLOURS[plot_family(algo)], "linestyle": "--" if centralised(algo) else "-"}


#: Suffixes of a saved figure, in the order :func:`save` returns them.
FIGURE_SUFFIXES = (".png", ".pdf")


def figure_paths(stem: Path) -> list[Path]:
    """``[stem.png, stem.pdf]``: the files :func:`save` writes."""
    return [stem.with_suffix(suffix) for suffix in FIGURE_SUFFIXES]


def save(fig: Figure, stem: Path) -> list[Path]:
    """Save ``fig`` as ``stem.png`` and ``stem.pdf``, each atomically; returns both paths."""
    FigureCanvasAgg(fig)
    paths = figure_paths(stem)
    for path, options in zip(paths, ({"dpi": 150}, {}), strict=True):
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=path.suffix.lstrip("."), bbox_inches="tight", **options)  # type: ignore[arg-type]
    return paths


@dataclass(frozen=True)
class CurvePanel:
    """One axes of a curve figure."""

    title: str
    curves: Sequence[tuple[str, Curve]]  # (algo preset name, its curve)


def curves_figure(
    panels: Sequence[CurvePanel], ylabel: str, xlabel: str = "training epoch", suptitle: str = ""
) -> Figure:
    """Mean curve and 95 % band per algorithm, one axes per panel side by side."""
    fig = Figure(figsize=(6.4 * len(panels), 4.4))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, panel in zip(axes, panels, strict=True):
        for algo, c in panel.curves:
            if c.epochs.size == 0:
                continue
            style = style_of(algo)
            ax.plot(c.epochs, c.mean, label=f"{c.label} (n={c.n})", linewidth=1.6, **style)  # type: ignore[arg-type]
            if c.n >= 2:
                ax.fill_between(c.epochs, c.low, c.high, color=style["color"], alpha=0.18, linewidth=0)
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    # One legend, right of the last panel, so that it hides no curve.
    handles, labels = axes[-1].get_legend_handles_labels()
    if handles:
        axes[-1].legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if suptitle:
        fig.suptitle(suptitle, fontsize=11)
    return fig


def plot_curves(
    panels: Sequence[CurvePanel], stem: Path, ylabel: str, xlabel: str = "training epoch", suptitle: str = ""
) -> list[Path]:
    """:func:`curves_figure`, saved as ``stem.png`` and ``stem.pdf``."""
    return save(curves_figure(panels, ylabel, xlabel, suptitle), stem)


@dataclass(frozen=True)
class TradeoffPoint:
    """One trained setting (one lambda): sum-power and sum-AoI over seeds."""

    power_weight: float
    sum_power_w: Estimate
    sum_aoi: Estimate


def tradeoff_figure(
    series: Sequence[tuple[str, str, Sequence[TradeoffPoint]]],
    idle: tuple[float, float] | None = None,
    title: str = "",
) -> Figure:
    """Sum-AoI against sum-power: one line per algorithm through its lambda points (sorted by
    power), error bars for the 95 % intervals, and the idle point (never serve) as a star.

    ``series`` holds ``(algo preset name, label, points)``.
    """
    fig = Figure(figsize=(6.8, 4.8))
    ax = fig.subplots()
    for algo, label, points in series:
        pts = sorted(points, key=lambda p: p.sum_power_w.mean)
        if not pts:
            continue
        xs = np.array([p.sum_power_w.mean for p in pts])
        ys = np.array([p.sum_aoi.mean for p in pts])
        xerr = _errors([p.sum_power_w for p in pts])
        yerr = _errors([p.sum_aoi for p in pts])
        style = style_of(algo)
        ax.errorbar(xs, ys, xerr=xerr, yerr=yerr, marker="o", markersize=5, capsize=2, label=label, **style)  # type: ignore[arg-type]
    if idle is not None:
        ax.plot([idle[0]], [idle[1]], marker="*", markersize=14, color="black", linestyle="none", label="idle point")
    ax.set_xlabel("sum-power (W, per step)")
    ax.set_ylabel("sum-AoI (per step)")
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def plot_tradeoff(
    series: Sequence[tuple[str, str, Sequence[TradeoffPoint]]],
    stem: Path,
    idle: tuple[float, float] | None = None,
    title: str = "",
) -> list[Path]:
    """:func:`tradeoff_figure`, saved as ``stem.png`` and ``stem.pdf``."""
    return save(tradeoff_figure(series, idle, title), stem)


def _errors(estimates: Sequence[Estimate]) -> np.ndarray | None:
    if not any(e.n >= 2 for e in estimates):
        return None
    lo = [e.mean - e.low if e.n >= 2 and not math.isnan(e.low) else 0.0 for e in estimates]
    hi = [e.high - e.mean if e.n >= 2 and not math.isnan(e.high) else 0.0 for e in estimates]
    return np.array([lo, hi])


@dataclass(frozen=True)
class TrajectoryPanel:
    """One episode's UAV cells ``positions [T + 1, I, 2]`` (start cell first)."""

    title: str
    positions: np.ndarray


def trajectories_figure(config: EnvConfig, panels: Sequence[TrajectoryPanel], suptitle: str = "") -> Figure:
    """The grid with the risk region shaded, devices as crosses and each UAV's path (start: circle,
    end: square), one axes per panel; axes in cell indices (the cell side L_c in the x label), and
    a legend of the devices, the UAVs, the risk region and the start and end markers."""
    fig = Figure(figsize=(4.8 * len(panels), 5.3))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    g = config.grid_size
    xlabel, ylabel = cell_axis_labels(config)
    for ax, panel in zip(axes, panels, strict=True):
        pos = np.asarray(panel.positions)
        assert pos.ndim == 3 and pos.shape[1:] == (config.n_uavs, 2), pos.shape  # [T + 1, I, 2]
        for x, y in config.risk_cells:
            ax.add_patch(Rectangle((x - 0.5, y - 0.5), 1, 1, color=RISK_FACE, linewidth=0, zorder=0))
        dev = np.asarray(config.devices)
        ax.scatter(dev[:, 0], dev[:, 1], marker="x", s=60, color="black", zorder=3, label="devices")
        for i in range(config.n_uavs):
            colour = UAV_COLOURS[i % len(UAV_COLOURS)]
            # A small per-UAV offset keeps overlapping paths apart.
            off = (i - (config.n_uavs - 1) / 2) * 0.12
            xs, ys = pos[:, i, 0] + off, pos[:, i, 1] + off
            ax.plot(xs, ys, color=colour, linewidth=1.5, alpha=0.85, zorder=2, label=f"UAV {i + 1}")
            ax.plot(xs[0], ys[0], marker="o", color=colour, markersize=8, zorder=4)
            ax.plot(xs[-1], ys[-1], marker="s", color=colour, markersize=8, zorder=4)
        ax.set_xlim(-0.5, g - 0.5)
        ax.set_ylim(-0.5, g - 0.5)
        ax.set_xticks(range(g))
        ax.set_yticks(range(g))
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        handles, _ = ax.get_legend_handles_labels()
        handles += [
            Patch(facecolor=RISK_FACE, edgecolor="none", label="risk region"),
            Line2D([], [], marker="o", color="#555555", linestyle="none", markersize=7, label="start"),
            Line2D([], [], marker="s", color="#555555", linestyle="none", markersize=7, label="end"),
        ]
        ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3)
    if suptitle:
        fig.suptitle(suptitle, fontsize=11)
    return fig


def plot_trajectories(
    config: EnvConfig, panels: Sequence[TrajectoryPanel], stem: Path, suptitle: str = ""
) -> list[Path]:
    """:func:`trajectories_figure`, saved as ``stem.png`` and ``stem.pdf``."""
    return save(trajectories_figure(config, panels, suptitle), stem)


@dataclass(frozen=True)
class IntervalRow:
    """One algorithm in a panel of :func:`interval_figure`: our estimate over seeds, and a
    reference value beside it (the paper's; None: none)."""

    algo: str
    label: str
    estimate: Estimate
    reference: float | None = None


@dataclass(frozen=True)
class IntervalPanel:
    """One metric of :func:`interval_figure`."""

    title: str
    xlabel: str
    rows: Sequence[IntervalRow]


def interval_figure(panels: Sequence[IntervalPanel], reference_label: str = "paper", suptitle: str = "") -> Figure:
    """One axes per metric, side by side, one row per algorithm (top down, in the order given,
    named on the left): our mean as a dot in the algorithm's colour with its 95 % interval as a
    horizontal error bar (none for a single seed), and the reference value as a hollow black
    diamond. An algorithm without a finished run has an empty row."""
    n_rows = max((len(p.rows) for p in panels), default=1)
    fig = Figure(figsize=(3.4 * len(panels) + 1.4, 0.42 * n_rows + 1.5), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)[0]
    for ax, panel in zip(axes, panels, strict=True):
        for k, row in enumerate(panel.rows):
            y = n_rows - 1 - k
            est = row.estimate
            if est.n and not math.isnan(est.mean):
                spread = est.n >= 2 and not (math.isnan(est.low) or math.isnan(est.high))
                xerr = np.array([[est.mean - est.low], [est.high - est.mean]]) if spread else None
                colour = style_of(row.algo)["color"]
                ax.errorbar([est.mean], [y], xerr=xerr, fmt="o", color=colour, markersize=6, capsize=3, zorder=3)
            if row.reference is not None:
                ax.plot(
                    [row.reference],
                    [y],
                    marker="D",
                    markersize=7,
                    markerfacecolor="none",
                    markeredgecolor="black",
                    linestyle="none",
                    zorder=4,
                )
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(panel.xlabel, fontsize=8)
        ax.grid(True, axis="x", alpha=0.3)
        ax.set_ylim(-0.6, n_rows - 0.4)
    first = panels[0].rows if panels else []
    axes[0].set_yticks([n_rows - 1 - k for k in range(len(first))], [r.label for r in first], fontsize=8)
    handles = [
        Line2D([], [], marker="o", color="#555555", markersize=6, label="ours: mean over seeds, 95 % interval"),
        Line2D(
            [],
            [],
            marker="D",
            markerfacecolor="none",
            markeredgecolor="black",
            linestyle="none",
            markersize=7,
            label=reference_label,
        ),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    if suptitle:
        fig.suptitle(suptitle, fontsize=11)
    return fig


@dataclass(frozen=True)
class EcdfPanel:
    """One axes of an ECDF figure: per algorithm its values (returns / 1000), and a reference
    value drawn as a vertical dashed line (the dataset's worst episode; None: no line)."""

    title: str
    lines: Sequence[tuple[str, str, np.ndarray]]  # (algo preset name, label, values [n])
    reference: float | None = None
    reference_label: str = "dataset's worst episode"


def _grid_shape(n: int, max_cols: int = 3) -> tuple[int, int]:
    cols = max(1, min(n, max_cols))
    return math.ceil(n / cols), cols


def ecdf_figure(panels: Sequence[EcdfPanel], xlabel: str = "test episode return / 1000", suptitle: str = "") -> Figure:
    """The empirical CDF of each algorithm's values as a step line (the share of values <= x),
    in the algorithm's colour and line style, one axes per panel (at most three per row)."""
    n_rows, n_cols = _grid_shape(len(panels))
    fig = Figure(figsize=(6.0 * n_cols, 4.2 * n_rows))
    axes = fig.subplots(n_rows, n_cols, squeeze=False).ravel()
    for ax, panel in zip(axes, panels, strict=False):
        for algo, label, values in panel.lines:
            x, f = ecdf(values)
            if x.size == 0:
                continue
            # From F = 0 left of the smallest value, a step up at every value.
            xs, fs = np.concatenate([x[:1], x]), np.concatenate([[0.0], f])
            ax.step(xs, fs, where="post", label=label, linewidth=1.5, **style_of(algo))  # type: ignore[arg-type]
        if panel.reference is not None:
            ax.axvline(panel.reference, color="black", linestyle="--", linewidth=1.0, label=panel.reference_label)
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("share of test episodes with return <= x")
        ax.set_ylim(0.0, 1.02)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    if suptitle:
        fig.suptitle(suptitle, fontsize=11)
    return fig


def risk_outline(cells: Sequence[tuple[int, int]]) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The boundary of a set of grid cells (each drawn as the unit square around its centre
    ``(x, y)``): the cell sides that border a cell outside the set, as line segments."""
    inside = set(cells)
    segments: list[tuple[tuple[float, float], tuple[float, float]]] = []
    for x, y in sorted(inside):
        lo_x, hi_x, lo_y, hi_y = x - 0.5, x + 0.5, y - 0.5, y + 0.5
        if (x - 1, y) not in inside:
            segments.append(((lo_x, lo_y), (lo_x, hi_y)))
        if (x + 1, y) not in inside:
            segments.append(((hi_x, lo_y), (hi_x, hi_y)))
        if (x, y - 1) not in inside:
            segments.append(((lo_x, lo_y), (hi_x, lo_y)))
        if (x, y + 1) not in inside:
            segments.append(((lo_x, hi_y), (hi_x, hi_y)))
    return segments


@dataclass(frozen=True)
class VisitPanel:
    """One heatmap: the share of visits per cell, ``share [grid, grid]`` indexed ``[x, y]``."""

    title: str
    share: np.ndarray


def visits_figure(rows: Sequence[tuple[EnvConfig, Sequence[VisitPanel]]], suptitle: str = "") -> Figure:
    """Small multiples of visit heatmaps: one row per ``(config, panels)`` (a setting), one axes
    per panel (an algorithm), one colour scale for all, with the config's risk region outlined in
    red and its devices as crosses."""
    n_cols = max(len(panels) for _, panels in rows)
    fig = Figure(figsize=(3.3 * n_cols + 1.2, 3.5 * len(rows)))
    axes = fig.subplots(len(rows), n_cols, squeeze=False)
    vmax = max((float(np.max(p.share)) for _, panels in rows for p in panels), default=0.0) or 1.0
    image = None
    for (config, panels), row_axes in zip(rows, axes, strict=True):
        g = config.grid_size
        dev = np.asarray(config.devices)
        outline = risk_outline(config.risk_cells)
        for ax, panel in zip(row_axes, panels, strict=False):
            share = np.asarray(panel.share)
            assert share.shape == (g, g), share.shape  # [x, y]
            # imshow draws [row, column] = [y, x]; origin lower puts y = 0 at the bottom.
            image = ax.imshow(
                share.T, origin="lower", cmap="viridis", vmin=0.0, vmax=vmax, extent=(-0.5, g - 0.5, -0.5, g - 0.5)
            )
            ax.add_collection(LineCollection(outline, colors="#ff3030", linewidths=1.6, zorder=3))
            ax.scatter(dev[:, 0], dev[:, 1], marker="x", s=28, color="white", linewidths=1.2, zorder=4)
            ax.set_xlim(-0.5, g - 0.5)
            ax.set_ylim(-0.5, g - 0.5)
            ax.set_xticks(range(0, g, max(1, g // 5)))
            ax.set_yticks(range(0, g, max(1, g // 5)))
            ax.set_title(panel.title, fontsize=8)
        for ax in row_axes[len(panels) :]:
            ax.set_visible(False)
    if image is not None:
        fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8, label="share of UAV-steps")
    if suptitle:
        fig.suptitle(suptitle, fontsize=11)
    return fig


__all__ = [
    "FIGURE_SUFFIXES",
    "CurvePanel",
    "EcdfPanel",
    "IntervalPanel",
    "IntervalRow",
    "TradeoffPoint",
    "TrajectoryPanel",
    "VisitPanel",
    "curves_figure",
    "ecdf_figure",
    "figure_paths",
    "interval_figure",
    "plot_curves",
    "plot_tradeoff",
    "plot_trajectories",
    "risk_outline",
    "save",
    "style_of",
    "tradeoff_figure",
    "trajectories_figure",
    "visits_figure",
]
