"""Reliability of sweeps: what a local Ray listens on, refusals before any work (``sweep.json``
untouched), failure reasons without a progress bar, no orphan workers after ``kill -9``, and the
clean-up of temporaries that dead processes left."""

from __future__ import annotations

import contextlib
import importlib.util
import ipaddress
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fakes_sweep import FakeTrainer, fake_collect

from riskmarl.cli import main
from riskmarl.envs import resolve
from riskmarl.errors import ConfigError
from riskmarl.experiments.cache import ensure_dataset
from riskmarl.experiments.spec import DataParams, expand_grid
from riskmarl.experiments.sweep import SWEEP_JSON, run_sweep
from riskmarl.io import TMP_SUFFIX

LINUX = sys.platform.startswith("linux")


# ------------------------------------------------------------------------------ /proc helpers
def children_of() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        kids.setdefault(ppid, []).append(int(entry))
    return kids


def descendants(pid: int) -> list[int]:
    kids, found, todo = children_of(), [], [pid]
    while todo:
        for child in kids.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def alive(pid: int) -> bool:
    """Running (a zombie, dead but not yet reaped, counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def socket_inodes(pid: int) -> set[str]:
    inodes = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return inodes
    for fd in fds:
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[len("socket:[") : -1])
    return inodes


def listening_sockets(pids: list[int]) -> list[tuple[int, str, int]]:
    """(pid, address, port) of every listening TCP socket (IPv4 and IPv6) of the processes ``pids``."""
    owner = {inode: pid for pid in pids for inode in socket_inodes(pid)}
    found = []
    for table, family in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            address, port = fields[1].split(":")
            if fields[3] != "0A" or fields[9] not in owner:  # 0A: LISTEN
                continue
            raw = bytes.fromhex(address)
            raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))  # each 32-bit word is host order
            found.append((owner[fields[9]], socket.inet_ntop(family, raw), int(port, 16)))
    return found


def is_loopback(text: str) -> bool:
    address = ipaddress.ip_address(text)
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        address = address.ipv4_mapped
    return address.is_loopback


def dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def grid() -> list:
    return expand_grid(["ma-ccqr"], [0, 1], [("env", "power_weight", [100.0])], fixed_learner={"epochs": 2})


# ------------------------------------------------------------------------------ Ray on loopback
@pytest.mark.skipif(not LINUX, reason="reads /proc")
@pytest.mark.skipif(
    importlib.util.find_spec("ray") is None and not os.environ.get("CI"),
    reason="ray is not installed (pip install riskmarl[ray]); in CI this test always runs",
)
def test_local_ray_listens_on_loopback_only() -> None:
    from riskmarl.experiments.backends import RayBackend

    backend = RayBackend(workers=1)
    try:
        handle = backend.submit(os.getpid)  # start a worker process, so that its server listens too
        worker = backend.result(handle)
        time.sleep(1.0)
        pids = [os.getpid(), *descendants(os.getpid())]
        assert worker in pids
        sockets = listening_sockets(pids)
    finally:
        backend.close()
    assert len({pid for pid, _, _ in sockets}) >= 3, sockets  # the driver, GCS, raylet, worker, ...
    exposed = [s for s in sockets if not is_loopback(s[1])]
    assert not exposed, f"Ray processes listen beyond the loopback address: {exposed}"


# ------------------------------------------------------------------------------ refusals
def test_out_that_is_a_file_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "results.txt"
    path.write_text("mine\n")
    assert main(["sweep", "--algos", "ma-ccqr", "--epochs", "1", "--out", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("riskmarl: error: --out") and "is a file" in err and err.count("\n") == 1
    assert main(["reproduce", "table3", "--quick", "--out", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("riskmarl: error: --out") and err.count("\n") == 1
    assert path.read_text() == "mine\n"


def test_refused_sweep_leaves_sweep_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sweep"
    run_sweep(grid(), out, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    before = (out / SWEEP_JSON).read_text()
    # A folder that holds the same cells with other parameters: refused, nothing rewritten.
    other = expand_grid(["ma-ccqr"], [0, 1], [("env", "power_weight", [100.0])], fixed_learner={"epochs": 3})
    with pytest.raises(ConfigError, match="other parameters"):
        run_sweep(other, out, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    assert (out / SWEEP_JSON).read_text() == before
    # Flags the backend refuses.
    base = ["sweep", "--algos", "ma-ccqr", "--set", "power_weight=100", "--epochs", "2", "--out", str(out)]
    assert main([*base, "--workers", "0", "--no-progress"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert main([*base, "--address", "localhost:1", "--no-progress"]) == 2
    assert "--address" in capsys.readouterr().err
    assert (out / SWEEP_JSON).read_text() == before


def test_unknown_behaviour_is_refused_before_the_sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sweep"
    args = ["sweep", "--algos", "ma-ccqr", "--set", "behaviour=xyz", "--epochs", "1", "--out", str(out)]
    assert main([*args, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("riskmarl: error: behaviour: 'xyz'") and "online-dqn" in err and err.count("\n") == 1
    assert not (out / SWEEP_JSON).exists() and not (out / "runs").exists()


def test_failure_reasons_are_printed_without_progress(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cells = grid()
    (tmp_path / f"fail-{cells[1].name}").touch()
    result = run_sweep(cells, tmp_path, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    assert [f["name"] for f in result.failed] == [cells[1].name]
    err = capsys.readouterr().err
    assert "1 of 2 cells failed" in err
    assert f"{cells[1].name}: RuntimeError: planned failure of {cells[1].name}" in err


# ------------------------------------------------------------------------------ orphans
@pytest.mark.skipif(not LINUX, reason="reads /proc")
def test_workers_exit_when_the_sweep_is_killed(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "-m",
        "riskmarl.cli",
        "sweep",
        "--algos",
        "ma-ciqr",
        "--set",
        "episodes=200",
        "--epochs",
        "50",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        # Wait until the worker runs a task (the dataset's lock exists): its initializer has run.
        deadline = time.time() + 180
        while time.time() < deadline and proc.poll() is None:
            if (out / "datasets").is_dir() and list((out / "datasets").glob("*.lock")):
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        time.sleep(0.5)
        helpers = [pid for pid in descendants(proc.pid) if alive(pid)]  # the worker and the resource tracker
        assert helpers, "the sweep started no worker process"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.time() + 10
        while time.time() < deadline and any(alive(pid) for pid in helpers):
            time.sleep(0.2)
        left = [pid for pid in helpers if alive(pid)]
        assert not left, f"processes of the killed sweep are still running: {left}"
    finally:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)  # whatever is left of the sweep's session


# ------------------------------------------------------------------------------ stale temporaries
def test_sweep_and_cache_remove_stale_temporaries(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    cells = grid()
    dead = dead_pid()
    (out / "datasets").mkdir(parents=True)
    run_dir = out / "runs" / cells[0].name
    run_dir.mkdir(parents=True)
    stale = [
        out / f".cells.csv.{dead}-a1{TMP_SUFFIX}",
        run_dir / f".metrics.csv.{dead}-b2{TMP_SUFFIX}",
        out / "datasets" / f".0123456789abcdef.{dead}-c3{TMP_SUFFIX}",
    ]
    for path in stale[:2]:
        path.write_text("partial")
    stale[2].mkdir()
    (stale[2] / "dataset.h5").write_text("partial")
    live = out / f".sweep.json.{os.getpid()}-d4{TMP_SUFFIX}"  # a writer that is still running
    live.write_text("being written")
    run_sweep(cells, out, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    assert [p for p in stale if p.exists()] == []
    assert live.exists()

    # The cache on its own (without a sweep) clears its folder before it collects.
    root = tmp_path / "cache"
    root.mkdir()
    leftover = root / f".fedcba9876543210.{dead_pid()}-e5{TMP_SUFFIX}"
    leftover.mkdir()
    path = ensure_dataset(root, resolve("paper-2uav"), DataParams(episodes=5), collect=fake_collect)
    assert path.is_file() and not leftover.exists()
    assert json.loads((path.parent / "key.json").read_text())["file"] == path.name
