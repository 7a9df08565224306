"""The tail diagnostics that end every section of a reproduction's report (:func:`tail_section`),
followed there by the learners' value diagnostics (:mod:`riskmarl.experiments.render_values`).

The paper's claims are about the tail of the returns, and a table of means hides it: per
algorithm and setting, a table of CVaR at 0.05, 0.15 and 0.25 and of the test episodes worse than
the dataset's worst episode (mean and 95 % interval over seeds), the empirical CDF of the pooled
test-episode returns, and heatmaps of the cells the final policies visit; read from the cells'
``tail.json`` / ``tail.npz`` (:mod:`riskmarl.experiments.tails`). No rollout runs here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from riskmarl.envs import resolve
from riskmarl.experiments import report as rp
from riskmarl.experiments.plots import (
    EcdfPanel,
    VisitPanel,
    ecdf_figure,
    visits_figure,
)
from riskmarl.experiments.registry import Setting
from riskmarl.experiments.render_parts import (  # the renderers' shared parts
    Artifact,
    Context,
    CsvArtifact,
    FigureArtifact,
    TextArtifact,
    _figure,
    _label,
    _setting_value,
)
from riskmarl.experiments.render_values import value_section
from riskmarl.experiments.spec import BEHAVIOUR_ALGO
from riskmarl.experiments.tails import (
    STUCK_KEY,
    TAIL_CVAR_KEYS,
    TAIL_LABELS,
    WORSE_KEY,
    TailGroup,
    share_in,
    tail_csv_row,
    visit_share,
)

# ---------------------------------------------------------------------------- tail diagnostics
#: Setting parameters that may tell an experiment's settings apart, in column order.
SETTING_KEYS = ("scenario", "fraction", "power_weight", "risk_penalty")
#: At most this many cells without a tail evaluation are named in a section.
MAX_LISTED_MISSING = 20


def _varying_keys(settings: Sequence[Setting]) -> list[str]:
    """The setting parameters whose values differ between ``settings`` (the table's key columns)."""
    return [k for k in SETTING_KEYS if len({getattr(s, k) for s in settings}) > 1]


def _setting_title(s: Setting) -> str:
    return f"{s.scenario}, {100 * s.fraction:g} % dataset, lambda = {s.power_weight:g}, P_risk = {s.risk_penalty:g}"


def _tail_folder(ctx: Context) -> str:
    """Where the tail diagnostics' files go: ``<exp>/tail/`` (apart from the paper's figure and table)."""
    return f"{ctx.folder}/tail"


def _tail_algos(ctx: Context) -> list[str]:
    """The algorithms of the tail diagnostics: the experiment's, after the online row if it has one."""
    return [BEHAVIOUR_ALGO, *ctx.exp.algos] if ctx.exp.online_row else list(ctx.exp.algos)


def _worse_text(group: TailGroup) -> str:
    """``mean ± h of E`` episodes worse than the dataset's worst (mean over seeds)."""
    est = group.estimate(WORSE_KEY)
    if not est.n:
        return "n/a"
    episodes = group.episodes()
    return f"{est.format(1)} of {'/'.join(map(str, episodes))}"


def _stuck_text(group: TailGroup) -> str:
    """``mean ± h`` percent of stuck test episodes (mean over seeds; n/a for tail evaluations
    written before stuck episodes were counted)."""
    est = group.estimate(STUCK_KEY)
    return est.format(1) if est.n else "n/a"


def _tail_table(
    ctx: Context, settings: Sequence[Setting], groups: dict[tuple[str, Setting], TailGroup]
) -> tuple[rp.Table, list[Artifact]]:
    """Per setting and algorithm: CVaR at 0.05 / 0.15 / 0.25 (mean ± CI over seeds), the episodes
    worse than the dataset's worst, the dataset's worst, n; also as CSV and Markdown files."""
    keys = _varying_keys(settings)
    labels = (TAIL_LABELS[k] for k in (*TAIL_CVAR_KEYS, WORSE_KEY, STUCK_KEY))
    columns = ["algorithm", *keys, *labels, "dataset's worst", "n"]
    rows_md: list[list[str]] = []
    csv_rows: list[dict[str, Any]] = []
    for s in settings:
        for algo in _tail_algos(ctx):
            group = groups[(algo, s)]
            worst = group.dataset_worst()
            rows_md.append(
                [
                    _label(algo),
                    *(_setting_value(s, k) for k in keys),
                    *(group.estimate(k).format(4) for k in TAIL_CVAR_KEYS),
                    _worse_text(group),
                    _stuck_text(group),
                    "n/a" if worst is None else f"{worst:.4f}",
                    str(group.n),
                ]
            )
            setting = {k: getattr(s, k) for k in SETTING_KEYS}
            csv_rows.append({"algorithm": _label(algo), "algo": algo, **setting, **tail_csv_row(group)})
    stem = f"{_tail_folder(ctx)}/{ctx.exp.name}_tail"
    table = rp.Table(
        columns,
        rows_md,
        caption="Tail of the final policies' test returns (returns / 1000): CVaR_xi is the mean of the worst "
        "ceil(xi E) of the E test episodes; 'worse than the dataset's worst' counts the test episodes whose "
        "return is below the worst complete episode of the training dataset (n/a: the dataset holds no complete "
        "episode, e.g. a slice shorter than one episode); 'stuck episodes' is the share of test episodes in which "
        "some UAV stays in one cell through the whole second half (docs/experiments.md, 'Stuck episodes'). "
        "Mean ± half-width of the 95 % "
        f"bootstrap interval over training seeds; n = seeds with a tail evaluation. Also in `{stem}.csv`.",
    )
    return table, [
        CsvArtifact(f"{stem}.csv", csv_rows),
        TextArtifact(f"{stem}.md", rp.markdown_table(columns, rows_md) + "\n"),
    ]


def _ecdf_image(
    ctx: Context, settings: Sequence[Setting], groups: dict[tuple[str, Setting], TailGroup]
) -> tuple[rp.Image, FigureArtifact]:
    panels = []
    for s in settings:
        lines = []
        for algo in _tail_algos(ctx):
            group = groups[(algo, s)]
            if group.n:
                returns = group.pooled_returns()
                lines.append((algo, f"{_label(algo)} (n={group.n}, {returns.size} episodes)", returns))
        worst = next(
            (g.dataset_worst() for (_, t), g in groups.items() if t == s and g.dataset_worst() is not None), None
        )
        panels.append(EcdfPanel(_setting_title(s), lines, worst))
    caption = (
        f"{ctx.exp.paper} (ours): empirical CDF of the test-episode returns of the final policies (all seeds' "
        "test episodes pooled, returns / 1000); the left end is the tail. Dashed: the return of the training "
        "dataset's worst complete episode."
    )
    figure = ecdf_figure(panels, suptitle=f"{ctx.exp.paper} (ours): tail of the returns")
    return _figure(ctx, figure, caption, f"{_tail_folder(ctx)}/{ctx.exp.name}_ecdf")


def _visits_image(
    ctx: Context, settings: Sequence[Setting], groups: dict[tuple[str, Setting], TailGroup]
) -> tuple[rp.Image, FigureArtifact] | None:
    rows = []
    for s in settings:
        env = resolve(s.scenario, power_weight=s.power_weight, risk_penalty=s.risk_penalty)
        panels = []
        for algo in _tail_algos(ctx):
            visits = groups[(algo, s)].visits()
            if visits is None or visits.shape != (env.grid_size, env.grid_size):
                continue
            in_risk = 100.0 * share_in(visits, env.risk_cells)
            title = f"{_label(algo)}: {in_risk:.1f} % in risk region"
            if len(settings) > 1:
                title = f"{title}\n{', '.join(f'{k} {_setting_value(s, k)}' for k in _varying_keys(settings))}"
            panels.append(VisitPanel(title, visit_share(visits)))
        if panels:
            rows.append((env, panels))
    if not rows:
        return None
    caption = (
        f"{ctx.exp.paper} (ours): share of UAV-steps in each cell on the test episodes (every UAV, step and "
        "seed of the final policies), one panel per algorithm"
        + (" and setting (rows)" if len(rows) > 1 else "")
        + "; outlined in red: the risk region; crosses: the devices."
    )
    figure = visits_figure(rows, suptitle=f"{ctx.exp.paper} (ours): where the final policies fly")
    return _figure(ctx, figure, caption, f"{_tail_folder(ctx)}/{ctx.exp.name}_visits")


def tail_section(ctx: Context) -> tuple[list[rp.Block], list[Artifact]]:
    """What every renderer ends with: the tail diagnostics (:func:`tail_only`), then the value
    diagnostics of the learners (:func:`riskmarl.experiments.render_values.value_section`)."""
    blocks, artifacts = tail_only(ctx)
    value_blocks, value_artifacts = value_section(ctx)
    return [*blocks, *value_blocks], [*artifacts, *value_artifacts]


def tail_only(ctx: Context) -> tuple[list[rp.Block], list[Artifact]]:
    """The tail diagnostics of an experiment: a heading, the tail
    table (also ``<exp>/tail/<exp>_tail.csv`` and ``.md``), the ECDF of the returns and the visit
    heatmaps (figures ``<exp>/tail/<exp>_ecdf`` and ``<exp>/tail/<exp>_visits``), and the cells
    that have no tail evaluation, with why (the first :data:`MAX_LISTED_MISSING`). Reads
    ``tail.json`` / ``tail.npz`` only; a cell without them is named, not fatal."""
    settings = ctx.exp.settings(ctx.profile)
    groups = {(algo, s): ctx.tail_group(algo, s) for s in settings for algo in _tail_algos(ctx)}
    blocks: list[rp.Block] = [rp.Heading(f"{ctx.exp.paper}: tail diagnostics", 3)]
    missing = [f"`{name}`: {why}" for g in groups.values() for name, why in g.missing]
    n_missing = len(missing)
    if n_missing > MAX_LISTED_MISSING:
        missing = [*missing[:MAX_LISTED_MISSING], f"... and {n_missing - MAX_LISTED_MISSING} more (see `cells.csv`)"]
    if not any(g.n for g in groups.values()):
        blocks.append(rp.Para("No cell of this experiment has a tail evaluation (`tail.json`) yet."))
        if missing:
            blocks.append(rp.Bullets(missing))
        return blocks, []
    table, artifacts = _tail_table(ctx, settings, groups)
    image, ecdf_artifact = _ecdf_image(ctx, settings, groups)
    blocks += [table, image]
    artifacts.append(ecdf_artifact)
    visits = _visits_image(ctx, settings, groups)
    if visits is not None:
        blocks.append(visits[0])
        artifacts.append(visits[1])
    items = []
    for s in settings:
        best = [(a, groups[(a, s)].estimate("return_cvar_05")) for a in _tail_algos(ctx)]
        best = [(a, e) for a, e in best if e.n]
        if best:
            algo, est = max(best, key=lambda ae: ae[1].mean)
            where = f"{_setting_title(s)}: " if len(settings) > 1 else ""
            items.append(f"{where}best CVaR_0.05 return: {_label(algo)} ({est.format(4)})")
    blocks += [rp.Para("The best tail, by our numbers:"), rp.Bullets(items)]
    if missing:
        blocks += [rp.Para(f"Cells without a tail evaluation ({n_missing}), left out above:"), rp.Bullets(missing)]
    return blocks, artifacts


__all__ = ["MAX_LISTED_MISSING", "SETTING_KEYS", "tail_only", "tail_section"]
