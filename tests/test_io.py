"""riskmarl.io: atomic writes keep the old file on failure, one temporary scheme, stale clean-up."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from riskmarl import io
from riskmarl.errors import StorageError


def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "a.json"
    io.atomic_write_json(target, {"b": 1, "a": 2})
    assert target.read_text() == '{\n  "a": 2,\n  "b": 1\n}\n'
    io.atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_failed_write_keeps_old_file(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    target.write_text("old")

    def boom(tmp: Path) -> None:
        tmp.write_text("half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        io.atomic_write(target, boom)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_full_disk_is_a_storage_error_and_keeps_old_file(tmp_path: Path) -> None:
    target = tmp_path / "m.csv"
    target.write_text("old")

    def full(tmp: Path) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(StorageError, match=r"m\.csv: could not be written \(no space left on the device\)"):
        io.atomic_write(target, full)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["m.csv"]


def test_torch_save_to_full_disk_is_a_storage_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "c.pt"
    target.write_bytes(b"old")

    def full(self: Path, data: bytes) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(StorageError):
        io.atomic_torch_save({"x": 1}, target)
    monkeypatch.undo()
    assert target.read_bytes() == b"old"


def test_temporaries_are_unique_across_threads(tmp_path: Path) -> None:
    target = tmp_path / "shared.txt"
    errors: list[BaseException] = []

    def write(k: int) -> None:
        try:
            for _ in range(20):
                io.atomic_write_text(target, f"writer {k}\n" * 100)
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    lines = set(target.read_text().splitlines())
    assert len(lines) == 1  # one whole writer's content, never a mix
    assert [p.name for p in tmp_path.iterdir()] == ["shared.txt"]


def test_metrics_csv_round_trip_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "metrics.csv"
    rows = [{"epoch": 1, "loss": 0.1, "ret": -1.5}, {"epoch": 2, "loss": 1 / 3, "ret": -1.25}]
    io.write_metrics_csv(path, ("epoch", "loss", "ret"), rows)
    back = io.read_metrics_csv(path)
    assert back == rows
    assert isinstance(back[0]["epoch"], int)
    with pytest.raises(FileNotFoundError):
        io.read_metrics_csv(tmp_path / "none.csv")
    assert io.read_metrics_csv(tmp_path / "none.csv", missing_ok=True) == []


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".last.pt.{dead_pid}-abc123{io.TMP_SUFFIX}"
    stale.write_bytes(b"x" * 10)
    stale_dir = tmp_path / f".key.{dead_pid}-d1r{io.TMP_SUFFIX}"
    stale_dir.mkdir()
    (stale_dir / "f").write_text("x")
    live = io.temporary_path(tmp_path / "mine.txt")  # this process: alive
    other = tmp_path / "notes.tmp"  # not ours
    other.write_text("keep")
    assert io.is_temporary(stale) and io.is_temporary(live) and not io.is_temporary(other)
    removed = io.remove_stale_temporaries(tmp_path)
    assert sorted(p.name for p in removed) == sorted([stale.name, stale_dir.name])
    assert live.exists() and other.exists() and not stale.exists() and not stale_dir.exists()
    assert io.remove_stale_temporaries(tmp_path / "missing") == []


def test_written_file_has_the_usual_mode(tmp_path: Path) -> None:
    target = tmp_path / "f.txt"
    io.atomic_write_text(target, "x")
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask


def test_publish_dir_first_writer_wins(tmp_path: Path) -> None:
    final = tmp_path / "key"
    first, second = io.temporary_dir(final), io.temporary_dir(final)
    (first / "a").write_text("1")
    (second / "a").write_text("2")
    assert io.publish_dir(first, final) is True
    assert io.publish_dir(second, final) is False
    assert (final / "a").read_text() == "1"
    assert not second.exists()
