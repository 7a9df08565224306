"""`riskmarl reproduce frontier`: the experiment's cells (each rolls its frontier out after
training), its renderer (no rollout: it joins the cells' frontier.csv), and the two claims
computed from the rows."""

from __future__ import annotations

import csv
import re
import shutil
from pathlib import Path
from typing import Any

import pytest
import torch
from fakes_sweep import tiny_reproduce_args

import riskmarl.evaluate
from riskmarl.cli import main
from riskmarl.experiments.frontier import COLUMNS
from riskmarl.experiments.registry import (
    EXPERIMENT_DEFS,
    FRONTIER_MEASURES,
    FULL,
    experiment_names,
    frontier_episodes,
    resolve_profile,
)
from riskmarl.experiments.render import RENDERERS
from riskmarl.experiments.render_frontier import is_reference, risk_control_claim, train_once_claim
from riskmarl.experiments.reproduce import build_report

torch.set_num_threads(1)

TINY = tiny_reproduce_args(seeds=2, epochs=1)


def test_the_experiment_is_data() -> None:
    exp = EXPERIMENT_DEFS["frontier"]
    assert "frontier" in experiment_names("all") and RENDERERS["frontier"].__name__ == "render_frontier"
    profile = resolve_profile(True, 1, 4, 10)
    cells = exp.cells(profile, 2)
    algos = ("ma-ccqr-iqn", "ma-ccqr", "ma-ccqr-cvar")
    assert [(c.algo, c.seed) for c in cells] == [(a, s) for a in algos for s in (0, 1)]
    assert all(c.extras == ("frontier",) for c in cells)
    for c in exp.cells(FULL, 5):  # the published 2-UAV setting: 16 % dataset, P_risk = 300
        assert c.scenario == "paper-2uav" and c.data == {"fraction": 0.16, "episodes": 300}
        assert c.env == {"power_weight": 500.0, "risk_penalty": 300.0}
    # a small profile scales the fraction (16 % x 5, capped at 0.5)
    assert {c.data["fraction"] for c in cells} == {0.5}
    assert [a for a in exp.algos if is_reference(a)] == ["ma-ccqr-cvar"]  # read off the presets: fixed xi < 1
    assert FRONTIER_MEASURES[0] == "mean" and {"cvar:0.1", "cvar:0.15", "wang:-0.75"} <= set(FRONTIER_MEASURES)
    assert frontier_episodes(FULL) == 1000 and frontier_episodes(profile) == 40 and frontier_episodes(500) == 1000


def rows(*spec: tuple[str, str, str, float, float, float]) -> list[dict[str, Any]]:
    """Frontier rows from (run, algo, risk, violations_pct, return_avg, return_cvar); a run of
    ma-ccqr-cvar is a reference."""
    out = []
    for run, algo, risk, violations, ret, cvar in spec:
        role = "reference" if algo == "ma-ccqr-cvar" else "frontier"
        out.append(
            {"run": run, "algo": algo, "role": role, "risk": risk, "violations_pct": violations,
             "return_avg": ret, "return_cvar": cvar}
        )
    return out


def test_the_claims_are_computed_from_the_rows() -> None:
    holds = rows(
        ("a", "ma-ccqr-iqn", "mean", 10.0, -1.00, -2.0), ("a", "ma-ccqr-iqn", "cvar:0.1", 5.0, -1.05, -1.9),
        ("b", "ma-ccqr-iqn", "mean", 12.0, -1.00, -2.0), ("b", "ma-ccqr-iqn", "cvar:0.1", 6.0, -1.05, -1.9),
    )
    text = risk_control_claim(holds, "ma-ccqr-iqn")
    assert "relative change -50.0 %" in text and "relative change -5.0 %" in text and "2 runs" in text
    assert "**Holds**" in text and "lie entirely within" in text
    costly = [dict(r, return_avg=-1.2) if r["risk"] == "cvar:0.1" else r for r in holds]
    text = risk_control_claim(costly, "ma-ccqr-iqn")
    assert "**Does not hold**" in text and "falls by more than 10 %" in text and "-20.0 %" in text
    timid = [dict(r, violations_pct=r["violations_pct"] * 1.6) if r["risk"] == "cvar:0.1" else r for r in holds]
    text = risk_control_claim(timid, "ma-ccqr-iqn")  # 10 -> 8, 12 -> 9.6: 20 % fewer
    assert "violations are not at least 30 % lower" in text and "relative change -20.0 %" in text
    never = [dict(r, violations_pct=0.0) for r in holds]
    assert "**Cannot be assessed**" in risk_control_claim(never, "ma-ccqr-iqn")
    assert "not measured" in risk_control_claim(holds, "ma-ccqr")

    both = holds + rows(
        ("a", "ma-ccqr-iqn", "cvar:0.15", 7.0, -1.0, -1.5), ("b", "ma-ccqr-iqn", "cvar:0.15", 7.0, -1.0, -1.7),
        ("r", "ma-ccqr-cvar", "cvar:0.15", 5.0, -1.0, -1.7), ("s", "ma-ccqr-cvar", "cvar:0.15", 5.0, -1.0, -1.9),
    )
    text = train_once_claim(both, "ma-ccqr-iqn", "ma-ccqr-cvar")
    assert "-1.6000 (2 runs)" in text and "-1.8000 (2 runs)" in text and "difference +0.2000" in text
    assert "**Holds**" in text
    worse = [dict(r, return_cvar=-2.5) if r["risk"] == "cvar:0.15" and r["role"] == "frontier" else r for r in both]
    assert "**Does not hold**" in train_once_claim(worse, "ma-ccqr-iqn", "ma-ccqr-cvar")
    assert "not measured" in train_once_claim(holds, "ma-ccqr-iqn", "ma-ccqr-cvar")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("frontier") / "repro"
    assert main(["reproduce", "frontier", "--out", str(out), *TINY]) == 0
    return out


def read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        return list(reader.fieldnames or []), list(reader)


def test_reproduce_frontier_quick(reproduced: Path) -> None:
    out = reproduced
    header, table = read(out / "frontier" / "frontier.csv")
    assert tuple(header) == COLUMNS
    # 2 seeds x 2 models x 7 measures, and the 2 fixed-xi references on their own cvar:0.15
    assert len(table) == 2 * 2 * len(FRONTIER_MEASURES) + 2
    assert {r["episodes"] for r in table} == {"40"} and {r["seed"] for r in table} == {"0", "1"}
    assert [r["risk"] for r in table if r["role"] == "reference"] == ["cvar:0.15", "cvar:0.15"]
    assert {r["algo"] for r in table if r["role"] == "frontier"} == {"ma-ccqr-iqn", "ma-ccqr"}
    assert all(r["run"].startswith("runs/algo=") for r in table)
    md = (out / "report.md").read_text()
    assert "## Risk frontier (beyond the paper)" in md
    assert "| MA-CCQR-IQN | cvar:0.1 | 2 |" in md and "| MA-CCQR-CVaR (reference) | cvar:0.15 | 2 |" in md
    for claim in ("Risk control, MA-CCQR-IQN", "Risk control, MA-CCQR,", "Train once, deploy at any risk"):
        (line,) = [ln for ln in md.splitlines() if claim in ln]
        assert "**Holds**" in line or "**Does not hold**" in line or "**Cannot be assessed**" in line
    for name in ("frontier.png", "frontier.pdf", "frontier.md", "frontier_summary.csv"):
        assert (out / "frontier" / name).is_file(), name
    assert (out / "frontier" / "frontier.png").read_bytes().startswith(b"\x89PNG")
    for rel in re.findall(r"\]\(([^)]+)\)", md):  # every file the report links exists
        assert (out / rel).is_file(), rel


def test_the_report_runs_no_rollout_and_a_cell_without_rows_computes_only_them(
    reproduced: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "copy"
    shutil.copytree(reproduced, out)
    before = (out / "frontier" / "frontier.csv").read_text()
    md = (out / "report.md").read_text()
    rollout = riskmarl.evaluate.rollout
    calls: list[str] = []

    def counting(act, env, episodes, seed, record_positions=False):  # type: ignore[no-untyped-def]
        calls.append(getattr(act, "risk", "?"))
        return rollout(act, env, episodes=episodes, seed=seed, record_positions=record_positions)

    monkeypatch.setattr(riskmarl.evaluate, "rollout", counting)
    build_report(out)  # the renderer only reads the cells' rows
    assert calls == []
    assert (out / "frontier" / "frontier.csv").read_text() == before and (out / "report.md").read_text() == md

    # a finished cell that lost its frontier.csv (or one from before the extra): the report says so,
    # and the next reproduction rolls out only that cell's 7 measures, without training again
    (run,) = [p for p in (out / "runs").iterdir() if p.name.startswith("algo=ma-ccqr__") and p.name.endswith("=1")]
    rows_before = (run / "frontier.csv").read_text()
    metrics_before = (run / "metrics.csv").read_text()
    (run / "frontier.csv").unlink()
    build_report(out)
    assert "Cells without frontier rows" in (out / "report.md").read_text()
    checkpoint = (run / "checkpoints" / "last.pt").stat().st_mtime_ns
    assert main(["reproduce", "frontier", "--out", str(out), *TINY]) == 0  # (the cells run in worker processes)
    assert (run / "checkpoints" / "last.pt").stat().st_mtime_ns == checkpoint
    assert (run / "frontier.csv").read_text() == rows_before and (run / "metrics.csv").read_text() == metrics_before
    assert (out / "frontier" / "frontier.csv").read_text() == before
