"""What a cell's env is, as data, and the content addresses of its datasets.

- :func:`dataset_env`: the env of a dataset file (its metadata's UAV config or PettingZoo spec);
  :func:`probed_env`: a PettingZoo env's spec from its ``EnvRef`` (each once per process);
- :func:`env_record` / :func:`env_from_record`: an env as JSON (``{"env_config": ...}`` for a UAV
  config, ``{"env": ...}`` for a PettingZoo spec, the keys of a run's ``config.json``);
- :func:`dataset_key` / :func:`experience_key`: the content addresses of a sweep's cached datasets
  and of the behaviours' whole runs they are cut from. A UAV config is hashed as it always was, so
  the keys of UAV datasets do not change; a PettingZoo spec is hashed under the name ``env``.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from riskmarl import __version__
from riskmarl.envs import EnvConfig


class DataParams(Protocol):
    """What a key reads of a cell's collection parameters (:class:`riskmarl.experiments.spec.DataParams`,
    named structurally here so that this module stays below :mod:`~riskmarl.experiments.spec`)."""

    def to_dict(self) -> dict[str, Any]: ...

if TYPE_CHECKING:
    from riskmarl.envs.pz import PZEnvSpec


@functools.lru_cache(maxsize=32)
def probed_env(ref_json: str) -> PZEnvSpec:
    """The spec of the PettingZoo env of ``ref_json`` (``EnvRef.to_dict()`` as JSON, sorted keys), probed once."""
    # lazy: import cost: gymnasium and PettingZoo only where an env is built
    from riskmarl.envs.pz import EnvRef, probe_env

    return probe_env(EnvRef.from_dict(json.loads(ref_json)))


@functools.lru_cache(maxsize=32)
def _dataset_env_at(path: str, stamp: tuple[int, int]) -> EnvConfig | PZEnvSpec:
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data import load_dataset

    data = load_dataset(path)
    return data.env_spec if data.env_spec is not None else data.env_config


def dataset_env(path: str | Path) -> EnvConfig | PZEnvSpec:
    """The env of the dataset file ``path`` (its metadata's UAV config or PettingZoo spec), read
    once per process and file version."""
    stat = Path(path).stat()
    return _dataset_env_at(str(path), (stat.st_mtime_ns, stat.st_size))


def env_record(env: EnvConfig | PZEnvSpec) -> dict[str, Any]:
    """The env as JSON, what the dataset keys hash and tasks pass: ``{"env_config": ...}`` for a
    UAV config, ``{"env": ...}`` for a PettingZoo spec (the keys of a run's ``config.json``)."""
    return {"env_config": env.to_dict()} if isinstance(env, EnvConfig) else {"env": env.to_dict()}


def env_from_record(record: dict[str, Any]) -> EnvConfig | PZEnvSpec:
    """The env of :func:`env_record`."""
    if "env_config" in record:
        return EnvConfig.from_dict(record["env_config"])
    # lazy: import cost: gymnasium and PettingZoo only where an env is built
    from riskmarl.envs.pz import PZEnvSpec

    return PZEnvSpec.from_dict(record["env"])



def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


# ------------------------------------------------------------------------- dataset cache key
def dataset_key(env_config: EnvConfig | PZEnvSpec, data: DataParams, version: str | None = None) -> str:
    """Content address of a dataset: 16 hex digits of the SHA-256 of the resolved env config (a
    PettingZoo env's spec under the name ``env``: :func:`env_record`), the
    collection parameters (behaviour, fraction, start, episodes) and the data seed, plus the
    package version and the collector's procedure version
    (:data:`riskmarl.data.online_dqn.PROCEDURE_VERSION`): data of another procedure never
    matches. Same key -> one file."""
    if version is None:
        version = __version__
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data.online_dqn import PROCEDURE_VERSION

    payload = {
        **env_record(env_config),
        "data": data.to_dict(),
        "riskmarl": version,
        "key_version": 1,
        "collector": PROCEDURE_VERSION,
    }
    text = json.dumps(_jsonable(payload), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


#: Behaviours whose whole run one collection makes for every slice (``online-dqn`` and ``replay``
#: are one run of the online DQN: the slice is cut from its experience afterwards).
ONLINE_BEHAVIOURS: tuple[str, ...] = ("online-dqn", "replay")


def experience_params(data: DataParams) -> dict[str, Any]:
    """What determines the behaviour's run of ``data``: every collection parameter but the slice
    (``fraction``, ``start``), with ``replay`` named ``online-dqn`` (one run)."""
    out = data.to_dict()
    del out["fraction"], out["start"]
    if out["behaviour"] in ONLINE_BEHAVIOURS:
        out["behaviour"] = ONLINE_BEHAVIOURS[0]
    return out


def experience_key(env_config: EnvConfig | PZEnvSpec, data: DataParams, version: str | None = None) -> str:
    """Content address of the behaviour's whole run (its *experience*) that the dataset of
    ``data`` is a slice of: 16 hex digits of the SHA-256 of the resolved env config, the
    collection parameters without the slice (:func:`experience_params`), the data seed, the
    package version and the dataset format version. Datasets that differ only in ``fraction`` /
    ``start`` have one experience key."""
    if version is None:
        version = __version__
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.data.dataset import FORMAT_VERSION
    from riskmarl.data.online_dqn import PROCEDURE_VERSION

    payload = {
        **env_record(env_config),
        "experience": experience_params(data),
        "riskmarl": version,
        "dataset_format": FORMAT_VERSION,
        "key_version": 1,
        "collector": PROCEDURE_VERSION,
    }
    text = json.dumps(_jsonable(payload), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


__all__ = [
    "ONLINE_BEHAVIOURS",
    "dataset_env",
    "dataset_key",
    "env_from_record",
    "env_record",
    "experience_key",
    "experience_params",
    "probed_env",
]
