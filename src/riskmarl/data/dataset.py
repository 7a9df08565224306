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

import contextlib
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
from riskmarl.data.schema import (
    CANONICAL_ORDER,
    FORMAT_NAME,
    FORMAT_VERSION,
    INFO_ARRAYS,
    KINDS,
    MAIN_ARRAYS,
    PZ_ARRAYS,
    PZ_INFO_ARRAYS,
    READABLE_VERSIONS,
    REQUIRED_METADATA,
    DatasetKind,
    _fail,
    arrays_sha256,
    check_env,
    check_pz_env,
    dataset_kind,
    validate_dataset,
)
from riskmarl.envs import EnvConfig
from riskmarl.envs.pz import PZEnvSpec
from riskmarl.errors import DatasetError
from riskmarl.io import atomic_path
from riskmarl.text import TEXT_LIMIT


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
        return dataset_kind(self.metadata) is KINDS["pettingzoo"]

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

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> OfflineDataset:
        """A dataset of ``arrays`` keyed by their paths in the file (``infos/NAME`` for the infos)."""
        infos = {path.removeprefix("infos/"): arr for path, arr in arrays.items() if path.startswith("infos/")}
        main = {path: arr for path, arr in arrays.items() if not path.startswith("infos/")}
        return cls(**main, infos=infos, metadata=metadata)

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


def _metadata_json(metadata: dict[str, Any]) -> str:
    return json.dumps(metadata, sort_keys=True, separators=(",", ":"), allow_nan=False)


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
    path, source = _located(path)
    try:
        with h5py.File(path, "r") as f:
            metadata = _read_metadata(f, source)
            arrays: dict[str, np.ndarray] = {}
            _check_link(f, "infos", source)
            kind = dataset_kind(metadata)
            names = list(kind.arrays)
            dims = _declared_dims(kind, metadata)
            nodes: dict[str, h5py.Dataset] = {}
            for name in names:  # every array's declaration checked before any array is read
                _check_link(f, name, source)
                if name not in f:
                    raise _fail(source, name, "an array", "missing")
                node = f[name]
                if not isinstance(node, h5py.Dataset):
                    raise _fail(source, name, "an array", type(node).__name__)
                _check_stored_inside(node, name, source)
                _check_declared(node, name, kind, dims, source)
                nodes[name] = node
            for name, node in nodes.items():
                arrays[name] = np.asarray(node[()])
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise _fail(source, "file", "a readable riskmarl HDF5 dataset", f"{type(exc).__name__}: {exc}") from None
    ds = OfflineDataset.from_arrays(arrays, metadata)
    validate_dataset(ds, source, expected_env)
    return ds


def dataset_env_spec(path: str | os.PathLike[str]) -> PZEnvSpec | None:
    """The PettingZoo env a dataset file names (None: a UAV dataset), from its metadata alone: no
    array is read and nothing is imported (what a command checks before it trusts the env)."""
    metadata, source = _metadata_of(path)
    if dataset_kind(metadata) is not KINDS["pettingzoo"]:
        return None
    try:
        return PZEnvSpec.from_dict(metadata["env"])
    except (ValueError, KeyError, TypeError) as exc:  # EnvSpecError is a ValueError
        raise _fail(source, "metadata.env", "a valid PettingZoo env spec", exc) from None


def is_riskmarl_dataset(path: str | os.PathLike[str]) -> bool:
    """Whether the file ``path`` is a riskmarl dataset (an HDF5 file with riskmarl's format tag), the
    check made before a command replaces it; nothing else of the file is read."""
    try:
        if not Path(path).is_file() or not h5py.is_hdf5(path):
            return False
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format")
    except (OSError, ValueError, RuntimeError, TypeError, KeyError):
        return False
    return (fmt.decode(errors="replace") if isinstance(fmt, bytes) else fmt) == FORMAT_NAME


def dataset_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A dataset file's metadata, its checksum checked, without reading any array."""
    return _metadata_of(path)[0]


def _located(path: str | os.PathLike[str]) -> tuple[Path, str]:
    """``(file, source)``: the dataset file of a path or registered name (an existing path wins),
    and how errors name it; a missing file is one line."""
    given = os.fspath(path)
    found = resolve_dataset(given)
    source = given if found == Path(given) else str(found)
    if not found.is_file():
        raise _fail(source, "file", "an existing dataset file", "no such file")
    return found, source


def _metadata_of(path: str | os.PathLike[str]) -> tuple[dict[str, Any], str]:
    path, source = _located(path)
    try:
        with h5py.File(path, "r") as f:
            metadata = _read_metadata(f, source)
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise _fail(source, "file", "a readable riskmarl HDF5 dataset", f"{type(exc).__name__}: {exc}") from None
    return metadata, source


_INSIDE = "an array stored in the file"

#: The most a compressed array may expand, raw bytes per stored byte (riskmarl writes none; gzip
#: reaches about 1000 on constant data).
MAX_COMPRESSION_RATIO = 1024


def _declared_dims(kind: DatasetKind, metadata: dict[str, Any]) -> dict[str, int]:
    """The sizes the metadata declares (``T`` rows and the env's symbols), as far as it is valid."""
    dims: dict[str, int] = {}
    rows = metadata.get("n_transitions")
    if isinstance(rows, int) and not isinstance(rows, bool) and rows >= 1:
        dims["T"] = rows
    with contextlib.suppress(ValueError, TypeError, KeyError, AttributeError, OverflowError, RecursionError):
        dims.update(kind.parse_env(metadata[kind.env_key])[1])  # a bad env: validate_dataset names it
    return dims


def _check_declared(node: h5py.Dataset, name: str, kind: DatasetKind, dims: dict[str, int], source: str) -> None:
    """Before an array is read: its dtype and declared shape must be what the metadata says, and
    the file must really store its bytes (``n = prod(shape) * itemsize``; at least ``n`` bytes
    stored, ``n / MAX_COMPRESSION_RATIO`` when compressed), so that a small file declaring a huge
    array is refused instead of allocated."""
    dtype, symbols = kind.arrays[name]
    if node.dtype != dtype:
        raise _fail(source, f"{name}.dtype", dtype.name, node.dtype.name)
    if all(s in dims for s in symbols):
        shape = tuple(dims[s] for s in symbols)
        if tuple(node.shape) != shape:
            named = "[" + ", ".join(f"{s}={dims[s]}" for s in symbols) + "]"
            why = "".join(note for symbol, note in kind.shape_notes.items() if symbol in symbols)
            raise _fail(source, f"{name}.shape", f"{named} = {list(shape)}{why}", list(node.shape))
    declared = int(np.prod(node.shape, dtype=np.float64) * node.dtype.itemsize) if node.shape else node.dtype.itemsize
    stored = int(node.id.get_storage_size())
    filtered = node.id.get_create_plist().get_nfilters() > 0
    needed = -(-declared // MAX_COMPRESSION_RATIO) if filtered else declared
    if stored < needed:
        raise _fail(
            source,
            name,
            f"{list(node.shape)} {dtype.name} stored in the file ({declared:,} bytes)",
            f"{stored:,} bytes stored (a file of {os.path.getsize(node.file.filename):,} bytes)",
        )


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
    "KINDS",
    "MAIN_ARRAYS",
    "PZ_ARRAYS",
    "PZ_INFO_ARRAYS",
    "READABLE_VERSIONS",
    "REQUIRED_METADATA",
    "TEXT_LIMIT",
    "DatasetKind",
    "OfflineDataset",
    "arrays_sha256",
    "check_env",
    "check_pz_env",
    "dataset_env_spec",
    "dataset_kind",
    "dataset_metadata",
    "is_riskmarl_dataset",
    "load_dataset",
    "save_dataset",
    "validate_dataset",
]
