"""``riskmarl reproduce mpe`` end to end on a tiny profile: the datasets, every row, the files, resuming."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path
from typing import Any

import pytest

from riskmarl.cli import main
from riskmarl.experiments import registry as mpe

TINY = mpe.MpeProfile(
    dqn_episodes=16, dqn_updates_per_step=1, medium_episodes=8, epochs=1, eval_episodes=2, test_episodes=4, seeds=1
)


def test_reproduce_mpe_writes_every_row_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(mpe, "QUICK_MPE", TINY)
    args = ["reproduce", "mpe", "--quick", "--out", str(tmp_path), "--workers", "1", "--no-progress"]
    assert main(args) == 0
    out = capsys.readouterr().out
    root = tmp_path / "mpe"
    with open(root / "mpe.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["algo"] for r in rows] == [*mpe.MPE_ALGOS, mpe.BEHAVIOUR_ROW]
    assert all(float(r["return_cvar"]) <= float(r["return_avg"]) for r in rows)
    table = (root / "mpe.md").read_text()
    assert all(name in table for name in mpe.MPE_ALGOS) and "behaviour (medium)" in table
    assert "simple_spread" in (root / "report.md").read_text() and "wall time" in out
    # a rerun reuses the datasets and every run's test.json
    stamp = {p: p.stat().st_mtime_ns for p in root.glob("runs/*/test.json")}
    assert main(args) == 0
    assert {p: p.stat().st_mtime_ns for p in root.glob("runs/*/test.json")} == stamp


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (pip install riskmarl[ray])")
def test_reproduce_mpe_runs_on_the_ray_backend(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # the same backends as every other registry entry: the cells as one sweep on Ray
    from riskmarl.experiments import sweep

    monkeypatch.setattr(mpe, "QUICK_MPE", TINY)
    made: list[str] = []

    def spy(name: str, *rest: Any) -> Any:
        made.append(name)
        return make_backend(name, *rest)

    make_backend = sweep.make_backend
    monkeypatch.setattr(sweep, "make_backend", spy)
    args = ["reproduce", "mpe", "--quick", "--out", str(tmp_path), "--backend", "ray", "--workers", "2"]
    assert main([*args, "--no-progress"]) == 0
    assert made == ["ray"] and "wall time" in capsys.readouterr().out
    with open(tmp_path / "mpe" / "mpe.csv") as fh:
        assert [r["algo"] for r in csv.DictReader(fh)] == [*mpe.MPE_ALGOS, mpe.BEHAVIOUR_ROW]
