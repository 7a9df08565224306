"""Run a grid of cells on a backend, resumably, and write the sweep's table.

Layout of a sweep folder ``DIR``::

    DIR/sweep.json          the cells of the last sweep run in DIR (and how it was started)
    DIR/cells.csv           one row per cell of that sweep: parameters, status, final metrics
    DIR/datasets/<key>/     the content-addressed dataset cache (riskmarl.experiments.cache)
    DIR/runs/<cell name>/   one run folder per cell (riskmarl.experiments.cell)

The scheduler first collects the datasets that the unfinished cells need (one task per distinct
dataset), then starts each cell as soon as its dataset exists, keeping at most
``backend.capacity`` tasks in flight. A finished cell (``summary.json`` present) is skipped; an
unfinished one resumes from its checkpoint; a failed cell is recorded (``error.txt`` in its
folder) and the others go on. An interrupted sweep (Ctrl-C, ``kill``) stops its workers; run the
same command again to go on.

Everything that can be refused is checked before any work and before ``sweep.json`` is written:
the cells, the learner configs, the dataset parameters (a known behaviour policy, a slice that
fits), the backend's settings, an ``--out`` that is not a folder, and run folders that hold cells
with other parameters. At the start, the temporaries of dead processes are removed from the
folder (:func:`riskmarl.io.remove_stale_temporaries`). Every file is written through
:mod:`riskmarl.io`.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from riskmarl.envs import EnvConfig
from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.experiments.backends import Backend, WorkerLost, make_backend
from riskmarl.experiments.cache import CollectFn, cached_dataset_path, ensure_dataset
from riskmarl.experiments.cell import (
    CELL_STATUS_FILE,
    Trainer,
    cell_row,
    check_cell_file,
    execute_cell,
    is_complete,
    record_failure,
    run_dir_of,
    validate_for_collector,
    validate_for_learner,
)
from riskmarl.experiments.spec import CellSpec, DataParams, dataset_key, merge_cells, validate_cells
from riskmarl.io import atomic_write_csv, atomic_write_json, remove_stale_temporaries

CELLS_CSV = "cells.csv"
SWEEP_JSON = "sweep.json"
#: Seconds between progress-bar refreshes while waiting for tasks.
POLL_S = 1.0


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: the table (one row per cell) and where it is."""

    out: Path
    rows: list[dict[str, Any]]
    wall_s: float
    failed: list[dict[str, Any]] = field(default_factory=list)

    @property
    def table_path(self) -> Path:
        return self.out / CELLS_CSV


def collect_task(root: str, env: dict[str, Any], data: dict[str, Any], collect: CollectFn | None) -> str:
    """Task: make sure one dataset is in the cache (returns its path as text)."""
    return str(ensure_dataset(Path(root), EnvConfig.from_dict(env), DataParams(**data), collect=collect))


def run_sweep(
    cells: Sequence[CellSpec],
    out: str | os.PathLike[str],
    backend: str | Backend = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    trainer: Trainer | None = None,
    collect: CollectFn | None = None,
    command: str | None = None,
) -> SweepResult:
    """Run every cell of ``cells`` under ``out`` and write ``out/cells.csv``.

    ``backend`` is ``"local"`` (a process pool of ``workers`` processes, default the core count),
    ``"ray"`` (tasks on the Ray cluster at ``address``, default a local Ray of ``workers`` CPUs)
    or a :class:`~riskmarl.experiments.backends.Backend` instance. ``trainer`` and ``collect``
    replace the learner and the dataset collector (they must be picklable); by default they are
    ``riskmarl.learner.train`` and ``riskmarl.data.collect_dataset``.

    Cells with one folder name are run once, with the union of their extras. What can be refused
    (:class:`~riskmarl.errors.ConfigError`) is refused before ``out/sweep.json`` is written and
    before any task starts. Failed cells are listed on stderr at the end, with or without
    ``progress`` (which only shows the progress bar and a line per failure as it happens).
    """
    start = time.perf_counter()
    out = Path(out)
    cells = merge_cells(cells)
    validate_cells(cells)
    if trainer is None:
        validate_for_learner(cells)
    if collect is None:
        validate_for_collector(cells)
    check_out_folder(out, cells)
    own_backend = not hasattr(backend, "submit")
    engine: Backend = make_backend(str(backend), workers, address) if own_backend else backend  # type: ignore[assignment]
    interrupted = True
    previous_term = None
    bar = None
    failed: list[dict[str, Any]] = []
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
        (out / "datasets").mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(out, recursive=True)
        atomic_write_json(
            out / SWEEP_JSON,
            {"command": command or " ".join(sys.argv), "cells": [c.to_dict() for c in cells]},
        )
        pending = [c for c in cells if not is_complete(out, c)]
        bar = _progress_bar(len(cells), len(cells) - len(pending), progress)
        previous_term = _stop_on_sigterm()
        _schedule(engine, out, pending, len(cells) - len(pending), bar, progress, failed, trainer, collect)
        interrupted = False
    finally:
        if own_backend:
            engine.close(cancel=interrupted)
        if bar is not None:
            bar.close()
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)
    rows = write_cells_csv(out, cells)
    if failed:
        print(f"riskmarl: {len(failed)} of {len(cells)} cells failed:", file=sys.stderr)
        for f in failed:
            print(f"  {f['name']}: {f['error']}", file=sys.stderr)
    return SweepResult(out=out, rows=rows, wall_s=time.perf_counter() - start, failed=failed)


def check_out_folder(out: Path, cells: Sequence[CellSpec]) -> None:
    """Refuse, before any work, an ``out`` that is not a folder and run folders under it that hold
    cells with other parameters (or an unreadable ``cell.json``)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} is a file, not a folder; allowed: a new folder or the folder of a sweep")
    for name in ("runs", "datasets"):
        if (out / name).exists() and not (out / name).is_dir():
            raise ConfigError(f"--out: {out / name} is a file, not a folder; allowed: the folder of a sweep")
    conflicts: list[str] = []
    for cell in cells:
        try:
            check_cell_file(run_dir_of(out, cell), cell)
        except CheckpointError as exc:
            conflicts.append(str(exc))
    if conflicts:
        raise ConfigError(
            f"--out: {len(conflicts)} run folder(s) of {out} hold cells with other parameters or an unreadable "
            f"cell.json (first: {conflicts[0]})"
        )


def _schedule(
    engine: Backend,
    out: Path,
    pending: list[CellSpec],
    finished: int,
    bar: Any,
    progress: bool,
    failed: list[dict[str, Any]],
    trainer: Trainer | None,
    collect: CollectFn | None,
) -> None:
    """Run the ``pending`` cells on ``engine``: datasets first, each cell once its dataset exists;
    appends every failure to ``failed``."""
    # Datasets the pending cells need, by key; the cells waiting for each.
    waiting: dict[str, list[CellSpec]] = {}
    requests: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {}
    ready: list[CellSpec] = []
    for cell in pending:
        if not cell.needs_dataset():
            ready.append(cell)
            continue
        env_config, data = cell.env_config(), cell.data_params()
        key = dataset_key(env_config, data)
        if cached_dataset_path(out / "datasets", key) is not None:
            ready.append(cell)
        else:
            waiting.setdefault(key, []).append(cell)
            requests[key] = (env_config.to_dict(), data.to_dict())

    counts = {"done": finished, "failed": 0}
    in_flight: dict[Any, tuple[str, Any]] = {}  # handle -> ("data", key) or ("cell", CellSpec)
    data_queue = list(requests)
    while data_queue or ready or in_flight:
        while len(in_flight) < engine.capacity and (data_queue or ready):
            if data_queue:  # datasets first: cells wait for them
                key = data_queue.pop(0)
                env_d, data_d = requests[key]
                handle = engine.submit(collect_task, str(out / "datasets"), env_d, data_d, collect)
                in_flight[handle] = ("data", key)
            else:
                cell = ready.pop(0)
                handle = engine.submit(execute_cell, cell.to_dict(), str(out), trainer, collect)
                in_flight[handle] = ("cell", cell)
        _show(bar, counts, in_flight)
        done_handles = engine.wait(list(in_flight), timeout=POLL_S)
        for handle in done_handles:
            what, item = in_flight.pop(handle)
            if what == "data":
                try:
                    engine.result(handle)
                    ready.extend(waiting.pop(item, []))
                except (Exception, WorkerLost) as exc:  # the collection failed: its cells fail
                    message = f"dataset collection failed: {type(exc).__name__}: {exc}"
                    for cell in waiting.pop(item, []):
                        record_failure(run_dir_of(out, cell), cell, message)
                        failed.append({"name": cell.name, "error": message})
                        counts["failed"] += 1
                        _advance(bar)
                continue
            cell = item
            try:
                result = engine.result(handle)
            except (Exception, WorkerLost) as exc:
                message = f"{type(exc).__name__}: {exc}"
                record_failure(run_dir_of(out, cell), cell, message)
                result = {"name": cell.name, "status": "failed", "error": message}
            if result.get("status") == "failed":
                counts["failed"] += 1
                failed.append({"name": cell.name, "error": result.get("error", "")})
                if bar is None and progress:
                    print(f"riskmarl: cell {cell.name} failed: {result.get('error', '')}", file=sys.stderr)
            else:
                counts["done"] += 1
            _advance(bar)
        _show(bar, counts, in_flight)


def _stop_on_sigterm() -> Any:
    """Make SIGTERM (``kill PID``) stop the sweep like Ctrl-C, so that its workers are stopped too.
    Returns the previous handler (None when not in the main thread, where signals cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    return signal.signal(signal.SIGTERM, handler)


def _progress_bar(total: int, initial: int, progress: bool) -> Any:
    if not progress:
        return None
    from tqdm import tqdm

    if not sys.stderr.isatty():
        return None
    return tqdm(total=total, initial=initial, unit="cell", desc="sweep", dynamic_ncols=True)


def _show(bar: Any, counts: dict[str, int], in_flight: dict[Any, tuple[str, Any]]) -> None:
    if bar is None:
        return
    running = sum(1 for what, _ in in_flight.values() if what == "cell")
    collecting = len(in_flight) - running
    postfix = {"done": counts["done"], "running": running, "failed": counts["failed"]}
    if collecting:
        postfix["collecting"] = collecting
    bar.set_postfix(postfix, refresh=True)


def _advance(bar: Any) -> None:
    if bar is not None:
        bar.update(1)


# ------------------------------------------------------------------------------ the table
def table_rows(out: str | os.PathLike[str], cells: Sequence[CellSpec]) -> list[dict[str, Any]]:
    """One row per cell, read from the cells' folders (status, parameters, final metrics)."""
    return [cell_row(Path(out), cell) for cell in cells]


def write_cells_csv(
    out: str | os.PathLike[str], cells: Sequence[CellSpec], name: str = CELLS_CSV
) -> list[dict[str, Any]]:
    """Write ``out/cells.csv`` (one row per cell) and return its rows."""
    rows = table_rows(out, cells)
    write_csv(Path(out) / name, rows)
    return rows


def write_csv(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None) -> None:
    """Rows to a CSV file (columns: the union of the rows' keys in first-seen order), atomically."""
    if columns is None:
        cols: list[str] = []
        for row in rows:
            cols += [k for k in row if k not in cols]
        columns = cols
    atomic_write_csv(path, columns, ([_csv_value(row.get(k)) for k in columns] for row in rows))


def _csv_value(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return ""
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    return value


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def load_sweep_cells(out: str | os.PathLike[str]) -> list[CellSpec]:
    """Every cell with a folder under ``out/runs`` (from its ``cell.json``), sorted by name."""
    from riskmarl.experiments.cell import CELL_FILE

    cells = []
    for path in sorted((Path(out) / "runs").glob(f"*/{CELL_FILE}")):
        try:
            cells.append(CellSpec.from_dict(json.loads(path.read_text())))
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return cells


__all__ = [
    "CELLS_CSV",
    "CELL_STATUS_FILE",
    "SWEEP_JSON",
    "SweepResult",
    "check_out_folder",
    "collect_task",
    "load_sweep_cells",
    "read_csv",
    "run_sweep",
    "table_rows",
    "write_cells_csv",
    "write_csv",
]
