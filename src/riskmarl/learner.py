"""The one offline learner of the paper's ten algorithms, and the training loop.

:class:`OfflineLearner` holds every agent's network as one batched :class:`~riskmarl.nets.AgentMLP`
(or :class:`~riskmarl.nets.ImplicitQuantileMLP`; agents are a tensor dimension), a target copy of
it, and one Adam optimiser. One gradient step
per mini-batch updates every agent: the loss (:func:`riskmarl.losses.offline_loss`) is, in
independent mode, the sum of the per-agent losses, so that each agent's parameters receive
exactly its own gradient (Adam is element-wise, so one optimiser over the stacked parameters is
I independent optimisers; the fused kernel is used where available). Gradient norms are clipped
per agent; targets follow by soft updates (one ``torch._foreach_lerp_``).

**Beyond the paper.** Observations are the shared state ``[T, S]`` (the UAV env: every agent sees
the full state) or per-agent observations ``[T, I, O]`` (:meth:`OfflineLearner.for_spec`, a
PettingZoo env). ``Transitions`` may carry action masks ``[T, I, A]`` (the penalty's log-sum-exp
and the target's next action run over the allowed actions) and the global state ``[T, S]``.
``mixing="qmix"`` adds a QMIX mixing network of the global state (:mod:`riskmarl.mixers`; for the
UAV datasets the state is the observation itself) with its own target copy (soft-updated with
``target_tau``), its parameters in the same Adam optimiser, its gradient norm clipped at
``grad_clip`` on its own, and its weights in every checkpoint.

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
import re
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np
import torch

from riskmarl import __version__
from riskmarl.algos import LearnerConfig, get_algorithm
from riskmarl.baselines import (
    BehaviourCloner,
    bc_loss,
    cfcql_agent_weights,
    counterfactual_penalty,
    counterfactual_values,
)
from riskmarl.envs.config import EnvConfig
from riskmarl.envs.meta import env_meta
from riskmarl.errors import CheckpointError, ConfigError, DatasetError
from riskmarl.evaluate import METRIC_KEYS, TEST_SEED, GreedyActor, evaluate_policy, torch_threads
from riskmarl.locks import exclusive
from riskmarl.losses import LossTerms, Mixer, masked_greedy_actions, mix, offline_loss
from riskmarl.mixers import QMixer
from riskmarl.nets import ImplicitQuantileMLP, NetSpec, make_net
from riskmarl.optim import clip_grad_norm_per_agent_, make_adam
from riskmarl.policy import ObsBox, QPolicy, observation_box, stored_env
from riskmarl.risk import head_weights, parse_risk, quantile_midpoints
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
    from riskmarl.envs.pz import PZEnvSpec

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

    device: str = "cpu"
    """Where the networks train and act: cpu, cuda (cuda:N) or auto (cuda when torch sees a GPU,
    else cpu). The environment and the datasets stay numpy on the CPU; batches and observations
    move to the device, actions come back. Results are reproducible per device, not across
    devices; a run may be resumed on another device."""

    violation_info: str | None = None
    """PettingZoo datasets: the info key whose truth for any agent counts a step as a violation
    (``violations_pct``, :mod:`riskmarl.evaluate`); None: no violation rate (NaN in metrics.csv). Refused on
    UAV datasets, whose violations are the risk region's."""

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
        if self.violation_info is not None and (not isinstance(self.violation_info, str) or not self.violation_info):
            raise ConfigError(
                f"violation_info: {self.violation_info!r} is not an info key; allowed: a non-empty string"
            )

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
    device: str = "cpu",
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
@dataclass(frozen=True)
class Transitions:
    """The learner's view of a dataset, as torch tensors (``T`` transitions)."""

    observations: torch.Tensor  # [T, S] float32 (shared by every agent) or [T, I, O] (per agent)
    actions: torch.Tensor  # [T, I] int64
    rewards: torch.Tensor  # [T] float32
    next_observations: torch.Tensor  # [T, S] or [T, I, O] float32
    dones: torch.Tensor  # [T] float32: 1 = terminal (no bootstrapping)
    states: torch.Tensor | None = None  # [T, S] float32: the global state (QMIX's mixer); None: none
    next_states: torch.Tensor | None = None  # [T, S] float32
    action_masks: torch.Tensor | None = None  # [T, I, A] bool, True: allowed at s; None: all allowed
    next_action_masks: torch.Tensor | None = None  # [T, I, A] bool, at s'

    def __len__(self) -> int:
        return int(self.rewards.shape[0])

    def batch(self, index: torch.Tensor) -> Transitions:
        return Transitions(
            self.observations.index_select(0, index),
            self.actions.index_select(0, index),
            self.rewards.index_select(0, index),
            self.next_observations.index_select(0, index),
            self.dones.index_select(0, index),
            None if self.states is None else self.states.index_select(0, index),
            None if self.next_states is None else self.next_states.index_select(0, index),
            None if self.action_masks is None else self.action_masks.index_select(0, index),
            None if self.next_action_masks is None else self.next_action_masks.index_select(0, index),
        )

    def to(self, device: torch.device) -> Transitions:
        """The same transitions on ``device`` (the tensors themselves when they are there already)."""
        values = (getattr(self, f.name) for f in dataclasses.fields(self))
        return Transitions(*(None if v is None else v.to(device) for v in values))  # type: ignore[arg-type]

    def global_states(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(states, next_states)`` ``[T, S]``: the stored global states, or the shared observations
        themselves (the UAV datasets, whose observation is the full state)."""
        if self.states is not None and self.next_states is not None:
            return self.states, self.next_states
        if self.observations.dim() == 2:
            return self.observations, self.next_observations
        raise DatasetError(
            "states: mixing 'qmix' needs the global state [T, S]; the transitions hold per-agent "
            "observations and no states"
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
        states=_optional_tensor(data, "states", torch.float32),
        next_states=_optional_tensor(data, "next_states", torch.float32),
        action_masks=_optional_tensor(data, "action_masks", torch.bool),
        next_action_masks=_optional_tensor(data, "next_action_masks", torch.bool),
    )


def _optional_tensor(data: Any, name: str, dtype: torch.dtype) -> torch.Tensor | None:
    """The dataset's optional array ``name`` as a tensor (None when the dataset has none)."""
    value = getattr(data, name, None)
    return None if value is None else torch.as_tensor(value, dtype=dtype).contiguous()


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


# ---------------------------------------------------------------------------------- learner
class EnvShape(Protocol):
    """What :meth:`OfflineLearner.for_spec` reads of an env spec (``riskmarl.envs.pz.PZEnvSpec`` has it)."""

    @property
    def n_agents(self) -> int: ...

    @property
    def obs_dim(self) -> int: ...

    @property
    def state_dim(self) -> int: ...

    @property
    def n_actions(self) -> int: ...

    @property
    def has_action_masks(self) -> bool: ...


class OfflineLearner:
    """Every agent's network, its target copy and one Adam optimiser; :meth:`update` = one gradient step.

    With the fixed head the quantiles sit at the midpoints of :func:`~riskmarl.risk.quantile_midpoints`
    and the target's next action maximises the training measure ``config.risk`` through the bin
    weights (the mean of the quantiles for the paper's presets, exactly as eqs. (18), (26)). With
    the implicit head (IQN) every transition draws N fractions for the prediction and N' for the
    target, uniform in [0, 1) from the learner's own generator (seeded by ``seed``, saved in
    checkpoints), the same for every agent; the next action maximises the measure at its K acting
    fractions (:meth:`riskmarl.risk.RiskMeasure.acting_fractions`).

    ``obs_dim None``: every agent reads the shared state ``[B, state_dim]`` (the UAV env).
    ``obs_dim O``: agent i reads its own observation ``[B, I, O]`` and ``state_dim`` is the size of
    the global state (QMIX's mixer). ``has_action_masks``: every batch must hold action masks.
    With ``mixing="qmix"`` a :class:`~riskmarl.mixers.QMixer` (and its target copy) is built after
    the networks, from the same seed.
    """

    def __init__(
        self,
        config: LearnerConfig,
        n_agents: int,
        state_dim: int,
        n_actions: int,
        seed: int = 0,
        *,
        obs_dim: int | None = None,
        has_action_masks: bool = False,
    ) -> None:
        self.config = config
        self.implicit = config.quantile_head == "implicit"
        self.state_dim = int(state_dim)
        self.has_action_masks = bool(has_action_masks)
        self.spec = NetSpec(
            n_agents=n_agents,
            in_dim=state_dim if obs_dim is None else obs_dim,
            n_actions=n_actions,
            n_quantiles=config.n_quantiles,
            hidden=tuple(config.hidden),
            head=config.quantile_head,
            embedding_dim=config.embedding_dim,
            per_agent_obs=obs_dim is not None,
            agent_id=config.agent_id,
        )
        self.mixer: QMixer | None = None
        with torch.random.fork_rng(devices=[]):  # seeded initialisation without touching the global RNG
            torch.manual_seed(seed)
            self.net = make_net(self.spec)
            if config.mixing == "qmix":
                self.mixer = QMixer(n_agents, self.state_dim, config.mixer_embed_dim)
        self.target = copy.deepcopy(self.net).requires_grad_(False)
        self.target_mixer = None if self.mixer is None else copy.deepcopy(self.mixer).requires_grad_(False)
        self.params = list(self.net.parameters())
        self.mixer_params = [] if self.mixer is None else list(self.mixer.parameters())
        self.target_params = list(self.target.parameters())
        if self.target_mixer is not None:
            self.target_params += list(self.target_mixer.parameters())
        self._online_params = self.params + self.mixer_params  # in the order of target_params
        self.optimizer = make_adam(self._online_params, config.lr)
        self.measure = parse_risk(config.risk)
        if self.implicit:
            self.acting_fractions = self.measure.acting_fractions(config.n_acting_fractions)  # [K]
            self.next_weights = None
        else:
            self.taus = quantile_midpoints(config.n_quantiles, config.risk_level)  # [N]
            self.next_weights = head_weights(self.measure, config.n_quantiles, config.risk_level)
        self.fractions = torch.Generator().manual_seed(int(seed))  # the implicit head's sampled fractions
        #: CFCQL's behaviour estimate beta (``cql_penalty="counterfactual"`` with a temperature > 0):
        #: a behaviour-cloning network trained on the same mini-batches (:mod:`riskmarl.baselines`).
        self.behaviour: BehaviourCloner | None = None
        if config.cql_penalty == "counterfactual" and config.cfcql_temperature > 0:
            self.behaviour = BehaviourCloner(self.spec, config.lr, seed=seed + 1, grad_clip=config.grad_clip)
        self.updates = 0
        #: The range the acting policy clips states to (``clip_observations``; set by :func:`train`
        #: from the dataset); None: the raw state.
        self.obs_box: ObsBox | None = None

    @property
    def device(self) -> torch.device:
        return self.params[0].device

    def to(self, device: torch.device | str) -> OfflineLearner:
        """Move the networks, their targets (and CFCQL's behaviour estimate) and the loss's
        constant tensors to ``device``; call it before the first update (the optimisers keep the
        same parameter objects). The fractions are still drawn on the CPU and moved."""
        device = torch.device(device)
        for module in (self.net, self.target, self.mixer, self.target_mixer):
            if module is not None:
                module.to(device)
        if self.behaviour is not None:
            self.behaviour.net.to(device)
        if self.implicit:
            self.acting_fractions = self.acting_fractions.to(device)
        else:
            self.taus = self.taus.to(device)
            self.next_weights = None if self.next_weights is None else self.next_weights.to(device)
        return self

    @classmethod
    def for_env(cls, config: LearnerConfig, env_config: EnvConfig, seed: int = 0) -> OfflineLearner:
        return cls(config, env_config.n_uavs, env_config.state_dim, env_config.n_actions, seed)

    @classmethod
    def for_spec(cls, config: LearnerConfig, spec: EnvShape, seed: int = 0) -> OfflineLearner:
        """A learner on per-agent observations ``[B, I, obs_dim]`` of an env spec (e.g. a PettingZoo
        env's ``riskmarl.envs.pz.PZEnvSpec``), its mixer on the ``state_dim`` global state."""
        return cls(
            config, int(spec.n_agents), int(spec.state_dim), int(spec.n_actions), seed,
            obs_dim=int(spec.obs_dim), has_action_masks=bool(spec.has_action_masks),
        )

    def sample_fractions(self, batch_size: int) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The implicit head's fractions for one mini-batch of ``batch_size`` transitions, drawn from
        the learner's own generator: ``(taus [B or 1, N], target_taus [B or 1, N'])``; None for a
        fixed head (or behaviour cloning), which draws nothing."""
        cfg = self.config
        if not self.implicit or cfg.objective == "bc":
            return None
        b = batch_size if cfg.fraction_sampling == "transition" else 1
        taus = torch.rand(b, cfg.n_quantiles, generator=self.fractions)  # [B or 1, N]
        target_taus = torch.rand(b, cfg.n_target_fractions, generator=self.fractions)  # [B or 1, N']
        if self.device.type != "cpu":  # drawn on the CPU (the generator is), then moved
            return taus.to(self.device), target_taus.to(self.device)
        return taus, target_taus

    def loss(self, batch: Transitions) -> LossTerms:
        """The mini-batch loss (:func:`riskmarl.losses.offline_loss`) with gradients to the online net."""
        return self.loss_at(batch, self.sample_fractions(len(batch)))

    def loss_constants(self) -> dict[str, torch.Tensor]:
        """The tensors the loss reads besides the networks and the batch, by name: the conservative
        weight ``cql_alpha`` (0-d), the fixed head's fractions ``taus [N]`` and next-action weights
        ``next_weights [N]`` (where not the plain mean), the implicit head's ``acting_fractions
        [K]``. :class:`riskmarl.stacked.StackedLearner` stacks them, so that stacked runs may differ
        in alpha and xi."""
        out = {"cql_alpha": torch.tensor(float(self.config.cql_alpha), device=self.device)}
        if self.implicit:
            out["acting_fractions"] = self.acting_fractions
        else:
            out["taus"] = self.taus
            if self.next_weights is not None:
                out["next_weights"] = self.next_weights
        return out

    def loss_at(
        self,
        batch: Transitions,
        fractions: tuple[torch.Tensor, torch.Tensor] | None,
        constants: dict[str, torch.Tensor] | None = None,
    ) -> LossTerms:
        """:meth:`loss` with the implicit head's fractions given (:meth:`sample_fractions`): a pure
        function of the networks' parameters and its inputs, so that
        :class:`riskmarl.stacked.StackedLearner` can map it over stacked runs. ``constants``
        (:meth:`loss_constants`, one run's slice of the stacked ones) replace the learner's own;
        a ``cql_alpha`` tensor there must be > 0 exactly when the config's is."""
        self._constants = constants
        try:
            return self._loss_at(batch, fractions)
        finally:
            self._constants = None

    def _constant(self, name: str, own: Any) -> Any:
        given = getattr(self, "_constants", None)
        return own if given is None or name not in given else given[name]

    def _loss_at(self, batch: Transitions, fractions: tuple[torch.Tensor, torch.Tensor] | None) -> LossTerms:
        if self.has_action_masks and (batch.action_masks is None or batch.next_action_masks is None):
            raise DatasetError("action_masks: the env has action masks, the transitions hold none")
        if self.config.objective == "bc":
            return self._bc_loss(batch)
        if self.implicit:
            assert fractions is not None, "the implicit head needs its sampled fractions"
            return self._implicit_loss(batch, *fractions)
        values = self.net(batch.observations)  # [B, I, A, N]
        with torch.no_grad():
            target_next = self.target(batch.next_observations)  # [B, I, A, N]
            weights, next_masks = self._constant("next_weights", self.next_weights), batch.next_action_masks
            if weights is None and next_masks is None:
                next_actions = None
            else:  # the argmax of the training measure over the allowed next actions
                next_actions = masked_greedy_actions(target_next, weights, next_masks)
        return self._offline_loss(batch, values, target_next, self._constant("taus", self.taus), next_actions)

    def _implicit_loss(self, batch: Transitions, taus: torch.Tensor, target_taus: torch.Tensor) -> LossTerms:
        """IQN's loss: sampled fractions for the prediction and the target (Dabney et al. 2018, eq. (3))."""
        net, target = self.net, self.target
        assert isinstance(net, ImplicitQuantileMLP) and isinstance(target, ImplicitQuantileMLP)
        values = net(batch.observations, taus)  # [B, I, A, N]
        with torch.no_grad():
            psi = target.features(batch.next_observations)  # [I, B, H]
            # the measure at the K acting fractions
            w, bias = target.folded_head(self._constant("acting_fractions", self.acting_fractions))
            next_scores = torch.baddbmm(bias, psi, w)  # [I, B, A]
            if batch.next_action_masks is not None:  # the argmax over the allowed next actions
                next_scores = next_scores.masked_fill(~batch.next_action_masks.transpose(0, 1), float("-inf"))
            next_actions = next_scores.argmax(dim=-1).T  # [B, I]
            target_next = target.quantiles(psi, target_taus)  # [B, I, A, N']
        return self._offline_loss(batch, values, target_next, taus, next_actions, distributional=True)

    def _bc_loss(self, batch: Transitions) -> LossTerms:
        """Behaviour cloning (``objective="bc"``, :func:`riskmarl.baselines.bc_loss`): the network's N = 1
        outputs are each agent's logits; the greedy actor's argmax of them is the cloned mode."""
        logits = self.net(batch.observations).squeeze(-1)  # [B, I, A]
        ce = bc_loss(logits, batch.actions, batch.action_masks)
        zero = torch.zeros((), dtype=ce.dtype)
        return LossTerms(total=ce, td=ce.detach(), cql=zero)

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
        mixer, target_mixer = self._mixers(batch)
        counterfactual = cfg.cql_penalty == "counterfactual"
        terms = offline_loss(
            values,
            target_next,
            batch.actions,
            batch.rewards,
            batch.dones,
            taus=taus,
            gamma=cfg.gamma,
            mixing=cfg.mixing,
            cql_alpha=0.0 if counterfactual else self._constant("cql_alpha", cfg.cql_alpha),
            report_penalty=not counterfactual,
            huber_kappa=cfg.huber_kappa,
            next_actions=next_actions,
            distributional=distributional,
            quantile_loss=cfg.quantile_loss,
            central_reward=cfg.central_reward,
            masks=batch.action_masks,
            next_masks=batch.next_action_masks,
            mixer=mixer,
            target_mixer=target_mixer,
        )
        if not counterfactual:
            return terms
        return self._counterfactual_terms(batch, values, terms, mixer)

    def _counterfactual_terms(
        self, batch: Transitions, values: torch.Tensor, terms: LossTerms, mixer: Mixer | None
    ) -> LossTerms:
        """CFCQL's counterfactual penalty (:func:`riskmarl.baselines.counterfactual_penalty`) on the
        online mixed value, with the weights lambda_i of :func:`~riskmarl.baselines.cfcql_agent_weights`
        from the behaviour estimate (uniform 1/I at temperature 0): ``total = td/2 + alpha * penalty``."""
        cfg = self.config

        def mix_fn(v: torch.Tensor) -> torch.Tensor:
            return mix(v, cfg.mixing, mixer)

        cf = counterfactual_values(values, batch.actions, mix_fn, mix_per_index=True)
        n_agents = values.shape[1]
        if self.behaviour is None:
            weights = torch.full((n_agents,), 1.0 / n_agents, dtype=values.dtype, device=values.device)
        else:
            with torch.no_grad():
                logits = self.behaviour.logits(batch.observations)
            weights = cfcql_agent_weights(cf, logits, cfg.cfcql_temperature, batch.action_masks)
        over: Literal["mean", "sum"] = "sum" if cfg.quantile_loss == "published-code" else "mean"
        cql = counterfactual_penalty(
            values, batch.actions, mix_fn, weights, batch.action_masks, over_quantiles=over, counterfactual=cf
        )
        alpha = self._constant("cql_alpha", cfg.cql_alpha)
        return LossTerms(total=terms.total + alpha * cql, td=terms.td, cql=cql.detach())

    def _mixers(self, batch: Transitions) -> tuple[Mixer | None, Mixer | None]:
        """The online and target QMIX mixers bound to the batch's states and next states (qmix only)."""
        online, target = self.mixer, self.target_mixer
        if online is None or target is None:
            return None, None
        states, next_states = batch.global_states()
        return (lambda q: online(q, states)), (lambda q: target(q, next_states))

    def update(self, batch: Transitions) -> LossTerms:
        """One gradient step for every agent, then the soft target update.

        ``optimizer_reset_per_batch`` (an ablation reproducing the published centralised code's
        fresh Adam per mini-batch): Adam's state is discarded before the step, so that the step is
        a first Adam step, ``lr * g / (|g| + eps)`` per weight (``g`` after clipping). The
        checkpointed state is that of the last step; it is discarded before the next one, so a
        resumed run continues exactly.
        """
        if self.behaviour is not None:  # CFCQL's beta: one behaviour-cloning step on the same batch
            self.behaviour.update(batch.observations, batch.actions, batch.action_masks)
        terms = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        self.apply_gradients()
        return terms

    def apply_gradients(self) -> None:
        """The rest of :meth:`update` once the gradients are in ``.grad``: the per-agent clip (and the
        mixer's), the Adam step (after the ablation's reset) and the soft target update."""
        if self.config.grad_clip > 0:
            clip_grad_norm_per_agent_(self.params, self.config.grad_clip)
            if self.mixer_params:  # the mixer's gradient norm, clipped on its own
                torch.nn.utils.clip_grad_norm_(self.mixer_params, self.config.grad_clip)
        if self.config.optimizer_reset_per_batch:
            self.optimizer.state.clear()  # as a freshly built Adam: step 0, zero moments
        self.optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.target_params, self._online_params, self.config.target_tau)  # type: ignore[arg-type]
        self.updates += 1

    def train_epoch(self, data: Transitions, rng: np.random.Generator) -> dict[str, float]:
        """One pass over the data in a shuffled order; the transition-weighted mean of the loss terms."""
        n = len(data)
        order = torch.from_numpy(rng.permutation(n)).to(data.rewards.device)
        sums = torch.zeros(3, dtype=torch.float64, device=data.rewards.device)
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
        rows = torch.arange(0, n, max(1, -(-n // max_transitions)), device=data.rewards.device)
        total = 0.0
        for index in rows.split(self.config.batch_size):
            total += float(self.loss(data.batch(index)).total) * index.numel()
        return total / rows.numel()

    def actor(self) -> GreedyActor:
        """A greedy actor with the current weights on the training measure (eq. (19) / (22)),
        clipping its input to :attr:`obs_box` when there is one (``clip_observations``)."""
        cfg = self.config
        return GreedyActor(self.net, True, cfg.risk, cfg.risk_level, cfg.n_acting_fractions, self.obs_box)

    def policy(self, env_config: EnvConfig | PZEnvSpec, meta: dict[str, Any] | None = None) -> QPolicy:
        return QPolicy(
            copy.deepcopy(self.net).cpu(),
            env_config,
            self.config.risk_level,
            meta,
            risk=self.config.risk,
            n_acting_fractions=self.config.n_acting_fractions,
            obs_box=self.obs_box,
        )

    def state_dict(self) -> dict[str, Any]:
        state = {
            "model": {k: v.detach().cpu().clone() for k, v in self.net.state_dict().items()},
            "target": {k: v.detach().cpu().clone() for k, v in self.target.state_dict().items()},
            "optimizer": _on_cpu(self.optimizer.state_dict()),
            "updates": self.updates,
        }
        if self.implicit:
            state["fractions_rng"] = self.fractions.get_state()
        if self.mixer is not None and self.target_mixer is not None:
            state["mixer"] = {k: v.detach().cpu().clone() for k, v in self.mixer.state_dict().items()}
            state["target_mixer"] = {k: v.detach().cpu().clone() for k, v in self.target_mixer.state_dict().items()}
        if self.behaviour is not None:
            state["behaviour"] = self.behaviour.state_dict()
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
        if self.mixer is not None and self.target_mixer is not None:
            self.mixer.load_state_dict(state["mixer"])
            self.target_mixer.load_state_dict(state["target_mixer"])
        if self.behaviour is not None:
            self.behaviour.load_state_dict(state["behaviour"])
        box = state.get("obs_box")
        self.obs_box = None if box is None else (box[0].numpy(), box[1].numpy())


def _on_cpu(value: Any) -> Any:
    """``value`` (nested dicts, lists and tensors: an optimiser's state) with every tensor on the
    CPU (a CPU tensor is returned as it is, not copied)."""
    if isinstance(value, torch.Tensor):
        return value.cpu()
    if isinstance(value, dict):
        return {k: _on_cpu(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_on_cpu(v) for v in value)
    return value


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
                    bar.set_postfix(
                        loss=f"{row['loss']:.4g}", ret=f"{row['return_avg']:.4f}", viol=f"{row['violations_pct']:.1f}%"
                    )
            return run.finish()


def run_folder_lock(out_dir: str | os.PathLike[str]) -> Any:
    """The exclusive lock of a run folder (:mod:`riskmarl.locks`), held while a run writes it: a
    second run started into the same folder is refused instead of mixing its files with the first's."""
    return exclusive(out_dir, f"out: {os.fspath(out_dir)!r}", "wait for that run to end, or another folder")


def metrics_row(metrics: dict[str, float]) -> dict[str, float]:
    """The test metrics of one epoch as ``metrics.csv`` columns: every key of :data:`METRIC_KEYS`,
    NaN where the env does not report it (a PettingZoo env: no AoI or power, violations only
    with a violation key)."""
    nan = float("nan")
    return {key: metrics.get(key, nan) for key in METRIC_KEYS} | metrics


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
    "INITIAL_LOSS_TRANSITIONS",
    "METRICS_COLUMNS",
    "DivergenceWarning",
    "EnvShape",
    "OfflineLearner",
    "RunState",
    "TrainConfig",
    "Transitions",
    "check_device_name",
    "load_checkpoint",
    "policy_from_checkpoint",
    "resolve_device",
    "train",
    "train_config",
    "transitions_from",
    "validated_dataset",
]
