"""Faults of training runs: foreign folders, symbolic links, tampered checkpoints, a full disk,
a diverging loss, temporaries left by killed runs. Each must give a one-line error (exit 2 on the
command line) or a warning, and lose nothing that was on disk."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import warnings
from pathlib import Path
from typing import Any

import pytest
import torch

from riskmarl.cli import main
from riskmarl.errors import ConfigError, StorageError
from riskmarl.io import read_metrics_csv
from riskmarl.learner import OfflineLearner
from riskmarl.training import DivergenceWarning, load_checkpoint, train, train_config

TIMINGS = ("train_s", "eval_s")


def flags(dataset: Path, out: Path, *extra: str) -> list[str]:
    return [
        "train",
        "--algo",
        "ma-ccqr-cvar",
        "--dataset",
        str(dataset),
        "--out",
        str(out),
        "--hidden",
        "[32, 32]",
        "--batch-size",
        "64",
        "--eval-episodes",
        "4",
        "--no-progress",
        "--no-tensorboard",
        *extra,
    ]


def error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.startswith("riskmarl: error: ") and err.count("\n") == 1, err
    return err


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (links not followed) with its bytes."""
    files = [p for p in sorted(folder.rglob("*")) if p.is_file() and not p.is_symlink()]
    return {str(p.relative_to(folder)): p.read_bytes() for p in files}


def without_timings(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]


def dead_pid() -> int:
    """The pid of a process that has finished."""
    child = subprocess.Popen(["true"])
    child.wait()
    return child.pid


# ---------------------------------------------------------------------------------- data loss
def test_overwrite_refuses_a_folder_that_is_not_a_run(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Someone else's experiment (a config.json and checkpoints of their own) is never replaced,
    and the refusal does not suggest --overwrite."""
    out = tmp_path / "theirs"
    (out / "checkpoints").mkdir(parents=True)
    (out / "config.json").write_text('{"lr": 0.1, "model": "theirs"}\n')
    (out / "checkpoints" / "model_epoch_900.pt").write_bytes(b"nine hundred epochs of work")
    (out / "tensorboard").mkdir()
    (out / "tensorboard" / "events.out.tfevents.1.theirs").write_bytes(b"their curves")
    before = snapshot(out)
    assert main(flags(tiny_dataset_file, out)) == 2
    err = error_line(capsys)
    assert "not a riskmarl run folder" in err and "--overwrite" not in err
    assert main(flags(tiny_dataset_file, out, "--overwrite")) == 2
    err = error_line(capsys)
    assert "not a riskmarl run folder" in err and "--overwrite" not in err
    assert main(flags(tiny_dataset_file, out, "--resume")) == 2
    capsys.readouterr()
    assert snapshot(out) == before


@pytest.mark.parametrize("foreign", ["policy.pt", "checkpoints/last.pt"])
def test_overwrite_of_a_run_replaces_only_riskmarls_files(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], foreign: str
) -> None:
    out = tmp_path / "run"
    assert main(flags(tiny_dataset_file, out, "--epochs", "1")) == 0
    (out / "checkpoints" / "model_epoch_900.pt").write_bytes(b"not riskmarl's")
    (out / "notes.txt").write_text("mine")
    # a file under one of the run's names that riskmarl did not write: refused, nothing changes
    theirs = out / foreign
    theirs.write_bytes(b"someone else's file")
    before = snapshot(out)
    assert main(flags(tiny_dataset_file, out, "--epochs", "1", "--overwrite")) == 2
    err = error_line(capsys)
    assert str(theirs) in err and "riskmarl replaces only files it wrote" in err and "--overwrite" not in err
    assert snapshot(out) == before
    # without it, the run is replaced and the other files stay
    theirs.unlink()
    assert main(flags(tiny_dataset_file, out, "--epochs", "1", "--overwrite", "--seed", "5")) == 0
    assert json.loads((out / "config.json").read_text())["train"]["seed"] == 5
    assert (out / "checkpoints" / "model_epoch_900.pt").read_bytes() == b"not riskmarl's"
    assert (out / "notes.txt").read_text() == "mine"


# ---------------------------------------------------------------------------------- symbolic links
def test_a_dangling_link_as_out_is_a_one_line_error(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "link"
    out.symlink_to(tmp_path / "nowhere")
    assert main(flags(tiny_dataset_file, out)) == 2
    assert "dangling symbolic link" in error_line(capsys)
    assert out.is_symlink() and not (tmp_path / "nowhere").exists()


def test_overwrite_never_follows_a_checkpoints_link(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, elsewhere = tmp_path / "run", tmp_path / "precious"
    assert main(flags(tiny_dataset_file, out, "--epochs", "1")) == 0
    (out / "checkpoints").rename(elsewhere)
    (elsewhere / "other_model.pt").write_bytes(b"keep me")
    (out / "checkpoints").symlink_to(elsewhere, target_is_directory=True)
    before, before_target = snapshot(out), snapshot(elsewhere)
    assert main(flags(tiny_dataset_file, out, "--epochs", "1", "--overwrite")) == 2
    assert "symbolic link" in error_line(capsys)
    assert snapshot(out) == before and snapshot(elsewhere) == before_target
    assert (out / "checkpoints").is_symlink()


# ---------------------------------------------------------------------------------- tampered checkpoints
@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("epoch", "abc", "epoch: expected an integer in [1, 2]"),
        ("history", 5, "history: expected a list of 2 rows"),
        ("epoch", 10**6, "epoch: expected an integer in [1, 2]"),
        ("epoch", 1, "history: expected a list of 1 rows (one per epoch), found a list of 2"),
        ("history", [{"epoch": 1}, {"epoch": 2}], "history[0]: expected a metrics row"),
    ],
)
def test_a_tampered_checkpoint_is_a_one_line_error(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], field: str, value: Any, message: str
) -> None:
    out = tmp_path / "run"
    assert main(flags(tiny_dataset_file, out, "--epochs", "2")) == 0
    last = out / "checkpoints" / "last.pt"
    blob = torch.load(last, weights_only=True)
    blob[field] = value
    torch.save(blob, last)
    capsys.readouterr()
    assert main(flags(tiny_dataset_file, out, "--epochs", "3", "--resume")) == 2
    err = error_line(capsys)
    assert str(last) in err and message in err
    assert main(["evaluate", str(last), "--episodes", "2"]) == 2
    err = error_line(capsys)
    assert str(last) in err and message in err
    assert len(read_metrics_csv(out / "metrics.csv")) == 2  # nothing was trained or rewritten


# ---------------------------------------------------------------------------------- full disk
@pytest.mark.parametrize("victim", ["metrics.csv", "last.pt"])
def test_a_full_disk_is_a_one_line_error_and_loses_nothing(
    tiny_dataset_file: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    victim: str,
) -> None:
    """The disk fills up while epoch 2's ``victim`` is written: exit 2, one line; the files of
    epoch 1 are intact, no temporary is left, and a resume ends like an uninterrupted run."""
    full, out = tmp_path / "full", tmp_path / "run"
    assert main(flags(tiny_dataset_file, full, "--epochs", "3")) == 0
    expected = without_timings(read_metrics_csv(full / "metrics.csv"))
    real_replace, writes = os.replace, []

    def replace(src: Any, dst: Any, *args: Any, **kwargs: Any) -> None:
        if Path(dst).name == victim:
            writes.append(dst)
            if len(writes) == 2:  # epoch 2
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
        real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", replace)
    capsys.readouterr()
    assert main(flags(tiny_dataset_file, out, "--epochs", "3")) == 2
    err = error_line(capsys)
    assert f"{victim}: could not be written (no space left on the device)" in err and "intact" in err
    monkeypatch.setattr(os, "replace", real_replace)
    assert without_timings(read_metrics_csv(out / "metrics.csv")) == expected[:1]
    assert load_checkpoint(out / "checkpoints" / "last.pt")["epoch"] == (1 if victim == "last.pt" else 2)
    assert not [p for p in out.rglob("*") if p.name.endswith(".riskmarl-tmp")]
    assert main(flags(tiny_dataset_file, out, "--epochs", "3", "--resume")) == 0
    assert without_timings(read_metrics_csv(out / "metrics.csv")) == expected


def test_a_full_disk_in_the_api_is_a_storage_error(
    tiny_dataset: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def replace(src: Any, dst: Any, *args: Any, **kwargs: Any) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "replace", replace)
    cfg = train_config("ma-ciql", "memory.h5", epochs=1, eval_episodes=2, tensorboard=False, hidden=(16, 16))
    with pytest.raises(StorageError, match=r"config\.json: could not be written"):
        train(cfg, tmp_path / "run", dataset=tiny_dataset, progress=False)


# ---------------------------------------------------------------------------------- divergence
def test_a_learning_rate_above_one_is_refused(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(flags(tiny_dataset_file, tmp_path / "run", "--lr", "1e2")) == 2
    assert "lr: 100.0 is out of range; allowed: a number in (0, 1]" in error_line(capsys)
    assert not (tmp_path / "run").exists()


def test_a_diverging_loss_warns_once(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """lr 1 with the published networks (256 x 256) makes the loss of the first epoch thousands of
    times the initial loss (measured: 3,900 times): one warning line."""
    assert main(flags(tiny_dataset_file, tmp_path / "run", "--lr", "1", "--epochs", "3", "--hidden", "[256, 256]")) == 0
    err = capsys.readouterr().err
    assert err.count("riskmarl: warning: ") == 1 and err.count("\n") == 1, err
    assert "times the initial loss" in err and "diverging" in err
    assert read_metrics_csv(tmp_path / "run" / "metrics.csv")[0]["loss"] > 1e4


def test_divergence_warning_in_the_api_and_none_for_a_healthy_run(tiny_dataset: Any, tmp_path: Path) -> None:
    cfg = train_config("ma-ccqr-cvar", "memory.h5", epochs=2, eval_episodes=2, tensorboard=False, batch_size=64)
    with pytest.warns(DivergenceWarning, match="more than 1000 times the initial loss") as record:
        train(cfg.replace(learner=cfg.learner.replace(lr=1.0)), tmp_path / "a", dataset=tiny_dataset, progress=False)
    assert len([w for w in record if issubclass(w.category, DivergenceWarning)]) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", DivergenceWarning)
        train(cfg, tmp_path / "b", dataset=tiny_dataset, progress=False)


def test_a_non_finite_loss_stops_the_run(tiny_dataset: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(OfflineLearner, "train_epoch", lambda self, data, rng: {"loss": float("nan")})
    cfg = train_config("ma-ciql", "memory.h5", epochs=2, eval_episodes=2, tensorboard=False, hidden=(16, 16))
    with pytest.raises(ConfigError, match=r"^loss: became nan in epoch 1; allowed: a finite loss"):
        train(cfg, tmp_path / "run", dataset=tiny_dataset, progress=False)


# ---------------------------------------------------------------------------------- orphans
def test_stale_temporaries_of_killed_runs_are_removed(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run that starts in a folder removes the temporaries whose writer is gone (in the folder and
    in checkpoints/) and keeps those of live writers; a folder holding only leftovers counts as new."""
    out = tmp_path / "run"
    out.mkdir()
    pid = dead_pid()
    killed_at_start = out / f".config.json.{pid}-abc.riskmarl-tmp"
    killed_at_start.write_bytes(b"half a file")
    assert main(flags(tiny_dataset_file, out, "--epochs", "1")) == 0
    assert not killed_at_start.exists()
    # resuming: the same, and a temporary of a live writer (this process) stays
    stale = [out / f".metrics.csv.{pid}-x1y.riskmarl-tmp", out / "checkpoints" / f".last.pt.{pid}-x1y.riskmarl-tmp"]
    live = out / "checkpoints" / f".best.pt.{os.getpid()}-live.riskmarl-tmp"
    for path in (*stale, live):
        path.write_bytes(b"half a file")
    assert main(flags(tiny_dataset_file, out, "--epochs", "2", "--resume")) == 0
    assert not any(p.exists() for p in stale) and live.exists()
    assert [r["epoch"] for r in read_metrics_csv(out / "metrics.csv")] == [1, 2]
