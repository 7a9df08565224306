"""The dataset format as data: the arrays of each kind of dataset, its checksum, and the one validator.

:data:`KINDS` holds what differs between the UAV datasets (``metadata["env_config"]``) and the
PettingZoo datasets (``metadata["env"]``): their metadata keys, readable versions, arrays with
dtypes and symbolic shapes, the env's parser, value checks and env comparison
(:class:`DatasetKind`). :func:`validate_dataset` is written once and reads the kind's entry, so
every refusal (one line ``SOURCE: FIELD: expected ..., found ...``, a
:class:`~riskmarl.errors.DatasetError`) has one implementation. :mod:`riskmarl.data.dataset`
re-exports all of it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from riskmarl.envs import EnvConfig
from riskmarl.envs.pz import PZEnvSpec
from riskmarl.errors import DatasetError
from riskmarl.text import printable
from riskmarl.validation import check_int

if TYPE_CHECKING:
    from riskmarl.data.dataset import OfflineDataset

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


# ---------------------------------------------------------------------------------------- validation
def _fail(source: str, field_name: str, expected: object, found: object) -> DatasetError:
    """One line; what came from the file (``found``) is escaped and cut (:func:`printable`)."""
    text = f"{printable(source, 4096)}: {field_name}: expected {printable(expected)}, found {printable(found)}"
    return DatasetError(" ".join(text.split()))


ArraySpecs = dict[str, tuple[np.dtype[Any], tuple[str, ...]]]


@dataclass(frozen=True)
class DatasetKind:
    """What one kind of dataset holds, as data (:data:`KINDS`), read by :func:`validate_dataset`.

    The checks are written once: metadata keys (``required``, in order), format, ``versions``
    (refused as ``versions_text``), behaviour and slice, the env (``parse_env``: ``metadata[env_key]
    -> (env, {symbol: size})``), every array of ``arrays`` (path -> dtype and symbolic shape; a
    shape refusal adds ``shape_notes[symbol]``), no other array, checksum and finite floats; then
    the kind's value ranges (``check_values(dataset, arrays, env, source)``) and, with an expected
    env, ``check_same_env(source, found, expected)``; ``describe(env)`` names a dataset of the kind
    when the expected env is of the other kind. ``info_names``: the ``infos`` group.
    """

    name: str
    env_key: str
    required: tuple[str, ...]
    versions: tuple[int, ...]
    versions_text: str
    arrays: ArraySpecs
    info_names: tuple[str, ...]
    shape_notes: dict[str, str]
    parse_env: Callable[[Any], tuple[Any, dict[str, int]]]
    check_values: Callable[[OfflineDataset, dict[str, np.ndarray], Any, str], None]
    check_same_env: Callable[[str, Any, Any], None]
    describe: Callable[[Any], str]

    def matches(self, env: object) -> bool:
        """Whether ``env`` (an EnvConfig or a PZEnvSpec) is of this kind."""
        return isinstance(env, PZEnvSpec) == (self.env_key == "env")


def _uav_env(stored: Any) -> tuple[EnvConfig, dict[str, int]]:
    env = EnvConfig.from_dict(stored)
    return env, {"S": env.state_dim, "I": env.n_uavs}


def _pz_env(stored: Any) -> tuple[PZEnvSpec, dict[str, int]]:
    spec = PZEnvSpec.from_dict(stored)
    return spec, {"I": spec.n_agents, "O": spec.obs_dim, "S": spec.state_dim, "A": spec.n_actions}


def _first_bad(bad: Any) -> tuple[int, ...]:
    return tuple(int(x) for x in np.argwhere(bad)[0])


def _uav_values(ds: OfflineDataset, arrays: dict[str, np.ndarray], env: EnvConfig, source: str) -> None:
    """Actions in ``[0, 5 (M + 1))``; positions integers in the grid, AoI integers in ``[1, A_max]``."""
    n_actions = env.n_actions
    if ds.actions.min() < 0 or ds.actions.max() >= n_actions:
        row, agent = _first_bad((ds.actions < 0) | (ds.actions >= n_actions))
        raise _fail(
            source,
            f"actions[{row}, {agent}]",
            f"an action in [0, {n_actions}) = [0, 5 (M + 1)), M = {env.n_devices}",
            ds.actions[row, agent],
        )
    two_i = 2 * env.n_uavs
    for path in ("observations", "next_observations"):
        for part, lo, hi, cols in (
            ("position", 0, env.grid_size - 1, slice(0, two_i)),
            ("AoI", 1, env.aoi_max, slice(two_i, env.state_dim)),
        ):
            block = arrays[path][:, cols]
            bad_mask = (block < lo) | (block > hi) | (block != np.round(block))
            if bad_mask.any():
                row, col = _first_bad(bad_mask)
                where = f"{path}[{row}, {col + cols.start}]"
                raise _fail(source, where, f"an integer {part} in [{lo}, {hi}]", block[row, col])


def _pz_values(ds: OfflineDataset, arrays: dict[str, np.ndarray], spec: PZEnvSpec, source: str) -> None:
    """Actions within each agent's space and allowed by its mask; no padded action allowed, at
    least one allowed; zeros in the observations' padding."""
    sizes = np.asarray(spec.action_sizes)
    if ds.actions.min() < 0 or (ds.actions >= sizes).any():
        row, agent = _first_bad((ds.actions < 0) | (ds.actions >= sizes))
        what = f"an action of {spec.agents[agent]} in [0, {sizes[agent]})"
        raise _fail(source, f"actions[{row}, {agent}]", what, ds.actions[row, agent])
    for path in ("action_masks", "next_action_masks"):
        masks = arrays[path]
        for k, n in enumerate(spec.action_sizes):
            if n < spec.n_actions and masks[:, k, n:].any():
                row = _first_bad(masks[:, k, n:].any(axis=-1))[0]
                raise _fail(source, f"{path}[{row}, {k}]", f"no padded action (>= {n}) allowed", "one allowed")
        none = ~masks.any(axis=-1)
        if none.any():
            row, agent = _first_bad(none)
            raise _fail(source, f"{path}[{row}, {agent}]", "at least one allowed action", "none")
    taken = np.take_along_axis(arrays["action_masks"], ds.actions[..., None], axis=-1)[..., 0]  # [T, I]
    if not taken.all():
        row, agent = _first_bad(~taken)
        found = f"{ds.actions[row, agent]} (masked)"
        raise _fail(source, f"actions[{row}, {agent}]", "an action its action mask allows", found)
    for path in ("observations", "next_observations"):
        obs = arrays[path]
        for k, n in enumerate(spec.obs_sizes):
            if n < spec.obs_dim and (obs[:, k, n:] != 0).any():
                row = _first_bad((obs[:, k, n:] != 0).any(axis=-1))[0]
                raise _fail(source, f"{path}[{row}, {k}]", f"zeros in the padding (entries >= {n})", "non-zero")


def _infos(specs: ArraySpecs) -> ArraySpecs:
    return {f"infos/{k}": v for k, v in specs.items()}


#: The dataset kinds: the UAV grid world (``env_config``) and PettingZoo envs (``env``).
KINDS: dict[str, DatasetKind] = {
    "uav": DatasetKind(
        name="UAV",
        env_key="env_config",
        required=REQUIRED_METADATA,
        versions=READABLE_VERSIONS,
        versions_text=" or ".join(map(str, READABLE_VERSIONS)),
        arrays={**MAIN_ARRAYS, **_infos(INFO_ARRAYS)},
        info_names=tuple(INFO_ARRAYS),
        shape_notes={"S": " (state_dim = 2 I + M)"},
        parse_env=_uav_env,
        check_values=_uav_values,
        check_same_env=lambda source, found, expected: check_env(source, found, expected),
        describe=lambda env: "a UAV dataset (env_config)",
    ),
    "pettingzoo": DatasetKind(
        name="PettingZoo",
        env_key="env",
        required=(*(k for k in REQUIRED_METADATA if k != "env_config"), "env"),
        versions=(FORMAT_VERSION,),
        versions_text=f"{FORMAT_VERSION} (a PettingZoo dataset)",
        arrays={
            **{k: (dtype, PZ_MAIN_SHAPES.get(k, symbols)) for k, (dtype, symbols) in MAIN_ARRAYS.items()},
            **PZ_ARRAYS,
            **_infos(PZ_INFO_ARRAYS),
        },
        info_names=tuple(PZ_INFO_ARRAYS),
        shape_notes={},
        parse_env=_pz_env,
        check_values=_pz_values,
        check_same_env=lambda source, found, expected: check_pz_env(source, found, expected),
        describe=lambda spec: f"a dataset of the PettingZoo env {spec.text()}",
    ),
}


def dataset_kind(metadata: Any) -> DatasetKind:
    """The kind of a dataset's metadata: PettingZoo when it has ``env`` and no ``env_config``."""
    pz = isinstance(metadata, dict) and "env" in metadata and "env_config" not in metadata
    return KINDS["pettingzoo" if pz else "uav"]


def validate_dataset(
    ds: OfflineDataset, source: str = "<dataset>", expected_env: EnvConfig | PZEnvSpec | None = None
) -> None:
    """All checks of :func:`load_dataset`, on a dataset in memory (see :meth:`OfflineDataset.validate`);
    what differs between the kinds is read from :data:`KINDS`."""
    meta = ds.metadata
    if not isinstance(meta, dict):
        raise _fail(source, "metadata", "a JSON object", type(meta).__name__)
    kind = dataset_kind(meta)
    # -- metadata --------------------------------------------------------------------------------
    for key in kind.required:
        if key not in meta:
            raise _fail(source, f"metadata.{key}", "present", "missing")
    if meta["format"] != FORMAT_NAME:
        raise _fail(source, "metadata.format", repr(FORMAT_NAME), repr(meta["format"]))
    if isinstance(meta["format_version"], bool) or meta["format_version"] not in kind.versions:
        raise _fail(source, "metadata.format_version", kind.versions_text, repr(meta["format_version"]))
    if not isinstance(meta["behaviour"], dict) or "name" not in meta["behaviour"]:
        raise _fail(source, "metadata.behaviour", "an object with a 'name'", repr(meta["behaviour"])[:80])
    if not isinstance(meta["slice"], dict):
        raise _fail(source, "metadata.slice", "an object", repr(meta["slice"])[:80])
    field_name = f"metadata.{kind.env_key}"
    if not isinstance(meta[kind.env_key], dict):
        raise _fail(source, field_name, "an object", repr(meta[kind.env_key]))
    try:
        env, env_dims = kind.parse_env(meta[kind.env_key])
    except (ValueError, TypeError, KeyError, AttributeError, OverflowError) as exc:  # Config/EnvSpecError: ValueError
        valid = "a valid EnvConfig" if kind.env_key == "env_config" else "a valid PettingZoo env spec"
        raise _fail(source, field_name, valid, exc) from None

    # -- arrays: present, dtypes and shapes that agree with each other and with the env ------------
    n_rows = meta["n_transitions"]
    try:
        check_int("metadata.n_transitions", n_rows, 1)
    except ValueError:
        raise _fail(source, "metadata.n_transitions", "an integer >= 1", repr(n_rows)) from None
    dims = {"T": n_rows, **env_dims}
    if not isinstance(ds.infos, dict):
        raise _fail(source, "infos", "a group of arrays", type(ds.infos).__name__)
    arrays = ds.arrays()
    for path, (dtype, symbols) in kind.arrays.items():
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
            why = "".join(note for symbol, note in kind.shape_notes.items() if symbol in symbols)
            raise _fail(source, f"{path}.shape", f"{named} = {list(shape)}{why}", list(arr.shape))
    extra = sorted(set(arrays) - set(kind.arrays))
    if extra:
        raise _fail(source, extra[0], f"no such array in a {kind.name} dataset", "present")

    # -- checksum, finite values, the kind's value ranges, the expected env -------------------------
    _check_checksum_and_finite(arrays, meta, source)
    kind.check_values(ds, arrays, env, source)
    if expected_env is not None:
        if not kind.matches(expected_env):
            expected_kind = next(k for k in KINDS.values() if k.matches(expected_env))
            raise _fail(source, "env", expected_kind.describe(expected_env), kind.describe(env))
        kind.check_same_env(source, env, expected_env)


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
