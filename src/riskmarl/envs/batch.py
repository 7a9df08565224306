"""One multi-agent batch env interface: E copies of an environment stepped together.

Everything above the env layer (evaluation, tail diagnostics, the risk frontier, collection)
steps an environment through :class:`BatchEnv` and reads what differs between environments
from its :class:`~riskmarl.envs.meta.EnvMeta` and from the arrays it returns, never from its kind.
:func:`make_batch_env` builds one: the UAV grid world natively (:class:`UAVBatchEnv`, over
:class:`~riskmarl.envs.uav.VectorUAVEnv`), any PettingZoo ``ParallelEnv`` through the adapter
(:class:`PZBatchEnv`, over :class:`~riskmarl.envs.pz.VectorEnv`).

The arrays (``E`` copies, ``I`` agents in :attr:`EnvMeta.agents` order, ``O`` observation
entries, ``S`` state entries, ``A`` actions):

- :class:`Batch`: ``obs [E, I, O]`` float32, ``state [E, S]`` float32, ``mask [E, I, A]`` bool
  (None: every action allowed) and ``active [E, I]`` bool (None: every agent acts). Where every
  agent observes the full state (:attr:`BatchEnv.shared_obs`, the UAV world), ``obs`` is the
  state broadcast to each agent, a read-only view (no copy, built only when read), and a policy
  acts on ``state``.
- :class:`StepResult` of :meth:`BatchEnv.step`: the next ``batch``; ``rewards [E]``, the
  training reward (what datasets store); ``report_rewards [E]``, what reports sum into an
  episode's return (the UAV world: the paper's test reward ``-(mean AoI) - (lambda sum P +
  penalties) / I``; elsewhere the team reward, the sum of the agents' rewards);
  ``terminated [E]``, ``truncated [E]``; ``violation [E, I]`` bool, the per-agent flag named by
  :attr:`EnvMeta.violation_key` (the UAV world: ``in_risk_region``; a PettingZoo env:
  ``infos[agent][KEY]``, a missing key false), None where the env has no violation key;
  ``metrics``, the env's own per-step quantities (arrays with a leading ``E`` axis; the UAV world:
  ``mean_aoi, sum_power, sum_power_w, penalty`` [E] and ``risk_event`` [E, I]; none elsewhere);
  ``infos``, a PettingZoo env's per-copy info dicts (None for the UAV world).
- :attr:`BatchEnv.done` ``[E]``: the copies whose episode has ended. Copies are never reset
  automatically; a copy that has ended stays ended (zero rewards, no violations) until the next
  :meth:`BatchEnv.reset`. The UAV world's copies all end together, at ``episode_length``.
- :attr:`BatchEnv.step_metrics`: how reports average the env's own metrics over test steps
  (:class:`StepMetric`); :attr:`BatchEnv.max_steps`: the episode length where it is known
  (None: episodes end when the env says so); :meth:`BatchEnv.positions`: the agents' grid cells
  ``[E, I, 2]`` where the env has them (None elsewhere), read only when asked for.

``reset(seed)`` with an integer ``s`` gives copy ``e`` the seed ``s + e``; a sequence of ``E``
seeds gives each copy its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from riskmarl.envs.config import EnvConfig
from riskmarl.envs.meta import UAV_VIOLATION_KEY, EnvMeta, env_meta
from riskmarl.errors import ConfigError

if TYPE_CHECKING:
    from riskmarl.envs.pz import PZBatch, PZEnvSpec, VectorEnv
    from riskmarl.envs.uav import VectorUAVEnv

#: A seed for :meth:`BatchEnv.reset`: an integer (copy e gets ``seed + e``) or one per copy.
Seeds = int | np.ndarray | list[int]


class Batch:
    """What the agents of E copies see (module docstring). ``Batch(obs, state, mask, active)``;
    where every agent observes the state, ``Batch(None, state, agents=I)``: ``obs`` is then the
    state broadcast to the ``I`` agents, built on first use only (a policy of such an env acts on
    ``state``, and a rollout never builds it)."""

    __slots__ = ("_agents", "_obs", "active", "mask", "state")

    def __init__(
        self,
        obs: np.ndarray | None,
        state: np.ndarray,
        mask: np.ndarray | None = None,
        active: np.ndarray | None = None,
        agents: int = 0,
    ) -> None:
        self._obs = obs  # [E, I, O] float32; None: the state broadcast to ``agents`` agents
        self.state = state  # [E, S] float32
        self.mask = mask  # [E, I, A] bool; None: every action allowed
        self.active = active  # [E, I] bool; None: every agent acts
        self._agents = agents

    @property
    def obs(self) -> np.ndarray:
        """``[E, I, O]`` float32 (a read-only broadcast view of ``state`` where it is shared)."""
        if self._obs is None:
            self._obs = shared_view(self.state, self._agents)
        return self._obs

    def acting(self) -> Batch:
        """What the agents act on at the next step: agents that have left get zero observations
        and only action 0 (as the datasets store them; without masks, every action stays allowed:
        the env ignores theirs); the batch itself where every agent acts."""
        if self.active is None or self.active.all():
            return self
        gone = ~self.active
        obs = np.array(self.obs)
        obs[gone] = 0.0
        mask = None
        if self.mask is not None:
            mask = self.mask.copy()
            mask[gone] = False
            mask[gone, 0] = True
        return Batch(obs, self.state, mask, self.active)


def shared_view(state: np.ndarray, n_agents: int) -> np.ndarray:
    """The state ``[E, S]`` broadcast to ``[E, I, S]``, read-only (stride 0 along the agents; built
    directly where ``state`` is contiguous, a tenth of ``np.broadcast_to``'s cost)."""
    shape = (state.shape[0], n_agents, state.shape[1])
    if not state.flags.c_contiguous:
        return np.broadcast_to(state[:, None, :], shape)
    obs = np.ndarray(shape, state.dtype, buffer=state, strides=(state.strides[0], 0, state.strides[1]))
    obs.flags.writeable = False
    return obs


@dataclass(slots=True)
class StepResult:
    """One step of E copies (module docstring)."""

    batch: Batch
    rewards: np.ndarray  # [E] the training reward
    report_rewards: np.ndarray  # [E] what reports sum into returns
    terminated: np.ndarray  # [E] bool
    truncated: np.ndarray  # [E] bool
    violation: np.ndarray | None  # [E, I] bool, None without a violation key
    metrics: dict[str, np.ndarray]  # the env's own per-step quantities, leading axis E
    infos: list[dict[str, Any]] | None = None  # a PettingZoo env's info dicts per copy


@dataclass(frozen=True)
class StepMetric:
    """A metric reports average over test steps: ``name`` is ``factor`` times the mean over every
    test step of the step metric ``record`` (``record`` None: ``name`` itself)."""

    name: str
    record: str | None = None
    factor: float = 1

    @property
    def source(self) -> str:
        return self.name if self.record is None else self.record


@runtime_checkable
class BatchEnv(Protocol):
    """E copies of an environment stepped together (module docstring)."""

    meta: EnvMeta
    num_envs: int
    obs_dim: int
    state_dim: int
    n_actions: int
    shared_obs: bool
    max_steps: int | None
    step_metrics: tuple[StepMetric, ...]

    @property
    def done(self) -> np.ndarray: ...

    def reset(self, seed: Seeds) -> Batch: ...

    def step(self, actions: np.ndarray) -> StepResult: ...

    def positions(self) -> np.ndarray | None: ...

    def close(self) -> None: ...


# ---------------------------------------------------------------------------------------- UAV world
#: The UAV world's per-step metrics (``VectorUAVEnv`` info arrays) carried in :attr:`StepResult.metrics`.
UAV_STEP_KEYS = ("mean_aoi", "sum_power", "sum_power_w", "penalty", "risk_event")


class UAVBatchEnv:
    """The UAV grid world as a :class:`BatchEnv`: a thin layer over a
    :class:`~riskmarl.envs.uav.VectorUAVEnv` without auto-reset. Every agent observes the full
    state (``shared_obs``); the step's arrays are the env's own (no copies)."""

    shared_obs = True

    def __init__(self, config: EnvConfig, num_envs: int = 1) -> None:
        # lazy: import cost: each env kind's module (gymnasium, PettingZoo) only when that kind is built
        from riskmarl.envs.uav import VectorUAVEnv

        self.config = config
        self.venv: VectorUAVEnv = VectorUAVEnv(config, num_envs=num_envs, autoreset=False)
        self.meta = env_meta(config)
        self.num_envs = self.venv.num_envs
        self.obs_dim = self.state_dim = config.state_dim
        self.n_actions = config.n_actions
        self.max_steps: int | None = config.episode_length
        self.step_metrics: tuple[StepMetric, ...] = (
            StepMetric("mean_aoi"),
            StepMetric("sum_aoi", "mean_aoi", config.n_devices),
            StepMetric("sum_power_w"),
            StepMetric("sum_power"),
        )
        self._done = np.ones(self.num_envs, dtype=bool)
        self._agents = config.n_uavs

    @property
    def done(self) -> np.ndarray:
        return self._done

    def _batch(self, state: np.ndarray) -> Batch:
        """The state ``[E, S]``; ``obs``, its view broadcast to ``[E, I, S]``, is built when read."""
        return Batch(None, state, agents=self._agents)

    def reset(self, seed: Seeds, options: dict[str, Any] | None = None) -> Batch:
        """New episodes in every copy (:meth:`VectorUAVEnv.reset`; ``options`` as there)."""
        state, _ = self.venv.reset(seed=seed, options=options)
        self._done = np.zeros(self.num_envs, dtype=bool)
        return self._batch(state)

    def step(self, actions: np.ndarray) -> StepResult:
        state, rewards, terminated, truncated, info = self.venv.step(actions)
        self._done = terminated | truncated
        return StepResult(
            batch=self._batch(state),
            rewards=rewards,
            report_rewards=info["test_reward"],
            terminated=terminated,
            truncated=truncated,
            violation=info[UAV_VIOLATION_KEY],
            metrics={key: info[key] for key in UAV_STEP_KEYS},
        )

    def positions(self) -> np.ndarray:
        """The UAVs' cells, ``[E, I, 2]`` int64 (a copy)."""
        return self.venv.positions

    def close(self) -> None:
        pass


# ---------------------------------------------------------------------------------------- PettingZoo
class PZBatchEnv:
    """A PettingZoo env as a :class:`BatchEnv`, over :class:`~riskmarl.envs.pz.VectorEnv` (its
    conventions for agents that leave early and copies that have ended). ``report_rewards`` is the
    team reward; ``violation`` is ``infos[agent][meta.violation_key]`` (a missing key: false)."""

    shared_obs = False
    max_steps: int | None = None
    step_metrics: tuple[StepMetric, ...] = ()

    def __init__(self, spec: PZEnvSpec, num_envs: int = 1, violation_key: str | None = None) -> None:
        # lazy: import cost: each env kind's module (gymnasium, PettingZoo) only when that kind is built
        from riskmarl.envs.pz import VectorEnv

        self.meta = env_meta(spec, violation_key)
        self.spec = spec
        self.venv: VectorEnv = VectorEnv(spec, num_envs)
        self.num_envs = self.venv.num_envs
        self.obs_dim, self.state_dim, self.n_actions = spec.obs_dim, spec.state_dim, spec.n_actions
        self._index = {agent: k for k, agent in enumerate(spec.agents)}

    @property
    def done(self) -> np.ndarray:
        return self.venv.done

    @staticmethod
    def _batch(b: PZBatch) -> Batch:
        return Batch(b.obs, b.state, b.mask, b.active)

    def reset(self, seed: Seeds) -> Batch:
        return self._batch(self.venv.reset(seed))

    def step(self, actions: np.ndarray) -> StepResult:
        b, rewards, terminated, truncated, infos = self.venv.step(actions)
        key = self.meta.violation_key
        violation = None
        if key is not None:
            violation = np.zeros((self.num_envs, len(self._index)), dtype=bool)
            for e, info in enumerate(infos):
                for agent, agent_info in info.items():
                    k = self._index.get(agent)
                    if k is not None and _flag(agent_info, key):
                        violation[e, k] = True
        return StepResult(self._batch(b), rewards, rewards, terminated, truncated, violation, {}, infos)

    def positions(self) -> None:
        return None

    def close(self) -> None:
        self.venv.close()


def _flag(info: Any, key: str) -> bool:
    """Whether one agent's info dict has ``key`` true (a missing key is false)."""
    if not isinstance(info, dict) or key not in info:
        return False
    return bool(np.asarray(info[key]).any())


# ---------------------------------------------------------------------------------------- building
def make_batch_env(env: EnvConfig | PZEnvSpec, num_envs: int = 1, violation_key: str | None = None) -> BatchEnv:
    """``num_envs`` copies of ``env`` (a UAV scenario or a PettingZoo env spec) as a :class:`BatchEnv`.
    ``violation_key`` names a PettingZoo env's violation flag (an info key); for the UAV world it
    must be None or its own (:func:`~riskmarl.envs.meta.env_meta`)."""
    # lazy: import cost: each env kind's module (gymnasium, PettingZoo) only when that kind is built
    from riskmarl.envs.pz import PZEnvSpec

    if isinstance(env, EnvConfig):
        env_meta(env, violation_key)  # refuses another key
        return UAVBatchEnv(env, num_envs)
    if isinstance(env, PZEnvSpec):
        return PZBatchEnv(env, num_envs, violation_key)
    raise ConfigError(f"env: {type(env).__name__} is not a UAV scenario or a PettingZoo env spec")


@dataclass(frozen=True)
class EpisodeSize:
    """What one episode of an env holds, for memory bounds before anything is built: ``steps``
    (None: not known in advance), the agents, actions, state entries, the float and the per-agent
    bool step metrics, ``env_bytes``, the env's own working state per copy (0: not known), and
    ``positions``, whether :meth:`BatchEnv.positions` gives the agents' cells."""

    steps: int | None
    n_agents: int
    n_actions: int
    state_dim: int
    float_metrics: int
    bool_metrics: int
    env_bytes: int
    positions: bool = False


def episode_size(env: EnvConfig | PZEnvSpec) -> EpisodeSize:
    """The :class:`EpisodeSize` of ``env``. The UAV world: its episode length, four float metrics
    and one per-agent flag (:data:`UAV_STEP_KEYS`), and its state: cells (three copies), AoI
    (two), six float32 observations and sixteen counters."""
    # lazy: import cost: each env kind's module (gymnasium, PettingZoo) only when that kind is built
    from riskmarl.envs.pz import PZEnvSpec

    if isinstance(env, EnvConfig):
        i, s, m = env.n_uavs, env.state_dim, env.n_devices
        env_bytes = 3 * i * 2 * 8 + 2 * (m + 1) * 8 + 6 * s * 4 + 16 * 8
        return EpisodeSize(env.episode_length, i, env.n_actions, s, 4, 1, env_bytes, positions=True)
    if isinstance(env, PZEnvSpec):
        return EpisodeSize(None, env.n_agents, env.n_actions, env.state_dim, 0, 0, 0)
    raise ConfigError(f"env: {type(env).__name__} is not a UAV scenario or a PettingZoo env spec")


__all__ = [
    "UAV_STEP_KEYS",
    "Batch",
    "BatchEnv",
    "EpisodeSize",
    "PZBatchEnv",
    "Seeds",
    "StepMetric",
    "StepResult",
    "UAVBatchEnv",
    "episode_size",
    "make_batch_env",
    "shared_view",
]
