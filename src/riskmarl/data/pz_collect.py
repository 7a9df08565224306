"""Dataset collection in PettingZoo envs (:mod:`riskmarl.envs.pz`), with the behaviours of the UAV env.

The behaviours mean what they mean for the UAV env (:mod:`riskmarl.data.collect`):

- ``online-dqn``: independent DQN, one Q-network per agent on **its own observation**, trained
  online while it acts (:class:`riskmarl.data.online_dqn.OnlineDQN`, the UAV world's one, on
  per-agent inputs with action masks); the dataset is the slice ``[start, start + fraction)`` of
  its experience (default 16 % from the midpoint); its final networks are saved beside the
  dataset as a policy file of :mod:`riskmarl.policy`'s format
  (:func:`~riskmarl.data.collect.behaviour_policy_path`).
- ``replay``: the same run, all of its experience.
- ``random``: each agent's action uniform over its allowed actions
  (:func:`riskmarl.envs.pz.masked_random_actions`).
- ``expert`` / ``medium``: epsilon-greedy rollouts of a policy (a policy file whose network takes
  per-agent observations, e.g. the one ``online-dqn`` saves, or an
  ``act(obs [B, I, O], mask [B, I, A]) -> [B, I]`` callable); default epsilon 0.05 / 0.3.

**Batching.** Every behaviour steps ``num_envs`` copies of the env together
(:class:`~riskmarl.envs.pz.VectorEnv`): episodes run in *waves* of ``num_envs``, episode ``e``
(0-based) in the copy reset with seed ``seed + e``; a wave ends when all of its episodes have
ended (copies are not auto-reset). Acting is one forward pass for the whole wave, and the online
DQN's bookkeeping (exploration draws, replay insertion) is done on arrays. The online DQN takes
``updates_per_step`` gradient steps (default 1) per vector step, so with ``num_envs`` copies it
learns once per ``num_envs / updates_per_step`` transitions (``num_envs=1, updates_per_step=1``:
the classic one step per transition). The data of a seed depend on ``num_envs``.

**The online DQN** (Mnih et al. 2015; independent learners, Tan 1993): agent i's loss is eq. (13)
of the paper on its own observation ``o^i`` with the team reward ``r = sum_j r^j``, the maximum
only over the allowed next actions, ``w_bi`` = 1 where agent i acted and ``d_bi`` = 1 where agent
i's own episode terminated (a truncation bootstraps): :meth:`riskmarl.data.online_dqn.OnlineDQN.loss`.
Its replay is :class:`riskmarl.data.online_dqn.Replay` (a ring of ``buffer_size`` rows). A
warm-up of ``learning_starts`` transitions of random allowed actions fills the replay only (not the
log), from waves reset with the run's seeds. Hyperparameters: :class:`~riskmarl.data.OnlineDQNConfig`.

Randomness: ``numpy.random.default_rng(seed)`` for exploration and minibatches,
``torch.manual_seed(seed)`` in a forked RNG state for the initialisation, the envs' seeds as
above. PyTorch runs with one thread during the run. The whole run is kept in memory, at most
:data:`~riskmarl.data.collect.MAX_COLLECT_BYTES` (checked as it grows: the episode lengths of an
arbitrary env are not known in advance).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from riskmarl.data.collect import (
    COLLECT_COPIES,
    MAX_COLLECT_BYTES,
    Progress,
    ProgressFn,
    collect,
)
from riskmarl.data.dataset import PZ_INFO_ARRAYS
from riskmarl.data.online_dqn import OnlineDQN, OnlineDQNConfig, Replay
from riskmarl.envs.pz import (
    ActFn,
    EnvRef,
    PZBatch,
    PZEnvSpec,
    VectorEnv,
    masked_random_actions,
    probe_env,
)
from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.policy import load_policy
from riskmarl.text import memory_text
from riskmarl.validation import check_int

#: Copies of the env stepped together by default (every behaviour).
DEFAULT_NUM_ENVS = 16

#: The per-row arrays of a run's log, in the dataset's names.
_LOG_FIELDS = (
    "observations",
    "actions",
    "rewards",
    "next_observations",
    "terminals",
    "truncations",
    "states",
    "next_states",
    "action_masks",
    "next_action_masks",
    *(f"infos/{k}" for k in PZ_INFO_ARRAYS),
)


def pz_transition_bytes(spec: PZEnvSpec) -> int:
    """Bytes of one logged transition: two observations ``[I, O]`` and states ``[S]`` (float32),
    two masks ``[I, A]`` (bool), actions (int64), the reward, two flags and the infos."""
    i, o, s, a = spec.n_agents, spec.obs_dim, spec.state_dim, spec.n_actions
    return 2 * 4 * i * o + 2 * 4 * s + 2 * i * a + 8 * i + 4 + 2 + i + 4 * i + i


# ---------------------------------------------------------------------------------------- the run
#: ``choose(batch, step) -> actions [E, I]``; ``step`` counts the run's transitions so far.
Chooser = Callable[[PZBatch, int], np.ndarray]
#: ``learn(rows)``: the valid transitions of one vector step (replay rows), after it.
Learner = Callable[[list[np.ndarray]], None]
#: ``on_episodes(episodes done, the wave's team returns)``, after each wave.
WaveFn = Callable[[int, np.ndarray], None]


class _Log:
    """A run's transitions in episode order, kept as wave chunks; bounded by MAX_COLLECT_BYTES."""

    def __init__(self, spec: PZEnvSpec) -> None:
        self.chunks: list[dict[str, np.ndarray]] = []
        self.rows = 0
        self.row_bytes = COLLECT_COPIES * pz_transition_bytes(spec)

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        self.rows += len(chunk["actions"])
        if self.rows * self.row_bytes > MAX_COLLECT_BYTES:
            raise ConfigError(
                f"episodes: the run has reached {self.rows} transitions, which need about "
                f"{memory_text(self.rows * self.row_bytes)} of memory; allowed: fewer --episodes "
                f"(at most {memory_text(MAX_COLLECT_BYTES)} for a run)"
            )
        self.chunks.append(chunk)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate([c[k] for c in self.chunks]) for k in _LOG_FIELDS}


def _wave(
    venv: VectorEnv,
    seed: int,
    choose: Chooser,
    step0: int,
    learn: Learner | None = None,
    max_rows: int | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """One episode in every copy of ``venv``; returns its transitions in episode order and the
    episodes' team returns. ``max_rows``: stop once that many transitions were made (warm-up)."""
    batch = venv.reset(seed)
    steps: list[dict[str, np.ndarray]] = []
    valid: list[np.ndarray] = []
    returns = np.zeros(venv.num_envs)
    made = 0
    while not venv.done.all():
        live = ~venv.done  # [E] copies that act at this step
        now = batch.acting()
        actions = choose(now, step0 + made)
        actions = np.where(now.active, actions, 0)
        nxt, rewards, term, trunc, _ = venv.step(actions)
        returns += rewards
        row = {
            "observations": now.obs,
            "actions": actions,
            "rewards": rewards,
            "next_observations": nxt.obs,
            "terminals": term,
            "truncations": trunc,
            "states": now.state,
            "next_states": nxt.state,
            "action_masks": now.mask,
            "next_action_masks": nxt.mask,
            "infos/active": now.active,
            "infos/agent_rewards": venv.agent_rewards.copy(),
            "infos/agent_terminals": venv.agent_terminated.copy(),
        }
        steps.append(row)
        valid.append(live)
        made += int(live.sum())
        if learn is not None:
            learn(
                [
                    now.obs[live],
                    actions[live],
                    rewards[live],
                    nxt.obs[live],
                    venv.agent_terminated[live].astype(np.float32),
                    nxt.mask[live],
                    now.active[live].astype(np.float32),
                ]
            )
        batch = nxt
        if max_rows is not None and made >= max_rows:
            break
        if len(steps) > 10_000_000:  # pragma: no cover - an env that never ends
            raise ConfigError("--env: an episode ran for 10,000,000 steps; allowed: an env whose episodes end")
    keep = np.stack(valid).T  # [E, L]: episode-major order
    chunk = {k: np.stack([s[k] for s in steps]).swapaxes(0, 1)[keep] for k in _LOG_FIELDS}
    return chunk, returns


def run_waves(
    spec: PZEnvSpec,
    episodes: int,
    seed: int,
    num_envs: int,
    choose: Chooser,
    learn: Learner | None = None,
    on_episodes: Callable[[int, np.ndarray], None] | None = None,
) -> dict[str, np.ndarray]:
    """``episodes`` episodes in waves of ``num_envs`` copies (episode e seeded ``seed + e``), the log
    in episode order (the dataset's array names). ``on_episodes(done, returns)`` after each wave."""
    log = _Log(spec)
    venv = VectorEnv(spec, min(num_envs, episodes))
    step = 0
    for first in range(0, episodes, num_envs):
        n = min(num_envs, episodes - first)
        if n != venv.num_envs:
            venv.close()
            venv = VectorEnv(spec, n)
        chunk, returns = _wave(venv, seed + first, choose, step, learn)
        step += len(chunk["actions"])
        log.add(chunk)
        if on_episodes is not None:
            on_episodes(first + n, returns)
    venv.close()
    return log.arrays()


def epsilon_greedy(
    act: Callable[[np.ndarray, np.ndarray], np.ndarray] | None,
    epsilon: Callable[[int], float],
    rng: np.random.Generator,
) -> Chooser:
    """Each agent explores on its own draw (``u < epsilon(step)``) with a random allowed action,
    else takes ``act``'s action (``act`` None: always random). Draws per step: ``[E, I]`` uniforms,
    then the random actions' ``[E, I]`` uniforms."""

    def choose(batch: PZBatch, step: int) -> np.ndarray:
        explore = rng.random(batch.active.shape) < epsilon(step)
        random_actions = masked_random_actions(batch.mask, rng)
        if act is None or explore.all():
            return random_actions
        return np.where(explore, random_actions, act(batch.obs, batch.mask))

    return choose


def run_pz_online_dqn(
    spec: PZEnvSpec,
    config: OnlineDQNConfig,
    episodes: int,
    seed: int,
    num_envs: int = DEFAULT_NUM_ENVS,
    updates_per_step: int = 1,
    on_episodes: Callable[[int, np.ndarray], None] | None = None,
) -> tuple[dict[str, np.ndarray], OnlineDQN]:
    """Train the agents online for ``episodes`` episodes (module docstring) and log every transition."""
    agents = OnlineDQN(spec, config, seed)
    capacity = config.buffer_size
    need = capacity * (2 * 4 * spec.n_agents * spec.obs_dim + spec.n_agents * (spec.n_actions + 16) + 4)
    if need > MAX_COLLECT_BYTES:
        raise ConfigError(
            f"dqn-buffer-size: {capacity} transitions of this env need about {memory_text(need)}; "
            f"allowed: a smaller buffer (at most {memory_text(MAX_COLLECT_BYTES)})"
        )
    i, o, a = spec.n_agents, spec.obs_dim, spec.n_actions
    replay = Replay(  # the rows of OnlineDQN.loss: obs, actions, team rewards, next obs, dones, next masks, weights
        [
            np.zeros((capacity, i, o), np.float32),
            np.zeros((capacity, i), np.int64),
            np.zeros(capacity, np.float32),
            np.zeros((capacity, i, o), np.float32),
            np.zeros((capacity, i), np.float32),  # agent i terminated
            np.zeros((capacity, i, a), bool),
            np.zeros((capacity, i), np.float32),  # agent i acted
        ],
        config.batch_size,
    )
    rng = np.random.default_rng(seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    torch.set_flush_denormal(True)
    try:
        # Warm-up: random allowed actions, into the replay only.
        warm = config.learning_starts
        if warm:
            venv = VectorEnv(spec, num_envs)
            made, wave = 0, 0
            random_choice = epsilon_greedy(None, lambda _: 1.0, rng)
            while made < warm:
                chunk, _ = _wave(venv, seed + wave * num_envs, random_choice, 0, replay.add, warm - made)
                made += len(chunk["actions"])
                wave += 1
            venv.close()

        def learn(rows: list[np.ndarray]) -> None:
            replay.add(rows)
            if replay.size >= config.batch_size:
                for _ in range(updates_per_step):
                    agents.update(*replay.sample(rng))

        choose = epsilon_greedy(agents.greedy, config.epsilon, rng)
        log = run_waves(spec, episodes, seed, num_envs, choose, learn, on_episodes)
    finally:
        torch.set_num_threads(threads)
        torch.set_flush_denormal(False)
    return log, agents


# ---------------------------------------------------------------------------------------- policies
def load_pz_policy(path: str | os.PathLike[str], spec: PZEnvSpec) -> ActFn:
    """The greedy masked actor (``act(obs, mask) -> actions``) of a policy file with per-agent
    observations (:func:`riskmarl.policy.load_policy`: the one ``online-dqn`` saves, a learner's,
    or a file of the earlier PettingZoo behaviour-policy layout), checked against ``spec``: the
    same env (import path, kwargs, package version, agents and sizes). Any problem raises
    :class:`CheckpointError` (one line)."""
    # lazy: import cost: h5py only where a policy is checked against its env
    from riskmarl.data.dataset import check_pz_env
    from riskmarl.errors import DatasetError

    policy = load_policy(path)
    found = policy.env_spec
    if found is None:
        raise CheckpointError(
            f"{path}: a policy of the UAV env (env_config); allowed: a policy of the PettingZoo env {spec.text()}"
        )
    try:
        check_pz_env(str(path), found, spec)
    except DatasetError as exc:
        raise CheckpointError(str(exc)) from None
    net = policy.net.spec
    if not net.per_agent_obs or (net.n_agents, net.in_dim, net.n_actions) != (
        spec.n_agents,
        spec.obs_dim,
        spec.n_actions,
    ):
        raise CheckpointError(
            f"{path}: a network of {net.n_agents} agents, inputs {net.in_dim}, {net.n_actions} actions, "
            f"per_agent_obs {net.per_agent_obs}; allowed: per-agent observations of {spec.n_agents} agents, "
            f"{spec.obs_dim} inputs, {spec.n_actions} actions"
        )
    return policy.act


# ---------------------------------------------------------------------------------------- collection
class PZStepper:
    """A PettingZoo env's stepping for :func:`riskmarl.data.collect.collect`: waves of ``num_envs``
    copies (:func:`run_waves`) for every behaviour; the online DQN takes ``updates_per_step``."""

    algorithm = "independent DQN (online), one Q-network per agent on its own observation"
    label = "independent DQN (online)"

    created_by = "riskmarl.data.pz_collect.collect_pz_dataset"

    def __init__(self, spec: PZEnvSpec) -> None:
        self.spec = spec
        self.env_entry = {"env": spec.to_dict()}

    def extra_options(self, behaviour: str) -> dict[str, int]:
        dqn = behaviour in ("online-dqn", "replay")
        return {"num_envs": DEFAULT_NUM_ENVS, **({"updates_per_step": 1} if dqn else {})}

    def check_episodes(self, episodes: Any) -> int:
        check_int("episodes", episodes, 1)  # the memory is checked as the run grows
        return 10**12  # the episodes' lengths are known only after the run

    def _progress(self, episodes: int, progress: Progress) -> tuple[Any, WaveFn]:
        show_bar, report, desc = progress
        bar = tqdm(
            total=episodes, desc=desc, unit="episode", disable=not show_bar or not sys.stderr.isatty(), leave=False
        )
        returns: list[float] = []

        def on_episodes(done: int, wave_returns: np.ndarray) -> None:
            returns.extend(wave_returns.tolist())
            bar.update(len(wave_returns))
            bar.set_postfix(team_return=f"{np.mean(returns[-max(10, len(wave_returns)) :]):.3f}")
            if report is not None:
                report(done, episodes)

        return bar, on_episodes

    def online_dqn(
        self, config: OnlineDQNConfig, episodes: int, seed: int, extra: dict[str, int], progress: Progress
    ) -> tuple[dict[str, np.ndarray], OnlineDQN]:
        bar, on_episodes = self._progress(episodes, progress)
        try:
            num_envs, updates = extra["num_envs"], extra["updates_per_step"]
            return run_pz_online_dqn(self.spec, config, episodes, seed, num_envs, updates, on_episodes)
        finally:
            bar.close()

    def rollout(
        self, act: ActFn | None, epsilon: float, episodes: int, seed: int, extra: dict[str, int], progress: Progress
    ) -> dict[str, np.ndarray]:
        bar, on_episodes = self._progress(episodes, progress)
        try:
            choose = epsilon_greedy(act, lambda _: epsilon, np.random.default_rng(seed))
            return run_waves(self.spec, episodes, seed, extra["num_envs"], choose, None, on_episodes)
        finally:
            bar.close()

    def policy(self, source: Any) -> tuple[ActFn, dict[str, Any]]:
        return (source if callable(source) else load_pz_policy(source, self.spec)), {}


def collect_pz_dataset(
    env: PZEnvSpec | EnvRef,
    out: str | os.PathLike[str],
    behaviour: str = "online-dqn",
    fraction: float | None = None,
    start: float | None = None,
    episodes: int = 300,
    seed: int = 0,
    progress: bool | ProgressFn = True,
    **behaviour_options: Any,
) -> Path:
    """Run a behaviour policy in a PettingZoo env and save a slice of its transitions.

    The arguments are those of :func:`riskmarl.data.collect_dataset` (the behaviours are the same
    code, :func:`riskmarl.data.collect.collect`), with ``env`` a
    :class:`~riskmarl.envs.pz.PZEnvSpec` (or an :class:`~riskmarl.envs.pz.EnvRef`, probed first).
    ``behaviour_options``: ``num_envs`` (copies stepped together, default :data:`DEFAULT_NUM_ENVS`)
    for every behaviour; ``online-dqn`` / ``replay``: ``config=OnlineDQNConfig(...)`` or its fields,
    ``updates_per_step`` (default 1); ``expert`` / ``medium``: ``policy`` (a policy file or an
    ``act(obs, mask)`` callable, required) and ``epsilon``. The slice is taken from the
    ``T`` transitions the run made (``T`` is known only after the run: episodes may differ in
    length). Returns the dataset's path; ``online-dqn`` / ``replay`` also save the final networks
    at :func:`~riskmarl.data.collect.behaviour_policy_path` ``(out)`` (dataset first, both atomic).
    """
    spec = probe_env(env) if isinstance(env, EnvRef) else env
    if not isinstance(spec, PZEnvSpec):
        raise ConfigError(f"env: {env!r} is not a PZEnvSpec or an EnvRef")
    return collect(PZStepper(spec), out, behaviour, fraction, start, episodes, seed, progress, **behaviour_options)


__all__ = [
    "DEFAULT_NUM_ENVS",
    "PZStepper",
    "collect_pz_dataset",
    "epsilon_greedy",
    "load_pz_policy",
    "pz_transition_bytes",
    "run_pz_online_dqn",
    "run_waves",
]
