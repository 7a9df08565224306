"""`riskmarl reproduce` end to end with the real collector and learner (tiny settings, same code
paths as --quick), and `riskmarl sweep` / `summarize` through the CLI."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import pytest
import torch
from fakes_sweep import tiny_reproduce_args

from riskmarl.cli import main
from riskmarl.experiments.reproduce import EXPERIMENT_DEFS, build_report, experiment_cells, resolve_profile

torch.set_num_threads(1)

TINY = tiny_reproduce_args(seeds=2, epochs=2)


def figure_files(out: Path) -> list[Path]:
    return sorted(p for p in out.glob("*/*") if p.suffix in (".png", ".pdf"))


def check_report(out: Path) -> None:
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    files = figure_files(out)
    assert files, "no figure was written"
    for path in files:
        data = path.read_bytes()
        assert len(data) > 1000
        assert data.startswith(b"\x89PNG" if path.suffix == ".png" else b"%PDF")
        rel = path.relative_to(out).as_posix()
        assert f"({rel})" in md, f"report.md does not reference {rel}"
        assert f'"{rel}"' in html, f"report.html does not reference {rel}"
    for rel in re.findall(r"\]\(([^)]+)\)", md):  # every file the report links exists
        assert (out / rel).is_file(), rel


def no_rollouts(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every rollout of riskmarl.evaluate raise (rendering must read, not roll out)."""
    import riskmarl.evaluate

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a rollout ran while the report was built")

    monkeypatch.setattr(riskmarl.evaluate, "rollout", refuse)
    monkeypatch.setattr(riskmarl.evaluate, "evaluate_policy", refuse)


def test_reproduce_table3_and_fig6_quick(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "repro"
    assert main(["reproduce", "table3", "--out", str(out), *TINY]) == 0
    printed = capsys.readouterr().out
    assert "| MA-CCQR-CVaR |" in printed and "-1.3641" in printed  # our table beside the paper's values
    assert f"report: {out / 'report.md'}" in printed
    with open(out / "table3" / "table3.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["algo"] for r in rows] == ["online-dqn", "ma-dcqn", "ma-qr-dcqn", "ma-ccql", "ma-ccqr", "ma-ccqr-cvar"]
    assert all(r["return_avg_mean"] not in ("", "nan") for r in rows)
    assert rows[0]["n"] == "1" and all(r["n"] == "2" for r in rows[1:])
    # 5 algorithms x 2 seeds + the online row, all on one dataset.
    assert len(list((out / "runs").iterdir())) == 11
    assert len(list((out / "datasets").glob("*/key.json"))) == 1
    assert len(list((out / "datasets" / "experience").glob("*/key.json"))) == 1  # the run it is cut from

    assert main(["reproduce", "fig6", "--out", str(out), *TINY]) == 0
    md = (out / "report.md").read_text()
    assert "## Table III" in md and "## Fig. 6" in md  # the report keeps every experiment run in the folder
    assert "riskmarl reproduce fig6 --quick" in md and "wall time" in md and "riskmarl 0." in md
    check_report(out)
    assert (out / "fig6" / "fig6.png").is_file()
    # Fig. 6's trajectories were recorded by its seed-0 training cells.
    trajectories = sorted(p.parent.name for p in (out / "runs").glob("*/trajectory.npz"))
    assert {t.split("__")[0] for t in trajectories} == {"algo=ma-ciqr", "algo=ma-ciqr-cvar"}
    assert all(t.endswith("__seed=0") for t in trajectories)

    # Building the report again runs no rollout and gives the same report.
    no_rollouts(monkeypatch)
    build_report(out)
    assert (out / "report.md").read_text() == md
    assert "no finished seed-0 policy" not in md
    assert main(["reproduce", "fig6", "--out", str(out), *TINY]) == 0  # nothing left to run, nothing rolled out
    check_report(out)


@pytest.mark.slow
def test_reproduce_all_quick(tmp_path: Path) -> None:
    out = tmp_path / "all"
    assert main(["reproduce", "all", "--out", str(out), *TINY]) == 0
    check_report(out)
    stems = {p.stem for p in figure_files(out)}
    filmstrips = {"fig6_filmstrip_ma-ciqr", "fig6_filmstrip_ma-ciqr-cvar"}  # one per algorithm of Fig. 6
    assert stems == {"fig4", "fig5", "fig6", "fig7", "fig8", "table3", "frontier", "ablation", *filmstrips}
    for name in EXPERIMENT_DEFS:
        assert (out / name / f"{name}.csv").is_file() and (out / name / f"{name}.md").is_file()
    # Shared cells ran once: the folder holds exactly the distinct cells of all experiments.
    cells = experiment_cells(list(EXPERIMENT_DEFS), resolve_profile(True, 2, 4, 10), 2)
    assert len(list((out / "runs").iterdir())) == len(cells)


def test_sweep_and_summarize_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sweep"
    args = [
        "sweep",
        "--algos",
        "ma-ccqr,ma-ccql",
        "--seeds",
        "0-1",
        "--set",
        "fraction=0.06,0.16",
        "--set",
        "episodes=10",
        "--epochs",
        "2",
        "--eval-episodes",
        "4",
        "--out",
        str(out),
        "--workers",
        "2",
        "--no-progress",
        "--summary",
    ]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "8 of 8 cells done, 0 failed" in printed
    assert "| ma-ccqr | 10 | 0.06 | 2/2 |" in printed
    with open(out / "cells.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 8 and {r["status"] for r in rows} == {"done"}
    assert all(r["epochs_done"] == "2" for r in rows)
    # Again: all finished, nothing retrained, the same table.
    mtimes = {p: p.stat().st_mtime for p in (out / "runs").glob("*/metrics.csv")}
    assert main(args) == 0
    assert {p: p.stat().st_mtime for p in (out / "runs").glob("*/metrics.csv")} == mtimes
    assert main(["summarize", str(out)]) == 0
    assert "| ma-ccql | 10 | 0.16 | 2/2 |" in capsys.readouterr().out
    assert (out / "summary.csv").is_file() and (out / "summary.md").is_file()


def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "--algos", "ma-ccqr", "--set", "power_weight=-5", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("riskmarl: error: power_weight") and err.count("\n") == 1
    assert (
        main(["sweep", "--algos", "ma-ccqr", "--set", "fraction=0.9", "--set", "start=0.5", "--out", str(tmp_path)])
        == 2
    )
    assert "fraction + start <= 1" in capsys.readouterr().err
    assert main(["reproduce", "table3", "--seeds", "0", "--out", str(tmp_path)]) == 2
    assert "--seeds" in capsys.readouterr().err
    assert main(["summarize", str(tmp_path / "nothing")]) == 2
    assert main(["sweep", "--algos", "ma-ccqr", "--backend", "local", "--address", "x:1", "--out", str(tmp_path)]) == 2
