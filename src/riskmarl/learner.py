"""The one offline learner of the paper's ten algorithms, and the training loop.

:class:`OfflineLearner` holds every agent's network as one batched :class:`~riskmarl.nets.AgentMLP`
(or :class:`~riskmarl.nets.ImplicitQuantileMLP`; agents are a tensor dimension), a target copy of
it, and one Adam optimiser. One gradient step
per mini-batch updates every agent: the loss (:func:`riskmarl.losses.offline_loss`) is, in
independent mode, the sum of the per-agent losses, so that each agent's parameters receive
exactly its own gradient (Adam is element-wise, so one optimiser over the stacked parameters is
I independent optimisers; the fused kernel is used where available). Gradient norms are clipped
per agent; targets follow by soft updates (one ``torch._foreach_lerp_``).

:func:`train` runs a whole experiment: an epoch is one pass over the shuffled dataset (mini-batches
of ``batch_size``, the last one smaller), followed by a greedy evaluation on ``eval_episodes`` fixed
test episodes (:mod:`riskmarl.evaluate`). Its files (config.json, metrics.csv, checkpoints/,
policy.pt, summary.json, tensorboard/), the checks of the out folder, checkpoints and resuming are
:class:`riskmarl.runfolder.RunFolder`'s (``docs/training.md``). ``train(..., resume=True)``
continues from ``checkpoints/last.pt`` and ends with the same ``metrics.csv`` as an uninterrupted
run (timing columns aside).

The dataset is validated by :mod:`riskmarl.data` (:func:`~riskmarl.data.load_dataset`, or
:func:`~riskmarl.data.dataset.validate_dataset` for a dataset passed in memory); the learner only
converts its arrays to tensors (:func:`transitions_from`).

**Divergence.** A non-finite epoch loss stops the run (:class:`~riskmarl.errors.ConfigError`).
An epoch loss above :data:`DIVERGENCE_FACTOR` (1000) times the *initial loss* (the mean loss of
the freshly initialised networks, before any update, over :data:`INITIAL_LOSS_TRANSITIONS` (1,024)
transitions spread evenly over the dataset) emits one :class:`DivergenceWarning` per call of
:func:`train`: the training is diverging (usually: the learning rate is too large).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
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
from riskmarl.errors import CheckpointError, ConfigError, DatasetError
from riskmarl.evaluate import TEST_SEED, GreedyActor, evaluate_policy, torch_threads
from riskmarl.losses import LossTerms, offline_loss
from riskmarl.nets import ImplicitQuantileMLP, NetSpec, make_net
from riskmarl.optim import clip_grad_norm_per_agent_, make_adam
from riskmarl.policy import ObsBox, QPolicy, observation_box
from riskmarl.risk import head_weights, parse_risk, quantile_midpoints, weighted_greedy_actions
from riskmarl.runfolder import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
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

if TYPE_CHECKING:
    from riskmarl.data.dataset import OfflineDataset

#: An epoch loss above this many times the initial loss emits a :class:`DivergenceWarning`.
DIVERGENCE_FACTOR = 1000.0
#: The initial loss is the mean over at most this many transitions, spread evenly over the dataset.
INITIAL_LOSS_TRANSITIONS = 1024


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


def transitions_from(data: OfflineDataset) -> Transitions:
    """The arrays of a validated dataset as tensors (nothing is checked here: see the module docstring).

    Terminal transitions do not bootstrap; truncated, non-terminal ones bootstrap from their
    ``next_observations``.
    """
    return Transitions(
        observations=torch.as_tensor(data.observations, dtype=torch.float32).contiguous(),
        actions=torch.as_tensor(data.actions, dtype=torch.int64).contiguous(),
        rewards=torch.as_tensor(data.rewards, dtype=torch.float32).contiguous(),
        next_observations=torch.as_tensor(data.next_observations, dtype=torch.float32).contiguous(),
        dones=torch.as_tensor(data.terminals, dtype=torch.float32).contiguous(),
    )


def validated_dataset(dataset: OfflineDataset | None, source: str) -> OfflineDataset:
    """``dataset`` validated once (:func:`riskmarl.data.dataset.validate_dataset`), or the file
    ``source`` loaded (and so validated) with :func:`riskmarl.data.load_dataset`."""
    from riskmarl.data.dataset import OfflineDataset, load_dataset, validate_dataset

    if dataset is None:
        return load_dataset(source)
    if not isinstance(dataset, OfflineDataset):
        raise DatasetError(f"{source}: expected a riskmarl.data.OfflineDataset, found {type(dataset).__name__}")
    validate_dataset(dataset, source)
    return dataset


# ---------------------------------------------------------------------------------- learner
class OfflineLearner:
    """Every agent's network, its target copy and one Adam optimiser; :meth:`update` = one gradient step.

    With the fixed head the quantiles sit at the midpoints of :func:`~riskmarl.risk.quantile_midpoints`
    and the target's next action maximises the training measure ``config.risk`` through the bin
    weights (the mean of the quantiles for the paper's presets, exactly as eqs. (18), (26)). With
    the implicit head (IQN) every transition draws N fractions for the prediction and N' for the
    target, uniform in [0, 1) from the learner's own generator (seeded by ``seed``, saved in
    checkpoints), the same for every agent; the next action maximises the measure at its K acting
    fractions (:meth:`riskmarl.risk.RiskMeasure.acting_fractions`).
    """

    def __init__(self, config: LearnerConfig, n_agents: int, state_dim: int, n_actions: int, seed: int = 0) -> None:
        self.config = config
        self.implicit = config.quantile_head == "implicit"
        self.spec = NetSpec(
            n_agents=n_agents,
            in_dim=state_dim,
            n_actions=n_actions,
            n_quantiles=config.n_quantiles,
            hidden=tuple(config.hidden),
            head=config.quantile_head,
            embedding_dim=config.embedding_dim,
        )
        with torch.random.fork_rng(devices=[]):  # seeded initialisation without touching the global RNG
            torch.manual_seed(seed)
            self.net = make_net(self.spec)
        self.target = copy.deepcopy(self.net).requires_grad_(False)
        self.params = list(self.net.parameters())
        self.target_params = list(self.target.parameters())
        self.optimizer = make_adam(self.params, config.lr)
        self.measure = parse_risk(config.risk)
        if self.implicit:
            self.acting_fractions = self.measure.acting_fractions(config.n_acting_fractions)  # [K]
            self.next_weights = None
        else:
            self.taus = quantile_midpoints(config.n_quantiles, config.risk_level)  # [N]
            self.next_weights = head_weights(self.measure, config.n_quantiles, config.risk_level)
        self.fractions = torch.Generator().manual_seed(int(seed))  # the implicit head's sampled fractions
        self.updates = 0
        #: The range the acting policy clips states to (``clip_observations``; set by :func:`train`
        #: from the dataset); None: the raw state.
        self.obs_box: ObsBox | None = None

    @classmethod
    def for_env(cls, config: LearnerConfig, env_config: EnvConfig, seed: int = 0) -> OfflineLearner:
        return cls(config, env_config.n_uavs, env_config.state_dim, env_config.n_actions, seed)

    def loss(self, batch: Transitions) -> LossTerms:
        """The mini-batch loss (:func:`riskmarl.losses.offline_loss`) with gradients to the online net."""
        if self.implicit:
            return self._implicit_loss(batch)
        values = self.net(batch.observations)  # [B, I, A, N]
        with torch.no_grad():
            target_next = self.target(batch.next_observations)  # [B, I, A, N]
            weights = self.next_weights
            next_actions = None if weights is None else weighted_greedy_actions(target_next, weights)
        return self._offline_loss(batch, values, target_next, self.taus, next_actions)

    def _implicit_loss(self, batch: Transitions) -> LossTerms:
        """IQN's loss: sampled fractions for the prediction and the target (Dabney et al. 2018, eq. (3))."""
        cfg = self.config
        net, target = self.net, self.target
        assert isinstance(net, ImplicitQuantileMLP) and isinstance(target, ImplicitQuantileMLP)
        b = len(batch) if cfg.fraction_sampling == "transition" else 1
        taus = torch.rand(b, cfg.n_quantiles, generator=self.fractions)  # [B or 1, N]
        target_taus = torch.rand(b, cfg.n_target_fractions, generator=self.fractions)  # [B or 1, N']
        values = net(batch.observations, taus)  # [B, I, A, N]
        with torch.no_grad():
            psi = target.features(batch.next_observations)  # [I, B, H]
            w, bias = target.folded_head(self.acting_fractions)  # the measure at the K acting fractions
            next_actions = torch.baddbmm(bias, psi, w).argmax(dim=-1).T  # [B, I]
            target_next = target.quantiles(psi, target_taus)  # [B, I, A, N']
        return self._offline_loss(batch, values, target_next, taus, next_actions, distributional=True)

    def _offline_loss(
        self,
        batch: Transitions,
        values: torch.Tensor,
        target_next: torch.Tensor,
        taus: torch.Tensor,
        next_actions: torch.Tensor | None,
        distributional: bool | None = None,
    ) -> LossTerms:
        """:func:`riskmarl.losses.offline_loss` of ``batch`` with every loss field of the config."""
        cfg = self.config
        return offline_loss(
            values,
            target_next,
            batch.actions,
            batch.rewards,
            batch.dones,
            taus=taus,
            gamma=cfg.gamma,
            mixing=cfg.mixing,
            cql_alpha=cfg.cql_alpha,
            huber_kappa=cfg.huber_kappa,
            next_actions=next_actions,
            distributional=distributional,
            quantile_loss=cfg.quantile_loss,
            central_reward=cfg.central_reward,
        )

    def update(self, batch: Transitions) -> LossTerms:
        """One gradient step for every agent, then the soft target update.

        ``optimizer_reset_per_batch`` (an ablation reproducing the published centralised code's
        fresh Adam per mini-batch): Adam's state is discarded before the step, so that the step is
        a first Adam step, ``lr * g / (|g| + eps)`` per weight (``g`` after clipping). The
        checkpointed state is that of the last step; it is discarded before the next one, so a
        resumed run continues exactly.
        """
        terms = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        if self.config.grad_clip > 0:
            clip_grad_norm_per_agent_(self.params, self.config.grad_clip)
        if self.config.optimizer_reset_per_batch:
            self.optimizer.state.clear()  # as a freshly built Adam: step 0, zero moments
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

    @torch.no_grad()
    def mean_loss(self, data: Transitions, max_transitions: int = INITIAL_LOSS_TRANSITIONS) -> float:
        """The mean loss, without any update, over at most ``max_transitions`` transitions spread
        evenly over ``data`` (every k-th one, in mini-batches of ``batch_size``)."""
        n = len(data)
        rows = torch.arange(0, n, max(1, -(-n // max_transitions)))
        total = 0.0
        for index in rows.split(self.config.batch_size):
            total += float(self.loss(data.batch(index)).total) * index.numel()
        return total / rows.numel()

    def actor(self) -> GreedyActor:
        """A greedy actor with the current weights on the training measure (eq. (19) / (22)),
        clipping its input to :attr:`obs_box` when there is one (``clip_observations``)."""
        cfg = self.config
        return GreedyActor(self.net, True, cfg.risk, cfg.risk_level, cfg.n_acting_fractions, self.obs_box)

    def policy(self, env_config: EnvConfig, meta: dict[str, Any] | None = None) -> QPolicy:
        return QPolicy(
            copy.deepcopy(self.net),
            env_config,
            self.config.risk_level,
            meta,
            risk=self.config.risk,
            n_acting_fractions=self.config.n_acting_fractions,
            obs_box=self.obs_box,
        )

    def state_dict(self) -> dict[str, Any]:
        state = {
            "model": {k: v.detach().clone() for k, v in self.net.state_dict().items()},
            "target": {k: v.detach().clone() for k, v in self.target.state_dict().items()},
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
        }
        if self.implicit:
            state["fractions_rng"] = self.fractions.get_state()
        if self.obs_box is not None:
            state["obs_box"] = [torch.as_tensor(v).clone() for v in self.obs_box]
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state["model"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])
        if self.implicit:
            self.fractions.set_state(state["fractions_rng"])
        box = state.get("obs_box")
        self.obs_box = None if box is None else (box[0].numpy(), box[1].numpy())


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())[:160]}"


def policy_from_checkpoint(path: str | os.PathLike[str]) -> QPolicy:
    """The greedy policy stored in a checkpoint (its online network); a bad file raises CheckpointError."""
    blob = load_checkpoint(path)
    try:
        net = make_net(NetSpec.from_dict(blob["net"]))
        net.load_state_dict(blob["learner"]["model"])
        env_config = EnvConfig.from_dict(blob["env_config"])
        config = TrainConfig.from_dict(blob["config"])
    except (KeyError, TypeError, RuntimeError, ValueError, ConfigError) as exc:
        raise CheckpointError(f"{path}: inconsistent checkpoint ({_one_line(exc)})") from None
    meta = {"algo": config.algo, "epoch": blob["epoch"], "seed": config.seed, "source": str(path)}
    c = config.learner
    box = blob["learner"].get("obs_box")
    obs_box = None if box is None else (box[0].numpy(), box[1].numpy())
    return QPolicy(
        net, env_config, c.risk_level, meta, risk=c.risk, n_acting_fractions=c.n_acting_fractions, obs_box=obs_box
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
    folder = RunFolder(out_dir, normalise=_normalised)
    existing = folder.check(config.to_dict(), resume=resume, overwrite=overwrite)
    dataset = validated_dataset(dataset, config.dataset)
    sha, env_config = dataset.metadata["sha256"], dataset.env_config
    folder.check_dataset(existing, sha, config.dataset)
    data = transitions_from(dataset)

    with torch_threads(config.threads):
        learner = OfflineLearner.for_env(config.learner, env_config, seed=config.seed)
        if config.learner.clip_observations:
            learner.obs_box = observation_box(dataset.observations, dataset.next_observations)
        shuffle = np.random.default_rng(config.seed)
        initial_loss = learner.mean_loss(data)  # the reference of the divergence warning
        checkpoint = folder.resume_point(config.to_dict(), sha, learner.spec.to_dict()) if existing else None
        history, best = _resume(learner, shuffle, checkpoint, folder.last_path, config.seed)
        folder.start(_run_info(config, sha, env_config, learner, len(data)), overwrite=overwrite, history=history)
        warned = False
        with (
            folder.logging(config.tensorboard, start=len(history)),
            _progress_bar(config, len(history), progress) as bar,
        ):
            for epoch in range(len(history) + 1, config.epochs + 1):
                t0 = time.perf_counter()
                losses = learner.train_epoch(data, shuffle)
                t1 = time.perf_counter()
                warned = _check_loss(losses["loss"], epoch, initial_loss, warned)
                metrics = evaluate_policy(learner.actor(), env_config, config.eval_episodes, config.eval_seed)
                row = {"epoch": epoch, **losses, **metrics, "train_s": t1 - t0, "eval_s": time.perf_counter() - t1}
                history.append(row)
                is_best = best is None or row[config.select_by] > best[config.select_by]
                best = dict(row) if is_best else best
                folder.save_epoch(history, best, is_best, learner.state_dict(), rng_states(shuffle))
                bar.update(1)
                bar.set_postfix(
                    loss=f"{row['loss']:.4g}", ret=f"{row['return_avg']:.4f}", viol=f"{row['violations_pct']:.1f}%"
                )

        meta = {"algo": config.algo, "epoch": len(history), "dataset_sha256": sha, "seed": config.seed}
        learner.policy(env_config, meta).save(folder.policy_path)
        summary = _summary(config, sha, history, best, folder.path)
        folder.write_summary(summary)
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
            stacklevel=3,
        )
        return True
    return warned


def _run_info(config: TrainConfig, sha: str, env_config: EnvConfig, learner: OfflineLearner, n: int) -> dict[str, Any]:
    """The content of ``config.json``."""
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
        "env_config": env_config.to_dict(),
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
def _progress_bar(config: TrainConfig, start: int, progress: bool) -> Iterator[Any]:
    """A tqdm bar over the epochs (only on a terminal)."""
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
        yield bar
    finally:
        bar.close()


__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "DIVERGENCE_FACTOR",
    "INITIAL_LOSS_TRANSITIONS",
    "METRICS_COLUMNS",
    "DivergenceWarning",
    "OfflineLearner",
    "TrainConfig",
    "Transitions",
    "load_checkpoint",
    "policy_from_checkpoint",
    "train",
    "train_config",
    "transitions_from",
    "validated_dataset",
]
