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

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from riskmarl.envs import EnvConfig, make_vector
from riskmarl.errors import ConfigError
from riskmarl.nets import AgentMLP, ImplicitQuantileMLP
from riskmarl.policy import GreedyActor, QPolicy
from riskmarl.risk import empirical_cvar
from riskmarl.text import memory_text
from riskmarl.validation import check_int, check_seed

#: Environment seed of test episode 0; episode b uses TEST_SEED + b.
TEST_SEED = 1_000_000_000
#: The level of the CVaR of the test returns (Table III: CVaR_0.15).
CVAR_LEVEL = 0.15
#: Returns are reported divided by this (the paper's figures and Table III).
RETURN_SCALE = 1000.0
#: The keys of :func:`evaluate_policy`'s result, in the order of ``metrics.csv``.
METRIC_KEYS = ("return_avg", "return_cvar", "violations_pct", "mean_aoi", "sum_aoi", "sum_power_w", "sum_power")
#: The levels of the tail diagnostics (:meth:`Rollout.tail_metrics`): CVaR at 5 %, 15 % and 25 %.
TAIL_LEVELS = (0.05, 0.15, 0.25)
#: The keys of :meth:`Rollout.tail_metrics` (``worse_than_data`` only when the dataset's worst
#: episode return is given).
TAIL_KEYS = ("return_cvar_05", "return_cvar_15", "return_cvar_25", "worse_than_data")
#: The key of the share of stuck episodes (:func:`stuck_episodes`), in percent; in
#: :meth:`Rollout.tail_metrics` when the rollout recorded the UAVs' cells.
STUCK_KEY = "stuck_pct"

#: Memory one rollout may take (its records, the environment and the actor's activations): 2 GiB.
MAX_ROLLOUT_BYTES = 2 * 2**30
#: Hidden width assumed for an actor given as a plain callable (the published networks' 256).
DEFAULT_WIDTH = 256

ActFn = Callable[[np.ndarray], np.ndarray]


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


def as_act_fn(policy: ActFn | AgentMLP | ImplicitQuantileMLP | QPolicy) -> ActFn:
    """A callable ``obs [B, S] -> actions [B, I]`` from a network, a :class:`QPolicy` (greedy on its
    own risk measure) or a callable."""
    if isinstance(policy, AgentMLP | ImplicitQuantileMLP):
        return GreedyActor(policy)
    if isinstance(policy, QPolicy):
        return policy.actor()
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

    def episode_slice(self, start: int, stop: int) -> Rollout:
        """The episodes ``start .. stop - 1`` of the batch, as a rollout of their own. The arrays are
        contiguous copies: numpy's sums then run in the order they run on a rollout of those
        episodes alone (a strided view can sum in another order, and differ in the last digit)."""

        def cut(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(a[:, start:stop])

        return Rollout(
            env_config=self.env_config,
            seed=self.seed,
            test_reward=cut(self.test_reward),
            reward=cut(self.reward),
            mean_aoi=cut(self.mean_aoi),
            sum_power=cut(self.sum_power),
            sum_power_w=cut(self.sum_power_w),
            penalty=cut(self.penalty),
            in_risk_region=cut(self.in_risk_region),
            risk_event=cut(self.risk_event),
            actions=cut(self.actions),
            positions=None if self.positions is None else cut(self.positions),
        )

    def episode_returns(self) -> np.ndarray:
        """``[E]``: the episode sums of the test reward (raw units, not divided by 1000)."""
        return self.test_reward.sum(axis=0)

    def tail_metrics(self, dataset_worst: float | None = None) -> dict[str, float]:
        """The tail diagnostics of the episode returns (:func:`tail_metrics`), and, when the cells
        were recorded, :data:`STUCK_KEY`: the percentage of stuck episodes (:func:`stuck_episodes`)."""
        out = tail_metrics(self.episode_returns(), dataset_worst)
        if self.positions is not None:
            out[STUCK_KEY] = 100.0 * float(stuck_episodes(self.positions).mean())
        return out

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


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads (0: leave torch's setting), then restore it
    (training and the risk frontier run on a fixed count, so that their numbers are reproducible)."""
    before = torch.get_num_threads()
    if n > 0:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def tail_metrics(
    returns: np.ndarray, dataset_worst: float | None = None, scale: float = RETURN_SCALE
) -> dict[str, float]:
    """Tail diagnostics of episode returns (raw units): CVaR at :data:`TAIL_LEVELS` divided by
    ``scale`` (1000, the paper's units; 1 for a PettingZoo env's returns) (``return_cvar_05``,
    ``return_cvar_15``, ``return_cvar_25``), and, when the worst episode return of the dataset (in
    the same units, as :func:`riskmarl.data.card.dataset_card` reports it) is given,
    ``worse_than_data``: how many test episodes returned less than it."""
    out = {f"return_cvar_{round(100 * level):02d}": empirical_cvar(returns, level) / scale for level in TAIL_LEVELS}
    if dataset_worst is not None:
        out["worse_than_data"] = float(np.sum(np.asarray(returns, dtype=np.float64) / scale < dataset_worst))
    return out


def stuck_episodes(positions: np.ndarray) -> np.ndarray:
    """``positions [T + 1, E, I, 2]`` (a rollout's recorded cells, the start cell first) ->
    ``[E]`` bool: the *stuck* episodes, those in which at least one UAV stays in one cell through
    the whole second half of the episode (from step ``T // 2`` to the end).

    A UAV that keeps pushing against the border of the grid stays in its cell too (moves are
    clipped), so parking at the border counts. The behaviour policies of the paper's datasets
    never do it (docs/experiments.md, "Stuck episodes"): it marks an offline policy that has left
    the states its data covers."""
    cells = np.asarray(positions)
    if cells.ndim != 4 or cells.shape[-1] != 2 or cells.shape[0] < 2:
        raise ConfigError(f"positions: shape {list(cells.shape)}; allowed: [T + 1, E, I, 2] with T >= 1")
    steps = cells.shape[0] - 1
    half = cells[steps // 2 :]  # [T - T // 2 + 1, E, I, 2]
    still = np.all(half == half[-1:], axis=(0, 3))  # [E, I]: this UAV never left its cell
    return np.asarray(still.any(axis=1))


def visit_counts(positions: np.ndarray, grid_size: int) -> np.ndarray:
    """``positions [T + 1, E, I, 2]`` (a rollout's recorded cells) -> ``[grid_size, grid_size]``
    int64: how often any UAV was in cell ``(x, y)`` (indexed ``[x, y]``), over every step and episode."""
    cells = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
    flat = np.clip(cells[:, 0], 0, grid_size - 1) * grid_size + np.clip(cells[:, 1], 0, grid_size - 1)
    return np.bincount(flat, minlength=grid_size * grid_size).reshape(grid_size, grid_size)


def _width(act: object) -> int:
    net = act.net if isinstance(act, QPolicy | GreedyActor) else act
    if isinstance(net, AgentMLP):
        return max((*net.spec.hidden, net.spec.n_actions * net.spec.n_quantiles))
    if isinstance(net, ImplicitQuantileMLP):
        return max((*net.spec.hidden, net.spec.n_actions))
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
    act: ActFn | AgentMLP | ImplicitQuantileMLP | QPolicy,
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
    seeds = int(seed) + np.arange(int(episodes))
    return _run_episodes(as_act_fn(act), env_config, seeds, int(seed), record_positions)


def rollout_many(
    acts: Sequence[ActFn | AgentMLP | ImplicitQuantileMLP | QPolicy],
    env_config: EnvConfig,
    episodes: int = 100,
    seed: int = TEST_SEED,
) -> list[Rollout]:
    """:func:`rollout` of each of R policies on the same ``episodes`` test episodes, all ``R x
    episodes`` of them stepped as one vector env batch (the stacked runs of a sweep).

    Policy r plays slots ``r E .. (r + 1) E - 1``, reset with the seeds ``seed + b``: the
    environment's draws are a function of the episode's seed alone (:mod:`riskmarl.envs.rng`),
    so each returned :class:`Rollout` equals ``rollout(acts[r], env_config, episodes, seed)``.
    More policies than the rollout memory limit (:func:`max_test_episodes`) allows in one batch
    run in several batches.
    """
    if not acts:
        raise ConfigError("acts: expected at least one policy")
    e = check_episodes(episodes, env_config)
    check_seed("seed", seed, e)
    fns = [as_act_fn(a) for a in acts]
    per_batch = max(1, max_test_episodes(env_config) // e)
    out: list[Rollout] = []
    for first in range(0, len(fns), per_batch):
        chunk = fns[first : first + per_batch]

        def act_all(obs: np.ndarray, chunk: list[ActFn] = chunk) -> np.ndarray:
            return np.concatenate([fn(obs[r * e : (r + 1) * e]) for r, fn in enumerate(chunk)])

        seeds = np.tile(int(seed) + np.arange(e), len(chunk))
        whole = _run_episodes(act_all, env_config, seeds, int(seed), record_positions=False)
        out += [whole.episode_slice(r * e, (r + 1) * e) for r in range(len(chunk))]
    return out


def _run_episodes(
    act_fn: ActFn, env_config: EnvConfig, seeds: np.ndarray, seed: int, record_positions: bool
) -> Rollout:
    """The greedy episodes of ``act_fn``, slot b reset with ``seeds[b]``, as one batch."""
    e = int(seeds.shape[0])
    env = make_vector(env_config, num_envs=e, autoreset=False)
    obs, _ = env.reset(seed=seeds)
    t_max, i = env_config.episode_length, env_config.n_uavs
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
        seed=seed,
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
    act: ActFn | AgentMLP | ImplicitQuantileMLP | QPolicy,
    env_config: EnvConfig,
    episodes: int = 100,
    seed: int = TEST_SEED,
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
    "STUCK_KEY",
    "TAIL_KEYS",
    "TAIL_LEVELS",
    "TEST_SEED",
    "GreedyActor",
    "Rollout",
    "as_act_fn",
    "check_episodes",
    "episode_bytes",
    "evaluate_policy",
    "max_test_episodes",
    "rollout",
    "rollout_many",
    "stuck_episodes",
    "tail_metrics",
    "torch_threads",
    "visit_counts",
]
