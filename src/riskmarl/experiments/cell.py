"""One cell of a sweep: run it (or skip / resume it), isolate its failure, and read its result.

A cell's run folder is ``DIR/runs/<cell name>/``: the learner's run folder (``config.json``,
``metrics.csv``, ``checkpoints/``, ``policy.pt``, ``summary.json``) plus the files of the sweep:

- ``cell.json``: the cell's parameters; a folder made with other parameters is refused;
- ``cell_status.json``: ``status`` (``done`` or ``failed``), ``error`` (one line), ``wall_s``;
- ``error.txt``: the traceback of the last failure (removed when the cell is run again);
- ``trajectory.npz``, ``frontier.csv``, ``tail.npz`` / ``tail.json``, ``test.json``: what the
  cell computes from its finished run (:mod:`riskmarl.experiments.outputs`).

A behaviour cell evaluates the dataset's behaviour policy, an idle cell the idle policy (every UAV
hovers and serves no device; no dataset): each writes a one-row ``metrics.csv`` (epoch 0) and
``summary.json`` like a trained run, so reports read every kind the same way. A cell's dataset is
the given one (:attr:`~riskmarl.experiments.spec.CellSpec.dataset`) or the sweep's cached
collection of its data parameters (:func:`cell_dataset`).

``summary.json`` present (and every extra and the tail evaluation computed) means finished: the
cell is skipped; a finished cell that lacks an extra or the tail files (one from an older
version) computes only that, without training again (:func:`missing_extras`). Otherwise, if
``checkpoints/last.pt`` exists, training resumes from it (``train(..., resume=True)``); if not,
it starts afresh. While a
cell runs, its lock ``DIR/locks/<cell name>.lock`` is held, so that two sweeps on one folder never
train the same cell at once. Every file is written through :mod:`riskmarl.io` (atomically).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
import traceback
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

from riskmarl.envs import EnvConfig
from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.experiments.cache import CollectFn, ensure_dataset
from riskmarl.experiments.outputs import (
    EXTRA_FUNCTIONS,
    METRICS_FILE,
    SUMMARY_FILE,
    TAIL,
    behaviour_actor,
    cell_outputs,
    evaluate_idle,
    missing_extras,
    write_evaluation,
)
from riskmarl.experiments.spec import LEARNER_KEYS_SET_BY_SWEEP, CellSpec, dataset_key
from riskmarl.io import atomic_write_json, atomic_write_text, read_metrics_csv

CELL_FILE = "cell.json"
CELL_STATUS_FILE = "cell_status.json"
ERROR_FILE = "error.txt"
LAST_CHECKPOINT = Path("checkpoints") / "last.pt"


class Trainer(Protocol):
    """What a cell needs to train (the default, :class:`LearnerTrainer`, is riskmarl's learner)."""

    def train(self, cell: CellSpec, dataset: Path, run_dir: Path, resume: bool) -> None:
        """Train the cell's algorithm on ``dataset`` into ``run_dir`` (resuming if ``resume``);
        on return ``run_dir`` holds ``metrics.csv`` and ``summary.json``."""
        ...

    def behaviour(self, cell: CellSpec, dataset: Path, run_dir: Path) -> None:
        """Evaluate the behaviour policy saved with ``dataset``; write the same files as ``train``."""
        ...


#: TrainConfig fields that a sweep sets itself (not settable with --set).
TRAIN_FIELDS_SET_BY_SWEEP = LEARNER_KEYS_SET_BY_SWEEP


def learner_classes() -> tuple[type, ...]:
    """The config classes whose fields are a cell's learner keys: TrainConfig, then LearnerConfig."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.algos import LearnerConfig
    from riskmarl.training import TrainConfig

    return (TrainConfig, LearnerConfig)


def learner_field_names() -> list[str]:
    """Every learner key a sweep accepts (TrainConfig fields but algo/dataset/learner/seed, then
    LearnerConfig fields)."""
    names: list[str] = []
    for cls in learner_classes():
        names += [f.name for f in dataclasses.fields(cls) if f.name not in TRAIN_FIELDS_SET_BY_SWEEP]
    return names


def build_train_config(cell: CellSpec, dataset: Path) -> Any:
    """The cell's :class:`riskmarl.training.TrainConfig`: its preset, the training seed, the
    dataset, and its learner overrides (TensorBoard off unless the cell turns it on)."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.training import TrainConfig, train_config

    train_names = {f.name for f in dataclasses.fields(TrainConfig)}
    overrides = dict(cell.learner)
    for name in TRAIN_FIELDS_SET_BY_SWEEP:
        if name in overrides:
            raise ConfigError(
                f"{name}: set by the sweep itself; allowed: the learner fields {', '.join(learner_field_names())}"
            )
    train_kw = {k: v for k, v in overrides.items() if k in train_names}
    learner_kw = {k: v for k, v in overrides.items() if k not in train_names}
    train_kw.setdefault("tensorboard", False)
    config = train_config(cell.algo, dataset, seed=cell.seed, **train_kw, **learner_kw)
    if config.protocol != "paper" and dataset.is_file():  # (a placeholder path only validates)
        # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
        from riskmarl.protocols import resolve_protocol
        from riskmarl.training import dataset_rewards

        config = resolve_protocol(config, dataset_rewards(dataset), set(learner_kw) | ({"epochs"} & set(train_kw)))
    return config


def validate_for_learner(cells: Sequence[CellSpec]) -> None:
    """Check, before any work, what riskmarl's learner would refuse: every distinct learner config
    (built with a placeholder dataset path)."""
    seen: set[str] = set()
    for cell in cells:
        if cell.kind == "train":
            key = json.dumps([cell.algo, cell.learner], sort_keys=True, default=str)
            if key not in seen:
                seen.add(key)
                build_train_config(cell, Path("dataset.h5"))


def validate_for_collector(cells: Sequence[CellSpec]) -> None:
    """Check, before any work, what riskmarl's dataset collector would refuse: the behaviour policy
    of every dataset and every dataset slice (``replay`` keeps only the whole run)."""
    # lazy: import cost: torch and h5py only where data is collected or read
    from riskmarl.data import BEHAVIOURS, slice_rows
    from riskmarl.data.collect import resolve_slice

    for cell in cells:
        if not cell.needs_dataset() or cell.dataset is not None:
            continue
        data = cell.data_params()
        if data.behaviour not in BEHAVIOURS:
            raise ConfigError(
                f"behaviour: {data.behaviour!r} is not a behaviour policy; allowed: {', '.join(BEHAVIOURS)}"
            )
        resolve_slice(data.behaviour, data.fraction, data.start)
        env = cell.env_spec()
        if isinstance(env, EnvConfig):  # a PettingZoo run's length is known only after it (its collector checks)
            slice_rows(data.episodes * env.episode_length, data.fraction, data.start)


class LearnerTrainer:
    """riskmarl's learner (:func:`riskmarl.training.train`) and evaluation (:mod:`riskmarl.evaluate`)."""

    def train(self, cell: CellSpec, dataset: Path, run_dir: Path, resume: bool) -> None:
        # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
        from riskmarl.training import train

        config = build_train_config(cell, dataset)
        # A folder with config.json holds a started run: resume it (from checkpoints/last.pt if one
        # exists). Otherwise start afresh; ``overwrite`` clears only the learner's own files.
        resume = resume or (run_dir / "config.json").is_file()
        train(config, run_dir, resume=resume, overwrite=not resume, progress=False)

    def behaviour(self, cell: CellSpec, dataset: Path, run_dir: Path) -> None:
        """Evaluate the behaviour that collected ``dataset`` (Table III's online MA-DQN row:
        :func:`~riskmarl.experiments.outputs.behaviour_actor`) on the learner's test episodes;
        write ``config.json``, a one-row ``metrics.csv`` (epoch 0) and ``summary.json``."""
        act, record = behaviour_actor(cell, dataset)
        write_evaluation(cell, run_dir, "behaviour", act, record)


def cell_dataset(cell: CellSpec, out: Path, collect: CollectFn | None = None) -> Path:
    """The dataset ``cell`` trains on (or evaluates the behaviour of): its given dataset, else the
    sweep's cached collection of its env and data parameters under ``out/datasets`` (collected
    first if needed)."""
    if cell.dataset is not None:
        return Path(cell.dataset)
    return ensure_dataset(out / "datasets", cell.env_spec(), cell.data_params(), collect=collect)



def run_dir_of(out: str | os.PathLike[str], cell: CellSpec) -> Path:
    return Path(out) / "runs" / cell.name


def is_finished(run_dir: Path) -> bool:
    return (run_dir / SUMMARY_FILE).is_file()


def is_complete(out: str | os.PathLike[str], cell: CellSpec) -> bool:
    """Finished, with every extra the cell asks for (nothing left to run)."""
    run_dir = run_dir_of(out, cell)
    return is_finished(run_dir) and not missing_extras(run_dir, cell)


@contextlib.contextmanager
def try_lock(path: Path) -> Iterator[bool]:
    """A non-blocking exclusive lock: yields True if taken, False if another process holds it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        try:
            # lazy: POSIX only
            import fcntl
        except ImportError:
            yield True
            return
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def check_cell_file(run_dir: Path, cell: CellSpec) -> None:
    """Refuse a run folder that was made for a cell with other parameters."""
    path = run_dir / CELL_FILE
    if not path.is_file():
        return
    try:
        found = CellSpec.from_dict(json.loads(path.read_text())).canonical()
    except (OSError, ValueError, KeyError, TypeError):
        raise CheckpointError(f"{path}: unreadable cell file; delete {run_dir} to run the cell afresh") from None
    if found != cell.canonical():
        raise CheckpointError(
            f"{path}: the folder holds a cell with other parameters (found {found}, expected {cell.canonical()}); "
            "allowed: use another --out folder, or delete this run folder"
        )


def record_failure(
    run_dir: Path, cell: CellSpec, message: str, details: str | None = None, wall_s: float = 0.0
) -> None:
    """Write ``cell.json``, ``cell_status.json`` (status failed, the one-line error) and ``error.txt``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    if not (run_dir / CELL_FILE).is_file():
        atomic_write_json(run_dir / CELL_FILE, cell.to_dict())
    atomic_write_json(run_dir / CELL_STATUS_FILE, {"status": "failed", "error": message, "wall_s": wall_s})
    atomic_write_text(run_dir / ERROR_FILE, (details or message).rstrip() + "\n")


def execute_cell(
    cell_data: dict[str, Any], out: str, trainer: Trainer | None = None, collect: CollectFn | None = None
) -> dict[str, Any]:
    """Run one cell (the task every backend executes). Never raises for a failure of the cell
    itself: returns ``{"name", "status": "done" | "skipped" | "failed", "error", "wall_s"}``.
    ``KeyboardInterrupt`` and ``SystemExit`` propagate (an interrupted sweep)."""
    start = time.perf_counter()
    cell = CellSpec.from_dict(cell_data)
    out_path = Path(out)
    run_dir = run_dir_of(out_path, cell)
    with try_lock(out_path / "locks" / f"{cell.name}.lock") as locked:
        if not locked:
            return {"name": cell.name, "status": "failed", "error": "busy: another process is running this cell"}
        try:
            check_cell_file(run_dir, cell)
            if is_finished(run_dir):
                missing = missing_extras(run_dir, cell)
                if not missing:
                    return {"name": cell.name, "status": "skipped", "error": "", "wall_s": 0.0}
                if TAIL in missing and cell.needs_dataset():  # the tail needs the dataset's worst episode
                    cell_dataset(cell, out_path, collect)
                for extra in missing:  # a finished run that another experiment (or version) asked for more
                    EXTRA_FUNCTIONS[extra](cell, run_dir)
                return _done(run_dir, cell, start)
            run_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_json(run_dir / CELL_FILE, cell.to_dict())
            (run_dir / ERROR_FILE).unlink(missing_ok=True)
            (run_dir / CELL_STATUS_FILE).unlink(missing_ok=True)
            if cell.kind == "idle":
                evaluate_idle(cell, run_dir)
            else:
                dataset = cell_dataset(cell, out_path, collect)
                engine = trainer if trainer is not None else LearnerTrainer()
                if cell.kind == "behaviour":
                    engine.behaviour(cell, dataset, run_dir)
                else:
                    engine.train(cell, dataset, run_dir, resume=(run_dir / LAST_CHECKPOINT).is_file())
            if not is_finished(run_dir):
                raise CheckpointError(f"{run_dir}: training returned but wrote no {SUMMARY_FILE}")
            for extra in cell_outputs(cell, run_dir):  # all again: files of an earlier attempt are stale
                EXTRA_FUNCTIONS[extra](cell, run_dir)
            atomic_write_json(run_dir / CELL_FILE, cell.to_dict())  # in case the learner rewrote the folder
            return _done(run_dir, cell, start)
        except Exception as exc:
            message = f"{type(exc).__name__}: {exc}".splitlines()[0][:500]
            wall = time.perf_counter() - start
            record_failure(run_dir, cell, message, traceback.format_exc(), wall)
            return {"name": cell.name, "status": "failed", "error": message, "wall_s": wall}


def cell_stack_key(cell: CellSpec) -> str | None:
    """What a cell must share with others to train stacked with them (:mod:`riskmarl.stacked`):
    its dataset and its training config but for the seed and :data:`riskmarl.stacked.PER_RUN_FIELDS`; None for a
    cell that does not stack (not a training cell, or CFCQL's behaviour estimate)."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.stacked import can_stack, stack_key

    if cell.kind != "train":
        return None
    try:
        config = build_train_config(cell, Path("dataset.h5"))
    except (ConfigError, ValueError, TypeError):
        return None  # the cell fails on its own, with its own message
    if can_stack(config) is not None:
        return None
    if cell.dataset is not None:
        data = f"file:{cell.dataset}"
    else:
        data = dataset_key(cell.env_spec(), cell.data_params()) if cell.needs_dataset() else ""
    return f"{data}|{stack_key(config)}"


def execute_group(
    cells_data: Sequence[dict[str, Any]], out: str, collect: CollectFn | None = None
) -> list[dict[str, Any]]:
    """Run training cells that share a :func:`cell_stack_key` as one stacked job
    (:func:`riskmarl.stacked.train_stacked`): the task a sweep's ``--stack`` submits. Each cell's
    run folder, extras and status are those :func:`execute_cell` writes; cells already finished
    (or busy in another process) are handled one by one. Returns one result per cell, in order;
    a failure of the stacked training fails every cell of the job with its message."""
    cells = [CellSpec.from_dict(c) for c in cells_data]
    out_path = Path(out)
    results: dict[str, dict[str, Any]] = {}
    todo = [c for c in cells if not is_finished(run_dir_of(out_path, c))]
    for cell in cells:
        if cell not in todo:
            results[cell.name] = execute_cell(cell.to_dict(), out, None, collect)
    if len(todo) == 1:
        results[todo[0].name] = execute_cell(todo[0].to_dict(), out, None, collect)
        todo = []
    with contextlib.ExitStack() as locks:
        mine: list[CellSpec] = []
        for cell in todo:
            if locks.enter_context(try_lock(out_path / "locks" / f"{cell.name}.lock")):
                mine.append(cell)
            else:
                results[cell.name] = {
                    "name": cell.name, "status": "failed", "error": "busy: another process is running this cell"
                }
        if mine:
            results.update(_train_group(mine, out_path, collect))
    return [results[c.name] for c in cells]


def _train_group(cells: list[CellSpec], out: Path, collect: CollectFn | None) -> dict[str, dict[str, Any]]:
    """The stacked training of ``cells`` (locked, none finished) and their extras."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.stacked import StackedRunsFailed, train_stacked

    start = time.perf_counter()
    dirs = [run_dir_of(out, c) for c in cells]
    stopped: dict[int, Exception] = {}
    try:
        for cell, run_dir in zip(cells, dirs, strict=True):
            check_cell_file(run_dir, cell)
            run_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_json(run_dir / CELL_FILE, cell.to_dict())
            (run_dir / ERROR_FILE).unlink(missing_ok=True)
            (run_dir / CELL_STATUS_FILE).unlink(missing_ok=True)
        dataset = cell_dataset(cells[0], out, collect)
        configs = [build_train_config(c, dataset) for c in cells]
        resume = [(d / "config.json").is_file() for d in dirs]
        try:
            train_stacked(configs, dirs, resume=resume, overwrite=[not r for r in resume], progress=False)
        except StackedRunsFailed as partial:  # some runs stopped; the others finished
            stopped = partial.failures
    except Exception as exc:
        message = f"{type(exc).__name__}: {exc}".splitlines()[0][:500]
        wall = time.perf_counter() - start
        for cell, run_dir in zip(cells, dirs, strict=True):
            record_failure(run_dir, cell, message, traceback.format_exc(), wall / len(cells))
        return {c.name: {"name": c.name, "status": "failed", "error": message, "wall_s": wall} for c in cells}
    results = {}
    share = (time.perf_counter() - start) / len(cells)
    for k, (cell, run_dir) in enumerate(zip(cells, dirs, strict=True)):
        extra_start = time.perf_counter()
        try:
            if k in stopped:
                raise stopped[k]
            if not is_finished(run_dir):
                raise CheckpointError(f"{run_dir}: training returned but wrote no {SUMMARY_FILE}")
            for extra in cell_outputs(cell, run_dir):
                EXTRA_FUNCTIONS[extra](cell, run_dir)
            atomic_write_json(run_dir / CELL_FILE, cell.to_dict())
            results[cell.name] = _done(run_dir, cell, extra_start - share)
        except Exception as exc:
            message = f"{type(exc).__name__}: {exc}".splitlines()[0][:500]
            wall = share + time.perf_counter() - extra_start
            record_failure(run_dir, cell, message, traceback.format_exc(), wall)
            results[cell.name] = {"name": cell.name, "status": "failed", "error": message, "wall_s": wall}
    return results


def _done(run_dir: Path, cell: CellSpec, start: float) -> dict[str, Any]:
    wall = time.perf_counter() - start
    atomic_write_json(run_dir / CELL_STATUS_FILE, {"status": "done", "error": "", "wall_s": wall})
    return {"name": cell.name, "status": "done", "error": "", "wall_s": wall}


def cell_status(run_dir: Path) -> dict[str, Any]:
    """``{"status": done | failed | pending, "error": ..., "wall_s": ...}`` of a run folder."""
    info: dict[str, Any] = {}
    path = run_dir / CELL_STATUS_FILE
    if path.is_file():
        with contextlib.suppress(OSError, ValueError):
            info = json.loads(path.read_text())
    if is_finished(run_dir):
        return {"status": "done", "error": "", "wall_s": info.get("wall_s", "")}
    if info.get("status") == "failed":
        return {"status": "failed", "error": info.get("error", ""), "wall_s": info.get("wall_s", "")}
    return {"status": "pending", "error": "", "wall_s": ""}


def cell_row(out: Path, cell: CellSpec) -> dict[str, Any]:
    """The cell's row of ``cells.csv``: name, group, algo, seed, kind, every parameter, status,
    the number of epochs and the final (last epoch's) metrics, wall time and error."""
    run_dir = run_dir_of(out, cell)
    row: dict[str, Any] = {"name": cell.name, "group": cell.group, "algo": cell.algo, "seed": cell.seed}
    row["kind"] = cell.kind
    row.update(cell.params())
    status = cell_status(run_dir)
    row["status"] = status["status"]
    metrics = read_metrics_csv(run_dir / METRICS_FILE, missing_ok=True) if status["status"] == "done" else []
    if metrics:
        last = metrics[-1]
        row["epochs_done"] = int(last.get("epoch", len(metrics)))
        row.update({k: v for k, v in last.items() if k != "epoch"})
    row["wall_s"] = status["wall_s"]
    row["error"] = status["error"]
    return row


__all__ = [
    "CELL_FILE",
    "CELL_STATUS_FILE",
    "ERROR_FILE",
    "LAST_CHECKPOINT",
    "TRAIN_FIELDS_SET_BY_SWEEP",
    "LearnerTrainer",
    "Trainer",
    "build_train_config",
    "cell_dataset",
    "cell_row",
    "cell_stack_key",
    "cell_status",
    "check_cell_file",
    "execute_cell",
    "execute_group",
    "is_complete",
    "is_finished",
    "learner_classes",
    "learner_field_names",
    "record_failure",
    "run_dir_of",
    "try_lock",
    "validate_for_collector",
    "validate_for_learner",
]
