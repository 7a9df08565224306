"""The content-addressed dataset cache of a sweep: ``DIR/datasets/<key>/``.

The key (:func:`riskmarl.experiments.spec.dataset_key`) hashes the resolved env config, the
collection parameters and the data seed, so cells that ask for the same data share one file.

**One run per setting.** The online DQN's run does not depend on the slice a dataset keeps of it,
so for the behaviours ``online-dqn`` and ``replay`` (:data:`~riskmarl.experiments.spec.ONLINE_BEHAVIOURS`)
the cache collects the whole run once per distinct setting, as its *experience*
``DIR/datasets/experience/<experience key>/`` (:func:`ensure_experience`; the key,
:func:`~riskmarl.experiments.spec.experience_key`, hashes everything but ``fraction`` and
``start``): ``dataset.h5`` (fraction 1, start 0, what ``replay`` writes), the behaviour policy
``dataset.policy.pt`` and ``key.json``. Each dataset is then cut from it
(:func:`riskmarl.data.collect.cut_slice`) into its own folder, with a copy of the policy: the
same file as a direct ``collect_dataset(..., fraction=f, start=s)`` with the same seed would
write (arrays, checksum and metadata); its ``key.json`` names the experience it was cut from.
Other behaviours, and replacement collectors (``collect=...``, whose files the cache cannot cut),
collect each dataset directly, as before. The keys include the collector's procedure version,
so folders of an earlier procedure are never used; within one procedure, dataset folders written
before experiences existed keep their keys and are used as they are.

**Files and locks.** Everything is made in a temporary folder beside its final place
(:func:`riskmarl.io.temporary_dir`, ``.<key>.<pid>-<random>.riskmarl-tmp/``) and published by a
rename when it is complete (:func:`riskmarl.io.publish_dir`), under an exclusive lock
(``fcntl.flock``): ``DIR/datasets/<key>.lock`` for a dataset, ``DIR/datasets/experience/<key>.lock``
for an experience (taken inside the dataset's, never the other way round). A second process that
asks for the same key waits for the first and then reuses its files, so concurrent workers never
collect one experience twice. A crash leaves nothing half-written, and the temporary folders of
dead processes are removed before a collection starts.

**Progress.** While riskmarl's collector runs for the cache it writes
``<key>.progress.json`` beside the lock (``{"episodes_done", "episodes", "started", "updated"}``,
wall-clock seconds, at most twice a second; removed when the collection ends), which the sweep's
progress bar reads (:func:`read_progress`).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from riskmarl.envs import EnvConfig
from riskmarl.errors import DatasetError
from riskmarl.experiments.spec import (
    ONLINE_BEHAVIOURS,
    DataParams,
    dataset_key,
    env_record,
    experience_key,
    experience_params,
)
from riskmarl.io import atomic_write_json, publish_dir, remove_stale_temporaries, temporary_dir

if TYPE_CHECKING:
    from riskmarl.envs.pz import PZEnvSpec

#: What a dataset is collected in: a UAV scenario's config or a PettingZoo env's spec.

#: ``collect(env_config, out, behaviour=..., fraction=..., start=..., episodes=..., seed=...,
#: progress=...) -> Path`` (the signature of ``riskmarl.data.collect_dataset``).
CollectFn = Callable[..., Path]

#: File in each cache folder that records what the key stands for and the dataset's file name.
KEY_FILE = "key.json"
#: File name the cache asks the collector to write.
DATASET_FILE = "dataset.h5"
#: Sub-folder of the cache that holds the experiences (whole runs) the datasets are cut from.
EXPERIENCE_DIR = "experience"
#: Suffix of the progress file of a running collection (``<key>.progress.json`` beside its lock).
PROGRESS_SUFFIX = ".progress.json"
#: Least seconds between two writes of a progress file.
PROGRESS_INTERVAL_S = 0.5


def default_collect(env_config: EnvConfig | PZEnvSpec, out: Path, **kwargs: Any) -> Path:
    """``riskmarl.data.collect_dataset`` for a UAV scenario, ``riskmarl.data.pz_collect.collect_pz_dataset``
    for a PettingZoo env (imported here so that the cache itself needs no torch);
    ``epsilon_decay_steps`` becomes the online DQN's ``OnlineDQNConfig``."""
    decay = kwargs.pop("epsilon_decay_steps", None)
    if decay is not None:
        # lazy: import cost: torch and h5py only where data is collected or read
        from riskmarl.data.online_dqn import OnlineDQNConfig

        kwargs["config"] = OnlineDQNConfig(epsilon_decay_steps=int(decay))
    if isinstance(env_config, EnvConfig):
        # lazy: import cost: torch and h5py only where this runs, not at start-up
        from riskmarl.data import collect_dataset

        return Path(collect_dataset(env_config, out, **kwargs))
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data.pz_collect import collect_pz_dataset

    return Path(collect_pz_dataset(env_config, out, **kwargs))


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """An exclusive advisory lock on ``path`` (created if missing), released on exit or process death."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        try:
            # lazy: POSIX only
            import fcntl
        except ImportError:  # not POSIX: the temporary-folder rename still keeps files whole
            yield
            return
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def cached_dataset_path(root: Path, key: str) -> Path | None:
    """The dataset file of ``key`` if it is complete in the cache under ``root``, else None."""
    record = root / key / KEY_FILE
    if not record.is_file():
        return None
    try:
        name = json.loads(record.read_text())["file"]
    except (OSError, ValueError, KeyError, TypeError):
        raise DatasetError(
            f"{record}: unreadable cache record; delete the folder {root / key} to collect again"
        ) from None
    path = root / key / name
    if not path.is_file():
        raise DatasetError(
            f"{record}: file: expected {path} to exist, found nothing; delete {root / key} to collect again"
        )
    return path


def shares_experience(
    data: DataParams, collect: CollectFn | None = None, env: EnvConfig | PZEnvSpec | None = None
) -> bool:
    """Whether the dataset of ``data`` is cut from a cached experience: an online behaviour
    (``online-dqn``, ``replay``) collected by riskmarl's own collector in a UAV scenario (a
    PettingZoo env's datasets are collected one by one: their runs' lengths are known only after
    the run). ``env`` None: a UAV scenario."""
    own = collect is None or collect is default_collect
    return own and data.behaviour in ONLINE_BEHAVIOURS and (env is None or isinstance(env, EnvConfig))


class Collection(NamedTuple):
    """The collection that a dataset waits for (:func:`collection_of`)."""

    key: str
    """Its experience key, or for a dataset collected on its own the dataset key."""
    progress_file: Path
    """Where its collector reports its progress (:class:`ProgressFile`)."""
    collected: bool
    """Whether the run is in the cache already (only the slice is left to cut)."""


def collection_of(
    root: str | os.PathLike[str],
    env_config: EnvConfig | PZEnvSpec,
    data: DataParams,
    collect: CollectFn | None = None,
) -> Collection:
    """The collection that makes the dataset of ``data``: its experience when it is cut from one
    (:func:`shares_experience`), else its own."""
    root = Path(root)
    if shares_experience(data, collect, env_config):
        key = experience_key(env_config, data)
        base = root / EXPERIENCE_DIR
        return Collection(key, base / f"{key}{PROGRESS_SUFFIX}", cached_dataset_path(base, key) is not None)
    key = dataset_key(env_config, data)
    return Collection(key, root / f"{key}{PROGRESS_SUFFIX}", cached_dataset_path(root, key) is not None)


# ------------------------------------------------------------------------------ progress files
class ProgressFile:
    """A collector's progress callback (``progress=...`` of ``collect_dataset``) that writes
    ``{"episodes_done", "episodes", "started", "updated"}`` to ``path``, atomically, at most every
    :data:`PROGRESS_INTERVAL_S` seconds (and always for the last episode)."""

    def __init__(self, path: Path, episodes: int) -> None:
        self.path = path
        self.started = time.time()
        self._last = 0.0
        self(0, episodes)

    def __call__(self, done: int, episodes: int) -> None:
        now = time.time()
        if done and done < episodes and now - self._last < PROGRESS_INTERVAL_S:
            return
        self._last = now
        record = {"episodes_done": int(done), "episodes": int(episodes), "started": self.started, "updated": now}
        with contextlib.suppress(OSError):  # progress is a display: never fail a collection for it
            atomic_write_json(self.path, record)

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)


@dataclass(frozen=True)
class CollectionProgress:
    """What a progress file says: episodes done of episodes, and the episode rate so far."""

    episodes_done: int
    episodes: int
    rate: float | None
    """Episodes per second since the collection started (None before the first episode)."""


def read_progress(path: Path) -> CollectionProgress | None:
    """The progress file at ``path`` (:class:`ProgressFile`), or None if there is none (yet) or
    it cannot be read."""
    try:
        record = json.loads(path.read_text())
        done, episodes = int(record["episodes_done"]), int(record["episodes"])
        elapsed = float(record["updated"]) - float(record["started"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    rate = done / elapsed if done > 0 and elapsed > 0 else None
    return CollectionProgress(done, episodes, rate)


# ------------------------------------------------------------------------------ building folders
def _build(root: Path, key: str, record: dict[str, Any], make: Callable[[Path], Path]) -> None:
    """``make(tmp)`` writes the files of ``root/key`` into the temporary folder ``tmp`` and returns
    the dataset's path; then ``key.json`` (``record`` plus ``key`` and ``file``) is written and the
    folder published. Called under the key's lock. Nothing is left behind on a failure."""
    final = root / key
    tmp = temporary_dir(final)
    try:
        written = Path(make(tmp))
        if written.resolve().parent != tmp.resolve():
            raise DatasetError(f"{written}: the collector wrote outside {tmp}; expected a file in that folder")
        atomic_write_json(tmp / KEY_FILE, {"key": key, "file": written.name, **record})
        if final.exists():  # a folder without a record: an older, broken attempt
            shutil.rmtree(final)
        publish_dir(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _collect(
    collect: CollectFn | None,
    env_config: EnvConfig | PZEnvSpec,
    out: Path,
    data: DataParams,
    progress: bool,
    progress_path: Path,
    **slice_args: Any,
) -> Path:
    """Run the collector into ``out``. riskmarl's collector without a bar reports its episodes to
    ``progress_path``; a replacement collector gets ``progress`` as it is."""
    report: ProgressFile | None = None
    if collect is None or collect is default_collect:
        collect = default_collect
        if not progress:
            report = ProgressFile(progress_path, data.episodes)
    decay = {} if data.epsilon_decay_steps is None else {"epsilon_decay_steps": data.epsilon_decay_steps}
    try:
        return Path(
            collect(
                env_config,
                out,
                episodes=data.episodes,
                seed=data.data_seed,
                progress=report if report is not None else progress,
                **slice_args,
                **decay,
            )
        )
    finally:
        if report is not None:
            report.remove()


def ensure_experience(
    root: str | os.PathLike[str],
    env_config: EnvConfig,
    data: DataParams,
    collect: CollectFn | None = None,
    progress: bool = False,
) -> Path:
    """The whole run (fraction 1, start 0, behaviour ``replay``) of the online behaviour that the
    dataset of ``data`` is a slice of, in ``root/experience/<experience key>/``, collecting it first
    if needed (once, whatever the number of processes asking)."""
    if data.behaviour not in ONLINE_BEHAVIOURS:
        raise DatasetError(
            f"behaviour: {data.behaviour!r} has no cached experience; allowed: {', '.join(ONLINE_BEHAVIOURS)}"
        )
    base = Path(root) / EXPERIENCE_DIR
    key = experience_key(env_config, data)

    def build() -> None:
        record = {"kind": "experience", "env_config": env_config.to_dict(), "experience": experience_params(data)}

        def make(tmp: Path) -> Path:
            progress_path = base / f"{key}{PROGRESS_SUFFIX}"
            args = {"behaviour": "replay", "fraction": 1.0, "start": 0.0}
            return _collect(collect, env_config, tmp / DATASET_FILE, data, progress, progress_path, **args)

        _build(base, key, record, make)

    return _cached_or_built(base, key, build)


def _cached_or_built(base: Path, key: str, build: Callable[[], None]) -> Path:
    """The cached dataset of ``key`` under ``base``; if there is none, ``build()`` runs first,
    under the key's lock and only if no other process built it meanwhile (checked again inside
    the lock), after the temporaries of dead collections are removed."""
    found = cached_dataset_path(base, key)
    if found is None:
        with file_lock(base / f"{key}.lock"):
            if cached_dataset_path(base, key) is None:  # another process may have finished meanwhile
                remove_stale_temporaries(base)  # folders of collections whose process died
                build()
        found = cached_dataset_path(base, key)
    assert found is not None
    return found


def cut_from_experience(run_path: Path, out: Path, env_config: EnvConfig, data: DataParams) -> Path:
    """Write the dataset of ``data`` to ``out``, cut from the experience file ``run_path``
    (:func:`riskmarl.data.collect.cut_slice`), and copy the experience's behaviour policy beside it."""
    # lazy: import cost: torch and h5py only where data is collected or read
    from riskmarl.data import behaviour_policy_path, load_dataset, save_dataset
    from riskmarl.data.collect import cut_slice

    run = load_dataset(run_path, expected_env=env_config)
    written = save_dataset(cut_slice(run, data.fraction, data.start, data.behaviour), out)
    policy = behaviour_policy_path(run_path)
    if policy.is_file():
        shutil.copyfile(policy, behaviour_policy_path(written))
    return written


def ensure_dataset(
    root: str | os.PathLike[str],
    env_config: EnvConfig | PZEnvSpec,
    data: DataParams,
    collect: CollectFn | None = None,
    progress: bool = False,
) -> Path:
    """The path of the dataset for ``(env_config, data)`` in the cache ``root``, collecting it
    first if needed (once, whatever the number of processes asking). An online behaviour's
    dataset is cut from its cached experience (:func:`ensure_experience`), collected once for
    every slice of it."""
    root = Path(root)
    key = dataset_key(env_config, data)

    def build() -> None:
        record: dict[str, Any] = {**env_record(env_config), "data": data.to_dict()}
        if isinstance(env_config, EnvConfig) and shares_experience(data, collect, env_config):
            # lazy: import cost: torch and h5py only where this runs, not at start-up
            from riskmarl.data.collect import resolve_slice, slice_rows

            # Refuse a slice that does not fit before the run is collected for it.
            fraction, start = resolve_slice(data.behaviour, data.fraction, data.start)
            slice_rows(data.episodes * env_config.episode_length, fraction, start)
            run_path = ensure_experience(root, env_config, data, collect, progress)
            record["experience"] = f"{EXPERIENCE_DIR}/{run_path.parent.name}"

            def make(tmp: Path) -> Path:
                return cut_from_experience(run_path, tmp / DATASET_FILE, env_config, data)

        else:

            def make(tmp: Path) -> Path:
                progress_path = root / f"{key}{PROGRESS_SUFFIX}"
                args = {"behaviour": data.behaviour, "fraction": data.fraction, "start": data.start}
                return _collect(collect, env_config, tmp / DATASET_FILE, data, progress, progress_path, **args)

        _build(root, key, record, make)

    return _cached_or_built(root, key, build)


__all__ = [
    "DATASET_FILE",
    "EXPERIENCE_DIR",
    "KEY_FILE",
    "PROGRESS_INTERVAL_S",
    "PROGRESS_SUFFIX",
    "CollectFn",
    "Collection",
    "CollectionProgress",
    "ProgressFile",
    "cached_dataset_path",
    "collection_of",
    "cut_from_experience",
    "default_collect",
    "ensure_dataset",
    "ensure_experience",
    "file_lock",
    "read_progress",
    "shares_experience",
]
