"""The rollout recorder: batched greedy test episodes on any batch env, and their metrics.

One recorder for every environment (:func:`record_episodes`): the test episodes run at once in one
:class:`~riskmarl.envs.batch.BatchEnv` (:func:`~riskmarl.envs.batch.make_batch_env`: the UAV
grid world natively, a PettingZoo env through the adapter), one forward pass per time step computes
every agent's action in every episode, and every step's arrays are kept (:class:`Rollout`, float64
records). Test episode ``b`` (``b = 0 .. episodes - 1``) is reset with the environment seed
``seed + b``; the default ``seed`` is :data:`TEST_SEED` = 10^9, far from the small seeds the
dataset collector uses, so the test episodes are the same for every policy, every epoch and every
run. Episodes end when the env says so (the UAV world's all at ``episode_length``; a PettingZoo
env's at their own steps); the loop stops when every episode has ended.

Metrics (:meth:`Rollout.metrics`, ``docs/training.md``); what differs between envs comes from
their :class:`~riskmarl.envs.meta.EnvMeta` and their batch env, never from their kind:

* ``return_avg``: the mean over episodes of the episode sum of the report reward (the UAV world:
  the paper's test reward ``-(mean AoI) - (lambda sum P + penalties) / I``; elsewhere the team
  reward), divided by ``meta.return_scale`` (the UAV world: 1000, as in the paper's figures and
  Table III; elsewhere 1);
* ``return_cvar``: CVaR_0.15 of those episode returns, the mean of the worst ``ceil(0.15 n)``
  episodes (15 of 100), divided by the same scale;
* ``violations_pct``, only where the env defines violations (``meta.violation_key``; the UAV
  world: a UAV in the risk region): the percentage of test time steps at which the flag is true for
  at least one agent; left out of the metrics otherwise;
* the env's own step metrics (``BatchEnv.step_metrics``), each averaged over all test time steps:
  the UAV world's ``mean_aoi`` (the mean AoI over devices), ``sum_aoi`` (M times it),
  ``sum_power_w`` (the sum of the served devices' transmit powers in watts) and ``sum_power``
  (lambda times it); none for a PettingZoo env.

Memory: a rollout keeps every step of every episode, so ``episodes`` is bounded by
:func:`max_test_episodes`, what fits in :data:`MAX_ROLLOUT_BYTES` (2 GiB) at
:func:`episode_bytes` per episode (24 kB for paper-2uav: at most 89,000 episodes, 79,000 with
recorded positions; the paper evaluates 100), where the episode length is known in advance.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch

from riskmarl.envs import record
from riskmarl.envs.batch import BatchEnv, Seeds, episode_size, make_batch_env
from riskmarl.envs.config import EnvConfig
from riskmarl.envs.pz import PZEnvSpec
from riskmarl.envs.record import MAX_EPISODE_STEPS, ActFn, Recording
from riskmarl.errors import ConfigError
from riskmarl.nets import AgentMLP, ImplicitQuantileMLP
from riskmarl.policy import GreedyActor, QPolicy
from riskmarl.risk import empirical_cvar
from riskmarl.text import memory_text
from riskmarl.validation import check_int, check_seed

#: An environment reports and rollouts run on: a UAV scenario or a PettingZoo env spec.
Env = EnvConfig | PZEnvSpec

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



def episode_bytes(env: Env, record_positions: bool = False, width: int = DEFAULT_WIDTH) -> int | None:
    """Memory one test episode of :func:`rollout` takes, in bytes (an upper estimate); None where
    the env's episode length is not known in advance (a PettingZoo env: no bound).

    Per step ``T``: the two float64 rewards and the env's float64 step metrics, and, per agent,
    the violation flag, the env's per-agent flags and the int64 action (plus, with
    ``record_positions``, the int64 cell); per episode: the environment's state
    (:func:`~riskmarl.envs.batch.episode_size`) and the actor's activations (float32 ``[I, width]``
    twice, the ``[I, A]`` scores). That working set counts three times: the step's temporaries and
    the allocator's slack (measured peak memory of paper-2uav and paper-3uav rollouts: 1.6 to 2.3
    times the working set).
    """
    size = episode_size(env)
    if size.steps is None:
        return None
    t, i = size.steps, size.n_agents
    records = t * ((2 + size.float_metrics) * 8 + i * (1 + size.bool_metrics + 8))
    if record_positions:
        records += (t + 1) * i * 2 * 8
    actor = i * (2 * width + 2 * size.n_actions) * 4
    return records + 3 * (size.env_bytes + actor)


def max_test_episodes(env: Env, record_positions: bool = False, width: int = DEFAULT_WIDTH) -> int | None:
    """The most test episodes one rollout may run: :data:`MAX_ROLLOUT_BYTES` / :func:`episode_bytes`
    (None: no bound, the episode length not being known)."""
    per_episode = episode_bytes(env, record_positions, width)
    return None if per_episode is None else max(1, MAX_ROLLOUT_BYTES // per_episode)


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
class Rollout(Recording):
    """Per-step records of a batch of test episodes (:class:`~riskmarl.envs.record.Recording`:
    ``rewards``, ``report_rewards`` [T, E], ``lengths`` [E], ``actions``, ``violation`` [T, E, I],
    the env's ``records``, ``positions``) and their metrics (the module docstring)."""

    def tail_metrics(self, dataset_worst: float | None = None) -> dict[str, float]:
        """The tail diagnostics of the episode returns (:func:`tail_metrics`, in report units), and,
        when the cells were recorded, :data:`STUCK_KEY`: the percentage of stuck episodes
        (:func:`stuck_episodes`)."""
        out = tail_metrics(self.episode_returns(), dataset_worst, scale=self.meta.return_scale)
        if self.positions is not None:
            out[STUCK_KEY] = 100.0 * float(stuck_episodes(self.positions).mean())
        return out

    def metrics(self) -> dict[str, float]:
        """The metrics of the module docstring, as plain floats: ``return_avg``, ``return_cvar``,
        ``violations_pct`` where the env defines violations, then the env's own step metrics."""
        returns = self.episode_returns()
        out = {
            "return_avg": self.meta.scaled(float(returns.mean())),
            "return_cvar": self.meta.scaled(empirical_cvar(returns, CVAR_LEVEL)),
        }
        if self.violation is not None:
            out["violations_pct"] = 100.0 * self.step_mean(np.asarray(self.violation.any(axis=2)))
        for metric in self.step_metrics:
            out[metric.name] = metric.factor * self.step_mean(self.records[metric.source])
        return out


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


def check_episodes(episodes: Any, env: Env, record_positions: bool = False, width: int = DEFAULT_WIDTH) -> int:
    """``episodes`` must be an integer in ``[1, max_test_episodes(...)]``; returns it as an ``int``."""
    if isinstance(episodes, np.integer):
        episodes = int(episodes)
    check_int("episodes", episodes, 1)
    high = max_test_episodes(env, record_positions, width)
    if high is not None and episodes > high:
        need = episodes * (episode_bytes(env, record_positions, width) or 0)
        raise ConfigError(
            f"episodes: {episodes} test episodes need about {memory_text(need)} of memory; allowed: an integer "
            f"in [1, {high}] (at most {memory_text(MAX_ROLLOUT_BYTES)} for a rollout)"
        )
    return int(episodes)


def rollout(
    act: ActFn | AgentMLP | ImplicitQuantileMLP | QPolicy,
    env: Env,
    episodes: int = 100,
    seed: int = TEST_SEED,
    record_positions: bool = False,
    violation_key: str | None = None,
) -> Rollout:
    """Run ``episodes`` test episodes greedily, all as one batch; episode b uses the seed ``seed + b``.

    ``act`` maps what the agents see to joint actions ``[E, I]`` (:data:`ActFn`; a network or a
    :class:`QPolicy` is wrapped in a :class:`GreedyActor`). ``record_positions`` also keeps the
    agents' cells at every step where the env has them (for trajectory plots such as the paper's
    Fig. 6). ``violation_key``: a PettingZoo env's violation flag (an info key; None: no
    violations). ``episodes`` is checked before anything is built: at most
    :func:`max_test_episodes` (memory).
    """
    episodes = check_episodes(episodes, env, record_positions, _width(act))
    check_seed("seed", seed, episodes)
    batch_env = make_batch_env(env, episodes, violation_key)
    try:
        return record_episodes(batch_env, as_act_fn(act), int(seed), int(seed), record_positions)
    finally:
        batch_env.close()


def rollout_many(
    acts: Sequence[ActFn | AgentMLP | ImplicitQuantileMLP | QPolicy],
    env: Env,
    episodes: int = 100,
    seed: int = TEST_SEED,
    violation_key: str | None = None,
) -> list[Rollout]:
    """:func:`rollout` of each of R policies on the same ``episodes`` test episodes, all ``R x
    episodes`` of them stepped as one batch env (the stacked runs of a sweep).

    Policy r plays copies ``r E .. (r + 1) E - 1``, reset with the seeds ``seed + b``: an episode
    is a function of its seed and its actions alone (the UAV world's draws come from the seed,
    :mod:`riskmarl.envs.rng`), so each returned :class:`Rollout` equals ``rollout(acts[r], env,
    episodes, seed)``. More policies than the rollout memory limit (:func:`max_test_episodes`)
    allows in one batch run in several batches.
    """
    if not acts:
        raise ConfigError("acts: expected at least one policy")
    e = check_episodes(episodes, env)
    check_seed("seed", seed, e)
    fns = [as_act_fn(a) for a in acts]
    high = max_test_episodes(env)
    per_batch = len(fns) if high is None else max(1, high // e)
    out: list[Rollout] = []
    for first in range(0, len(fns), per_batch):
        chunk = fns[first : first + per_batch]

        def act_all(x: np.ndarray, *mask: np.ndarray, chunk: list[ActFn] = chunk) -> np.ndarray:
            parts = (slice(r * e, (r + 1) * e) for r in range(len(chunk)))
            return np.concatenate([fn(x[p], *(m[p] for m in mask)) for fn, p in zip(chunk, parts, strict=True)])

        seeds = np.tile(int(seed) + np.arange(e), len(chunk))
        batch_env = make_batch_env(env, len(seeds), violation_key)
        try:
            whole = record_episodes(batch_env, act_all, seeds, int(seed))
        finally:
            batch_env.close()
        out += [whole.episode_slice(r * e, (r + 1) * e) for r in range(len(chunk))]
    return out


def record_episodes(
    env: BatchEnv, act: ActFn, seeds: Seeds, seed: int = TEST_SEED, record_positions: bool = False
) -> Rollout:
    """:func:`riskmarl.envs.record.record_episodes` of ``act`` on ``env``, as a :class:`Rollout`."""
    recording = record.record_episodes(env, act, seeds, seed, record_positions)
    return Rollout(**{f.name: getattr(recording, f.name) for f in fields(recording)})


def evaluate_policy(
    act: ActFn | AgentMLP | ImplicitQuantileMLP | QPolicy,
    env: Env,
    episodes: int = 100,
    seed: int = TEST_SEED,
    violation_key: str | None = None,
) -> dict[str, float]:
    """The test metrics (:meth:`Rollout.metrics`) of a greedy policy on ``episodes`` test episodes
    (seeds ``seed + b``): for the UAV world the keys :data:`METRIC_KEYS`, returns in the paper's
    units (divided by 1000)."""
    return rollout(act, env, episodes=episodes, seed=seed, violation_key=violation_key).metrics()


__all__ = [
    "CVAR_LEVEL",
    "MAX_EPISODE_STEPS",
    "MAX_ROLLOUT_BYTES",
    "METRIC_KEYS",
    "RETURN_SCALE",
    "STUCK_KEY",
    "TAIL_KEYS",
    "TAIL_LEVELS",
    "TEST_SEED",
    "ActFn",
    "Env",
    "GreedyActor",
    "Rollout",
    "as_act_fn",
    "check_episodes",
    "episode_bytes",
    "evaluate_policy",
    "max_test_episodes",
    "record_episodes",
    "rollout",
    "rollout_many",
    "stuck_episodes",
    "tail_metrics",
    "torch_threads",
    "visit_counts",
]
