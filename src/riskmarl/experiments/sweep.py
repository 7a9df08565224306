"""Run a grid of cells on a backend, resumably, and write the sweep's table.

Layout of a sweep folder ``DIR``::

    DIR/sweep.json          the cells of the last sweep run in DIR (and how it was started)
    DIR/cells.csv           one row per cell of that sweep: parameters, status, final metrics
    DIR/datasets/<key>/     the content-addressed dataset cache (riskmarl.experiments.cache)
    DIR/datasets/experience/<key>/  the online behaviours' whole runs the datasets are cut from
    DIR/runs/<cell name>/   one run folder per cell (riskmarl.experiments.cell)

The scheduler first collects the datasets that the unfinished cells need (one task per distinct
collection: the online behaviours' datasets that differ only in their slice share one task, which
collects their run once and cuts every slice from it, :mod:`riskmarl.experiments.cache`), then
starts each cell as soon as its dataset exists, keeping at most ``backend.capacity`` tasks in
flight. The progress bar shows the cells done, running and failed, the episodes of each running
collection, and an estimate of the time left once one exists (:class:`SweepProgress`). A
finished cell (``summary.json`` present) is skipped; an unfinished one resumes from its
checkpoint; a failed cell is recorded (``error.txt`` in its folder) and the others go on. An
interrupted sweep (Ctrl-C, ``kill``) stops its workers; run the same command again to go on.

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
from riskmarl.experiments.cache import (
    CollectFn,
    cached_dataset_path,
    collection_of,
    ensure_dataset,
    ensure_experience,
    read_progress,
    shares_experience,
)
from riskmarl.experiments.cell import (
    CELL_FILE,
    CELL_STATUS_FILE,
    Trainer,
    cell_row,
    cell_stack_key,
    check_cell_file,
    execute_cell,
    execute_group,
    is_complete,
    record_failure,
    run_dir_of,
    validate_for_collector,
    validate_for_learner,
)
from riskmarl.experiments.spec import (
    CellSpec,
    DataParams,
    dataset_key,
    env_from_record,
    env_record,
    merge_cells,
    validate_cells,
)
from riskmarl.io import atomic_write_csv, atomic_write_json, remove_stale_temporaries
from riskmarl.validation import check_int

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


def collect_task(
    root: str, env: dict[str, Any], data: Sequence[dict[str, Any]], collect: CollectFn | None
) -> dict[str, str]:
    """Task: make sure the datasets ``data`` (of one collection: one experience, or one dataset)
    are in the cache. Returns the error of each dataset that could not be made, by dataset key;
    a failed collection of their shared experience raises (all of them need it). ``env`` is the
    env's :func:`~riskmarl.experiments.spec.env_record` (a UAV config or a PettingZoo spec)."""
    env_config = env_from_record(env)
    params = [DataParams(**d) for d in data]
    if len(params) > 1 and isinstance(env_config, EnvConfig) and shares_experience(params[0], collect, env_config):
        ensure_experience(Path(root), env_config, params[0], collect)
    errors: dict[str, str] = {}
    for item in params:
        try:
            ensure_dataset(Path(root), env_config, item, collect=collect)
        except Exception as exc:
            errors[dataset_key(env_config, item)] = f"{type(exc).__name__}: {exc}".splitlines()[0][:500]
    return errors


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
    stack: int = 1,
) -> SweepResult:
    """Run every cell of ``cells`` under ``out`` and write ``out/cells.csv``.

    ``backend`` is ``"local"`` (a process pool of ``workers`` processes, default the core count),
    ``"ray"`` (tasks on the Ray cluster at ``address``, default a local Ray of ``workers`` CPUs)
    or a :class:`~riskmarl.experiments.backends.Backend` instance. ``trainer`` and ``collect``
    replace the learner and the dataset collector (they must be picklable); by default they are
    ``riskmarl.training.train`` and ``riskmarl.data.collect_dataset``.

    Cells with one folder name are run once, with the union of their extras. What can be refused
    (:class:`~riskmarl.errors.ConfigError`) is refused before ``out/sweep.json`` is written and
    before any task starts. Failed cells are listed on stderr at the end, with or without
    ``progress`` (which only shows the progress bar and a line per failure as it happens).

    ``stack`` > 1 (riskmarl's own learner only): training cells that share a dataset and a
    training config but for the seed and the fields of :data:`riskmarl.stacked.PER_RUN_FIELDS`
    (:func:`~riskmarl.experiments.cell.cell_stack_key`) run as one task of up to ``stack`` runs
    with a leading run dimension (:mod:`riskmarl.stacked`).
    Each keeps its own run folder; the results are those of the cells run one by one. A group is
    never larger than its share of the workers (the cells of a key, split evenly over the free
    workers), so stacking does not leave workers idle.
    """
    start = time.perf_counter()
    out = Path(out)
    cells = merge_cells(cells)
    validate_cells(cells)
    check_int("stack", stack, 1)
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
        state = SweepProgress(len(cells), done=len(cells) - len(pending), capacity=engine.capacity)
        bar = _progress_bar(len(cells), len(cells) - len(pending), progress)
        previous_term = _stop_on_sigterm()
        _schedule(engine, out, pending, state, bar, progress, failed, trainer, collect, stack if trainer is None else 1)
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


@dataclass
class _CollectionTask:
    """One collection task of the scheduler: the datasets it makes and the cells that wait for them."""

    env: dict[str, Any]
    progress_file: Path
    data: list[dict[str, Any]] = field(default_factory=list)
    keys: list[str] = field(default_factory=list)
    """The dataset key of each of ``data``."""
    cells: list[tuple[CellSpec, str]] = field(default_factory=list)
    """The waiting cells, each with its dataset key."""


def _schedule(
    engine: Backend,
    out: Path,
    pending: list[CellSpec],
    state: SweepProgress,
    bar: Any,
    progress: bool,
    failed: list[dict[str, Any]],
    trainer: Trainer | None,
    collect: CollectFn | None,
    stack: int = 1,
) -> None:
    """Run the ``pending`` cells on ``engine``: collections first, each cell once its dataset
    exists; appends every failure to ``failed``. ``stack`` > 1: ready cells of one stack key go
    as one stacked task (:func:`_take_group`)."""
    root = out / "datasets"
    tasks: dict[str, _CollectionTask] = {}  # by collection key (cache.collection_of)
    ready: list[CellSpec] = []
    for cell in pending:
        if not cell.needs_dataset() or cell.dataset is not None:  # no dataset, or a given one
            ready.append(cell)
            continue
        env_config, data = cell.env_spec(), cell.data_params()
        key = dataset_key(env_config, data)
        if cached_dataset_path(root, key) is not None:
            ready.append(cell)
            continue
        found = collection_of(root, env_config, data, collect)
        task = tasks.get(found.key)
        if task is None:
            task = tasks[found.key] = _CollectionTask(env_record(env_config), found.progress_file)
            state.collections[found.key] = CollectionState(0 if found.collected else data.episodes)
        if key not in task.keys:
            task.keys.append(key)
            task.data.append(data.to_dict())
        task.cells.append((cell, key))

    in_flight: dict[Any, tuple[str, Any]] = {}  # handle -> ("data", key), ("cell", CellSpec) or ("group", cells)
    keys: dict[str, str | None] = {}  # cell name -> its stack key (computed once)
    data_queue = list(tasks)
    while data_queue or ready or in_flight:
        while len(in_flight) < engine.capacity and (data_queue or ready):
            if data_queue:  # collections first: cells wait for them
                ckey = data_queue.pop(0)
                task = tasks[ckey]
                handle = engine.submit(collect_task, str(root), task.env, task.data, collect)
                in_flight[handle] = ("data", ckey)
                state.collections[ckey].running = True
            else:
                group = _take_group(ready, stack, engine.capacity - len(in_flight), keys)
                if len(group) == 1:
                    handle = engine.submit(execute_cell, group[0].to_dict(), str(out), trainer, collect)
                    in_flight[handle] = ("cell", group[0])
                else:
                    handle = engine.submit(execute_group, [c.to_dict() for c in group], str(out), collect)
                    in_flight[handle] = ("group", group)
                for cell in group:
                    state.running[cell.name] = time.monotonic()
        _show(bar, state, tasks)
        done_handles = engine.wait(list(in_flight), timeout=POLL_S)
        for handle in done_handles:
            what, item = in_flight.pop(handle)
            if what == "data":
                task = tasks.pop(item)
                state.collections.pop(item, None)
                try:
                    errors: dict[str, str] = engine.result(handle)
                except (Exception, WorkerLost) as exc:  # the collection failed: its cells fail
                    errors = dict.fromkeys(task.keys, f"{type(exc).__name__}: {exc}")
                for cell, key in task.cells:
                    if key not in errors:
                        ready.append(cell)
                        continue
                    message = f"dataset collection failed: {errors[key]}"
                    record_failure(run_dir_of(out, cell), cell, message)
                    failed.append({"name": cell.name, "error": message})
                    state.failed += 1
                    _advance(bar, state)
                continue
            group = [item] if what == "cell" else list(item)
            try:
                results = [engine.result(handle)] if what == "cell" else list(engine.result(handle))
            except (Exception, WorkerLost) as exc:
                message = f"{type(exc).__name__}: {exc}"
                results = []
                for cell in group:
                    record_failure(run_dir_of(out, cell), cell, message)
                    results.append({"name": cell.name, "status": "failed", "error": message})
            for cell, result in zip(group, results, strict=True):
                state.cell_ended(cell.name, result)
                if result.get("status") == "failed":
                    failed.append({"name": cell.name, "error": result.get("error", "")})
                    if bar is None and progress:
                        print(f"riskmarl: cell {cell.name} failed: {result.get('error', '')}", file=sys.stderr)
                _advance(bar, state)
        _show(bar, state, tasks)


def _take_group(ready: list[CellSpec], stack: int, free: int, keys: dict[str, str | None]) -> list[CellSpec]:
    """Remove from ``ready`` and return the next task's cells: the first ready cell and, with
    ``stack`` > 1, up to ``stack - 1`` more of its stack key, at most its even share of the
    ``free`` workers (``ceil(cells of the key / free)``), so that no worker waits idle while a
    group holds the cells it could have run."""
    first = ready.pop(0)
    if stack <= 1:
        return [first]
    for cell in (first, *ready):
        if cell.name not in keys:
            keys[cell.name] = cell_stack_key(cell)
    key = keys[first.name]
    if key is None:
        return [first]
    same = [c for c in ready if keys[c.name] == key]
    size = min(stack, math.ceil((len(same) + 1) / max(1, free)))
    group = [first, *same[: size - 1]]
    for cell in group[1:]:
        ready.remove(cell)
    return group


def _stop_on_sigterm() -> Any:
    """Make SIGTERM (``kill PID``) stop the sweep like Ctrl-C, so that its workers are stopped too.
    Returns the previous handler (None when not in the main thread, where signals cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    return signal.signal(signal.SIGTERM, handler)


# ------------------------------------------------------------------------------ progress
#: The bar: cells finished of all, the elapsed time, then :meth:`SweepProgress.text` (no tqdm
#: rate or estimate: tqdm's would divide by cells done, counting the collections as cell time).
BAR_FORMAT = "{desc}: {n_fmt}/{total_fmt} cells |{bar}| {elapsed}{postfix}"


@dataclass
class CollectionState:
    """A collection of the sweep, as the progress bar sees it."""

    episodes: int
    """Episodes it runs (0: its run is cached, only the slices are cut)."""
    done: int = 0
    """Episodes done so far (from its progress file)."""
    rate: float | None = None
    """Episodes per second so far; None before the first episode (or without a progress file)."""
    running: bool = False
    """Whether its task has started (else it is queued)."""


@dataclass
class SweepProgress:
    """What the sweep's progress bar shows: cells done / running / failed, each collection's
    episodes, and an estimate of the time left (:meth:`eta`) once there is something to base it on."""

    total: int
    """Cells of the sweep."""
    done: int = 0
    """Cells finished (in earlier runs too)."""
    failed: int = 0
    capacity: int = 1
    """Tasks that run at once."""
    cell_seconds: list[float] = field(default_factory=list)
    """Wall time of each cell trained in this run (skipped and failed ones not counted)."""
    running: dict[str, float] = field(default_factory=dict)
    """Running cells: name -> start (``time.monotonic``)."""
    collections: dict[str, CollectionState] = field(default_factory=dict)
    """Collections not finished yet, running or queued, by collection key."""

    def cell_ended(self, name: str, result: dict[str, Any]) -> None:
        """Count a cell's result (``execute_cell``'s dict: status done, skipped or failed, wall_s)."""
        self.running.pop(name, None)
        if result.get("status") == "failed":
            self.failed += 1
            return
        self.done += 1
        wall = result.get("wall_s")
        if result.get("status") == "done" and isinstance(wall, int | float) and wall > 0:
            self.cell_seconds.append(float(wall))

    def eta(self, now: float) -> float | None:
        """Seconds left, or None while there is nothing to base it on: before a cell of this run
        finished training, and while a collection is left whose episode rate is unknown (no
        running collection has finished an episode yet).

        The work left (each collection's episodes left at its rate, or the mean rate of the
        running ones for a queued one, plus the cells left at the mean cell time, less what the
        running cells have done) shared by ``capacity`` workers; at least the longest collection
        left plus one cell (its cells train after it)."""
        if not self.cell_seconds:
            return None
        per_cell = sum(self.cell_seconds) / len(self.cell_seconds)
        left = [c for c in self.collections.values() if c.done < c.episodes]
        rates = [c.rate for c in left if c.running and c.rate]
        if left and not rates:
            return None
        mean_rate = sum(rates) / len(rates) if rates else 1.0
        collect_s = [(c.episodes - c.done) / (c.rate if c.running and c.rate else mean_rate) for c in left]
        cells_left = max(self.total - self.done - self.failed, 0)
        started = sum(min(max(now - t, 0.0), per_cell) for t in self.running.values())
        train_s = max(cells_left * per_cell - started, 0.0)
        longest = max(collect_s) + per_cell if collect_s else 0.0
        return max((sum(collect_s) + train_s) / max(self.capacity, 1), longest)

    def text(self, now: float) -> str:
        """The bar's status: ``done 3, running 2, collecting 120/300 + 45/300 episodes,
        1 collection queued, ETA 12 min`` (``failed N`` after ``running`` when cells failed;
        ``no ETA yet`` until :meth:`eta` has one)."""
        parts = [f"done {self.done}", f"running {len(self.running)}"]
        if self.failed:
            parts.append(f"failed {self.failed}")
        collecting = [c for c in self.collections.values() if c.running and c.episodes]
        if collecting:
            counts = " + ".join(f"{c.done}/{c.episodes}" for c in collecting)
            parts.append(f"collecting {counts} episodes")
        queued = sum(1 for c in self.collections.values() if not c.running and c.episodes)
        if queued:
            parts.append(f"{queued} collection{'s' if queued > 1 else ''} queued")
        eta = self.eta(now)
        parts.append("no ETA yet" if eta is None else f"ETA {format_duration(eta)}")
        return ", ".join(parts)


def format_duration(seconds: float) -> str:
    """``45 s``, ``12 min``, ``2 h 39 min``."""
    whole = max(0, round(seconds))
    if whole < 60:
        return f"{whole} s"
    minutes = round(whole / 60)
    if minutes < 60:
        return f"{minutes} min"
    return f"{minutes // 60} h {minutes % 60} min"


def _progress_bar(total: int, initial: int, progress: bool) -> Any:
    if not progress:
        return None
    # lazy: import cost, only with a progress bar
    from tqdm import tqdm

    if not sys.stderr.isatty():
        return None
    return tqdm(total=total, initial=initial, desc="sweep", dynamic_ncols=True, bar_format=BAR_FORMAT)


def _show(bar: Any, state: SweepProgress, tasks: dict[str, _CollectionTask]) -> None:
    """Read the progress files of the running collections and redraw the bar."""
    if bar is None:
        return
    for key, collection in state.collections.items():
        if collection.running and collection.episodes:
            found = read_progress(tasks[key].progress_file)
            if found is not None:
                collection.done, collection.rate = found.episodes_done, found.rate
    bar.set_postfix_str(state.text(time.monotonic()), refresh=True)


def _advance(bar: Any, state: SweepProgress) -> None:
    """One more cell finished: the bar moves on, with the status that counts it."""
    if bar is not None:
        bar.set_postfix_str(state.text(time.monotonic()), refresh=False)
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
    cells = []
    for path in sorted((Path(out) / "runs").glob(f"*/{CELL_FILE}")):
        try:
            cells.append(CellSpec.from_dict(json.loads(path.read_text())))
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return cells


__all__ = [
    "BAR_FORMAT",
    "CELLS_CSV",
    "CELL_STATUS_FILE",
    "SWEEP_JSON",
    "CollectionState",
    "SweepProgress",
    "SweepResult",
    "check_out_folder",
    "collect_task",
    "format_duration",
    "load_sweep_cells",
    "read_csv",
    "run_sweep",
    "table_rows",
    "write_cells_csv",
    "write_csv",
]
