"""The one offline learner of the paper's ten algorithms, and the training loop with its run folder.

:class:`OfflineLearner` holds every agent's network as one batched :class:`~riskmarl.nets.AgentMLP`
(agents are a tensor dimension), a target copy of it, and one Adam optimiser. One gradient step
per mini-batch updates every agent: the loss (:func:`riskmarl.losses.offline_loss`) is, in
independent mode, the sum of the per-agent losses, so that each agent's parameters receive
exactly its own gradient (Adam is element-wise, so one optimiser over the stacked parameters is
I independent optimisers; the fused kernel is used where available). Gradient norms are clipped
per agent; targets follow by soft updates (one ``torch._foreach_lerp_``).

:func:`train` runs a whole experiment: an epoch is one pass over the shuffled dataset (mini-batches
of ``batch_size``, the last one smaller), followed by a greedy evaluation on ``eval_episodes`` fixed
test episodes (:mod:`riskmarl.evaluate`). The run folder (``docs/training.md``)::

    config.json            the resolved TrainConfig, the dataset's checksum, the scenario, the net
    metrics.csv            one row per epoch (METRICS_COLUMNS)
    checkpoints/last.pt    the state after the last finished epoch (resume point)
    checkpoints/best.pt    the state after the best epoch (by TrainConfig.select_by)
    policy.pt              the last epoch's greedy policy (riskmarl.policy.load_policy)
    summary.json           the final and best rows, totals
    tensorboard/           TensorBoard events (if tensorboard is installed and enabled)

``train(..., resume=True)`` continues from ``checkpoints/last.pt`` (networks, targets, optimiser,
the shuffling generator, the global torch / numpy / python RNG states, the epoch and the metrics
so far) and ends with the same ``metrics.csv`` as an uninterrupted run (timing columns aside).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import io
import json
import math
import os
import random
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
import torch

from riskmarl import __version__
from riskmarl.algos import LearnerConfig, get_algorithm
from riskmarl.envs.config import EnvConfig
from riskmarl.errors import CheckpointError, ConfigError, DatasetError
from riskmarl.evaluate import METRIC_KEYS, TEST_SEED, GreedyActor, evaluate_policy
from riskmarl.io import atomic_torch_save
from riskmarl.losses import LossTerms, offline_loss
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.optim import clip_grad_norm_per_agent_, make_adam
from riskmarl.policy import QPolicy, load_tagged, save_policy
from riskmarl.risk import quantile_midpoints
from riskmarl.validation import check_int, check_seed, replace_config

CHECKPOINT_FORMAT = "riskmarl-checkpoint"
CHECKPOINT_VERSION = 1
RUN_FORMAT = "riskmarl-run"
RUN_VERSION = 1

#: Columns of ``metrics.csv``, in order.
LOSS_KEYS = ("loss", "td_loss", "cql_loss")
TIMING_KEYS = ("train_s", "eval_s")
METRICS_COLUMNS = ("epoch", *LOSS_KEYS, *METRIC_KEYS, *TIMING_KEYS)

#: Files and folders of a run folder (what ``overwrite`` removes; nothing else is touched).
RUN_FILES = ("config.json", "metrics.csv", "summary.json", "policy.pt")
RUN_DIRS = ("checkpoints", "tensorboard")

#: TrainConfig fields that may differ when a run is resumed.
RESUMABLE_CHANGES = ("epochs", "tensorboard", "dataset")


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

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["learner"] = self.learner.to_dict()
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
    )


# ---------------------------------------------------------------------------------- data
class DatasetLike(Protocol):
    """What the learner reads from a dataset (:class:`riskmarl.data.OfflineDataset` has it)."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminals: np.ndarray
    metadata: dict[str, Any]

    @property
    def env_config(self) -> EnvConfig: ...


@dataclass(frozen=True)
class Transitions:
    """The learner's view of a dataset, as torch tensors (``T`` transitions)."""

    observations: torch.Tensor  # [T, S] float32
    actions: torch.Tensor  # [T, I] int64
    rewards: torch.Tensor  # [T] float32
    next_observations: torch.Tensor  # [T, S] float32
    dones: torch.Tensor  # [T] float32: 1 = terminal (no bootstrapping)

    def __len__(self) -> int:
        return int(self.rewards.shape[0])

    def batch(self, index: torch.Tensor) -> Transitions:
        return Transitions(
            self.observations.index_select(0, index),
            self.actions.index_select(0, index),
            self.rewards.index_select(0, index),
            self.next_observations.index_select(0, index),
            self.dones.index_select(0, index),
        )


def transitions_from(data: Any, env_config: EnvConfig, source: str = "dataset") -> Transitions:
    """Check a dataset's arrays against the scenario and convert them; a failure raises DatasetError.

    ``data`` has ``observations [T, S]``, ``actions [T, I]``, ``rewards [T]``,
    ``next_observations [T, S]`` and ``terminals [T]`` (bool). Truncated, non-terminal transitions
    bootstrap from their ``next_observations``.
    """
    s, i, a = env_config.state_dim, env_config.n_uavs, env_config.n_actions

    def arr(name: str) -> np.ndarray:
        value = getattr(data, name, None)
        if value is None:
            raise DatasetError(f"{source}: {name}: missing")
        return np.asarray(value)

    obs, acts, rews, nxt, term = (
        arr(k) for k in ("observations", "actions", "rewards", "next_observations", "terminals")
    )
    t = obs.shape[0] if obs.ndim else 0
    if t < 1:
        raise DatasetError(f"{source}: observations: expected at least 1 transition, found shape {obs.shape}")
    for name, value, shape in (
        ("observations", obs, (t, s)),
        ("actions", acts, (t, i)),
        ("rewards", rews, (t,)),
        ("next_observations", nxt, (t, s)),
        ("terminals", term, (t,)),
    ):
        if value.shape != shape:
            raise DatasetError(
                f"{source}: {name}: expected shape {shape} (scenario with {i} UAVs, state dim {s}), found {value.shape}"
            )
    for name, value in (("observations", obs), ("rewards", rews), ("next_observations", nxt)):
        if not np.issubdtype(value.dtype, np.floating) and not np.issubdtype(value.dtype, np.integer):
            raise DatasetError(f"{source}: {name}: expected numbers, found dtype {value.dtype}")
        if not np.all(np.isfinite(value)):
            raise DatasetError(f"{source}: {name}: expected finite values, found NaN or inf")
    if not np.issubdtype(acts.dtype, np.integer):
        raise DatasetError(f"{source}: actions: expected integers, found dtype {acts.dtype}")
    if acts.min() < 0 or acts.max() >= a:
        raise DatasetError(f"{source}: actions: expected values in [0, {a}), found [{acts.min()}, {acts.max()}]")
    if term.dtype != np.bool_:
        raise DatasetError(f"{source}: terminals: expected dtype bool, found {term.dtype}")
    return Transitions(
        observations=torch.as_tensor(obs, dtype=torch.float32).contiguous(),
        actions=torch.as_tensor(acts, dtype=torch.int64).contiguous(),
        rewards=torch.as_tensor(rews, dtype=torch.float32).contiguous(),
        next_observations=torch.as_tensor(nxt, dtype=torch.float32).contiguous(),
        dones=torch.as_tensor(term, dtype=torch.float32).contiguous(),
    )


# ---------------------------------------------------------------------------------- learner
class OfflineLearner:
    """Every agent's network, its target copy and one Adam optimiser; :meth:`update` = one gradient step."""

    def __init__(self, config: LearnerConfig, n_agents: int, state_dim: int, n_actions: int, seed: int = 0) -> None:
        self.config = config
        self.spec = NetSpec(
            n_agents=n_agents,
            in_dim=state_dim,
            n_actions=n_actions,
            n_quantiles=config.n_quantiles,
            hidden=tuple(config.hidden),
        )
        with torch.random.fork_rng(devices=[]):  # seeded initialisation without touching the global RNG
            torch.manual_seed(seed)
            self.net = AgentMLP(self.spec)
        self.target = copy.deepcopy(self.net).requires_grad_(False)
        self.params = list(self.net.parameters())
        self.target_params = list(self.target.parameters())
        self.optimizer = make_adam(self.params, config.lr)
        self.taus = quantile_midpoints(config.n_quantiles, config.risk_level)  # [N]
        self.updates = 0

    @classmethod
    def for_env(cls, config: LearnerConfig, env_config: EnvConfig, seed: int = 0) -> OfflineLearner:
        return cls(config, env_config.n_uavs, env_config.state_dim, env_config.n_actions, seed)

    def loss(self, batch: Transitions) -> LossTerms:
        """The mini-batch loss (:func:`riskmarl.losses.offline_loss`) with gradients to the online net."""
        cfg = self.config
        values = self.net(batch.observations)  # [B, I, A, N]
        with torch.no_grad():
            target_next = self.target(batch.next_observations)  # [B, I, A, N]
        return offline_loss(
            values,
            target_next,
            batch.actions,
            batch.rewards,
            batch.dones,
            taus=self.taus,
            gamma=cfg.gamma,
            mixing=cfg.mixing,
            cql_alpha=cfg.cql_alpha,
            huber_kappa=cfg.huber_kappa,
        )

    def update(self, batch: Transitions) -> LossTerms:
        """One gradient step for every agent, then the soft target update."""
        terms = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        if self.config.grad_clip > 0:
            clip_grad_norm_per_agent_(self.params, self.config.grad_clip)
        self.optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.target_params, self.params, self.config.target_tau)  # type: ignore[arg-type]
        self.updates += 1
        return terms

    def train_epoch(self, data: Transitions, rng: np.random.Generator) -> dict[str, float]:
        """One pass over the data in a shuffled order; the transition-weighted mean of the loss terms."""
        n = len(data)
        order = torch.from_numpy(rng.permutation(n))
        sums = torch.zeros(3, dtype=torch.float64)
        self.net.train()
        for start in range(0, n, self.config.batch_size):
            index = order[start : start + self.config.batch_size]
            terms = self.update(data.batch(index))
            sums += torch.stack([terms.total.detach(), terms.td, terms.cql]).double() * index.numel()
        loss, td, cql = (sums / n).tolist()
        return {"loss": loss, "td_loss": td, "cql_loss": cql}

    def actor(self) -> GreedyActor:
        """A greedy actor with the current weights (eq. (19) / (22))."""
        return GreedyActor(self.net)

    def policy(self, env_config: EnvConfig, meta: dict[str, Any] | None = None) -> QPolicy:
        return QPolicy(copy.deepcopy(self.net), env_config, self.config.risk_level, meta)

    def state_dict(self) -> dict[str, Any]:
        return {
            "model": {k: v.detach().clone() for k, v in self.net.state_dict().items()},
            "target": {k: v.detach().clone() for k, v in self.target.state_dict().items()},
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state["model"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])


# ---------------------------------------------------------------------------------- RNG states
def _rng_states(shuffle: np.random.Generator) -> dict[str, Any]:
    name, keys, pos, has_gauss, cached = np.random.get_state(legacy=True)  # type: ignore[misc]
    return {
        "shuffle": shuffle.bit_generator.state,
        "torch": torch.get_rng_state(),
        "numpy": [name, [int(k) for k in keys], int(pos), int(has_gauss), float(cached)],
        "python": random.getstate(),
    }


def _restore_rng_states(states: dict[str, Any], shuffle: np.random.Generator) -> None:
    shuffle.bit_generator.state = states["shuffle"]
    torch.set_rng_state(states["torch"])
    name, keys, pos, has_gauss, cached = states["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
    version, internal, gauss = states["python"]
    random.setstate((version, tuple(internal), gauss))


# ---------------------------------------------------------------------------------- checkpoints
def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a checkpoint written by :func:`train` (``weights_only=True``, no fallback).

    A missing, truncated or foreign file raises :class:`CheckpointError`.
    """
    blob = load_tagged(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "checkpoint")
    missing = [k for k in ("epoch", "config", "learner", "rng", "history", "env_config", "net") if k not in blob]
    if missing:
        raise CheckpointError(f"{path}: inconsistent checkpoint (missing {', '.join(missing)})")
    return blob  # type: ignore[no-any-return]


def policy_from_checkpoint(path: str | os.PathLike[str]) -> QPolicy:
    """The greedy policy stored in a checkpoint (its online network)."""
    blob = load_checkpoint(path)
    try:
        net = AgentMLP(NetSpec.from_dict(blob["net"]))
        net.load_state_dict(blob["learner"]["model"])
        env_config = EnvConfig.from_dict(blob["env_config"])
        config = TrainConfig.from_dict(blob["config"])
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise CheckpointError(f"{path}: inconsistent checkpoint ({type(exc).__name__}: {str(exc)[:160]})") from None
    meta = {"algo": config.algo, "epoch": int(blob["epoch"]), "source": str(path)}
    return QPolicy(net, env_config, config.learner.risk_level, meta)


# ---------------------------------------------------------------------------------- run folder
def _atomic_write_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_json(path: Path, data: Any) -> None:
    _atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


def _write_metrics_csv(path: Path, history: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(METRICS_COLUMNS)
    for row in history:
        writer.writerow([int(row["epoch"]), *(repr(float(row[k])) for k in METRICS_COLUMNS[1:])])
    _atomic_write_text(path, buf.getvalue())


def read_metrics_csv(path: str | os.PathLike[str]) -> list[dict[str, float]]:
    """The rows of a run's ``metrics.csv`` as dicts of floats (``epoch`` as int)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return [
            {k: (int(v) if k == "epoch" else float(v)) for k, v in row.items()} for row in csv.DictReader(fh)
        ]


def _differences(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, prefix + key + ".")
        elif a != b:
            out.append(f"{prefix}{key}: {a!r} in the folder, {b!r} given")
    return out


def _clear_run(out: Path) -> None:
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
    for name in RUN_DIRS:
        if (out / name).is_dir():
            shutil.rmtree(out / name)


def _check_out_dir(out: Path, config: TrainConfig, resume: bool, overwrite: bool) -> dict[str, Any] | None:
    """Check the out folder against the run (changes nothing); the existing config.json to resume, or None."""
    if resume and overwrite:
        raise ConfigError("resume and overwrite: both given; allowed: at most one of them")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out: {out} is a file; allowed: a folder (new or holding this run)")
    if not out.exists() or not any(out.iterdir()):
        return None
    cfg_path = out / "config.json"
    if overwrite:
        return None
    if not cfg_path.is_file():
        raise ConfigError(
            f"out: {out} is not empty and holds no riskmarl run (no config.json); "
            "allowed: a new or empty folder, or pass --overwrite"
        )
    try:
        existing = json.loads(cfg_path.read_text(encoding="utf-8"))
        old = existing["train"]
        if existing.get("format") != RUN_FORMAT:
            raise KeyError("format")
    except (OSError, ValueError, KeyError, TypeError):
        raise CheckpointError(f"{cfg_path}: not a riskmarl run config; pass --overwrite to replace the run") from None
    if not resume:
        raise ConfigError(
            f"out: {out} already holds a run (algo {old.get('algo')!r}, seed {old.get('seed')!r}); "
            "allowed: --resume to continue it, --overwrite to replace it, or another --out"
        )
    new = config.to_dict()
    diffs = _differences(
        {k: v for k, v in old.items() if k not in RESUMABLE_CHANGES},
        {k: v for k, v in new.items() if k not in RESUMABLE_CHANGES},
    )
    if diffs:
        raise ConfigError(
            f"out: {out} holds a different run ({diffs[0]}"
            + (f", and {len(diffs) - 1} more" if len(diffs) > 1 else "")
            + "); allowed: the same config to --resume, --overwrite to replace it, or another --out"
        )
    return existing  # type: ignore[no-any-return]


@contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    before = torch.get_num_threads()
    if n > 0:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _tensorboard_writer(out: Path, purge_step: int | None) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is an optional dependency
        return None
    return SummaryWriter(log_dir=str(out / "tensorboard"), purge_step=purge_step)


def _dataset_sha(data: Any, source: str) -> str:
    meta = getattr(data, "metadata", None)
    sha = meta.get("sha256") if isinstance(meta, dict) else None
    if not isinstance(sha, str) or not sha:
        raise DatasetError(f"{source}: metadata.sha256: expected the dataset's checksum, found {sha!r}")
    return sha


def _dataset_env(data: Any, source: str) -> EnvConfig:
    try:
        env = data.env_config
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise DatasetError(f"{source}: metadata.env_config: not a scenario ({exc})") from None
    if isinstance(env, dict):
        env = EnvConfig.from_dict(env)
    if not isinstance(env, EnvConfig):
        raise DatasetError(f"{source}: metadata.env_config: expected a scenario, found {type(env).__name__}")
    return env


def train(
    config: TrainConfig,
    out_dir: str | os.PathLike[str],
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    dataset: DatasetLike | None = None,
) -> dict[str, Any]:
    """Train one algorithm on one dataset and write the run folder; returns the summary dict.

    ``dataset``: an already loaded dataset (then ``config.dataset`` is only recorded); otherwise
    it is loaded with :func:`riskmarl.data.load_dataset`. The scenario of the evaluation episodes
    is the dataset's. ``resume`` continues the run in ``out_dir`` from its last checkpoint (or
    starts it if the folder is new); ``overwrite`` replaces the run files in ``out_dir``. An
    ``out_dir`` that holds another run is refused unless one of the two is given.
    """
    out = Path(out_dir)
    existing = _check_out_dir(out, config, resume, overwrite)
    source = config.dataset
    if dataset is None:
        from riskmarl.data import load_dataset

        dataset = load_dataset(config.dataset)
    sha = _dataset_sha(dataset, source)
    env_config = _dataset_env(dataset, source)
    data = transitions_from(dataset, env_config, source)
    if existing is not None and existing.get("dataset_sha256") != sha:
        raise ConfigError(
            f"dataset: {source} has checksum {sha[:12]}..., the run in {out} was trained on "
            f"{str(existing.get('dataset_sha256'))[:12]}...; allowed: the run's dataset, or --overwrite"
        )
    if overwrite and out.is_dir():  # only once the dataset has passed its checks
        _clear_run(out)

    with _torch_threads(config.threads):
        return _run(config, out, env_config, sha, data, resume=existing is not None, progress=progress)


def _run(
    config: TrainConfig, out: Path, env_config: EnvConfig, sha: str, data: Transitions, resume: bool, progress: bool
) -> dict[str, Any]:
    learner = OfflineLearner.for_env(config.learner, env_config, seed=config.seed)
    shuffle = np.random.default_rng(config.seed)
    history: list[dict[str, Any]] = []
    start = 0
    best: dict[str, Any] | None = None
    ckpt_dir = out / "checkpoints"
    last_path, best_path = ckpt_dir / "last.pt", ckpt_dir / "best.pt"
    if resume and last_path.exists():
        blob = load_checkpoint(last_path)
        same = {k: v for k, v in config.to_dict().items() if k not in RESUMABLE_CHANGES}
        found = blob["config"] if isinstance(blob["config"], dict) else {}
        if (
            blob.get("dataset_sha256") != sha
            or blob["net"] != learner.spec.to_dict()
            or {k: v for k, v in found.items() if k not in RESUMABLE_CHANGES} != same
        ):
            raise CheckpointError(
                f"{last_path}: the checkpoint does not belong to this run (its config, dataset or network differ)"
            )
        try:
            learner.load_state_dict(blob["learner"])
            _restore_rng_states(blob["rng"], shuffle)
        except (KeyError, TypeError, RuntimeError, ValueError) as exc:
            raise CheckpointError(
                f"{last_path}: inconsistent checkpoint ({type(exc).__name__}: {str(exc)[:160]})"
            ) from None
        start = int(blob["epoch"])
        history = [dict(row) for row in blob["history"]][:start]
        best = dict(blob["best"]) if blob.get("best") else None
    else:
        torch.manual_seed(config.seed)  # global RNGs: recorded in checkpoints, restored on resume
        np.random.seed(config.seed % 2**32)
        random.seed(config.seed)

    out.mkdir(parents=True, exist_ok=True)
    algo = get_algorithm(config.algo)
    run_info = {
        "format": RUN_FORMAT,
        "version": RUN_VERSION,
        "train": config.to_dict(),
        "algorithm": {"name": algo.name, "paper_name": algo.paper_name, "equations": algo.equations},
        "dataset_sha256": sha,
        "dataset_transitions": len(data),
        "env_config": env_config.to_dict(),
        "net": learner.spec.to_dict(),
        "package_version": __version__,
    }
    _write_json(out / "config.json", run_info)
    if history:
        _write_metrics_csv(out / "metrics.csv", history)

    writer = _tensorboard_writer(out, purge_step=start + 1 if start else None) if config.tensorboard else None
    from tqdm.auto import tqdm

    bar = tqdm(
        total=config.epochs,
        initial=min(start, config.epochs),
        desc=config.algo,
        unit="epoch",
        disable=not progress or not sys.stderr.isatty(),
        dynamic_ncols=True,
    )
    try:
        for epoch in range(start + 1, config.epochs + 1):
            t0 = time.perf_counter()
            losses = learner.train_epoch(data, shuffle)
            t1 = time.perf_counter()
            if not math.isfinite(losses["loss"]):
                raise ConfigError(
                    f"loss: became {losses['loss']} in epoch {epoch}; allowed: a finite loss (try a smaller lr)"
                )
            metrics = evaluate_policy(learner.actor(), env_config, config.eval_episodes, config.eval_seed)
            t2 = time.perf_counter()
            row: dict[str, Any] = {"epoch": epoch, **losses, **metrics, "train_s": t1 - t0, "eval_s": t2 - t1}
            history.append(row)
            is_best = best is None or row[config.select_by] > best[config.select_by]
            if is_best:
                best = dict(row)
            blob = {
                "format": CHECKPOINT_FORMAT,
                "version": CHECKPOINT_VERSION,
                "epoch": epoch,
                "config": config.to_dict(),
                "dataset_sha256": sha,
                "env_config": env_config.to_dict(),
                "net": learner.spec.to_dict(),
                "learner": learner.state_dict(),
                "rng": _rng_states(shuffle),
                "history": history,
                "best": best,
            }
            if is_best:  # best before last: a kill in between redoes this epoch and rewrites both
                atomic_torch_save(blob, best_path)
            atomic_torch_save(blob, last_path)
            _write_metrics_csv(out / "metrics.csv", history)
            if writer is not None:
                for key in (*LOSS_KEYS, *METRIC_KEYS, *TIMING_KEYS):
                    group = "loss" if key in LOSS_KEYS else "time" if key in TIMING_KEYS else "test"
                    writer.add_scalar(f"{group}/{key}", row[key], epoch)
            bar.update(1)
            bar.set_postfix(
                loss=f"{row['loss']:.4g}", ret=f"{row['return_avg']:.4f}", viol=f"{row['violations_pct']:.1f}%"
            )
    finally:
        bar.close()
        if writer is not None:
            writer.close()

    meta = {"algo": config.algo, "epoch": len(history), "dataset_sha256": sha, "seed": config.seed}
    save_policy(out / "policy.pt", learner.net, env_config, config.learner.risk_level, meta)
    summary = {
        "algo": config.algo,
        "paper_name": algo.paper_name,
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
    _write_json(out / "summary.json", summary)
    return summary


__all__ = [
    "METRICS_COLUMNS",
    "DatasetLike",
    "OfflineLearner",
    "TrainConfig",
    "Transitions",
    "load_checkpoint",
    "policy_from_checkpoint",
    "read_metrics_csv",
    "train",
    "train_config",
    "transitions_from",
]
