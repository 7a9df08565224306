"""The paper's experiments (Sec. VI-C) as commands: Figs. 4-8 and Table III, and the risk frontier.

``reproduce(EXPERIMENT, DIR)`` runs the experiment's cells as one sweep
(:mod:`riskmarl.experiments.sweep`) and then builds ``DIR/report.md`` / ``DIR/report.html``. The
parts:

- :mod:`~riskmarl.experiments.registry`: each experiment as data, its cells and its renderer;
- :mod:`~riskmarl.experiments.render`: the renderers, which read the finished run folders and
  return report blocks and artifacts (figure, tables); they run no rollout and write nothing;
- :mod:`~riskmarl.experiments.writer`: writes the artifacts, the report and the ledger
  ``DIR/reproduce.json``.

``reproduce_mpe(DIR)`` (``riskmarl reproduce mpe``) collects its two PettingZoo datasets, runs the
registry's mpe cells as the sweep ``DIR/mpe`` on the same backends, and writes its report
(:mod:`~riskmarl.experiments.render_mpe`).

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

import json
import os
import sys
import time
from collections.abc import Callable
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
    MPE_ENV,
    MPE_KWARGS,
    QUICK,
    TRADEOFF_POWER_WEIGHTS,
    Experiment,
    MpeProfile,
    Profile,
    Setting,
    experiment_cells,
    experiment_names,
    mpe_cells,
    resolve_mpe_profile,
    resolve_profile,
)
from riskmarl.experiments.render import convergence_epoch, render_report
from riskmarl.experiments.render_ablation import render_ablation  # noqa: F401 (registers the renderer "ablation")
from riskmarl.experiments.render_frontier import render_frontier  # registers the renderer "frontier"
from riskmarl.experiments.render_mpe import mpe_rows, write_mpe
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
    protocol: str = "paper",
) -> ReproduceResult:
    """Run the experiment(s) (``fig4`` ... ``table3`` or ``all``) into ``out`` and write their
    figures, tables and ``out/report.md`` / ``out/report.html``. ``stack``: as
    :func:`~riskmarl.experiments.sweep.run_sweep`'s; ``device``: every training cell's
    ``TrainConfig.device`` (None: the default, cpu); ``protocol``: every training cell's
    (:mod:`riskmarl.protocols`; ``paper``, the default, leaves the cells as they are, and the
    converged protocol sets their epochs unless ``epochs`` is given)."""
    names = experiment_names(experiment)
    profile = resolve_profile(quick, epochs, eval_episodes, collect_episodes)
    n_seeds = profile.seeds if seeds is None else seeds
    check_int("--seeds", n_seeds, 1)
    out = Path(out)
    cells = experiment_cells(names, profile, n_seeds)
    if device is not None:
        # lazy: import cost: the learner (torch) only to check a --device
        from riskmarl.training import check_device_name

        check_device_name(device)
        for cell in cells:
            if cell.kind == "train":
                cell.learner["device"] = device
    if protocol != "paper":
        # lazy: import cost: the learner's protocols (torch-free, but with the learner's config) only here
        from riskmarl.protocols import get_protocol

        get_protocol(protocol)
        for cell in cells:
            if cell.kind == "train":
                cell.learner["protocol"] = protocol
                if epochs is None:
                    cell.learner.pop("epochs", None)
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
            "protocol": protocol,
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


def mpe_datasets(root: Path, profile: MpeProfile, progress: bool) -> tuple[Path, Path]:
    """The datasets of ``reproduce mpe`` in ``root/datasets`` (collected once; reused when
    present): the online independent DQN's run with its final networks, the behaviour policy
    (``online-dqn.h5``, ``online-dqn.policy.pt``), and the ``medium`` dataset of epsilon-greedy
    rollouts of that policy (``medium.h5``). The collector writes each file atomically."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data.collect import behaviour_policy_path
    from riskmarl.data.pz_collect import collect_pz_dataset
    from riskmarl.envs.pz import spec_from_cli
    from riskmarl.errors import ConfigError

    try:
        spec = spec_from_cli(MPE_ENV, json.dumps(MPE_KWARGS))
    except ConfigError as exc:
        raise ConfigError(f"{exc} (reproduce mpe needs the optional extra: pip install 'riskmarl[mpe]')") from None
    folder = root / "datasets"
    folder.mkdir(parents=True, exist_ok=True)
    dqn = folder / "online-dqn.h5"
    policy = behaviour_policy_path(dqn)
    if not (dqn.is_file() and policy.is_file()):
        collect_pz_dataset(
            spec,
            dqn,
            "online-dqn",
            episodes=profile.dqn_episodes,
            seed=0,
            progress=progress,
            updates_per_step=profile.dqn_updates_per_step,
            epsilon_decay_steps=profile.dqn_epsilon_decay_steps,
        )
    medium = folder / "medium.h5"
    if not medium.is_file():
        collect_pz_dataset(
            spec,
            medium,
            "medium",
            fraction=1.0,
            start=0.0,
            episodes=profile.medium_episodes,
            seed=1,
            progress=progress,
            policy=str(policy),
            epsilon=profile.medium_epsilon,
        )
    return policy, medium


def reproduce_mpe(
    out: str | os.PathLike[str],
    seeds: int | None = None,
    dqn_episodes: int | None = None,
    quick: bool = False,
    workers: int | None = None,
    epochs: int | None = None,
    eval_episodes: int | None = None,
    progress: bool = True,
    echo: Callable[[str], None] = print,
    backend: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """``reproduce mpe`` (:data:`riskmarl.experiments.registry.MPE_ALGOS` on mpe2's simple_spread)
    into ``out/mpe``: the datasets (:func:`mpe_datasets`), then the registry's cells
    (:func:`~riskmarl.experiments.registry.mpe_cells`) as one sweep of ``out/mpe`` on ``backend``
    (:func:`~riskmarl.experiments.sweep.run_sweep`: resumable, a rerun skips finished cells), then
    the report (:mod:`riskmarl.experiments.render_mpe`). Returns the table's rows and the paths."""
    profile = resolve_mpe_profile(quick, seeds, dqn_episodes, epochs, eval_episodes)
    root = Path(out) / "mpe"
    start = time.perf_counter()
    _, medium = mpe_datasets(root, profile, progress)
    cells = mpe_cells(str(medium.absolute()), profile)
    command = " ".join(["riskmarl", *sys.argv[1:]])
    sweep = run_sweep(
        cells, root, backend=backend, workers=workers, address=address, progress=progress, command=command
    )
    rows = mpe_rows(root, cells)
    wall = time.perf_counter() - start
    written = write_mpe(root, rows, profile, wall, medium)
    echo(written["table"])
    return {"rows": rows, "wall_s": wall, "failed": sweep.failed, **{k: v for k, v in written.items() if k != "table"}}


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
    "mpe_datasets",
    "render_frontier",
    "reproduce",
    "reproduce_mpe",
    "resolve_profile",
]
