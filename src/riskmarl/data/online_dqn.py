"""The paper's behaviour policy: online independent DQN, one Q-network per UAV (Sec. VI-B).

Each UAV ``i`` has its own Q-network ``Q_i(s, a^i)`` on the full state ``s``; all of them live in
one :class:`riskmarl.nets.AgentMLP` (one quantile, ``N = 1``), so acting is one forward pass and
learning is one forward and one backward pass per environment step for every UAV together (the
agents are a tensor dimension). The update of agent ``i`` minimises the DQN (Bellman) loss of
eq. (13),

    L_i = 0.5 * mean_b ( r_b + gamma (1 - d_b) max_a' Q_i^target(s'_b, a') - Q_i(s_b, a^i_b) )^2,

with the **team** reward ``r`` and agent ``i``'s own maximum over its next actions (independent
DQN: no agent sees the others' values). The loss is the project's one loss,
:func:`riskmarl.losses.offline_loss` with ``N = 1``, independent mixing and no conservative term,
whose total is exactly ``sum_i L_i``; it is back-propagated once by autograd. Because the agents'
parameters are disjoint (every parameter is stacked over agents in dimension 0), agent ``i``'s
gradient is exactly that of ``L_i``. Adam (:func:`riskmarl.optim.make_adam`, ``torch.optim.Adam``)
is element-wise, so one optimiser over the stacked parameters is the same as one per agent, and
the gradient norm is clipped **per agent** (:func:`riskmarl.optim.clip_grad_norm_per_agent_`: each
agent's own norm, as ``clip_grad_norm_`` on its own network). The same pieces serve the offline
learner (:class:`riskmarl.learner.OfflineLearner`).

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
from riskmarl.errors import ConfigError
from riskmarl.losses import offline_loss
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.optim import clip_grad_norm_per_agent_, make_adam
from riskmarl.risk import quantile_midpoints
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


class OnlineDQN:
    """I independent DQN agents in one batched network, with their Adam optimiser and target network.

    :meth:`update` is one gradient step of eq. (13) for every agent, the same steps as
    :meth:`riskmarl.learner.OfflineLearner.update` (loss, backward, per-agent clip, Adam, soft
    target update).
    """

    def __init__(self, env_config: EnvConfig, config: OnlineDQNConfig, seed: int) -> None:
        self.env_config = env_config
        self.config = config
        self.spec = NetSpec(env_config.n_uavs, env_config.state_dim, env_config.n_actions, 1, config.hidden)
        with torch.random.fork_rng(devices=[]):  # seeded initialisation without touching the global RNG
            torch.manual_seed(seed)
            self.net = AgentMLP(self.spec)
        self.target = copy.deepcopy(self.net).requires_grad_(False)
        self.params = list(self.net.parameters())
        self.target_params = list(self.target.parameters())
        self.optimizer = make_adam(self.params, config.lr, config.adam_eps)
        self.taus = quantile_midpoints(1)  # [1]

    @torch.inference_mode()
    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """``obs [B, S] -> actions [B, I]``: argmax of each agent's Q-values."""
        values = self.net(torch.from_numpy(obs))  # [B, I, A, 1]
        return values[..., 0].argmax(dim=-1).numpy()

    def update(
        self,
        obs: torch.Tensor,  # [B, S]
        actions: torch.Tensor,  # [B, I] int64
        rewards: torch.Tensor,  # [B] team reward
        next_obs: torch.Tensor,  # [B, S]
        dones: torch.Tensor,  # [B] float32, 1 = terminal (no bootstrapping)
    ) -> torch.Tensor:
        """One gradient step of every agent on the DQN loss, eq. (13), then the soft target update.

        Returns ``sum_i L_i`` (a 0-d tensor without gradient; reading it is left to the caller, so
        that the hot loop never waits on it).
        """
        cfg = self.config
        values = self.net(obs)  # [B, I, A, 1]
        with torch.no_grad():
            target_next = self.target(next_obs)  # [B, I, A, 1]
        terms = offline_loss(
            values,
            target_next,
            actions,
            rewards,
            dones,
            taus=self.taus,
            gamma=cfg.gamma,
            mixing="independent",
            cql_alpha=0.0,
            report_penalty=False,
        )
        self.optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        if cfg.max_grad_norm > 0:
            clip_grad_norm_per_agent_(self.params, cfg.max_grad_norm)
        self.optimizer.step()
        with torch.no_grad():  # theta_target <- theta_target + tau (theta - theta_target)
            torch._foreach_lerp_(self.target_params, self.params, cfg.tau)  # type: ignore[arg-type]
        return terms.total.detach()

    def policy_net(self) -> AgentMLP:
        """A standalone copy of the online network (for a policy file)."""
        with torch.random.fork_rng(devices=[]):  # its initial values are overwritten: leave the RNG alone
            net = AgentMLP(self.spec)
        net.load_state_dict({k: v.detach().clone() for k, v in self.net.state_dict().items()})
        return net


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
    env_config, config = agents.env_config, agents.config
    warm = config.learning_starts
    n_steps = episodes * env_config.episode_length
    replay = Experience.empty(env_config, warm + n_steps)  # rows [0, warm): the warm-up
    env = VectorUAVEnv(env_config, num_envs=1)
    rng = np.random.default_rng(seed)
    n_agents, n_actions, batch_size = env_config.n_uavs, env_config.n_actions, config.batch_size
    dones = np.zeros(warm + n_steps, np.float32)  # [rows] 1 = termination, for the TD targets
    # Torch views of the replay (same memory, filled as the run goes) and the minibatch, gathered
    # into preallocated tensors at every step.
    arrays = (replay.observations, replay.actions, replay.rewards, replay.next_observations, dones)
    sources = [torch.from_numpy(a) for a in arrays]
    batch = [torch.empty((batch_size, *src.shape[1:]), dtype=src.dtype) for src in sources]
    obs, _ = env.reset(seed=seed)  # [1, S]
    for row in range(warm):  # -- warm-up: random actions, replay only (the env auto-resets) ------
        actions = rng.integers(0, n_actions, (1, n_agents))
        next_obs, reward, term, trunc, info = env.step(actions)
        replay.record(slice(row, row + 1), obs, actions, reward, term, trunc, info)
        dones[row] = 1.0 if term[0] else 0.0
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
            obs = next_obs
            episode_return += float(info["test_reward"][0])
            ended = bool(term[0] or trunc[0])
            # -- learn: one gradient step for every agent, on the last buffer_size transitions ----
            if not ended and row + 1 >= batch_size:
                idx = torch.from_numpy(rng.integers(max(0, row + 1 - config.buffer_size), row + 1, batch_size))  # [B]
                for src, out in zip(sources, batch, strict=True):
                    torch.index_select(src, 0, idx, out=out)
                agents.update(*batch)
            if ended:
                break
        if on_episode is not None:
            on_episode(episode, episode_return)
        episode_return = 0.0
    return replay.rows(slice(warm, warm + n_steps))
