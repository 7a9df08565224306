"""Every file riskmarl writes goes through here: atomic writes, one temporary-name scheme, one
``metrics.csv`` reader and writer, and the clean-up of temporaries that a killed process left.

Atomic write: the content is written to a temporary file in the target's own folder, flushed to
disk (``fsync``) where it is asked to be ``durable``, and renamed over the target
(:func:`os.replace`, atomic on POSIX). A reader sees
the old file or the new one, never a partial one; a failure (an exception, a full disk, a kill)
leaves the old file as it was.

Temporary names: ``.{name}.{pid}-{random}.riskmarl-tmp`` beside the target, created exclusively by
:func:`tempfile.mkstemp` (``O_EXCL``), so two threads or processes writing the same target never
share a temporary. The pid in the name lets :func:`remove_stale_temporaries` recognise the ones
whose writer is gone.

A full disk (``ENOSPC``, ``EDQUOT``) raises :class:`~riskmarl.errors.StorageError`: one line naming
the file, saying that its previous version is intact.

JSON is strict (RFC 8259): every JSON file riskmarl writes (:func:`atomic_write_json`) and every
``--json`` output (:func:`json_text`) has ``null`` where a number is not finite (NaN, Infinity),
never the non-standard ``NaN`` / ``Infinity`` tokens that other parsers refuse. A reader that
computes with such a number reads ``null`` back as NaN (:func:`number_or_nan`).
"""

from __future__ import annotations

import csv
import errno
import hashlib
import io
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from riskmarl.errors import StorageError

#: Suffix of every temporary file or folder riskmarl creates.
TMP_SUFFIX = ".riskmarl-tmp"
_TMP_RE = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)-[A-Za-z0-9_]+" + re.escape(TMP_SUFFIX) + "$")
_FULL_DISK = (errno.ENOSPC, errno.EDQUOT)

PathLike = str | os.PathLike[str]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _storage_error(path: Path, exc: OSError) -> StorageError:
    if exc.errno in _FULL_DISK:
        what = "no space left on the device"
    else:
        # one line: some writers (h5py) put several lines in their messages
        what = " ".join(str(exc.strerror or exc).split())[:160] or type(exc).__name__
    return StorageError(f"{path}: could not be written ({what}); its previous version, if any, is intact")


def _tmp_prefix(path: Path) -> str:
    return f".{path.name}.{os.getpid()}-"


def temporary_path(path: PathLike) -> Path:
    """A new, empty temporary file beside ``path`` (mode as for a normal file), named by the scheme."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path), suffix=TMP_SUFFIX, dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the file the usual mode
    return Path(tmp)


def temporary_dir(path: PathLike) -> Path:
    """A new, empty temporary folder beside ``path``, named by the scheme (see :func:`publish_dir`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=_tmp_prefix(path), suffix=TMP_SUFFIX, dir=path.parent))


def _fsync(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


@contextmanager
def atomic_path(path: PathLike, *, durable: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write ``path``'s new content to; on a clean exit it replaces ``path``.

    The rename is atomic, so a killed process leaves the old file or the new one. ``durable``
    also flushes the content to the disk before the rename (``fsync``), so that the new file
    survives a power loss or an operating-system crash too: datasets are written so; files that are
    rewritten every epoch (metrics, checkpoints) are not, since a lost epoch is simply redone on
    resume and an ``fsync`` per epoch costs more than the epoch's evaluation.

    On an exception the temporary is removed and ``path`` is left as it was; an ``OSError`` of a
    full disk (or any other ``OSError`` of the write) becomes a :class:`StorageError`.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = temporary_path(path)
    except OSError as exc:
        raise _storage_error(path, exc) from None
    try:
        yield tmp
        if durable:
            _fsync(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _storage_error(path, exc) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write(path: PathLike, write: Callable[[Path], Any]) -> Path:
    """``write(tmp)`` then rename ``tmp`` over ``path`` (see :func:`atomic_path`); returns ``path``."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def atomic_write_bytes(path: PathLike, data: bytes) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_write_text(path: PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def strict_json_value(value: Any) -> Any:
    """``value`` as strict JSON can hold it: every non-finite float (NaN, +-inf; Python's or numpy's)
    as ``None`` (JSON ``null``), numpy scalars and arrays as Python numbers and lists, tuples as
    lists, through nested dicts, lists and tuples. Anything else is returned as it is."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {key: strict_json_value(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json_value(item) for item in value]
    if isinstance(value, np.ndarray | np.generic):
        return strict_json_value(value.tolist())
    return value


def json_text(data: Any, *, indent: int | None = 2, sort_keys: bool = False) -> str:
    """``data`` as strict JSON text (:func:`strict_json_value`: non-finite numbers as ``null``;
    ``allow_nan=False``); values JSON has no type for (a path) as their text. The one JSON encoder
    of every ``--json`` output and of :func:`atomic_write_json`."""
    return json.dumps(strict_json_value(data), indent=indent, sort_keys=sort_keys, allow_nan=False, default=str)


def number_or_nan(value: Any) -> float:
    """A number read back from riskmarl's JSON as a float: ``null`` (a non-finite number when it was
    written, :func:`json_text`) is NaN."""
    return math.nan if value is None else float(value)


def atomic_write_json(path: PathLike, data: Any, *, sort_keys: bool = True) -> Path:
    """Write ``data`` as indented strict JSON (:func:`json_text`, one trailing newline) to ``path``
    atomically."""
    return atomic_write_text(path, json_text(data, sort_keys=sort_keys) + "\n")


def csv_text(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def atomic_write_csv(path: PathLike, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """Write a CSV file (``header`` then ``rows``) to ``path`` atomically."""
    return atomic_write_text(path, csv_text(header, rows))


def atomic_torch_save(obj: Any, path: PathLike) -> Path:
    """``torch.save(obj)`` to ``path`` atomically.

    The object is serialised in memory first, so that a full disk surfaces as the ``OSError`` of a
    plain write (torch's own writer reports it as a ``RuntimeError``).
    """
    return atomic_write_bytes(path, torch_bytes(obj))


def torch_bytes(obj: Any) -> bytes:
    """``torch.save(obj)`` into memory: the bytes of the file it would write."""
    # lazy: import cost: torch only for torch files
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


# ------------------------------------------------------------------------------------ metrics.csv
def write_metrics_csv(path: PathLike, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> Path:
    """A run's ``metrics.csv``: one row per epoch, ``epoch`` as an integer, the rest as exact floats."""
    return atomic_write_csv(
        path,
        columns,
        ([int(row[c]) if c == "epoch" else repr(float(row[c])) for c in columns] for row in rows),
    )


def _number(text: str | None) -> Any:
    """The number of a CSV cell; an empty or NaN cell is the one object ``math.nan``, so that two
    rows read from files with no value in the same column compare equal (``nan != nan``, but
    containers compare an object with itself as equal)."""
    if text is None or text == "":
        return math.nan
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        return text
    return math.nan if math.isnan(value) else value


def read_metrics_csv(path: PathLike, *, missing_ok: bool = False) -> list[dict[str, Any]]:
    """The rows of a ``metrics.csv`` as dicts: integers as ``int``, other numbers as ``float``.

    A missing file raises :class:`FileNotFoundError` unless ``missing_ok`` (then: no rows).
    """
    path = Path(path)
    if missing_ok and not path.is_file():
        return []
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [{k: _number(v) for k, v in row.items() if k is not None} for row in csv.DictReader(fh)]
    for row in rows:
        if "epoch" in row and isinstance(row["epoch"], float) and row["epoch"].is_integer():
            row["epoch"] = int(row["epoch"])
    return rows


# ------------------------------------------------------------------------------------ folders
def publish_dir(tmp: PathLike, path: PathLike) -> bool:
    """Rename the finished temporary folder ``tmp`` to ``path``; False (and ``tmp`` removed) if
    another writer published ``path`` first."""
    tmp, path = Path(tmp), Path(path)
    try:
        os.replace(tmp, path)
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
            shutil.rmtree(tmp, ignore_errors=True)
            raise _storage_error(path, exc) from None
        shutil.rmtree(tmp, ignore_errors=True)
        return False
    return True


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # a process of another user holds that pid
        return True
    return True


def is_temporary(path: PathLike) -> bool:
    """Whether ``path``'s name is one of riskmarl's temporary names."""
    return _TMP_RE.match(Path(path).name) is not None


def remove_stale_temporaries(folder: PathLike, *, recursive: bool = False) -> list[Path]:
    """Remove the temporaries in ``folder`` whose writing process is gone; returns what was removed.

    A temporary of a live process (this one included) is left alone, so a concurrent writer is
    never disturbed. A missing folder removes nothing.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed: list[Path] = []
    entries = folder.rglob(f"*{TMP_SUFFIX}") if recursive else folder.glob(f"*{TMP_SUFFIX}")
    for entry in list(entries):
        match = _TMP_RE.match(entry.name)
        if match is None or _pid_alive(int(match["pid"])):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
        removed.append(entry)
    return removed


def file_sha256(path: PathLike) -> str:
    """The SHA-256 of a file's bytes (hex), read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


__all__ = [
    "TMP_SUFFIX",
    "atomic_path",
    "atomic_torch_save",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_csv",
    "atomic_write_json",
    "atomic_write_text",
    "csv_text",
    "file_sha256",
    "is_temporary",
    "json_text",
    "number_or_nan",
    "publish_dir",
    "read_metrics_csv",
    "remove_stale_temporaries",
    "strict_json_value",
    "temporary_dir",
    "temporary_path",
    "torch_bytes",
    "write_metrics_csv",
]
