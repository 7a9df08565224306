"""Figures are written as PNG and PDF; reports render the same blocks to Markdown and HTML."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from riskmarl.envs import resolve
from riskmarl.experiments import report as rp
from riskmarl.experiments.aggregate import Curve
from riskmarl.experiments.plots import (
    CurvePanel,
    TradeoffPoint,
    TrajectoryPanel,
    plot_curves,
    plot_tradeoff,
    plot_trajectories,
)
from riskmarl.stats import Estimate


def assert_figure(paths: list[Path]) -> None:
    assert [p.suffix for p in paths] == [".png", ".pdf"]
    assert paths[0].read_bytes().startswith(b"\x89PNG") and paths[0].stat().st_size > 5000
    assert paths[1].read_bytes().startswith(b"%PDF") and paths[1].stat().st_size > 1000


def test_plots_write_png_and_pdf(tmp_path: Path) -> None:
    e = np.arange(1.0, 6.0)
    c = Curve("MA-CCQR", e, -2 + 0.1 * e, -2.2 + 0.1 * e, -1.8 + 0.1 * e, 3)
    one = Curve("MA-CCQL", e, -3 + 0.0 * e, np.full(5, np.nan), np.full(5, np.nan), 1)
    assert_figure(plot_curves([CurvePanel("a", [("ma-ccqr", c), ("ma-ccql", one)])], tmp_path / "curves", "return"))
    points = [
        TradeoffPoint(lam, Estimate(0.01 * i, 0.0, 0.02 * i, 3), Estimate(400 - 10 * i, 390 - 10 * i, 410, 3))
        for i, lam in enumerate((100.0, 500.0, 1000.0), start=1)
    ]
    assert_figure(plot_tradeoff([("ma-ciqr", "MA-CIQR", points)], tmp_path / "trade", idle=(0.0, 514.9)))
    env = resolve("paper-2uav")
    pos = np.zeros((101, 2, 2), dtype=np.int64)
    pos[:, 1] = [9, 9]
    assert_figure(plot_trajectories(env, [TrajectoryPanel("t", pos)], tmp_path / "traj"))


def test_markdown_and_html_render_the_same_blocks(tmp_path: Path) -> None:
    blocks: list[rp.Block] = [
        rp.Heading("Table <III>", 2),
        rp.Para("uses `a|b` and **bold**"),
        rp.Table(["x", "y|z"], [["1", "<2>"]], caption="cap"),
        rp.Image("f/fig.png", "caption", links=["f/fig.png", "f/fig.pdf"]),
        rp.Code("riskmarl reproduce table3 --quick"),
    ]
    md, html = rp.write_report(blocks, tmp_path, title="t")
    text = md.read_text()
    assert "## Table <III>" in text and "| x | y\\|z |" in text and "![caption](f/fig.png)" in text
    assert "[PDF](f/fig.pdf)" in text and "```\nriskmarl reproduce table3 --quick\n```" in text
    page = html.read_text()
    assert "<h2>Table &lt;III&gt;</h2>" in page and "<code>a|b</code>" in page and "<strong>bold</strong>" in page
    assert "<td>&lt;2&gt;</td>" in page and '<img src="f/fig.png"' in page and 'href="f/fig.pdf"' in page
    assert rp.referenced_files(blocks) == ["f/fig.png", "f/fig.png", "f/fig.pdf"]
