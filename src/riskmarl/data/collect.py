"""Behaviour policies and dataset collection (Sec. VI-B of the paper).

Behaviours (``docs/datasets.md`` describes each):

- ``online-dqn`` (the paper's): online independent DQN trained while it acts
  (:mod:`riskmarl.data.online_dqn`); the dataset is the slice ``[start, start + fraction)`` of its
  experience (by default 16 % starting at the midpoint, as published). Its final networks are
  saved beside the dataset as a policy file (:func:`behaviour_policy_path`).
- ``replay``: the same run, all of its experience (fraction 1, start 0).
- ``random``: uniform random joint actions.
- ``expert`` / ``medium``: epsilon-greedy rollouts of a trained policy file (any riskmarl policy,
  e.g. the one ``online-dqn`` saves); the two differ only in the default epsilon and in the name
  recorded in the metadata. For a "medium" dataset in the D4RL sense, pass a partially trained
  policy.
- ``mixed``: the same rollouts with a rate drawn per episode, uniform in ``[0, epsilon]``
  (:func:`mixed_epsilons`, default ``epsilon`` 1): from the policy's own choices to uniform random
  ones, so that the data take the policy's option and the others (the UAV world only).

The rollouts that need no learning (random, expert, medium, mixed) step up to ``rollout_batch``
episodes at once through the batched environment, with one forward pass per step for all of them.

The behaviours are written once for every env (:func:`collect`); the env's stepping is behind a
small adapter (:class:`Stepper`: :class:`UAVStepper`, :class:`riskmarl.data.pz_collect.PZStepper`).

Files: the dataset is written first and the behaviour policy second, both atomically
(:mod:`riskmarl.io`), with the policy's bytes on disk before the dataset is renamed into place, so
a failure (a full disk, a kill) leaves neither new file and the previous ones intact. The whole
run is kept in memory: ``episodes`` is bounded so that it needs at most :data:`MAX_COLLECT_BYTES`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, Protocol, get_args

import numpy as np
import torch
from tqdm.auto import tqdm

from riskmarl import __version__
from riskmarl.data.dataset import FORMAT_NAME, FORMAT_VERSION, OfflineDataset, save_dataset
from riskmarl.data.online_dqn import Experience, OnlineDQN, OnlineDQNConfig, run_online_dqn
from riskmarl.data.slices import slice_metadata, slice_rows
from riskmarl.envs import EnvConfig, VectorUAVEnv, resolve
from riskmarl.errors import ConfigError
from riskmarl.io import atomic_path
from riskmarl.policy import QPolicy, load_policy, policy_bytes
from riskmarl.text import memory_text
from riskmarl.validation import check_int, check_number, check_seed

Behaviour = Literal["online-dqn", "random", "expert", "medium", "replay", "mixed"]
BEHAVIOURS: tuple[str, ...] = get_args(Behaviour)

#: Default slice of each behaviour: (fraction, start).
DEFAULT_SLICE: dict[str, tuple[float, float]] = {
    "online-dqn": (0.16, 0.5),
    "random": (0.16, 0.5),
    "expert": (0.16, 0.5),
    "medium": (0.16, 0.5),
    "replay": (1.0, 0.0),
    "mixed": (0.16, 0.5),
}

#: Default exploration rate of the epsilon-greedy policy tiers (``mixed``: the largest per-episode rate).
DEFAULT_EPSILON: dict[str, float] = {"expert": 0.05, "medium": 0.3, "mixed": 1.0}
#: The behaviours that roll out a policy file.
POLICY_TIERS = ("expert", "medium", "mixed")

#: Episodes stepped at once by the batched rollouts (random, expert, medium).
DEFAULT_ROLLOUT_BATCH = 1000

#: Memory the run's transitions may take: 4 GiB. Each transition counts three times
#: (:func:`transition_bytes`): the run's log, the dataset cut from it (at most all of it) and the
#: temporaries of its validation (measured peak: 2.5 times). The paper's run (30,000 transitions of
#: paper-2uav) takes 14 MB.
MAX_COLLECT_BYTES = 4 * 2**30
#: Copies of a transition counted against MAX_COLLECT_BYTES.
COLLECT_COPIES = 3


def transition_bytes(env_config: EnvConfig) -> int:
    """Bytes of one logged transition: two float32 states, int64 actions, the reward, two flags
    and the infos (two bool per UAV, five float32)."""
    s, i = env_config.state_dim, env_config.n_uavs
    return 2 * 4 * s + 8 * i + 4 + 2 + 2 * i + 5 * 4


def max_collect_episodes(env_config: EnvConfig) -> int:
    """The most episodes whose transitions (:data:`COLLECT_COPIES` copies) fit in :data:`MAX_COLLECT_BYTES`."""
    per_episode = COLLECT_COPIES * transition_bytes(env_config) * env_config.episode_length
    return max(1, MAX_COLLECT_BYTES // per_episode)


def check_episodes(env_config: EnvConfig, episodes: Any) -> None:
    """``episodes`` must be an integer in ``[1, max_collect_episodes(env_config)]`` (one line otherwise)."""
    check_int("episodes", episodes, 1)
    high = max_collect_episodes(env_config)
    if episodes > high:
        rows = episodes * env_config.episode_length
        raise ConfigError(
            f"episodes: {episodes} episodes of {env_config.episode_length} steps need about "
            f"{memory_text(COLLECT_COPIES * rows * transition_bytes(env_config))} of memory for their {rows} "
            "transitions; "
            f"allowed: an integer in [1, {high}] (at most {memory_text(MAX_COLLECT_BYTES)} for a run)"
        )


def behaviour_policy_path(dataset_path: str | os.PathLike[str]) -> Path:
    """Where the online behaviour policy of a dataset is saved: ``FILE.h5 -> FILE.policy.pt``.

    The last suffix of the dataset's name is replaced (``runs/d.v2.h5 -> runs/d.v2.policy.pt``);
    a name without a suffix gets ``.policy.pt`` appended.
    """
    path = Path(dataset_path)
    return path.with_name(path.stem + ".policy.pt") if path.suffix else path.with_name(path.name + ".policy.pt")


# ---------------------------------------------------------------------------------------- rollouts
ActFn = Callable[[np.ndarray], np.ndarray]  # obs [B, S] -> actions [B, I]
#: ``(episodes done, episodes)``: how a collection reports its progress (``collect_dataset(progress=...)``).
ProgressFn = Callable[[int, int], None]


def rollout(
    env_config: EnvConfig,
    act: ActFn | None,
    episodes: int,
    seed: int,
    epsilon: float | np.ndarray,
    rollout_batch: int = DEFAULT_ROLLOUT_BATCH,
    progress: bool = True,
    desc: str = "collect",
) -> Experience:
    """Epsilon-greedy rollouts of ``act`` (uniform random actions when ``act`` is None).

    Episode ``e`` (0-based) runs in the environment seeded ``seed + e``; up to ``rollout_batch``
    episodes are stepped at once. Exploration draws come from ``numpy.random.default_rng(seed)``,
    one uniform and one random action per agent, step and episode. Rows are in episode order.
    ``epsilon``: one rate, or one per episode (``[episodes]``, the ``mixed`` tier).
    """
    n_agents, n_actions, length = env_config.n_uavs, env_config.n_actions, env_config.episode_length
    log = Experience.empty(env_config, episodes * length)
    rng = np.random.default_rng(seed)
    bar = _bar(episodes * length, desc, "step", progress)
    returns: list[float] = []
    for first in range(0, episodes, rollout_batch):
        batch = min(rollout_batch, episodes - first)
        env = VectorUAVEnv(env_config, num_envs=batch)
        obs, _ = env.reset(seed=seed + first)  # [b, S]
        rows = (first + np.arange(batch)) * length  # [b] first row of each episode
        ep_return = np.zeros(batch)
        rate = epsilon if np.ndim(epsilon) == 0 else np.asarray(epsilon)[first : first + batch, None]
        for t in range(length):
            random_actions = rng.integers(0, n_actions, (batch, n_agents))  # [b, I]
            explore = rng.random((batch, n_agents)) < rate  # [b, I]
            actions = random_actions if act is None or explore.all() else np.where(explore, random_actions, act(obs))
            next_obs, reward, term, trunc, info = env.step(actions)
            log.record(rows + t, obs, actions, reward, term, trunc, info)
            ep_return += info["test_reward"]
            obs = next_obs
            bar.update(batch)
        returns.extend(ep_return.tolist())
        bar.set_postfix(test_return=f"{np.mean(returns) / 1000:.3f}")
    bar.close()
    return log


#: Where the ``mixed`` tier draws its rates (apart from the rollout's own stream, ``default_rng(seed)``).
MIXED_STREAM = "numpy.random.default_rng([seed, 1])"


def mixed_epsilons(seed: int, episodes: int, epsilon: float) -> np.ndarray:
    """``[episodes]`` exploration rates of the ``mixed`` tier: episode ``e`` explores with rate
    ``epsilon_e ~ U[0, epsilon]``, drawn from :data:`MIXED_STREAM`."""
    return np.random.default_rng([seed, 1]).uniform(0.0, epsilon, episodes)


def _bar(total: int, desc: str, unit: str, progress: bool) -> tqdm:  # type: ignore[type-arg]
    return tqdm(total=total, desc=desc, unit=unit, disable=not progress or not sys.stderr.isatty(), leave=False)


# ---------------------------------------------------------------------------------------- collection
#: How a collection reports progress to its stepper: ``(show a bar, report, the bar's text)``.
Progress = tuple[bool, ProgressFn | None, str]


class Stepper(Protocol):
    """How one env kind steps the behaviours (the adapter :func:`collect` runs them through):
    :class:`UAVStepper` here, :class:`riskmarl.data.pz_collect.PZStepper` for PettingZoo envs.

    ``extra_options(behaviour)``: the env's own options of a behaviour with their defaults (each an
    integer >= 1, recorded in ``metadata["behaviour"]``); ``algorithm`` / ``label``: how the online
    DQN is named in the metadata and its policy file; ``env_entry`` / ``created_by``: the dataset's
    metadata; ``check_episodes(episodes)`` returns the most rows the run can have (the slice is
    checked against it before the run); ``online_dqn`` and ``rollout`` run the behaviour and return
    the run's arrays by their dataset paths; ``policy(source)``: the actor of a policy option and
    its metadata.
    """

    algorithm: str
    label: str
    env_entry: dict[str, Any]
    created_by: str

    def extra_options(self, behaviour: str) -> dict[str, int]: ...

    def check_episodes(self, episodes: Any) -> int: ...

    def online_dqn(
        self, config: OnlineDQNConfig, episodes: int, seed: int, extra: dict[str, int], progress: Progress
    ) -> tuple[dict[str, np.ndarray], OnlineDQN]: ...

    def rollout(
        self, act: Any, epsilon: float, episodes: int, seed: int, extra: dict[str, int], progress: Progress
    ) -> dict[str, np.ndarray]: ...

    def policy(self, source: Any) -> tuple[Any, dict[str, Any]]: ...


def collect(
    stepper: Stepper,
    out: str | os.PathLike[str],
    behaviour: str = "online-dqn",
    fraction: float | None = None,
    start: float | None = None,
    episodes: int = 300,
    seed: int = 0,
    progress: bool | ProgressFn = True,
    **behaviour_options: Any,
) -> Path:
    """The behaviours, written once for every env (:func:`collect_dataset` has the arguments);
    ``stepper`` steps the env (:class:`Stepper`)."""
    if behaviour not in BEHAVIOURS:
        raise ConfigError(f"behaviour: {behaviour!r} is not known; allowed: {', '.join(BEHAVIOURS)}")
    if behaviour == "mixed" and not hasattr(stepper, "rollout_mixed"):
        raise ConfigError("behaviour: mixed is for the UAV grid world; allowed here: expert or medium")
    max_rows = stepper.check_episodes(episodes)
    check_seed("seed", seed, episodes)
    fraction, start = resolve_slice(behaviour, fraction, start)
    slice_rows(max_rows, fraction, start)  # the ranges, before the run
    out = Path(out)
    report = progress if callable(progress) else None
    show: Progress = (bool(progress) and report is None, report, f"collect {behaviour}")
    options = dict(behaviour_options)
    extra = {name: options.pop(name, default) for name, default in stepper.extra_options(behaviour).items()}
    for name, value in extra.items():
        check_int(name, value, 1)
    behaviour_meta: dict[str, Any] = {"name": behaviour, **{k: int(v) for k, v in extra.items()}}
    if behaviour in ("online-dqn", "replay"):
        config = _dqn_config(options)
        _no_more_options(behaviour, options, extra)
        log, agents = stepper.online_dqn(config, episodes, seed, extra, show)
        policy_path = behaviour_policy_path(out)
        behaviour_meta.update(
            algorithm=stepper.algorithm, config=config.to_dict(), shared_minibatch=True, policy_file=policy_path.name
        )
        meta = {
            "source": "riskmarl collect (online-dqn behaviour policy)",
            "label": stepper.label,
            "dataset": out.name,
            "episodes": episodes,
            "seed": seed,
            "config": config.to_dict(),
        }
        dataset = slice_dataset(log, stepper, behaviour_meta, fraction, start, episodes, seed, __version__)
        return _save_dataset_and_policy(dataset, out, policy_path, policy_bytes(agents.policy(meta)))
    act = None
    epsilon = 1.0
    if behaviour in POLICY_TIERS:
        source = options.pop("policy", None)
        if source is None:
            raise ConfigError(
                "policy: missing; the expert, medium and mixed behaviours need a policy file (--policy FILE)"
            )
        epsilon = options.pop("epsilon", DEFAULT_EPSILON[behaviour])
        check_number("epsilon", epsilon, 0.0, 1.0)
        act, policy_meta = stepper.policy(source)
        behaviour_meta["policy_file"] = None
        if isinstance(source, (str, os.PathLike)):
            behaviour_meta["policy_file"] = Path(source).name
            behaviour_meta["policy_sha256"] = hashlib.sha256(Path(source).read_bytes()).hexdigest()
        behaviour_meta.update(policy_meta, epsilon=float(epsilon))
    _no_more_options(behaviour, options, extra)
    run: Any = stepper.rollout
    if behaviour == "mixed":
        run = stepper.rollout_mixed  # type: ignore[attr-defined]
        behaviour_meta["epsilon_draw"] = f"per episode, uniform in [0, epsilon], {MIXED_STREAM}"
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        log = run(act, float(epsilon), episodes, seed, extra, show)
    finally:
        torch.set_num_threads(threads)
    dataset = slice_dataset(log, stepper, behaviour_meta, fraction, start, episodes, seed, __version__)
    return save_dataset(dataset, out)


class UAVStepper:
    """The UAV world's stepping: the online DQN's published loop (:func:`run_online_dqn`, one
    env) and the batched rollouts (:func:`rollout`, ``rollout_batch`` episodes at once)."""

    algorithm = "independent DQN (online), one Q-network per UAV on the full state"
    label = "MA-DQN (online)"

    created_by = "riskmarl.data.collect_dataset"

    def __init__(self, env: EnvConfig) -> None:
        self.env = env
        self.env_entry = {"env_config": env.to_dict()}

    def extra_options(self, behaviour: str) -> dict[str, int]:
        return {} if behaviour in ("online-dqn", "replay") else {"rollout_batch": DEFAULT_ROLLOUT_BATCH}

    def check_episodes(self, episodes: Any) -> int:
        check_episodes(self.env, episodes)
        return int(episodes) * self.env.episode_length

    def online_dqn(
        self, config: OnlineDQNConfig, episodes: int, seed: int, extra: dict[str, int], progress: Progress
    ) -> tuple[dict[str, np.ndarray], OnlineDQN]:
        show_bar, report, desc = progress
        returns: list[float] = []
        bar = _bar(episodes, desc, "episode", show_bar)

        def on_episode(index: int, test_return: float) -> None:
            returns.append(test_return)
            bar.update(1)
            bar.set_postfix(test_return=f"{test_return / 1000:.3f}", last10=f"{np.mean(returns[-10:]) / 1000:.3f}")
            if report is not None:
                report(index + 1, episodes)

        try:
            log, agents = run_online_dqn(self.env, config, episodes, seed, on_episode)
        finally:
            bar.close()
        return log.arrays(), agents

    def rollout(
        self, act: Any, epsilon: float | np.ndarray, episodes: int, seed: int, extra: dict[str, int], progress: Progress
    ) -> dict[str, np.ndarray]:
        show_bar, report, desc = progress
        log = rollout(self.env, act, episodes, seed, epsilon, extra["rollout_batch"], show_bar, desc)
        if report is not None:
            report(episodes, episodes)
        return log.arrays()

    def rollout_mixed(
        self, act: Any, epsilon: float, episodes: int, seed: int, extra: dict[str, int], progress: Progress
    ) -> dict[str, np.ndarray]:
        """:meth:`rollout` with the per-episode rates of :func:`mixed_epsilons` (the ``mixed`` tier)."""
        return self.rollout(act, mixed_epsilons(seed, episodes, epsilon), episodes, seed, extra, progress)

    def policy(self, source: Any) -> tuple[ActFn, dict[str, Any]]:
        policy, meta = _policy_option(source, self.env)
        return policy.act, meta


def collect_dataset(
    env_config: EnvConfig | str,
    out: str | os.PathLike[str],
    behaviour: str = "online-dqn",
    fraction: float | None = None,
    start: float | None = None,
    episodes: int = 300,
    seed: int = 0,
    progress: bool | ProgressFn = True,
    **behaviour_options: Any,
) -> Path:
    """Run a behaviour policy for ``episodes`` episodes and save a slice of its transitions.

    Args:
        env_config: the environment (a config, or a preset name such as ``"paper-2uav"``).
        out: the dataset file to write (HDF5, written atomically; an existing file is replaced,
            and so is an existing policy file beside it: the CLI refuses both without ``--overwrite``).
        behaviour: ``"online-dqn"`` (the paper's), ``"replay"``, ``"random"``, ``"expert"`` or
            ``"medium"`` (see the module docstring).
        fraction: share of all ``episodes x episode_length`` transitions kept, in (0, 1]
            (None: 0.16, or 1 for ``replay``).
        start: where the slice begins, as a share of all transitions, in [0, 1)
            (None: 0.5, or 0 for ``replay``, which accepts only the whole run).
        episodes: episodes the behaviour policy runs, at most :func:`max_collect_episodes`
            (the run is kept in memory).
        seed: seeds everything: network initialisation (``torch.manual_seed``), exploration and
            minibatches (``numpy.random.default_rng``) and the environment (episode ``e`` of the
            batched tiers uses ``seed + e``; the online run resets once with ``seed``). The same
            seed gives the same arrays, byte for byte, on the same machine and PyTorch build.
        progress: show a tqdm bar with the episode test return (only on a terminal); or a
            function called with ``(episodes done, episodes)`` as the run goes (after each episode
            of ``online-dqn`` / ``replay``, once at the end of the batched tiers), without a bar.
        **behaviour_options: ``online-dqn`` / ``replay``: ``config=OnlineDQNConfig(...)`` or
            any of its fields (``lr=3e-4``, ...). ``expert`` / ``medium``: ``policy`` (a policy
            file or a :class:`~riskmarl.policy.QPolicy`, required), ``epsilon`` (default 0.05 /
            0.3), ``rollout_batch``. ``random``: ``rollout_batch``.

    Returns:
        The path of the dataset. With ``online-dqn`` and ``replay`` the final online networks are
        also saved at :func:`behaviour_policy_path` ``(out)`` and named in
        ``metadata["behaviour"]["policy_file"]``; the dataset is written first, then the policy
        (see the module docstring). A full disk raises :class:`~riskmarl.errors.StorageError`.
    """
    env = resolve(env_config) if isinstance(env_config, str) else env_config
    if not isinstance(env, EnvConfig):
        raise ConfigError(f"env_config: {env_config!r} is not an EnvConfig or a preset name")
    return collect(UAVStepper(env), out, behaviour, fraction, start, episodes, seed, progress, **behaviour_options)


# ---------------------------------------------------------------------------------------- slices
def resolve_slice(behaviour: str, fraction: float | None, start: float | None) -> tuple[float, float]:
    """``(fraction, start)`` of a dataset of ``behaviour``: None becomes the behaviour's default
    (:data:`DEFAULT_SLICE`); ``replay`` accepts only the whole run (fraction 1, start 0)."""
    default_fraction, default_start = DEFAULT_SLICE[behaviour]
    if behaviour == "replay" and (fraction not in (None, 1.0) or start not in (None, 0.0)):
        raise ConfigError(
            f"fraction/start: replay keeps the whole run, found fraction={fraction}, start={start}; "
            "allowed: leave them out (or fraction 1, start 0), or use behaviour online-dqn for a slice"
        )
    return (default_fraction if fraction is None else fraction, default_start if start is None else start)


def cut_slice(
    run: OfflineDataset, fraction: float | None = None, start: float | None = None, behaviour: str | None = None
) -> OfflineDataset:
    """The dataset that :func:`collect_dataset` ``(..., behaviour, fraction, start)`` writes, cut
    from ``run``, the whole run of the same collection (fraction 1, start 0: what ``replay``
    writes, or ``behaviour`` ``random`` with ``fraction=1, start=0``).

    The behaviour's experience does not depend on the slice, so the result equals the direct
    collection with the same seed, arrays, checksum and metadata alike (``behaviour`` None: the
    run's own; ``online-dqn`` and ``replay`` are one run). Save it with
    :func:`~riskmarl.data.save_dataset`; copy the run's behaviour policy beside it if it has one.
    """
    meta = run.metadata
    info = meta.get("slice", {})
    total = info.get("total_transitions")
    if info.get("first_row") != 0 or info.get("n_rows") != total or run.n_transitions != total:
        raise ConfigError(
            f"run: a slice (rows {info.get('first_row')} .. of {total}) is not a whole run; "
            "allowed: a dataset with fraction 1 and start 0 (behaviour replay)"
        )
    behaviour_meta = dict(meta["behaviour"])
    if behaviour is not None:
        if behaviour not in BEHAVIOURS:
            raise ConfigError(f"behaviour: {behaviour!r} is not known; allowed: {', '.join(BEHAVIOURS)}")
        same_run = {behaviour, behaviour_meta["name"]} <= {"online-dqn", "replay"}
        if behaviour != behaviour_meta["name"] and not same_run:
            raise ConfigError(
                f"behaviour: {behaviour!r} is not the behaviour of the run ({behaviour_meta['name']!r}); "
                "allowed: the run's behaviour (online-dqn and replay are one run)"
            )
        behaviour_meta["name"] = behaviour
    fraction, start = resolve_slice(behaviour_meta["name"], fraction, start)
    episodes, seed, version = int(info["episodes"]), meta["seed"], meta["package_version"]
    stepper = UAVStepper(run.env_config)
    return slice_dataset(run.arrays(), stepper, behaviour_meta, fraction, start, episodes, seed, version)


def slice_dataset(
    arrays: dict[str, np.ndarray],
    stepper: Stepper,
    behaviour_meta: dict[str, Any],
    fraction: float,
    start: float,
    episodes: int,
    seed: int,
    package_version: str,
) -> OfflineDataset:
    """Rows ``[start, start + fraction)`` of a whole run (``arrays`` by their paths in the file) as
    a dataset of the stepper's env, with its metadata."""
    total = len(arrays["actions"])
    first_row, n_rows = slice_rows(total, fraction, start)
    rows = slice(first_row, first_row + n_rows)
    dones = np.logical_or(arrays["terminals"], arrays["truncations"])
    metadata: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "n_transitions": n_rows,
        **stepper.env_entry,
        "behaviour": behaviour_meta,
        "slice": slice_metadata(fraction, start, first_row, n_rows, total, episodes, dones),
        "seed": seed,
        "package_version": package_version,
        "created_by": stepper.created_by,
        "sha256": "",
    }
    return OfflineDataset.from_arrays({path: arr[rows].copy() for path, arr in arrays.items()}, metadata)


def _save_dataset_and_policy(dataset: OfflineDataset, out: Path, policy_path: Path, data: bytes) -> Path:
    """The dataset first, then the policy, so that a failure leaves neither new file.

    The policy's temporary is written and flushed before the dataset is written; the dataset is
    renamed into place, then the policy. Only a failing rename of the policy (after the dataset's)
    could leave the new dataset beside the old policy.
    """
    with atomic_path(policy_path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        save_dataset(dataset, out)
    return out


def _dqn_config(options: dict[str, Any]) -> OnlineDQNConfig:
    """``config`` and any fields of :class:`OnlineDQNConfig` popped from ``options``."""
    config = options.pop("config", None)
    if config is None:
        config = OnlineDQNConfig()
    elif not isinstance(config, OnlineDQNConfig):
        raise ConfigError(f"config: {config!r} is not an OnlineDQNConfig")
    fields = {k: options.pop(k) for k in list(options) if k in _DQN_FIELDS}
    return dataclasses.replace(config, **fields) if fields else config


_DQN_FIELDS = tuple(f.name for f in dataclasses.fields(OnlineDQNConfig))


def _policy_option(source: Any, env: EnvConfig) -> tuple[QPolicy, dict[str, Any]]:
    policy = source if isinstance(source, QPolicy) else load_policy(source)
    spec = policy.net.spec
    for name, found, expected in (
        ("n_agents", spec.n_agents, env.n_uavs),
        ("in_dim (state_dim = 2 I + M)", spec.in_dim, env.state_dim),
        ("n_actions", spec.n_actions, env.n_actions),
    ):
        if found != expected:
            raise ConfigError(
                f"policy: network {name} is {found} but the environment needs {expected}; "
                "allowed: a policy trained on this scenario"
            )
    return policy, {
        "policy_risk_level": policy.risk_level,
        "policy_meta": json.loads(json.dumps(policy.meta, default=str)),
    }


def _no_more_options(behaviour: str, options: dict[str, Any], extra: dict[str, int]) -> None:
    """Refuse what is left of ``options`` (one line naming what the behaviour takes)."""
    if options:
        own = {
            "online-dqn": [f"config or fields of OnlineDQNConfig ({', '.join(sorted(_DQN_FIELDS))})"],
            "replay": [f"config or fields of OnlineDQNConfig ({', '.join(sorted(_DQN_FIELDS))})"],
            "random": [],
            "expert": ["policy", "epsilon"],
            "medium": ["policy", "epsilon"],
            "mixed": ["policy", "epsilon"],
        }[behaviour]
        allowed = ", ".join([*extra, *own])
        raise ConfigError(f"{', '.join(sorted(options))}: unknown option of behaviour {behaviour}; allowed: {allowed}")


__all__ = [
    "BEHAVIOURS",
    "COLLECT_COPIES",
    "DEFAULT_EPSILON",
    "DEFAULT_SLICE",
    "MAX_COLLECT_BYTES",
    "MIXED_STREAM",
    "POLICY_TIERS",
    "Behaviour",
    "ProgressFn",
    "Stepper",
    "UAVStepper",
    "behaviour_policy_path",
    "check_episodes",
    "collect",
    "collect_dataset",
    "cut_slice",
    "max_collect_episodes",
    "mixed_epsilons",
    "resolve_slice",
    "rollout",
    "slice_dataset",
    "slice_metadata",
    "slice_rows",
    "transition_bytes",
]
