"""The training loop: one run of the offline learner on one dataset, and its run folder.

:func:`train` runs a whole experiment (a :class:`TrainConfig`) with the learner of
:mod:`riskmarl.learner`: an epoch is one pass over the shuffled dataset (mini-batches
of ``batch_size``, the last one smaller), followed by a greedy evaluation on ``eval_episodes`` fixed
test episodes (:mod:`riskmarl.evaluate`). Its files (config.json, metrics.csv, checkpoints/,
policy.pt, summary.json, diagnostics.json, tensorboard/), the checks of the out folder, checkpoints and resuming are
:class:`riskmarl.runfolder.RunFolder`'s (``docs/training.md``). ``train(..., resume=True)``
continues from ``checkpoints/last.pt`` and ends with the same ``metrics.csv`` as an uninterrupted
run (timing columns aside). This module re-exports the run folder's format names
(``CHECKPOINT_FORMAT``, ``CHECKPOINT_VERSION``, ``METRICS_COLUMNS``) and ``load_checkpoint``.

The dataset is validated by :mod:`riskmarl.data` (:func:`validated_dataset`); the learner only
converts its arrays to tensors (:func:`riskmarl.learner.transitions_from`).

**Divergence.** A non-finite epoch loss stops the run (:class:`~riskmarl.errors.ConfigError`).
An epoch loss above :data:`DIVERGENCE_FACTOR` (1000) times the *initial loss* (the mean loss of
the freshly initialised networks, before any update, over
:data:`~riskmarl.learner.INITIAL_LOSS_TRANSITIONS` (1,024) transitions spread evenly over the
dataset) emits one :class:`DivergenceWarning` per call of :func:`train`: the training is diverging
(usually: the learning rate is too large).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import torch

from riskmarl import __version__
from riskmarl.algos import LearnerConfig, get_algorithm
from riskmarl.envs.config import EnvConfig
from riskmarl.envs.meta import env_meta
from riskmarl.errors import CheckpointError, ConfigError, DatasetError
from riskmarl.evaluate import METRIC_KEYS, TEST_SEED, GreedyActor, evaluate_policy, torch_threads
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.locks import exclusive
from riskmarl.nets import NetSpec, make_net
from riskmarl.policy import QPolicy, observation_box, stored_env
from riskmarl.protocols import PROTOCOLS
from riskmarl.runfolder import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    DIAGNOSTICS_FILE,
    METRICS_COLUMNS,
    RUN_FORMAT,
    RUN_VERSION,
    RunFolder,
    load_checkpoint,
    restore_rng_states,
    rng_states,
    seed_global_rngs,
)
from riskmarl.validation import check_int, check_seed, replace_config
from riskmarl.value_checks import EpochProbe, write_final_checks

if TYPE_CHECKING:
    from riskmarl.data.dataset import OfflineDataset
    from riskmarl.envs.pz import PZEnvSpec


#: An epoch loss above this many times the initial loss emits a :class:`DivergenceWarning`.
DIVERGENCE_FACTOR = 1000.0


class DivergenceWarning(RuntimeWarning):
    """The training loss grew by orders of magnitude (see :data:`DIVERGENCE_FACTOR`)."""


# ---------------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class TrainConfig:
    """One training run: the algorithm, the dataset, the schedule, evaluation. Frozen and validated."""

    algo: str
    """Name of the algorithm preset the learner config started from (recorded; nothing branches on it)."""

    dataset: str
    """Path of the offline dataset file (riskmarl.data format); its checksum is recorded in the run."""

    learner: LearnerConfig
    """The resolved learner hyperparameters (the preset with any overrides)."""

    epochs: int = 150
    """Number of epochs K; an epoch is one pass over the shuffled dataset (Table II: 150)."""

    seed: int = 0
    """Seed of the network initialisation and of the mini-batch shuffling."""

    eval_episodes: int = 100
    """Greedy test episodes after every epoch, run as one batch (the paper: 100)."""

    eval_seed: int = TEST_SEED
    """Environment seed of test episode 0 (episode b uses eval_seed + b); fixed so that every epoch,
    run and algorithm meets the same test episodes."""

    select_by: Literal["return_avg", "return_cvar"] = "return_avg"
    """Test metric that picks checkpoints/best.pt (higher is better)."""

    threads: int = 1
    """torch intra-op threads during the run (results are reproducible for a fixed value); 0 = torch's default."""

    tensorboard: bool = True
    """Also write TensorBoard events to RUN_DIR/tensorboard when tensorboard is installed."""

    device: str = "cpu"
    """Where the networks train and act: cpu, cuda (cuda:N) or auto (cuda when torch sees a GPU,
    else cpu). The environment and the datasets stay numpy on the CPU; batches and observations
    move to the device, actions come back. Results are reproducible per device, not across
    devices; a run may be resumed on another device."""

    violation_info: str | None = None
    """PettingZoo datasets: the info key whose truth for any agent counts a step as a violation
    (``violations_pct``, :mod:`riskmarl.evaluate`); None: no violation rate (no such column in
    metrics.csv). Refused on UAV datasets, whose violations are the risk region's."""

    protocol: Literal["paper", "converged"] = "paper"
    """The training protocol the run's learner fields and epochs were set by
    (:mod:`riskmarl.protocols`, docs/protocols.md): paper (every preset and reproduction: the
    preset as it is), or converged (beyond the paper: rewards scaled in the loss, hard target
    copies, more gradient steps; fields and epochs the user sets win)."""

    def __post_init__(self) -> None:
        if isinstance(self.learner, dict):
            object.__setattr__(self, "learner", LearnerConfig.from_dict(self.learner))
        if not isinstance(self.learner, LearnerConfig):
            raise ConfigError(f"learner: {type(self.learner).__name__} is not a LearnerConfig")
        if not isinstance(self.algo, str) or not self.algo:
            raise ConfigError(f"algo: {self.algo!r} is not a name")
        if isinstance(self.dataset, os.PathLike):
            object.__setattr__(self, "dataset", os.fspath(self.dataset))
        if not isinstance(self.dataset, str):
            raise ConfigError(f"dataset: {self.dataset!r} is not a path")
        check_int("epochs", self.epochs, 1)
        check_seed("seed", self.seed)
        check_int("eval_episodes", self.eval_episodes, 1)
        check_seed("eval_seed", self.eval_seed, self.eval_episodes)
        check_int("threads", self.threads, 0)
        if self.select_by not in ("return_avg", "return_cvar"):
            raise ConfigError(f"select_by: {self.select_by!r} is not allowed; allowed: return_avg, return_cvar")
        if not isinstance(self.tensorboard, bool):
            raise ConfigError(f"tensorboard: {self.tensorboard!r} is not a boolean")
        check_device_name(self.device)
        if self.protocol not in PROTOCOLS:
            raise ConfigError(f"protocol: {self.protocol!r} is not allowed; allowed: {', '.join(PROTOCOLS)}")
        if self.violation_info is not None and (not isinstance(self.violation_info, str) or not self.violation_info):
            raise ConfigError(
                f"violation_info: {self.violation_info!r} is not an info key; allowed: a non-empty string"
            )

    def to_dict(self) -> dict[str, Any]:
        """The fields as JSON values; ``protocol`` is left out when it is the paper's, so that the
        config files of paper runs are what they always were."""
        out = dataclasses.asdict(self)
        out["learner"] = self.learner.to_dict()
        if out["protocol"] == "paper":
            del out["protocol"]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        d = dict(data)
        missing = [k for k in ("algo", "dataset", "learner") if k not in d]
        if missing:
            raise ConfigError(f"TrainConfig: missing field(s) {', '.join(missing)}")
        base = cls(algo=d.pop("algo"), dataset=d.pop("dataset"), learner=LearnerConfig.from_dict(d.pop("learner")))
        return replace_config(base, **d)  # type: ignore[no-any-return]

    def replace(self, **overrides: Any) -> TrainConfig:
        return replace_config(self, **overrides)  # type: ignore[no-any-return]


def train_config(
    algo: str,
    dataset: str | os.PathLike[str],
    *,
    epochs: int = 150,
    seed: int = 0,
    eval_episodes: int = 100,
    eval_seed: int = TEST_SEED,
    select_by: Literal["return_avg", "return_cvar"] = "return_avg",
    threads: int = 1,
    tensorboard: bool = True,
    device: str = "cpu",
    protocol: Literal["paper", "converged"] = "paper",
    **learner_overrides: Any,
) -> TrainConfig:
    """A :class:`TrainConfig` from a preset name, with learner fields overridden by keyword."""
    base = get_algorithm(algo)
    learner = base.config.replace(**learner_overrides) if learner_overrides else base.config
    return TrainConfig(
        algo=base.name,
        dataset=os.fspath(dataset),
        learner=learner,
        epochs=epochs,
        seed=seed,
        eval_episodes=eval_episodes,
        eval_seed=eval_seed,
        select_by=select_by,
        threads=threads,
        tensorboard=tensorboard,
        device=device,
        protocol=protocol,
    )


def check_device_name(name: Any) -> None:
    """``name`` must be ``cpu``, ``auto``, ``cuda`` or ``cuda:N``; ConfigError otherwise."""
    if not isinstance(name, str) or not (name in ("cpu", "auto", "cuda") or re.fullmatch(r"cuda:\d+", name)):
        raise ConfigError(f"device: {name!r} is not a device; allowed: cpu, cuda, cuda:N, auto")


def resolve_device(name: str) -> torch.device:
    """The torch device of a :attr:`TrainConfig.device` name: ``auto`` is ``cuda`` when
    ``torch.cuda.is_available()``, else ``cpu``; ``cuda`` without a GPU is a ConfigError."""
    check_device_name(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(
            f"device: {name!r}, but this torch sees no GPU (torch {torch.__version__}); allowed: cpu, auto"
        )
    return torch.device(name)


# ---------------------------------------------------------------------------------- data
def validated_dataset(dataset: OfflineDataset | None, source: str) -> OfflineDataset:
    """``dataset`` validated once (:func:`riskmarl.data.dataset.validate_dataset`), or the file
    ``source`` loaded (and so validated) with :func:`riskmarl.data.load_dataset`."""
    # lazy: import cost: h5py only when a dataset is read
    from riskmarl.data.dataset import OfflineDataset, load_dataset, validate_dataset

    if dataset is None:
        return load_dataset(source)
    if not isinstance(dataset, OfflineDataset):
        raise DatasetError(f"{source}: expected a riskmarl.data.OfflineDataset, found {type(dataset).__name__}")
    validate_dataset(dataset, source)
    return dataset


def dataset_rewards(source: str | os.PathLike[str]) -> np.ndarray:
    """The team rewards ``[T]`` of the dataset file ``source`` (loaded and validated): what a
    protocol's reward scale is computed from (:func:`riskmarl.protocols.resolve_protocol`)."""
    return np.asarray(validated_dataset(None, os.fspath(source)).rewards)


# ---------------------------------------------------------------------------------- checkpoints
def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())[:160]}"


def policy_from_checkpoint(path: str | os.PathLike[str]) -> QPolicy:
    """The greedy policy stored in a checkpoint (its online network); a bad file raises CheckpointError."""
    blob = load_checkpoint(path)
    try:
        net = make_net(NetSpec.from_dict(blob["net"]))
        net.load_state_dict(blob["learner"]["model"])
        env = stored_env(blob)
        config = TrainConfig.from_dict(blob["config"])
    except (KeyError, TypeError, RuntimeError, ValueError, ConfigError) as exc:
        raise CheckpointError(f"{path}: inconsistent checkpoint ({_one_line(exc)})") from None
    meta = {"algo": config.algo, "epoch": blob["epoch"], "seed": config.seed, "source": str(path)}
    c = config.learner
    box = blob["learner"].get("obs_box")
    obs_box = None if box is None else (box[0].numpy(), box[1].numpy())
    return QPolicy(
        net, env, c.risk_level, meta, risk=c.risk, n_acting_fractions=c.n_acting_fractions, obs_box=obs_box
    )


# ---------------------------------------------------------------------------------- training
def train(
    config: TrainConfig,
    out_dir: str | os.PathLike[str],
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    dataset: OfflineDataset | None = None,
) -> dict[str, Any]:
    """Train one algorithm on one dataset and write the run folder; returns the summary dict.

    ``dataset``: an already loaded dataset (validated here; ``config.dataset`` is then only
    recorded); otherwise the file ``config.dataset`` is loaded. The scenario of the evaluation
    episodes is the dataset's. ``resume`` continues the run in ``out_dir`` from its last checkpoint
    (or starts it if the folder is new); ``overwrite`` replaces riskmarl's files of the run in
    ``out_dir`` (:class:`~riskmarl.runfolder.RunFolder` says what is refused).
    """
    with run_folder_lock(out_dir):
        run = RunState(config, out_dir, resume=resume, overwrite=overwrite, dataset=dataset)
        with torch_threads(config.threads):
            run.start()
            with run.logging(), _progress_bar(config.epochs, len(run.history), config.algo, progress) as bar:
                while not run.finished:
                    t0 = time.perf_counter()
                    losses = run.learner.train_epoch(run.data, run.shuffle)
                    t1 = time.perf_counter()
                    run.check_loss(losses)
                    metrics = run.evaluate(run.learner.actor())
                    row = run.record(losses, metrics, t1 - t0, time.perf_counter() - t1)
                    bar.update(1)
                    viol = {"viol": f"{row['violations_pct']:.1f}%"} if "violations_pct" in row else {}
                    bar.set_postfix(loss=f"{row['loss']:.4g}", ret=f"{row['return_avg']:.4f}", **viol)
            return run.finish()


def run_folder_lock(out_dir: str | os.PathLike[str]) -> Any:
    """The exclusive lock of a run folder (:mod:`riskmarl.locks`), held while a run writes it: a
    second run started into the same folder is refused instead of mixing its files with the first's."""
    return exclusive(out_dir, f"out: {os.fspath(out_dir)!r}", "wait for that run to end, or another folder")


def metrics_row(metrics: dict[str, float]) -> dict[str, float]:
    """The test metrics of one epoch as ``metrics.csv`` columns: the keys of :data:`METRIC_KEYS` the
    env reports, in that order, then any others. What the env does not define is left out, not
    NaN: violations without a violation key, the UAV world's AoI and power off the UAV world."""
    return {key: metrics[key] for key in METRIC_KEYS if key in metrics} | metrics


class RunState:
    """One run of :func:`train` (or one of the stacked runs of :func:`riskmarl.stacked.train_stacked`):
    its folder, dataset, learner, shuffling stream, history and best row.

    Built in the order :func:`train` has always followed: the folder is checked, the dataset
    loaded and validated, then (in :meth:`start`, inside the run's thread setting) the learner is
    seeded and built, the initial loss measured, any checkpoint restored and the folder started.
    :meth:`record` appends one epoch's row and saves the epoch's files; :meth:`finish` writes
    ``policy.pt`` and ``summary.json``.
    """

    def __init__(
        self,
        config: TrainConfig,
        out_dir: str | os.PathLike[str],
        *,
        resume: bool = False,
        overwrite: bool = False,
        dataset: OfflineDataset | None = None,
    ) -> None:
        self.config = config
        self.overwrite = overwrite
        self.folder = RunFolder(out_dir, normalise=_normalised)
        self.existing = self.folder.check(config.to_dict(), resume=resume, overwrite=overwrite)
        dataset = validated_dataset(dataset, config.dataset)
        self.dataset = dataset
        self.spec = dataset.env_spec  # a PettingZoo env's spec, or None: a UAV scenario
        self.env: EnvConfig | PZEnvSpec = dataset.env_config if self.spec is None else self.spec
        if self.spec is None and config.violation_info is not None:
            raise ConfigError(
                f"violation_info: {config.violation_info!r} is for PettingZoo datasets; a UAV dataset's "
                "violations are the risk region's (leave it unset)"
            )
        self.sha = str(dataset.metadata["sha256"])
        self.folder.check_dataset(self.existing, self.sha, config.dataset)
        self.data = transitions_from(dataset)
        self.history: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self.warned = False

    def start(self) -> None:
        """Build and seed the learner, measure the initial loss, restore a checkpoint, start the folder."""
        config, spec = self.config, self.spec
        if spec is None:
            self.learner = OfflineLearner.for_env(config.learner, self.dataset.env_config, seed=config.seed)
        else:
            self.learner = OfflineLearner.for_spec(config.learner, spec, seed=config.seed)
        if config.learner.clip_observations:
            self.learner.obs_box = observation_box(self.dataset.observations, self.dataset.next_observations)
        self.device = resolve_device(config.device)
        if self.device.type != "cpu":  # the networks move; the env and the dataset stay numpy
            self.learner.to(self.device)
            self.data = self.data.to(self.device)
        self.shuffle = np.random.default_rng(config.seed)
        self.probe = EpochProbe(self.dataset, self.data, config.learner.gamma)  # metrics.csv's last columns
        self.initial_loss = self.learner.mean_loss(self.data)  # the reference of the divergence warning
        folder = self.folder
        spec_dict = self.learner.spec.to_dict()
        checkpoint = folder.resume_point(config.to_dict(), self.sha, spec_dict) if self.existing else None
        self.history, self.best = _resume(self.learner, self.shuffle, checkpoint, folder.last_path, config.seed)
        info = _run_info(config, self.sha, self.env, self.learner, len(self.data))
        folder.start(info, overwrite=self.overwrite, history=self.history)

    @property
    def finished(self) -> bool:
        return len(self.history) >= self.config.epochs

    @property
    def is_uav(self) -> bool:
        return self.spec is None

    def logging(self) -> Any:
        return self.folder.logging(self.config.tensorboard, start=len(self.history))

    def evaluate(self, actor: GreedyActor) -> dict[str, float]:
        """The test metrics of ``actor`` on the run's fixed test episodes (:func:`metrics_row`)."""
        config = self.config
        metrics = evaluate_policy(actor, self.env, config.eval_episodes, config.eval_seed, config.violation_info)
        return metrics_row(metrics)

    def check_loss(self, losses: dict[str, float]) -> None:
        """Stop on a non-finite epoch loss, warn once on a diverging one (:data:`DIVERGENCE_FACTOR`)."""
        self.warned = _check_loss(losses["loss"], len(self.history) + 1, self.initial_loss, self.warned)

    def record(
        self, losses: dict[str, float], metrics: dict[str, float], train_s: float, eval_s: float
    ) -> dict[str, Any]:
        """Append the next epoch's row, update the best one and save the epoch's files; the row."""
        epoch = len(self.history) + 1
        row = {"epoch": epoch, **losses, **metrics, "train_s": train_s, "eval_s": eval_s}
        row |= self.probe.columns(self.learner)  # reads the learner only: no other column changes
        self.history.append(row)
        select = self.config.select_by
        is_best = self.best is None or row[select] > self.best[select]
        self.best = dict(row) if is_best else self.best
        self.folder.save_epoch(self.history, self.best, is_best, self.learner.state_dict(), rng_states(self.shuffle))
        return row

    def finish(self) -> dict[str, Any]:
        """Write ``policy.pt`` and ``summary.json``; the summary."""
        config = self.config
        meta = {"algo": config.algo, "epoch": len(self.history), "dataset_sha256": self.sha, "seed": config.seed}
        self.learner.policy(self.env, meta).save(self.folder.policy_path)
        write_final_checks(self.folder.path / DIAGNOSTICS_FILE, self.learner, self.dataset, self.data)  # reads only
        summary = _summary(config, self.sha, self.history, self.best, self.folder.path)
        if self.spec is not None:  # returns in the env's own units; no AoI / power
            summary["env"] = self.spec.ref.text()

        units = env_meta(self.env)  # the returns' unit: "/ 1000" for the UAV world, none for other envs
        summary["return_unit"], summary["return_label"] = units.return_unit, units.return_label("return")
        summary["device"] = str(self.device)
        self.folder.write_summary(summary)
        return summary


def _normalised(kind: str, stored: dict[str, Any]) -> dict[str, Any]:
    """A stored config or network dict with later fields at their defaults (see :class:`RunFolder`);
    a dict that does not parse is returned as it is (the comparison then names the difference)."""
    try:
        if kind == "net":
            return NetSpec.from_dict(stored).to_dict()
        return TrainConfig.from_dict(stored).to_dict()
    except (ConfigError, KeyError, TypeError, ValueError):
        return stored


def _resume(
    learner: OfflineLearner, shuffle: np.random.Generator, checkpoint: dict[str, Any] | None, path: Path, seed: int
) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """Restore the learner and the RNGs from ``checkpoint`` (or seed the global RNGs for a new run);
    the history and the best row so far."""
    if checkpoint is None:
        seed_global_rngs(seed)
        return [], None
    try:
        learner.load_state_dict(checkpoint["learner"])
        restore_rng_states(checkpoint["rng"], shuffle)
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise CheckpointError(f"{path}: inconsistent checkpoint ({_one_line(exc)})") from None
    best = dict(checkpoint["best"]) if checkpoint["best"] else None
    return [dict(row) for row in checkpoint["history"]], best


def _check_loss(loss: float, epoch: int, initial: float, warned: bool) -> bool:
    """Stop on a non-finite loss; warn (once: returns whether warned) on a diverging one."""
    if not math.isfinite(loss):
        raise ConfigError(f"loss: became {loss} in epoch {epoch}; allowed: a finite loss (try a smaller lr)")
    if not warned and initial > 0 and loss > DIVERGENCE_FACTOR * initial:
        warnings.warn(
            f"loss: {loss:.4g} in epoch {epoch}, more than {DIVERGENCE_FACTOR:g} times the initial loss "
            f"{initial:.4g}: the training is diverging (try a smaller lr)",
            DivergenceWarning,
            stacklevel=4,
        )
        return True
    return warned


def _run_info(
    config: TrainConfig, sha: str, env: EnvConfig | PZEnvSpec, learner: OfflineLearner, n: int
) -> dict[str, Any]:
    """The content of ``config.json`` (``env_config`` for a UAV scenario, ``env`` for a PettingZoo env)."""
    from riskmarl.data.registry import dataset_source  # the name and the resolved path of the dataset

    algo = get_algorithm(config.algo)
    return {
        "format": RUN_FORMAT,
        "version": RUN_VERSION,
        "train": config.to_dict(),
        "algorithm": {"name": algo.name, "paper_name": algo.paper_name, "equations": algo.equations},
        "dataset_sha256": sha,
        "dataset_source": dataset_source(config.dataset),
        "dataset_transitions": n,
        **({"env_config": env.to_dict()} if isinstance(env, EnvConfig) else {"env": env.to_dict()}),
        "net": learner.spec.to_dict(),
        "package_version": __version__,
    }


def _summary(
    config: TrainConfig, sha: str, history: list[dict[str, Any]], best: dict[str, Any] | None, out: Path
) -> dict[str, Any]:
    """The content of ``summary.json`` (and the return value of :func:`train`)."""
    return {
        "algo": config.algo,
        "paper_name": get_algorithm(config.algo).paper_name,
        "seed": config.seed,
        "epochs": len(history),
        "dataset": config.dataset,
        "dataset_sha256": sha,
        "final": history[-1] if history else None,
        "best": best,
        "select_by": config.select_by,
        "train_s_total": float(sum(r["train_s"] for r in history)),
        "eval_s_total": float(sum(r["eval_s"] for r in history)),
        "out_dir": str(out),
    }


@contextmanager
def _progress_bar(total: int, start: int, desc: str, progress: bool) -> Iterator[Any]:
    """A tqdm bar over the epochs (only on a terminal)."""
    # lazy: import cost, only with a progress bar
    from tqdm.auto import tqdm

    bar = tqdm(
        total=total,
        initial=min(start, total),
        desc=desc,
        unit="epoch",
        disable=not progress or not sys.stderr.isatty(),
        dynamic_ncols=True,
    )
    try:
        yield bar
    finally:
        bar.close()


__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "DIVERGENCE_FACTOR",
    "METRICS_COLUMNS",
    "DivergenceWarning",
    "RunState",
    "TrainConfig",
    "check_device_name",
    "load_checkpoint",
    "policy_from_checkpoint",
    "resolve_device",
    "train",
    "train_config",
    "validated_dataset",
]
