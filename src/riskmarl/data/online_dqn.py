"""The paper's behaviour policy: online independent DQN, one Q-network per UAV (Sec. VI-B).

Each UAV ``i`` has its own Q-network ``Q_i(s, a^i)`` on the full state ``s``; all of them live in
one :class:`riskmarl.nets.AgentMLP`, so acting is one forward pass and learning is one forward and
one backward pass per environment step for every UAV together (the agents are a tensor
dimension). The update of agent ``i`` minimises the DQN (Bellman) loss of eq. (13),

    L_i = 0.5 * mean_b ( r_b + gamma (1 - d_b) max_a' Q_i^target(s'_b, a') - Q_i(s_b, a^i_b) )^2,

with the **team** reward ``r`` and agent ``i``'s own maximum over its next actions (independent
DQN: no agent sees the others' values). The sum ``sum_i L_i`` is back-propagated once (by hand,
see :meth:`OnlineDQN.update`); because the agents' parameters are disjoint, agent ``i``'s
gradient is exactly that of ``L_i``. Adam is element-wise, so one optimiser over the stacked
parameters is the same as one per agent, and the gradient norm is clipped **per agent** (each
agent's own norm, as with one optimiser per network).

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
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from riskmarl.envs import EnvConfig, VectorUAVEnv
from riskmarl.errors import ConfigError
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.validation import check_int, check_number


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
    """Environment steps with uniform random actions and no learning at the start."""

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
    """I independent DQN agents in one batched network, with their optimiser and target network.

    For speed, the parameters of each network live in one flat ``[I, P]`` tensor (agent-major):
    the module's parameters are views into it, and the gradient is one flat ``[I, P]`` tensor
    with the same layout. The backward pass of eq. (13) is written out (:meth:`update`), so Adam
    (:class:`FlatAdam`), the per-agent gradient clip and the soft target update are a handful of
    tensor operations per step, with no autograd graph.
    """

    def __init__(self, env_config: EnvConfig, config: OnlineDQNConfig, seed: int) -> None:
        self.env_config = env_config
        self.config = config
        self.spec = NetSpec(env_config.n_uavs, env_config.state_dim, env_config.n_actions, 1, config.hidden)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.net = AgentMLP(self.spec)
        self.target = copy.deepcopy(self.net).requires_grad_(False)
        self.net.requires_grad_(False)  # gradients are computed by hand
        self.flat, self.flat_grad, grads = _flatten_parameters(self.net)  # [I, P] each
        self.target_flat, _, _ = _flatten_parameters(self.target)  # [I, P]
        layers = [*self.net.hidden, self.net.head]
        # (weight [I, in, out], bias [I, 1, out], their gradient views) per layer, input first.
        self._layers = [(layer.weight, layer.bias, grads[2 * k], grads[2 * k + 1]) for k, layer in enumerate(layers)]
        self._target_layers = [(layer.weight, layer.bias) for layer in [*self.target.hidden, self.target.head]]
        self.adam = FlatAdam(self.flat, lr=config.lr, eps=config.adam_eps)

    @torch.no_grad()
    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """``obs [B, S] -> actions [B, I]``: argmax of each agent's Q-values."""
        values = self.net(torch.from_numpy(obs))  # [B, I, A, 1]
        return values[..., 0].argmax(dim=-1).numpy()

    @torch.no_grad()
    def update(
        self,
        obs: torch.Tensor,  # [B, S]
        actions: torch.Tensor,  # [B, I] int64
        rewards: torch.Tensor,  # [B]
        next_obs: torch.Tensor,  # [B, S]
        not_done: torch.Tensor,  # [B] float32, 1 - termination
    ) -> torch.Tensor:
        """One gradient step of every agent on the DQN loss, eq. (13); returns sum_i L_i (0-d).

        With ``delta_ib = Q_i(s_b, a^i_b) - y_ib`` and ``y_ib = r_b + gamma (1 - d_b) max_a'
        Q_i^target(s'_b, a')``, ``L_i = 0.5 mean_b delta_ib^2``, so ``dL_i / dQ_i(s_b, a) =
        delta_ib / B`` at ``a = a^i_b`` and 0 elsewhere; that is back-propagated through the ReLU
        MLP by hand (``dW = h^T g``, ``db = sum_b g``, ``g <- (g W^T) * [h > 0]``). A test checks
        the result against autograd on I separate networks.
        """
        cfg = self.config
        n_agents, batch = self.spec.n_agents, obs.shape[0]
        # Target: the same MLP with the target weights, in the [I, B, ...] layout of the layers.
        x = next_obs.unsqueeze(0).expand(n_agents, batch, next_obs.shape[1])  # [I, B, S]
        for weight, bias in self._target_layers[:-1]:
            x = torch.baddbmm(bias, x, weight).relu_()  # [I, B, H]
        weight, bias = self._target_layers[-1]
        next_max = torch.baddbmm(bias, x, weight).amax(dim=-1)  # [I, B]
        td_target = torch.addcmul(rewards, not_done, next_max, value=cfg.gamma)  # [I, B]
        # Forward, keeping each layer's input.
        x = obs.unsqueeze(0).expand(n_agents, batch, obs.shape[1])  # [I, B, S]
        inputs = [x]
        for weight, bias, _, _ in self._layers[:-1]:
            x = torch.baddbmm(bias, x, weight).relu_()  # [I, B, H]
            inputs.append(x)
        weight, bias, _, _ = self._layers[-1]
        q_all = torch.baddbmm(bias, x, weight)  # [I, B, A]
        taken = actions.T.unsqueeze(-1)  # [I, B, 1]
        delta = q_all.gather(2, taken)[..., 0] - td_target  # [I, B]
        loss = 0.5 * delta.pow(2).mean(dim=1).sum()  # sum over agents of L_i
        # Backward: the gradient of sum_i L_i with respect to every layer, into flat_grad's views.
        grad_out = torch.zeros_like(q_all).scatter_(2, taken, (delta / batch).unsqueeze(-1))  # [I, B, A]
        for k in range(len(self._layers) - 1, -1, -1):
            weight, _, weight_grad, bias_grad = self._layers[k]
            inp = inputs[k]
            torch.bmm(inp.transpose(1, 2), grad_out, out=weight_grad)  # [I, in, out]
            torch.sum(grad_out, dim=1, keepdim=True, out=bias_grad)  # [I, 1, out]
            if k > 0:
                grad_out = torch.bmm(grad_out, weight.transpose(1, 2)).mul_(inp > 0)  # [I, B, in]
        if cfg.max_grad_norm > 0:
            # Each agent's own gradient norm, clipped as clip_grad_norm_ would on its network.
            norms = torch.linalg.vector_norm(self.flat_grad, dim=1)  # [I]
            coef = (cfg.max_grad_norm / (norms + 1e-6)).clamp_(max=1.0)  # [I]
            self.flat_grad.mul_(coef[:, None])
        self.adam.step(self.flat_grad)
        # theta_target <- theta_target + tau (theta - theta_target)
        self.target_flat.lerp_(self.flat, cfg.tau)
        return loss

    def policy_net(self) -> AgentMLP:
        """A standalone copy of the online network (contiguous tensors, for a policy file)."""
        with torch.random.fork_rng(devices=[]):  # its initial values are overwritten: leave the RNG alone
            net = AgentMLP(self.spec)
        net.load_state_dict({k: v.detach().clone() for k, v in self.net.state_dict().items()})
        return net


class FlatAdam:
    """Adam (Kingma & Ba; PyTorch's ``torch.optim.Adam`` without weight decay) on one flat tensor.

    The same arithmetic as PyTorch's single-tensor implementation, written out because
    ``Optimizer.step``'s Python overhead is as large as the update itself at this size:

        m <- beta1 m + (1 - beta1) g,   v <- beta2 v + (1 - beta2) g^2,
        theta <- theta - lr / (1 - beta1^t) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps).
    """

    def __init__(
        self, param: torch.Tensor, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8
    ) -> None:
        self.param = param
        self.lr, self.betas, self.eps = lr, betas, eps
        self.exp_avg = torch.zeros_like(param)
        self.exp_avg_sq = torch.zeros_like(param)
        self._denom = torch.empty_like(param)
        # numpy views of the same memory: torch's CPU sqrt is ~10x slower on exact zeros (which
        # the moments of never-active units are); IEEE sqrt is correctly rounded in both.
        self._exp_avg_sq_np = self.exp_avg_sq.numpy()
        self._denom_np = self._denom.numpy()
        self.steps = 0

    @torch.no_grad()
    def step(self, grad: torch.Tensor) -> None:
        beta1, beta2 = self.betas
        self.steps += 1
        bias_correction1 = 1.0 - beta1**self.steps
        bias_correction2_sqrt = math.sqrt(1.0 - beta2**self.steps)
        self.exp_avg.lerp_(grad, 1.0 - beta1)
        self.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
        np.sqrt(self._exp_avg_sq_np, out=self._denom_np)
        self._denom.div_(bias_correction2_sqrt).add_(self.eps)
        self.param.addcdiv_(self.exp_avg, self._denom, value=-self.lr / bias_correction1)


def _flatten_parameters(module: torch.nn.Module) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
    """Move a batched module's parameters (each ``[I, ...]``) into one flat ``[I, P]`` tensor.

    The parameters become views of the flat tensor (same values). Returns the flat tensor, a
    zero flat gradient of the same layout, and the gradient's views shaped like each parameter.
    """
    params = list(module.parameters())
    n_agents = params[0].shape[0]
    sizes = [p[0].numel() for p in params]
    flat = torch.zeros(n_agents, sum(sizes))  # [I, P]
    grad = torch.zeros_like(flat)  # [I, P]
    grad_views = []
    offset = 0
    for param, size in zip(params, sizes, strict=True):
        assert param.shape[0] == n_agents, param.shape
        block = slice(offset, offset + size)
        flat[:, block] = param.detach().reshape(n_agents, size)
        param.data = flat[:, block].view(param.shape)
        grad_views.append(grad[:, block].view(param.shape))
        offset += size
    return flat, grad, grad_views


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
    """The hot loop: act epsilon-greedily, log the transition, one gradient step for every agent."""
    env_config, config = agents.env_config, agents.config
    n_steps = episodes * env_config.episode_length
    log = Experience.empty(env_config, n_steps)
    env = VectorUAVEnv(env_config, num_envs=1)
    rng = np.random.default_rng(seed)
    n_agents, n_actions, batch_size = env_config.n_uavs, env_config.n_actions, config.batch_size
    first_update = max(config.learning_starts, batch_size)
    not_terminal = np.ones(n_steps, np.float32)  # [T] 1 - termination, for the TD targets
    obs, _ = env.reset(seed=seed)  # [1, S]
    episode_return = 0.0
    episode = 0
    for t in range(n_steps):
        # -- act: epsilon-greedy, each agent exploring on its own draw --------------------------
        epsilon = 1.0 if t < config.learning_starts else config.epsilon(t)
        explore = rng.random(n_agents) < epsilon  # [I]
        random_actions = rng.integers(0, n_actions, n_agents)  # [I]
        actions = random_actions if explore.all() else np.where(explore, random_actions, agents.greedy(obs)[0])
        next_obs, reward, term, trunc, info = env.step(actions[None, :])
        log.record(slice(t, t + 1), obs, actions[None, :], reward, term, trunc, info)
        not_terminal[t] = 0.0 if term[0] else 1.0
        obs = next_obs
        episode_return += float(info["test_reward"][0])
        # -- learn: one gradient step for every agent, on the last buffer_size transitions ------
        if t + 1 >= first_update:
            idx = rng.integers(max(0, t + 1 - config.buffer_size), t + 1, batch_size)  # [B], all agents
            agents.update(
                torch.from_numpy(log.observations[idx]),
                torch.from_numpy(log.actions[idx]),
                torch.from_numpy(log.rewards[idx]),
                torch.from_numpy(log.next_observations[idx]),
                torch.from_numpy(not_terminal[idx]),
            )
        if term[0] or trunc[0]:
            if on_episode is not None:
                on_episode(episode, episode_return)
            episode += 1
            episode_return = 0.0
    return log
