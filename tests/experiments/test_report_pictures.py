"""The report's pictures: Fig. 6's labels and legend, its filmstrips (replayed from the actions the
seed-0 cells record, no rollout), and Table III's figure and units; from fake run folders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from riskmarl.envs import get_preset
from riskmarl.envs.animate import replay
from riskmarl.experiments import cell as cell_module
from riskmarl.experiments import outputs
from riskmarl.experiments import report as rp
from riskmarl.experiments.paper import PAPER_TABLE3
from riskmarl.experiments.plots import TrajectoryPanel, trajectories_figure
from riskmarl.experiments.registry import EXPERIMENT_DEFS, resolve_profile
from riskmarl.experiments.render import FigureArtifact, Rendered, context
from riskmarl.experiments.render_paper import render_table3, render_trajectories
from riskmarl.experiments.spec import CellSpec
from riskmarl.io import atomic_write_json, write_metrics_csv
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.policy import save_policy

torch.set_num_threads(1)

PROFILE = resolve_profile(True, epochs=2, eval_episodes=4, collect_episodes=10)
METRIC_COLUMNS = ("return_avg", "return_cvar", "violations_pct", "mean_aoi", "sum_aoi", "sum_power_w", "sum_power")


def finish_cells(out: Path, cells: list[CellSpec], value: float = -1.5) -> None:
    """Each cell finished with a one-row metrics.csv: return ``value - 0.1 seed``, CVaR 0.5 lower."""
    for cell in cells:
        run_dir = cell_module.run_dir_of(out, cell)
        run_dir.mkdir(parents=True, exist_ok=True)
        ret = value - 0.1 * cell.seed
        row = {"epoch": 2, "return_avg": ret, "return_cvar": ret - 0.5, "violations_pct": 5.0 + cell.seed}
        row.update({"mean_aoi": 5.0, "sum_aoi": 50.0, "sum_power_w": 0.01, "sum_power": 5.0})
        write_metrics_csv(run_dir / "metrics.csv", ["epoch", *METRIC_COLUMNS], [row])
        atomic_write_json(run_dir / "summary.json", {"final": row})


def rendered_text(rendered: Rendered) -> str:
    return rp.to_markdown(rendered.blocks)


# ------------------------------------------------------------------------------------------ Fig. 6
def test_fig6_has_cell_axes_and_a_legend_of_region_start_and_end() -> None:
    env = get_preset("paper-2uav").replace(cell_size_m=50.0)
    positions = np.zeros((11, 2, 2), dtype=np.int64)
    positions[:, 1] = [9, 9]
    fig = trajectories_figure(env, [TrajectoryPanel("a", positions), TrajectoryPanel("b", positions)])
    for ax in fig.axes:
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        assert texts == ["devices", "UAV 1", "UAV 2", "risk region", "start", "end"]
        assert ax.get_xlabel() == "x (cell index; one cell is L_c = 50 m)" and ax.get_ylabel() == "y (cell index)"
    handles = fig.axes[0].get_legend().legend_handles
    assert handles[4].get_marker() == "o" and handles[5].get_marker() == "s"  # the path's start and end markers


def fake_fig6(out: Path, with_actions: bool = True) -> list[CellSpec]:
    """Fig. 6's cells (2 seeds) finished; the seed-0 ones with a trajectory.npz of an episode of
    random actions (environment seed 5)."""
    cells = EXPERIMENT_DEFS["fig6"].cells(PROFILE, 2)
    finish_cells(out, cells)
    for k, cell in enumerate(c for c in cells if c.seed == 0):
        env = cell.env_config()
        actions = np.random.default_rng(k).integers(0, env.n_actions, size=(env.episode_length, env.n_uavs))
        episode = replay(env, 5, actions)
        arrays = {"positions": episode.positions, "in_risk_region": episode.in_risk_region, "seed": np.int64(5)}
        if with_actions:
            arrays["actions"] = episode.actions
        np.savez(cell_module.run_dir_of(out, cell) / outputs.TRAJECTORY_FILE, **arrays)
    return cells


def refuse_rollouts(monkeypatch: pytest.MonkeyPatch) -> None:
    import riskmarl.evaluate

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a rollout ran while the report was rendered")

    monkeypatch.setattr(riskmarl.evaluate, "rollout", refuse)


def test_fig6_section_has_a_filmstrip_per_algorithm(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_fig6(tmp_path)
    refuse_rollouts(monkeypatch)
    rendered = render_trajectories(context(tmp_path, "fig6", PROFILE, 2))
    images = [b.png for b in rendered.blocks if isinstance(b, rp.Image)]
    assert images[:3] == ["fig6/fig6.png", "fig6/fig6_filmstrip_ma-ciqr.png", "fig6/fig6_filmstrip_ma-ciqr-cvar.png"]
    strips = {a.stem: a.figure for a in rendered.artifacts if isinstance(a, FigureArtifact) and "filmstrip" in a.stem}
    assert set(strips) == {"fig6/fig6_filmstrip_ma-ciqr", "fig6/fig6_filmstrip_ma-ciqr-cvar"}
    figure = strips["fig6/fig6_filmstrip_ma-ciqr"]
    frames = [ax for ax in figure.axes if ax.get_title()]
    assert [ax.get_title().split(":")[0] for ax in frames] == [f"step {s}" for s in (0, 20, 40, 60, 80, 100)]
    text = rendered_text(rendered)
    assert "replayed from the actions its cell recorded" in text and "average return / 1000" in text
    assert "| average return / 1000 | CVaR_0.15 return / 1000 |" in rendered.table  # what the terminal prints


def test_fig6_without_recorded_actions_says_how_to_get_the_filmstrip(tmp_path: Path) -> None:
    fake_fig6(tmp_path, with_actions=False)
    rendered = render_trajectories(context(tmp_path, "fig6", PROFILE, 2))
    images = [b.png for b in rendered.blocks if isinstance(b, rp.Image)]
    assert "fig6/fig6.png" in images and not any("filmstrip" in png for png in images)
    text = rendered_text(rendered)
    assert text.count("no filmstrip: its `trajectory.npz` was recorded by an older version, without the actions") == 2


def test_fig6_filmstrip_of_a_file_that_does_not_replay_is_refused(tmp_path: Path) -> None:
    cells = fake_fig6(tmp_path)
    path = cell_module.run_dir_of(tmp_path, cells[0]) / outputs.TRAJECTORY_FILE
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["positions"] = (arrays["positions"] + 1) % 10  # not the cells the actions lead to
    np.savez(path, **arrays)
    rendered = render_trajectories(context(tmp_path, "fig6", PROFILE, 2))
    assert "does not give its recorded cells" in rendered_text(rendered)
    assert sum("filmstrip" in b.png for b in rendered.blocks if isinstance(b, rp.Image)) == 1


def test_the_trajectory_extra_records_actions_that_replay_its_episode(tmp_path: Path) -> None:
    torch.manual_seed(0)
    (cell,) = [c for c in EXPERIMENT_DEFS["fig6"].cells(PROFILE, 1) if c.algo == "ma-ciqr"]
    env = cell.env_config()
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    net = AgentMLP(NetSpec(env.n_uavs, env.state_dim, env.n_actions, n_quantiles=2, hidden=(8,)))
    save_policy(run_dir / outputs.POLICY_FILE, net, env)
    outputs.record_trajectory(cell, run_dir)
    with np.load(run_dir / outputs.TRAJECTORY_FILE) as data:
        assert data["actions"].shape == (env.episode_length, env.n_uavs)
        episode = replay(env, int(data["seed"]), data["actions"])
        np.testing.assert_array_equal(episode.positions, data["positions"])
        np.testing.assert_array_equal(episode.in_risk_region, data["in_risk_region"])


# ---------------------------------------------------------------------------------------- Table III
def test_table3_section_has_a_figure_and_no_bullets_that_repeat_the_table(tmp_path: Path) -> None:
    exp = EXPERIMENT_DEFS["table3"]
    cells = exp.cells(PROFILE, 2)
    finish_cells(tmp_path, cells)
    rendered = render_table3(context(tmp_path, "table3", PROFILE, 2))
    (image,) = [b for b in rendered.blocks if isinstance(b, rp.Image) and b.png == "table3/table3.png"]
    assert "divided by 1000" in image.caption and image.links == ["table3/table3.png", "table3/table3.pdf"]
    (figure,) = [a.figure for a in rendered.artifacts if isinstance(a, FigureArtifact) and a.stem == "table3/table3"]
    returns, cvar, violations = figure.axes
    assert [returns.get_title(), cvar.get_title(), violations.get_title()] == [
        "average return / 1000",
        "CVaR_0.15 return / 1000",
        "violations %",
    ]
    labels = [t.get_text() for t in returns.get_yticklabels()]
    assert labels == ["MA-DQN (online)", "MA-DCQN", "MA-QR-DCQN", "MA-CCQL", "MA-CCQR", "MA-CCQR-CVaR"]
    # Ours: -1.5 and -1.6 over two seeds (mean -1.55), the behaviour row one run (-1.5); the paper's beside.
    dots = sorted(float(line.get_xdata()[0]) for line in returns.lines if line.get_marker() == "o")
    assert dots == pytest.approx([-1.55] * 5 + [-1.5])
    diamonds = sorted(float(line.get_xdata()[0]) for line in returns.lines if line.get_marker() == "D")
    assert diamonds == sorted(v[0] for v in PAPER_TABLE3.values())

    (table,) = [b for b in rendered.blocks if isinstance(b, rp.Table)][:1]
    assert table.columns[1] == "average return / 1000" and table.columns[4] == "CVaR_0.15 return / 1000"
    assert "Returns are the test return divided by 1000" in table.caption
    assert "| average return / 1000 | paper | Δ | CVaR_0.15 return / 1000 |" in rendered.table  # the terminal's
    text = rendered_text(rendered)
    assert "Where our results differ" not in text and "% of the paper's" not in text  # no bullet per value
    assert "The paper's value lies inside our 95 % interval for" in text
    claims = next(b for b in rendered.blocks if isinstance(b, rp.Bullets) and "MA-CCQR-CVaR" in b.items[-1])
    assert len(claims.items) == 5 and all("**" in item for item in claims.items)  # each claim keeps its verdict
