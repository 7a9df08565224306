"""Named datasets: a local registry of dataset files, and the listing of a sweep's dataset cache.

A dataset can be stored under a name in the style of Minari, ``NAMESPACE/NAME-vN`` (e.g.
``paper-3uav/online-dqn-6pct-v0``), instead of at a path of one's choosing. The registry is a folder
(:func:`dataset_root`): ``$RISKMARL_DATASETS`` when that environment variable is set and not empty,
else ``~/.riskmarl/datasets``. A name is a folder in it::

    ROOT/paper-3uav/online-dqn-6pct-v0/dataset.h5          the dataset (riskmarl.data format)
    ROOT/paper-3uav/online-dqn-6pct-v0/dataset.policy.pt   its behaviour policy (online-dqn, replay)

Name syntax (:data:`NAME_RE`): one or more namespace parts and the dataset's name, separated by
``/``, then ``-v`` and a version number (``0`` or a number without leading zeros). Each part is
lowercase letters, digits, ``.``, ``_`` and ``-``, starting with a letter or a digit (so no part is
``.`` or ``..``, and names mean the same on case-insensitive file systems).

:func:`resolve_dataset` turns what a user typed where a dataset file is expected into a path: an
existing path wins; otherwise a registered name (a name without ``-vN`` means its highest
registered version); otherwise a :class:`~riskmarl.errors.DatasetError` that names the registry
and lists the close registered names. :func:`riskmarl.data.load_dataset` calls it, so every command
that reads a dataset file accepts a name too.

:func:`cache_folder` finds the content-addressed dataset cache of a sweep; the listings of the
registry and of a cache, which read the datasets, are :mod:`riskmarl.data.catalog` (above
:mod:`riskmarl.data.dataset`, which this module stays below).
"""

from __future__ import annotations

import difflib
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from riskmarl.errors import ConfigError, DatasetError
from riskmarl.io import is_temporary
from riskmarl.text import printable

#: The environment variable that sets the registry folder.
ROOT_ENV = "RISKMARL_DATASETS"
#: The registry folder when :data:`ROOT_ENV` is not set.
DEFAULT_ROOT = Path("~/.riskmarl/datasets")
#: The file names of a registered dataset and of its behaviour policy, in the name's folder.
DATASET_FILE = "dataset.h5"
POLICY_FILE = "dataset.policy.pt"
#: The record a sweep's cache writes beside each of its datasets.
CACHE_RECORD = "key.json"

_PART = r"[a-z0-9][a-z0-9._-]*"
#: ``NAMESPACE/NAME-vN`` (the namespace may have several parts: ``a/b/name-v0``).
NAME_RE = re.compile(rf"^(?P<namespace>{_PART}(?:/{_PART})*)/(?P<dataset>{_PART})-v(?P<version>0|[1-9][0-9]*)$")
#: A name without its version (``NAMESPACE/NAME``): the highest registered version.
UNVERSIONED_RE = re.compile(rf"^(?P<namespace>{_PART}(?:/{_PART})*)/(?P<dataset>{_PART})$")
#: Longest name accepted (each part is a folder name).
MAX_NAME_LENGTH = 200
NAME_SYNTAX = (
    "NAMESPACE/NAME-vN, e.g. paper-3uav/online-dqn-6pct-v0 (lowercase letters, digits, '.', '_', '-'; "
    "each part starting with a letter or a digit; N a version number)"
)


@dataclass(frozen=True)
class DatasetName:
    """A parsed dataset name ``namespace/dataset-vN``."""

    namespace: str
    dataset: str
    version: int

    def __str__(self) -> str:
        return f"{self.namespace}/{self.dataset}-v{self.version}"


def parse_name(text: str, field: str = "name") -> DatasetName:
    """``text`` as a :class:`DatasetName`; a :class:`ConfigError` naming ``field`` if it is not one."""
    match = NAME_RE.match(text) if isinstance(text, str) and len(text) <= MAX_NAME_LENGTH else None
    if match is None:
        shown = printable(repr(text) if isinstance(text, str) else text)
        long = (
            f" (longer than {MAX_NAME_LENGTH} characters)"
            if isinstance(text, str) and len(text) > MAX_NAME_LENGTH
            else ""
        )
        raise ConfigError(f"{field}: {shown} is not a dataset name{long}; allowed: {NAME_SYNTAX}")
    return DatasetName(match["namespace"], match["dataset"], int(match["version"]))


def is_name(text: str) -> bool:
    """Whether ``text`` has the syntax of a dataset name (with or without ``-vN``)."""
    return len(text) <= MAX_NAME_LENGTH and (NAME_RE.match(text) or UNVERSIONED_RE.match(text)) is not None


def dataset_root() -> Path:
    """The registry folder: ``$RISKMARL_DATASETS`` if set and not empty, else ``~/.riskmarl/datasets``
    (``~`` expanded; the folder need not exist)."""
    value = os.environ.get(ROOT_ENV, "")
    return Path(value).expanduser() if value else DEFAULT_ROOT.expanduser()


def registered_path(name: str | DatasetName, root: str | os.PathLike[str] | None = None) -> Path:
    """Where the dataset called ``name`` is (or would be) stored: ``ROOT/NAMESPACE/NAME-vN/dataset.h5``."""
    parsed = name if isinstance(name, DatasetName) else parse_name(name)
    base = Path(root) if root is not None else dataset_root()
    return base.joinpath(*parsed.namespace.split("/"), f"{parsed.dataset}-v{parsed.version}", DATASET_FILE)


def registered_names(root: str | os.PathLike[str] | None = None) -> list[str]:
    """The names registered in ``root`` (default :func:`dataset_root`), sorted: every folder under
    it whose path is a name and which holds ``dataset.h5``. Temporaries are skipped."""
    base = Path(root) if root is not None else dataset_root()
    if not base.is_dir():
        return []
    names: list[str] = []
    for folder, subfolders, files in os.walk(base):
        subfolders[:] = sorted(d for d in subfolders if not is_temporary(d) and not d.startswith("."))
        if DATASET_FILE not in files:
            continue
        rel = Path(folder).relative_to(base).as_posix()
        if NAME_RE.match(rel) is not None:
            names.append(rel)
    return sorted(names, key=_sort_key)


def _sort_key(name: str) -> tuple[str, int]:
    parsed = parse_name(name)
    return (f"{parsed.namespace}/{parsed.dataset}", parsed.version)


def _latest(text: str, names: list[str]) -> str | None:
    """The highest registered version of the unversioned name ``text``."""
    versions = [n for n in names if n.rsplit("-v", 1)[0] == text]
    return max(versions, key=_sort_key) if versions else None


def lookup(text: str, root: str | os.PathLike[str] | None = None) -> str | None:
    """The registered name ``text`` stands for (itself, or for ``NAMESPACE/NAME`` its highest
    registered version), or None."""
    if not is_name(text):
        return None
    if NAME_RE.match(text) is not None and registered_path(text, root).is_file():
        return text
    if UNVERSIONED_RE.match(text) is not None and NAME_RE.match(text) is None:
        return _latest(text, registered_names(root))
    return None


def resolve_dataset(text: str | os.PathLike[str], root: str | os.PathLike[str] | None = None) -> Path:
    """The dataset file that ``text`` means: an existing path (as given) wins; otherwise the file of a
    registered name (``NAMESPACE/NAME-vN``; ``NAMESPACE/NAME`` for its highest version) in ``root``
    (default :func:`dataset_root`). Neither raises :class:`DatasetError` (one line) naming the
    registry and the close registered names."""
    given = os.fspath(text)
    path = Path(given)
    if path.exists() or path.is_symlink():
        return path
    name = lookup(given, root)
    if name is not None:
        return registered_path(name, root)
    base = Path(root) if root is not None else dataset_root()
    names = registered_names(base)
    close = difflib.get_close_matches(given, names, n=3, cutoff=0.6)
    hint = f"; close names: {', '.join(close)}" if close else ""
    where = f"no dataset of that name in {printable(base, 4096)} (see `riskmarl dataset list`)"
    raise DatasetError(
        f"{printable(given, 4096)}: file: expected an existing dataset file or a registered dataset name, "
        f"found no such file and {where}{hint}"
    )


def dataset_source(text: str | os.PathLike[str], root: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """What a run records of its dataset: ``{"given": text, "name": the registered name or None,
    "path": the resolved absolute path or None}`` (None where ``text`` resolves to nothing, e.g. a
    label of a dataset passed in memory); never raises."""
    given = os.fspath(text)
    try:
        path = resolve_dataset(given, root)
    except DatasetError:
        return {"given": given, "name": None, "path": None}
    name = None if Path(given).exists() else lookup(given, root)
    return {"given": given, "name": name, "path": str(path.absolute())}


def cache_folder(folder: str | os.PathLike[str]) -> Path:
    """The dataset cache of ``folder``: ``folder/datasets`` for a sweep or reproduce output folder,
    or ``folder`` itself when it holds cache entries (``<hash>/key.json``). Else :class:`ConfigError`."""
    base = Path(folder)
    if not base.is_dir():
        raise ConfigError(
            f"--cache: {base} is not a folder; allowed: a sweep or reproduce output folder, or its datasets/"
        )
    if (base / "datasets").is_dir():
        return base / "datasets"
    if any((entry / CACHE_RECORD).is_file() for entry in base.iterdir() if entry.is_dir()):
        return base
    raise ConfigError(
        f"--cache: {base} holds no dataset cache (no datasets/ folder, no <hash>/{CACHE_RECORD}); "
        "allowed: a sweep or reproduce output folder, or its datasets/ folder"
    )


def flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """A JSON value as ``{"a.b": leaf}``: nested objects joined by dots, everything else a leaf."""
    if isinstance(value, dict) and value:
        out: dict[str, Any] = {}
        for key, item in value.items():
            out.update(flatten(item, f"{prefix}{key}."))
        return out
    return {prefix[:-1] if prefix else "value": value}


__all__ = [
    "CACHE_RECORD",
    "DATASET_FILE",
    "DEFAULT_ROOT",
    "NAME_RE",
    "NAME_SYNTAX",
    "POLICY_FILE",
    "ROOT_ENV",
    "DatasetName",
    "cache_folder",
    "dataset_root",
    "dataset_source",
    "flatten",
    "is_name",
    "lookup",
    "parse_name",
    "registered_names",
    "registered_path",
    "resolve_dataset",
]
