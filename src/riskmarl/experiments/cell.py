"""One cell of a sweep: run it (or skip / resume it), isolate its failure, and read its result.

A cell's run folder is ``DIR/runs/<cell name>/``: the learner's run folder (``config.json``,
``metrics.csv``, ``checkpoints/``, ``policy.pt``, ``summary.json``) plus the files of the sweep:

- ``cell.json``: the cell's parameters; a folder made with other parameters is refused;
- ``cell_status.json``: ``status`` (``done`` or ``failed``), ``error`` (one line), ``wall_s``;
- ``error.txt``: the traceback of the last failure (removed when the cell is run again);
- ``trajectory.npz``: for a cell with the extra ``trajectory``, the first test episode (seed
  :data:`riskmarl.evaluate.TEST_SEED`) of its final policy: ``positions [T + 1, I, 2]``,
  ``in_risk_region [T, I]`` and ``actions [T, I]`` (what Fig. 6 and its filmstrips draw);
- ``frontier.csv``: for a cell with the extra ``frontier``, its final policy acting on each risk
  measure of the frontier experiment (:func:`record_frontier`), one row per measure;
- ``tail.npz`` / ``tail.json``: for a train or behaviour cell, the *tail evaluation* of its final
  policy (a train cell's ``policy.pt``, a behaviour cell's behaviour policy beside its dataset) on
  the cell's test episodes (:func:`evaluation_settings`: the episodes and seed of the per-epoch
  evaluation), one rollout with the UAVs' cells recorded. ``tail.npz``: ``episode_returns [E]``
  (raw units, not divided by 1000), ``visit_counts [grid, grid]`` (indexed ``[x, y]``,
  :func:`riskmarl.evaluate.visit_counts`), the tail metrics as scalars and ``dataset_worst``;
  ``tail.json``: the tail metrics (:func:`riskmarl.evaluate.tail_metrics`: CVaR at 5, 15 and 25 %
  divided by 1000, and ``worse_than_data``, the test episodes that returned less than the worst
  complete episode of the cell's dataset), ``dataset_worst`` (that episode's return / 1000, null
  for a dataset without a complete episode), ``episodes``, ``eval_seed``. ``tail.json`` is written
  last: it marks the evaluation as complete. A cell whose trainer saved no policy has none.

A behaviour cell evaluates the dataset's behaviour policy, an idle cell the idle policy (every UAV
hovers and serves no device; no dataset): each writes a one-row ``metrics.csv`` (epoch 0) and
``summary.json`` like a trained run, so reports read every kind the same way.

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
import math
import os
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.experiments.cache import CollectFn, cached_dataset_path, ensure_dataset
from riskmarl.experiments.spec import LEARNER_KEYS_SET_BY_SWEEP, CellSpec, dataset_key
from riskmarl.io import (
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    file_sha256,
    read_metrics_csv,
    write_metrics_csv,
)

CELL_FILE = "cell.json"
CELL_STATUS_FILE = "cell_status.json"
ERROR_FILE = "error.txt"
SUMMARY_FILE = "summary.json"
METRICS_FILE = "metrics.csv"
POLICY_FILE = "policy.pt"
TRAJECTORY_FILE = "trajectory.npz"
TAIL_FILE = "tail.json"
TAIL_ARRAYS_FILE = "tail.npz"
FRONTIER_FILE = "frontier.csv"
LAST_CHECKPOINT = Path("checkpoints") / "last.pt"
#: The output name of the tail evaluation: computed for every train and behaviour cell that has a
#: policy, like an extra that no experiment needs to ask for (:func:`cell_outputs`).
TAIL = "tail"
#: The file each extra (:data:`riskmarl.experiments.spec.EXTRAS`) and the tail evaluation write
#: into the run folder (the one whose presence marks the output as computed).
EXTRA_FILES: dict[str, str] = {"trajectory": TRAJECTORY_FILE, "frontier": FRONTIER_FILE, TAIL: TAIL_FILE}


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
    from riskmarl.learner import TrainConfig

    return (TrainConfig, LearnerConfig)


def learner_field_names() -> list[str]:
    """Every learner key a sweep accepts (TrainConfig fields but algo/dataset/learner/seed, then
    LearnerConfig fields)."""
    names: list[str] = []
    for cls in learner_classes():
        names += [f.name for f in dataclasses.fields(cls) if f.name not in TRAIN_FIELDS_SET_BY_SWEEP]
    return names


def build_train_config(cell: CellSpec, dataset: Path) -> Any:
    """The cell's :class:`riskmarl.learner.TrainConfig`: its preset, the training seed, the
    dataset, and its learner overrides (TensorBoard off unless the cell turns it on)."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.learner import TrainConfig, train_config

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
    return train_config(cell.algo, dataset, seed=cell.seed, **train_kw, **learner_kw)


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
        if not cell.needs_dataset():
            continue
        data = cell.data_params()
        if data.behaviour not in BEHAVIOURS:
            raise ConfigError(
                f"behaviour: {data.behaviour!r} is not a behaviour policy; allowed: {', '.join(BEHAVIOURS)}"
            )
        resolve_slice(data.behaviour, data.fraction, data.start)
        slice_rows(data.episodes * cell.env_config().episode_length, data.fraction, data.start)


class LearnerTrainer:
    """riskmarl's learner (:func:`riskmarl.learner.train`) and evaluation (:mod:`riskmarl.evaluate`)."""

    def train(self, cell: CellSpec, dataset: Path, run_dir: Path, resume: bool) -> None:
        # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
        from riskmarl.learner import train

        config = build_train_config(cell, dataset)
        # A folder with config.json holds a started run: resume it (from checkpoints/last.pt if one
        # exists). Otherwise start afresh; ``overwrite`` clears only the learner's own files.
        resume = resume or (run_dir / "config.json").is_file()
        train(config, run_dir, resume=resume, overwrite=not resume, progress=False)

    def behaviour(self, cell: CellSpec, dataset: Path, run_dir: Path) -> None:
        """Evaluate the behaviour policy saved beside ``dataset`` (Table III's online MA-DQN row)
        on the learner's test episodes; write ``config.json``, a one-row ``metrics.csv`` (epoch 0)
        and ``summary.json``."""
        # lazy: import cost: torch and h5py only where data is collected or read
        from riskmarl.data import behaviour_policy_path
        from riskmarl.policy import load_policy

        policy_path = Path(behaviour_policy_path(dataset))
        record = {"policy": str(policy_path), "dataset": str(dataset)}
        write_evaluation(cell, run_dir, "behaviour", load_policy(policy_path), record)


def evaluation_settings(cell: CellSpec) -> tuple[int, int]:
    """(test episodes, seed of test episode 0) of an evaluation cell: its learner keys
    ``eval_episodes`` / ``eval_seed``, else the learner's defaults."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.learner import TrainConfig

    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    episodes = int(cell.learner.get("eval_episodes", defaults["eval_episodes"]))
    eval_seed = int(cell.learner.get("eval_seed", defaults["eval_seed"]))
    return episodes, eval_seed


def write_evaluation(cell: CellSpec, run_dir: Path, kind: str, act: Any, record: Mapping[str, Any]) -> None:
    """Evaluate ``act`` (a policy or an action function) on the cell's test episodes and write
    ``config.json``, a one-row ``metrics.csv`` (epoch 0) and ``summary.json``."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.evaluate import METRIC_KEYS, evaluate_policy

    episodes, eval_seed = evaluation_settings(cell)
    t0 = time.perf_counter()
    metrics = evaluate_policy(act, cell.env_config(), episodes, eval_seed)
    row = {"epoch": 0, **{k: metrics[k] for k in METRIC_KEYS}, "train_s": 0.0, "eval_s": time.perf_counter() - t0}
    atomic_write_json(
        run_dir / "config.json",
        {
            "kind": kind,
            **record,
            "eval_episodes": episodes,
            "eval_seed": eval_seed,
            "env_config": cell.env_config().to_dict(),
        },
    )
    write_metrics_csv(run_dir / METRICS_FILE, list(row), [row])
    atomic_write_json(run_dir / SUMMARY_FILE, {"kind": kind, "final": row, **record})


def idle_actions(n_uavs: int, n_devices: int) -> Callable[[np.ndarray], np.ndarray]:
    """The idle policy: every UAV hovers (direction 0) and serves no device (device index M)."""
    idle_action = 5 * n_devices  # device M = "serve no device", direction 0 = hover

    def act(obs: np.ndarray) -> np.ndarray:
        return np.full((obs.shape[0], n_uavs), idle_action, dtype=np.int64)

    return act


def evaluate_idle(cell: CellSpec, run_dir: Path) -> None:
    """An idle cell: the idle policy on the cell's test episodes (the idle point of Figs. 5 and 8,
    measured with exactly the figures' metrics)."""
    env = cell.env_config()
    write_evaluation(cell, run_dir, "idle", idle_actions(env.n_uavs, env.n_devices), {"policy": "idle"})


def record_trajectory(cell: CellSpec, run_dir: Path) -> None:
    """The extra ``trajectory``: the first test episode of the run's final policy, with the UAVs'
    cells, as ``trajectory.npz`` (``positions [T + 1, I, 2]``, ``in_risk_region [T, I]``,
    ``actions [T, I]``)."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.evaluate import TEST_SEED, rollout
    from riskmarl.policy import load_policy

    policy = load_policy(run_dir / POLICY_FILE)
    traj = rollout(policy, cell.env_config(), episodes=1, seed=TEST_SEED, record_positions=True)
    assert traj.positions is not None
    with atomic_path(run_dir / TRAJECTORY_FILE) as tmp, open(tmp, "wb") as handle:
        np.savez(
            handle,
            positions=traj.positions[:, 0],
            in_risk_region=traj.in_risk_region[:, 0],
            actions=traj.actions[:, 0],
            seed=np.int64(TEST_SEED),
        )


def out_of(run_dir: Path) -> Path:
    """The sweep folder ``DIR`` of a run folder ``DIR/runs/<cell name>`` (:func:`run_dir_of`)."""
    return run_dir.parent.parent


def cached_cell_dataset(cell: CellSpec, run_dir: Path) -> Path | None:
    """The cell's dataset if it is in the sweep's cache (collects nothing); None if it is not, or
    if the cell needs no dataset."""
    if not cell.needs_dataset():
        return None
    key = dataset_key(cell.env_config(), cell.data_params())
    return cached_dataset_path(out_of(run_dir) / "datasets", key)


def tail_policy_path(cell: CellSpec, run_dir: Path) -> Path | None:
    """The policy file the tail evaluation of ``cell`` rolls out: a train cell's ``policy.pt``, a
    behaviour cell's behaviour policy beside its (cached) dataset. None for an idle cell, and when
    the file does not exist (a trainer that saves no policy): such a cell has no tail evaluation."""
    if cell.kind == "train":
        path = run_dir / POLICY_FILE
    elif cell.kind == "behaviour":
        # lazy: import cost: torch and h5py only where data is collected or read
        from riskmarl.data import behaviour_policy_path

        dataset = cached_cell_dataset(cell, run_dir)
        if dataset is None:
            return None
        path = Path(behaviour_policy_path(dataset))
    else:
        return None
    return path if path.is_file() else None


def dataset_worst_return(dataset: Path) -> float | None:
    """The return / 1000 of the worst complete episode of ``dataset``
    (:func:`riskmarl.data.card.worst_episode_return`); None for a dataset without a complete episode."""
    # lazy: import cost: torch and h5py only where data is collected or read
    from riskmarl.data import load_dataset
    from riskmarl.data.card import worst_episode_return

    return worst_episode_return(load_dataset(dataset))


def record_tail(cell: CellSpec, run_dir: Path) -> None:
    """The tail evaluation: one rollout of the cell's final policy (:func:`tail_policy_path`) on
    its test episodes with the UAVs' cells recorded, written as ``tail.npz`` and then
    ``tail.json`` (see the module docstring). The dataset must be in the sweep's cache."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.evaluate import rollout, visit_counts
    from riskmarl.policy import load_policy

    policy_path = tail_policy_path(cell, run_dir)
    if policy_path is None:
        raise CheckpointError(f"{run_dir}: tail evaluation: expected a policy file of the {cell.kind} cell, found none")
    dataset = cached_cell_dataset(cell, run_dir)
    if dataset is None:
        raise CheckpointError(f"{run_dir}: tail evaluation: expected the cell's dataset in the cache, found none")
    worst = dataset_worst_return(dataset)
    episodes, eval_seed = evaluation_settings(cell)
    env = cell.env_config()
    result = rollout(load_policy(policy_path), env, episodes=episodes, seed=eval_seed, record_positions=True)
    assert result.positions is not None
    write_tail(
        run_dir,
        result.episode_returns(),
        visit_counts(result.positions, env.grid_size),
        result.tail_metrics(dataset_worst=worst),
        worst,
        eval_seed,
        policy_path.name,
    )


def write_tail(
    run_dir: Path,
    episode_returns: np.ndarray,
    counts: np.ndarray,
    metrics: Mapping[str, float],
    dataset_worst: float | None,
    eval_seed: int,
    policy: str = POLICY_FILE,
) -> None:
    """Write a tail evaluation into ``run_dir``: ``tail.npz`` (``episode_returns [E]`` raw,
    ``visit_counts [grid, grid]``, the ``metrics`` and ``dataset_worst`` as scalars, NaN for
    none), then ``tail.json`` (the ``metrics``, ``dataset_worst``, ``episodes``, ``eval_seed``,
    ``policy``: the evaluated file's name), each atomically."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.evaluate import TAIL_LEVELS

    returns = np.asarray(episode_returns, dtype=np.float64)
    arrays: dict[str, Any] = {
        "episode_returns": returns,
        "visit_counts": np.asarray(counts, dtype=np.int64),
        "tail_levels": np.asarray(TAIL_LEVELS, dtype=np.float64),
        "dataset_worst": np.float64(math.nan if dataset_worst is None else dataset_worst),
        "eval_seed": np.int64(eval_seed),
        **{key: np.float64(value) for key, value in metrics.items()},
    }
    with atomic_path(run_dir / TAIL_ARRAYS_FILE) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **arrays)
    record = {k: float(v) for k, v in metrics.items()}
    info = {**record, "dataset_worst": dataset_worst, "episodes": int(returns.size), "eval_seed": int(eval_seed)}
    atomic_write_json(run_dir / TAIL_FILE, {**info, "policy": policy})


def record_frontier(cell: CellSpec, run_dir: Path) -> None:
    """The extra ``frontier``: the run's final policy acting greedily on each measure of
    :data:`riskmarl.experiments.registry.FRONTIER_MEASURES` its head can represent (a xi-scaled
    head, a *reference* run, acts on its own measure only), each on
    :func:`~riskmarl.experiments.registry.frontier_episodes` test episodes from
    :data:`riskmarl.evaluate.TEST_SEED`; the rows (:data:`riskmarl.experiments.frontier.COLUMNS`, the run
    labelled ``runs/<cell name>``) go to ``frontier.csv``."""
    # lazy: import cost: torch only where a cell runs, not in the scheduler or the renderers
    from riskmarl.evaluate import TEST_SEED
    from riskmarl.experiments.frontier import FrontierRun, run_frontier, write_frontier_csv
    from riskmarl.experiments.registry import FRONTIER_MEASURES, frontier_episodes
    from riskmarl.policy import load_policy

    path = run_dir / POLICY_FILE
    policy = load_policy(path)
    reference = policy.head == "fixed" and policy.risk_level < 1.0
    run = FrontierRun(
        f"runs/{run_dir.name}", policy, "reference" if reference else "frontier", file_sha256(path)
    )
    episodes = frontier_episodes(evaluation_settings(cell)[0])
    measures = () if reference else FRONTIER_MEASURES
    rows = run_frontier([run], measures, episodes, TEST_SEED, warn=None)
    write_frontier_csv(run_dir / FRONTIER_FILE, rows)


#: How each extra (and the tail evaluation) is computed from a finished run folder.
EXTRA_FUNCTIONS: dict[str, Callable[[CellSpec, Path], None]] = {
    "trajectory": record_trajectory,
    "frontier": record_frontier,
    TAIL: record_tail,
}


def cell_outputs(cell: CellSpec, run_dir: Path) -> tuple[str, ...]:
    """What ``cell`` computes from its finished run besides its metrics: its extras, then the tail
    evaluation (:data:`TAIL`) if it has a policy to evaluate (:func:`tail_policy_path`)."""
    tail = (TAIL,) if tail_policy_path(cell, run_dir) is not None else ()
    return (*cell.extras, *tail)


def missing_extras(run_dir: Path, cell: CellSpec) -> list[str]:
    """The outputs (:func:`cell_outputs`) whose files are not in ``run_dir`` yet (for the tail
    evaluation: ``tail.json`` or ``tail.npz``)."""

    def files(output: str) -> tuple[str, ...]:
        return (EXTRA_FILES[output], TAIL_ARRAYS_FILE) if output == TAIL else (EXTRA_FILES[output],)

    return [e for e in cell_outputs(cell, run_dir) if not all((run_dir / f).is_file() for f in files(e))]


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
                    ensure_dataset(out_path / "datasets", cell.env_config(), cell.data_params(), collect=collect)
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
                dataset = ensure_dataset(out_path / "datasets", cell.env_config(), cell.data_params(), collect=collect)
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
    data = dataset_key(cell.env_config(), cell.data_params()) if cell.needs_dataset() else ""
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
        dataset = ensure_dataset(out / "datasets", cells[0].env_config(), cells[0].data_params(), collect=collect)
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
    "EXTRA_FILES",
    "LAST_CHECKPOINT",
    "METRICS_FILE",
    "POLICY_FILE",
    "SUMMARY_FILE",
    "TAIL",
    "TAIL_ARRAYS_FILE",
    "TAIL_FILE",
    "TRAIN_FIELDS_SET_BY_SWEEP",
    "TRAJECTORY_FILE",
    "LearnerTrainer",
    "Trainer",
    "build_train_config",
    "cached_cell_dataset",
    "cell_outputs",
    "cell_row",
    "cell_stack_key",
    "cell_status",
    "check_cell_file",
    "dataset_worst_return",
    "evaluate_idle",
    "execute_cell",
    "execute_group",
    "idle_actions",
    "is_complete",
    "is_finished",
    "learner_classes",
    "learner_field_names",
    "missing_extras",
    "out_of",
    "record_failure",
    "record_tail",
    "record_trajectory",
    "run_dir_of",
    "try_lock",
    "validate_for_collector",
    "validate_for_learner",
    "write_evaluation",
    "write_tail",
]
