"""Renderers: the finished run folders of a reproduction -> report blocks and artifacts.

A renderer reads (``metrics.csv`` and ``summary.json`` through the cells' rows, the idle cells'
``metrics.csv``, Fig. 6's ``trajectory.npz``, every cell's ``tail.json`` / ``tail.npz``) and returns
what the report shows: Markdown blocks
(:mod:`riskmarl.experiments.report`) and *artifacts*, the content of the files beside the report
(a figure, a table as CSV rows or Markdown text). It runs no rollout, trains nothing and writes
nothing: :mod:`riskmarl.experiments.writer` writes the artifacts and the report. Rendering the
same folder twice gives the same report. (Fig. 6's filmstrips step the environment through the
actions ``trajectory.npz`` recorded, :func:`riskmarl.envs.animate.replay`: no policy is run.)

The renderers of the paper's figures and Table III are in :mod:`riskmarl.experiments.render_paper`,
the tail diagnostics in :mod:`riskmarl.experiments.render_tail`, the frontier's and the ablation's in
:mod:`~riskmarl.experiments.render_frontier` and :mod:`~riskmarl.experiments.render_ablation`; each
registers itself in :data:`RENDERERS`. This module holds what they share (the artifacts, the
:class:`Context` of an experiment, the summary table) and the report (:func:`render_report`).

Every renderer ends its section with the *tail diagnostics*
(:func:`~riskmarl.experiments.render_tail.tail_section`), since the
paper's claims are about the tail of the returns and a table of means hides it: a table of CVaR at
0.05, 0.15 and 0.25 and of the test episodes worse than the dataset's worst episode (mean and 95 %
interval over seeds, per algorithm and setting), the empirical CDF of the pooled test-episode
returns, and heatmaps of the cells the final policies visit.

:func:`render_report` renders every experiment recorded in a folder's ledger
(``reproduce.json``); :func:`report_blocks` adds the header of each section (the command, the
profile, the wall time from the ledger).
"""

from __future__ import annotations

import os
import platform
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from riskmarl import __version__
from riskmarl.experiments import report as rp
from riskmarl.experiments.paper import PAPER_CLAIMS
from riskmarl.experiments.registry import EXPERIMENTS, Experiment, Profile
from riskmarl.experiments.render_parts import (  # re-exported: the renderers' shared parts
    GROUP_KEYS,
    METRICS,
    RENDERERS,
    TITLE,
    Artifact,
    Context,
    CsvArtifact,
    FigureArtifact,
    Rendered,
    TextArtifact,
    context,
    convergence_epoch,
)


#: Metrics aggregated over seeds in every table.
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
        rendered = load_renderers()[ctx.exp.renderer](ctx)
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


def load_renderers() -> dict[str, Callable[[Context], Rendered]]:
    """:data:`RENDERERS` with every renderer module imported (each registers its renderers)."""
    from riskmarl.experiments import render_ablation, render_frontier, render_paper  # noqa: F401 (they register)

    return RENDERERS


__all__ = [
    "GROUP_KEYS",
    "METRICS",
    "RENDERERS",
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
    "load_renderers",
    "render_report",
    "report_blocks",
]

