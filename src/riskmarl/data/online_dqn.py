"""The paper's behaviour policy: online independent DQN, one Q-network per UAV (Sec. VI-B).

Each UAV ``i`` has its own Q-network ``Q_i(s, a^i)`` on the full state ``s``; all of them live in
one :class:`riskmarl.nets.AgentMLP` (one quantile, ``N = 1``), so acting is one forward pass and
learning is one forward and one backward pass per environment step for every UAV together (the
agents are a tensor dimension). The update of agent ``i`` minimises the DQN (Bellman) loss of
eq. (13),

    L_i = 0.5 * mean_b ( r_b + gamma (1 - d_b) max_a' Q_i^target(s'_b, a') - Q_i(s_b, a^i_b) )^2,

with the **team** reward ``r`` and agent ``i``'s own maximum over its next actions (independent
DQN: no agent sees the others' values). The loss (:meth:`OnlineDQN.loss`) is built from the
pieces of the project's one loss (:mod:`riskmarl.losses`) with the float operations of
:func:`riskmarl.losses.offline_loss` for ``N = 1``, independent mixing and no conservative term,
whose total is exactly ``sum_i L_i``; it is back-propagated once by autograd. Because the agents'
parameters are disjoint (every parameter is stacked over agents in dimension 0), agent ``i``'s
gradient is exactly that of ``L_i``. Adam (:func:`riskmarl.optim.make_adam`, ``torch.optim.Adam``)
is element-wise, so one optimiser over the stacked parameters is the same as one per agent, and
the gradient norm is clipped **per agent** (:func:`riskmarl.optim.clip_grad_norm_per_agent_`: each
agent's own norm, as ``clip_grad_norm_`` on its own network). The same pieces serve the offline
learner (:class:`riskmarl.learner.OfflineLearner`).

**One DQN for every env.** The network is :class:`riskmarl.nets.AgentMLP` on the UAV world's
shared state ``[B, S]`` or, for a PettingZoo env (:mod:`riskmarl.data.pz_collect`), on per-agent
observations ``[B, I, O]``; action masks (the maximum only over allowed next actions), per-agent
terminations ``d_bi`` and per-agent weights ``w_bi`` (agents that had left carry no loss) are
optional inputs of :meth:`OnlineDQN.loss`. :class:`Replay` is the one replay buffer.

All agents are trained on the same minibatch indices at each step (one sample of ``batch_size``
joint transitions serves every agent). One replay buffer per agent would draw independent indices
instead; as every agent's buffer would hold the same joint transitions, each agent's minibatches
have the same distribution either way (only their correlation across agents differs).

Replay: the buffer is a window over the run's experience log (the last ``buffer_size``
transitions), so nothing is copied; the log is also what the dataset is cut from.

Randomness: the network initialisation uses ``torch.manual_seed(seed)`` inside a forked RNG
state (the caller's global torch RNG is left untouched); exploration and minibatch indices come
from ``numpy.random.default_rng(seed)``; the environment is reset once with ``seed``. PyTorch runs
with ``torch_threads`` threads (default 1) during the run, so the same seed gives the same numbers
on the same machine and PyTorch build.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from riskmarl.envs import EnvConfig, VectorUAVEnv
from riskmarl.envs.pz import PZEnvSpec
from riskmarl.errors import ConfigError
from riskmarl.losses import action_values, greedy_next_values, squared_td_loss, td_target
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.optim import clip_grad_norm_per_agent_, make_adam
from riskmarl.policy import QPolicy
from riskmarl.validation import check_int, check_number

#: The version of the collection procedure (:func:`run_online_dqn`), part of the sweep's dataset
#: cache keys so that a cache never serves data of an earlier procedure. 2: the published
#: collector's order (a warm-up in the replay only; no gradient step on an episode's last step).
PROCEDURE_VERSION = 2


@dataclass(frozen=True)
class OnlineDQNConfig:
    """Hyperparameters of the online independent DQN behaviour policy (values as published)."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of each UAV's MLP (ReLU)."""

    lr: float = 1e-4
    """Adam learning rate."""

    adam_eps: float = 1e-8
    """Adam epsilon (PyTorch's default)."""

    gamma: float = 0.99
    """Discount factor of the TD target (eq. (13))."""

    batch_size: int = 32
    """Transitions per gradient step (the same indices for every agent)."""

    buffer_size: int = 100_000
    """Replay capacity: the last buffer_size transitions are sampled from."""

    learning_starts: int = 500
    """Warm-up steps of uniform random actions before the run, into the replay buffer only (as
    the published collector's ``collect_random``): not in the logged experience."""

    epsilon_start: float = 1.0
    """Exploration rate at step 0 (linear schedule)."""

    epsilon_end: float = 0.01
    """Exploration rate after epsilon_decay_steps steps."""

    epsilon_decay_steps: int = 10_000
    """Environment steps over which epsilon goes linearly from epsilon_start to epsilon_end."""

    tau: float = 1e-3
    """Soft target update rate: theta_target <- (1 - tau) theta_target + tau theta, every step."""

    max_grad_norm: float = 1.0
    """Gradient norm clip, applied to each agent's gradient on its own (0 disables)."""

    torch_threads: int = 1
    """PyTorch CPU threads during collection (1 is fastest for these small networks)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        if not self.hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.hidden):
            raise ConfigError(f"hidden: {list(self.hidden)!r} is not a list of positive layer widths")
        for name in ("batch_size", "buffer_size", "epsilon_decay_steps", "torch_threads"):
            check_int(name, getattr(self, name), 1)
        check_int("learning_starts", self.learning_starts, 0)
        for name in ("lr", "adam_eps"):
            check_number(name, getattr(self, name), 0.0, low_open=True)
        for name in ("gamma", "epsilon_start", "epsilon_end"):
            check_number(name, getattr(self, name), 0.0, 1.0)
        check_number("tau", self.tau, 0.0, 1.0, low_open=True)
        check_number("max_grad_norm", self.max_grad_norm, 0.0)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["hidden"] = list(self.hidden)
        return out

    def epsilon(self, step: int) -> float:
        """Linear schedule: epsilon_start at step 0 to epsilon_end at epsilon_decay_steps, then flat."""
        frac = min(step / self.epsilon_decay_steps, 1.0)
        return self.epsilon_start + frac * (self.epsilon_end - self.epsilon_start)


@dataclass
class Experience:
    """Every transition of a run, in order: rows ``[T, ...]`` (``T`` = episodes x episode length)."""

    observations: np.ndarray  # [T, S] float32
    actions: np.ndarray  # [T, I] int64
    rewards: np.ndarray  # [T] float32
    next_observations: np.ndarray  # [T, S] float32
    terminals: np.ndarray  # [T] bool
    truncations: np.ndarray  # [T] bool
    infos: dict[str, np.ndarray]  # in_risk_region, risk_event [T, I] bool; the rest [T] float32

    def rows(self, index: slice) -> Experience:
        """The transitions at ``index`` (views of these arrays)."""
        return Experience(
            self.observations[index],
            self.actions[index],
            self.rewards[index],
            self.next_observations[index],
            self.terminals[index],
            self.truncations[index],
            {name: column[index] for name, column in self.infos.items()},
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array by its path in a dataset file (``infos/NAME`` for the infos)."""
        main = ("observations", "actions", "rewards", "next_observations", "terminals", "truncations")
        return {**{k: getattr(self, k) for k in main}, **{f"infos/{k}": v for k, v in self.infos.items()}}

    @classmethod
    def empty(cls, env_config: EnvConfig, n_rows: int) -> Experience:
        s, i = env_config.state_dim, env_config.n_uavs
        return cls(
            observations=np.zeros((n_rows, s), np.float32),
            actions=np.zeros((n_rows, i), np.int64),
            rewards=np.zeros(n_rows, np.float32),
            next_observations=np.zeros((n_rows, s), np.float32),
            terminals=np.zeros(n_rows, bool),
            truncations=np.zeros(n_rows, bool),
            infos={
                "in_risk_region": np.zeros((n_rows, i), bool),
                "risk_event": np.zeros((n_rows, i), bool),
                **{name: np.zeros(n_rows, np.float32) for name in FLOAT_INFOS},
            },
        )

    def record(
        self,
        rows: slice | np.ndarray,
        obs: np.ndarray,  # [b, S]
        actions: np.ndarray,  # [b, I]
        rewards: np.ndarray,  # [b]
        terminations: np.ndarray,  # [b]
        truncations: np.ndarray,  # [b]
        info: dict[str, Any],  # VectorUAVEnv.step's info
    ) -> None:
        """Store one step of ``b`` episodes at ``rows``; ``next_observations`` is the true next
        state, ``info["final_obs"]`` (the final state at an episode's end, not the reset state)."""
        self.observations[rows] = obs
        self.actions[rows] = actions
        self.rewards[rows] = rewards
        self.next_observations[rows] = info["final_obs"]
        self.terminals[rows] = terminations
        self.truncations[rows] = truncations
        for name, column in self.infos.items():
            column[rows] = info[name]


#: Per-step scalar infos of the environment kept in every dataset (all [T] float32).
FLOAT_INFOS: tuple[str, ...] = ("mean_aoi", "sum_power", "sum_power_w", "penalty", "test_reward")


class Replay:
    """The one replay buffer: minibatches of the last ``window`` of the rows written into
    ``arrays`` (each ``[capacity, ...]``), gathered through torch views into preallocated tensors.

    Rows are copied in by :meth:`add` (a ring once ``count > capacity``) or written in place by
    the caller, who calls :meth:`added` (the UAV run's log is its own replay). A minibatch draws
    ``rng.integers(max(0, count - window), count, batch_size)`` (a full ring: ``rng.integers(0,
    capacity, batch_size)``), the same indices for every agent.
    """

    def __init__(self, arrays: list[np.ndarray], batch_size: int, window: int | None = None) -> None:
        self.arrays = arrays
        self.capacity = len(arrays[0])
        self.window = self.capacity if window is None else window
        self.batch_size = batch_size
        self.count = 0
        self.sources = [torch.from_numpy(a) for a in arrays]
        self.batch = [torch.empty((batch_size, *src.shape[1:]), dtype=src.dtype) for src in self.sources]

    @property
    def size(self) -> int:
        """Rows that can be drawn."""
        return min(self.count, self.capacity, self.window)

    def add(self, rows: list[np.ndarray]) -> None:
        """Copy ``rows`` (one array per buffer array, the same length) in after the last row."""
        n = len(rows[0])
        idx = (self.count + np.arange(n)) % self.capacity
        for dst, src in zip(self.arrays, rows, strict=True):
            dst[idx] = src
        self.count += n

    def added(self, n: int = 1) -> None:
        """The caller wrote ``n`` more rows in place (no ring)."""
        self.count += n

    def sample(self, rng: np.random.Generator) -> list[torch.Tensor]:
        """One minibatch (the preallocated tensors, overwritten by the next call)."""
        if self.count > self.capacity:  # a full ring: every slot is in the window
            idx = rng.integers(0, self.capacity, self.batch_size)
        else:
            idx = rng.integers(max(0, self.count - self.window), self.count, self.batch_size)
        index = torch.from_numpy(idx)
        for src, out in zip(self.sources, self.batch, strict=True):
            torch.index_select(src, 0, index, out=out)
        return self.batch


class OnlineDQN:
    """I independent DQN agents in one batched network, with their Adam optimiser and target network.

    The network is the learner's :class:`riskmarl.nets.AgentMLP` (on the UAV world's shared state,
    or a PettingZoo env's per-agent observations). :meth:`update` is one
    gradient step of eq. (13) for every agent, the same steps as
    :meth:`riskmarl.learner.OfflineLearner.update` (loss, backward, per-agent clip, Adam, soft
    target update); action masks and per-agent activity are optional inputs.
    """

    def __init__(self, env: EnvConfig | PZEnvSpec, config: OnlineDQNConfig, seed: int) -> None:
        self.env = env
        self.config = config
        if isinstance(env, EnvConfig):  # every UAV on the shared state [B, S]
            self.spec = NetSpec(env.n_uavs, env.state_dim, env.n_actions, 1, config.hidden)
        else:  # every agent on its own observation [B, I, O]
            self.spec = NetSpec(env.n_agents, env.obs_dim, env.n_actions, 1, config.hidden, per_agent_obs=True)
        with torch.random.fork_rng(devices=[]):  # seeded initialisation without touching the global RNG
            torch.manual_seed(seed)
            self.net = AgentMLP(self.spec)
        self.target = copy.deepcopy(self.net).requires_grad_(False)
        self.params = list(self.net.parameters())
        self.target_params = list(self.target.parameters())
        self.optimizer = make_adam(self.params, config.lr, config.adam_eps)

    @torch.inference_mode()
    def greedy(self, obs: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray:
        """``obs [B, S]`` (or ``[B, I, O]``) ``-> actions [B, I]``: each agent's argmax of its
        Q-values, over its allowed actions where ``masks [B, I, A]`` (bool) is given."""
        values = self.net(torch.from_numpy(obs))[..., 0]  # [B, I, A]
        if masks is not None:
            values = values.masked_fill(~torch.from_numpy(masks), -torch.inf)
        return values.argmax(dim=-1).numpy()

    def loss(
        self,
        obs: torch.Tensor,  # [B, S] or [B, I, O]
        actions: torch.Tensor,  # [B, I] int64
        rewards: torch.Tensor,  # [B] team reward
        next_obs: torch.Tensor,  # [B, S] or [B, I, O]
        dones: torch.Tensor,  # [B] (or [B, I]: agent i's own termination) float32, 1 = no bootstrapping
        next_masks: torch.Tensor | None = None,  # [B, I, A] bool: allowed next actions
        weights: torch.Tensor | None = None,  # [B, I] float32: agent i acted (1) or had left (0)
    ) -> torch.Tensor:
        """``sum_i L_i`` of eq. (13) with the team reward (a 0-d tensor with gradient)::

            L_i = 0.5 mean_b w_bi ( r_b + gamma (1 - d_bi) max_{a' : m'_bi(a')} Q_i^target(s'_b, a')
                                    - Q_i(s_b, a^i_b) )^2

        built from :mod:`riskmarl.losses` as :func:`~riskmarl.losses.offline_loss` computes it for
        ``N = 1``, independent learning and no conservative term (the same float operations, so
        without masks, weights and per-agent dones it is that loss bit for bit): the target's
        greedy next value (:func:`~riskmarl.losses.greedy_next_values`, over the allowed actions:
        invalid-action masking, Huang and Ontanon 2020), the TD target
        (:func:`~riskmarl.losses.td_target`) and the squared TD error
        (:func:`~riskmarl.losses.squared_td_loss`). ``w_bi`` (default 1): agents that had left
        carry no loss; ``d_bi``: per-agent dones enter as ``(1 - d_bi)`` on agent i's next value.
        """
        values = self.net(obs)  # [B, I, A, 1]
        with torch.no_grad():
            next_values = greedy_next_values(self.target(next_obs), None, next_masks)  # [B, I, 1]
            if dones.dim() == 2:  # agent i's own termination
                next_values = next_values * (1.0 - dones).unsqueeze(-1)
                dones = torch.zeros_like(rewards)
            target = td_target(rewards, next_values, dones, self.config.gamma)  # [B, I, 1]
        td = squared_td_loss(action_values(values, actions), target)  # [B, I]
        if weights is not None:
            td = weights * td
        return 0.5 * td.sum(dim=1).mean()

    def update(self, *batch: torch.Tensor | None) -> torch.Tensor:
        """One gradient step of every agent on :meth:`loss` (the arguments of :meth:`loss`), then
        the soft target update ``theta' <- (1 - tau) theta' + tau theta``.

        Returns ``sum_i L_i`` (a 0-d tensor without gradient; reading it is left to the caller, so
        that the hot loop never waits on it).
        """
        cfg = self.config
        loss = self.loss(*batch)  # type: ignore[arg-type]
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.max_grad_norm > 0:
            clip_grad_norm_per_agent_(self.params, cfg.max_grad_norm)
        self.optimizer.step()
        with torch.no_grad():  # theta_target <- theta_target + tau (theta - theta_target)
            torch._foreach_lerp_(self.target_params, self.params, cfg.tau)  # type: ignore[arg-type]
        return loss.detach()

    def policy_net(self) -> AgentMLP:
        """A standalone copy of the online network (for a policy file)."""
        with torch.random.fork_rng(devices=[]):  # its initial values are overwritten: leave the RNG alone
            net = AgentMLP(self.spec)
        net.load_state_dict({k: v.detach().clone() for k, v in self.net.state_dict().items()})
        return net

    def policy(self, meta: dict[str, Any]) -> QPolicy:
        """The final networks as a greedy policy (:mod:`riskmarl.policy`'s file format)."""
        return QPolicy(self.policy_net(), self.env, 1.0, meta)


def run_online_dqn(
    env_config: EnvConfig,
    config: OnlineDQNConfig,
    episodes: int,
    seed: int,
    on_episode: Callable[[int, float], None] | None = None,
) -> tuple[Experience, OnlineDQN]:
    """Train the agents online for ``episodes`` episodes and log every transition.

    ``on_episode(episode_index, episode_test_return)`` is called at the end of each episode
    (the return is the episode sum of ``test_reward``, the paper's test-return quantity).
    PyTorch runs with ``config.torch_threads`` threads and denormals flushed to zero during the
    run; both settings are restored afterwards.
    """
    agents = OnlineDQN(env_config, config, seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    # Adam's moments of never-active units decay into denormal floats, which are many times slower
    # on x86; flushing them to zero changes nothing measurable (they are below 1e-38).
    torch.set_flush_denormal(True)
    try:
        log = _train(agents, episodes, seed, on_episode)
    finally:
        torch.set_num_threads(threads)
        torch.set_flush_denormal(False)
    return log, agents


def _train(agents: OnlineDQN, episodes: int, seed: int, on_episode: Callable[[int, float], None] | None) -> Experience:
    """The hot loop, in the published collector's order.

    1. **Warm-up**: ``learning_starts`` steps of uniform random joint actions from a first reset,
       into the replay buffer only: they are not part of the run's experience (the log, which
       datasets are cut from) and count for neither the episodes nor epsilon's schedule.
    2. **The run**: ``episodes`` episodes, each from a fresh reset. At step ``k`` of the run
       (0-based) every agent acts epsilon-greedily with ``epsilon(k)`` (1 at step 0), the
       transition is logged and added to the replay, and every agent takes one gradient step on a
       minibatch of the last ``buffer_size`` replay transitions, except at the step that ends an
       episode (the published code learns only while its episode is not done).
    """
    env_config, config = agents.env, agents.config
    assert isinstance(env_config, EnvConfig)
    warm = config.learning_starts
    n_steps = episodes * env_config.episode_length
    replay = Experience.empty(env_config, warm + n_steps)  # rows [0, warm): the warm-up
    env = VectorUAVEnv(env_config, num_envs=1)
    rng = np.random.default_rng(seed)
    n_agents, n_actions, batch_size = env_config.n_uavs, env_config.n_actions, config.batch_size
    dones = np.zeros(warm + n_steps, np.float32)  # [rows] 1 = termination, for the TD targets
    # The log is the replay (filled in place as the run goes): a window of its last buffer_size rows.
    arrays = [replay.observations, replay.actions, replay.rewards, replay.next_observations, dones]
    buffer = Replay(arrays, batch_size, config.buffer_size)
    obs, _ = env.reset(seed=seed)  # [1, S]
    for row in range(warm):  # -- warm-up: random actions, replay only (the env auto-resets) ------
        actions = rng.integers(0, n_actions, (1, n_agents))
        next_obs, reward, term, trunc, info = env.step(actions)
        replay.record(slice(row, row + 1), obs, actions, reward, term, trunc, info)
        dones[row] = 1.0 if term[0] else 0.0
        buffer.added()
        obs = next_obs
    episode_return = 0.0
    for episode in range(episodes):
        if warm or episode:  # each episode of the run starts from a reset (the first one: above)
            obs, _ = env.reset()
        for step in range(env_config.episode_length):
            k = episode * env_config.episode_length + step  # the run's step
            row = warm + k
            # -- act: epsilon-greedy, each agent exploring on its own draw -------------------------
            explore = rng.random(n_agents) < config.epsilon(k)  # [I]
            random_actions = rng.integers(0, n_actions, n_agents)  # [I]
            actions = random_actions if explore.all() else np.where(explore, random_actions, agents.greedy(obs)[0])
            next_obs, reward, term, trunc, info = env.step(actions[None, :])
            replay.record(slice(row, row + 1), obs, actions[None, :], reward, term, trunc, info)
            dones[row] = 1.0 if term[0] else 0.0
            buffer.added()
            obs = next_obs
            episode_return += float(info["test_reward"][0])
            ended = bool(term[0] or trunc[0])
            # -- learn: one gradient step for every agent, on the last buffer_size transitions ----
            if not ended and row + 1 >= batch_size:
                agents.update(*buffer.sample(rng))
            if ended:
                break
        if on_episode is not None:
            on_episode(episode, episode_return)
        episode_return = 0.0
    return replay.rows(slice(warm, warm + n_steps))
