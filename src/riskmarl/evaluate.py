"""Batched greedy rollouts on test episodes, and the paper's metrics.

All test episodes run at once in one :class:`~riskmarl.envs.VectorUAVEnv`: one forward pass per
time step computes every agent's greedy action in every episode. Test episode ``b`` (``b = 0 ..
episodes - 1``) is reset with the environment seed ``seed + b``; the default ``seed`` is
:data:`TEST_SEED` = 10^9, far from the small seeds the dataset collector uses, so the test
episodes (start cells and risk draws) are the same for every policy, every epoch and every run.

Metrics (:func:`evaluate_policy`, ``docs/training.md``):

* ``return_avg``: the mean over episodes of the episode sum of the paper's test reward
  ``-(mean AoI) - (lambda sum P + penalties) / I`` (``info["test_reward"]``), divided by 1000 as in
  the paper's figures and Table III;
* ``return_cvar``: CVaR_0.15 of those episode returns, the mean of the worst ``ceil(0.15 n)``
  episodes (15 of 100), divided by 1000;
* ``violations_pct``: the percentage of test time steps at which at least one UAV is in the risk
  region;
* ``mean_aoi`` (the mean AoI over devices), ``sum_aoi`` (M times it), ``sum_power_w`` (the sum of
  the served devices' transmit powers in watts) and ``sum_power`` (lambda times it), each averaged
  over all test time steps.

Memory: a rollout keeps every step of every episode, so ``episodes`` is bounded by
:func:`max_test_episodes`, what fits in :data:`MAX_ROLLOUT_BYTES` (2 GiB) at
:func:`episode_bytes` per episode (24 kB for paper-2uav: at most 89,000 episodes, 79,000 with
recorded positions; the paper evaluates 100).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from riskmarl.envs import EnvConfig, make_vector
from riskmarl.errors import ConfigError
from riskmarl.nets import AgentMLP, BatchedLinear
from riskmarl.policy import QPolicy
from riskmarl.risk import empirical_cvar, greedy_actions
from riskmarl.validation import check_int, check_seed

#: Environment seed of test episode 0; episode b uses TEST_SEED + b.
TEST_SEED = 1_000_000_000
#: The level of the CVaR of the test returns (Table III: CVaR_0.15).
CVAR_LEVEL = 0.15
#: Returns are reported divided by this (the paper's figures and Table III).
RETURN_SCALE = 1000.0
#: The keys of :func:`evaluate_policy`'s result, in the order of ``metrics.csv``.
METRIC_KEYS = ("return_avg", "return_cvar", "violations_pct", "mean_aoi", "sum_aoi", "sum_power_w", "sum_power")

#: Memory one rollout may take (its records, the environment and the actor's activations): 2 GiB.
MAX_ROLLOUT_BYTES = 2 * 2**30
#: Hidden width assumed for an actor given as a plain callable (the published networks' 256).
DEFAULT_WIDTH = 256

ActFn = Callable[[np.ndarray], np.ndarray]


def memory_text(n_bytes: float) -> str:
    """``n_bytes`` in readable units (``"1.5 GiB"``)."""
    value = float(n_bytes)
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if value < 1024 or unit == "PiB":
            return f"{value:.0f} {unit}" if unit == "bytes" else f"{value:.3g} {unit}"
        value /= 1024
    raise AssertionError("unreachable")


def episode_bytes(env_config: EnvConfig, record_positions: bool = False, width: int = DEFAULT_WIDTH) -> int:
    """Memory one test episode of :func:`rollout` takes, in bytes (an upper estimate).

    Per step ``T``: six float64 records and, per UAV, two bools and the int64 action (plus, with
    ``record_positions``, the int64 cell); per episode: the environment's state and a few float32
    observations, and the actor's activations (float32 ``[I, width]`` twice, the ``[I, A]`` scores).
    That working set counts three times: the step's temporaries and the allocator's slack (measured
    peak memory of paper-2uav and paper-3uav rollouts: 1.6 to 2.3 times the working set).
    """
    t, i, s, m = env_config.episode_length, env_config.n_uavs, env_config.state_dim, env_config.n_devices
    records = t * (6 * 8 + i * (1 + 1 + 8))
    if record_positions:
        records += (t + 1) * i * 2 * 8
    environment = 3 * i * 2 * 8 + 2 * (m + 1) * 8 + 6 * s * 4 + 16 * 8
    actor = i * (2 * width + 2 * env_config.n_actions) * 4
    return records + 3 * (environment + actor)


def max_test_episodes(env_config: EnvConfig, record_positions: bool = False, width: int = DEFAULT_WIDTH) -> int:
    """The most test episodes one rollout may run: :data:`MAX_ROLLOUT_BYTES` / :func:`episode_bytes`."""
    return max(1, MAX_ROLLOUT_BYTES // episode_bytes(env_config, record_positions, width))


class GreedyActor:
    """Greedy joint actions of an :class:`AgentMLP`: ``actor(obs [B, S]) -> actions [B, I]`` (int64).

    The action of agent i maximises the mean of its N quantiles, the CVaR_xi estimate of eq. (19)
    (with N = 1: its Q-value), as :func:`riskmarl.policy.greedy_actions`. Since that mean is linear
    in the output layer, ``fold_quantiles=True`` (the default) averages the output layer's weights
    over the quantiles once, so that each step computes A instead of A x N outputs: the same
    function up to float rounding. The weights are copied at construction: build a new actor after
    the network changes.
    """

    def __init__(self, net: AgentMLP, fold_quantiles: bool = True) -> None:
        spec = net.spec
        self.n_agents, self.n_actions = spec.n_agents, spec.n_actions
        self.fold_quantiles = fold_quantiles
        with torch.no_grad():
            layers = [m for m in net.hidden if isinstance(m, BatchedLinear)]
            self._hidden = [(m.weight.detach().clone(), m.bias.detach().clone()) for m in layers]
            w, b = net.head.weight.detach(), net.head.bias.detach()  # [I, H, A N], [I, 1, A N]
            i, h = w.shape[0], w.shape[1]
            if fold_quantiles:
                self._head_w = w.view(i, h, spec.n_actions, spec.n_quantiles).mean(dim=-1).contiguous()  # [I, H, A]
                self._head_b = b.view(i, 1, spec.n_actions, spec.n_quantiles).mean(dim=-1).contiguous()  # [I, 1, A]
            else:
                self._head_w, self._head_b = w.clone(), b.clone()
        self._n_quantiles = spec.n_quantiles

    def _forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs [B, S] -> [I, B, A]`` (folded) or ``[I, B, A * N]``."""
        x = obs.unsqueeze(0).expand(self.n_agents, obs.shape[0], obs.shape[-1])  # [I, B, S]
        for w, b in self._hidden:
            x = torch.relu(torch.baddbmm(b, x, w))  # [I, B, H]
        return torch.baddbmm(self._head_b, x, self._head_w)

    def _values(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs [B, S] -> [B, I, A, N]`` (unfolded actors only)."""
        out = self._forward(obs)  # [I, B, A N]
        return out.view(self.n_agents, obs.shape[0], self.n_actions, self._n_quantiles).permute(1, 0, 2, 3)

    @torch.inference_mode()
    def scores(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs [B, S] -> [B, I, A]``: each action's CVaR estimate (the mean over quantiles)."""
        if self.fold_quantiles:
            return self._forward(obs).permute(1, 0, 2)  # [B, I, A]
        return self._values(obs).mean(dim=-1)  # [B, I, A]

    @torch.inference_mode()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs_t = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
        if self.fold_quantiles:  # [I, B, A] -> [B, I]
            # max().indices: the first maximal index, like argmax, and faster on CPU
            return self._forward(obs_t).max(dim=-1).indices.T.numpy().astype(np.int64)
        actions = greedy_actions(self._values(obs_t))  # [B, I]
        return actions.numpy().astype(np.int64)


def as_act_fn(policy: ActFn | AgentMLP | QPolicy) -> ActFn:
    """A callable ``obs [B, S] -> actions [B, I]`` from a network, a :class:`QPolicy` or a callable."""
    if isinstance(policy, AgentMLP):
        return GreedyActor(policy)
    if isinstance(policy, QPolicy):
        return GreedyActor(policy.net)
    if callable(policy):
        return policy
    raise ConfigError(f"policy: {type(policy).__name__} is not a network, a QPolicy or a callable")


@dataclass(frozen=True)
class Rollout:
    """Per-step records of a batch of test episodes: ``T`` steps, ``E`` episodes, ``I`` UAVs."""

    env_config: EnvConfig
    seed: int
    test_reward: np.ndarray  # [T, E] the paper's test reward per step
    reward: np.ndarray  # [T, E] the training reward (what datasets store)
    mean_aoi: np.ndarray  # [T, E]
    sum_power: np.ndarray  # [T, E] lambda * sum of powers
    sum_power_w: np.ndarray  # [T, E] watts
    penalty: np.ndarray  # [T, E]
    in_risk_region: np.ndarray  # [T, E, I] bool
    risk_event: np.ndarray  # [T, E, I] bool
    actions: np.ndarray  # [T, E, I] int64
    positions: np.ndarray | None  # [T + 1, E, I, 2] int64 (start cell first), if recorded

    @property
    def episodes(self) -> int:
        return int(self.test_reward.shape[1])

    def episode_returns(self) -> np.ndarray:
        """``[E]``: the episode sums of the test reward (raw units, not divided by 1000)."""
        return self.test_reward.sum(axis=0)

    def metrics(self) -> dict[str, float]:
        """The paper's metrics (see the module docstring), as plain floats."""
        returns = self.episode_returns()
        mean_aoi = float(self.mean_aoi.mean())
        return {
            "return_avg": float(returns.mean()) / RETURN_SCALE,
            "return_cvar": empirical_cvar(returns, CVAR_LEVEL) / RETURN_SCALE,
            "violations_pct": 100.0 * float(self.in_risk_region.any(axis=2).mean()),
            "mean_aoi": mean_aoi,
            "sum_aoi": self.env_config.n_devices * mean_aoi,
            "sum_power_w": float(self.sum_power_w.mean()),
            "sum_power": float(self.sum_power.mean()),
        }


def _width(act: object) -> int:
    net = act.net if isinstance(act, QPolicy) else act
    if isinstance(net, AgentMLP):
        return max((*net.spec.hidden, net.spec.n_actions * net.spec.n_quantiles))
    return DEFAULT_WIDTH


def check_episodes(
    episodes: Any, env_config: EnvConfig, record_positions: bool = False, width: int = DEFAULT_WIDTH
) -> int:
    """``episodes`` must be an integer in ``[1, max_test_episodes(...)]``; returns it as an ``int``."""
    if isinstance(episodes, np.integer):
        episodes = int(episodes)
    check_int("episodes", episodes, 1)
    high = max_test_episodes(env_config, record_positions, width)
    if episodes > high:
        need = episodes * episode_bytes(env_config, record_positions, width)
        raise ConfigError(
            f"episodes: {episodes} test episodes need about {memory_text(need)} of memory; allowed: an integer "
            f"in [1, {high}] (at most {memory_text(MAX_ROLLOUT_BYTES)} for a rollout)"
        )
    return int(episodes)


def rollout(
    act: ActFn | AgentMLP | QPolicy,
    env_config: EnvConfig,
    episodes: int = 100,
    seed: int = TEST_SEED,
    record_positions: bool = False,
) -> Rollout:
    """Run ``episodes`` test episodes greedily, all as one batch; episode b uses the seed ``seed + b``.

    ``act`` maps observations ``[E, S]`` to joint actions ``[E, I]`` (a network or a
    :class:`QPolicy` is wrapped in a :class:`GreedyActor`). ``record_positions`` also keeps the
    UAVs' cells at every step (for trajectory plots such as the paper's Fig. 6). ``episodes`` is
    checked before anything is built: at most :func:`max_test_episodes` (memory).
    """
    episodes = check_episodes(episodes, env_config, record_positions, _width(act))
    check_seed("seed", seed, episodes)
    act_fn = as_act_fn(act)
    env = make_vector(env_config, num_envs=int(episodes), autoreset=False)
    obs, _ = env.reset(seed=int(seed))
    t_max, e, i = env_config.episode_length, int(episodes), env_config.n_uavs
    keys = ("test_reward", "reward", "mean_aoi", "sum_power", "sum_power_w", "penalty")
    rec = {k: np.zeros((t_max, e)) for k in keys}
    in_risk = np.zeros((t_max, e, i), dtype=bool)
    risk_event = np.zeros((t_max, e, i), dtype=bool)
    actions_rec = np.zeros((t_max, e, i), dtype=np.int64)
    positions = np.zeros((t_max + 1, e, i, 2), dtype=np.int64) if record_positions else None
    if positions is not None:
        positions[0] = env.positions
    steps = t_max
    for t in range(t_max):
        actions = act_fn(obs)  # [E, I]
        obs, rewards, terminations, truncations, info = env.step(actions)
        actions_rec[t] = actions
        rec["reward"][t] = rewards
        for key in ("test_reward", "mean_aoi", "sum_power", "sum_power_w", "penalty"):
            rec[key][t] = info[key]
        in_risk[t] = info["in_risk_region"]
        risk_event[t] = info["risk_event"]
        if positions is not None:
            positions[t + 1] = env.positions
        done = terminations | truncations  # [E]
        if done.any():
            if not done.all():
                raise RuntimeError("test episodes ended at different steps; the batched rollout assumes equal lengths")
            steps = t + 1
            break
    cut = slice(0, steps)
    return Rollout(
        env_config=env_config,
        seed=int(seed),
        test_reward=rec["test_reward"][cut],
        reward=rec["reward"][cut],
        mean_aoi=rec["mean_aoi"][cut],
        sum_power=rec["sum_power"][cut],
        sum_power_w=rec["sum_power_w"][cut],
        penalty=rec["penalty"][cut],
        in_risk_region=in_risk[cut],
        risk_event=risk_event[cut],
        actions=actions_rec[cut],
        positions=None if positions is None else positions[: steps + 1],
    )


def evaluate_policy(
    act: ActFn | AgentMLP | QPolicy, env_config: EnvConfig, episodes: int = 100, seed: int = TEST_SEED
) -> dict[str, float]:
    """The paper's test metrics of a greedy policy on ``episodes`` test episodes (seeds ``seed + b``).

    Keys: :data:`METRIC_KEYS` (returns in the paper's units, divided by 1000).
    """
    return rollout(act, env_config, episodes=episodes, seed=seed).metrics()


__all__ = [
    "CVAR_LEVEL",
    "MAX_ROLLOUT_BYTES",
    "METRIC_KEYS",
    "RETURN_SCALE",
    "TEST_SEED",
    "GreedyActor",
    "Rollout",
    "as_act_fn",
    "check_episodes",
    "episode_bytes",
    "evaluate_policy",
    "max_test_episodes",
    "memory_text",
    "rollout",
]
