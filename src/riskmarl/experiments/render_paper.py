"""The renderers of the paper's figures and Table III: Figs. 4 and 7 (``curves``), Figs. 5 and 8
(``tradeoff``), Fig. 6 (``trajectories``) and Table III (``table3``), registered in
:data:`riskmarl.experiments.render.RENDERERS`.

Each reads the finished run folders through its :class:`~riskmarl.experiments.render.Context` and
returns report blocks and artifacts (:mod:`riskmarl.experiments.render`), ending with the tail
diagnostics (:func:`riskmarl.experiments.render_tail.tail_section`). No rollout runs here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from riskmarl.algos import ALGORITHMS
from riskmarl.envs import resolve
from riskmarl.experiments import report as rp
from riskmarl.experiments.aggregate import Curve, curve
from riskmarl.experiments.cell import run_dir_of
from riskmarl.experiments.groups import CENTRAL_OF, CONSERVATIVE_QUANTILE_INDEPENDENT, PLAIN_INDEPENDENT
from riskmarl.experiments.outputs import TRAJECTORY_FILE
from riskmarl.experiments.paper import PAPER_TABLE3
from riskmarl.experiments.plots import (
    CurvePanel,
    IntervalPanel,
    IntervalRow,
    TradeoffPoint,
    TrajectoryPanel,
    curves_figure,
    interval_figure,
    tradeoff_figure,
    trajectories_figure,
)
from riskmarl.experiments.registry import Setting
from riskmarl.experiments.render_parts import (  # the renderers' shared parts
    RENDERERS,
    Artifact,
    Context,
    CsvArtifact,
    FigureArtifact,
    Rendered,
    TextArtifact,
    _est,
    _figure,
    _find,
    _label,
    _summary_table,
    convergence_epoch,
)
from riskmarl.experiments.render_tail import tail_section
from riskmarl.experiments.spec import BEHAVIOUR_ALGO, CellSpec
from riskmarl.stats import Estimate


# ---------------------------------------------------------------------------------- renderers
def render_curves(ctx: Context) -> Rendered:
    """Figs. 4 and 7: return per epoch (mean and band over seeds), one panel per dataset size."""
    settings = ctx.exp.settings(ctx.profile)
    panels = []
    conv_rows: list[list[str]] = []
    curves_by: dict[tuple[str, float], Curve] = {}
    for s in settings:
        items = []
        for algo in ctx.exp.algos:
            c = curve(_label(algo), ctx.runs(algo, s), "return_avg")
            items.append((algo, c))
            curves_by[(algo, s.fraction)] = c
            if c.n:
                conv_rows.append(
                    [
                        _label(algo),
                        f"{100 * s.fraction:g} %",
                        f"{c.mean[-1]:.4f}",
                        f"{float(np.max(c.mean)):.4f}",
                        f"{convergence_epoch(c):g}",
                    ]
                )
        panels.append(CurvePanel(f"{s.scenario}, {100 * s.fraction:g} % dataset, P_risk = {s.risk_penalty:g}", items))
    figure = curves_figure(panels, ylabel="average test return / 1000", suptitle=f"{ctx.exp.paper} (ours)")
    image, fig_artifact = _figure(
        ctx,
        figure,
        f"{ctx.exp.paper} (ours): average test return over {ctx.profile.eval_episodes} test "
        "episodes after each epoch, divided by 1000; mean over seeds with its 95 % bootstrap band.",
    )
    extra = ("fraction",) if len(settings) > 1 else ()
    table, table_artifacts = _summary_table(ctx, settings, extra)
    blocks: list[rp.Block] = [
        image,
        table,
        rp.Table(
            ["algorithm", "dataset", "final return", "best return", "converged at epoch"],
            conv_rows,
            caption="Convergence of the mean curve: the first epoch from which it stays within 5 % of its range "
            "of its final level (mean of the last 10 % of epochs).",
        ),
    ]
    blocks += _curve_comparison(ctx, settings, curves_by)
    tail_blocks, tail_artifacts = tail_section(ctx)
    return Rendered(
        blocks + tail_blocks,
        [fig_artifact, *table_artifacts, *tail_artifacts],
        rp.markdown_table(table.columns, table.rows),
    )


def _curve_comparison(
    ctx: Context, settings: Sequence[Setting], curves: dict[tuple[str, float], Curve]
) -> list[rp.Block]:
    items: list[str] = []
    summary = ctx.summary()
    if any(a in CENTRAL_OF.values() for a in ctx.exp.algos):  # Fig. 7: each pair of training styles
        for s in settings:
            for ind, cen in CENTRAL_OF.items():
                e_ind = _est(_find(summary, ind, s), "return_avg")
                e_cen = _est(_find(summary, cen, s), "return_avg")
                if e_ind.n and e_cen.n:
                    items.append(
                        f"{100 * s.fraction:g} %: {_label(cen)} minus {_label(ind)} final return: "
                        f"{e_cen.mean - e_ind.mean:+.4f}"
                    )
    else:  # Fig. 4: conservative against non-conservative independent learners
        s = settings[0]
        finals = {a: _est(_find(summary, a, s), "return_avg") for a in ctx.exp.algos}
        conservative = [a for a in ctx.exp.algos if a not in PLAIN_INDEPENDENT]
        cons = [a for a in conservative if finals[a].n]
        base = [a for a in PLAIN_INDEPENDENT if a in finals and finals[a].n]
        if cons and base:
            worst_cons = min(cons, key=lambda a: finals[a].mean)
            best_base = max(base, key=lambda a: finals[a].mean)
            gap = finals[worst_cons].mean - finals[best_base].mean
            items.append(
                f"Final return of the weakest conservative algorithm ({_label(worst_cons)}) minus that of the best "
                f"non-conservative one ({_label(best_base)}): {gap:+.4f} (the paper: positive, the non-conservative "
                "ones fail)."
            )
        # The quantile learners first: the paper's claim names them first.
        quantile_first = [a for a in conservative if a in CONSERVATIVE_QUANTILE_INDEPENDENT]
        for a in quantile_first + [a for a in conservative if a not in quantile_first]:
            c = curves.get((a, s.fraction))
            if c is not None and c.n:
                items.append(
                    f"{_label(a)} converges at epoch {convergence_epoch(c):g} by our measure "
                    f"(the paper: about 30 for MA-CIQR and MA-CIQR-CVaR, slower for MA-CIQL)."
                )
    if not items:
        return []
    return [rp.Para("Our numbers for the paper's claims (computed, not tuned):"), rp.Bullets(items)]


def render_tradeoff(ctx: Context) -> Rendered:
    """Figs. 5 and 8: sum-AoI against sum-power over the lambda sweep, with the idle point that the
    experiment's idle cell measured."""
    settings = ctx.exp.settings(ctx.profile)
    summary = ctx.summary()
    series = []
    for algo in ctx.exp.algos:
        points = []
        for s in settings:
            row = _find(summary, algo, s)
            if row is not None:
                points.append(TradeoffPoint(s.power_weight, _est(row, "sum_power_w"), _est(row, "sum_aoi")))
        series.append((algo, _label(algo), points))
    env = resolve(settings[0].scenario)
    idle = ctx.idle_point(settings[0].scenario)
    figure = tradeoff_figure(series, idle=idle, title=f"{ctx.exp.paper} (ours): {ctx.exp.title}")
    image, fig_artifact = _figure(
        ctx,
        figure,
        f"{ctx.exp.paper} (ours): time-averaged sum-AoI against sum-power (W) of the final "
        "policies, one point per lambda (mean over seeds, 95 % bootstrap intervals as error bars); the star "
        "is the idle point.",
    )
    table, table_artifacts = _summary_table(ctx, settings, ("power_weight", "risk_penalty"))
    # Which algorithm has the best average return (the objective the reward weighs) at each lambda.
    wins: dict[str, int] = {}
    for s in settings:
        cands = [(a, _est(_find(summary, a, s), "return_avg")) for a in ctx.exp.algos]
        cands = [(a, e) for a, e in cands if e.n]
        if cands:
            best = max(cands, key=lambda ae: ae[1].mean)[0]
            wins[best] = wins.get(best, 0) + 1
    items = [f"Best average return at {n} of {len(settings)} lambda values: {_label(a)}" for a, n in wins.items()]
    m = env.n_devices
    if idle is None:
        items.append("Idle point: not measured (its idle cell has not finished).")
    else:
        items.append(
            f"Idle point measured on the test episodes: sum-power {idle[0]:g} W, sum-AoI {idle[1]:.1f}. The paper "
            f"describes it as the maximum AoI, M x A_max = {m * env.aoi_max}; ours is lower because every episode "
            f"starts with AoI 1 and lasts {env.episode_length} steps, so the time-averaged sum-AoI of never serving "
            f"is M x mean(min(t + 1, A_max)) = {idle[1]:.1f}."
        )
    pairs = [(ind, CENTRAL_OF[ind]) for ind in ctx.exp.algos if CENTRAL_OF.get(ind) in ctx.exp.algos]
    for ind, cen in pairs:  # Fig. 8: each pair of training styles
        diffs = [
            _est(_find(summary, cen, s), "return_avg").mean - _est(_find(summary, ind, s), "return_avg").mean
            for s in settings
        ]
        diffs = [d for d in diffs if not math.isnan(d)]
        if diffs:
            items.append(
                f"{_label(cen)} minus {_label(ind)} average return, mean over lambda: {float(np.mean(diffs)):+.4f}"
            )
    blocks: list[rp.Block] = [
        image,
        table,
        rp.Para("Our numbers for the paper's claims (computed, not tuned):"),
        rp.Bullets(items),
    ]
    tail_blocks, tail_artifacts = tail_section(ctx)
    return Rendered(
        blocks + tail_blocks,
        [fig_artifact, *table_artifacts, *tail_artifacts],
        rp.markdown_table(table.columns, table.rows),
    )


def _filmstrip(ctx: Context, cell: CellSpec, data: Any, positions: np.ndarray) -> tuple[rp.Image, FigureArtifact] | str:
    """The filmstrip of a seed-0 cell's recorded episode (``trajectory.npz``), replayed from its
    recorded actions (:func:`riskmarl.envs.animate.replay`: the environment, not the policy, so no
    rollout), or why there is none."""
    # lazy: import cost: matplotlib only where a figure is drawn
    from riskmarl.envs.animate import default_steps, filmstrip_figure, replay

    label = _label(cell.algo)
    if "actions" not in data.files:
        return (
            f"{label}: no filmstrip: its `{TRAJECTORY_FILE}` was recorded by an older version, without the actions; "
            "delete the file and run the same command again to record it (without training again)"
        )
    seed = int(data["seed"]) if "seed" in data.files else None
    episode = replay(cell.env_config(), seed, data["actions"]) if seed is not None else None
    if episode is None or not np.array_equal(episode.positions, positions):
        return (
            f"{label}: no filmstrip: replaying the recorded actions of `{TRAJECTORY_FILE}` does not give its recorded "
            "cells (a file of another version of the environment?); delete it and run the same command again"
        )
    steps = default_steps(episode.steps)
    title = f"{ctx.exp.paper} (ours), {label} (seed 0): the first test episode (seed {seed})"
    figure = filmstrip_figure([episode], steps, title=title, row_labels=[label])
    caption = (
        f"{ctx.exp.paper} (ours), {label}: the same episode as a filmstrip at steps {', '.join(map(str, steps))}, "
        "replayed from the actions its cell recorded. Devices are shaded and numbered by their AoI; a line joins "
        "each UAV to the device it serves at that step; a red star marks a UAV that draws the risk penalty at that "
        f"step; each frame's header gives the return so far (the test return / 1000: the episode's is "
        f"{episode.test_return:.4f}) and the risk events so far (`riskmarl render` draws any policy so, "
        "docs/visualisation.md)."
    )
    return _figure(ctx, figure, caption, f"{ctx.folder}/{ctx.exp.name}_filmstrip_{cell.algo}")


def render_trajectories(ctx: Context) -> Rendered:
    """Fig. 6: the first test episode of the seed-0 policies, as their cells recorded it
    (``trajectory.npz``), and the same episodes as filmstrips (one per algorithm)."""
    # lazy: import cost: torch and h5py only where this runs, not at start-up
    from riskmarl.evaluate import TEST_SEED

    s = ctx.exp.settings(ctx.profile)[0]
    env = resolve(s.scenario, power_weight=s.power_weight, risk_penalty=s.risk_penalty)
    panels = []
    items = []
    strips: list[tuple[rp.Image, FigureArtifact]] = []
    notes: list[str] = []
    for algo in ctx.exp.algos:
        cell = next((c for c in ctx.cells if c.algo == algo and c.seed == 0), None)
        path = run_dir_of(ctx.out, cell) / TRAJECTORY_FILE if cell is not None else None
        if cell is None or path is None or not path.is_file():
            items.append(f"{_label(algo)}: no finished seed-0 policy")
            continue
        with np.load(path) as data:
            positions, in_risk = data["positions"], data["in_risk_region"]  # [T + 1, I, 2], [T, I]
            strip = _filmstrip(ctx, cell, data, positions)
        steps_in = int(in_risk.any(axis=1).sum())
        panels.append(
            TrajectoryPanel(
                f"{_label(algo)} (seed 0): {steps_in} of {in_risk.shape[0]} steps in the risk region", positions
            )
        )
        if isinstance(strip, str):
            notes.append(strip)
        else:
            strips.append(strip)
    blocks: list[rp.Block] = []
    artifacts: list[Artifact] = []
    if panels:
        image, fig_artifact = _figure(
            ctx,
            trajectories_figure(env, panels, suptitle=f"{ctx.exp.paper} (ours)"),
            f"{ctx.exp.paper} (ours): the first test episode (seed {TEST_SEED}) of "
            "each seed-0 policy; shaded: risk region, crosses: devices, circle: start, square: end; axes in cells "
            f"of L_c = {env.cell_size_m:g} m.",
        )
        blocks.append(image)
        artifacts.append(fig_artifact)
    for strip_image, strip_artifact in strips:
        blocks.append(strip_image)
        artifacts.append(strip_artifact)
    if notes:
        blocks.append(rp.Bullets(notes))
    table, table_artifacts = _summary_table(ctx, [s])
    artifacts += table_artifacts
    blocks.append(table)
    summary = ctx.summary()
    neutral, averse = ctx.exp.algos[0], ctx.exp.algos[1]
    a, b = _est(_find(summary, neutral, s), "violations_pct"), _est(_find(summary, averse, s), "violations_pct")
    if a.n and b.n:
        items.append(
            f"Violations (time steps with a UAV in the risk region, over all test episodes and seeds): "
            f"{_label(neutral)} {a.format(2, ' %')}, {_label(averse)} {b.format(2, ' %')}; difference "
            f"{b.mean - a.mean:+.2f} points (the paper: the CVaR policy avoids the region)."
        )
    if items:
        blocks += [rp.Para("Our numbers for the paper's claims (computed, not tuned):"), rp.Bullets(items)]
    tail_blocks, tail_artifacts = tail_section(ctx)
    return Rendered(blocks + tail_blocks, artifacts + tail_artifacts, rp.markdown_table(table.columns, table.rows))


#: The metrics of Table III, their labels (the column titles; returns in the paper's unit, / 1000)
#: and their digits.
TABLE3_METRICS = (
    ("return_avg", "average return / 1000", 4),
    ("return_cvar", "CVaR_0.15 return / 1000", 4),
    ("violations_pct", "violations %", 2),
)


def _table3_image(ctx: Context, algos: Sequence[str], s: Setting) -> tuple[rp.Image, FigureArtifact]:
    """Table III as a figure: per metric, our mean and 95 % interval per algorithm beside the paper's value."""
    summary = ctx.summary()
    xlabels = ("test return / 1000", "CVaR_0.15 of the test return / 1000", "% of test steps with a UAV in the region")
    panels = [
        IntervalPanel(
            label,
            xlabel,
            [IntervalRow(a, _label(a), _est(_find(summary, a, s), metric), PAPER_TABLE3[a][k]) for a in algos],
        )
        for k, ((metric, label, _), xlabel) in enumerate(zip(TABLE3_METRICS, xlabels, strict=True))
    ]
    figure = interval_figure(panels, reference_label="the paper's Table III", suptitle=f"{ctx.exp.paper} (ours)")
    caption = (
        f"{ctx.exp.paper} (ours) as a figure: per algorithm, our mean over training seeds (dot) with its 95 % "
        "bootstrap interval (bar; none for the one online MA-DQN behaviour policy) beside the paper's value "
        "(hollow diamond). Returns are the test return divided by 1000, as in the paper."
    )
    return _figure(ctx, figure, caption)


def render_table3(ctx: Context) -> Rendered:
    """Table III: ours (mean ± CI over seeds) beside the paper's values, with the differences, and
    the same as a figure (:func:`_table3_image`)."""
    s = ctx.exp.settings(ctx.profile)[0]
    summary = ctx.summary()
    algos = [BEHAVIOUR_ALGO, *ctx.exp.algos]
    columns = [
        "algorithm",
        "average return / 1000",
        "paper",
        "Δ",
        "CVaR_0.15 return / 1000",
        "paper",
        "Δ",
        "violations %",
        "paper",
        "Δ",
        "n",
    ]
    md_rows: list[list[str]] = []
    csv_rows: list[dict[str, Any]] = []
    metrics = tuple(m for m, _, _ in TABLE3_METRICS)
    inside: list[str] = []  # (algorithm, metric) pairs whose published value is inside our interval
    assessed = 0
    for algo in algos:
        row = _find(summary, algo, s)
        paper = PAPER_TABLE3[algo]
        cells_md = [_label(algo)]
        record: dict[str, Any] = {"algorithm": _label(algo), "algo": algo, "n": row["n"] if row else 0}
        for (metric, label, digits), published in zip(TABLE3_METRICS, paper, strict=True):
            est = _est(row, metric)
            delta = est.mean - published
            cells_md += [est.format(digits), f"{published:.{digits}f}", f"{delta:+.{digits}f}" if est.n else "n/a"]
            record.update(
                {
                    f"{metric}_mean": est.mean,
                    f"{metric}_ci_low": est.low,
                    f"{metric}_ci_high": est.high,
                    f"{metric}_paper": published,
                    f"{metric}_diff": delta,
                }
            )
            if est.n >= 2:
                assessed += 1
                if est.contains(published):
                    inside.append(f"{_label(algo)} {label.removesuffix(' / 1000')}")
        cells_md.append(str(record["n"]))
        md_rows.append(cells_md)
        csv_rows.append(record)
    text = rp.markdown_table(columns, md_rows)
    artifacts: list[Artifact] = [
        CsvArtifact(f"{ctx.folder}/table3.csv", csv_rows),
        TextArtifact(f"{ctx.folder}/table3.md", text + "\n"),
    ]
    ours_order = sorted(
        (a for a in algos if _find(summary, a, s)), key=lambda a: -_est(_find(summary, a, s), "return_avg").mean
    )
    paper_order = sorted(algos, key=lambda a: -PAPER_TABLE3[a][0])
    image, fig_artifact = _table3_image(ctx, algos, s)
    artifacts.append(fig_artifact)
    agreement = (
        f"The paper's value lies inside our 95 % interval for {len(inside)} of the {assessed} values with an "
        "interval" + (f": {', '.join(inside)}." if inside else ".")
    )
    blocks: list[rp.Block] = [
        rp.Table(
            columns,
            md_rows,
            caption="Table III, ours (mean ± half-width of the 95 % bootstrap interval over "
            "training seeds; the online MA-DQN row is the one behaviour policy that collected the dataset, "
            "so it has no interval) beside the paper's values; Δ = ours - paper. Returns are the test return "
            "divided by 1000, the paper's unit. Also in `table3/table3.csv`.",
        ),
        image,
        rp.Para(agreement),
        rp.Para(
            "Ranking by average return, ours: "
            + " > ".join(_label(a) for a in ours_order)
            + "; the paper's: "
            + " > ".join(_label(a) for a in paper_order)
            + "."
        ),
        rp.Para("Which of the paper's claims about Table III our numbers support (computed from the table above):"),
        rp.Bullets(table3_claims({(a, m): _est(_find(summary, a, s), m) for a in ctx.exp.algos for m in metrics})),
    ]
    tail_blocks, tail_artifacts = tail_section(ctx)
    return Rendered(blocks + tail_blocks, artifacts + tail_artifacts, text)


def _claim(
    text: str, better: Sequence[tuple[str, Estimate]], worse: Sequence[tuple[str, Estimate]], higher: bool
) -> str:
    """``text`` with its verdict: supported when every ``better`` mean beats every ``worse`` mean
    (higher, or lower with ``higher=False``), and whether the 95 % intervals separate too."""
    if not better or not worse or any(e.n == 0 for _, e in (*better, *worse)):
        return f"{text}: **cannot be assessed** (an algorithm has no finished run)"
    sign = 1.0 if higher else -1.0
    worst_better = min(better, key=lambda x: sign * x[1].mean)
    best_worse = max(worse, key=lambda x: sign * x[1].mean)
    means = (
        f"{_label(worst_better[0])} {worst_better[1].mean:.4g} against "
        f"{_label(best_worse[0])} {best_worse[1].mean:.4g}"
    )
    if sign * worst_better[1].mean <= sign * best_worse[1].mean:
        return f"{text}: **not supported** ({means})"
    a, b = worst_better[1], best_worse[1]
    apart = (a.low > b.high) if higher else (a.high < b.low)
    seeds = min(a.n, b.n)
    if seeds < 3:
        strength = f"by the means ({seeds} seed{'s' if seeds != 1 else ''}: too few for an interval to mean much)"
    else:
        strength = "beyond the 95 % intervals" if apart else "by the means; the 95 % intervals overlap"
    return f"{text}: **supported**, {strength} ({means})"


def table3_claims(est: dict[tuple[str, str], Estimate]) -> list[str]:
    """The paper's claims about Table III, each with the verdict our estimates give (``est`` maps
    ``(algo, metric)`` to the estimate over seeds): conservative above non-conservative, the
    centralised quantile learners above MA-CCQL, and MA-CCQR-CVaR's lowest violations, largest
    CVaR_0.15 and better average return than MA-CCQR."""
    algos = list(dict.fromkeys(a for a, _ in est))

    def pick(pred: Any, metric: str) -> list[tuple[str, Estimate]]:
        return [(a, est[(a, metric)]) for a in algos if a in ALGORITHMS and pred(ALGORITHMS[a])]

    conservative = lambda c: c.config.cql_alpha > 0  # noqa: E731
    quantile_cons = lambda c: c.config.cql_alpha > 0 and c.config.n_quantiles > 1  # noqa: E731
    cql = lambda c: c.config.cql_alpha > 0 and c.config.n_quantiles == 1  # noqa: E731
    cvar = lambda c: c.config.cql_alpha > 0 and c.config.risk_level < 1  # noqa: E731
    plain_quantile = lambda c: quantile_cons(c) and c.config.risk_level >= 1  # noqa: E731
    offline_but_cvar = lambda c: not cvar(c)  # noqa: E731
    return [
        _claim(
            "The conservative learners have a higher average return than the non-conservative ones",
            pick(conservative, "return_avg"), pick(lambda c: not conservative(c), "return_avg"), True,
        ),
        _claim(
            "The centralised conservative quantile learners have a higher average return than MA-CCQL",
            pick(quantile_cons, "return_avg"), pick(cql, "return_avg"), True,
        ),
        _claim(
            "MA-CCQR-CVaR has the fewest violations of the offline learners",
            pick(cvar, "violations_pct"), pick(offline_but_cvar, "violations_pct"), False,
        ),
        _claim(
            "MA-CCQR-CVaR has the largest CVaR_0.15 return of the offline learners",
            pick(cvar, "return_cvar"), pick(offline_but_cvar, "return_cvar"), True,
        ),
        _claim(
            "MA-CCQR-CVaR has a better average return than MA-CCQR",
            pick(cvar, "return_avg"), pick(plain_quantile, "return_avg"), True,
        ),
    ]


RENDERERS.update(
    {
        "curves": render_curves,
        "tradeoff": render_tradeoff,
        "trajectories": render_trajectories,
        "table3": render_table3,
    }
)


__all__ = ["render_curves", "render_table3", "render_tradeoff", "render_trajectories", "table3_claims"]
