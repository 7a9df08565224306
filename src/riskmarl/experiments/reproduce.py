"""The paper's experiments (Sec. VI-C) as commands: Figs. 4-8 and Table III, and the risk frontier.

``reproduce(EXPERIMENT, DIR)`` runs the experiment's cells as one sweep
(:mod:`riskmarl.experiments.sweep`) and then builds ``DIR/report.md`` / ``DIR/report.html``. The
parts:

- :mod:`~riskmarl.experiments.registry`: each experiment as data, its cells and its renderer;
- :mod:`~riskmarl.experiments.render`: the renderers, which read the finished run folders and
  return report blocks and artifacts (figure, tables); they run no rollout and write nothing;
- :mod:`~riskmarl.experiments.writer`: writes the artifacts, the report and the ledger
  ``DIR/reproduce.json``.

All experiments of one folder share its cells and its dataset cache: a cell that two experiments
need (Fig. 4 and Fig. 6, Table III and the lambda = 500 point of Fig. 8) runs once. What a figure
needs besides the metrics is computed by cells too (the idle point of Figs. 5 and 8 by an idle
cell, Fig. 6's trajectories by its training cells), so building a report again costs no rollout
(:func:`build_report`).

Every cell trains for 150 epochs with a 100-test-episode evaluation after each, on datasets of the
published collection (300 episodes of an online independent DQN, a slice from the midpoint), five
training seeds on one dataset (data seed 0). ``--quick`` runs the same code with a small profile
(:data:`QUICK`). The paper does not state the lambda values of Figs. 5 and 8; we use
:data:`TRADEOFF_POWER_WEIGHTS` (``docs/experiments.md``).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from riskmarl.experiments.cache import CollectFn
from riskmarl.experiments.cell import Trainer
from riskmarl.experiments.groups import CENTRAL_OF, CENTRALISED, INDEPENDENT
from riskmarl.experiments.registry import (
    EXPERIMENT_DEFS,
    EXPERIMENTS,
    FULL,
    QUICK,
    TRADEOFF_POWER_WEIGHTS,
    Experiment,
    Profile,
    Setting,
    experiment_cells,
    experiment_names,
    resolve_profile,
)
from riskmarl.experiments.render import convergence_epoch, render_report
from riskmarl.experiments.render_ablation import render_ablation  # noqa: F401 (registers the renderer "ablation")
from riskmarl.experiments.render_frontier import render_frontier  # registers the renderer "frontier"
from riskmarl.experiments.sweep import run_sweep
from riskmarl.experiments.writer import LEDGER, read_ledger, write_artifacts, write_report
from riskmarl.validation import check_int


@dataclass
class ReproduceResult:
    out: Path
    report_md: Path
    report_html: Path
    tables: dict[str, str]
    """Markdown table of each experiment run."""
    failed: list[dict[str, Any]]
    wall_s: float


def reproduce(
    experiment: str,
    out: str | os.PathLike[str],
    seeds: int | None = None,
    quick: bool = False,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    epochs: int | None = None,
    eval_episodes: int | None = None,
    collect_episodes: int | None = None,
    progress: bool = True,
    trainer: Trainer | None = None,
    collect: CollectFn | None = None,
    command: str | None = None,
    stack: int = 1,
    device: str | None = None,
) -> ReproduceResult:
    """Run the experiment(s) (``fig4`` ... ``table3`` or ``all``) into ``out`` and write their
    figures, tables and ``out/report.md`` / ``out/report.html``. ``stack``: as
    :func:`~riskmarl.experiments.sweep.run_sweep`'s; ``device``: every training cell's
    ``TrainConfig.device`` (None: the default, cpu)."""
    names = experiment_names(experiment)
    profile = resolve_profile(quick, epochs, eval_episodes, collect_episodes)
    n_seeds = profile.seeds if seeds is None else seeds
    check_int("--seeds", n_seeds, 1)
    out = Path(out)
    cells = experiment_cells(names, profile, n_seeds)
    if device is not None:
        # lazy: import cost: the learner (torch) only to check a --device
        from riskmarl.learner import check_device_name

        check_device_name(device)
        for cell in cells:
            if cell.kind == "train":
                cell.learner["device"] = device
    command = command or " ".join(["riskmarl", *sys.argv[1:]])
    start = time.perf_counter()
    sweep = run_sweep(
        cells,
        out,
        backend=backend,
        workers=workers,
        address=address,
        progress=progress,
        trainer=trainer,
        collect=collect,
        command=command,
        stack=stack,
    )
    render_start = time.perf_counter()
    ledger = read_ledger(out)
    for name in names:
        ledger[name] = {
            "command": command,
            "profile": profile.to_dict(),
            "seeds": n_seeds,
            "backend": backend,
            "workers": workers,
            "stack": stack,
            "sweep_wall_s": render_start - start,
            "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
        }
    report = render_report(out, ledger)
    write_artifacts(out, report.artifacts)
    # The wall time in the report includes the rendering and the figures.
    total = time.perf_counter() - start
    for name in names:
        ledger[name]["wall_s"] = total
    md, html = write_report(out, report, ledger)
    tables = report.tables
    return ReproduceResult(out, md, html, {n: tables[n] for n in names if n in tables}, sweep.failed, total)


def build_report(out: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Build the report of the reproduction folder ``out`` again from its run folders and its
    ledger: figures, tables, ``report.md`` and ``report.html``. Trains nothing and runs no rollout."""
    ledger = read_ledger(out)
    report = render_report(out, ledger)
    write_artifacts(out, report.artifacts)
    return write_report(out, report, ledger)


__all__ = [
    "CENTRALISED",
    "CENTRAL_OF",
    "EXPERIMENTS",
    "EXPERIMENT_DEFS",
    "FULL",
    "INDEPENDENT",
    "LEDGER",
    "QUICK",
    "TRADEOFF_POWER_WEIGHTS",
    "Experiment",
    "Profile",
    "ReproduceResult",
    "Setting",
    "build_report",
    "convergence_epoch",
    "experiment_cells",
    "render_frontier",
    "reproduce",
    "resolve_profile",
]
