"""The one offline learner of the paper's ten algorithms.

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

The dataset is validated by :mod:`riskmarl.data` (:func:`~riskmarl.data.load_dataset`, or
:func:`~riskmarl.data.dataset.validate_dataset` for a dataset passed in memory); the learner only
converts its arrays to tensors (:func:`transitions_from`). The training loop that drives the
learner, its config and its run folder are :mod:`riskmarl.training`'s.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np
import torch

from riskmarl.algos import LearnerConfig
from riskmarl.baselines import (
    BehaviourCloner,
    bc_loss,
    cfcql_agent_weights,
    counterfactual_penalty,
    counterfactual_values,
)
from riskmarl.envs.config import EnvConfig
from riskmarl.errors import DatasetError
from riskmarl.evaluate import GreedyActor
from riskmarl.losses import LossTerms, Mixer, masked_greedy_actions, mix, offline_loss
from riskmarl.mixers import QMixer
from riskmarl.nets import ImplicitQuantileMLP, NetSpec, make_net
from riskmarl.optim import clip_grad_norm_per_agent_, make_adam
from riskmarl.policy import ObsBox, QPolicy
from riskmarl.risk import head_weights, parse_risk, quantile_midpoints

if TYPE_CHECKING:
    from riskmarl.data.dataset import OfflineDataset
    from riskmarl.envs.pz import PZEnvSpec


#: The initial loss is the mean over at most this many transitions, spread evenly over the dataset
#: (:meth:`OfflineLearner.mean_loss`; the reference of :mod:`riskmarl.training`'s divergence warning).
INITIAL_LOSS_TRANSITIONS = 1024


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
        #: The range the acting policy clips states to (``clip_observations``; set from the dataset
        #: by :func:`riskmarl.training.train`); None: the raw state.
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
            batch.rewards if cfg.reward_scale == 1.0 else batch.rewards * cfg.reward_scale,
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
        self.updates += 1
        every = self.config.target_update_every
        with torch.no_grad():
            if every == 0:  # the paper's soft update
                torch._foreach_lerp_(self.target_params, self._online_params, self.config.target_tau)  # type: ignore[arg-type]
            elif self.updates % every == 0:  # a hard copy every K steps
                torch._foreach_copy_(self.target_params, self._online_params)  # type: ignore[arg-type]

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


__all__ = [
    "INITIAL_LOSS_TRANSITIONS",
    "EnvShape",
    "OfflineLearner",
    "Transitions",
    "transitions_from",
]
