"""The value diagnostics section of every report: from known diagnostics.json and metrics.csv files."""

from __future__ import annotations

import json
import math
from pathlib import Path

from riskmarl.experiments import report as rp
from riskmarl.experiments.registry import EXPERIMENT_DEFS, resolve_profile
from riskmarl.experiments.render import Context, CsvArtifact
from riskmarl.experiments.render_tail import tail_section
from riskmarl.experiments.render_values import DIAGNOSTICS_FILE, cell_values, value_section
from riskmarl.io import write_metrics_csv
from riskmarl.runfolder import DIAGNOSTICS_FILE as RUN_DIAGNOSTICS_FILE
from riskmarl.runfolder import METRICS_COLUMNS


def _diagnostics(run_dir: Path, ratio: float, corr: float, iters: float, held: list[float | None] | None) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    record = {"gamma": 0.99, "value": {"transitions": 10, "value_mean": -1.0, "return_mean": -2.0, "ratio": ratio,
                                       "correlation": corr}, "updates": 100, "bellman_iterations": iters}
    if held is not None:
        record["tail"] = {"transitions": 3, "held": held}
    (run_dir / DIAGNOSTICS_FILE).write_text(json.dumps(record))


def _context(tmp_path: Path) -> Context:
    """Fig. 6 (MA-CIQR, MA-CIQR-CVaR), two seeds: MA-CIQR's have diagnostics.json, MA-CIQR-CVaR's
    seed 0 only a metrics.csv with the columns (an older run would have none), seed 1 failed."""
    exp = EXPERIMENT_DEFS["fig6"]
    profile = resolve_profile(True, epochs=2, eval_episodes=4, collect_episodes=10)
    cells = exp.cells(profile, 2)
    rows = []
    for cell in cells:
        run_dir = tmp_path / "runs" / cell.name
        status = "done"
        if cell.algo == "ma-ciqr":
            held = [0.1, 0.5, None] if cell.seed == 0 else [0.3, 0.7, 0.9]
            _diagnostics(run_dir, 1.0 + cell.seed, 0.2, 10.0, held)
        elif cell.seed == 0:
            run_dir.mkdir(parents=True)
            row = {c: 0.0 for c in METRICS_COLUMNS} | {"epoch": 1, "value_ratio": 0.04, "value_corr": -0.1,
                                                        "bellman_iters": 1.9}
            write_metrics_csv(run_dir / "metrics.csv", METRICS_COLUMNS, [row])
        else:
            status = "failed"
        rows.append({"name": cell.name, "status": status, "error": ""})
    return Context(tmp_path, exp, profile, 2, cells, rows)


def test_value_table_from_known_files(tmp_path: Path) -> None:
    assert DIAGNOSTICS_FILE == RUN_DIAGNOSTICS_FILE
    blocks, artifacts = value_section(_context(tmp_path))
    (table,) = [b for b in blocks if isinstance(b, rp.Table)]
    assert table.columns[0] == "algorithm" and table.columns[-1] == "n" and "value ratio" in table.columns
    # ratios 1 and 2: mean 1.5, a bootstrap sample's mean is 1, 1.5 or 2: the interval [1, 2]
    assert table.rows[0] == ["MA-CIQR", "1.500 ± 0.500", "0.200 ± 0.000", "10.0 ± 0.0", "0.20 ± 0.10",
                             "0.60 ± 0.10", "0.90 (n=1)", "2"]
    assert table.rows[1] == ["MA-CIQR-CVaR", "0.040 (n=1)", "-0.100 (n=1)", "1.9 (n=1)", "n/a", "n/a", "n/a", "1"]
    (csv_artifact,) = artifacts
    assert isinstance(csv_artifact, CsvArtifact) and csv_artifact.path == "fig6/values/fig6_values.csv"
    assert [r["algo"] for r in csv_artifact.rows] == ["ma-ciqr", "ma-ciqr", "ma-ciqr-cvar"]
    assert "value diagnostics" in rp.to_markdown(blocks)


def test_every_report_section_ends_with_them(tmp_path: Path) -> None:
    blocks, artifacts = tail_section(_context(tmp_path))
    headings = [b.text for b in blocks if isinstance(b, rp.Heading)]
    assert headings[-1].endswith("value diagnostics") and headings[0].endswith("tail diagnostics")
    assert any(isinstance(a, CsvArtifact) and a.path.endswith("_values.csv") for a in artifacts)


def test_cells_without_diagnostics(tmp_path: Path) -> None:
    assert cell_values(tmp_path / "nothing") is None
    old = tmp_path / "old"
    old.mkdir()
    (old / "metrics.csv").write_text("epoch,loss\n1,0.5\n")  # a run from before the columns
    assert cell_values(old) is None
    _diagnostics(tmp_path / "n1", 0.5, 0.1, 2.0, None)  # an N = 1 learner: no tail
    values = cell_values(tmp_path / "n1")
    assert values is not None and values["value_ratio"] == 0.5 and math.isnan(values["tail_held_05"])
    ctx = _context(tmp_path / "empty")
    for path in (tmp_path / "empty" / "runs").glob("*/*"):
        path.unlink()
    blocks, artifacts = value_section(ctx)
    assert artifacts == [] and "No finished cell of this experiment has value diagnostics" in rp.to_markdown(blocks)


def test_mpe_report_rows() -> None:
    from riskmarl.experiments.registry import MPE_ALGOS
    from riskmarl.experiments.render_mpe import value_rows

    algo = MPE_ALGOS[0]
    with_values = {"value_ratio": 0.8, "value_corr": 0.3, "bellman_iters": 5.0, "tail_held_05": math.nan,
                   "tail_held_10": math.nan, "tail_held_25": math.nan}
    rows = [{"algo": algo, "seed": 0, **with_values}, {"algo": algo, "seed": 1}, {"algo": "behaviour", "seed": 0}]
    assert value_rows(rows) == [[algo, "0.800 (n=1)", "0.300 (n=1)", "5.0 (n=1)", "n/a", "n/a", "n/a", "1"]]
