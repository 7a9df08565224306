"""Renderers: the finished run folders of a reproduction -> report blocks and artifacts.

A renderer reads (``metrics.csv`` and ``summary.json`` through the cells' rows, the idle cells'
``metrics.csv``, Fig. 6's ``trajectory.npz``, every cell's ``tail.json`` / ``tail.npz``) and returns
what the report shows: Markdown blocks
(:mod:`riskmarl.experiments.report`) and *artifacts*, the content of the files beside the report
(a figure, a table as CSV rows or Markdown text). It runs no rollout, trains nothing and writes
nothing: :mod:`riskmarl.experiments.writer` writes the artifacts and the report. Rendering the
same folder twice gives the same report. (Fig. 6's filmstrips step the environment through the
actions ``trajectory.npz`` recorded, :func:`riskmarl.envs.animate.replay`: no policy is run.)

Every renderer ends its section with the *tail diagnostics* (:func:`tail_section`), since the
paper's claims are about the tail of the returns and a table of means hides it: a table of CVaR at
0.05, 0.15 and 0.25 and of the test episodes worse than the dataset's worst episode (mean and 95 %
interval over seeds, per algorithm and setting), the empirical CDF of the pooled test-episode
returns, and heatmaps of the cells the final policies visit.

:func:`render_report` renders every experiment recorded in a folder's ledger
(``reproduce.json``); :func:`report_blocks` adds the header of each section (the command, the
profile, the wall time from the ledger).
"""

from __future__ import annotations

import functools
import math
import os
import platform
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from riskmarl import __version__
from riskmarl.algos import ALGORITHMS
from riskmarl.envs import resolve
from riskmarl.experiments import report as rp
from riskmarl.experiments.aggregate import Curve, curve
from riskmarl.experiments.cell import METRICS_FILE, TAIL_FILE, TRAJECTORY_FILE, run_dir_of
from riskmarl.experiments.groups import CENTRAL_OF, CONSERVATIVE_QUANTILE_INDEPENDENT, PLAIN_INDEPENDENT, paper_name
from riskmarl.experiments.paper import PAPER_CLAIMS, PAPER_TABLE3
from riskmarl.experiments.plots import (
    CurvePanel,
    EcdfPanel,
    IntervalPanel,
    IntervalRow,
    TradeoffPoint,
    TrajectoryPanel,
    VisitPanel,
    curves_figure,
    ecdf_figure,
    figure_paths,
    interval_figure,
    tradeoff_figure,
    trajectories_figure,
    visits_figure,
)
from riskmarl.experiments.registry import EXPERIMENT_DEFS, EXPERIMENTS, Experiment, Profile, Setting
from riskmarl.experiments.spec import BEHAVIOUR_ALGO, CellSpec
from riskmarl.experiments.sweep import table_rows
from riskmarl.experiments.tails import (
    STUCK_KEY,
    TAIL_CVAR_KEYS,
    TAIL_LABELS,
    WORSE_KEY,
    TailGroup,
    read_tail,
    share_in,
    tail_csv_row,
    visit_share,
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


# ================================================================================ the report
@dataclass
class Section:
    """One experiment's part of the report, without its header (see :func:`report_blocks`)."""

    name: str
    exp: Experiment
    profile: Profile
    seeds: int
    status: str
    rendered: Rendered


@dataclass
class Report:
    sections: list[Section]

    @property
    def artifacts(self) -> list[Artifact]:
        return [a for s in self.sections for a in s.rendered.artifacts]

    @property
    def tables(self) -> dict[str, str]:
        """The Markdown table of each experiment."""
        return {s.name: s.rendered.table for s in self.sections}


def render_report(out: str | os.PathLike[str], ledger: dict[str, Any]) -> Report:
    """Render every experiment recorded in ``ledger`` (the folder's ``reproduce.json``) from the
    run folders under ``out``. Reads only; see :func:`report_blocks` for the blocks."""
    out = Path(out)
    sections = []
    for name in EXPERIMENTS:
        entry = ledger.get(name)
        if entry is None:
            continue
        profile = Profile.from_dict(entry["profile"])
        ctx = context(out, name, profile, int(entry["seeds"]))
        rendered = RENDERERS[ctx.exp.renderer](ctx)
        sections.append(Section(name, ctx.exp, profile, ctx.seeds, _status_line(ctx), rendered))
    return Report(sections)


def report_blocks(report: Report, ledger: dict[str, Any]) -> list[rp.Block]:
    """The blocks of ``report.md``: a header, then per experiment its command, profile and wall
    time (from ``ledger``), its rendered blocks and the paper's claims."""
    blocks: list[rp.Block] = [
        rp.Heading("Reproduction of the paper's experiments", 1),
        rp.Para(
            f"riskmarl {__version__}, Python {platform.python_version()}, {platform.platform()}, "
            f"{os.cpu_count()} CPU cores. Results below are ours, computed from the run folders under `runs/`; "
            "the paper's published values sit beside them where the paper gives one. Means are over training "
            "seeds (one dataset per setting, data seed 0) with 95 % percentile-bootstrap intervals "
            "(10,000 resamples, seed 0); `± h` is half the interval's width and `n` the number of seeds."
        ),
    ]
    for section in report.sections:
        entry = ledger[section.name]
        profile, exp = section.profile, section.exp
        blocks.append(rp.Heading(f"{exp.paper}: {exp.title}", 2))
        wall = entry.get("wall_s", entry.get("sweep_wall_s"))
        blocks.append(
            rp.Bullets(
                [
                    f"command: `{entry['command']}`",
                    f"profile `{profile.name}`: {profile.epochs} epochs, {profile.eval_episodes} test episodes per "
                    f"epoch, {entry['seeds']} training seeds, datasets from {profile.collect_episodes} episodes of "
                    "online-DQN experience",
                    f"wall time of that command: {_fmt_time(wall)} (backend {entry.get('backend')}, "
                    f"workers {entry.get('workers') or os.cpu_count()}; the cells it shares with other "
                    "experiments ran once)",
                    section.status,
                ]
            )
        )
        if profile.name != "full":
            blocks.append(
                rp.Para(
                    f"**This is not the paper's protocol** ({profile.epochs} epochs, {profile.seeds} seeds, "
                    f"{profile.eval_episodes} test episodes, a collection of {profile.collect_episodes} episodes"
                    + (
                        f" with the exploration decaying over {profile.epsilon_decay_steps} steps"
                        if profile.epsilon_decay_steps is not None
                        else ""
                    )
                    + (
                        f", dataset fractions x {profile.fraction_scale:g} (at most 50 %)"
                        if profile.fraction_scale != 1.0
                        else ""
                    )
                    + "): where a section lists which of the paper's claims its numbers support, they are "
                    "this small run's, with its wide intervals."
                )
            )
        blocks += section.rendered.blocks
        blocks.append(rp.Para("The paper's text about this experiment:"))
        blocks.append(rp.Bullets(PAPER_CLAIMS[section.name]))
    return blocks


def _fmt_time(seconds: Any) -> str:
    if seconds is None:
        return "n/a"
    s = float(seconds)
    return f"{s:.0f} s ({s / 60:.1f} min)"


def _status_line(ctx: Context) -> str:
    rows = ctx.rows
    done = sum(r["status"] == "done" for r in rows)
    failed = [r for r in rows if r["status"] == "failed"]
    text = f"cells: {done} of {len(rows)} done"
    if failed:
        text += f", {len(failed)} failed (first: `{failed[0]['name']}`: {failed[0]['error']})"
    pending = len(rows) - done - len(failed)
    if pending:
        text += f", {pending} not finished"
    for row in ctx.idle_rows:
        if row["status"] != "done":
            text += f"; idle-point cell `{row['name']}`: {row['status']}" + (
                f" ({row['error']})" if row["error"] else ""
            )
    return text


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


# ---------------------------------------------------------------------------------- renderers
def render_curves(ctx: Context) -> Rendered:
    """Figs. 4 and 7: return per epoch (mean and band over seeds), one panel per dataset size."""
    settings = ctx.exp.settings(ctx.profile)
    panels = []
    conv_rows: list[list[str]] = []
    curves_by: dict[tuple[str, float], Curve] = {}
    for s in settings:
        items = []
        for algo in ctx.exp.algos:
            c = curve(_label(algo), ctx.runs(algo, s), "return_avg")
            items.append((algo, c))
            curves_by[(algo, s.fraction)] = c
            if c.n:
                conv_rows.append(
                    [
                        _label(algo),
                        f"{100 * s.fraction:g} %",
                        f"{c.mean[-1]:.4f}",
                        f"{float(np.max(c.mean)):.4f}",
                        f"{convergence_epoch(c):g}",
                    ]
                )
        panels.append(CurvePanel(f"{s.scenario}, {100 * s.fraction:g} % dataset, P_risk = {s.risk_penalty:g}", items))
    figure = curves_figure(panels, ylabel="average test return / 1000", suptitle=f"{ctx.exp.paper} (ours)")
    image, fig_artifact = _figure(
        ctx,
        figure,
        f"{ctx.exp.paper} (ours): average test return over {ctx.profile.eval_episodes} test "
        "episodes after each epoch, divided by 1000; mean over seeds with its 95 % bootstrap band.",
    )
    extra = ("fraction",) if len(settings) > 1 else ()
    table, table_artifacts = _summary_table(ctx, settings, extra)
    blocks: list[rp.Block] = [
        image,
        table,
        rp.Table(
            ["algorithm", "dataset", "final return", "best return", "converged at epoch"],
            conv_rows,
            caption="Convergence of the mean curve: the first epoch from which it stays within 5 % of its range "
            "of its final level (mean of the last 10 % of epochs).",
        ),
    ]
    blocks += _curve_comparison(ctx, settings, curves_by)
    tail_blocks, tail_artifacts = tail_section(ctx)
    return Rendered(
        blocks + tail_blocks,
        [fig_artifact, *table_artifacts, *tail_artifacts],
        rp.markdown_table(table.columns, table.rows),
    )


def _curve_comparison(
    ctx: Context, settings: Sequence[Setting], curves: dict[tuple[str, float], Curve]
) -> list[rp.Block]:
    items: list[str] = []
    summary = ctx.summary()
    if any(a in CENTRAL_OF.values() for a in ctx.exp.algos):  # Fig. 7: each pair of training styles
        for s in settings:
            for ind, cen in CENTRAL_OF.items():
                e_ind = _est(_find(summary, ind, s), "return_avg")
                e_cen = _est(_find(summary, cen, s), "return_avg")
                if e_ind.n and e_cen.n:
                    items.append(
                        f"{100 * s.fraction:g} %: {_label(cen)} minus {_label(ind)} final return: "
                        f"{e_cen.mean - e_ind.mean:+.4f}"
                    )
    else:  # Fig. 4: conservative against non-conservative independent learners
        s = settings[0]
        finals = {a: _est(_find(summary, a, s), "return_avg") for a in ctx.exp.algos}
        conservative = [a for a in ctx.exp.algos if a not in PLAIN_INDEPENDENT]
        cons = [a for a in conservative if finals[a].n]
        base = [a for a in PLAIN_INDEPENDENT if a in finals and finals[a].n]
        if cons and base:
            worst_cons = min(cons, key=lambda a: finals[a].mean)
            best_base = max(base, key=lambda a: finals[a].mean)
            gap = finals[worst_cons].mean - finals[best_base].mean
            items.append(
                f"Final return of the weakest conservative algorithm ({_label(worst_cons)}) minus that of the best "
                f"non-conservative one ({_label(best_base)}): {gap:+.4f} (the paper: positive, the non-conservative "
                "ones fail)."
            )
        # The quantile learners first: the paper's claim names them first.
        quantile_first = [a for a in conservative if a in CONSERVATIVE_QUANTILE_INDEPENDENT]
        for a in quantile_first + [a for a in conservative if a not in quantile_first]:
            c = curves.get((a, s.fraction))
            if c is not None and c.n:
                items.append(
                    f"{_label(a)} converges at epoch {convergence_epoch(c):g} by our measure "
                    f"(the paper: about 30 for MA-CIQR and MA-CIQR-CVaR, slower for MA-CIQL)."
                )
    if not items:
        return []
    return [rp.Para("Our numbers for the paper's claims (computed, not tuned):"), rp.Bullets(items)]


def render_tradeoff(ctx: Context) -> Rendered:
    """Figs. 5 and 8: sum-AoI against sum-power over the lambda sweep, with the idle point that the
    experiment's idle cell measured."""
    settings = ctx.exp.settings(ctx.profile)
    summary = ctx.summary()
    series = []
    for algo in ctx.exp.algos:
        points = []
        for s in settings:
            row = _find(summary, algo, s)
            if row is not None:
                points.append(TradeoffPoint(s.power_weight, _est(row, "sum_power_w"), _est(row, "sum_aoi")))
        series.append((algo, _label(algo), points))
    env = resolve(settings[0].scenario)
    idle = ctx.idle_point(settings[0].scenario)
    figure = tradeoff_figure(series, idle=idle, title=f"{ctx.exp.paper} (ours): {ctx.exp.title}")
    image, fig_artifact = _figure(
        ctx,
        figure,
        f"{ctx.exp.paper} (ours): time-averaged sum-AoI against sum-power (W) of the final "
        "policies, one point per lambda (mean over seeds, 95 % bootstrap intervals as error bars); the star "
        "is the idle point.",
    )
    table, table_artifacts = _summary_table(ctx, settings, ("power_weight", "risk_penalty"))
    # Which algorithm has the best average return (the objective the reward weighs) at each lambda.
    wins: dict[str, int] = {}
    for s in settings:
        cands = [(a, _est(_find(summary, a, s), "return_avg")) for a in ctx.exp.algos]
        cands = [(a, e) for a, e in cands if e.n]
        if cands:
            best = max(cands, key=lambda ae: ae[1].mean)[0]
            wins[best] = wins.get(best, 0) + 1
    items = [f"Best average return at {n} of {len(settings)} lambda values: {_label(a)}" for a, n in wins.items()]
    m = env.n_devices
    if idle is None:
        items.append("Idle point: not measured (its idle cell has not finished).")
    else:
        items.append(
            f"Idle point measured on the test episodes: sum-power {idle[0]:g} W, sum-AoI {idle[1]:.1f}. The paper "
            f"describes it as the maximum AoI, M x A_max = {m * env.aoi_max}; ours is lower because every episode "
            f"starts with AoI 1 and lasts {env.episode_length} steps, so the time-averaged sum-AoI of never serving "
            f"is M x mean(min(t + 1, A_max)) = {idle[1]:.1f}."
        )
    pairs = [(ind, CENTRAL_OF[ind]) for ind in ctx.exp.algos if CENTRAL_OF.get(ind) in ctx.exp.algos]
    for ind, cen in pairs:  # Fig. 8: each pair of training styles
        diffs = [
            _est(_find(summary, cen, s), "return_avg").mean - _est(_find(summary, ind, s), "return_avg").mean
            for s in settings
        ]
        diffs = [d for d in diffs if not math.isnan(d)]
        if diffs:
            items.append(
                f"{_label(cen)} minus {_label(ind)} average return, mean over lambda: {float(np.mean(diffs)):+.4f}"
            )
    blocks: list[rp.Block] = [
        image,
        table,
        rp.Para("Our numbers for the paper's claims (computed, not tuned):"),
        rp.Bullets(items),
    ]
    tail_blocks, tail_artifacts = tail_section(ctx)
    return Rendered(
        blocks + tail_blocks,
        [fig_artifact, *table_artifacts, *tail_artifacts],
        rp.markdown_table(table.columns, table.rows),
    )


def _filmstrip(ctx: Context, cell: CellSpec, data: Any, positions: np.ndarray) -> tuple[rp.Image, FigureArtifact] | str:
    """The filmstrip of a seed-0 cell's recorded episode (``trajectory.npz``), replayed from its
    recorded actions (:func:`riskmarl.envs.animate.replay`: the environment, not the policy, so no
    rollout), or why there is none."""
    # lazy: plotting only: the filmstrips
    from riskmarl.envs.animate import default_steps, filmstrip_figure, replay

    label = _label(cell.algo)
    if "actions" not in data.files:
        return (
            f"{label}: no filmstrip: its `{TRAJECTORY_FILE}` was recorded by an older version, without the actions; "
            "delete the file and run the same command again to record it (without training again)"
        )
    seed = int(data["seed"]) if "seed" in data.files else None
    episode = replay(cell.env_config(), seed, data["actions"]) if seed is not None else None
    if episode is None or not np.array_equal(episode.positions, positions):
        return (
            f"{label}: no filmstrip: replaying the recorded actions of `{TRAJECTORY_FILE}` does not give its recorded "
            "cells (a file of another version of the environment?); delete it and run the same command again"
        )
    steps = default_steps(episode.steps)
    title = f"{ctx.exp.paper} (ours), {label} (seed 0): the first test episode (seed {seed})"
    figure = filmstrip_figure([episode], steps, title=title, row_labels=[label])
    caption = (
        f"{ctx.exp.paper} (ours), {label}: the same episode as a filmstrip at steps {', '.join(map(str, steps))}, "
        "replayed from the actions its cell recorded. Devices are shaded and numbered by their AoI; a line joins "
        "each UAV to the device it serves at that step; a red star marks a UAV that draws the risk penalty at that "
        f"step; each frame's header gives the return so far (the test return / 1000: the episode's is "
        f"{episode.test_return:.4f}) and the risk events so far (`riskmarl render` draws any policy so, "
        "docs/visualisation.md)."
    )
    return _figure(ctx, figure, caption, f"{ctx.folder}/{ctx.exp.name}_filmstrip_{cell.algo}")


def render_trajectories(ctx: Context) -> Rendered:
    """Fig. 6: the first test episode of the seed-0 policies, as their cells recorded it
    (``trajectory.npz``), and the same episodes as filmstrips (one per algorithm)."""
    # lazy: import cost: the rollout code only for this section
    from riskmarl.evaluate import TEST_SEED

    s = ctx.exp.settings(ctx.profile)[0]
    env = resolve(s.scenario, power_weight=s.power_weight, risk_penalty=s.risk_penalty)
    panels = []
    items = []
    strips: list[tuple[rp.Image, FigureArtifact]] = []
    notes: list[str] = []
    for algo in ctx.exp.algos:
        cell = next((c for c in ctx.cells if c.algo == algo and c.seed == 0), None)
        path = run_dir_of(ctx.out, cell) / TRAJECTORY_FILE if cell is not None else None
        if cell is None or path is None or not path.is_file():
            items.append(f"{_label(algo)}: no finished seed-0 policy")
            continue
        with np.load(path) as data:
            positions, in_risk = data["positions"], data["in_risk_region"]  # [T + 1, I, 2], [T, I]
            strip = _filmstrip(ctx, cell, data, positions)
        steps_in = int(in_risk.any(axis=1).sum())
        panels.append(
            TrajectoryPanel(
                f"{_label(algo)} (seed 0): {steps_in} of {in_risk.shape[0]} steps in the risk region", positions
            )
        )
        if isinstance(strip, str):
            notes.append(strip)
        else:
            strips.append(strip)
    blocks: list[rp.Block] = []
    artifacts: list[Artifact] = []
    if panels:
        image, fig_artifact = _figure(
            ctx,
            trajectories_figure(env, panels, suptitle=f"{ctx.exp.paper} (ours)"),
            f"{ctx.exp.paper} (ours): the first test episode (seed {TEST_SEED}) of "
            "each seed-0 policy; shaded: risk region, crosses: devices, circle: start, square: end; axes in cells "
            f"of L_c = {env.cell_size_m:g} m.",
        )
        blocks.append(image)
        artifacts.append(fig_artifact)
    for strip_image, strip_artifact in strips:
        blocks.append(strip_image)
        artifacts.append(strip_artifact)
    if notes:
        blocks.append(rp.Bullets(notes))
    table, table_artifacts = _summary_table(ctx, [s])
    artifacts += table_artifacts
    blocks.append(table)
    summary = ctx.summary()
    neutral, averse = ctx.exp.algos[0], ctx.exp.algos[1]
    a, b = _est(_find(summary, neutral, s), "violations_pct"), _est(_find(summary, averse, s), "violations_pct")
    if a.n and b.n:
        items.append(
            f"Violations (time steps with a UAV in the risk region, over all test episodes and seeds): "
            f"{_label(neutral)} {a.format(2, ' %')}, {_label(averse)} {b.format(2, ' %')}; difference "
            f"{b.mean - a.mean:+.2f} points (the paper: the CVaR policy avoids the region)."
        )
    if items:
        blocks += [rp.Para("Our numbers for the paper's claims (computed, not tuned):"), rp.Bullets(items)]
    tail_blocks, tail_artifacts = tail_section(ctx)
    return Rendered(blocks + tail_blocks, artifacts + tail_artifacts, rp.markdown_table(table.columns, table.rows))


#: The metrics of Table III, their labels (the column titles; returns in the paper's unit, / 1000)
#: and their digits.
TABLE3_METRICS = (
    ("return_avg", "average return / 1000", 4),
    ("return_cvar", "CVaR_0.15 return / 1000", 4),
    ("violations_pct", "violations %", 2),
)


def _table3_image(ctx: Context, algos: Sequence[str], s: Setting) -> tuple[rp.Image, FigureArtifact]:
    """Table III as a figure: per metric, our mean and 95 % interval per algorithm beside the paper's value."""
    summary = ctx.summary()
    xlabels = ("test return / 1000", "CVaR_0.15 of the test return / 1000", "% of test steps with a UAV in the region")
    panels = [
        IntervalPanel(
            label,
            xlabel,
            [IntervalRow(a, _label(a), _est(_find(summary, a, s), metric), PAPER_TABLE3[a][k]) for a in algos],
        )
        for k, ((metric, label, _), xlabel) in enumerate(zip(TABLE3_METRICS, xlabels, strict=True))
    ]
    figure = interval_figure(panels, reference_label="the paper's Table III", suptitle=f"{ctx.exp.paper} (ours)")
    caption = (
        f"{ctx.exp.paper} (ours) as a figure: per algorithm, our mean over training seeds (dot) with its 95 % "
        "bootstrap interval (bar; none for the one online MA-DQN behaviour policy) beside the paper's value "
        "(hollow diamond). Returns are the test return divided by 1000, as in the paper."
    )
    return _figure(ctx, figure, caption)


def render_table3(ctx: Context) -> Rendered:
    """Table III: ours (mean ± CI over seeds) beside the paper's values, with the differences, and
    the same as a figure (:func:`_table3_image`)."""
    s = ctx.exp.settings(ctx.profile)[0]
    summary = ctx.summary()
    algos = [BEHAVIOUR_ALGO, *ctx.exp.algos]
    columns = [
        "algorithm",
        "average return / 1000",
        "paper",
        "Δ",
        "CVaR_0.15 return / 1000",
        "paper",
        "Δ",
        "violations %",
        "paper",
        "Δ",
        "n",
    ]
    md_rows: list[list[str]] = []
    csv_rows: list[dict[str, Any]] = []
    metrics = tuple(m for m, _, _ in TABLE3_METRICS)
    inside: list[str] = []  # (algorithm, metric) pairs whose published value is inside our interval
    assessed = 0
    for algo in algos:
        row = _find(summary, algo, s)
        paper = PAPER_TABLE3[algo]
        cells_md = [_label(algo)]
        record: dict[str, Any] = {"algorithm": _label(algo), "algo": algo, "n": row["n"] if row else 0}
        for (metric, label, digits), published in zip(TABLE3_METRICS, paper, strict=True):
            est = _est(row, metric)
            delta = est.mean - published
            cells_md += [est.format(digits), f"{published:.{digits}f}", f"{delta:+.{digits}f}" if est.n else "n/a"]
            record.update(
                {
                    f"{metric}_mean": est.mean,
                    f"{metric}_ci_low": est.low,
                    f"{metric}_ci_high": est.high,
                    f"{metric}_paper": published,
                    f"{metric}_diff": delta,
                }
            )
            if est.n >= 2:
                assessed += 1
                if est.contains(published):
                    inside.append(f"{_label(algo)} {label.removesuffix(' / 1000')}")
        cells_md.append(str(record["n"]))
        md_rows.append(cells_md)
        csv_rows.append(record)
    text = rp.markdown_table(columns, md_rows)
    artifacts: list[Artifact] = [
        CsvArtifact(f"{ctx.folder}/table3.csv", csv_rows),
        TextArtifact(f"{ctx.folder}/table3.md", text + "\n"),
    ]
    ours_order = sorted(
        (a for a in algos if _find(summary, a, s)), key=lambda a: -_est(_find(summary, a, s), "return_avg").mean
    )
    paper_order = sorted(algos, key=lambda a: -PAPER_TABLE3[a][0])
    image, fig_artifact = _table3_image(ctx, algos, s)
    artifacts.append(fig_artifact)
    agreement = (
        f"The paper's value lies inside our 95 % interval for {len(inside)} of the {assessed} values with an "
        "interval" + (f": {', '.join(inside)}." if inside else ".")
    )
    blocks: list[rp.Block] = [
        rp.Table(
            columns,
            md_rows,
            caption="Table III, ours (mean ± half-width of the 95 % bootstrap interval over "
            "training seeds; the online MA-DQN row is the one behaviour policy that collected the dataset, "
            "so it has no interval) beside the paper's values; Δ = ours - paper. Returns are the test return "
            "divided by 1000, the paper's unit. Also in `table3/table3.csv`.",
        ),
        image,
        rp.Para(agreement),
        rp.Para(
            "Ranking by average return, ours: "
            + " > ".join(_label(a) for a in ours_order)
            + "; the paper's: "
            + " > ".join(_label(a) for a in paper_order)
            + "."
        ),
        rp.Para("Which of the paper's claims about Table III our numbers support (computed from the table above):"),
        rp.Bullets(table3_claims({(a, m): _est(_find(summary, a, s), m) for a in ctx.exp.algos for m in metrics})),
    ]
    tail_blocks, tail_artifacts = tail_section(ctx)
    return Rendered(blocks + tail_blocks, artifacts + tail_artifacts, text)


def _claim(
    text: str, better: Sequence[tuple[str, Estimate]], worse: Sequence[tuple[str, Estimate]], higher: bool
) -> str:
    """``text`` with its verdict: supported when every ``better`` mean beats every ``worse`` mean
    (higher, or lower with ``higher=False``), and whether the 95 % intervals separate too."""
    if not better or not worse or any(e.n == 0 for _, e in (*better, *worse)):
        return f"{text}: **cannot be assessed** (an algorithm has no finished run)"
    sign = 1.0 if higher else -1.0
    worst_better = min(better, key=lambda x: sign * x[1].mean)
    best_worse = max(worse, key=lambda x: sign * x[1].mean)
    means = (
        f"{_label(worst_better[0])} {worst_better[1].mean:.4g} against "
        f"{_label(best_worse[0])} {best_worse[1].mean:.4g}"
    )
    if sign * worst_better[1].mean <= sign * best_worse[1].mean:
        return f"{text}: **not supported** ({means})"
    a, b = worst_better[1], best_worse[1]
    apart = (a.low > b.high) if higher else (a.high < b.low)
    seeds = min(a.n, b.n)
    if seeds < 3:
        strength = f"by the means ({seeds} seed{'s' if seeds != 1 else ''}: too few for an interval to mean much)"
    else:
        strength = "beyond the 95 % intervals" if apart else "by the means; the 95 % intervals overlap"
    return f"{text}: **supported**, {strength} ({means})"


def table3_claims(est: dict[tuple[str, str], Estimate]) -> list[str]:
    """The paper's claims about Table III, each with the verdict our estimates give (``est`` maps
    ``(algo, metric)`` to the estimate over seeds): conservative above non-conservative, the
    centralised quantile learners above MA-CCQL, and MA-CCQR-CVaR's lowest violations, largest
    CVaR_0.15 and better average return than MA-CCQR."""
    algos = list(dict.fromkeys(a for a, _ in est))

    def pick(pred: Any, metric: str) -> list[tuple[str, Estimate]]:
        return [(a, est[(a, metric)]) for a in algos if a in ALGORITHMS and pred(ALGORITHMS[a])]

    conservative = lambda c: c.config.cql_alpha > 0  # noqa: E731
    quantile_cons = lambda c: c.config.cql_alpha > 0 and c.config.n_quantiles > 1  # noqa: E731
    cql = lambda c: c.config.cql_alpha > 0 and c.config.n_quantiles == 1  # noqa: E731
    cvar = lambda c: c.config.cql_alpha > 0 and c.config.risk_level < 1  # noqa: E731
    plain_quantile = lambda c: quantile_cons(c) and c.config.risk_level >= 1  # noqa: E731
    offline_but_cvar = lambda c: not cvar(c)  # noqa: E731
    return [
        _claim(
            "The conservative learners have a higher average return than the non-conservative ones",
            pick(conservative, "return_avg"), pick(lambda c: not conservative(c), "return_avg"), True,
        ),
        _claim(
            "The centralised conservative quantile learners have a higher average return than MA-CCQL",
            pick(quantile_cons, "return_avg"), pick(cql, "return_avg"), True,
        ),
        _claim(
            "MA-CCQR-CVaR has the fewest violations of the offline learners",
            pick(cvar, "violations_pct"), pick(offline_but_cvar, "violations_pct"), False,
        ),
        _claim(
            "MA-CCQR-CVaR has the largest CVaR_0.15 return of the offline learners",
            pick(cvar, "return_cvar"), pick(offline_but_cvar, "return_cvar"), True,
        ),
        _claim(
            "MA-CCQR-CVaR has a better average return than MA-CCQR",
            pick(cvar, "return_avg"), pick(plain_quantile, "return_avg"), True,
        ),
    ]


# ---------------------------------------------------------------------------- tail diagnostics
#: Setting parameters that may tell an experiment's settings apart, in column order.
SETTING_KEYS = ("scenario", "fraction", "power_weight", "risk_penalty")
#: At most this many cells without a tail evaluation are named in a section.
MAX_LISTED_MISSING = 20


def _varying_keys(settings: Sequence[Setting]) -> list[str]:
    """The setting parameters whose values differ between ``settings`` (the table's key columns)."""
    return [k for k in SETTING_KEYS if len({getattr(s, k) for s in settings}) > 1]


def _setting_title(s: Setting) -> str:
    return f"{s.scenario}, {100 * s.fraction:g} % dataset, lambda = {s.power_weight:g}, P_risk = {s.risk_penalty:g}"


def _tail_folder(ctx: Context) -> str:
    """Where the tail diagnostics' files go: ``<exp>/tail/`` (apart from the paper's figure and table)."""
    return f"{ctx.folder}/tail"


def _tail_algos(ctx: Context) -> list[str]:
    """The algorithms of the tail diagnostics: the experiment's, after the online row if it has one."""
    return [BEHAVIOUR_ALGO, *ctx.exp.algos] if ctx.exp.online_row else list(ctx.exp.algos)


def _worse_text(group: TailGroup) -> str:
    """``mean ± h of E`` episodes worse than the dataset's worst (mean over seeds)."""
    est = group.estimate(WORSE_KEY)
    if not est.n:
        return "n/a"
    episodes = group.episodes()
    return f"{est.format(1)} of {'/'.join(map(str, episodes))}"


def _stuck_text(group: TailGroup) -> str:
    """``mean ± h`` percent of stuck test episodes (mean over seeds; n/a for tail evaluations
    written before stuck episodes were counted)."""
    est = group.estimate(STUCK_KEY)
    return est.format(1) if est.n else "n/a"


def _tail_table(
    ctx: Context, settings: Sequence[Setting], groups: dict[tuple[str, Setting], TailGroup]
) -> tuple[rp.Table, list[Artifact]]:
    """Per setting and algorithm: CVaR at 0.05 / 0.15 / 0.25 (mean ± CI over seeds), the episodes
    worse than the dataset's worst, the dataset's worst, n; also as CSV and Markdown files."""
    keys = _varying_keys(settings)
    labels = (TAIL_LABELS[k] for k in (*TAIL_CVAR_KEYS, WORSE_KEY, STUCK_KEY))
    columns = ["algorithm", *keys, *labels, "dataset's worst", "n"]
    rows_md: list[list[str]] = []
    csv_rows: list[dict[str, Any]] = []
    for s in settings:
        for algo in _tail_algos(ctx):
            group = groups[(algo, s)]
            worst = group.dataset_worst()
            rows_md.append(
                [
                    _label(algo),
                    *(_setting_value(s, k) for k in keys),
                    *(group.estimate(k).format(4) for k in TAIL_CVAR_KEYS),
                    _worse_text(group),
                    _stuck_text(group),
                    "n/a" if worst is None else f"{worst:.4f}",
                    str(group.n),
                ]
            )
            setting = {k: getattr(s, k) for k in SETTING_KEYS}
            csv_rows.append({"algorithm": _label(algo), "algo": algo, **setting, **tail_csv_row(group)})
    stem = f"{_tail_folder(ctx)}/{ctx.exp.name}_tail"
    table = rp.Table(
        columns,
        rows_md,
        caption="Tail of the final policies' test returns (returns / 1000): CVaR_xi is the mean of the worst "
        "ceil(xi E) of the E test episodes; 'worse than the dataset's worst' counts the test episodes whose "
        "return is below the worst complete episode of the training dataset (n/a: the dataset holds no complete "
        "episode, e.g. a slice shorter than one episode); 'stuck episodes' is the share of test episodes in which "
        "some UAV stays in one cell through the whole second half (docs/experiments.md, 'Stuck episodes'). "
        "Mean ± half-width of the 95 % "
        f"bootstrap interval over training seeds; n = seeds with a tail evaluation. Also in `{stem}.csv`.",
    )
    return table, [
        CsvArtifact(f"{stem}.csv", csv_rows),
        TextArtifact(f"{stem}.md", rp.markdown_table(columns, rows_md) + "\n"),
    ]


def _ecdf_image(
    ctx: Context, settings: Sequence[Setting], groups: dict[tuple[str, Setting], TailGroup]
) -> tuple[rp.Image, FigureArtifact]:
    panels = []
    for s in settings:
        lines = []
        for algo in _tail_algos(ctx):
            group = groups[(algo, s)]
            if group.n:
                returns = group.pooled_returns()
                lines.append((algo, f"{_label(algo)} (n={group.n}, {returns.size} episodes)", returns))
        worst = next(
            (g.dataset_worst() for (_, t), g in groups.items() if t == s and g.dataset_worst() is not None), None
        )
        panels.append(EcdfPanel(_setting_title(s), lines, worst))
    caption = (
        f"{ctx.exp.paper} (ours): empirical CDF of the test-episode returns of the final policies (all seeds' "
        "test episodes pooled, returns / 1000); the left end is the tail. Dashed: the return of the training "
        "dataset's worst complete episode."
    )
    figure = ecdf_figure(panels, suptitle=f"{ctx.exp.paper} (ours): tail of the returns")
    return _figure(ctx, figure, caption, f"{_tail_folder(ctx)}/{ctx.exp.name}_ecdf")


def _visits_image(
    ctx: Context, settings: Sequence[Setting], groups: dict[tuple[str, Setting], TailGroup]
) -> tuple[rp.Image, FigureArtifact] | None:
    rows = []
    for s in settings:
        env = resolve(s.scenario, power_weight=s.power_weight, risk_penalty=s.risk_penalty)
        panels = []
        for algo in _tail_algos(ctx):
            visits = groups[(algo, s)].visits()
            if visits is None or visits.shape != (env.grid_size, env.grid_size):
                continue
            in_risk = 100.0 * share_in(visits, env.risk_cells)
            title = f"{_label(algo)}: {in_risk:.1f} % in risk region"
            if len(settings) > 1:
                title = f"{title}\n{', '.join(f'{k} {_setting_value(s, k)}' for k in _varying_keys(settings))}"
            panels.append(VisitPanel(title, visit_share(visits)))
        if panels:
            rows.append((env, panels))
    if not rows:
        return None
    caption = (
        f"{ctx.exp.paper} (ours): share of UAV-steps in each cell on the test episodes (every UAV, step and "
        "seed of the final policies), one panel per algorithm"
        + (" and setting (rows)" if len(rows) > 1 else "")
        + "; outlined in red: the risk region; crosses: the devices."
    )
    figure = visits_figure(rows, suptitle=f"{ctx.exp.paper} (ours): where the final policies fly")
    return _figure(ctx, figure, caption, f"{_tail_folder(ctx)}/{ctx.exp.name}_visits")


def tail_section(ctx: Context) -> tuple[list[rp.Block], list[Artifact]]:
    """The tail diagnostics of an experiment (every renderer ends with them): a heading, the tail
    table (also ``<exp>/tail/<exp>_tail.csv`` and ``.md``), the ECDF of the returns and the visit
    heatmaps (figures ``<exp>/tail/<exp>_ecdf`` and ``<exp>/tail/<exp>_visits``), and the cells
    that have no tail evaluation, with why (the first :data:`MAX_LISTED_MISSING`). Reads
    ``tail.json`` / ``tail.npz`` only; a cell without them is named, not fatal."""
    settings = ctx.exp.settings(ctx.profile)
    groups = {(algo, s): ctx.tail_group(algo, s) for s in settings for algo in _tail_algos(ctx)}
    blocks: list[rp.Block] = [rp.Heading(f"{ctx.exp.paper}: tail diagnostics", 3)]
    missing = [f"`{name}`: {why}" for g in groups.values() for name, why in g.missing]
    n_missing = len(missing)
    if n_missing > MAX_LISTED_MISSING:
        missing = [*missing[:MAX_LISTED_MISSING], f"... and {n_missing - MAX_LISTED_MISSING} more (see `cells.csv`)"]
    if not any(g.n for g in groups.values()):
        blocks.append(rp.Para("No cell of this experiment has a tail evaluation (`tail.json`) yet."))
        if missing:
            blocks.append(rp.Bullets(missing))
        return blocks, []
    table, artifacts = _tail_table(ctx, settings, groups)
    image, ecdf_artifact = _ecdf_image(ctx, settings, groups)
    blocks += [table, image]
    artifacts.append(ecdf_artifact)
    visits = _visits_image(ctx, settings, groups)
    if visits is not None:
        blocks.append(visits[0])
        artifacts.append(visits[1])
    items = []
    for s in settings:
        best = [(a, groups[(a, s)].estimate("return_cvar_05")) for a in _tail_algos(ctx)]
        best = [(a, e) for a, e in best if e.n]
        if best:
            algo, est = max(best, key=lambda ae: ae[1].mean)
            where = f"{_setting_title(s)}: " if len(settings) > 1 else ""
            items.append(f"{where}best CVaR_0.05 return: {_label(algo)} ({est.format(4)})")
    blocks += [rp.Para("The best tail, by our numbers:"), rp.Bullets(items)]
    if missing:
        blocks += [rp.Para(f"Cells without a tail evaluation ({n_missing}), left out above:"), rp.Bullets(missing)]
    return blocks, artifacts


#: The renderers by :attr:`Experiment.renderer`.
RENDERERS: dict[str, Callable[[Context], Rendered]] = {
    "curves": render_curves,
    "tradeoff": render_tradeoff,
    "trajectories": render_trajectories,
    "table3": render_table3,
}


__all__ = [
    "GROUP_KEYS",
    "METRICS",
    "RENDERERS",
    "SETTING_KEYS",
    "TITLE",
    "Artifact",
    "Context",
    "CsvArtifact",
    "FigureArtifact",
    "Rendered",
    "Report",
    "Section",
    "TextArtifact",
    "context",
    "convergence_epoch",
    "render_curves",
    "render_report",
    "render_table3",
    "render_tradeoff",
    "render_trajectories",
    "report_blocks",
    "tail_section",
]
