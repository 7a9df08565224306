"""The processes of a sweep's local Ray end with the sweep, even after `kill -9` of it: the watcher
of riskmarl.experiments.ray_reaper ends every process of the session once the sweep is gone."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from riskmarl.experiments import ray_reaper

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the watcher reads /proc (Linux)")

SLEEPER = "import time, sys; time.sleep(120)"


def _wait_gone(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
            state = Path(f"/proc/{pid}/stat").read_text().split()[2]
            if state == "Z":  # a zombie of this test process: it has ended
                return True
        except (ProcessLookupError, FileNotFoundError):
            return True
        time.sleep(0.1)
    return False


def test_the_session_ends_when_the_sweep_is_killed(tmp_path: Path) -> None:
    session = f"session_test_{uuid.uuid4().hex}"
    # a stand-in for Ray's agents: a process of the session that is not the sweep's child
    agent = subprocess.Popen([sys.executable, "-c", SLEEPER, f"--session-name={session}"])
    other = subprocess.Popen([sys.executable, "-c", SLEEPER, "--session-name=session_of_someone_else"])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    sweep_code = (
        "import sys, time; from riskmarl.experiments.ray_reaper import start_reaper; "
        f"r = start_reaper({session!r}); print(r.process.pid, flush=True); time.sleep(120)"
    )
    sweep = subprocess.Popen([sys.executable, "-c", sweep_code], stdout=subprocess.PIPE, env=env, text=True)
    try:
        assert sweep.stdout is not None
        watcher = int(sweep.stdout.readline())
        time.sleep(1.0)
        assert agent.poll() is None  # the sweep runs: nothing is ended
        sweep.send_signal(signal.SIGKILL)
        sweep.wait(timeout=10)
        assert _wait_gone(agent.pid, 15), "the session's process outlived the killed sweep"
        assert _wait_gone(watcher, 15)  # the watcher ends too
        assert other.poll() is None  # another session is left alone
    finally:
        for p in (agent, other, sweep):
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)


def test_a_normal_end_stops_the_watcher_without_ending_anything() -> None:
    session = f"session_test_{uuid.uuid4().hex}"
    agent = subprocess.Popen([sys.executable, "-c", SLEEPER, f"--session-name={session}"])
    try:
        reaper = ray_reaper.start_reaper(session)
        assert reaper is not None
        reaper.stop()
        assert reaper.process.poll() is not None
        time.sleep(1.0)
        assert agent.poll() is None
        assert ray_reaper.session_processes(session, os.getpid()) == [agent.pid]
        assert ray_reaper.reap(session) == 1 and _wait_gone(agent.pid, 10)
    finally:
        if agent.poll() is None:
            agent.kill()
        agent.wait(timeout=10)
    assert ray_reaper.start_reaper(None) is None


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
def test_a_killed_ray_sweep_leaves_no_ray_process(tmp_path: Path) -> None:
    """The real thing: `riskmarl sweep --backend ray`, kill -9 once its Ray runs."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "riskmarl.cli", "sweep", "--algos", "ma-bc", "--seeds", "0", "--out", str(out),
           "--backend", "ray", "--workers", "1", "--episode-length", "5", "--epochs", "50", "--no-progress"]
    sweep = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        session = None
        deadline = time.monotonic() + 120
        while session is None and time.monotonic() < deadline:
            time.sleep(1.0)
            for entry in Path("/proc").iterdir():
                if entry.name.isdigit():
                    try:
                        text = (entry / "cmdline").read_bytes().decode(errors="replace")
                    except OSError:
                        continue
                    if "ray_reaper" in text and str(sweep.pid) in text:
                        session = text.split("\0")[-2] if text.endswith("\0") else text.split("\0")[-1]
        assert session is not None, "the sweep's Ray did not start"
        time.sleep(5.0)  # its agents have started
        assert ray_reaper.session_processes(session, os.getpid())
        sweep.send_signal(signal.SIGKILL)
        sweep.wait(timeout=10)
        deadline = time.monotonic() + 30
        while ray_reaper.session_processes(session, os.getpid()) and time.monotonic() < deadline:
            time.sleep(0.5)
        assert ray_reaper.session_processes(session, os.getpid()) == []
    finally:
        if sweep.poll() is None:
            sweep.kill()
        sweep.wait(timeout=10)
