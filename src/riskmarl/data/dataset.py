"""Offline datasets: the arrays, their metadata, the HDF5 file and its validation.

A dataset is a contiguous run of transitions of a behaviour policy (see :mod:`riskmarl.data.collect`)
stored with the names of Minari / D4RL. The file layout (``docs/datasets.md`` has the full
description)::

    /observations        [T, S] float32      S = 2 I + M, the state [x_1, y_1, ..., A_1, ..., A_M]
    /actions             [T, I] int64        the joint action, each in [0, 5 (M + 1))
    /rewards             [T]    float32      the team reward (eq. (30) plus the risk penalty)
    /next_observations   [T, S] float32      the true next state (the final state at an episode end)
    /terminals           [T]    bool         the environment's terminations
    /truncations         [T]    bool         the environment's truncations
    /infos/in_risk_region [T, I] bool, /infos/risk_event [T, I] bool,
    /infos/mean_aoi, sum_power, sum_power_w, penalty, test_reward   [T] float32
    attribute "metadata"         JSON (format, format_version, env_config, behaviour, slice, seed,
                                 package_version, n_transitions, sha256)
    attribute "metadata_sha256"  SHA-256 of the metadata JSON (catches a corrupted attribute)

A **PettingZoo dataset** (format version 2, :mod:`riskmarl.envs.pz`, ``docs/environments.md``) has
``metadata["env"]`` (a :class:`~riskmarl.envs.pz.PZEnvSpec`: import path, kwargs, package version,
agents and sizes) instead of ``env_config``, per-agent observations and the global state::

    /observations, /next_observations    [T, I, O] float32  agent i's observation, zero-padded to O
    /states, /next_states                [T, S]    float32  env.state(), or the concatenated observations
    /action_masks, /next_action_masks    [T, I, A] bool     allowed actions (all of agent i's A_i where
                                                            the env has no masks; padding never)
    /actions [T, I] int64, /rewards [T] (team reward: the sum of the agents' rewards),
    /terminals, /truncations [T] bool,
    /infos/active [T, I] bool (agent i acted at this step), /infos/agent_rewards [T, I] float32,
    /infos/agent_terminals [T, I] bool (agent i's own termination at this step)

Format version 1 (before PettingZoo datasets) is the UAV layout above; such files still load.

``metadata["sha256"]`` is the SHA-256 over the arrays in the canonical byte order of
:func:`arrays_sha256`. Files are written atomically through :func:`riskmarl.io.atomic_path`
(:func:`save_dataset`), so an interrupted writer never leaves a file under the final name, and a
full disk raises :class:`~riskmarl.errors.StorageError` with the previous file intact.
Loading (:func:`load_dataset`) validates everything and raises :class:`~riskmarl.errors.DatasetError`
with one line ``FILE: FIELD: expected ..., found ...`` for the first problem found. Every array
must be stored in the file itself: external storage, virtual datasets and links to other files
(which would make the loader read other local files) are refused.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from riskmarl.data.registry import resolve_dataset
from riskmarl.envs import EnvConfig
from riskmarl.envs.pz import PZEnvSpec
from riskmarl.errors import DatasetError
from riskmarl.io import atomic_path
from riskmarl.text import printable
from riskmarl.validation import check_int

FORMAT_NAME = "riskmarl-dataset"
FORMAT_VERSION = 2
#: Versions the loader reads: 1 (UAV datasets before PettingZoo support) and 2 (both kinds).
READABLE_VERSIONS = (1, 2)

#: Top-level arrays, in canonical order, with their dtype and shape (T rows; S, I symbolic).
MAIN_ARRAYS: dict[str, tuple[np.dtype[Any], tuple[str, ...]]] = {
    "observations": (np.dtype(np.float32), ("T", "S")),
    "actions": (np.dtype(np.int64), ("T", "I")),
    "rewards": (np.dtype(np.float32), ("T",)),
    "next_observations": (np.dtype(np.float32), ("T", "S")),
    "terminals": (np.dtype(np.bool_), ("T",)),
    "truncations": (np.dtype(np.bool_), ("T",)),
}

#: Arrays of the ``infos`` group, in canonical order.
INFO_ARRAYS: dict[str, tuple[np.dtype[Any], tuple[str, ...]]] = {
    "in_risk_region": (np.dtype(np.bool_), ("T", "I")),
    "risk_event": (np.dtype(np.bool_), ("T", "I")),
    "mean_aoi": (np.dtype(np.float32), ("T",)),
    "sum_power": (np.dtype(np.float32), ("T",)),
    "sum_power_w": (np.dtype(np.float32), ("T",)),
    "penalty": (np.dtype(np.float32), ("T",)),
    "test_reward": (np.dtype(np.float32), ("T",)),
}

#: The arrays only PettingZoo datasets have, in canonical order (after MAIN_ARRAYS).
PZ_ARRAYS: dict[str, tuple[np.dtype[Any], tuple[str, ...]]] = {
    "states": (np.dtype(np.float32), ("T", "S")),
    "next_states": (np.dtype(np.float32), ("T", "S")),
    "action_masks": (np.dtype(np.bool_), ("T", "I", "A")),
    "next_action_masks": (np.dtype(np.bool_), ("T", "I", "A")),
}

#: The ``infos`` of PettingZoo datasets, in canonical order.
PZ_INFO_ARRAYS: dict[str, tuple[np.dtype[Any], tuple[str, ...]]] = {
    "active": (np.dtype(np.bool_), ("T", "I")),
    "agent_rewards": (np.dtype(np.float32), ("T", "I")),
    "agent_terminals": (np.dtype(np.bool_), ("T", "I")),
}

#: Shapes of the main arrays of a PettingZoo dataset (observations per agent).
PZ_MAIN_SHAPES: dict[str, tuple[str, ...]] = {
    "observations": ("T", "I", "O"),
    "next_observations": ("T", "I", "O"),
}

#: Every array path in the canonical order of :func:`arrays_sha256` (a dataset has a subset).
CANONICAL_ORDER: tuple[str, ...] = (
    *MAIN_ARRAYS,
    *PZ_ARRAYS,
    *(f"infos/{name}" for name in INFO_ARRAYS),
    *(f"infos/{name}" for name in PZ_INFO_ARRAYS),
)

#: Keys every dataset's metadata holds.
REQUIRED_METADATA = (
    "format",
    "format_version",
    "n_transitions",
    "env_config",
    "behaviour",
    "slice",
    "seed",
    "package_version",
    "sha256",
)


@dataclass
class OfflineDataset:
    """Arrays of ``T`` transitions plus their metadata (see the module docstring for the layout).

    UAV datasets: ``metadata["env_config"]`` is the full resolved :class:`EnvConfig` as a dict;
    :attr:`env_config` rebuilds it. PettingZoo datasets: ``metadata["env"]`` is a
    :class:`~riskmarl.envs.pz.PZEnvSpec` (:attr:`env_spec`), the observations are per agent
    ``[T, I, O]`` and ``states``, ``next_states``, ``action_masks``, ``next_action_masks`` are set
    (None for UAV datasets). Construct datasets with :func:`riskmarl.data.collect_dataset`,
    :func:`riskmarl.data.pz_collect.collect_pz_dataset` or :func:`load_dataset`; :meth:`validate`
    checks one built by hand.
    """

    observations: np.ndarray  # [T, S] float32 (UAV) or [T, I, O] (PettingZoo)
    actions: np.ndarray  # [T, I] int64
    rewards: np.ndarray  # [T] float32
    next_observations: np.ndarray  # [T, S] float32 (UAV) or [T, I, O] (PettingZoo)
    terminals: np.ndarray  # [T] bool
    truncations: np.ndarray  # [T] bool
    infos: dict[str, np.ndarray]  # see INFO_ARRAYS (UAV) / PZ_INFO_ARRAYS (PettingZoo)
    metadata: dict[str, Any] = field(default_factory=dict)
    states: np.ndarray | None = None  # [T, S] float32 (PettingZoo)
    next_states: np.ndarray | None = None  # [T, S] float32 (PettingZoo)
    action_masks: np.ndarray | None = None  # [T, I, A] bool (PettingZoo)
    next_action_masks: np.ndarray | None = None  # [T, I, A] bool (PettingZoo)

    @property
    def is_pettingzoo(self) -> bool:
        """Whether this is a PettingZoo dataset (``metadata["env"]`` instead of ``env_config``)."""
        return isinstance(self.metadata, dict) and "env" in self.metadata and "env_config" not in self.metadata

    @cached_property
    def env_spec(self) -> PZEnvSpec | None:
        """The PettingZoo env of a PettingZoo dataset (from ``metadata["env"]``); None for UAV datasets."""
        if not self.is_pettingzoo:
            return None
        try:
            return PZEnvSpec.from_dict(self.metadata["env"])
        except (ValueError, KeyError, TypeError) as exc:  # EnvSpecError is a ValueError
            raise _fail("<dataset>", "metadata.env", "a valid PettingZoo env spec", exc) from None

    @cached_property
    def env_config(self) -> EnvConfig:
        """The environment the data was collected in (from ``metadata["env_config"]``); a
        PettingZoo dataset has none (:class:`DatasetError`: use :attr:`env_spec`)."""
        if self.is_pettingzoo:
            ref = self.metadata["env"].get("ref") if isinstance(self.metadata["env"], dict) else None
            what = ref.get("import_path") if isinstance(ref, dict) else "?"
            raise _fail(
                "<dataset>", "metadata.env_config", "a UAV dataset", f"a PettingZoo dataset of {what} (see env_spec)"
            )
        try:
            return EnvConfig.from_dict(self.metadata["env_config"])
        except (ValueError, KeyError, TypeError, AttributeError) as exc:  # ConfigError is a ValueError
            raise _fail("<dataset>", "metadata.env_config", "a valid EnvConfig", exc) from None

    @property
    def n_transitions(self) -> int:
        """T, the number of rows."""
        return int(self.observations.shape[0])

    @property
    def n_agents(self) -> int:
        """I, the number of UAVs."""
        return int(self.actions.shape[1])

    def __len__(self) -> int:
        return self.n_transitions

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array by its path in the file (``infos/...`` for the infos), in canonical order
        (:data:`CANONICAL_ORDER`; the PettingZoo arrays only where set)."""
        out = {name: getattr(self, name) for name in MAIN_ARRAYS}
        out.update({name: getattr(self, name) for name in PZ_ARRAYS if getattr(self, name) is not None})
        infos = self.infos if isinstance(self.infos, dict) else {}
        out.update({f"infos/{name}": infos[name] for name in INFO_ARRAYS if name in infos})
        out.update({f"infos/{name}": infos[name] for name in PZ_INFO_ARRAYS if name in infos})
        return out

    @property
    def dones(self) -> np.ndarray:
        """``terminals | truncations`` [T] bool: the rows that end an episode."""
        return np.logical_or(self.terminals, self.truncations)

    def episodes(self) -> list[tuple[int, int, bool]]:
        """Episodes as ``(first_row, stop_row, complete)``, in order.

        An episode is complete when it ends inside the dataset and starts inside it: the first
        segment counts as complete only if ``metadata["slice"]["first_row_starts_episode"]``;
        rows after the last episode end form an incomplete segment.
        """
        ends = np.flatnonzero(self.dones)
        first_complete = bool(self.metadata.get("slice", {}).get("first_row_starts_episode", True))
        out: list[tuple[int, int, bool]] = []
        begin = 0
        for end in ends.tolist():
            out.append((begin, end + 1, begin > 0 or first_complete))
            begin = end + 1
        if begin < self.n_transitions:
            out.append((begin, self.n_transitions, False))
        return out

    def validate(
        self, source: str | os.PathLike[str] = "<dataset>", expected_env: EnvConfig | PZEnvSpec | None = None
    ) -> None:
        """Check metadata, dtypes, shapes, values and checksum; raise :class:`DatasetError` if wrong."""
        validate_dataset(self, str(source), expected_env)


# ---------------------------------------------------------------------------------------- checksum
def arrays_sha256(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 (hex) over the arrays in the canonical byte order.

    For each array in canonical order (:data:`CANONICAL_ORDER`: :data:`MAIN_ARRAYS`, the PettingZoo
    arrays of :data:`PZ_ARRAYS`, then ``infos/<name>`` in the order of :data:`INFO_ARRAYS` and
    :data:`PZ_INFO_ARRAYS`; arrays a dataset does not have are skipped, so a UAV dataset's checksum
    is what format version 1 computed), the hash is fed the UTF-8 bytes of
    ``"<path>\\n<dtype>\\n<shape>\\n"`` (dtype as numpy's little-endian ``dtype.str``, e.g.
    ``<f4``, ``<i8``, ``|b1``; shape as comma-separated integers), then the array's elements in
    C (row-major) order, little-endian, one byte per bool.
    """
    digest = hashlib.sha256()
    for path in CANONICAL_ORDER:
        if path not in arrays:
            continue
        arr = np.asarray(arrays[path])
        little = np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<"))
        header = f"{path}\n{little.dtype.str}\n{','.join(map(str, little.shape))}\n"
        digest.update(header.encode())
        digest.update(little.tobytes())
    return digest.hexdigest()


def _metadata_json(metadata: dict[str, Any]) -> str:
    return json.dumps(metadata, sort_keys=True, separators=(",", ":"), allow_nan=False)


# ---------------------------------------------------------------------------------------- validation
def _fail(source: str, field_name: str, expected: object, found: object) -> DatasetError:
    """One line; what came from the file (``found``) is escaped and cut (:func:`printable`)."""
    text = f"{printable(source, 4096)}: {field_name}: expected {printable(expected)}, found {printable(found)}"
    return DatasetError(" ".join(text.split()))


def validate_dataset(
    ds: OfflineDataset, source: str = "<dataset>", expected_env: EnvConfig | PZEnvSpec | None = None
) -> None:
    """All checks of :func:`load_dataset`, on a dataset in memory (see :meth:`OfflineDataset.validate`)."""
    meta = ds.metadata
    if not isinstance(meta, dict):
        raise _fail(source, "metadata", "a JSON object", type(meta).__name__)
    if "env" in meta and "env_config" not in meta:
        _validate_pz(ds, source, expected_env)
        return
    for key in REQUIRED_METADATA:
        if key not in meta:
            raise _fail(source, f"metadata.{key}", "present", "missing")
    if meta["format"] != FORMAT_NAME:
        raise _fail(source, "metadata.format", repr(FORMAT_NAME), repr(meta["format"]))
    if isinstance(meta["format_version"], bool) or meta["format_version"] not in READABLE_VERSIONS:
        raise _fail(source, "metadata.format_version", _versions_text(), repr(meta["format_version"]))
    if not isinstance(meta["behaviour"], dict) or "name" not in meta["behaviour"]:
        raise _fail(source, "metadata.behaviour", "an object with a 'name'", repr(meta["behaviour"])[:80])
    if not isinstance(meta["slice"], dict):
        raise _fail(source, "metadata.slice", "an object", repr(meta["slice"])[:80])
    if not isinstance(meta["env_config"], dict):
        raise _fail(source, "metadata.env_config", "an object", repr(meta["env_config"]))
    try:
        env = EnvConfig.from_dict(meta["env_config"])
    except (ValueError, TypeError, AttributeError, OverflowError) as exc:  # ConfigError is a ValueError
        raise _fail(source, "metadata.env_config", "a valid EnvConfig", exc) from None

    # -- arrays: present, dtypes and shapes that agree with each other and with the env ------------
    n_rows = meta["n_transitions"]
    try:
        check_int("metadata.n_transitions", n_rows, 1)
    except ValueError:
        raise _fail(source, "metadata.n_transitions", "an integer >= 1", repr(n_rows)) from None
    dims = {"T": n_rows, "S": env.state_dim, "I": env.n_uavs}
    if not isinstance(ds.infos, dict):
        raise _fail(source, "infos", "a group of arrays", type(ds.infos).__name__)
    specs = {**MAIN_ARRAYS, **{f"infos/{k}": v for k, v in INFO_ARRAYS.items()}}
    arrays = ds.arrays()
    for path, (dtype, symbols) in specs.items():
        if path not in arrays:
            raise _fail(source, path, "an array", "missing")
        arr = arrays[path]
        if not isinstance(arr, np.ndarray):
            raise _fail(source, path, "a numpy array", type(arr).__name__)
        if arr.dtype != dtype:
            raise _fail(source, f"{path}.dtype", dtype.name, arr.dtype.name)
        shape = tuple(dims[s] for s in symbols)
        if arr.shape != shape:
            named = "[" + ", ".join(f"{s}={dims[s]}" for s in symbols) + "]"
            why = " (state_dim = 2 I + M)" if "S" in symbols else ""
            raise _fail(source, f"{path}.shape", f"{named} = {list(shape)}{why}", list(arr.shape))

    # -- checksum and finite values ----------------------------------------------------------
    _check_checksum_and_finite(arrays, meta, source)
    n_actions = env.n_actions
    if ds.actions.min() < 0 or ds.actions.max() >= n_actions:
        row, agent = np.argwhere((ds.actions < 0) | (ds.actions >= n_actions))[0]
        raise _fail(
            source,
            f"actions[{row}, {agent}]",
            f"an action in [0, {n_actions}) = [0, 5 (M + 1)), M = {env.n_devices}",
            ds.actions[row, agent],
        )
    two_i = 2 * env.n_uavs
    for path in ("observations", "next_observations"):
        obs = arrays[path]
        for part, lo, hi, cols in (
            ("position", 0, env.grid_size - 1, slice(0, two_i)),
            ("AoI", 1, env.aoi_max, slice(two_i, env.state_dim)),
        ):
            block = obs[:, cols]
            bad_mask = (block < lo) | (block > hi) | (block != np.round(block))
            if bad_mask.any():
                row, col = np.argwhere(bad_mask)[0]
                raise _fail(
                    source,
                    f"{path}[{row}, {col + cols.start}]",
                    f"an integer {part} in [{lo}, {hi}]",
                    block[row, col],
                )

    if isinstance(expected_env, PZEnvSpec):
        raise _fail(
            source, "env", f"a dataset of the PettingZoo env {expected_env.text()}", "a UAV dataset (env_config)"
        )
    if expected_env is not None:
        check_env(source, env, expected_env)


def _versions_text() -> str:
    return " or ".join(map(str, READABLE_VERSIONS))


def _check_array(source: str, path: str, arr: Any, dtype: np.dtype[Any], shape: tuple[int, ...], named: str) -> None:
    if not isinstance(arr, np.ndarray):
        raise _fail(source, path, "a numpy array", type(arr).__name__)
    if arr.dtype != dtype:
        raise _fail(source, f"{path}.dtype", dtype.name, arr.dtype.name)
    if arr.shape != shape:
        raise _fail(source, f"{path}.shape", f"{named} = {list(shape)}", list(arr.shape))


def _validate_pz(ds: OfflineDataset, source: str, expected_env: EnvConfig | PZEnvSpec | None) -> None:
    """The checks of a PettingZoo dataset (format version 2, ``metadata["env"]``)."""
    meta = ds.metadata
    for key in (*(k for k in REQUIRED_METADATA if k != "env_config"), "env"):
        if key not in meta:
            raise _fail(source, f"metadata.{key}", "present", "missing")
    if meta["format"] != FORMAT_NAME:
        raise _fail(source, "metadata.format", repr(FORMAT_NAME), repr(meta["format"]))
    if isinstance(meta["format_version"], bool) or meta["format_version"] != FORMAT_VERSION:
        raise _fail(
            source, "metadata.format_version", f"{FORMAT_VERSION} (a PettingZoo dataset)", repr(meta["format_version"])
        )
    if not isinstance(meta["behaviour"], dict) or "name" not in meta["behaviour"]:
        raise _fail(source, "metadata.behaviour", "an object with a 'name'", repr(meta["behaviour"])[:80])
    if not isinstance(meta["slice"], dict):
        raise _fail(source, "metadata.slice", "an object", repr(meta["slice"])[:80])
    try:
        spec = PZEnvSpec.from_dict(meta["env"])
    except (ValueError, TypeError, KeyError) as exc:  # EnvSpecError is a ValueError
        raise _fail(source, "metadata.env", "a valid PettingZoo env spec", exc) from None
    n_rows = meta["n_transitions"]
    try:
        check_int("metadata.n_transitions", n_rows, 1)
    except ValueError:
        raise _fail(source, "metadata.n_transitions", "an integer >= 1", repr(n_rows)) from None
    dims = {"T": n_rows, "I": spec.n_agents, "O": spec.obs_dim, "S": spec.state_dim, "A": spec.n_actions}
    if not isinstance(ds.infos, dict):
        raise _fail(source, "infos", "a group of arrays", type(ds.infos).__name__)
    specs = {
        **{k: (dtype, PZ_MAIN_SHAPES.get(k, symbols)) for k, (dtype, symbols) in MAIN_ARRAYS.items()},
        **PZ_ARRAYS,
        **{f"infos/{k}": v for k, v in PZ_INFO_ARRAYS.items()},
    }
    arrays = ds.arrays()
    for path, (dtype, symbols) in specs.items():
        if path not in arrays:
            raise _fail(source, path, "an array", "missing")
        named = "[" + ", ".join(f"{s}={dims[s]}" for s in symbols) + "]"
        _check_array(source, path, arrays[path], dtype, tuple(dims[s] for s in symbols), named)
    extra = sorted(set(arrays) - set(specs))
    if extra:
        raise _fail(source, extra[0], "no such array in a PettingZoo dataset", "present")

    _check_checksum_and_finite(arrays, meta, source)
    sizes = np.asarray(spec.action_sizes)
    if ds.actions.min() < 0 or (ds.actions >= sizes).any():
        row, agent = np.argwhere((ds.actions < 0) | (ds.actions >= sizes))[0]
        raise _fail(
            source,
            f"actions[{row}, {agent}]",
            f"an action of {spec.agents[agent]} in [0, {sizes[agent]})",
            ds.actions[row, agent],
        )
    for path in ("action_masks", "next_action_masks"):
        masks = arrays[path]
        for k, n in enumerate(spec.action_sizes):
            if n < spec.n_actions and masks[:, k, n:].any():
                row = int(np.argwhere(masks[:, k, n:].any(axis=-1))[0][0])
                raise _fail(source, f"{path}[{row}, {k}]", f"no padded action (>= {n}) allowed", "one allowed")
        none = ~masks.any(axis=-1)
        if none.any():
            row, agent = np.argwhere(none)[0]
            raise _fail(source, f"{path}[{row}, {agent}]", "at least one allowed action", "none")
    taken = np.take_along_axis(arrays["action_masks"], ds.actions[..., None], axis=-1)[..., 0]  # [T, I]
    if not taken.all():
        row, agent = np.argwhere(~taken)[0]
        raise _fail(
            source, f"actions[{row}, {agent}]", "an action its action mask allows", f"{ds.actions[row, agent]} (masked)"
        )
    for path in ("observations", "next_observations"):
        obs = arrays[path]
        for k, n in enumerate(spec.obs_sizes):
            if n < spec.obs_dim and (obs[:, k, n:] != 0).any():
                row = int(np.argwhere((obs[:, k, n:] != 0).any(axis=-1))[0][0])
                raise _fail(source, f"{path}[{row}, {k}]", f"zeros in the padding (entries >= {n})", "non-zero")

    if isinstance(expected_env, EnvConfig):
        raise _fail(source, "env", "a UAV dataset (env_config)", f"a dataset of the PettingZoo env {spec.text()}")
    if expected_env is not None:
        check_pz_env(source, spec, expected_env)


def _check_checksum_and_finite(arrays: dict[str, np.ndarray], meta: dict[str, Any], source: str) -> None:
    """The arrays' checksum must be ``metadata["sha256"]`` and every float finite (DatasetError)."""
    found = arrays_sha256(arrays)
    if meta["sha256"] != found:
        raise _fail(source, "metadata.sha256 (checksum of the arrays)", meta["sha256"], found)
    for path, arr in arrays.items():
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise _fail(source, f"{path}[{', '.join(map(str, bad))}]", "a finite number", arr[tuple(bad)])


def check_pz_env(source: str, found: PZEnvSpec, expected: PZEnvSpec) -> None:
    """Raise :class:`DatasetError` (one line naming both envs) unless the dataset's env ``found`` is
    ``expected``: the same import path, kwargs and package version, then the same agents and sizes."""
    if (found.ref, found.package, found.package_version) != (expected.ref, expected.package, expected.package_version):
        raise DatasetError(
            " ".join(
                f"{printable(source, 4096)}: env: the dataset is of {printable(found.text(), 400)}, "
                f"expected {printable(expected.text(), 400)}; allowed: a dataset collected in the expected env "
                "and package version".split()
            )
        )
    got, want = found.to_dict(), expected.to_dict()
    for key in want:
        if want[key] != got.get(key):
            raise _fail(source, f"env.{key}", json.dumps(want[key])[:120], json.dumps(got.get(key))[:120])


def check_env(source: str, found: EnvConfig, expected: EnvConfig) -> None:
    """Raise :class:`DatasetError` naming the first field where the dataset's env differs."""
    structural = (("n_uavs", "n_uavs"), ("n_devices", "n_devices"), ("state_dim", "state_dim"))
    for name, attr in structural:
        if getattr(found, attr) != getattr(expected, attr):
            raise _fail(source, f"env_config.{name}", getattr(expected, attr), getattr(found, attr))
    want, got = expected.to_dict(), found.to_dict()
    for key in want:
        if want[key] != got.get(key):
            raise _fail(source, f"env_config.{key}", json.dumps(want[key])[:120], json.dumps(got.get(key))[:120])


# ---------------------------------------------------------------------------------------- file I/O
def save_dataset(dataset: OfflineDataset, path: str | os.PathLike[str]) -> Path:
    """Write ``dataset`` to an HDF5 file atomically and return its path.

    The checksum ``metadata["sha256"]`` is (re)computed and the dataset validated first (a
    :class:`DatasetError` names the problem). The file is written through
    :func:`riskmarl.io.atomic_path`: to a temporary name in the target folder, flushed to disk and
    renamed over ``path``. A full disk raises :class:`~riskmarl.errors.StorageError` (one line) and
    leaves an existing file at ``path`` as it was.
    """
    path = Path(path)
    dataset.metadata["sha256"] = arrays_sha256(dataset.arrays())
    dataset.metadata.setdefault("n_transitions", dataset.n_transitions)
    validate_dataset(dataset, str(path))
    text = _metadata_json(dataset.metadata)
    with atomic_path(path, durable=True) as tmp:
        _write_hdf5(tmp, dataset, text)
    return path


def _write_hdf5(tmp: Path, dataset: OfflineDataset, text: str) -> None:
    # libver v108: v2 object headers, whose metadata HDF5 protects with checksums.
    with h5py.File(tmp, "w", libver=("v108", "latest")) as f:
        f.attrs["format"] = np.bytes_(FORMAT_NAME)
        f.attrs["metadata"] = np.bytes_(text.encode())
        f.attrs["metadata_sha256"] = np.bytes_(hashlib.sha256(text.encode()).hexdigest().encode())
        # No timestamps anywhere, so that the same data gives the same file bytes.
        gcpl = h5py.h5p.create(h5py.h5p.GROUP_CREATE)
        gcpl.set_obj_track_times(False)
        h5py.h5g.create(f.id, b"infos", gcpl=gcpl)
        for name, arr in dataset.arrays().items():
            f.create_dataset(name, data=np.ascontiguousarray(arr), track_times=False)


def load_dataset(path: str | os.PathLike[str], expected_env: EnvConfig | PZEnvSpec | None = None) -> OfflineDataset:
    """Read and validate a dataset file.

    Checks: the format name and version, the required arrays and metadata, dtypes and shapes that
    agree with each other and with the stored env config (``state_dim = 2 I + M``, actions in
    ``[0, 5 (M + 1))``), no NaN or inf, positions and AoI in range, both checksums, and, with
    ``expected_env``, that the dataset was collected in that environment (every field equal).
    PettingZoo datasets (``metadata["env"]``) have their own checks: per-agent shapes against the
    stored :class:`~riskmarl.envs.pz.PZEnvSpec`, actions within each agent's space and allowed by
    its mask, no padded action allowed, zeros in the observations' padding; with an expected
    :class:`~riskmarl.envs.pz.PZEnvSpec`, the same env (:func:`check_pz_env`). A dataset of one kind
    checked against an env of the other is refused.
    Arrays must be stored in the file: external storage, virtual datasets and links (soft or to
    other files) are refused before any data is read. Any failure, including unreadable or
    truncated files, raises :class:`DatasetError` with one line ``FILE: FIELD: expected ..., found ...``.

    ``path`` may also be the name of a registered dataset (``NAMESPACE/NAME-vN``, see
    :mod:`riskmarl.data.registry`): an existing path wins, else the name's file is read.
    """
    given = os.fspath(path)
    path = resolve_dataset(given)
    source = given if path == Path(given) else str(path)
    if not path.is_file():
        raise _fail(source, "file", "an existing dataset file", "no such file")
    try:
        with h5py.File(path, "r") as f:
            metadata = _read_metadata(f, source)
            arrays: dict[str, np.ndarray] = {}
            _check_link(f, "infos", source)
            pz = "env" in metadata and "env_config" not in metadata
            names = (
                [*MAIN_ARRAYS, *PZ_ARRAYS, *(f"infos/{k}" for k in PZ_INFO_ARRAYS)]
                if pz
                else [*MAIN_ARRAYS, *(f"infos/{k}" for k in INFO_ARRAYS)]
            )
            for name in names:
                _check_link(f, name, source)
                if name not in f:
                    raise _fail(source, name, "an array", "missing")
                node = f[name]
                if not isinstance(node, h5py.Dataset):
                    raise _fail(source, name, "an array", type(node).__name__)
                _check_stored_inside(node, name, source)
                arrays[name] = np.asarray(node[()])
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise _fail(source, "file", "a readable riskmarl HDF5 dataset", f"{type(exc).__name__}: {exc}") from None
    ds = OfflineDataset(
        observations=arrays["observations"],
        actions=arrays["actions"],
        rewards=arrays["rewards"],
        next_observations=arrays["next_observations"],
        terminals=arrays["terminals"],
        truncations=arrays["truncations"],
        infos={k: arrays[f"infos/{k}"] for k in (PZ_INFO_ARRAYS if pz else INFO_ARRAYS)},
        metadata=metadata,
        **{k: arrays[k] for k in PZ_ARRAYS if pz},
    )
    validate_dataset(ds, source, expected_env)
    return ds


_INSIDE = "an array stored in the file"


def _check_link(f: h5py.File, name: str, source: str) -> None:
    """``name`` (if present) must be a hard link: soft links and links to other files are refused."""
    link = f.get(name, default=None, getlink=True)
    if link is None or isinstance(link, h5py.HardLink):
        return
    if isinstance(link, h5py.ExternalLink):
        found = f"an external link to {link.path!r} in the file {link.filename!r}"
    else:
        found = f"a {type(link).__name__} to {getattr(link, 'path', '?')!r}"
    what = "a group stored in the file" if name == "infos" else _INSIDE
    raise _fail(source, name, what, f"{found} (links are refused)")


def _check_stored_inside(node: h5py.Dataset, name: str, source: str) -> None:
    """Refuse arrays whose data HDF5 would read from other files (before reading any)."""
    if node.is_virtual:
        files = sorted({str(vs.file_name) for vs in node.virtual_sources()})
        found = f"a virtual dataset (its data would come from {', '.join(files)}; refused)"
        raise _fail(source, name, _INSIDE, found)
    if node.external is not None:
        files = sorted({str(entry[0]) for entry in node.external})
        found = f"external storage (its data would be read from {', '.join(files)}; refused)"
        raise _fail(source, name, _INSIDE, found)


def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not allowed in strict JSON")


def _read_metadata(f: h5py.File, source: str) -> dict[str, Any]:
    fmt = f.attrs.get("format")
    fmt_text = fmt.decode(errors="replace") if isinstance(fmt, bytes) else fmt
    if fmt_text != FORMAT_NAME:
        raise _fail(source, "format", repr(FORMAT_NAME), repr(fmt_text))
    raw = f.attrs.get("metadata")
    if raw is None:
        raise _fail(source, "metadata", "a JSON attribute", "missing")
    data = raw if isinstance(raw, bytes) else str(raw).encode()
    stored = f.attrs.get("metadata_sha256")
    found_sha = hashlib.sha256(data).hexdigest()
    stored_text = stored.decode(errors="replace") if isinstance(stored, bytes) else stored
    if stored_text != found_sha:
        raise _fail(source, "metadata_sha256 (checksum of the metadata)", stored_text, found_sha)
    try:  # the writer never writes NaN or Infinity (allow_nan=False)
        metadata = json.loads(data.decode(), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        raise _fail(source, "metadata", "valid JSON", exc) from None
    if not isinstance(metadata, dict):
        raise _fail(source, "metadata", "a JSON object", type(metadata).__name__)
    return metadata


__all__ = [
    "CANONICAL_ORDER",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "INFO_ARRAYS",
    "MAIN_ARRAYS",
    "PZ_ARRAYS",
    "PZ_INFO_ARRAYS",
    "READABLE_VERSIONS",
    "REQUIRED_METADATA",
    "OfflineDataset",
    "arrays_sha256",
    "check_env",
    "check_pz_env",
    "load_dataset",
    "save_dataset",
    "validate_dataset",
]
