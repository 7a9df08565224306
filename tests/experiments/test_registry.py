"""The experiment registry: algorithm groups from the presets, the cells of each experiment (idle
cells, trajectory extras), and the cells that compute what a figure needs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from fakes_sweep import FakeTrainer, fake_collect

from riskmarl.algos import ALGORITHMS
from riskmarl.experiments import cell as cell_module
from riskmarl.experiments import groups, outputs
from riskmarl.experiments.registry import EXPERIMENT_DEFS, experiment_cells, make_idle_cell, resolve_profile
from riskmarl.experiments.spec import CellSpec, expand_grid, merge_cells
from riskmarl.experiments.sweep import run_sweep
from riskmarl.io import read_metrics_csv


def test_groups_follow_the_presets() -> None:
    assert groups.INDEPENDENT == ("ma-diqn", "ma-qr-diqn", "ma-ciql", "ma-ciqr", "ma-ciqr-cvar")
    assert groups.CENTRALISED == ("ma-dcqn", "ma-qr-dcqn", "ma-ccql", "ma-ccqr", "ma-ccqr-cvar")
    assert dict(zip(groups.INDEPENDENT, groups.CENTRALISED, strict=True)) == groups.CENTRAL_OF
    assert groups.CONSERVATIVE_PAIRS == ("ma-ciql", "ma-ccql", "ma-ciqr", "ma-ccqr", "ma-ciqr-cvar", "ma-ccqr-cvar")
    assert EXPERIMENT_DEFS["fig6"].algos == ("ma-ciqr", "ma-ciqr-cvar")
    assert EXPERIMENT_DEFS["table3"].algos == groups.CENTRALISED
    assert {groups.paper_name(a) for a in ALGORITHMS} == {a.paper_name for a in ALGORITHMS.values()}
    assert groups.paper_name("online-dqn") == "MA-DQN (online)"
    for ind, cen in groups.CENTRAL_OF.items():  # same family, other training style
        assert groups.family_of(ALGORITHMS[ind]) == groups.family_of(ALGORITHMS[cen])
        assert ALGORITHMS[ind].config.mixing == "independent" != ALGORITHMS[cen].config.mixing


def test_experiment_cells_carry_what_the_figures_need() -> None:
    profile = resolve_profile(True, 2, 4, 10)
    fig5 = EXPERIMENT_DEFS["fig5"]
    idle = fig5.idle_cells(profile)
    assert [c.name for c in idle] == ["algo=idle__scenario=paper-2uav__seed=0"]
    assert idle[0].kind == "idle" and idle[0].learner == {"eval_episodes": 4} and not idle[0].needs_dataset()
    # Fig. 6's seed-0 cells record trajectories; they are Fig. 4's cells, which then carry the extra.
    fig6 = [c for c in EXPERIMENT_DEFS["fig6"].cells(profile, 2)]
    assert {c.name: c.extras for c in fig6 if c.extras} == {c.name: ("trajectory",) for c in fig6 if c.seed == 0}
    merged = {c.name: c for c in experiment_cells(["fig4", "fig6"], profile, 2)}
    assert len(merged) == len(EXPERIMENT_DEFS["fig4"].cells(profile, 2))
    assert sorted(n for n, c in merged.items() if c.extras) == sorted(c.name for c in fig6 if c.seed == 0)
    both = experiment_cells(["fig5", "fig8"], profile, 2)
    assert sorted(c.name for c in both if c.kind == "idle") == [
        "algo=idle__scenario=paper-2uav__seed=0",
        "algo=idle__scenario=paper-3uav__seed=0",
    ]


def test_extras_are_no_part_of_the_identity() -> None:
    (plain,) = expand_grid(["ma-ciqr"], [0], fixed_learner={"epochs": 2})
    extra = dataclasses.replace(plain, extras=("trajectory",))
    assert extra.name == plain.name and extra.canonical() == plain.canonical()
    assert CellSpec.from_dict(extra.to_dict()).extras == ("trajectory",)
    assert "extras" not in plain.to_dict()
    assert [c.extras for c in merge_cells([plain, extra])] == [("trajectory",)]
    with pytest.raises(ValueError, match="extras"):
        dataclasses.replace(plain, extras=("movie",))


def test_idle_cell_needs_no_dataset(tmp_path: Path) -> None:
    cell = make_idle_cell("paper-2uav", resolve_profile(True, eval_episodes=4))
    result = run_sweep([cell], tmp_path, workers=1, progress=False, trainer=FakeTrainer(), collect=fake_collect)
    assert result.failed == [] and [r["status"] for r in result.rows] == ["done"]
    assert list((tmp_path / "datasets").iterdir()) == []
    (row,) = read_metrics_csv(tmp_path / "runs" / cell.name / "metrics.csv")
    # Never serving: sum-AoI is M x mean(min(t + 1, A_max)) over the 100 steps, power 0.
    assert row["epoch"] == 0 and row["sum_power_w"] == 0.0
    assert row["sum_aoi"] == pytest.approx(514.9)
    assert json.loads((tmp_path / "runs" / cell.name / "summary.json").read_text())["kind"] == "idle"


def test_finished_cell_computes_a_missing_extra_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (cell,) = expand_grid(["ma-ciqr"], [0], fixed_learner={"epochs": 2})
    (tmp_path / "datasets").mkdir()
    first = cell_module.execute_cell(cell.to_dict(), str(tmp_path), FakeTrainer(), fake_collect)
    assert first["status"] == "done"

    def fake_trajectory(c: CellSpec, run_dir: Path) -> None:
        (run_dir / outputs.TRAJECTORY_FILE).write_text("positions")

    monkeypatch.setitem(cell_module.EXTRA_FUNCTIONS, "trajectory", fake_trajectory)
    wanted = dataclasses.replace(cell, extras=("trajectory",))
    run_dir = tmp_path / "runs" / cell.name
    assert not cell_module.is_complete(tmp_path, wanted) and cell_module.is_complete(tmp_path, cell)
    again = cell_module.execute_cell(wanted.to_dict(), str(tmp_path), FakeTrainer(), fake_collect)
    assert again["status"] == "done" and (run_dir / outputs.TRAJECTORY_FILE).is_file()
    assert len((run_dir / "calls.txt").read_text().splitlines()) == 1  # trained once
    assert cell_module.execute_cell(wanted.to_dict(), str(tmp_path), FakeTrainer(), fake_collect)["status"] == (
        "skipped"
    )
