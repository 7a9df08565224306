"""The report of ``riskmarl reproduce mpe``: its table, rows and report from the finished run folders.

Reads the cells of :func:`riskmarl.experiments.registry.mpe_cells` (a train cell's final test
``test.json``, a behaviour cell's one-row ``metrics.csv``); runs no rollout. Writes, each file
atomically through :mod:`riskmarl.io`, into the experiment's folder ``DIR/mpe/``:

- ``mpe.csv``: one row per run (``algo``, ``seed``, ``return_avg``, ``return_cvar``; the
  behaviour's rows named :data:`~riskmarl.experiments.registry.BEHAVIOUR_ROW`);
- ``mpe.md``: per algorithm (and the behaviour) the mean over seeds of the average return and of
  the CVaR_0.15 of the return, with half the 95 % bootstrap interval
  (:func:`riskmarl.experiments.aggregate.estimate`), in the env's units (the episode sum of the
  agents' rewards);
- ``report.md``: the setting, that table, the runs' value diagnostics
  (:mod:`riskmarl.experiments.render_values`, from their ``diagnostics.json``) and the dataset's card.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from riskmarl.experiments.cell import run_dir_of
from riskmarl.experiments.outputs import METRICS_FILE, TEST_FILE
from riskmarl.experiments.registry import BEHAVIOUR_ROW, MPE_ALGOS, MPE_ENV, MPE_KWARGS, MpeProfile
from riskmarl.experiments.render_values import CAPTION, VALUE_KEYS, cell_values, value_cells, value_table_columns
from riskmarl.experiments.report import markdown_table
from riskmarl.experiments.spec import CellSpec
from riskmarl.io import atomic_write_csv, atomic_write_text, read_metrics_csv
from riskmarl.stats import estimate

#: The columns of ``mpe.csv``.
CSV_COLUMNS = ("algo", "seed", "return_avg", "return_cvar")


def mpe_rows(out: Path, cells: Sequence[CellSpec]) -> list[dict[str, Any]]:
    """One row per finished cell, in the cells' order: a train cell's final test, a behaviour
    cell's evaluation (named :data:`BEHAVIOUR_ROW`)."""
    rows = []
    for cell in cells:
        run_dir = run_dir_of(out, cell)
        if cell.kind == "train":
            path = run_dir / TEST_FILE
            if path.is_file():
                record = json.loads(path.read_text())
                values = cell_values(run_dir) or {}  # the run's value diagnostics, where it has them
                rows.append({"algo": cell.algo, "seed": cell.seed, **{k: record[k] for k in CSV_COLUMNS[2:]}, **values})
        else:
            metrics = read_metrics_csv(run_dir / METRICS_FILE, missing_ok=True)
            if metrics:
                last = metrics[-1]
                rows.append({"algo": BEHAVIOUR_ROW, "seed": cell.seed, **{k: last[k] for k in CSV_COLUMNS[2:]}})
    return rows


def table_rows(rows: list[dict[str, Any]]) -> list[list[str]]:
    """One line per algorithm (and the behaviour): mean ± half the 95 % bootstrap interval over seeds."""
    out = []
    for name in (*MPE_ALGOS, BEHAVIOUR_ROW):
        mine = [r for r in rows if r["algo"] == name]
        if not mine:
            continue
        avg = estimate(r["return_avg"] for r in mine)
        cvar = estimate(r["return_cvar"] for r in mine)
        out.append([name, avg.format(2), cvar.format(2), str(avg.n)])
    return out


def value_rows(rows: list[dict[str, Any]]) -> list[list[str]]:
    """One line per trained algorithm with value diagnostics (:mod:`riskmarl.experiments.render_values`)."""
    out = []
    for name in MPE_ALGOS:
        mine = [r for r in rows if r["algo"] == name and VALUE_KEYS[0] in r]
        if mine:
            out.append([name, *value_cells(mine), str(len(mine))])
    return out


def write_mpe(root: Path, rows: list[dict[str, Any]], profile: MpeProfile, wall: float, medium: Path) -> dict[str, Any]:
    """Write ``mpe.csv``, ``mpe.md`` and ``report.md`` into ``root`` (module docstring); returns
    the Markdown table and the three paths."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data import load_dataset
    from riskmarl.data.card import dataset_card, format_card

    root.mkdir(parents=True, exist_ok=True)
    atomic_write_csv(root / "mpe.csv", CSV_COLUMNS, ([r[k] for k in CSV_COLUMNS] for r in rows))
    columns = ["algorithm", "average return", "CVaR_0.15 return", "n"]
    table = markdown_table(columns, table_rows(rows))
    atomic_write_text(root / "mpe.md", table + "\n")
    card = format_card(dataset_card(load_dataset(medium)), str(medium))
    report = "\n".join(
        [
            "# Offline MARL baselines on mpe2 simple_spread (beyond the paper)",
            "",
            f"Env `{MPE_ENV}` with `{json.dumps(MPE_KWARGS)}`; a medium dataset of {profile.medium_episodes} "
            f"episodes (epsilon {profile.medium_epsilon} around an online independent DQN of "
            f"{profile.dqn_episodes} episodes); {profile.epochs} epochs per run; {profile.test_episodes} test "
            f"episodes per final policy; mean ± half the 95 % bootstrap interval over {profile.seeds} seeds; "
            "returns: the episode sum of the agents' rewards. "
            f"Wall time {wall:.0f} s.",
            "",
            table,
            "",
            "## Value diagnostics",
            "",
            markdown_table(value_table_columns(), value_rows(rows)) if value_rows(rows) else "No run has them yet.",
            "",
            CAPTION,
            "",
            "## The dataset",
            "",
            "```",
            card,
            "```",
            "",
        ]
    )
    atomic_write_text(root / "report.md", report)
    return {"table": table, "csv": root / "mpe.csv", "markdown": root / "mpe.md", "report": root / "report.md"}


__all__ = ["CSV_COLUMNS", "mpe_rows", "table_rows", "value_rows", "write_mpe"]
