"""The renderer of ``riskmarl reproduce frontier``: one trained model deployed at several risk levels.

The experiment (:data:`riskmarl.experiments.registry.EXPERIMENT_DEFS` ``["frontier"]``) trains, on
the published 2-UAV setting (16 % dataset, P_risk = 300), MA-CCQR-IQN (implicit quantile head),
MA-CCQR (a fixed head of 8 quantiles over the whole distribution, xi = 1) and the paper's
MA-CCQR-CVaR (8 quantiles over the lowest xi = 0.15, acting on CVaR_0.15, eq. (19)). Every cell of
the experiment carries the extra ``frontier`` (:func:`riskmarl.experiments.cell.record_frontier`):
after training it rolls its final policy out on each measure of :data:`MEASURES` (a fixed head with
``risk_level < 1``, a *reference*, on its own measure only), on
:func:`~riskmarl.experiments.registry.frontier_episodes` test episodes (1000 in the full profile),
into its run folder's ``frontier.csv``. This renderer, like the others, runs no rollout: it joins
those rows (the artifact ``frontier/frontier.csv``), summarises them and draws the frontier.

It reports, computed from those rows, whether two claims hold:

(a) *risk control*: acting on cvar:0.1 instead of mean lowers the violations by at least
    :data:`VIOLATION_DROP` (30 %) at a cost of at most :data:`RETURN_COST` (10 %) of the average
    return (relative changes of the means over the runs, with paired bootstrap intervals);
(b) *train once, deploy at any risk*: the implicit-head model acting on the reference's measure
    (cvar:0.15) has a CVaR_0.15 of the return at least as good as the model trained for it.

Importing this module registers :func:`render_frontier` as the renderer ``frontier`` in
:data:`riskmarl.experiments.render.RENDERERS` (:mod:`riskmarl.experiments.reproduce` imports it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from riskmarl.algos import ALGORITHMS
from riskmarl.evaluate import TEST_SEED
from riskmarl.experiments import report as rp
from riskmarl.experiments.cell import run_dir_of
from riskmarl.experiments.frontier import (
    TABLE_COLUMNS,
    difference_of_means,
    paired_relative_change,
    read_frontier_csv,
    summarise,
    summary_table,
    values,
)
from riskmarl.experiments.frontier_figure import CSV_FILE, frontier_figure
from riskmarl.experiments.groups import paper_name
from riskmarl.experiments.outputs import FRONTIER_FILE
from riskmarl.experiments.registry import FRONTIER_MEASURES as MEASURES
from riskmarl.experiments.registry import frontier_episodes
from riskmarl.experiments.render_parts import (
    RENDERERS,
    Artifact,
    Context,
    CsvArtifact,
    Rendered,
    TextArtifact,
    _figure,
)
from riskmarl.experiments.render_tail import tail_section
from riskmarl.risk import parse_risk
from riskmarl.stats import Estimate

#: Claim (a): the measure of risk control and the one it is compared with.
AVERSE, NEUTRAL = "cvar:0.1", "mean"
#: Claim (a) holds if the violations fall by at least this share ...
VIOLATION_DROP = 0.30
#: ... and the average return by at most this share of its magnitude.
RETURN_COST = 0.10


def is_reference(algo: str) -> bool:
    """Whether the preset ``algo`` is a reference: a fixed head over a xi-tail (``risk_level < 1``),
    which acts on its own measure only."""
    config = ALGORITHMS[algo].config if algo in ALGORITHMS else None
    return config is not None and config.quantile_head == "fixed" and config.risk_level < 1.0


def is_implicit(algo: str) -> bool:
    return algo in ALGORITHMS and ALGORITHMS[algo].config.quantile_head == "implicit"


def frontier_rows(ctx: Context) -> tuple[list[dict[str, Any]], list[str]]:
    """The rows of every finished cell's ``frontier.csv`` (cell order), and the cells without one."""
    rows: list[dict[str, Any]] = []
    missing: list[str] = []
    for cell, row in zip(ctx.cells, ctx.rows, strict=True):
        path = run_dir_of(ctx.out, cell) / FRONTIER_FILE
        if row["status"] == "done" and path.is_file():
            rows += read_frontier_csv(path)
        else:
            missing.append(f"{cell.name}: {row['status'] if row['status'] != 'done' else 'no ' + FRONTIER_FILE}")
    return rows, missing


def _pct(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{100 * x:+.1f} %"


def _interval(est: Estimate, pct: bool = True, digits: int = 4) -> str:
    if est.n < 2 or math.isnan(est.low) or math.isnan(est.high):
        return "no interval: one run" if est.n < 2 else "no interval"
    if pct:
        return f"95 % interval [{_pct(est.low)}, {_pct(est.high)}]"
    return f"95 % interval [{est.low:+.{digits}f}, {est.high:+.{digits}f}]"


def _paired(rows: Sequence[Mapping[str, Any]], algo: str, metric: str) -> tuple[list[float], list[float]]:
    """The values of ``metric`` on :data:`AVERSE` and :data:`NEUTRAL` of the runs that have both."""
    averse, neutral = values(rows, algo, AVERSE, metric), values(rows, algo, NEUTRAL, metric)
    runs = [r for r in averse if r in neutral]
    return [averse[r] for r in runs], [neutral[r] for r in runs]


def risk_control_claim(rows: Sequence[Mapping[str, Any]], algo: str) -> str:
    """Claim (a) for ``algo``: the relative changes of violations and average return from
    :data:`NEUTRAL` to :data:`AVERSE`, with paired bootstrap intervals over the runs, and whether
    they meet the thresholds."""
    name = paper_name(algo)
    v_averse, v_neutral = _paired(rows, algo, "violations_pct")
    r_averse, r_neutral = _paired(rows, algo, "return_avg")
    n = len(v_averse)
    if n == 0:
        return f"Risk control, {name}: not measured (no run evaluated on both {NEUTRAL} and {AVERSE})."
    dv = paired_relative_change(v_averse, v_neutral)
    dr = paired_relative_change(r_averse, r_neutral)
    means = (
        f"violations {sum(v_neutral) / n:.2f} % on {NEUTRAL} and {sum(v_averse) / n:.2f} % on {AVERSE}, "
        f"relative change {_pct(dv.mean)} ({_interval(dv)}); average return {sum(r_neutral) / n:.4f} and "
        f"{sum(r_averse) / n:.4f}, relative change {_pct(dr.mean)} ({_interval(dr)}); {n} runs"
    )
    if math.isnan(dv.mean):
        return f"Risk control, {name}: {means}. **Cannot be assessed**: no violations on {NEUTRAL} to lower."
    fewer = dv.mean <= -VIOLATION_DROP
    cheap = dr.mean >= -RETURN_COST
    verdict = "**Holds**" if fewer and cheap else "**Does not hold**"
    parts = [
        f"violations {'are' if fewer else 'are not'} at least {100 * VIOLATION_DROP:.0f} % lower",
        f"the average return {'falls by at most' if cheap else 'falls by more than'} {100 * RETURN_COST:.0f} %",
    ]
    if n >= 2 and not math.isnan(dv.high) and not math.isnan(dr.low):
        inside = dv.high <= -VIOLATION_DROP and dr.low >= -RETURN_COST
        parts.append(f"the 95 % intervals {'lie entirely within' if inside else 'cross'} these thresholds")
    return f"Risk control, {name}, {AVERSE} against {NEUTRAL}: {means}. {verdict}: " + "; ".join(parts) + "."


def train_once_claim(rows: Sequence[Mapping[str, Any]], implicit: str, reference: str) -> str:
    """Claim (b): ``implicit`` acting on the reference's own measure against ``reference`` trained
    for it, by the CVaR_0.15 of the return (difference of the means over runs, bootstrap interval)."""
    own = [str(r["risk"]) for r in rows if r["role"] == "reference" and r["algo"] == reference]
    if not own:
        return f"Train once, deploy at any risk: not measured (no finished {paper_name(reference)} run)."
    risk = own[0]
    ours = list(values(rows, implicit, risk, "return_cvar").values())
    theirs = list(values(rows, reference, risk, "return_cvar", role="reference").values())
    if not ours:
        return f"Train once, deploy at any risk: not measured (no {paper_name(implicit)} run evaluated on {risk})."
    d = difference_of_means(ours, theirs)
    verdict = "**Holds**" if d.mean >= 0 else "**Does not hold**"
    return (
        f"Train once, deploy at any risk: {paper_name(implicit)} trained risk-neutrally and acting on {risk} has a "
        f"CVaR_0.15 of the return of {sum(ours) / len(ours):.4f} ({len(ours)} runs); {paper_name(reference)} trained "
        f"for {risk}: {sum(theirs) / len(theirs):.4f} ({len(theirs)} runs); difference {d.mean:+.4f} "
        f"({_interval(d, pct=False)}). {verdict}: {paper_name(implicit)}'s CVaR_0.15 is "
        f"{'at least as good' if d.mean >= 0 else 'worse'}."
    )


def render_frontier(ctx: Context) -> Rendered:
    """The frontier figure, its table, the per-run rows (the cache) and the two claims."""
    measures = [parse_risk(m) for m in MEASURES]
    episodes = frontier_episodes(ctx.profile)
    folder = ctx.folder
    rows, missing = frontier_rows(ctx)
    blocks: list[rp.Block] = []
    if not rows:
        blocks.append(rp.Para("No frontier: no cell of the experiment has finished its frontier rollouts yet."))
    artifacts: list[Artifact] = []
    summary = summarise(rows)
    table_rows = summary_table(summary, measures)
    text = rp.markdown_table(TABLE_COLUMNS, table_rows)
    if rows:
        figure = frontier_figure(summary, measures, title=f"{ctx.exp.paper} (ours): {ctx.exp.title}")
        image, artifact = _figure(
            ctx,
            figure,
            f"{ctx.exp.paper} (ours): the final policies acting greedily on each risk measure, on {episodes} test "
            f"episodes (seeds {TEST_SEED} ..); mean over training seeds with 95 % bootstrap intervals over the "
            "seeds on both axes, a model's measures connected from risk-neutral to risk-averse; stars: the "
            "fixed-xi runs on their own measure.",
        )
        blocks.append(image)
        artifacts += [
            artifact,
            CsvArtifact(f"{folder}/{CSV_FILE}", rows),
            CsvArtifact(
                f"{folder}/{ctx.exp.name}_summary.csv",
                [{"algorithm": paper_name(str(r["algo"])), **r} for r in summary],
            ),
        ]
    artifacts.append(TextArtifact(f"{folder}/{ctx.exp.name}.md", text + "\n"))
    blocks.append(
        rp.Table(
            TABLE_COLUMNS,
            table_rows,
            caption=f"Per model and risk measure: mean ± half-width of the 95 % bootstrap interval over training "
            f"seeds (returns / 1000, {episodes} test episodes per run and measure). Also in `{folder}/"
            f"{ctx.exp.name}.md`; one row per run and measure in `{folder}/{CSV_FILE}`.",
        )
    )
    algos = [a for a in ctx.exp.algos if not is_reference(a)]
    references = [a for a in ctx.exp.algos if is_reference(a)]
    items = [risk_control_claim(rows, a) for a in algos]
    items += [train_once_claim(rows, a, ref) for a in algos if is_implicit(a) for ref in references]
    blocks += [
        rp.Para(
            f"Our numbers for the two claims (computed from the rows above, not tuned; thresholds: violations at "
            f"least {100 * VIOLATION_DROP:.0f} % lower at a cost of at most {100 * RETURN_COST:.0f} % of the "
            "average return; the implicit model's CVaR_0.15 at least as good as the fixed-xi model's):"
        ),
        rp.Bullets(items),
    ]
    if missing:
        blocks += [
            rp.Para("Cells without frontier rows (run the same command again to finish them):"),
            rp.Bullets(missing[:20] + ([f"... and {len(missing) - 20} more"] if len(missing) > 20 else [])),
        ]
    tail_blocks, tail_artifacts = tail_section(ctx)
    return Rendered(blocks + tail_blocks, artifacts + tail_artifacts, text)


RENDERERS.setdefault("frontier", render_frontier)


__all__ = [
    "AVERSE",
    "MEASURES",
    "NEUTRAL",
    "RETURN_COST",
    "VIOLATION_DROP",
    "frontier_rows",
    "is_implicit",
    "is_reference",
    "render_frontier",
    "risk_control_claim",
    "train_once_claim",
]
