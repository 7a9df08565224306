"""Tail diagnostics: the cells' tail evaluation (``tail.json`` / ``tail.npz``), computed at the end
of every train and behaviour cell and on resume for a finished cell without it, and the report's
tail table, ECDF and visit heatmaps, checked against hand-computed values."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from fakes_sweep import FakeTrainer, fake_collect
from matplotlib.collections import LineCollection

from riskmarl.data import dataset_card, load_dataset
from riskmarl.envs import resolve
from riskmarl.evaluate import TAIL_KEYS, visit_counts
from riskmarl.experiments import cell as cell_module
from riskmarl.experiments import outputs
from riskmarl.experiments import render_tail as render_module
from riskmarl.experiments import report as rp
from riskmarl.experiments.plots import VisitPanel, risk_outline, visits_figure
from riskmarl.experiments.registry import EXPERIMENT_DEFS, resolve_profile
from riskmarl.experiments.render import Context, CsvArtifact, FigureArtifact
from riskmarl.experiments.render_tail import tail_section
from riskmarl.experiments.spec import CellSpec
from riskmarl.experiments.tails import STUCK_KEY, TAIL_CVAR_KEYS, WORSE_KEY, read_tail, share_in, visit_share
from riskmarl.io import read_metrics_csv
from riskmarl.stats import ecdf

torch.set_num_threads(1)


# ----------------------------------------------------------------------------- pure pieces
def test_ecdf_by_hand() -> None:
    x, f = ecdf([3.0, 1.0, 2.0, 2.0])
    assert x.tolist() == [1.0, 2.0, 2.0, 3.0]
    assert f.tolist() == [0.25, 0.5, 0.75, 1.0]
    x, f = ecdf([])
    assert x.size == 0 and f.size == 0


def test_visit_counts_and_shares_from_known_positions() -> None:
    # [T + 1 = 3, E = 2, I = 2, 2]: cells (x, y) of two UAVs in two episodes.
    positions = np.array(
        [
            [[[0, 0], [2, 1]], [[0, 0], [1, 1]]],
            [[[1, 0], [2, 1]], [[0, 1], [1, 1]]],
            [[[1, 0], [2, 2]], [[0, 1], [1, 2]]],
        ]
    )
    counts = visit_counts(positions, grid_size=3)
    expected = np.zeros((3, 3), dtype=np.int64)  # indexed [x, y]
    for x, y, n in [(0, 0, 2), (1, 0, 2), (2, 1, 2), (2, 2, 1), (0, 1, 2), (1, 1, 2), (1, 2, 1)]:
        expected[x, y] = n
    assert counts.tolist() == expected.tolist() and counts.sum() == 12
    assert visit_share(counts)[1, 1] == pytest.approx(2 / 12)
    assert visit_share(np.zeros((3, 3))).sum() == 0.0
    assert share_in(counts, [(1, 1), (2, 1), (2, 1)]) == pytest.approx(4 / 12)  # a repeated cell counts once


def test_risk_outline_is_the_boundary_of_the_region() -> None:
    # Two adjacent cells: a 2 x 1 rectangle, six unit sides (the shared side is inside).
    segments = risk_outline([(0, 0), (1, 0)])
    assert len(segments) == 6
    assert ((0.5, -0.5), (0.5, 0.5)) not in segments and ((-0.5, -0.5), (-0.5, 0.5)) in segments
    assert len(risk_outline([(3, 3)])) == 4


def test_heatmap_draws_the_visit_share_of_each_cell() -> None:
    env = resolve("paper-2uav")
    g = env.grid_size
    counts = np.zeros((g, g), dtype=np.int64)
    counts[2, 7] = 3  # x = 2, y = 7
    counts[9, 0] = 1
    fig = visits_figure([(env, [VisitPanel("a", visit_share(counts)), VisitPanel("b", visit_share(counts.T))])])
    image = np.asarray(fig.axes[0].images[0].get_array())
    # imshow rows are y, columns x (origin lower): cell (x=2, y=7) is at [7, 2].
    assert image[7, 2] == pytest.approx(0.75) and image[0, 9] == pytest.approx(0.25)
    outline = fig.axes[0].collections[0]
    assert isinstance(outline, LineCollection) and len(outline.get_segments()) == len(risk_outline(env.risk_cells))


# ------------------------------------------------------------------ report from fake folders
def write_fake_tail(
    run_dir: Path, returns: list[float], cvar: float, worse: float, worst: float, g: int, stuck: float | None = None
) -> None:
    """A tail evaluation with known content: CVaR metrics all ``cvar``, one visit per return in
    cell (len(returns) - 1, 0); ``stuck`` percent of stuck episodes (None: a file written before
    they were counted)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    counts = np.zeros((g, g), dtype=np.int64)
    counts[len(returns) - 1, 0] = len(returns)
    metrics = {**dict.fromkeys(TAIL_CVAR_KEYS, cvar), WORSE_KEY: worse}
    if stuck is not None:
        metrics[STUCK_KEY] = stuck
    outputs.write_tail(run_dir, np.array(returns), counts, metrics, worst, eval_seed=7)


def fake_context(tmp_path: Path) -> Context:
    """Fig. 6 (MA-CIQR, MA-CIQR-CVaR; one setting) with two seeds each: MA-CIQR's two seeds and
    MA-CIQR-CVaR's seed 0 have a tail evaluation; MA-CIQR-CVaR's seed 1 failed."""
    exp = EXPERIMENT_DEFS["fig6"]
    profile = resolve_profile(True, epochs=2, eval_episodes=4, collect_episodes=10)
    cells = exp.cells(profile, 2)
    g = resolve("paper-2uav").grid_size
    rows = []
    known = {
        ("ma-ciqr", 0): ([-1000.0, -2000.0, -3000.0, -4000.0], -2.0, 1.0, 25.0),
        ("ma-ciqr", 1): ([-1500.0, -2500.0, -3500.0, -4500.0], -3.0, 2.0, 75.0),
        ("ma-ciqr-cvar", 0): ([-1100.0, -1200.0, -1300.0, -1400.0], -1.4, 0.0, None),
    }
    for cell in cells:
        run_dir = tmp_path / "runs" / cell.name
        if (cell.algo, cell.seed) in known:
            returns, cvar, worse, stuck = known[(cell.algo, cell.seed)]
            write_fake_tail(run_dir, returns, cvar, worse, worst=-1.45, g=g, stuck=stuck)
            rows.append({"name": cell.name, "status": "done", "error": ""})
        else:
            rows.append({"name": cell.name, "status": "failed", "error": "RuntimeError: planned"})
    return Context(tmp_path, exp, profile, 2, cells, rows)


def test_tail_table_ecdf_and_heatmap_from_known_tail_files(tmp_path: Path) -> None:
    blocks, artifacts = tail_section(fake_context(tmp_path))
    (csv_artifact,) = [a for a in artifacts if isinstance(a, CsvArtifact)]
    assert csv_artifact.path == "fig6/tail/fig6_tail.csv"
    ciqr, cvar = csv_artifact.rows
    assert (ciqr["algo"], ciqr["n"], cvar["algo"], cvar["n"], cvar["missing"]) == ("ma-ciqr", 2, "ma-ciqr-cvar", 1, 1)
    # Seeds -2 and -3: mean -2.5; a bootstrap sample's mean is -3, -2.5 or -2, so the 95 % interval is [-3, -2].
    for key in TAIL_CVAR_KEYS:
        assert (ciqr[f"{key}_mean"], ciqr[f"{key}_ci_low"], ciqr[f"{key}_ci_high"]) == (-2.5, -3.0, -2.0)
    assert (ciqr["worse_than_data_mean"], ciqr["worse_than_data_ci_low"], ciqr["worse_than_data_ci_high"]) == (
        1.5,
        1.0,
        2.0,
    )
    assert ciqr["episodes"] == 4 and ciqr["dataset_worst"] == -1.45
    assert cvar["return_cvar_05_mean"] == -1.4 and math.isnan(cvar["return_cvar_05_ci_low"])

    (table,) = [b for b in blocks if isinstance(b, rp.Table)]
    # stuck episodes: seeds 25 % and 75 %; MA-CIQR-CVaR's file predates the count: n/a, not 0
    assert table.rows[0] == ["MA-CIQR", *["-2.5000 ± 0.5000"] * 3, "1.5 ± 0.5 of 4", "50.0 ± 25.0", "-1.4500", "2"]
    assert table.rows[1] == ["MA-CIQR-CVaR", *["-1.4000 (n=1)"] * 3, "0.0 (n=1) of 4", "n/a", "-1.4500", "1"]
    assert ciqr["stuck_pct_mean"] == 50.0 and math.isnan(cvar["stuck_pct_mean"])
    # The failed cell is named with its error, not fatal.
    text = rp.to_markdown(blocks)
    assert "algo=ma-ciqr-cvar" in text and "the cell failed (RuntimeError: planned)" in text

    figures = {a.stem: a.figure for a in artifacts if isinstance(a, FigureArtifact)}
    assert set(figures) == {"fig6/tail/fig6_ecdf", "fig6/tail/fig6_visits"}
    images = [b for b in blocks if isinstance(b, rp.Image)]
    assert [i.png for i in images] == ["fig6/tail/fig6_ecdf.png", "fig6/tail/fig6_visits.png"]
    # ECDF: MA-CIQR's 8 pooled episodes (both seeds), returns / 1000, from F = 0 up by 1/8 per episode.
    ax = figures["fig6/tail/fig6_ecdf"].axes[0]
    line = ax.lines[0]
    pooled = sorted([-1.0, -2.0, -3.0, -4.0, -1.5, -2.5, -3.5, -4.5])
    assert np.asarray(line.get_xdata()).tolist() == [pooled[0], *pooled]
    assert np.asarray(line.get_ydata()).tolist() == [0.0, *(k / 8 for k in range(1, 9))]
    assert line.get_color() == "#2ca02c"  # the cqr family's colour (independent: solid)
    assert ax.lines[1].get_color() == "#d62728" and np.asarray(ax.lines[1].get_xdata()).size == 5
    reference = ax.lines[-1]  # the dataset's worst episode, dashed and vertical
    assert reference.get_linestyle() == "--" and np.asarray(reference.get_xdata()).tolist() == [-1.45, -1.45]
    # Heatmap: MA-CIQR's counts summed over seeds: all 8 visits in cell (3, 0).
    heat = np.asarray(figures["fig6/tail/fig6_visits"].axes[0].images[0].get_array())
    assert heat[0, 3] == pytest.approx(1.0) and float(heat.sum()) == pytest.approx(1.0)


def test_no_tail_files_is_said_not_fatal(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ctx = fake_context(tmp_path)
    for path in (tmp_path / "runs").glob("*/tail.json"):
        path.unlink()
    blocks, artifacts = tail_section(ctx)
    text = rp.to_markdown(blocks)
    assert artifacts == [] and "No cell of this experiment has a tail evaluation" in text
    assert text.count("finished without tail.json") == 3 and "run the same command again" in text
    monkeypatch.setattr(render_module, "MAX_LISTED_MISSING", 2)  # a long list is cut
    text = rp.to_markdown(tail_section(ctx)[0])
    assert text.count("`algo=") == 2 and "... and 2 more (see `cells.csv`)" in text


# ------------------------------------------------------------------------------ real cells
def test_cells_write_tail_and_a_finished_cell_gets_it_on_resume(tmp_path: Path) -> None:
    """A tiny real train cell and behaviour cell write tail.json / tail.npz consistent with their
    last evaluation and their dataset; with the files deleted (a folder of an older version), the
    next run computes them without training again, then skips the cell."""
    common = {"data": {"episodes": 10}, "learner": {"epochs": 1, "eval_episodes": 6}}
    train = CellSpec(algo="ma-ciqr", seed=0, **common)  # type: ignore[arg-type]
    behaviour = CellSpec(algo="online-dqn", seed=0, kind="behaviour", **common)  # type: ignore[arg-type]
    for cell in (train, behaviour):
        assert cell_module.execute_cell(cell.to_dict(), str(tmp_path))["status"] == "done"
        run_dir = tmp_path / "runs" / cell.name
        info = json.loads((run_dir / "tail.json").read_text())
        record = read_tail(run_dir)
        assert record is not None and record.episodes == 6 and info["episodes"] == 6
        env = cell.env_config()
        assert record.visit_counts.shape == (env.grid_size, env.grid_size)
        assert record.visit_counts.sum() == (env.episode_length + 1) * 6 * env.n_uavs
        # The same test episodes as the last per-epoch evaluation: CVaR_0.15 is its return_cvar.
        last = read_metrics_csv(run_dir / "metrics.csv")[-1]
        assert info["return_cvar_15"] == pytest.approx(last["return_cvar"], abs=1e-9)
        assert float(record.episode_returns.mean()) / 1000 == pytest.approx(last["return_avg"], abs=1e-9)
        (dataset,) = (tmp_path / "datasets").glob("*/dataset.h5")
        worst = dataset_card(load_dataset(dataset))["behaviour_return"]["min"]
        assert info["dataset_worst"] == pytest.approx(worst)
        assert info["worse_than_data"] == float(np.sum(record.episode_returns / 1000 < worst))
        assert set(TAIL_KEYS) <= set(info)
        assert 0.0 <= info[STUCK_KEY] <= 100.0  # recorded with the UAVs' cells
        assert cell_module.is_complete(tmp_path, cell)

    run_dir = tmp_path / "runs" / train.name
    before = (run_dir / "tail.json").read_text()
    kept = {name: (run_dir / name).stat().st_mtime_ns for name in ("metrics.csv", "policy.pt", "checkpoints/last.pt")}
    (run_dir / "tail.npz").unlink()  # either file missing: the tail is to be computed
    assert cell_module.missing_extras(run_dir, train) == ["tail"] and not cell_module.is_complete(tmp_path, train)
    (run_dir / "tail.json").unlink()
    assert cell_module.missing_extras(run_dir, train) == ["tail"]
    assert cell_module.execute_cell(train.to_dict(), str(tmp_path))["status"] == "done"
    assert (run_dir / "tail.json").read_text() == before
    assert {name: (run_dir / name).stat().st_mtime_ns for name in kept} == kept  # not trained again
    assert cell_module.execute_cell(train.to_dict(), str(tmp_path))["status"] == "skipped"


def test_cells_without_a_policy_have_no_tail(tmp_path: Path) -> None:
    """A trainer that saves no policy (the sweep fakes) and an idle cell: no tail evaluation, and
    the finished cell counts as complete."""
    (tmp_path / "datasets").mkdir()
    cell = CellSpec(algo="ma-ciqr", seed=0, learner={"epochs": 1})
    assert cell_module.execute_cell(cell.to_dict(), str(tmp_path), FakeTrainer(), fake_collect)["status"] == "done"
    run_dir = tmp_path / "runs" / cell.name
    assert not (run_dir / "tail.json").exists() and cell_module.is_complete(tmp_path, cell)
    assert read_tail(run_dir) is None
    idle = CellSpec(algo="idle", seed=0, kind="idle")
    assert cell_module.cell_outputs(idle, tmp_path / "runs" / idle.name) == ()


@pytest.mark.slow  # about 25 s: two sweeps with a process pool
def test_reproduce_reports_the_tail_and_fills_it_in_on_the_next_run(tmp_path: Path) -> None:
    """`riskmarl reproduce fig6` (tiny): the report has the tail section and its figures; a cell
    whose tail files are deleted (an older folder) is named in the rebuilt report, and the next
    `reproduce` computes them without training again."""
    from riskmarl.cli import main
    from riskmarl.experiments.reproduce import build_report

    out = tmp_path / "repro"
    tiny = ["--quick", "--seeds", "1", "--epochs", "1", "--eval-episodes", "4", "--collect-episodes", "10"]
    args = ["reproduce", "fig6", "--out", str(out), *tiny, "--workers", "1", "--no-progress"]
    assert main(args) == 0
    md = (out / "report.md").read_text()
    assert "### Fig. 6: tail diagnostics" in md and "| MA-CIQR-CVaR | " in md
    for stem in ("fig6_ecdf", "fig6_visits"):
        assert f"(fig6/tail/{stem}.png)" in md and (out / "fig6" / "tail" / f"{stem}.pdf").is_file()
    assert (out / "fig6" / "tail" / "fig6_tail.csv").is_file() and (out / "fig6" / "tail" / "fig6_tail.md").is_file()

    (run_dir,) = (out / "runs").glob("algo=ma-ciqr__*")
    (run_dir / "tail.json").unlink()
    (run_dir / "tail.npz").unlink()
    build_report(out)
    assert f"`{run_dir.name}`: the cell finished without tail.json" in (out / "report.md").read_text()
    metrics = (run_dir / "metrics.csv").stat().st_mtime_ns
    assert main(args) == 0
    assert (run_dir / "tail.json").is_file() and (run_dir / "metrics.csv").stat().st_mtime_ns == metrics
    assert (out / "report.md").read_text() == md.replace(_wall_line(md), _wall_line((out / "report.md").read_text()))


def _wall_line(md: str) -> str:
    return next(line for line in md.splitlines() if "wall time of that command" in line)
