"""The content-addressed dataset cache of a sweep: ``DIR/datasets/<key>/``.

The key (:func:`riskmarl.experiments.spec.dataset_key`) hashes the resolved env config, the
collection parameters and the data seed, so cells that ask for the same data share one file.
A dataset is collected into a temporary folder beside its final place (:func:`riskmarl.io.temporary_dir`,
``DIR/datasets/.<key>.<pid>-<random>.riskmarl-tmp/``) and published by a rename when it is complete
(:func:`riskmarl.io.publish_dir`, with the behaviour policy the collector saves beside it), under an
exclusive lock ``DIR/datasets/<key>.lock`` (``fcntl.flock``): a second process that asks for the
same key waits for the first and then reuses its file. A crash leaves no half-written dataset, and
the temporary folders of dead processes are removed before a collection starts.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from riskmarl.envs import EnvConfig
from riskmarl.errors import DatasetError
from riskmarl.experiments.spec import DataParams, dataset_key
from riskmarl.io import atomic_write_json, publish_dir, remove_stale_temporaries, temporary_dir

#: ``collect(env_config, out, behaviour=..., fraction=..., start=..., episodes=..., seed=...,
#: progress=...) -> Path`` (the signature of ``riskmarl.data.collect_dataset``).
CollectFn = Callable[..., Path]

#: File in each cache folder that records what the key stands for and the dataset's file name.
KEY_FILE = "key.json"
#: File name the cache asks the collector to write.
DATASET_FILE = "dataset.h5"


def default_collect(env_config: EnvConfig, out: Path, **kwargs: Any) -> Path:
    """``riskmarl.data.collect_dataset`` (imported here so that the cache itself needs no torch);
    ``epsilon_decay_steps`` becomes the online DQN's ``OnlineDQNConfig``."""
    from riskmarl.data import collect_dataset

    decay = kwargs.pop("epsilon_decay_steps", None)
    if decay is not None:
        from riskmarl.data.online_dqn import OnlineDQNConfig

        kwargs["config"] = OnlineDQNConfig(epsilon_decay_steps=int(decay))
    return Path(collect_dataset(env_config, out, **kwargs))


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """An exclusive advisory lock on ``path`` (created if missing), released on exit or process death."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        try:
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


def ensure_dataset(
    root: str | os.PathLike[str],
    env_config: EnvConfig,
    data: DataParams,
    collect: CollectFn | None = None,
    progress: bool = False,
) -> Path:
    """The path of the dataset for ``(env_config, data)`` in the cache ``root``, collecting it
    first if needed (once, whatever the number of processes asking)."""
    root = Path(root)
    key = dataset_key(env_config, data)
    found = cached_dataset_path(root, key)
    if found is not None:
        return found
    collect = collect or default_collect
    with file_lock(root / f"{key}.lock"):
        found = cached_dataset_path(root, key)  # another process may have finished meanwhile
        if found is not None:
            return found
        remove_stale_temporaries(root)  # folders of collections whose process died
        final = root / key
        tmp = temporary_dir(final)
        try:
            written = Path(
                collect(
                    env_config,
                    tmp / DATASET_FILE,
                    behaviour=data.behaviour,
                    fraction=data.fraction,
                    start=data.start,
                    episodes=data.episodes,
                    seed=data.data_seed,
                    progress=progress,
                    **({} if data.epsilon_decay_steps is None else {"epsilon_decay_steps": data.epsilon_decay_steps}),
                )
            )
            if written.resolve().parent != tmp.resolve():
                raise DatasetError(f"{written}: the collector wrote outside {tmp}; expected a file in that folder")
            record = {
                "key": key,
                "file": written.name,
                "env_config": env_config.to_dict(),
                "data": data.to_dict(),
            }
            atomic_write_json(tmp / KEY_FILE, record)
            if final.exists():  # a folder without a record: an older, broken attempt
                shutil.rmtree(final)
            publish_dir(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    found = cached_dataset_path(root, key)
    assert found is not None
    return found


__all__ = [
    "DATASET_FILE",
    "KEY_FILE",
    "CollectFn",
    "cached_dataset_path",
    "default_collect",
    "ensure_dataset",
    "file_lock",
]
