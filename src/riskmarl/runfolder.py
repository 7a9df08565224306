"""The run folder of one training run: what :func:`riskmarl.training.train` writes, reads and resumes.

::

    RUN_DIR/
      config.json            {"format": "riskmarl-run", "train": TrainConfig, the dataset's checksum, ...}
      metrics.csv            one row per epoch (metrics_columns: those the env reports), rewritten every epoch
      checkpoints/last.pt    the state after the last finished epoch (the resume point)
      checkpoints/best.pt    the state after the best epoch
      policy.pt              the last epoch's greedy policy (riskmarl.policy)
      summary.json           the final and best rows, totals
      diagnostics.json       the value diagnostics of the final learner on its data (riskmarl.value_checks)
      tensorboard/           TensorBoard events (if tensorboard is installed and enabled)

:class:`RunFolder` owns these paths: the checks of a folder before a run starts in it
(:meth:`RunFolder.check`: a new or empty folder, a run to resume, a run to overwrite; it changes
nothing), the start (:meth:`RunFolder.start`: clearing riskmarl's own files on overwrite, removing
the temporaries of killed writers, ``config.json``), the resume point (:meth:`RunFolder.resume_point`:
a validated checkpoint of this very run), and per epoch the checkpoints, ``metrics.csv`` and the
TensorBoard events (:meth:`RunFolder.save_epoch`). Every file goes through :mod:`riskmarl.io`
(atomic writes; a full disk is a one-line :class:`~riskmarl.errors.StorageError` and leaves the
previous version of the file intact).

**What riskmarl may replace.** Only what it recognises as its own: ``config.json`` with
``"format": "riskmarl-run"``; in a folder with such a config, ``metrics.csv``, ``summary.json``, ``diagnostics.json``,
TensorBoard event files (``tensorboard/events.out.tfevents.*``), and the torch files whose
``format`` tag is riskmarl's (``policy.pt``: ``riskmarl-policy``; ``checkpoints/last.pt``,
``checkpoints/best.pt``: ``riskmarl-checkpoint``). A folder that holds anything else under one of
the run's names (a foreign ``config.json``, a ``checkpoints/`` without a riskmarl config, a
``checkpoints/`` or ``tensorboard/`` that is a symbolic link, ...) is refused, also with
``overwrite``; other files are never touched. Symbolic links are never followed for removal.

**Advice in refusals.** A refusal names what would resolve it in the caller's own terms
(:class:`RefusalOptions`): a Python caller of :func:`riskmarl.training.train` reads ``resume=True``
/ ``overwrite=True`` / ``another out_dir`` (:data:`PYTHON_OPTIONS`, the default), ``riskmarl
train`` its flags ``--resume`` / ``--overwrite`` / ``another --out`` (:data:`CLI_OPTIONS`, passed
with ``RunFolder(..., options=CLI_OPTIONS)`` or, around a call of ``train``, with
:func:`refusals_name`).

:func:`load_checkpoint` validates what it loads (types, the epoch against the history and the
run's epochs), so a tampered checkpoint is a one-line :class:`~riskmarl.errors.CheckpointError`.
The RNG states of a run (:func:`rng_states`, :func:`restore_rng_states`) are part of a checkpoint.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from riskmarl.errors import CheckpointError, ConfigError, StorageError
from riskmarl.evaluate import METRIC_KEYS
from riskmarl.io import (
    atomic_torch_save,
    atomic_write_bytes,
    atomic_write_json,
    is_temporary,
    remove_stale_temporaries,
    torch_bytes,
    write_metrics_csv,
)
from riskmarl.policy import POLICY_FORMAT, load_tagged, read_format_tag

CHECKPOINT_FORMAT = "riskmarl-checkpoint"
CHECKPOINT_VERSION = 1
RUN_FORMAT = "riskmarl-run"
RUN_VERSION = 1

#: Columns of ``metrics.csv``, in order.
LOSS_KEYS = ("loss", "td_loss", "cql_loss")
TIMING_KEYS = ("train_s", "eval_s")
#: The value diagnostics after every epoch (:class:`riskmarl.value_checks.EpochProbe`), the last
#: columns; rows written before them (an older checkpoint's history) have them as NaN.
DIAGNOSTIC_KEYS = ("value_ratio", "value_corr", "bellman_iters")
#: The columns a history row may hold, in order (the test metrics only those the env reports).
ROW_KEYS = ("epoch", *LOSS_KEYS, *METRIC_KEYS, *TIMING_KEYS)
METRICS_COLUMNS = (*ROW_KEYS, *DIAGNOSTIC_KEYS)
#: The columns every row has; the other test metrics are the env's (violations only where it has a key).
REQUIRED_COLUMNS = ("epoch", *LOSS_KEYS, "return_avg", "return_cvar", *TIMING_KEYS)


def metrics_columns(history: Sequence[dict[str, Any]]) -> tuple[str, ...]:
    """The ``metrics.csv`` columns of ``history``: the :data:`ROW_KEYS` that its first row has (all
    of them before the first epoch), then the :data:`DIAGNOSTIC_KEYS` (NaN in rows without them)."""
    if not history:
        return METRICS_COLUMNS
    return tuple(c for c in ROW_KEYS if c in history[0]) + DIAGNOSTIC_KEYS

#: The names of a run folder.
CONFIG_FILE, METRICS_FILE, SUMMARY_FILE, POLICY_FILE = "config.json", "metrics.csv", "summary.json", "policy.pt"
#: The value diagnostics of the final learner on its data (:func:`riskmarl.value_checks.write_final_checks`).
DIAGNOSTICS_FILE = "diagnostics.json"
CHECKPOINTS_DIR, TENSORBOARD_DIR = "checkpoints", "tensorboard"
LAST_FILE, BEST_FILE = "last.pt", "best.pt"
RUN_FILES = (CONFIG_FILE, METRICS_FILE, SUMMARY_FILE, POLICY_FILE, DIAGNOSTICS_FILE)
RUN_DIRS = (CHECKPOINTS_DIR, TENSORBOARD_DIR)
#: Files riskmarl's sweeps keep beside a run in its folder (:mod:`riskmarl.experiments.cell`): a
#: folder holding only these (and no run yet) is a sweep cell about to train, not the user's folder.
COMPANION_FILES = frozenset(
    {"cell.json", "cell_status.json", "error.txt", "trajectory.npz", "tail.json", "tail.npz", "frontier.csv"}
)
TENSORBOARD_EVENTS = "events.out.tfevents."

#: TrainConfig fields that may differ when a run is resumed.
RESUMABLE_CHANGES = ("epochs", "tensorboard", "dataset", "device")

#: Keys of every checkpoint, in the order they are written.
CHECKPOINT_KEYS = ("epoch", "config", "dataset_sha256", "env_config", "net", "learner", "rng", "history", "best")


# ---------------------------------------------------------------------------------- advice in refusals
@dataclass(frozen=True)
class RefusalOptions:
    """How the refusals of a :class:`RunFolder` name the options that resolve them."""

    resume: str
    """Continue the run in the folder."""
    overwrite: str
    """Replace the run in the folder."""
    another_out: str
    """Use another folder."""


#: The keywords of :func:`riskmarl.training.train` (the default).
PYTHON_OPTIONS = RefusalOptions("resume=True", "overwrite=True", "another out_dir")
#: The flags of ``riskmarl train``.
CLI_OPTIONS = RefusalOptions("--resume", "--overwrite", "another --out")

_OPTIONS: ContextVar[RefusalOptions] = ContextVar("riskmarl_refusal_options", default=PYTHON_OPTIONS)


@contextmanager
def refusals_name(options: RefusalOptions) -> Iterator[None]:
    """Within: a :class:`RunFolder` made without ``options`` names these (e.g. ``riskmarl train``
    wraps its call of :func:`riskmarl.training.train` in ``refusals_name(CLI_OPTIONS)``)."""
    token = _OPTIONS.set(options)
    try:
        yield
    finally:
        _OPTIONS.reset(token)


# ---------------------------------------------------------------------------------- RNG states
def rng_states(shuffle: np.random.Generator) -> dict[str, Any]:
    """The shuffling generator's state and the global torch / numpy / python RNG states."""
    name, keys, pos, has_gauss, cached = np.random.get_state(legacy=True)  # type: ignore[misc]
    return {
        "shuffle": shuffle.bit_generator.state,
        "torch": torch.get_rng_state(),
        "numpy": [name, [int(k) for k in keys], int(pos), int(has_gauss), float(cached)],
        "python": random.getstate(),
    }


def restore_rng_states(states: dict[str, Any], shuffle: np.random.Generator) -> None:
    """Set ``shuffle`` and the global RNGs to what :func:`rng_states` recorded."""
    shuffle.bit_generator.state = states["shuffle"]
    torch.set_rng_state(states["torch"])
    name, keys, pos, has_gauss, cached = states["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
    version, internal, gauss = states["python"]
    random.setstate((version, tuple(internal), gauss))


def seed_global_rngs(seed: int) -> None:
    """Seed the global torch / numpy / python RNGs (recorded in checkpoints, restored on resume)."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


# ---------------------------------------------------------------------------------- checkpoints
def _short(value: Any) -> str:
    text = repr(value) if not isinstance(value, dict | list | tuple) else f"{type(value).__name__} of {len(value)}"
    return text if len(text) <= 60 else text[:57] + "..."


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_row(path: Any, name: str, row: Any, epoch: int | None, last: int) -> None:
    if not isinstance(row, dict):
        raise CheckpointError(f"{path}: {name}: expected a metrics row, found {_short(row)}")
    missing = [k for k in REQUIRED_COLUMNS if k not in row]
    if missing:
        raise CheckpointError(f"{path}: {name}: expected a metrics row, found one without {', '.join(missing)}")
    bad = next((k for k in ROW_KEYS if k in row and not _is_number(row[k])), None)
    if bad is not None:
        raise CheckpointError(f"{path}: {name}.{bad}: expected a number, found {_short(row[bad])}")
    found = row["epoch"]
    if not _is_int(found) or (found != epoch if epoch is not None else not 1 <= found <= last):
        want = f"epoch {epoch}" if epoch is not None else f"an epoch in [1, {last}]"
        raise CheckpointError(f"{path}: {name}.epoch: expected {want}, found {_short(found)}")


def check_checkpoint(blob: dict[str, Any], path: Any) -> None:
    """Raise :class:`CheckpointError` (one line) unless ``blob`` is a consistent checkpoint.

    Checked: every key present, the nested parts of the right types, ``epoch`` an integer in
    ``[1, config.epochs]`` equal to the length of ``history``, every history row a metrics row of
    its epoch, ``best`` none or one of those rows.
    """
    missing = [k for k in CHECKPOINT_KEYS if k not in blob]
    if missing:
        raise CheckpointError(f"{path}: inconsistent checkpoint (missing {', '.join(missing)})")
    for key in ("config", "env_config", "net", "learner", "rng"):
        if not isinstance(blob[key], dict):
            raise CheckpointError(f"{path}: {key}: expected a dict, found {_short(blob[key])}")
    if not isinstance(blob["dataset_sha256"], str):
        raise CheckpointError(f"{path}: dataset_sha256: expected a checksum, found {_short(blob['dataset_sha256'])}")
    epochs = blob["config"].get("epochs")
    if not _is_int(epochs) or epochs < 1:
        raise CheckpointError(f"{path}: config.epochs: expected an integer >= 1, found {_short(epochs)}")
    epoch = blob["epoch"]
    if not _is_int(epoch) or not 1 <= epoch <= epochs:
        raise CheckpointError(
            f"{path}: epoch: expected an integer in [1, {epochs}] (the run's epochs), found {_short(epoch)}"
        )
    history = blob["history"]
    if not isinstance(history, list) or len(history) != epoch:
        found = f"a list of {len(history)}" if isinstance(history, list) else _short(history)
        raise CheckpointError(f"{path}: history: expected a list of {epoch} rows (one per epoch), found {found}")
    for i, row in enumerate(history):
        _check_row(path, f"history[{i}]", row, i + 1, epoch)
    if blob["best"] is not None:
        _check_row(path, "best", blob["best"], None, epoch)
    for key, parts in (
        ("learner", ("model", "target", "optimizer", "updates")),
        ("rng", ("shuffle", "torch", "numpy", "python")),
    ):
        lacking = [p for p in parts if p not in blob[key]]
        if lacking:
            raise CheckpointError(f"{path}: {key}: expected {', '.join(parts)}, found no {', '.join(lacking)}")
    if not _is_int(blob["learner"]["updates"]) or blob["learner"]["updates"] < 0:
        raise CheckpointError(
            f"{path}: learner.updates: expected an integer >= 0, found {_short(blob['learner']['updates'])}"
        )


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load and validate a checkpoint written by :func:`riskmarl.training.train`.

    ``torch.load(weights_only=True)``, no fallback; a missing, truncated, foreign or inconsistent
    file (:func:`check_checkpoint`) raises :class:`CheckpointError`.
    """
    blob = load_tagged(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "checkpoint")
    check_checkpoint(blob, path)
    return blob


def _has_format(path: Path, fmt: str) -> bool:
    """Whether ``path`` is a torch file tagged ``{"format": fmt}`` (:func:`riskmarl.policy.read_format_tag`)."""
    try:
        return read_format_tag(path) == fmt
    except CheckpointError:  # missing or not a torch file of ours
        return False


def _differences(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, prefix + key + ".")
        elif a != b:
            out.append(f"{prefix}{key}: {a!r} in the folder, {b!r} given")
    return out


def _same_run(config: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in config.items() if k not in RESUMABLE_CHANGES}


# ---------------------------------------------------------------------------------- loggers
class CsvLogger:
    """``metrics.csv``: rewritten from the whole history after every epoch (atomic, exact floats)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def write(self, history: Sequence[dict[str, Any]]) -> None:
        columns = metrics_columns(history)
        nan = dict.fromkeys(DIAGNOSTIC_KEYS, float("nan"))  # absent from rows written before them
        rows = (row if DIAGNOSTIC_KEYS[0] in row else nan | row for row in history)
        write_metrics_csv(self.path, columns, rows)


class TensorBoardLogger:
    """TensorBoard scalars ``loss/*``, ``test/*``, ``time/*`` per epoch; nothing if tensorboard is missing."""

    def __init__(self, log_dir: Path, purge_step: int | None) -> None:
        try:
            # lazy: optional dependency (the tensorboard extra)
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is an optional dependency
            self.writer = None
        else:
            self.writer = SummaryWriter(log_dir=str(log_dir), purge_step=purge_step)

    def log(self, row: dict[str, Any]) -> None:
        if self.writer is None:
            return
        for key in (k for k in (*LOSS_KEYS, *METRIC_KEYS, *TIMING_KEYS) if k in row):
            group = "loss" if key in LOSS_KEYS else "time" if key in TIMING_KEYS else "test"
            self.writer.add_scalar(f"{group}/{key}", row[key], row["epoch"])

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


# ---------------------------------------------------------------------------------- the folder
class RunFolder:
    """The files of one run in ``path`` (see the module docstring)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        normalise: Callable[[str, dict[str, Any]], dict[str, Any]] | None = None,
        options: RefusalOptions | None = None,
    ) -> None:
        """``normalise(kind, d)``: a stored ``"config"`` or ``"net"`` dict with the fields a later
        version added filled in by their defaults, so that a run written before them still resumes
        (the learner passes one; without it the dicts are compared as stored). ``options``: how
        refusals name resume, overwrite and another folder (None: those of :func:`refusals_name`,
        by default :data:`PYTHON_OPTIONS`)."""
        self.path = Path(path)
        self.options = options or _OPTIONS.get()
        self._normalise = normalise or (lambda kind, d: d)
        self.config_path = self.path / CONFIG_FILE
        self.summary_path = self.path / SUMMARY_FILE
        self.policy_path = self.path / POLICY_FILE
        self.checkpoints = self.path / CHECKPOINTS_DIR
        self.last_path = self.checkpoints / LAST_FILE
        self.best_path = self.checkpoints / BEST_FILE
        self.tensorboard_dir = self.path / TENSORBOARD_DIR
        self.metrics = CsvLogger(self.path / METRICS_FILE)
        self._tensorboard: TensorBoardLogger | None = None
        self._header: dict[str, Any] = {}

    # ------------------------------------------------------------------ checks (change nothing)
    def check(self, config: dict[str, Any], resume: bool, overwrite: bool) -> dict[str, Any] | None:
        """Check the folder for a run of ``config`` (``TrainConfig.to_dict()``); changes nothing.

        Returns the folder's ``config.json`` when it holds this run and ``resume`` is given (the run
        to continue), else None (a new run). Raises :class:`ConfigError` for a file or a dangling
        link, a non-empty folder that is not a riskmarl run, a run without ``resume`` /
        ``overwrite``, another run's config with ``resume``, and, with ``overwrite``, a file under
        one of the run's names that riskmarl did not write.
        """
        out, opt = self.path, self.options
        if resume and overwrite:
            raise ConfigError("resume and overwrite: both given; allowed: at most one of them")
        if out.is_symlink() and not out.exists():
            raise ConfigError(
                f"out: {out} is a dangling symbolic link (to {os.readlink(out)}); "
                "allowed: a folder (new or holding this run)"
            )
        if out.exists() and not out.is_dir():
            raise ConfigError(f"out: {out} is a file; allowed: a folder (new or holding this run)")
        if not out.exists():
            return None
        try:
            names = {name for name in os.listdir(out) if not is_temporary(name)}
        except OSError as exc:
            raise ConfigError(
                f"out: {out} could not be read ({exc.strerror or exc}); allowed: a readable folder"
            ) from None
        if not names - COMPANION_FILES:
            return None
        existing = self._run_config()
        if existing is None:
            held = sorted(names & {*RUN_FILES, *RUN_DIRS})
            if held:
                why = (
                    "its config.json is not a riskmarl run config"
                    if CONFIG_FILE in held
                    else f"it holds {', '.join(held)} but no riskmarl config.json"
                )
                raise ConfigError(
                    f"out: {out} is not a riskmarl run folder ({why}); riskmarl replaces only files it wrote; "
                    f"allowed: a new or empty folder, or {opt.another_out}"
                )
            # also with overwrite: the folder is the user's, and a run is never written among their files
            raise ConfigError(
                f"out: {out} is not empty and holds no riskmarl run"
                + (" (overwrite replaces only a run)" if overwrite else "")
                + f"; allowed: a new or empty folder, or {opt.another_out}"
            )
        old = existing["train"]
        if overwrite:
            self._owned_files()  # refuses what riskmarl did not write
            return None
        if not resume:
            raise ConfigError(
                f"out: {out} already holds a run (algo {old.get('algo')!r}, seed {old.get('seed')!r}); "
                f"allowed: {opt.resume} to continue it, {opt.overwrite} to replace it, or {opt.another_out}"
            )
        diffs = _differences(_same_run(self._normalise("config", old)), _same_run(config))
        if diffs:
            raise ConfigError(
                f"out: {out} holds a different run ({diffs[0]}"
                + (f", and {len(diffs) - 1} more" if len(diffs) > 1 else "")
                + f"); allowed: the same config with {opt.resume}, {opt.overwrite} to replace it, "
                f"or {opt.another_out}"
            )
        for name in RUN_DIRS:
            sub = out / name
            if (sub.exists() or sub.is_symlink()) and not sub.is_dir():
                raise ConfigError(f"out: {sub} is not a folder; allowed: the run's {name}/ folder (or none)")
        return existing

    def check_dataset(self, existing: dict[str, Any] | None, sha: str, source: str) -> None:
        """A run is resumed only on the dataset it was trained on (by checksum)."""
        if existing is not None and existing.get("dataset_sha256") != sha:
            raise ConfigError(
                f"dataset: {source} has checksum {sha[:12]}..., the run in {self.path} was trained on "
                f"{str(existing.get('dataset_sha256'))[:12]}...; allowed: the run's dataset, "
                f"or {self.options.overwrite}"
            )

    def _run_config(self) -> dict[str, Any] | None:
        """The folder's ``config.json`` if it is a riskmarl run config, else None."""
        try:
            info = json.loads(self.config_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(info, dict) or info.get("format") != RUN_FORMAT or not isinstance(info.get("train"), dict):
            return None
        return info

    def _owned_files(self) -> list[Path]:
        """What riskmarl wrote in this run folder (to remove on overwrite); a foreign file under one
        of the run's names raises :class:`ConfigError`. Other files are not listed (and kept)."""

        def refuse(name: str, why: str) -> ConfigError:
            return ConfigError(
                f"out: {self.path / name} {why}; riskmarl replaces only files it wrote; "
                f"allowed: move or delete it yourself, or {self.options.another_out}"
            )

        owned: list[Path] = []
        for name in (METRICS_FILE, SUMMARY_FILE, POLICY_FILE, DIAGNOSTICS_FILE):
            path = self.path / name
            if path.is_symlink():
                owned.append(path)  # the link goes, never its target
            elif path.exists():
                if not path.is_file():
                    raise refuse(name, "is not a file")
                if name == POLICY_FILE and not _has_format(path, POLICY_FORMAT):
                    raise refuse(name, f"is not a riskmarl policy file (no format tag {POLICY_FORMAT!r})")
                owned.append(path)
        for name in RUN_DIRS:
            folder = self.path / name
            if folder.is_symlink():
                raise refuse(name, "is a symbolic link (riskmarl never follows it to remove files)")
            if not folder.exists():
                continue
            if not folder.is_dir():
                raise refuse(name, "is not a folder")
            for entry in sorted(folder.iterdir()):
                if is_temporary(entry.name):  # removed with the stale temporaries
                    continue
                if name == CHECKPOINTS_DIR and entry.name in (LAST_FILE, BEST_FILE):
                    if entry.is_symlink() or not entry.is_file() or not _has_format(entry, CHECKPOINT_FORMAT):
                        why = f"is not a riskmarl checkpoint (no format tag {CHECKPOINT_FORMAT!r})"
                        raise refuse(f"{name}/{entry.name}", why)
                    owned.append(entry)
                elif name == TENSORBOARD_DIR and entry.name.startswith(TENSORBOARD_EVENTS) and entry.is_file():
                    owned.append(entry)
        return [*owned, self.config_path]  # config.json last: a clear cut short still leaves a run

    # ------------------------------------------------------------------ start and resume
    def resume_point(self, config: dict[str, Any], sha: str, net: dict[str, Any]) -> dict[str, Any] | None:
        """``checkpoints/last.pt`` validated and checked to belong to this run, or None if there is none."""
        if not self.last_path.exists():
            return None
        blob = load_checkpoint(self.last_path)
        same_net = self._normalise("net", blob["net"]) == net
        same_config = _same_run(self._normalise("config", blob["config"])) == _same_run(config)
        if blob["dataset_sha256"] != sha or not same_net or not same_config:
            raise CheckpointError(
                f"{self.last_path}: the checkpoint does not belong to this run (its config, dataset or network differ)"
            )
        if blob["epoch"] > config["epochs"]:
            raise ConfigError(
                f"epochs: {config['epochs']} is fewer than the {blob['epoch']} epochs the run in {self.path} has done; "
                f"allowed: at least {blob['epoch']} with {self.options.resume}, or {self.options.overwrite}"
            )
        return blob

    def start(self, info: dict[str, Any], overwrite: bool, history: Sequence[dict[str, Any]] = ()) -> None:
        """Begin (or continue) the run: on ``overwrite`` remove riskmarl's own files of the previous
        run, create the folder, remove stale temporaries of killed writers, write ``config.json``
        (``info``) and, when continuing, ``metrics.csv`` from ``history``."""
        if overwrite and self._run_config() is not None:
            for path in self._owned_files():
                path.unlink(missing_ok=True)
            for name in RUN_DIRS:
                with contextlib.suppress(OSError):  # only an empty folder goes: other files in it stay
                    (self.path / name).rmdir()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(f"{self.path}: could not be created ({exc.strerror or exc})") from None
        remove_stale_temporaries(self.path)
        remove_stale_temporaries(self.checkpoints)
        self._header = {
            "config": info["train"],
            "dataset_sha256": info["dataset_sha256"],
            # a UAV scenario's EnvConfig; a PettingZoo env's spec goes under "env" (env_config empty)
            "env_config": info.get("env_config", {}),
            **({"env": info["env"]} if "env" in info else {}),
            "net": info["net"],
        }
        atomic_write_json(self.config_path, info, sort_keys=False)
        if history:
            self.metrics.write(history)

    # ------------------------------------------------------------------ epochs
    @contextmanager
    def logging(self, tensorboard: bool, start: int) -> Iterator[None]:
        """Within: :meth:`save_epoch` also writes TensorBoard events (if ``tensorboard``), dropping
        any events after epoch ``start`` that a killed run left."""
        purge = start + 1 if start else None
        self._tensorboard = TensorBoardLogger(self.tensorboard_dir, purge) if tensorboard else None
        try:
            yield
        finally:
            if self._tensorboard is not None:
                self._tensorboard.close()
            self._tensorboard = None

    def save_epoch(
        self,
        history: list[dict[str, Any]],
        best: dict[str, Any] | None,
        is_best: bool,
        learner_state: dict[str, Any],
        rng: dict[str, Any],
    ) -> None:
        """After an epoch: ``best.pt`` (if it is the best), ``last.pt``, ``metrics.csv``, TensorBoard.

        ``best.pt`` comes before ``last.pt``: a kill in between redoes this epoch and rewrites both.
        ``metrics.csv`` comes after ``last.pt``; a resume rewrites it from the checkpoint's history.
        """
        row = history[-1]
        blob = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "epoch": row["epoch"],
            **self._header,
            "learner": learner_state,
            "rng": rng,
            "history": history,
            "best": best,
        }
        if is_best:  # serialised once, written twice (two files: changing one never changes the other)
            data = torch_bytes(blob)
            atomic_write_bytes(self.best_path, data)
            atomic_write_bytes(self.last_path, data)
        else:
            atomic_torch_save(blob, self.last_path)
        self.metrics.write(history)
        if self._tensorboard is not None:
            self._tensorboard.log(row)

    def write_summary(self, summary: dict[str, Any]) -> None:
        atomic_write_json(self.summary_path, summary, sort_keys=False)


__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "CLI_OPTIONS",
    "DIAGNOSTICS_FILE",
    "DIAGNOSTIC_KEYS",
    "METRICS_COLUMNS",
    "PYTHON_OPTIONS",
    "REQUIRED_COLUMNS",
    "RESUMABLE_CHANGES",
    "RUN_FORMAT",
    "CsvLogger",
    "RefusalOptions",
    "RunFolder",
    "TensorBoardLogger",
    "check_checkpoint",
    "load_checkpoint",
    "metrics_columns",
    "refusals_name",
    "restore_rng_states",
    "rng_states",
    "seed_global_rngs",
]
