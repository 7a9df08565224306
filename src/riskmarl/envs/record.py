"""The rollout recorder: every step of a batch of episodes on any batch env, as arrays.

:func:`record_episodes` runs one episode in every copy of a :class:`~riskmarl.envs.batch.BatchEnv`
(reset with the given seeds), acting with an action function until every copy is done, and keeps
each step's arrays (:class:`Recording`): the training and the report rewards (float64), the
actions, the violation flags (where the env has a violation key), the env's own step metrics
(float64, or bool flags) and, when asked for, the agents' cells and the global states. Episodes
end where the env says (the UAV world's all at ``episode_length``; a PettingZoo env's at their own
steps): ``lengths`` holds each episode's steps, and its later rows are zeros. The records are
preallocated for the env's episode length where it is known (the UAV world), else grow by doubling.

The test metrics of :mod:`riskmarl.evaluate` (its ``Rollout``), the trajectories and frames of
:mod:`riskmarl.envs.animate` are all read from these records.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Self

import numpy as np

from riskmarl.envs.batch import BatchEnv, Seeds, StepMetric
from riskmarl.envs.meta import EnvMeta
from riskmarl.errors import ConfigError

#: At most this many steps per episode (a guard against an environment that never ends).
MAX_EPISODE_STEPS = 100_000
#: Steps the records of an env without a known episode length hold at first (they double as needed).
INITIAL_STEPS = 64

#: ``act(state [E, S]) -> actions [E, I]`` where every agent observes the state (and every action
#: is allowed), else ``act(obs [E, I, O], mask [E, I, A]) -> actions [E, I]``.
ActFn = Callable[..., np.ndarray]


@dataclass(frozen=True)
class Recording:
    """Per-step records of a batch of episodes on any :class:`~riskmarl.envs.batch.BatchEnv`:
    ``T`` steps (the longest episode), ``E`` episodes, ``I`` agents. Episode ``e`` ran
    ``lengths[e]`` steps; its later rows are zeros (no reward, no violation)."""

    meta: EnvMeta
    seed: int
    rewards: np.ndarray  # [T, E] float64 the training reward (what datasets store)
    report_rewards: np.ndarray  # [T, E] float64 what returns sum (UAV: the paper's test reward)
    lengths: np.ndarray  # [E] int64 steps of each episode
    actions: np.ndarray  # [T, E, I] int64
    violation: np.ndarray | None  # [T, E, I] bool (meta.violation_key), None without a key
    records: dict[str, np.ndarray]  # the env's own step metrics, [T, E, ...] (float64 or bool)
    step_metrics: tuple[StepMetric, ...] = ()
    positions: np.ndarray | None = None  # [T + 1, E, I, 2] int64 (start cell first), if recorded
    states: np.ndarray | None = None  # [T + 1, E, S] float32 (the start first), if recorded

    @property
    def episodes(self) -> int:
        return int(self.rewards.shape[1])

    @property
    def equal_lengths(self) -> bool:
        """Whether every episode ran all ``T`` steps (the UAV world's always do)."""
        return bool((self.lengths == self.rewards.shape[0]).all())

    def episode_slice(self, start: int, stop: int) -> Self:
        """The episodes ``start .. stop - 1`` of the batch, as a rollout of their own. The arrays are
        contiguous copies: numpy's sums then run in the order they run on a rollout of those
        episodes alone (a strided view can sum in another order, and differ in the last digit)."""

        def cut(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(a[:, start:stop])

        return replace(
            self,
            rewards=cut(self.rewards),
            report_rewards=cut(self.report_rewards),
            lengths=self.lengths[start:stop].copy(),
            actions=cut(self.actions),
            violation=None if self.violation is None else cut(self.violation),
            records={k: cut(v) for k, v in self.records.items()},
            positions=None if self.positions is None else cut(self.positions),
            states=None if self.states is None else cut(self.states),
        )

    def episode_returns(self) -> np.ndarray:
        """``[E]``: the episode sums of :attr:`report_rewards` (raw units, not divided by the scale)."""
        return self.report_rewards.sum(axis=0)

    def discounted_returns(self, gamma: float) -> np.ndarray:
        """``[E]``: each episode's discounted sum of the training reward :attr:`rewards`,
        ``sum_t gamma^t r_t`` (the rows after an episode's end are zeros)."""
        return np.asarray(float(gamma) ** np.arange(self.rewards.shape[0]) @ self.rewards)

    def scaled_returns(self) -> np.ndarray:
        """``[E]``: the episode returns in report units (divided by ``meta.return_scale``)."""
        return self.episode_returns() / self.meta.return_scale

    def step_mean(self, values: np.ndarray) -> float:
        """The mean of ``values [T, E, ...]`` over every recorded step (the steps each episode ran)."""
        if self.equal_lengths:
            return float(values.mean())
        steps = np.arange(values.shape[0])[:, None] < self.lengths[None, :]  # [T, E]
        return float(values[steps].mean())


class _Recorder:
    """Per-step records ``[capacity, ...]``, one array per key: allocated at the first step from its
    values (float64 for floating values, else the value's dtype, or the key's own ``dtype``), all
    doubled when a step does not fit. The keys are fixed at the first step (a
    :class:`~riskmarl.envs.batch.BatchEnv` returns the same step metrics at every step), so a step
    is one assignment per key (:meth:`put`), no look-ups."""

    def __init__(self, capacity: int, dtypes: dict[str, Any] | None = None) -> None:
        self.capacity = max(1, int(capacity))
        self.dtypes = dtypes or {}
        self.keys: tuple[str, ...] = ()
        self.arrays: list[np.ndarray] = []

    def start(self, row: dict[str, Any]) -> None:
        """Allocate one array per key of ``row`` (the first step's values)."""
        self.keys = tuple(row)
        for key, value in row.items():
            value = np.asarray(value)
            kind = self.dtypes.get(key) or (np.float64 if np.issubdtype(value.dtype, np.floating) else value.dtype)
            self.arrays.append(np.zeros((self.capacity, *value.shape), dtype=kind))

    def put(self, t: int, values: Any) -> None:
        """Step ``t``'s ``values``, in the order of :attr:`keys`."""
        if t >= self.capacity:
            self.capacity *= 2
            self.arrays = [np.concatenate([arr, np.zeros_like(arr)]) for arr in self.arrays]
        for arr, value in zip(self.arrays, values, strict=True):
            arr[t] = value

    def take(self, steps: int) -> dict[str, np.ndarray]:
        return {key: arr[:steps] for key, arr in zip(self.keys, self.arrays, strict=True)}


def record_episodes(
    env: BatchEnv,
    act: ActFn,
    seeds: Seeds,
    seed: int = 0,
    record_positions: bool = False,
    record_states: bool = False,
) -> Recording:
    """One episode in every copy of ``env`` (reset with ``seeds``: an integer ``s`` gives copy e
    ``s + e``), acting with ``act`` until every copy is done, every step recorded (the rollout
    recorder). ``act`` gets ``state`` where the env's agents share it (``env.shared_obs``), else
    ``obs``, and the mask where the env gives one (:data:`ActFn`); agents that have left act on
    zeros (:meth:`~riskmarl.envs.batch.Batch.acting`). ``seed`` is what the rollout reports as its
    seed. ``record_positions``: also the agents' cells, where the env has them; ``record_states``:
    also the global states (float32, the start first).

    Episode ``e``'s length is the step after which :attr:`BatchEnv.done` first holds for it (read
    once per step, as the loop's end test)."""
    e = env.num_envs
    batch = env.reset(seeds)
    rec = _Recorder(env.max_steps or INITIAL_STEPS, {"actions": np.int64})
    start = env.positions() if record_positions else None
    extra: dict[str, Any] = {}  # the cells and states: one more row than the steps (the start first)
    if start is not None:
        extra["positions"] = start
    if record_states:
        extra["states"] = batch.state
    cells = _Recorder(rec.capacity + 1, {"states": np.float32})
    if extra:
        cells.start(extra)
        cells.put(0, extra.values())
    shared = env.shared_obs
    lengths = np.zeros(e, dtype=np.int64)
    running = not env.done.all()
    t = 0
    while running:
        if t >= MAX_EPISODE_STEPS:
            raise ConfigError(
                f"env: an episode ran {MAX_EPISODE_STEPS} steps without ending; allowed: episodes that end"
            )
        now = batch.acting()
        mask = now.mask
        seen = now.state if shared else now.obs
        actions = act(seen) if mask is None else act(seen, mask)  # [E, I]
        res = env.step(actions)
        values = [actions, res.rewards, res.report_rewards, *res.metrics.values()]
        if res.violation is not None:
            values.append(res.violation)
        if t == 0:
            keys = ["actions", "rewards", "report_rewards", *res.metrics]
            rec.start(dict(zip([*keys, "violation"], values, strict=False)))
        rec.put(t, values)
        batch = res.batch
        if extra:
            if start is not None:
                extra["positions"] = env.positions()
            if record_states:
                extra["states"] = batch.state
            cells.put(t + 1, extra.values())
        t += 1
        done = env.done
        if done.any():  # the copies that ended at this step: their length is t
            lengths[done & (lengths == 0)] = t
            running = not done.all()
    taken = rec.take(t)
    rows = cells.take(t + 1) if extra else {}
    return Recording(
        meta=env.meta,
        seed=int(seed),
        rewards=taken.pop("rewards"),
        report_rewards=taken.pop("report_rewards"),
        lengths=lengths,
        actions=taken.pop("actions"),
        violation=taken.pop("violation", None),
        records=taken,
        step_metrics=env.step_metrics,
        positions=rows.get("positions"),
        states=rows.get("states"),
    )


__all__ = ["INITIAL_STEPS", "MAX_EPISODE_STEPS", "ActFn", "Recording", "record_episodes"]
