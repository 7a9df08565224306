"""`riskmarl reproduce ablation`: the experiment's cells (five learner variants, the paper variant
shared with Table III), the effects computed from hand-made rows, and one tiny end-to-end run."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pytest
import torch
from fakes_sweep import tiny_reproduce_args

from riskmarl.cli import main
from riskmarl.errors import ConfigError
from riskmarl.experiments.cell import build_train_config
from riskmarl.experiments.registry import (
    ABLATION_VARIANTS,
    EXPERIMENT_DEFS,
    FULL,
    Setting,
    experiment_cells,
    experiment_names,
    make_cell,
    resolve_profile,
)
from riskmarl.experiments.render import RENDERERS
from riskmarl.experiments.render_ablation import ablation_effects, summary_rows

torch.set_num_threads(1)

SETTINGS = [Setting("paper-3uav", 0.06, 500.0, 200.0), Setting("paper-2uav", 0.16, 500.0, 300.0)]
ALGOS = ("ma-ccqr", "ma-ccqr-cvar")
LABELS = ["paper", "quantile-loss", "central-reward", "optimizer-reset", "all-three", "clip-observations"]


def test_the_experiment_is_data() -> None:
    exp = EXPERIMENT_DEFS["ablation"]
    assert "ablation" in experiment_names("all") and RENDERERS["ablation"].__name__ == "render_ablation"
    assert [label for label, _ in exp.variants] == LABELS
    cells = exp.cells(FULL, 3)
    assert len(cells) == 2 * 2 * 6 * 3 and len({c.name for c in cells}) == len(cells)
    assert exp.settings(FULL) == SETTINGS
    overrides = dict(ABLATION_VARIANTS)
    assert overrides["quantile-loss"] == {"quantile_loss": "published-code"}
    assert overrides["central-reward"] == {"central_reward": "per-agent"}
    assert overrides["optimizer-reset"] == {"optimizer_reset_per_batch": True}
    assert overrides["all-three"] == {
        **overrides["quantile-loss"],
        **overrides["central-reward"],
        **overrides["optimizer-reset"],
    }
    assert overrides["clip-observations"] == {"clip_observations": True}
    seen = set()
    for c in cells:
        label = exp.variant_of(c)
        assert label is not None
        seen.add((c.scenario, c.algo, label, c.seed))
        assert c.learner == {"epochs": 150, "eval_episodes": 100, **overrides[label]}
        for key, value in overrides[label].items():  # the overrides are part of the name and reach the config
            assert f"{key}=" in c.name
            assert getattr(build_train_config(c, Path("d.h5")).learner, key) == value
    assert len(seen) == 72
    # the paper variant equals Table III's cells (and the frontier's), so they run once
    table3 = {c.name: c for c in EXPERIMENT_DEFS["table3"].cells(FULL, 3)}
    paper = [c for c in cells if exp.variant_of(c) == "paper" and c.scenario == "paper-3uav"]
    assert len(paper) == 6 and all(table3[c.name] == c for c in paper)
    frontier = {c.name for c in EXPERIMENT_DEFS["frontier"].cells(FULL, 3)}
    assert {c.name for c in cells if exp.variant_of(c) == "paper" and c.scenario == "paper-2uav"} <= frontier
    merged = experiment_cells(["table3", "frontier", "ablation"], FULL, 3)
    assert len(merged) == len({c.name for c in merged}) == 5 * 3 + 1 + 3 * 3 + 72 - 6 - 6
    with pytest.raises(ConfigError):
        make_cell("ma-ccqr", 0, SETTINGS[0], FULL, learner={"epochs": 3})


def _rows(effect: dict[str, float], seeds: int = 4) -> list[dict[str, Any]]:
    """Hand-made finished rows: MA-CCQR at the first setting; a variant's average return is the
    paper's plus ``effect[label]`` (seed noise of +-0.01), its violations the paper's 5 % + 10 x it."""
    s = SETTINGS[0]
    rows = []
    for label in LABELS:
        if label not in effect:
            continue
        for seed in range(seeds):
            noise = 0.01 * (seed - (seeds - 1) / 2)
            rows.append(
                {
                    "status": "done",
                    "algo": "ma-ccqr",
                    "variant": label,
                    "seed": seed,
                    "scenario": s.scenario,
                    "fraction": s.fraction,
                    "power_weight": s.power_weight,
                    "risk_penalty": s.risk_penalty,
                    "return_avg": -1.5 + effect[label] + noise,
                    "return_cvar": -2.0 + noise,
                    "violations_pct": 5.0 + 10 * effect[label] + noise,
                    "stuck_pct": 4.0 + 2 * effect[label] + noise,
                }
            )
    return rows


def test_effects_are_computed_from_the_rows() -> None:
    rows = _rows(
        {
            "paper": 0.0,
            "quantile-loss": -0.5,
            "central-reward": 0.1,
            "optimizer-reset": 0.0,
            "all-three": -0.7,
            "clip-observations": 0.9,
        }
    )
    items = ablation_effects(rows, SETTINGS[:1], ["ma-ccqr"], ABLATION_VARIANTS)
    assert len(items) == 4
    avg, cvar, viol, stuck = items
    # the option moves the metrics most, but it is not a published-code switch: never "moved most"
    assert "clip-observations +0.9000" in avg and "moved most by **quantile-loss**" in avg
    assert "moved most by **quantile-loss** (-1.0 pp" in stuck and "clip-observations +1.8 pp" in stuck
    assert "moved most by **quantile-loss** (-0.5000" in avg and "excludes 0" in avg
    assert "all-three -0.7000" in avg and "-47 % of the paper variant's magnitude" in avg
    assert "moved most by **quantile-loss** (-5.00 pp" in viol
    assert "paper variant -2.0000, 4 runs" in cvar and "+0.0000" in cvar
    summary = summary_rows(rows, SETTINGS[:1], ["ma-ccqr"], ABLATION_VARIANTS)
    assert [r["variant"] for r in summary] == LABELS and all(r["n"] == 4 for r in summary)
    assert summary[1]["return_avg_mean"] == pytest.approx(-2.0)
    assert summary[1]["return_avg_ci_low"] < -2.0 < summary[1]["return_avg_ci_high"]
    # missing runs: not assessed, never guessed
    items = ablation_effects(_rows({"paper": 0.0, "quantile-loss": -0.5}), SETTINGS, ALGOS, ABLATION_VARIANTS)
    assert len(items) == 2 * 2 * 4
    assert "central-reward: cannot be assessed" in items[0]
    assert "largest single factor **cannot be assessed** (no runs of central-reward, optimizer-reset)" in items[0]
    assert all("**cannot be assessed** (no finished run of the paper variant)" in i for i in items[4:])


def test_reproduce_ablation_quick(tmp_path: Path) -> None:
    out = tmp_path / "ablation"
    tiny = tiny_reproduce_args(seeds=1, epochs=1)
    assert main(["reproduce", "ablation", "--out", str(out), *tiny]) == 0
    folder = out / "ablation"
    for name in ("ablation.csv", "ablation.md", "ablation.png", "ablation.pdf"):
        assert (folder / name).is_file(), name
    with open(folder / "ablation.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 2 * 2 * 6 and all(r["n"] == "1" for r in rows)
    assert {r["variant"] for r in rows} == set(LABELS)
    md = (out / "report.md").read_text()
    assert "## Published-code ablation" in md and "moved most by" in md and "tail diagnostics" in md
    cells = experiment_cells(["ablation"], resolve_profile(True, 1, 4, 10), 1)
    assert len(list((out / "runs").iterdir())) == len(cells) == 24
    assert all(r["stuck_pct_mean"] not in ("", "nan") for r in rows)  # from each cell's tail evaluation
