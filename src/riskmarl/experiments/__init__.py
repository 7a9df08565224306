"""Sweeps (on this machine or on Ray), the paper's reproductions, aggregation, plots and reports.

- :mod:`~riskmarl.experiments.spec`: cells (on a UAV scenario, a PettingZoo env or a given
  dataset), grids, folder names;
- :mod:`~riskmarl.experiments.keys`: a cell's env as data and the dataset cache keys;
- :mod:`~riskmarl.experiments.cache`: the content-addressed dataset cache;
- :mod:`~riskmarl.experiments.cell`: running one cell (skip, resume, failure isolation);
- :mod:`~riskmarl.experiments.outputs`: what a cell computes besides training (behaviour and idle
  evaluations, the trajectories that figures need, the tail evaluation, the final test);
- :mod:`~riskmarl.experiments.backends`: the local process pool and the Ray backend;
- :mod:`~riskmarl.experiments.sweep`: the scheduler and the sweep table ``cells.csv``;
- :mod:`~riskmarl.experiments.aggregate`: curves across seeds (the means and 95 % bootstrap
  intervals themselves are :mod:`riskmarl.stats`);
- :mod:`~riskmarl.experiments.tails`: the cells' tail evaluations (``tail.json`` / ``tail.npz``),
  read and summarised over seeds for the report's tail diagnostics;
- :mod:`~riskmarl.experiments.plots`, :mod:`~riskmarl.experiments.report`: figures and reports;
- :mod:`~riskmarl.experiments.groups`: the paper's algorithm groups, from the presets;
- :mod:`~riskmarl.experiments.registry`: the paper's experiments (and ``mpe``) as data (cells + renderer);
- :mod:`~riskmarl.experiments.render`: run folders -> report blocks and artifacts (what the
  renderers share, the report); the renderers in :mod:`~riskmarl.experiments.render_paper` (Figs.
  4-8, Table III), :mod:`~riskmarl.experiments.render_frontier`,
  :mod:`~riskmarl.experiments.render_ablation`, the tail diagnostics in
  :mod:`~riskmarl.experiments.render_tail`;
- :mod:`~riskmarl.experiments.writer`: writes figures, tables, the report and its ledger;
- :mod:`~riskmarl.experiments.render_mpe`: the report of ``reproduce mpe``;
- :mod:`~riskmarl.experiments.reproduce`: the paper's Figs. 4-8 and Table III (and ``mpe``) as commands.

Renderers read run folders only through their files (``metrics.csv``, ``summary.json``,
``trajectory.npz``, ``tail.json`` / ``tail.npz``) and run no rollout; nothing here imports
training internals. Every file is written through :mod:`riskmarl.io`.
"""

from __future__ import annotations

from riskmarl.experiments.spec import CellSpec, DataParams, dataset_key, expand_grid, parse_seeds
from riskmarl.experiments.sweep import SweepResult, run_sweep
from riskmarl.stats import Estimate, bootstrap_band, bootstrap_ci, estimate

__all__ = [
    "CellSpec",
    "DataParams",
    "Estimate",
    "SweepResult",
    "bootstrap_band",
    "bootstrap_ci",
    "dataset_key",
    "estimate",
    "expand_grid",
    "parse_seeds",
    "run_sweep",
]
