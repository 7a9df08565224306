"""Batched greedy test episodes on a PettingZoo environment, and their metrics.

The PettingZoo counterpart of :mod:`riskmarl.evaluate`: ``episodes`` copies of the environment
(:class:`riskmarl.envs.pz.VectorEnv`) step together, copy ``e`` reset with the seed ``seed + e``,
and one call of the actor per time step computes every agent's action in every running copy.
Copies end when the environment says so (all agents terminated or truncated); the loop stops
when every copy has ended.

Metrics (:func:`evaluate_pz_policy`; the keys of :data:`riskmarl.evaluate.METRIC_KEYS`, so that a
run's ``metrics.csv`` has the same columns on every environment):

* ``return_avg``: the mean over episodes of the episode sum of the team reward (the sum of the
  agents' rewards, :class:`~riskmarl.envs.pz.VectorEnv`), in the environment's own units (not
  divided by 1000 as the UAV returns are);
* ``return_cvar``: CVaR_0.15 of those episode returns (the mean of the worst ``ceil(0.15 n)``);
* ``violations_pct``: with ``violation_info=KEY``, the percentage of time steps (over every
  episode's steps) at which ``infos[agent][KEY]`` is true for at least one agent; NaN without it;
* ``mean_aoi``, ``sum_aoi``, ``sum_power_w``, ``sum_power``: the UAV environment's quantities,
  NaN here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from riskmarl.envs.pz import PZEnvSpec, VectorEnv
from riskmarl.errors import ConfigError
from riskmarl.evaluate import CVAR_LEVEL, TEST_SEED, tail_metrics
from riskmarl.risk import empirical_cvar
from riskmarl.validation import check_int, check_seed

#: ``act(obs [E, I, O], masks [E, I, A]) -> actions [E, I]``.
MaskedActFn = Callable[[np.ndarray, np.ndarray], np.ndarray]

#: At most this many steps per episode (a guard against an environment that never ends).
MAX_EPISODE_STEPS = 100_000


@dataclass(frozen=True)
class PZRollout:
    """What a batch of test episodes did: per-episode sums (``E`` episodes)."""

    seed: int
    returns: np.ndarray  # [E] the episode sums of the team reward
    lengths: np.ndarray  # [E] steps of each episode
    violation_steps: np.ndarray | None  # [E] steps at which some agent's infos[KEY] was true
    violation_info: str | None

    @property
    def episodes(self) -> int:
        return int(self.returns.shape[0])

    def episode_returns(self) -> np.ndarray:
        return self.returns

    def tail_metrics(self, dataset_worst: float | None = None) -> dict[str, float]:
        """The tail diagnostics of the episode returns (:func:`riskmarl.evaluate.tail_metrics`, in the
        env's own units, not divided by 1000)."""
        return tail_metrics(self.returns, dataset_worst, scale=1.0)

    def metrics(self) -> dict[str, float]:
        """The metrics of the module docstring, as plain floats."""
        nan = float("nan")
        if self.violation_steps is None:
            violations = nan
        else:
            violations = 100.0 * float(self.violation_steps.sum()) / max(1, int(self.lengths.sum()))
        return {
            "return_avg": float(self.returns.mean()),
            "return_cvar": empirical_cvar(self.returns, CVAR_LEVEL),
            "violations_pct": violations,
            "mean_aoi": nan,
            "sum_aoi": nan,
            "sum_power_w": nan,
            "sum_power": nan,
        }


def _flag(info: Any, key: str) -> bool:
    """Whether one agent's info dict has ``key`` true (a missing key is false)."""
    if not isinstance(info, dict) or key not in info:
        return False
    value = np.asarray(info[key])
    return bool(value.any())


def rollout_pz(
    act: MaskedActFn,
    spec: PZEnvSpec,
    episodes: int = 100,
    seed: int = TEST_SEED,
    violation_info: str | None = None,
) -> PZRollout:
    """Run ``episodes`` test episodes of ``act`` on ``spec``'s environment, all copies together."""
    check_int("episodes", episodes, 1)
    check_seed("seed", seed, episodes)
    if violation_info is not None and (not isinstance(violation_info, str) or not violation_info):
        raise ConfigError(f"violation_info: {violation_info!r} is not an info key; allowed: a non-empty string")
    env = VectorEnv(spec, int(episodes))
    batch = env.reset(seed=int(seed))
    e = int(episodes)
    returns = np.zeros(e)
    lengths = np.zeros(e, dtype=np.int64)
    violations = np.zeros(e, dtype=np.int64) if violation_info is not None else None
    for _ in range(MAX_EPISODE_STEPS):
        running = ~env.done
        if not running.any():
            break
        acting = batch.acting()  # agents that have left: zero observations, only action 0 (as the datasets)
        actions = np.asarray(act(acting.obs, acting.mask), dtype=np.int64)
        batch, rewards, _, _, infos = env.step(actions)
        returns[running] += rewards[running]
        lengths[running] += 1
        if violations is not None:
            assert violation_info is not None
            for index in np.flatnonzero(running).tolist():
                if any(_flag(info, violation_info) for info in infos[index].values()):
                    violations[index] += 1
    else:
        raise ConfigError(f"env: an episode ran {MAX_EPISODE_STEPS} steps without ending; allowed: episodes that end")
    return PZRollout(int(seed), returns, lengths, violations, violation_info)


def evaluate_pz_policy(
    act: MaskedActFn,
    spec: PZEnvSpec,
    episodes: int = 100,
    seed: int = TEST_SEED,
    violation_info: str | None = None,
) -> dict[str, float]:
    """The metrics (module docstring) of ``act`` on ``episodes`` test episodes (seeds ``seed + e``)."""
    return rollout_pz(act, spec, episodes, seed, violation_info).metrics()


__all__ = ["MAX_EPISODE_STEPS", "MaskedActFn", "PZRollout", "evaluate_pz_policy", "rollout_pz"]
