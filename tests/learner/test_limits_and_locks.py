"""Sizes refused before anything is allocated, config files that cannot be read safely, user folders
that a run never writes into, and one run folder written by one process at a time."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.errors import ConfigError
from riskmarl.nets import MAX_NET_PARAMETERS, NetSpec
from riskmarl.training import run_folder_lock, train, train_config
from riskmarl.validation import MAX_QUANTILES, MAX_WIDTH, check_hidden


def _train_flags(dataset: Path, out: Path) -> list[str]:
    return ["train", "--algo", "ma-ccqr", "--dataset", str(dataset), "--out", str(out), "--epochs", "1",
            "--eval-episodes", "2", "--no-progress"]


@pytest.mark.parametrize(
    ("flags", "field"),
    [
        (["--hidden", "[100000000]"], "hidden"),
        (["--hidden", "[64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, "
                      "64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, "
                      "64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64, 64]"], "hidden"),
        (["--n-quantiles", "100000000"], "n_quantiles"),
        (["--hidden", "[60000, 60000]"], "hidden / n_quantiles"),
    ],
)
def test_train_refuses_huge_networks_before_allocating(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], field: str
) -> None:
    assert main([*_train_flags(tiny_dataset_file, tmp_path / "run"), *flags]) == 2
    assert error_line(capsys).startswith(f"riskmarl: error: {field}: ")
    assert not (tmp_path / "run").exists()


def test_a_config_file_with_an_overflowing_size_is_refused(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "train.toml"
    config.write_text(f"[learner]\nn_quantiles = {2**63 - 1}\n")
    assert main([*_train_flags(tiny_dataset_file, tmp_path / "run"), "--config", str(config)]) == 2
    line = error_line(capsys)
    assert "n_quantiles" in line and f"[1, {MAX_QUANTILES}]" in line


def test_collect_refuses_a_huge_behaviour_network(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "d.h5"
    argv = ["collect", "--scenario", "paper-2uav", "--out", str(out), "--episodes", "2", "--dqn-hidden", "[100000000]",
            "--no-progress"]
    assert main(argv) == 2
    assert "hidden" in error_line(capsys)
    assert not out.exists()


def test_size_limits_by_hand() -> None:
    assert check_hidden("hidden", [256, 256]) == (256, 256)
    for bad in ([], [0], [MAX_WIDTH + 1], [True], "256", [1] * 65):
        with pytest.raises(ConfigError, match=r"^hidden: "):
            check_hidden("hidden", bad)
    # 2 agents x (14 * 256 + 256 + 256 * 256 + 256 + 256 * 440 + 440) parameters
    spec = NetSpec(2, 14, 55, 8, (256, 256))
    assert spec.parameter_count() == 2 * (14 * 256 + 256 + 256 * 256 + 256 + 256 * 440 + 440)
    with pytest.raises(ConfigError, match=f"allowed: at most {MAX_NET_PARAMETERS:,} parameters"):
        NetSpec(2, 14, 55, 8, (65_536, 65_536))


def test_deeply_nested_json_config_is_one_line(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "deep.json"
    config.write_text('{"learner": ' + "[" * 100_000 + "]" * 100_000 + "}")
    assert main([*_train_flags(tiny_dataset_file, tmp_path / "run"), "--config", str(config)]) == 2
    assert "nested too deeply" in error_line(capsys)


@pytest.mark.timeout(30)
def test_a_fifo_as_config_is_refused_without_blocking(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fifo = tmp_path / "config.toml"
    os.mkfifo(fifo)
    assert main([*_train_flags(tiny_dataset_file, tmp_path / "run"), "--config", str(fifo)]) == 2
    assert "not a regular file" in error_line(capsys)


def test_an_oversized_config_file_is_refused(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "big.toml"
    config.write_text("# padding\n" * 200_000)
    assert main([*_train_flags(tiny_dataset_file, tmp_path / "run"), "--config", str(config)]) == 2
    assert "bytes; allowed: at most" in error_line(capsys)


def test_cli_overwrite_never_writes_into_a_users_folder(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("mine")
    assert main([*_train_flags(tiny_dataset_file, mine), "--hidden", "[8]", "--overwrite"]) == 2
    assert "holds no riskmarl run" in error_line(capsys)
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]


def test_a_run_folder_in_use_is_refused(tiny_dataset: object, tmp_path: Path) -> None:
    out = tmp_path / "run"
    config = train_config("ma-ccql", "memory.h5", epochs=1, eval_episodes=2, hidden=[8], tensorboard=False)
    with run_folder_lock(out), pytest.raises(ConfigError, match=r"^out: .*: in use by another riskmarl process"):
        train(config, tmp_path / "." / "run", dataset=tiny_dataset, progress=False)  # type: ignore[arg-type]
    assert not out.exists()
    train(config, out, dataset=tiny_dataset, progress=False)  # type: ignore[arg-type]  # released: it runs
    assert (out / "summary.json").is_file()


def test_a_second_process_cannot_train_into_a_folder_being_written(tiny_dataset_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    holder = textwrap.dedent(
        f"""
        import sys, time
        from riskmarl.training import run_folder_lock
        with run_folder_lock({str(out)!r}):
            print("held", flush=True)
            time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", holder], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
        argv = [*_train_flags(tiny_dataset_file, out), "--hidden", "[8]"]
        command = [sys.executable, "-m", "riskmarl.cli", *argv]
        done = subprocess.run(command, capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, done.stderr
        assert f"in use by another riskmarl process (pid {proc.pid})" in done.stderr
    finally:
        proc.kill()
        proc.wait()
    time.sleep(0.1)
    assert main([*_train_flags(tiny_dataset_file, out), "--hidden", "[8]"]) == 0  # the holder died: free again


def test_a_huge_seed_range_is_refused_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    start = time.perf_counter()
    assert main(["sweep", "--algos", "ma-ccqr", "--seeds", "0-100000000", "--out", str(tmp_path / "s")]) == 2
    assert "more than 10,000 seeds" in error_line(capsys)
    assert time.perf_counter() - start < 30  # refused before the range is expanded, not after filling memory
    assert not (tmp_path / "s").exists()


def test_a_grid_of_too_many_cells_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    values = ",".join(str(v) for v in range(1, 400))
    argv = ["sweep", "--algos", "ma-ccqr,ma-ccql", "--seeds", "0-199", "--set", f"power_weight={values}",
            "--out", str(tmp_path / "s")]
    assert main(argv) == 2
    assert "cells; allowed: at most 100,000 cells" in error_line(capsys)


def test_escape_codes_in_file_names_never_reach_the_terminal(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    hostile = tmp_path / "x\x1b[31m\nFAKE.h5"
    shutil.copy(tiny_dataset_file, hostile)
    assert main([*_train_flags(hostile, tmp_path / "run"), "--hidden", "[8]"]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\\x1b[31m\\nFAKE.h5" in out
    assert main(["evaluate", str(tmp_path / "p\x1b[31m.pt")]) == 2
    line = error_line(capsys)
    assert "\x1b" not in line and "\\x1b[31m" in line
