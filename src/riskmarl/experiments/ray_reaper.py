"""The processes of a local Ray end with the sweep that started them, however it ends.

``ray.init()`` starts its servers (GCS, raylet) and, under the raylet, its agents
(``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``) and workers. ``ray.shutdown()`` stops them at
a normal end; after ``kill -9`` of the sweep some of them (the agents) keep running. The local
process pool's workers follow the sweep through a parent-death watchdog
(:func:`riskmarl.experiments.backends.watch_parent`); Ray's processes are not the sweep's children,
so :func:`start_reaper` starts one small watcher process instead. It polls the sweep's process
every :data:`POLL_S` seconds and, once it is gone, ends every process of the sweep's Ray session
(this user's processes whose command line names the session, e.g. ``--session-name=session_...``,
or that hold a file of the session open, such as the agents' logs under ``/tmp/ray/session_.../``):
SIGTERM, then SIGKILL after :data:`GRACE_S` seconds.
At a normal end the backend stops the watcher (:meth:`Reaper.stop`) after ``ray.shutdown()``.

Linux only (it reads ``/proc``); elsewhere :func:`start_reaper` returns None and nothing watches.
Run as ``python -m riskmarl.experiments.ray_reaper PID SESSION``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

#: Seconds between two checks of the sweep's process.
POLL_S = 0.5
#: Seconds between SIGTERM and SIGKILL of a Ray process left behind.
GRACE_S = 2.0


def session_processes(session: str, exclude: int) -> list[int]:
    """The PIDs of this user's processes whose command line names the Ray session ``session``
    (not ``exclude``)."""
    found = []
    needle, uid = session.encode(), os.getuid()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == exclude:
            continue
        try:
            if entry.stat().st_uid != uid:  # only this user's processes
                continue
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:  # ended meanwhile, or not ours to read
            continue
        if needle in cmdline or _has_session_file(entry, session):
            found.append(int(entry.name))
    return found


def _has_session_file(entry: Path, session: str) -> bool:
    """Whether the process holds a file of the session open (its logs under ``.../session_.../``):
    Ray's agents rename themselves (``ray::DashboardAgent``), so their command line no longer names it."""
    try:
        fds = list((entry / "fd").iterdir())
    except OSError:
        return False
    for fd in fds:
        try:
            if session in os.readlink(fd):
                return True
        except OSError:
            continue
    return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def reap(session: str) -> int:
    """End every process of the Ray session ``session``; returns how many there were."""
    me = os.getpid()
    pids = session_processes(session, me)
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + GRACE_S
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    for pid in session_processes(session, me):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    return len(pids)


def watch(sweep_pid: int, session: str) -> None:
    """Wait for the process ``sweep_pid`` to end, then :func:`reap` the session."""
    while _alive(sweep_pid) and os.getppid() == sweep_pid:
        time.sleep(POLL_S)
    reap(session)


class Reaper:
    """The watcher process of one Ray session (:func:`start_reaper`)."""

    def __init__(self, process: subprocess.Popen[bytes]) -> None:
        self.process = process

    def stop(self) -> None:
        """At a normal end (after ``ray.shutdown()``): stop watching."""
        with contextlib.suppress(OSError):
            self.process.kill()
        with contextlib.suppress(OSError, subprocess.TimeoutExpired):
            self.process.wait(timeout=5)


def start_reaper(session: str | None) -> Reaper | None:
    """Start the watcher of the Ray session ``session`` for this process (None where it cannot run)."""
    if not session or not sys.platform.startswith("linux") or not Path("/proc").is_dir():
        return None
    process = subprocess.Popen(
        [sys.executable, "-m", "riskmarl.experiments.ray_reaper", str(os.getpid()), session],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # not in the sweep's process group: a Ctrl-C of the sweep does not end it first
    )
    return Reaper(process)


def ray_session_name(ray: object) -> str | None:
    """The session name of the running Ray (``session_<date>_<pid>``), or None if it cannot be read."""
    with contextlib.suppress(Exception):  # Ray's private API differs between versions
        node = ray._private.worker.global_worker.node  # type: ignore[attr-defined]
        name = node.session_name
        if isinstance(name, str) and name.startswith("session_"):
            return name
    return None


if __name__ == "__main__":
    watch(int(sys.argv[1]), sys.argv[2])
