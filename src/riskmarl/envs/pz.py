"""Any PettingZoo ``ParallelEnv`` with Discrete action spaces, as E copies stepped together.

An environment is named by an import path and keyword arguments (:class:`EnvRef`), e.g.
``mpe2.simple_spread_v4:parallel_env`` with ``{"N": 3, "continuous_actions": false}``.
:func:`probe_env` builds one copy, checks it and records its shape (:class:`PZEnvSpec`);
:class:`VectorEnv` steps ``E`` copies and returns numpy arrays, so that a policy acts on all of
them in one forward pass. The copies are stepped one after the other (each is a Python object);
what is batched is everything around them.

The arrays (``I`` agents in ``possible_agents`` order, ``O = max_i O_i``, ``A = max_i A_i``):

- ``obs [E, I, O]`` float32: agent i's observation flattened (``gymnasium.spaces.flatten``; a
  ``Box`` is reshaped), zero-padded from ``O_i`` to ``O``. With a dict observation that holds an
  ``action_mask``, the observation is its ``"observation"`` entry.
- ``state [E, S]`` float32: ``env.state()`` where the env implements it (``state_source
  "state"``), else the concatenation of the agents' unpadded observations (``"concat"``,
  ``S = sum_i O_i``).
- ``mask [E, I, A]`` bool: the actions agent i may take. From the env where it provides them
  (``mask_source``: ``"obs"``, an ``action_mask`` entry of a dict observation; ``"info"``,
  ``infos[agent]["action_mask"]``; ``"method"``, ``env.action_mask(agent)``), else all of its
  ``A_i`` actions; padded actions ``A_i .. A - 1`` are never allowed.
- the **team reward** ``r = sum_i r_i``, the sum of the agents' rewards of the step.

Agents that leave an episode early (terminated or truncated while others go on) are kept in the
arrays: from the step after they leave, their observation is zeros, their mask allows only
action 0, their reward is 0 and their action is not sent to the env. The step at which an agent
leaves still returns its real final observation and mask (the next observation of its last
transition). A copy's episode ends when no agent is left; it is ``terminated`` unless an agent
acting at that last step was truncated (then ``truncated``: bootstrap from its final state).
A copy that has ended stays ended (:attr:`VectorEnv.done`) until the next :meth:`VectorEnv.reset`:
its later rows are zeros (masks: only action 0) and its rewards 0. Copies are never auto-reset.

Bad input raises :class:`EnvSpecError` (a :class:`~riskmarl.errors.ConfigError`, one line, CLI
exit status 2): an import path that does not resolve, keyword arguments the callable rejects, a
callable that does not return a ``ParallelEnv``, and action spaces that are not ``Discrete``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from gymnasium import spaces

from riskmarl.envs.ref import (
    EnvRef,
    EnvSpecError,
    UntrustedEnvError,
    _short,
    is_trusted,
    package_version,
    trust_env,
)
from riskmarl.errors import ActionError, RiskmarlError
from riskmarl.validation import check_int, check_seed

#: Where a spec's global state comes from: the env's ``state()``, or the concatenated observations.
StateSource = Literal["state", "concat"]
#: Where an env's action masks come from (``none``: every action of the agent's space is allowed).
MaskSource = Literal["none", "obs", "info", "method"]
MASK_SOURCES: tuple[str, ...] = ("none", "obs", "info", "method")
#: The most steps riskmarl runs one episode of a PettingZoo env for (:class:`VectorEnv`): an episode
#: that has not ended by then is refused in one line instead of running forever.
MAX_EPISODE_STEPS = 100_000


@dataclass(frozen=True)
class PZEnvSpec:
    """What a PettingZoo env looks like to riskmarl (:func:`probe_env` builds it; stored in the
    metadata of its datasets as :meth:`to_dict`)."""

    ref: EnvRef
    package: str
    package_version: str
    agents: tuple[str, ...]
    obs_sizes: tuple[int, ...]
    obs_dim: int
    state_dim: int
    state_source: StateSource
    action_sizes: tuple[int, ...]
    n_actions: int
    has_action_masks: bool
    mask_source: MaskSource = "none"

    def __post_init__(self) -> None:
        for name in ("agents", "obs_sizes", "action_sizes"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if not self.agents or not all(isinstance(a, str) for a in self.agents):
            raise EnvSpecError(f"env.agents: {list(self.agents)!r} is not a non-empty list of agent names")
        n = len(self.agents)
        for name in ("obs_sizes", "action_sizes"):
            values = getattr(self, name)
            if len(values) != n:
                raise EnvSpecError(f"env.{name}: {len(values)} values for {n} agents")
            for v in values:
                check_int(f"env.{name}", v, 1)
        check_int("env.obs_dim", self.obs_dim, 1)
        check_int("env.state_dim", self.state_dim, 1)
        check_int("env.n_actions", self.n_actions, 1)
        if self.obs_dim != max(self.obs_sizes) or self.n_actions != max(self.action_sizes):
            raise EnvSpecError("env: obs_dim / n_actions must be the largest of obs_sizes / action_sizes")
        if self.state_source not in ("state", "concat"):
            raise EnvSpecError(f"env.state_source: {self.state_source!r}; allowed: 'state' or 'concat'")
        if self.state_source == "concat" and self.state_dim != sum(self.obs_sizes):
            raise EnvSpecError("env.state_dim: a concatenated state has sum(obs_sizes) entries")
        if self.mask_source not in MASK_SOURCES or self.has_action_masks != (self.mask_source != "none"):
            raise EnvSpecError(f"env.mask_source: {self.mask_source!r} disagrees with has_action_masks")

    @property
    def n_agents(self) -> int:
        """I, the number of agents (``possible_agents``)."""
        return len(self.agents)

    def text(self) -> str:
        """The env in one line: import path, kwargs and package version."""
        return f"{self.ref.text()} ({self.package} {self.package_version})"

    def to_dict(self) -> dict[str, Any]:
        return {
            "ref": self.ref.to_dict(),
            "package": self.package,
            "package_version": self.package_version,
            "agents": list(self.agents),
            "obs_sizes": list(self.obs_sizes),
            "obs_dim": self.obs_dim,
            "state_dim": self.state_dim,
            "state_source": self.state_source,
            "action_sizes": list(self.action_sizes),
            "n_actions": self.n_actions,
            "has_action_masks": self.has_action_masks,
            "mask_source": self.mask_source,
        }

    @classmethod
    def from_dict(cls, data: Any) -> PZEnvSpec:
        """The spec of :meth:`to_dict`; a missing or unknown key raises :class:`EnvSpecError`."""
        if not isinstance(data, dict):
            raise EnvSpecError(f"env: {type(data).__name__} is not an object")
        keys = set(cls.__dataclass_fields__)
        missing, unknown = keys - set(data) - {"mask_source"}, set(data) - keys
        if missing or unknown:
            raise EnvSpecError(f"env: missing keys {sorted(missing)}, unknown keys {sorted(unknown)}")
        d = dict(data)
        d["ref"] = EnvRef.from_dict(d["ref"])
        for name in ("agents", "obs_sizes", "action_sizes"):
            if not isinstance(d[name], list):
                raise EnvSpecError(f"env.{name}: {str(d[name])[:60]} is not a list")
        try:
            return cls(**d)
        except TypeError as exc:
            raise EnvSpecError(f"env: {_short(exc)}") from None


# ---------------------------------------------------------------------------------------- probing
def _flat_size(space: Any, where: str) -> int:
    if isinstance(space, spaces.Box):
        return int(np.prod(space.shape, dtype=np.int64)) if space.shape else 1
    try:
        return int(spaces.flatdim(space))
    except Exception as exc:
        raise EnvSpecError(f"--env: {where}: observation space {space} cannot be flattened ({_short(exc)})") from None


def _obs_space(space: Any) -> tuple[Any, bool]:
    """The observation part of an agent's space and whether the space carries an action mask."""
    if isinstance(space, spaces.Dict) and "action_mask" in space.spaces and "observation" in space.spaces:
        return space["observation"], True
    return space, False


def probe_env(ref: EnvRef) -> PZEnvSpec:
    """Build one env of ``ref``, reset it (seed 0) and describe it; refuse what riskmarl cannot use."""
    env = ref.make()
    try:
        return _probe(env, ref)
    finally:
        _close(env)


def _probe(env: Any, ref: EnvRef) -> PZEnvSpec:
    path = ref.import_path
    agents = list(env.possible_agents)
    if not agents:
        raise EnvSpecError(f"--env: {path} has no agents (possible_agents is empty)")
    if not all(isinstance(a, str) for a in agents):
        raise EnvSpecError(f"--env: {path}: agent names {agents[:4]!r} are not strings; allowed: string agent names")
    obs_sizes, action_sizes, dict_masks = [], [], []
    for agent in agents:
        act = env.action_space(agent)
        if not isinstance(act, spaces.Discrete):
            hint = " (e.g. --env-kwargs '{\"continuous_actions\": false}')" if isinstance(act, spaces.Box) else ""
            raise EnvSpecError(
                f"--env: {path}: {agent}'s action space is {act}; allowed: Discrete action spaces only{hint}"
            )
        if int(act.start) != 0:
            raise EnvSpecError(
                f"--env: {path}: {agent}'s actions start at {int(act.start)}; allowed: Discrete(n) starting at 0"
            )
        action_sizes.append(int(act.n))
        space, has_mask = _obs_space(env.observation_space(agent))
        obs_sizes.append(_flat_size(space, agent))
        dict_masks.append(has_mask)
    try:
        _, infos = env.reset(seed=0)
    except (Exception, SystemExit) as exc:
        raise EnvSpecError(f"--env: {path} failed at reset(seed=0) ({_short(exc)})") from None
    mask_source: MaskSource = "none"
    if any(dict_masks):
        mask_source = "obs"
    elif any(isinstance(infos.get(a), dict) and "action_mask" in infos[a] for a in agents):
        mask_source = "info"
    elif callable(getattr(env, "action_mask", None)):
        try:
            np.asarray(env.action_mask(env.agents[0]), dtype=bool)
            mask_source = "method"
        except Exception:
            mask_source = "none"
    state_source: StateSource = "concat"
    state_dim = sum(obs_sizes)
    try:
        state = np.asarray(env.state(), dtype=np.float32).reshape(-1)
        if state.size:
            state_source, state_dim = "state", int(state.size)
    except (NotImplementedError, AttributeError, TypeError, ValueError):
        pass
    package, version = package_version(ref.module)
    return PZEnvSpec(
        ref=ref,
        package=package,
        package_version=version,
        agents=tuple(agents),
        obs_sizes=tuple(obs_sizes),
        obs_dim=max(obs_sizes),
        state_dim=state_dim,
        state_source=state_source,
        action_sizes=tuple(action_sizes),
        n_actions=max(action_sizes),
        has_action_masks=mask_source != "none",
        mask_source=mask_source,
    )


def spec_from_cli(env: str, env_kwargs: str | None = None) -> PZEnvSpec:
    """The spec of ``--env MODULE:CALLABLE --env-kwargs JSON`` (parsed, built and probed)."""
    return probe_env(EnvRef.parse(env, env_kwargs))


def _close(env: Any) -> None:
    with contextlib.suppress(Exception):  # closing a half-built env is best effort
        env.close()


# ---------------------------------------------------------------------------------------- batches
@dataclass
class PZBatch:
    """One step of E copies (see the module docstring): ``obs [E, I, O]`` float32 (zero-padded),
    ``state [E, S]`` float32, ``mask [E, I, A]`` bool and ``active [E, I]`` bool (the agents that
    are still in their episode and act at the next step)."""

    obs: np.ndarray
    state: np.ndarray
    mask: np.ndarray
    active: np.ndarray

    def acting(self) -> PZBatch:
        """What the agents act on at the next step: agents that have left get zeros and only action 0
        (a batch from :meth:`VectorEnv.reset` is already in this form)."""
        if self.active.all():
            return self
        gone = ~self.active
        obs, mask = self.obs.copy(), self.mask.copy()
        obs[gone] = 0.0
        mask[gone] = False
        mask[gone, 0] = True
        return PZBatch(obs, self.state, mask, self.active)


class VectorEnv:
    """E copies of a PettingZoo env stepped together (see the module docstring).

    ``reset(seed) -> PZBatch`` (copy e reset with ``seed + e``); ``step(actions [E, I]) ->
    (PZBatch, rewards [E] float32, terminated [E] bool, truncated [E] bool, infos)``, ``infos[e]``
    the env's per-agent info dict of copy e (``{}`` once it is done). ``done [E]``: copies whose
    episode has ended. An evaluation loop::

        batch = venv.reset(seed)
        while not venv.done.all():
            now = batch.acting()
            batch, rewards, terminated, truncated, infos = venv.step(act(now.obs, now.mask))

    (:func:`run_episodes` is that loop.)
    """

    def __init__(self, spec: PZEnvSpec, num_envs: int = 1, max_episode_steps: int | None = None) -> None:
        if isinstance(num_envs, np.integer):
            num_envs = int(num_envs)
        check_int("num_envs", num_envs, 1)
        max_episode_steps = MAX_EPISODE_STEPS if max_episode_steps is None else max_episode_steps
        check_int("max_episode_steps", max_episode_steps, 1)
        #: An episode still running after this many steps raises :class:`EnvSpecError`.
        self.max_episode_steps = int(max_episode_steps)
        self.spec = spec
        self.num_envs = int(num_envs)
        self.envs = [spec.ref.make() for _ in range(self.num_envs)]
        found = list(self.envs[0].possible_agents)
        if found != list(spec.agents):
            raise EnvSpecError(
                f"--env: {spec.ref.import_path} now has agents {found[:6]}, the spec {list(spec.agents)[:6]}; "
                "allowed: the same env and package version"
            )
        e, i, o, a = self.num_envs, spec.n_agents, spec.obs_dim, spec.n_actions
        self._index = {agent: k for k, agent in enumerate(spec.agents)}
        self._sizes = np.asarray(spec.obs_sizes)
        # The mask of an agent without an env mask: its own actions; padding never allowed.
        self._own = np.zeros((i, a), dtype=bool)
        for k, n in enumerate(spec.action_sizes):
            self._own[k, :n] = True
        self._gone = np.zeros(a, dtype=bool)
        self._gone[0] = True
        self._offsets = np.concatenate([[0], np.cumsum(spec.obs_sizes)])
        self.done = np.ones(e, dtype=bool)
        self.active = np.zeros((e, i), dtype=bool)
        #: The last step's per-agent rewards, terminations and truncations ([E, I]; 0 / False for
        #: agents that did not act).
        self.agent_rewards = np.zeros((e, i), dtype=np.float32)
        self.agent_terminated = np.zeros((e, i), dtype=bool)
        self.agent_truncated = np.zeros((e, i), dtype=bool)
        self.steps = np.zeros(e, dtype=np.int64)
        self._shape = (e, i, o)

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | Sequence[int] | np.ndarray) -> PZBatch:
        """Reset every copy, copy ``e`` with seed ``seed + e`` (or ``seed[e]``, given E seeds);
        returns the first observations."""
        seeds = self._seeds(seed)
        batch = self._empty()
        for e, env in enumerate(self.envs):
            try:
                obs, infos = env.reset(seed=seeds[e])
            except (Exception, SystemExit) as exc:  # the env's own code: one line naming it and the call
                path = self.spec.ref.import_path
                raise EnvSpecError(f"--env: {path}: reset(seed={seeds[e]}) failed ({_short(exc)})") from None
            self._fill(batch, e, env, obs, infos)
        self.done[:] = False
        self.steps[:] = 0
        self.active = batch.active.copy()
        return batch

    def step(self, actions: np.ndarray) -> tuple[PZBatch, np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every copy that is not done with its row of ``actions [E, I]`` (agents that have left
        and copies that are done ignore theirs)."""
        if self.done.all():
            raise RiskmarlError("step() called before reset() or after every episode ended; call reset() first")
        acts = self._check_actions(actions)
        e_n = self.num_envs
        batch = self._empty()
        rewards = np.zeros(e_n, dtype=np.float32)
        terminated = np.zeros(e_n, dtype=bool)
        truncated = np.zeros(e_n, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(e_n)]
        index = self._index
        agent_rewards, agent_terms, agent_truncs = self.agent_rewards, self.agent_terminated, self.agent_truncated
        agent_rewards[:] = 0.0
        agent_terms[:] = False
        agent_truncs[:] = False
        for e, env in enumerate(self.envs):
            if self.done[e]:
                continue
            row = acts[e]
            joint = {agent: int(row[index[agent]]) for agent in env.agents}
            try:
                obs, rew, terms, truncs, info = env.step(joint)
            except (Exception, SystemExit) as exc:  # the env's own code: one line naming it and the call
                raise EnvSpecError(
                    f"--env: {self.spec.ref.import_path}: step() failed at step {self.steps[e] + 1} of an episode "
                    f"({_short(exc)})"
                ) from None
            for agent, value in rew.items():
                agent_rewards[e, index[agent]] = value
            for agent in joint:
                agent_terms[e, index[agent]] = bool(terms.get(agent, False))
                agent_truncs[e, index[agent]] = bool(truncs.get(agent, False))
            rewards[e] = float(sum(float(v) for v in rew.values()))
            self._fill(batch, e, env, obs, info)
            infos[e] = info
            self.steps[e] += 1
            if env.agents and self.steps[e] >= self.max_episode_steps:
                bound = f"{self.max_episode_steps:,} steps"
                raise EnvSpecError(
                    f"--env: {self.spec.ref.import_path}: an episode has not ended after {bound}; allowed: episodes "
                    f"that end (terminated or truncated) within {bound}"
                )
            if not env.agents:
                self.done[e] = True
                if any(bool(truncs.get(a, False)) for a in joint):
                    truncated[e] = True
                else:
                    terminated[e] = True
        self.active = batch.active.copy()
        return batch, rewards, terminated, truncated, infos

    def close(self) -> None:
        for env in self.envs:
            _close(env)

    # ------------------------------------------------------------------ internals
    def _seeds(self, seed: int | Sequence[int] | np.ndarray) -> list[int]:
        if np.ndim(seed) == 0:
            return [check_seed("seed", seed, self.num_envs) + e for e in range(self.num_envs)]
        seeds = np.asarray(seed).tolist()
        if len(seeds) != self.num_envs or np.ndim(seed) != 1:
            raise RiskmarlError(
                f"seed: expected an integer or {self.num_envs} integers (one per copy), found shape {np.shape(seed)}"
            )
        return [check_seed("seed", s) for s in seeds]

    def _empty(self) -> PZBatch:
        e, i, _ = self._shape
        mask = np.zeros((e, i, self.spec.n_actions), dtype=bool)
        mask[:] = self._gone
        return PZBatch(
            obs=np.zeros(self._shape, dtype=np.float32),
            state=np.zeros((e, self.spec.state_dim), dtype=np.float32),
            mask=mask,
            active=np.zeros((e, i), dtype=bool),
        )

    def _fill(self, batch: PZBatch, e: int, env: Any, obs: dict[str, Any], infos: dict[str, Any]) -> None:
        """Row ``e`` of ``batch`` from one copy's observation and info dicts."""
        spec, index = self.spec, self._index
        fill_agent_rows(spec, index, self._own, env, obs, infos, batch.obs[e], batch.mask[e])
        for agent in env.agents:
            batch.active[e, index[agent]] = True
        if spec.state_source == "state":
            batch.state[e] = np.asarray(env.state(), dtype=np.float32).reshape(-1)
        else:
            for k in range(spec.n_agents):
                lo = self._offsets[k]
                batch.state[e, lo : lo + spec.obs_sizes[k]] = batch.obs[e, k, : spec.obs_sizes[k]]

    def _check_actions(self, actions: Any) -> np.ndarray:
        acts = np.asarray(actions)
        expected = (self.num_envs, self.spec.n_agents)
        if acts.shape != expected:
            raise ActionError(f"actions: expected shape {expected} (copies, agents), found shape {acts.shape}")
        if not np.issubdtype(acts.dtype, np.integer):
            raise ActionError(f"actions: expected integers, found dtype {acts.dtype}")
        high = np.asarray(self.spec.action_sizes)
        bad = ((acts < 0) | (acts >= high)) & ~self.done[:, None] & self.active
        if bad.any():
            e, k = np.argwhere(bad)[0]
            raise ActionError(f"action of {self.spec.agents[k]} (copy {e}): {acts[e, k]} is outside [0, {high[k]})")
        return acts.astype(np.int64, copy=False)


def fill_agent_rows(
    spec: PZEnvSpec,
    index: dict[str, int],
    own: np.ndarray,
    env: Any,
    obs: dict[str, Any],
    infos: dict[str, Any],
    obs_out: np.ndarray,
    mask_out: np.ndarray,
) -> None:
    """The agents' rows of one copy from its observation and info dicts (the module docstring):
    ``obs_out [I, O]`` and ``mask_out [I, A]`` are written for every agent in ``obs`` (``index``:
    agent name -> row; ``own [I, A]``: the mask of an agent the env gives none); other rows are
    left as they are."""
    source = spec.mask_source
    for agent, value in obs.items():
        k = index[agent]
        if source == "obs":
            if isinstance(value, dict):
                mask = value.get("action_mask")
                value = value["observation"]
            else:
                mask = None
        elif source == "info":
            mask = (infos.get(agent) or {}).get("action_mask")
        elif source == "method":
            try:
                mask = env.action_mask(agent)
            except Exception:  # an agent that has just left may have no mask
                mask = None
        else:
            mask = None
        size = spec.obs_sizes[k]
        arr = np.asarray(value, dtype=np.float32).reshape(-1)
        if arr.size != size:
            arr = np.asarray(spaces.flatten(_obs_space(env.observation_space(agent))[0], value), np.float32)
        obs_out[k, :size] = arr
        if mask is None:
            mask_out[k] = own[k]
        else:
            m = np.asarray(mask).astype(bool).reshape(-1)
            mask_out[k] = False
            mask_out[k, : spec.action_sizes[k]] = m[: spec.action_sizes[k]]


# ---------------------------------------------------------------------------------------- acting
#: ``act(obs [B, I, O], mask [B, I, A]) -> actions [B, I]`` int64 (the learner's actor fits).
ActFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def masked_random_actions(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``mask [B, I, A] -> [B, I]``: each agent's action uniform over its allowed actions (one
    uniform draw per agent: the ``floor(u n)``-th allowed action, ``n`` their number)."""
    counts = mask.sum(axis=-1)  # [B, I]
    if (counts == 0).any():
        b, k = np.argwhere(counts == 0)[0]
        raise ActionError(f"action mask of agent {k} (copy {b}) allows no action")
    pick = np.minimum((rng.random(counts.shape) * counts).astype(np.int64), counts - 1)  # [B, I]
    return (np.cumsum(mask, axis=-1) > pick[..., None]).argmax(axis=-1).astype(np.int64)


def masked_argmax(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``values [B, I, A], mask [B, I, A] -> [B, I]``: the first best allowed action."""
    return np.where(mask, values, -np.inf).argmax(axis=-1).astype(np.int64)


class RandomActor:
    """Uniform random allowed actions (:func:`masked_random_actions`) from ``default_rng(seed)``."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return masked_random_actions(mask, self.rng)


class GreedyValueActor:
    """Greedy allowed actions of a value function ``values(obs [B, I, O]) -> [B, I, A]`` (numpy)."""

    def __init__(self, values: Callable[[np.ndarray], np.ndarray]) -> None:
        self.values = values

    def __call__(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return masked_argmax(np.asarray(self.values(obs)), mask)


@dataclass
class EpisodeStats:
    """Per-episode results of :func:`run_episodes`: team ``returns [E]`` (sum of team rewards),
    ``lengths [E]`` (steps), ``terminated [E]`` (False: truncated)."""

    returns: np.ndarray
    lengths: np.ndarray
    terminated: np.ndarray


def run_episodes(venv: VectorEnv, act: ActFn, seed: int) -> EpisodeStats:
    """One episode in every copy (copy e with seed ``seed + e``), acting with ``act`` on the agents'
    observations and masks (:meth:`PZBatch.acting`), until every copy is done."""
    batch = venv.reset(seed)
    returns = np.zeros(venv.num_envs)
    terminated = np.zeros(venv.num_envs, dtype=bool)
    while not venv.done.all():
        now = batch.acting()
        batch, rewards, term, _, _ = venv.step(act(now.obs, now.mask))
        returns += rewards
        terminated |= term
    return EpisodeStats(returns, venv.steps.copy(), terminated)


def make_vector(spec: PZEnvSpec, num_envs: int = 1) -> VectorEnv:
    """``num_envs`` copies of the env of ``spec`` (:class:`VectorEnv`)."""
    return VectorEnv(spec, num_envs)


__all__ = [
    "MASK_SOURCES",
    "MAX_EPISODE_STEPS",
    "ActFn",
    "EnvRef",
    "EnvSpecError",
    "EpisodeStats",
    "GreedyValueActor",
    "PZBatch",
    "PZEnvSpec",
    "RandomActor",
    "UntrustedEnvError",
    "VectorEnv",
    "fill_agent_rows",
    "is_trusted",
    "make_vector",
    "masked_argmax",
    "masked_random_actions",
    "package_version",
    "probe_env",
    "run_episodes",
    "spec_from_cli",
    "trust_env",
]
