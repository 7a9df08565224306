"""Exclusive locks on the folders and names riskmarl writes, so that two processes never write one.

Two ``riskmarl train`` runs started into one folder at the same moment would both pass the folder's
checks (both see it new) and then overwrite each other's files. :func:`exclusive` takes an advisory
lock (``fcntl.flock``, released by the kernel when the process ends, however it ends) keyed by
the target's resolved absolute path; a second process asking for the same key while the first
holds it is refused at once with a one-line :class:`~riskmarl.errors.ConfigError` that names the
holder's pid.

The lock files live in the system's temporary folder (``TMPDIR/riskmarl-locks/``, one small file
per key that stays there; nothing is ever written into the user's folders). They lock processes
on one machine: runs on several machines that share a network file system are not covered.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from riskmarl.errors import ConfigError

#: The folder of the lock files (created on first use).
LOCK_DIR_NAME = "riskmarl-locks"


def lock_path(key: str | os.PathLike[str]) -> Path:
    """The lock file of ``key``: a path (resolved, so that ``runs/a`` and ``./runs/../runs/a`` are one
    key) or a plain name such as ``dataset:NAME``."""
    text = os.fspath(key)
    if not text.startswith("name:"):
        text = os.path.realpath(os.path.abspath(text))
    digest = hashlib.sha256(text.encode("utf-8", "surrogateescape")).hexdigest()[:32]
    return Path(tempfile.gettempdir()) / LOCK_DIR_NAME / f"{digest}.lock"


@contextlib.contextmanager
def exclusive(key: str | os.PathLike[str], what: str, advice: str) -> Iterator[None]:
    """Hold the lock of ``key`` for the ``with`` block, or raise :class:`ConfigError`
    ``"{what}: in use by another riskmarl process (pid N); allowed: {advice}"`` at once."""
    path = lock_path(key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:  # no usable temporary folder: run unlocked rather than not at all
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            holder = _read_pid(fd)
            who = f" (pid {holder})" if holder else ""
            raise ConfigError(f"{what}: in use by another riskmarl process{who}; allowed: {advice}") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        try:
            yield
        finally:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _read_pid(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return ""
    return text if text.isdigit() else ""


__all__ = ["exclusive", "lock_path"]
