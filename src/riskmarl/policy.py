"""Greedy policies from per-agent value networks, and their file format.

A policy file is a ``torch.save`` dict with only tensors and plain values, so that it loads with
``torch.load(..., weights_only=True)``::

    {"format": "riskmarl-policy", "version": 1, "net": NetSpec.to_dict(),
     "risk_level": xi, "risk": "mean", "n_acting_fractions": 32,
     "obs_box": None or {"low": [...], "high": [...]},
     "state_dict": {...}, "env_config": EnvConfig.to_dict(), "meta": {...}}

(``risk``, ``n_acting_fractions`` and ``obs_box`` were added later; a file without them acts as
before: on ``mean``, or ``cvar:xi`` for a xi-scaled head, on the raw state.) ``obs_box``: the
per-feature range the policy clips its input state to before acting (the learner option
``clip_observations``: the range of the training dataset); None: the raw state.

A policy of a PettingZoo env has ``"env": PZEnvSpec.to_dict()`` in place of ``env_config`` (and a
network with ``per_agent_obs``). Every policy file is written by :func:`policy_blob` and read by
:func:`load_policy`: the learner's, the UAV behaviour policy and the PettingZoo behaviour policy
(:mod:`riskmarl.data.collect`, :mod:`riskmarl.data.pz_collect`). **Legacy layout**: PettingZoo
behaviour policies written before had ``"env_config": None`` and ``"observations": "per-agent"``
besides ``env``; they load as they are (``env`` wins, the extra key is ignored).

The greedy action of agent i maximises a risk measure of its return distribution (:mod:`riskmarl.risk`).
For the paper's fixed heads and their own measure this is the mean of the agent's N quantile values
(with N = 1, the Q-value): with quantile midpoints at xi (2 j - 1) / (2 N) that mean is the CVaR_xi
estimate of eq. (19). Any other measure the head can represent weights the quantiles by the
measure's bin weights; an implicit head takes any measure, at its K acting fractions. Under value
decomposition the joint value's measure is a weighted sum over shared fractions of the summed
per-agent quantiles, so it is maximised by each agent maximising its own: acting stays decentralised.
(A QMIX mixer is monotonic in every agent's value, so the same holds for its mean; the mixer is
a training device and is not part of a policy.)

Observations are the shared state ``[B, S]`` (the UAV env: every agent sees the full state) or,
for a network with ``NetSpec.per_agent_obs``, per-agent observations ``[B, I, O]``. An optional
``masks [B, I, A]`` bool (True: allowed) restricts each agent's argmax to its allowed actions; an
agent with no allowed action (one that is done) gets action 0.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from riskmarl.envs.config import EnvConfig
from riskmarl.envs.meta import env_meta
from riskmarl.envs.pz import PZEnvSpec, fill_agent_rows
from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.io import atomic_torch_save
from riskmarl.nets import AgentMLP, BatchedLinear, ImplicitQuantileMLP, NetSpec, input_layer, make_net
from riskmarl.risk import RiskMeasure, check_measure_fits, greedy_actions, head_weights, parse_risk

POLICY_FORMAT = "riskmarl-policy"
POLICY_VERSION = 1
#: K of an implicit head's acting fractions when a file does not say.
DEFAULT_ACTING_FRACTIONS = 32

Net = AgentMLP | ImplicitQuantileMLP
#: ``(low, high)``: the per-feature range an actor clips its input state to (each ``[S]``; with
#: per-agent observations ``[O]`` for every agent alike or ``[I, O]`` per agent).
ObsBox = tuple[np.ndarray, np.ndarray]


def default_risk(risk_level: float) -> str:
    """The measure a head acts on by default: ``mean``, or ``cvar:xi`` for a xi-scaled head (eq. (19))."""
    return "mean" if risk_level >= 1.0 else f"cvar:{risk_level:g}"


def check_risk_for(net: Net, measure: RiskMeasure, risk_level: float) -> None:
    """Raise :class:`~riskmarl.errors.ConfigError` unless the head of ``net`` can act on ``measure``:
    an implicit head takes any measure; a fixed head only one inside its xi-tail
    (:func:`riskmarl.risk.check_measure_fits`)."""
    if isinstance(net, AgentMLP):
        check_measure_fits(measure, net.spec.n_quantiles, risk_level)


class GreedyActor:
    """Greedy joint actions of a network: ``actor(obs [B, S], masks=None) -> actions [B, I]`` (int64).

    ``obs [B, I, O]`` for a network with per-agent observations (``NetSpec.per_agent_obs``);
    ``masks [B, I, A]`` bool (True: allowed; None: all): masked actions are never chosen.

    The action of agent i maximises the measure ``risk`` of its return distribution. For a fixed
    head that is ``sum_j w_j theta_j(s, a)`` with the measure's bin weights (the plain mean of the N
    quantiles for the head's own measure: the CVaR_xi estimate of eq. (19), with N = 1 its Q-value;
    ``risk None`` means that); for an implicit head the mean of its values at the measure's K acting
    fractions. Both are linear in the output layer, so ``fold_quantiles=True`` (the default) folds
    the weights into it once and each step computes A outputs instead of A x N: the same function up
    to float rounding. An implicit head is always folded (``fold_quantiles=False`` computes the K
    values and averages them, for checking). ``obs_box`` (``(low, high)``, each ``[S]``): every
    observation is clipped to it first (None: the raw state). The weights are copied at
    construction: build a new actor after the network changes.
    """

    def __init__(
        self,
        net: Net,
        fold_quantiles: bool = True,
        risk: str | RiskMeasure | None = None,
        risk_level: float = 1.0,
        n_acting_fractions: int = DEFAULT_ACTING_FRACTIONS,
        obs_box: ObsBox | None = None,
    ) -> None:
        spec = net.spec
        self.per_agent_obs = spec.per_agent_obs
        n_box = spec.n_agents if spec.per_agent_obs else None
        self._box = None if obs_box is None else check_obs_box(obs_box, spec.in_dim, n_box)
        self.net = net
        self.n_agents, self.n_actions = spec.n_agents, spec.n_actions
        self.fold_quantiles = fold_quantiles
        self.measure = None if risk is None else parse_risk(risk)
        self.implicit = isinstance(net, ImplicitQuantileMLP)
        with torch.no_grad():
            layers = [m for m in net.hidden if isinstance(m, BatchedLinear)]
            self._hidden = [(m.weight.detach().clone(), m.bias.detach().clone()) for m in layers]
            if spec.agent_id:  # the one-hot agent index folded into the first layer's bias
                w0, b0 = input_layer(layers[0], spec)
                self._hidden[0] = (w0.detach().clone(), b0.detach().clone())
            self._weights: torch.Tensor | None = None  # a fixed head's bin weights (None: the plain mean)
            if isinstance(net, ImplicitQuantileMLP):
                measure = self.measure or parse_risk("mean")
                self._fractions = measure.acting_fractions(n_acting_fractions)  # [K]
                self._head_w, self._head_b = net.folded_head(self._fractions)
            else:
                if self.measure is not None:
                    self._weights = head_weights(self.measure, spec.n_quantiles, risk_level)
                if fold_quantiles:
                    self._head_w, self._head_b = net.folded_head(self._weights)  # [I, H, A], [I, 1, A]
                else:
                    self._head_w, self._head_b = net.head.weight.detach().clone(), net.head.bias.detach().clone()
        self._n_quantiles = spec.n_quantiles
        #: The device of the weights (``TrainConfig.device``): observations move there, actions back.
        self.device = self._head_w.device
        if self._box is not None and self.device.type != "cpu":
            self._box = (self._box[0].to(self.device), self._box[1].to(self.device))

    def _forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs [B, S] (or [B, I, O]) -> [I, B, A]`` (folded) or ``[I, B, A * N]``."""
        if self.per_agent_obs:
            assert obs.dim() == 3 and obs.shape[1] == self.n_agents, f"obs: expected [B, I, O]: {tuple(obs.shape)}"
            x = obs.transpose(0, 1)  # [I, B, O]
        else:
            assert obs.dim() == 2, f"obs: expected [B, S] (the shared state), found {tuple(obs.shape)}"
            x = obs.unsqueeze(0).expand(self.n_agents, obs.shape[0], obs.shape[-1])  # [I, B, S]
        for w, b in self._hidden:
            x = torch.relu(torch.baddbmm(b, x, w))  # [I, B, H]
        return torch.baddbmm(self._head_b, x, self._head_w)

    def _values(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs [B, S] -> [B, I, A, N]`` (unfolded fixed heads) or ``[B, I, A, K]`` (implicit heads)."""
        if self.implicit:
            assert isinstance(self.net, ImplicitQuantileMLP)
            taus = self._fractions.unsqueeze(0).expand(obs.shape[0], -1)
            return self.net(obs, taus)
        out = self._forward(obs)  # [I, B, A N]
        return out.view(self.n_agents, obs.shape[0], self.n_actions, self._n_quantiles).permute(1, 0, 2, 3)

    def _unfolded_scores(self, obs: torch.Tensor) -> torch.Tensor:
        values = self._values(obs)
        if self._weights is None:
            return values.mean(dim=-1)
        return (values * self._weights).sum(dim=-1)

    def _clip(self, obs: torch.Tensor) -> torch.Tensor:
        if self._box is None:
            return obs
        return torch.clamp(obs, self._box[0], self._box[1])

    @torch.inference_mode()
    def scores(self, obs: torch.Tensor, masks: torch.Tensor | None = None) -> torch.Tensor:
        """``obs [B, S] (or [B, I, O]) -> [B, I, A]``: each action's value of the measure;
        ``masks [B, I, A]``: masked actions score ``-inf``."""
        return self._masked_scores(self._clip(obs), masks)

    def _masked_scores(self, obs: torch.Tensor, masks: np.ndarray | torch.Tensor | None) -> torch.Tensor:
        out = self._forward(obs).permute(1, 0, 2) if self.fold_quantiles else self._unfolded_scores(obs)  # [B, I, A]
        return out if masks is None else out.masked_fill(~self._mask_tensor(masks, out.shape), float("-inf"))

    @staticmethod
    def _mask_tensor(masks: np.ndarray | torch.Tensor, shape: tuple[int, ...] | torch.Size) -> torch.Tensor:
        m = masks if isinstance(masks, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(masks, dtype=np.bool_))
        assert tuple(m.shape) == tuple(shape), f"masks: expected {tuple(shape)} (B, I, A), found {tuple(m.shape)}"
        return m.to(torch.bool)

    @torch.inference_mode()
    def __call__(self, obs: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray:
        obs_t = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
        if self.device.type != "cpu":
            obs_t = obs_t.to(self.device)
        obs_t = self._clip(obs_t)
        if masks is not None:  # the argmax over the allowed actions (all masked: action 0)
            m = self._mask_tensor(masks, (*obs_t.shape[:1], self.n_agents, self.n_actions)).to(self.device)
            return _numpy(self._masked_scores(obs_t, m).argmax(dim=-1))
        if self.fold_quantiles:  # [I, B, A] -> [B, I]
            # max().indices: the first maximal index, like argmax, and faster on CPU
            return _numpy(self._forward(obs_t).max(dim=-1).indices.T)
        if self._weights is None and not self.implicit:
            return _numpy(greedy_actions(self._values(obs_t)))
        return _numpy(self._unfolded_scores(obs_t).argmax(dim=-1))


def _numpy(actions: torch.Tensor) -> np.ndarray:
    """Actions on any device as a numpy int64 array."""
    return actions.cpu().numpy().astype(np.int64)


class QPolicy:
    """A greedy multi-agent policy: ``act(obs [B, state_dim], masks=None) -> actions [B, I]`` (numpy int64).

    ``obs [B, I, O]`` for a network with per-agent observations; ``masks [B, I, A]`` bool.

    ``risk``: the measure it acts on (default :func:`default_risk`); :meth:`with_risk` gives the
    same model acting on another measure, checked against the head (deployment-time risk).
    ``obs_box``: the ``(low, high)`` range every input state is clipped to before acting (the
    learner option ``clip_observations``); None: the raw state.
    """

    def __init__(
        self,
        net: Net,
        env_config: EnvConfig | PZEnvSpec,
        risk_level: float = 1.0,
        meta: dict[str, Any] | None = None,
        risk: str | RiskMeasure | None = None,
        n_acting_fractions: int = DEFAULT_ACTING_FRACTIONS,
        obs_box: ObsBox | None = None,
    ) -> None:
        self.net = net.eval()
        #: The environment it acts in: the UAV scenario, or a PettingZoo env's spec.
        self.env: EnvConfig | PZEnvSpec = env_config
        self.risk_level = risk_level
        self.meta = dict(meta or {})
        self.measure = parse_risk(default_risk(risk_level) if risk is None else risk)
        self.n_acting_fractions = int(n_acting_fractions)
        n_box = net.spec.n_agents if net.spec.per_agent_obs else None
        box = None if obs_box is None else check_obs_box(obs_box, net.spec.in_dim, n_box)
        self.obs_box: ObsBox | None = None if box is None else (box[0].numpy(), box[1].numpy())
        check_risk_for(net, self.measure, risk_level)
        self._actor: GreedyActor | None = None

    @property
    def env_config(self) -> EnvConfig:
        """The UAV scenario it acts in; ConfigError for a policy of a PettingZoo env (:attr:`env_spec`)."""
        if not isinstance(self.env, EnvConfig):
            raise ConfigError(
                f"policy: acts in the PettingZoo env {self.env.ref.text()}, not in a UAV scenario; "
                "allowed here: a policy trained on a UAV dataset"
            )
        return self.env

    @property
    def env_spec(self) -> PZEnvSpec | None:
        """The PettingZoo env's spec it acts in (None: a UAV scenario)."""
        return None if isinstance(self.env, EnvConfig) else self.env

    @property
    def risk(self) -> str:
        """The spec of the measure this policy acts on."""
        return self.measure.spec

    @property
    def head(self) -> str:
        """``fixed`` or ``implicit``."""
        return self.net.spec.head

    def with_risk(self, risk: str | RiskMeasure) -> QPolicy:
        """The same network acting on ``risk``; a measure the head cannot represent raises ConfigError."""
        return QPolicy(self.net, self.env, self.risk_level, self.meta, risk, self.n_acting_fractions, self.obs_box)

    def actor(self, fold_quantiles: bool = True) -> GreedyActor:
        """A batched greedy actor on this policy's measure (the measure folded into the output layer)."""
        if fold_quantiles and self._actor is not None:
            return self._actor
        actor = GreedyActor(
            self.net, fold_quantiles, self.measure, self.risk_level, self.n_acting_fractions, self.obs_box
        )
        if fold_quantiles:
            self._actor = actor
        return actor

    def act(self, obs: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray:
        """Greedy joint actions: ``obs [B, state_dim]`` (float, the env's state, one row per
        episode) -> ``[B, I]`` int64, agent i's action ``device * 5 + direction``
        (:class:`riskmarl.envs.VectorUAVEnv` decodes it). Each agent maximises this policy's risk
        measure (:attr:`risk`) of its value distribution; the state is first clipped to
        :attr:`obs_box` when there is one. For a PettingZoo observation dict use
        :class:`ParallelPolicy`. A network with per-agent observations takes ``obs [B, I, O]``;
        ``masks [B, I, A]`` bool (True: allowed): masked actions are never chosen."""
        return self.actor()(obs, masks)

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the policy file atomically (:func:`riskmarl.io.atomic_torch_save`)."""
        atomic_torch_save(policy_blob(self), path)


class ParallelPolicy:
    """A :class:`QPolicy` for its env's PettingZoo ``ParallelEnv`` API: ``policy(observations,
    infos=None) -> actions``, both dicts keyed by agent name, one action for every agent in
    ``observations`` (an agent that has left the episode is absent from both; with ``env`` given,
    every agent not in ``env.agents`` is, such as one whose final observation the last step returned).

    The agents are the policy's env's (:func:`riskmarl.envs.meta.env_meta`: ``uav_0 .. uav_{I-1}``
    for the UAV world, ``possible_agents`` of a PettingZoo env); ``agents`` renames them, matched by
    position. How the dict becomes the network's input follows the network:

    - **shared state** (the UAV world: every agent observes the full state): the joint action is
      computed once from any agent's observation (they must be equal; this is checked);
    - **per-agent observations** (``NetSpec.per_agent_obs``, a PettingZoo env's policy): one
      ``[1, I, O]`` row as the env's test episodes build it (:func:`riskmarl.envs.pz.fill_agent_rows`:
      each observation flattened and zero-padded to ``O``; a dict observation read as its
      ``observation`` entry and its ``action_mask``), and the env's action masks where it gives
      them: from the observations, from ``infos[agent]["action_mask"]`` (pass ``infos``), or from
      ``env.action_mask(agent)`` (pass the ``env``). An agent absent from ``observations`` gets a
      zero row that allows only action 0, as in the test episodes, and no action.

    ``env`` (optional, the env being played): where method masks are read and, when an observation
    has to be flattened, its space (without it a copy of the policy's env is built for the spaces)::

        env = riskmarl.envs.make("paper-2uav")  # a PettingZoo env: policy.env_spec.ref.make(), once you
                                                # trust it (riskmarl.envs.pz.trust_env; docs/security.md)
        policy = ParallelPolicy(load_policy("runs/ccqr/policy.pt"))
        obs, infos = env.reset(seed=0)
        while env.agents:
            obs, rewards, terms, truncs, infos = env.step(policy(obs, infos))
    """

    def __init__(self, policy: QPolicy, agents: list[str] | None = None, env: Any = None) -> None:

        n = policy.net.spec.n_agents
        self.policy = policy
        self.agents = list(agents) if agents is not None else list(env_meta(policy.env).agents)
        if len(self.agents) != n:
            raise ConfigError(f"agents: {len(self.agents)} names for a policy of {n} agents; allowed: {n} names")
        self._index = {agent: k for k, agent in enumerate(self.agents)}
        self.env = env
        self.per_agent = policy.net.spec.per_agent_obs
        spec = policy.env_spec
        if self.per_agent and spec is None:
            raise ConfigError(
                "policy: a network with per-agent observations needs its env's spec; found a UAV scenario"
            )
        if spec is not None and spec.mask_source == "method" and env is None:
            raise ConfigError(
                f"env: {spec.ref.text()} gives its action masks by env.action_mask(agent); allowed: "
                "ParallelPolicy(policy, env=THE_ENV)"
            )
        if spec is not None:
            sizes = np.asarray(spec.action_sizes)
            #: The mask of an agent the env gives none: its own actions (padded actions never).
            self._own = np.arange(spec.n_actions)[None, :] < sizes[:, None]  # [I, A]

    def __call__(self, observations: dict[str, Any], infos: dict[str, Any] | None = None) -> dict[str, int]:
        if not observations:
            return {}
        unknown = sorted(set(observations) - set(self.agents))
        if unknown:
            raise ConfigError(f"observations: unknown agents {unknown}; allowed: {self.agents}")
        if self.env is not None:  # an agent that has just left still has its final observation
            live = set(self.env.agents)
            observations = {agent: obs for agent, obs in observations.items() if agent in live}
            if not observations:
                return {}
        joint = self._per_agent(observations, infos) if self.per_agent else self._shared(observations)  # [I]
        return {agent: int(joint[self._index[agent]]) for agent in observations}

    def _shared(self, observations: dict[str, Any]) -> np.ndarray:
        states = [np.asarray(o, dtype=np.float32) for o in observations.values()]
        state = states[0]
        if any(not np.array_equal(s, state) for s in states[1:]):
            raise ConfigError(
                "observations: the agents' observations differ; this policy expects the shared full state"
            )
        return self.policy.act(state[None, :])[0]

    def _per_agent(self, observations: dict[str, Any], infos: dict[str, Any] | None) -> np.ndarray:

        spec = self.policy.env_spec
        assert spec is not None
        if spec.mask_source == "info" and infos is None:
            raise ConfigError(
                f"infos: {spec.ref.text()} gives its action masks in infos[agent]['action_mask']; allowed: "
                "policy(observations, infos)"
            )
        obs = np.zeros((1, spec.n_agents, spec.obs_dim), dtype=np.float32)
        masks = np.zeros((1, spec.n_agents, spec.n_actions), dtype=bool)
        masks[0, :, 0] = True  # agents that have left: only action 0
        env = self.env if self.env is not None else _SpacesOf(spec)
        try:
            fill_agent_rows(spec, self._index, self._own, env, observations, infos or {}, obs[0], masks[0])
        except (ValueError, TypeError, KeyError) as exc:
            raise ConfigError(
                f"observations: do not fit {spec.ref.text()} ({type(exc).__name__}: {str(exc)[:100]}); allowed: "
                f"the observations of that env, of sizes {list(spec.obs_sizes)}"
            ) from None
        return self.policy.act(obs, masks)[0]


class _SpacesOf:
    """The observation spaces of a PettingZoo env's spec, from a copy built on first use (what
    :func:`~riskmarl.envs.pz.fill_agent_rows` reads of an env to flatten an observation)."""

    def __init__(self, spec: PZEnvSpec) -> None:
        self.spec = spec
        self._env: Any = None

    def observation_space(self, agent: str) -> Any:
        if self._env is None:
            self._env = self.spec.ref.make()
        return self._env.observation_space(agent)


def check_obs_box(box: Any, state_dim: int, n_agents: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """``(low, high)`` as two float32 tensors ``[state_dim]`` with ``low <= high``, or ConfigError.

    ``n_agents`` (per-agent observations of size ``state_dim``): ``[I, state_dim]`` bounds, one
    range per agent, are accepted too (and returned with that shape)."""
    try:
        low, high = (torch.as_tensor(np.asarray(v, dtype=np.float32)).reshape(-1) for v in box)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"obs_box: {str(exc)[:100]}; allowed: (low, high), each {state_dim} numbers") from None
    if n_agents is not None and low.numel() == high.numel() == n_agents * state_dim != state_dim:
        low, high = low.view(n_agents, state_dim), high.view(n_agents, state_dim)
    elif low.numel() != state_dim or high.numel() != state_dim:
        raise ConfigError(f"obs_box: {low.numel()} and {high.numel()} bounds for a {state_dim}-dimensional state")
    if not bool(torch.all(low <= high)) or not bool(torch.all(torch.isfinite(low) & torch.isfinite(high))):
        raise ConfigError("obs_box: every low must be finite and at most its high")
    return low, high


def observation_box(observations: np.ndarray, next_observations: np.ndarray) -> ObsBox:
    """The per-feature range ``(min, max)`` over a dataset's observations and next observations
    (each ``[T, S]``, or per-agent ``[T, I, O]``: then ``[I, O]``, a range per agent): the box
    :class:`GreedyActor` clips to under ``clip_observations``."""
    low = np.minimum(observations.min(axis=0), next_observations.min(axis=0)).astype(np.float32)
    high = np.maximum(observations.max(axis=0), next_observations.max(axis=0)).astype(np.float32)
    return low, high


def policy_blob(policy: QPolicy) -> dict[str, Any]:
    """The dict a policy file holds (see the module docstring)."""
    box = policy.obs_box
    return {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "net": policy.net.spec.to_dict(),
        "risk_level": float(policy.risk_level),
        "risk": policy.risk,
        "n_acting_fractions": int(policy.n_acting_fractions),
        "obs_box": None if box is None else {"low": box[0].tolist(), "high": box[1].tolist()},
        "state_dict": {k: v.detach().cpu() for k, v in policy.net.state_dict().items()},
        **_env_entry(policy.env),
        "meta": dict(policy.meta),
    }


def _env_entry(env: EnvConfig | PZEnvSpec) -> dict[str, Any]:
    """How a policy file names its environment: ``env_config`` (a UAV scenario) or ``env`` (a
    PettingZoo env's :class:`~riskmarl.envs.pz.PZEnvSpec`)."""
    if isinstance(env, EnvConfig):
        return {"env_config": env.to_dict()}
    return {"env": env.to_dict()}


def stored_env(blob: dict[str, Any]) -> EnvConfig | PZEnvSpec:
    """The environment of a policy file's or checkpoint's dict (``env`` or ``env_config``)."""
    if blob.get("env") is not None:
        return PZEnvSpec.from_dict(blob["env"])
    return EnvConfig.from_dict(blob["env_config"])


def policy_bytes(policy: QPolicy) -> bytes:
    """The bytes of a policy file, serialised in memory (for a writer that places them itself)."""
    buf = io.BytesIO()
    torch.save(policy_blob(policy), buf)
    return buf.getvalue()


def save_policy(
    path: str | os.PathLike[str],
    net: Net,
    env_config: EnvConfig | PZEnvSpec,
    risk_level: float = 1.0,
    meta: dict[str, Any] | None = None,
    risk: str | None = None,
    n_acting_fractions: int = DEFAULT_ACTING_FRACTIONS,
    obs_box: ObsBox | None = None,
) -> None:
    """Write a policy file of ``net`` atomically (``QPolicy(...).save(path)``)."""
    QPolicy(net, env_config, risk_level, meta, risk, n_acting_fractions, obs_box).save(path)


def _load_weights_only(path: Path, what: str) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # unpickling errors, truncated files, foreign pickles
        raise CheckpointError(f"{path}: not a riskmarl {what} ({type(exc).__name__}: {str(exc)[:120]})") from None


def read_format_tag(path: str | os.PathLike[str], what: str = "policy file or checkpoint") -> str | None:
    """The ``"format"`` tag of a riskmarl file (``riskmarl-policy``, ``riskmarl-checkpoint``, ...).

    Loads with ``torch.load(weights_only=True)``; ``None`` when the file holds no dict with a
    string tag. A missing or unreadable file raises :class:`CheckpointError` naming ``what`` it
    should have been.
    """
    blob = _load_weights_only(Path(path), what)
    tag = blob.get("format") if isinstance(blob, dict) else None
    return tag if isinstance(tag, str) else None


def load_tagged(path: str | os.PathLike[str], fmt: str, version: int, what: str) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` of a dict tagged ``{"format": fmt, "version": version}``.

    There is no fallback to full unpickling: a missing, truncated or foreign file (or one of
    another format or version) raises :class:`CheckpointError` naming the file and ``what`` it
    should have been.
    """
    path = Path(path)
    blob = _load_weights_only(path, what)
    if not isinstance(blob, dict) or blob.get("format") != fmt:
        found = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise CheckpointError(f"{path}: format: expected {fmt!r}, found {repr(found)[:100]}")
    if blob.get("version") != version:
        raise CheckpointError(f"{path}: version: expected {version}, found {repr(blob.get('version'))[:100]}")
    return blob


def _stored_box(stored: Any) -> ObsBox | None:
    if stored is None:
        return None
    return np.asarray(stored["low"], dtype=np.float32), np.asarray(stored["high"], dtype=np.float32)


def load_policy(path: str | os.PathLike[str]) -> QPolicy:
    """Load a policy file (``weights_only=True``, no fallback); a foreign file raises CheckpointError.

    The network's shape (hidden widths, head, per-agent observations) is read from the file's
    ``net``; the legacy PettingZoo behaviour-policy layout (module docstring) loads too."""
    blob = load_tagged(path, POLICY_FORMAT, POLICY_VERSION, "policy file")
    try:
        net = make_net(NetSpec.from_dict(blob["net"]))
        net.load_state_dict(blob["state_dict"])
        return QPolicy(
            net,
            stored_env(blob),
            float(blob.get("risk_level", 1.0)),
            blob.get("meta"),
            blob.get("risk"),
            int(blob.get("n_acting_fractions", DEFAULT_ACTING_FRACTIONS)),
            _stored_box(blob.get("obs_box")),
        )
    except (KeyError, TypeError, RuntimeError, ValueError, ConfigError) as exc:
        raise CheckpointError(f"{path}: inconsistent policy file ({type(exc).__name__}: {str(exc)[:160]})") from None
