"""The renderer of ``riskmarl reproduce ablation``: what the published code's defects do.

The experiment (:data:`riskmarl.experiments.registry.EXPERIMENT_DEFS` ``["ablation"]``) trains
MA-CCQR and MA-CCQR-CVaR on Table III's setting (3 UAVs, 6 %, P_risk = 200) and on the published
2-UAV setting (16 %, P_risk = 300) in five learner variants
(:data:`~riskmarl.experiments.registry.ABLATION_VARIANTS`): the paper's equations, each
published-code ablation switch of :class:`riskmarl.algos.LearnerConfig` on its own
(``quantile_loss=published-code``, ``central_reward=per-agent``, ``optimizer_reset_per_batch=true``)
and all three together, and beside them riskmarl's option ``clip_observations`` (the remedy for
stuck episodes, :data:`~riskmarl.experiments.registry.ABLATION_OPTIONS`: not a published-code
switch, so never "the largest single factor"). The paper-equations cells are Table III's (and the
frontier's) cells.

The renderer, like the others, reads the finished cells only. It writes ``ablation/ablation.csv``
(one row per setting x algorithm x variant: mean and 95 % bootstrap interval over seeds of the
average return, the CVaR_0.15 return, the violations and the stuck episodes of the cell's tail
evaluation, and n), the figure ``ablation/ablation``
(per setting a row, per metric a panel, the variants as grouped points with interval bars), a
Markdown table, and the effects (:func:`ablation_effects`): each variant's difference of means from
the paper-equations variant with a bootstrap interval over seeds
(:func:`riskmarl.experiments.frontier.difference_of_means`), and the single switch that moves each metric most.

Importing this module registers :func:`render_ablation` as the renderer ``ablation`` in
:data:`riskmarl.experiments.render.RENDERERS` (:mod:`riskmarl.experiments.reproduce` imports it).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from matplotlib.figure import Figure

from riskmarl.experiments import report as rp
from riskmarl.experiments.frontier import difference_of_means
from riskmarl.experiments.groups import paper_name
from riskmarl.experiments.plots import style_of
from riskmarl.experiments.registry import ABLATION_OPTIONS, PAPER_VARIANT, Setting
from riskmarl.experiments.render_parts import (
    RENDERERS,
    Artifact,
    Context,
    CsvArtifact,
    Rendered,
    TextArtifact,
    _at,
    _figure,
    run_dir_of,
)
from riskmarl.experiments.render_tail import _setting_title, tail_section
from riskmarl.experiments.tails import STUCK_KEY, read_tail
from riskmarl.stats import Estimate, estimate

#: The metrics of the ablation: key, label, digits, unit of a difference.
ABLATION_METRICS: tuple[tuple[str, str, int, str], ...] = (
    ("return_avg", "average return", 4, ""),
    ("return_cvar", "CVaR_0.15 return", 4, ""),
    ("violations_pct", "violations %", 2, " pp"),
    (STUCK_KEY, "stuck episodes %", 1, " pp"),
)
Variants = Sequence[tuple[str, Mapping[str, Any]]]


def describe(label: str, overrides: Mapping[str, Any]) -> str:
    """``quantile-loss (quantile_loss=published-code)``; the paper variant as ``paper (no switch)``;
    an option as ``clip-observations (clip_observations=true; a riskmarl option, not a switch)``."""
    if not overrides:
        return f"{label} (no switch)"
    text = ", ".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in overrides.items())
    if label in ABLATION_OPTIONS:
        text += "; a riskmarl option, not a published-code switch"
    return f"{label} ({text})"


def ablation_rows(ctx: Context) -> list[dict[str, Any]]:
    """One row per cell: its variant label, algorithm, setting, seed, status and final metrics, and
    the stuck episodes (percent) of its tail evaluation (NaN when it has none)."""
    out = []
    for cell, row in zip(ctx.cells, ctx.rows, strict=True):
        tail = read_tail(run_dir_of(ctx.out, cell)) if row.get("status") == "done" else None
        stuck = tail.metrics[STUCK_KEY] if tail is not None else math.nan
        out.append({**row, "variant": ctx.exp.variant_of(cell), "algo": cell.algo, STUCK_KEY: stuck})
    return out


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def values(rows: Sequence[Mapping[str, Any]], algo: str, s: Setting, variant: str, metric: str) -> list[float]:
    """``metric`` of every finished run of ``algo`` in ``variant`` at ``s`` (NaN dropped)."""
    out = []
    for r in rows:
        if r.get("status", "done") != "done" or r["algo"] != algo or r["variant"] != variant:
            continue
        if not _at(s, r["scenario"], r["fraction"], r["power_weight"], r["risk_penalty"]):
            continue
        x = _number(r.get(metric))
        if not math.isnan(x):
            out.append(x)
    return out


def summary_rows(
    rows: Sequence[Mapping[str, Any]], settings: Sequence[Setting], algos: Sequence[str], variants: Variants
) -> list[dict[str, Any]]:
    """One row per setting x algorithm x variant: mean, 95 % interval and n of each metric."""
    out = []
    for s in settings:
        for algo in algos:
            for label, overrides in variants:
                record: dict[str, Any] = {
                    "scenario": s.scenario,
                    "fraction": s.fraction,
                    "power_weight": s.power_weight,
                    "risk_penalty": s.risk_penalty,
                    "algorithm": paper_name(algo),
                    "algo": algo,
                    "variant": label,
                    "overrides": json.dumps(dict(overrides), sort_keys=True),
                }
                n = 0
                for metric, *_ in ABLATION_METRICS:
                    est = estimate(values(rows, algo, s, label, metric))
                    record.update(
                        {f"{metric}_mean": est.mean, f"{metric}_ci_low": est.low, f"{metric}_ci_high": est.high}
                    )
                    n = max(n, est.n)
                record["n"] = n
                out.append(record)
    return out


def _est(record: Mapping[str, Any], metric: str) -> Estimate:
    return Estimate(record[f"{metric}_mean"], record[f"{metric}_ci_low"], record[f"{metric}_ci_high"], int(record["n"]))


def _effect(d: Estimate, digits: int, unit: str, base: float) -> str:
    """``+0.1234 (95 % interval [+0.01, +0.23], excludes 0; +8 % of the paper variant's)``."""
    text = f"{d.mean:+.{digits}f}{unit}"
    if d.n >= 2 and not math.isnan(d.low):
        zero = "excludes 0" if d.low > 0 or d.high < 0 else "includes 0"
        text += f" (95 % interval [{d.low:+.{digits}f}, {d.high:+.{digits}f}]{unit}, {zero}"
    else:
        text += " (no interval: one run"
    if unit == "" and base:
        text += f"; {100 * d.mean / abs(base):+.0f} % of the paper variant's magnitude"
    return text + ")"


def ablation_effects(
    rows: Sequence[Mapping[str, Any]], settings: Sequence[Setting], algos: Sequence[str], variants: Variants
) -> list[str]:
    """For every setting and algorithm: each variant's effect on each metric (difference of means
    from the paper-equations variant, bootstrap interval over seeds), and the single switch (a
    variant with one override) that moves each metric most; "cannot be assessed" where runs are
    missing."""
    out = []
    for s in settings:
        for algo in algos:
            head = f"{_setting_title(s)}, {paper_name(algo)}"
            for metric, name, digits, unit in ABLATION_METRICS:
                base = values(rows, algo, s, PAPER_VARIANT, metric)
                if not base:
                    out.append(f"{head}, {name}: **cannot be assessed** (no finished run of the paper variant)")
                    continue
                mean_base = sum(base) / len(base)
                parts: list[str] = []
                singles: list[tuple[str, Estimate]] = []
                missing: list[str] = []
                for label, overrides in variants:
                    if label == PAPER_VARIANT:
                        continue
                    ours = values(rows, algo, s, label, metric)
                    if not ours:
                        parts.append(f"{label}: cannot be assessed (no finished run)")
                        if len(overrides) == 1 and label not in ABLATION_OPTIONS:
                            missing.append(label)
                        continue
                    d = difference_of_means(ours, base)
                    parts.append(f"{label} {_effect(d, digits, unit, mean_base)}")
                    if len(overrides) == 1 and label not in ABLATION_OPTIONS:
                        singles.append((label, d))
                if missing or not singles:
                    verdict = f"the largest single factor **cannot be assessed** (no runs of {', '.join(missing)})"
                else:
                    label, d = max(singles, key=lambda x: abs(x[1].mean))
                    clear = d.n >= 2 and not math.isnan(d.low) and (d.low > 0 or d.high < 0)
                    verdict = (
                        f"moved most by **{label}** ({d.mean:+.{digits}f}{unit}; "
                        + ("its interval excludes 0" if clear else "its interval includes 0 or there is none")
                        + ")"
                    )
                out.append(
                    f"{head}, {name} (paper variant {mean_base:.{digits}f}, {len(base)} runs): {verdict}; "
                    + "; ".join(parts)
                )
    return out


def ablation_figure(
    summary: Sequence[Mapping[str, Any]], settings: Sequence[Setting], algos: Sequence[str], variants: Variants
) -> Figure:
    """Per setting a row, per metric a panel: the variants along x, one point per algorithm with its
    95 % interval."""
    labels = [label for label, _ in variants]
    fig = Figure(figsize=(4.6 * len(ABLATION_METRICS), 3.6 * len(settings)), layout="constrained")
    axes = fig.subplots(len(settings), len(ABLATION_METRICS), squeeze=False)
    width = 0.3
    for i, s in enumerate(settings):
        for j, (metric, name, _, _) in enumerate(ABLATION_METRICS):
            ax = axes[i][j]
            for k, algo in enumerate(algos):
                offset = (k - (len(algos) - 1) / 2) * width / max(1, len(algos) - 1)
                xs, ys, lo, hi = [], [], [], []
                for x, label in enumerate(labels):
                    rec = next(
                        (
                            r
                            for r in summary
                            if r["algo"] == algo
                            and r["variant"] == label
                            and _at(s, r["scenario"], r["fraction"], r["power_weight"], r["risk_penalty"])
                        ),
                        None,
                    )
                    if rec is None or not rec["n"]:
                        continue
                    est = _est(rec, metric)
                    xs.append(x + offset)
                    ys.append(est.mean)
                    ok = est.n >= 2 and not math.isnan(est.low)
                    lo.append(est.mean - est.low if ok else 0.0)
                    hi.append(est.high - est.mean if ok else 0.0)
                if xs:
                    ax.errorbar(
                        xs,
                        ys,
                        yerr=[lo, hi],
                        marker="o",
                        linestyle="none",
                        capsize=3,
                        color=style_of(algo)["color"],
                        label=paper_name(algo),
                    )
            ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=8)
            ax.set_ylabel(name)
            ax.set_title(f"{s.scenario}, {100 * s.fraction:g} %, P_risk = {s.risk_penalty:g}", fontsize=9)
            ax.grid(True, alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    return fig


TABLE_COLUMNS = (
    "setting",
    "algorithm",
    "variant",
    "average return",
    "CVaR_0.15 return",
    "violations %",
    "stuck episodes %",
    "n",
)


def render_ablation(ctx: Context) -> Rendered:
    """The ablation's table, CSV, figure and effects, then the tail diagnostics of the paper variant."""
    settings = ctx.exp.settings(ctx.profile)
    algos, variants = ctx.exp.algos, ctx.exp.variants
    rows = ablation_rows(ctx)
    summary = summary_rows(rows, settings, algos, variants)
    folder, name = ctx.folder, ctx.exp.name
    md_rows = [
        [
            f"{r['scenario']}, {100 * r['fraction']:g} %, P_risk {r['risk_penalty']:g}",
            r["algorithm"],
            r["variant"],
            *(_est(r, m).format(d) for m, _, d, _ in ABLATION_METRICS),
            str(r["n"]),
        ]
        for r in summary
    ]
    text = rp.markdown_table(TABLE_COLUMNS, md_rows)
    artifacts: list[Artifact] = [
        CsvArtifact(f"{folder}/{name}.csv", [dict(r) for r in summary]),
        TextArtifact(f"{folder}/{name}.md", text + "\n"),
    ]
    blocks: list[rp.Block] = [
        rp.Para(
            "Variants: "
            + "; ".join(describe(label, overrides) for label, overrides in variants)
            + ". The paper variant's cells are Table III's and the frontier's."
        )
    ]
    if any(r["n"] for r in summary):
        image, artifact = _figure(
            ctx,
            ablation_figure(summary, settings, algos, variants),
            f"{ctx.exp.paper} (ours): final-epoch test metrics per variant (returns / 1000); mean over training "
            "seeds with 95 % bootstrap intervals.",
        )
        blocks.append(image)
        artifacts.append(artifact)
    else:
        blocks.append(rp.Para("No figure: no cell of the experiment has finished yet."))
    blocks += [
        rp.Table(
            TABLE_COLUMNS,
            md_rows,
            caption="Final-epoch test metrics (returns / 1000): mean ± half-width of the 95 % bootstrap interval "
            f"over training seeds. Also in `{folder}/{name}.csv` and `{folder}/{name}.md`.",
        ),
        rp.Para(
            "What each published-code switch does, relative to the paper's equations (difference of the means "
            "over seeds, variant - paper, with a 95 % bootstrap interval resampling each variant's seeds; "
            "violations in percentage points; computed from the rows above):"
        ),
        rp.Bullets(ablation_effects(rows, settings, algos, variants)),
        rp.Para("The tail diagnostics below are those of the paper-equations variant's cells."),
    ]
    paper_only = [(c, r) for c, r in zip(ctx.cells, ctx.rows, strict=True) if ctx.exp.variant_of(c) == PAPER_VARIANT]
    tail_ctx = Context(ctx.out, ctx.exp, ctx.profile, ctx.seeds, [c for c, _ in paper_only], [r for _, r in paper_only])
    tail_blocks, tail_artifacts = tail_section(tail_ctx)
    return Rendered(blocks + tail_blocks, artifacts + tail_artifacts, text)


RENDERERS.setdefault("ablation", render_ablation)


__all__ = [
    "ABLATION_METRICS",
    "TABLE_COLUMNS",
    "ablation_effects",
    "ablation_figure",
    "ablation_rows",
    "describe",
    "render_ablation",
    "summary_rows",
    "values",
]
