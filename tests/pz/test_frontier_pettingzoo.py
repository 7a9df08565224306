"""`riskmarl frontier` of PettingZoo runs: a figure with data and the env's units when the env has
no violations, strict JSON, violations only where an info key defines them."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest
from pz_policy_helpers import saved_run, spread_spec

from riskmarl.cli import main


def test_frontier_of_a_pettingzoo_run_draws_the_returns(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import riskmarl.experiments.plots as plots

    run = saved_run(tmp_path / "run", spread_spec(), head="implicit", algo="ma-ccqr-iqn")
    figures: list[Any] = []
    save = plots.save

    def keep(fig: Any, stem: Path) -> Any:
        figures.append(fig)
        return save(fig, stem)

    monkeypatch.setattr(plots, "save", keep)
    out = tmp_path / "fr"
    argv = ["frontier", str(run), "--risk", "mean,cvar:0.5,cvar:0.1", "--episodes", "3", "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "no violations:" in printed and "the figure shows the returns against the risk measure" in printed
    assert "returns in the env's own units" in printed
    (fig,) = figures
    with_data = [ax for ax in fig.axes if any(len(line.get_xdata()) > 0 for line in ax.lines)]
    assert len(with_data) == 2
    for ax in fig.axes:
        labels = " ".join([ax.get_xlabel(), ax.get_ylabel(), ax.get_title()])
        assert "/ 1000" not in labels and "UAV" not in labels and "risk region" not in labels
    assert (out / "frontier.png").stat().st_size > 0
    with open(out / "frontier.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 3 and all(r["violations_pct"] == "" for r in rows)  # empty, not "nan"
    assert "nan" not in (out / "frontier.csv").read_text().lower()
    # --json: strict JSON, the missing violations left out
    assert main([*argv, "--no-progress", "--json"]) == 0
    text = capsys.readouterr().out
    data = json.loads(text, parse_constant=lambda name: pytest.fail(f"{name} in --json"))
    assert len(data["rows"]) == 3 and all("violations_pct" not in r for r in data["rows"])
