"""The paper's experiments (Sec. VI-C) as commands: Figs. 4-8 and Table III.

Each experiment is a set of sweep cells (:mod:`riskmarl.experiments.sweep`) plus a renderer that
turns the finished run folders into a figure (PNG + PDF), a table (CSV + Markdown) and a section
of ``DIR/report.md`` / ``DIR/report.html``. All experiments of one folder share its cells and its
dataset cache: a cell that two experiments need (Fig. 4 and Fig. 6, Table III and the lambda = 500
point of Fig. 8) runs once.

| experiment | scenario | P_risk | dataset | algorithms |
|---|---|---|---|---|
| fig4 | paper-2uav | 100 | 16 % | the five independent ones |
| fig5 | paper-2uav | lambda / 4, lambda swept | 16 %, one dataset per lambda | the five independent ones |
| fig6 | paper-2uav | 100 | 16 % | MA-CIQR, MA-CIQR-CVaR (trajectories) |
| fig7 | paper-3uav | 300 | 16 % and 6 % | all ten |
| fig8 | paper-3uav | lambda / 2.5, lambda swept | 6 % | MA-CIQL/CCQL, MA-CIQR/CCQR, MA-CIQR-CVaR/CCQR-CVaR |
| table3 | paper-3uav | lambda / 2.5 = 200 | 6 % | MA-DCQN, MA-QR-DCQN, MA-CCQL, MA-CCQR, MA-CCQR-CVaR + online MA-DQN |

Every cell trains for 150 epochs with a 100-test-episode evaluation after each, on datasets of the
published collection (300 episodes of an online independent DQN, a slice from the midpoint), five
training seeds on one dataset (data seed 0). ``--quick`` runs the same code with a small profile
(:data:`QUICK`). The paper does not state the lambda values of Figs. 5 and 8; we use
:data:`TRADEOFF_POWER_WEIGHTS` (``docs/experiments.md``).
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from riskmarl import __version__
from riskmarl.envs import EnvConfig, resolve
from riskmarl.errors import ConfigError
from riskmarl.experiments import report as rp
from riskmarl.experiments.aggregate import Curve, Estimate, aggregate, curve, estimate_of, read_metrics_csv
from riskmarl.experiments.cache import CollectFn
from riskmarl.experiments.cell import Trainer, run_dir_of
from riskmarl.experiments.paper import PAPER_CLAIMS, PAPER_NAMES, PAPER_TABLE3
from riskmarl.experiments.plots import (
    CurvePanel,
    TradeoffPoint,
    TrajectoryPanel,
    plot_curves,
    plot_tradeoff,
    plot_trajectories,
)
from riskmarl.experiments.spec import BEHAVIOUR_ALGO, CellSpec
from riskmarl.experiments.sweep import run_sweep, table_rows, write_csv

INDEPENDENT = ("ma-diqn", "ma-qr-diqn", "ma-ciql", "ma-ciqr", "ma-ciqr-cvar")
CENTRALISED = ("ma-dcqn", "ma-qr-dcqn", "ma-ccql", "ma-ccqr", "ma-ccqr-cvar")
#: Independent -> centralised variant.
CENTRAL_OF = dict(zip(INDEPENDENT, CENTRALISED, strict=True))
#: The lambda values of the trade-off figures (not stated in the paper; our choice).
TRADEOFF_POWER_WEIGHTS = (100.0, 250.0, 500.0, 1000.0, 2500.0)
#: Parameters in every reproduction cell's folder name.
NAME_KEYS = ("scenario", "fraction", "power_weight", "risk_penalty")
#: Metrics aggregated over seeds in every table.
METRICS = ("return_avg", "return_cvar", "violations_pct", "sum_aoi", "sum_power_w", "mean_aoi", "sum_power")
GROUP_KEYS = ("algo", "kind", "scenario", "fraction", "power_weight", "risk_penalty")
LEDGER = "reproduce.json"
EXPERIMENTS = ("fig4", "fig5", "fig6", "fig7", "fig8", "table3")


@dataclass(frozen=True)
class Profile:
    """How long every cell runs. :data:`FULL` is the paper's; :data:`QUICK` a small smoke profile."""

    name: str
    epochs: int
    """Training epochs per cell (the paper's K = 150)."""
    eval_episodes: int
    """Test episodes after every epoch (the paper: 100)."""
    seeds: int
    """Training seeds per setting (default of --seeds)."""
    collect_episodes: int
    """Episodes of online-DQN experience collected per dataset (published: 300)."""
    power_weights: tuple[float, ...]
    """The lambda values of Figs. 5 and 8."""

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["power_weights"] = list(self.power_weights)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Profile:
        d = dict(data)
        d["power_weights"] = tuple(float(x) for x in d["power_weights"])
        return cls(**d)


FULL = Profile(
    "full", epochs=150, eval_episodes=100, seeds=5, collect_episodes=300, power_weights=TRADEOFF_POWER_WEIGHTS
)
QUICK = Profile(
    "quick", epochs=40, eval_episodes=50, seeds=3, collect_episodes=100, power_weights=(250.0, 500.0, 1000.0)
)


@dataclass(frozen=True)
class Setting:
    """One environment / dataset setting of an experiment."""

    scenario: str
    fraction: float
    power_weight: float
    risk_penalty: float


@dataclass(frozen=True)
class Experiment:
    name: str
    paper: str
    title: str
    algos: tuple[str, ...]
    settings: Callable[[Profile], list[Setting]]
    online_row: bool = False

    def cells(self, profile: Profile, seeds: int) -> list[CellSpec]:
        cells: list[CellSpec] = []
        for setting in self.settings(profile):
            for algo in self.algos:
                cells += [make_cell(algo, seed, setting, profile) for seed in range(seeds)]
            if self.online_row:
                cells.append(make_cell(BEHAVIOUR_ALGO, 0, setting, profile))
        return cells


def make_cell(algo: str, seed: int, s: Setting, profile: Profile) -> CellSpec:
    return CellSpec(
        algo=algo,
        seed=seed,
        scenario=s.scenario,
        env={"power_weight": float(s.power_weight), "risk_penalty": float(s.risk_penalty)},
        data={"fraction": float(s.fraction), "episodes": profile.collect_episodes},
        learner={"epochs": profile.epochs, "eval_episodes": profile.eval_episodes},
        name_keys=NAME_KEYS,
        kind="behaviour" if algo == BEHAVIOUR_ALGO else "train",
    )


EXPERIMENT_DEFS: dict[str, Experiment] = {
    "fig4": Experiment(
        "fig4",
        "Fig. 4",
        "Average test return per epoch, independent training (2 UAVs, P_risk = 100, 16 %)",
        INDEPENDENT,
        lambda p: [Setting("paper-2uav", 0.16, 500.0, 100.0)],
    ),
    "fig5": Experiment(
        "fig5",
        "Fig. 5",
        "Sum-AoI against sum-power, independent training (2 UAVs, P_risk = lambda / 4, 16 %)",
        INDEPENDENT,
        lambda p: [Setting("paper-2uav", 0.16, lam, lam / 4.0) for lam in p.power_weights],
    ),
    "fig6": Experiment(
        "fig6",
        "Fig. 6",
        "Trajectories of MA-CIQR and MA-CIQR-CVaR (2 UAVs, P_risk = 100, 16 %)",
        ("ma-ciqr", "ma-ciqr-cvar"),
        lambda p: [Setting("paper-2uav", 0.16, 500.0, 100.0)],
    ),
    "fig7": Experiment(
        "fig7",
        "Fig. 7",
        "Average test return per epoch, independent vs centralised (3 UAVs, P_risk = 300, 16 % and 6 %)",
        INDEPENDENT + CENTRALISED,
        lambda p: [Setting("paper-3uav", 0.16, 500.0, 300.0), Setting("paper-3uav", 0.06, 500.0, 300.0)],
    ),
    "fig8": Experiment(
        "fig8",
        "Fig. 8",
        "Sum-AoI against sum-power, both training styles (3 UAVs, P_risk = lambda / 2.5, 6 %)",
        ("ma-ciql", "ma-ccql", "ma-ciqr", "ma-ccqr", "ma-ciqr-cvar", "ma-ccqr-cvar"),
        lambda p: [Setting("paper-3uav", 0.06, lam, lam / 2.5) for lam in p.power_weights],
    ),
    "table3": Experiment(
        "table3",
        "Table III",
        "Average return, CVaR_0.15 return and violations (3 UAVs, P_risk = lambda / 2.5 = 200, 6 %)",
        ("ma-dcqn", "ma-qr-dcqn", "ma-ccql", "ma-ccqr", "ma-ccqr-cvar"),
        lambda p: [Setting("paper-3uav", 0.06, 500.0, 200.0)],
        online_row=True,
    ),
}


def resolve_profile(
    quick: bool, epochs: int | None = None, eval_episodes: int | None = None, collect_episodes: int | None = None
) -> Profile:
    """:data:`QUICK` or :data:`FULL`, with the given fields replaced (validated)."""
    profile = QUICK if quick else FULL
    for name, value in (("epochs", epochs), ("eval_episodes", eval_episodes), ("collect_episodes", collect_episodes)):
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"--{name.replace('_', '-')}: {value!r} is not allowed; allowed: an integer >= 1")
        profile = replace(profile, **{name: value})  # type: ignore[arg-type]
    return profile


def experiment_names(experiment: str) -> list[str]:
    if experiment == "all":
        return list(EXPERIMENTS)
    if experiment not in EXPERIMENT_DEFS:
        raise ConfigError(f"EXPERIMENT: {experiment!r} is not known; allowed: {', '.join(EXPERIMENTS)}, all")
    return [experiment]


def experiment_cells(names: Sequence[str], profile: Profile, seeds: int) -> list[CellSpec]:
    """The cells of the experiments ``names``, each cell once."""
    cells: dict[str, CellSpec] = {}
    for name in names:
        for cell in EXPERIMENT_DEFS[name].cells(profile, seeds):
            cells.setdefault(cell.name, cell)
    return list(cells.values())


@dataclass
class ReproduceResult:
    out: Path
    report_md: Path
    report_html: Path
    tables: dict[str, str]
    """Markdown table of each experiment run."""
    failed: list[dict[str, Any]]
    wall_s: float


def reproduce(
    experiment: str,
    out: str | os.PathLike[str],
    seeds: int | None = None,
    quick: bool = False,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    epochs: int | None = None,
    eval_episodes: int | None = None,
    collect_episodes: int | None = None,
    progress: bool = True,
    trainer: Trainer | None = None,
    collect: CollectFn | None = None,
    command: str | None = None,
) -> ReproduceResult:
    """Run the experiment(s) (``fig4`` ... ``table3`` or ``all``) into ``out`` and write their
    figures, tables and ``out/report.md`` / ``out/report.html``."""
    names = experiment_names(experiment)
    profile = resolve_profile(quick, epochs, eval_episodes, collect_episodes)
    n_seeds = profile.seeds if seeds is None else seeds
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 1:
        raise ConfigError(f"--seeds: {n_seeds!r} is not allowed; allowed: a number of seeds >= 1")
    out = Path(out)
    cells = experiment_cells(names, profile, n_seeds)
    command = command or " ".join(["riskmarl", *sys.argv[1:]])
    start = time.perf_counter()
    sweep = run_sweep(
        cells,
        out,
        backend=backend,
        workers=workers,
        address=address,
        progress=progress,
        trainer=trainer,
        collect=collect,
        command=command,
    )
    render_start = time.perf_counter()
    ledger = _read_ledger(out)
    for name in names:
        ledger[name] = {
            "command": command,
            "profile": profile.to_dict(),
            "seeds": n_seeds,
            "backend": backend,
            "workers": workers,
            "sweep_wall_s": render_start - start,
            "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
        }
    tables: dict[str, str] = {}
    blocks = build_report(out, ledger, tables)
    md, html = rp.write_report(blocks, out, title="riskmarl: reproduction of the paper's experiments")
    total = time.perf_counter() - start
    for name in names:
        ledger[name]["wall_s"] = total
    _write_ledger(out, ledger)
    # Write once more so that the report shows the wall time including rendering.
    blocks = build_report(out, ledger, {})
    rp.write_report(blocks, out, title="riskmarl: reproduction of the paper's experiments")
    return ReproduceResult(out, md, html, {n: tables[n] for n in names if n in tables}, sweep.failed, total)


def _read_ledger(out: Path) -> dict[str, Any]:
    path = out / LEDGER
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write_ledger(out: Path, ledger: dict[str, Any]) -> None:
    tmp = out / f"{LEDGER}.tmp-{os.getpid()}"
    tmp.write_text(json.dumps(ledger, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, out / LEDGER)


# ================================================================================ the report
@dataclass
class Context:
    """What a renderer needs: the folder, the experiment, its cells and their table rows."""

    out: Path
    exp: Experiment
    profile: Profile
    seeds: int
    cells: list[CellSpec]
    rows: list[dict[str, Any]]

    @property
    def folder(self) -> Path:
        path = self.out / self.exp.name
        path.mkdir(parents=True, exist_ok=True)
        return path

    def rel(self, path: Path) -> str:
        return path.relative_to(self.out).as_posix()

    def summary(self) -> list[dict[str, Any]]:
        """One row per (algo, setting): n and mean / CI of every metric over the seeds."""
        return aggregate(self.rows, GROUP_KEYS, METRICS)

    def runs(self, algo: str, setting: Setting) -> list[list[dict[str, float]]]:
        """The metrics.csv rows of every finished seed of ``algo`` at ``setting``."""
        out = []
        for cell, row in zip(self.cells, self.rows, strict=True):
            if cell.algo == algo and _matches(cell, setting) and row["status"] == "done":
                out.append(read_metrics_csv(run_dir_of(self.out, cell) / "metrics.csv"))
        return out


def _matches(cell: CellSpec, s: Setting) -> bool:
    return (
        cell.scenario == s.scenario
        and math.isclose(float(cell.data["fraction"]), s.fraction)
        and math.isclose(float(cell.env["power_weight"]), s.power_weight)
        and math.isclose(float(cell.env["risk_penalty"]), s.risk_penalty)
    )


def _find(summary: Sequence[dict[str, Any]], algo: str, s: Setting) -> dict[str, Any] | None:
    for row in summary:
        if (
            row["algo"] == algo
            and row["scenario"] == s.scenario
            and math.isclose(float(row["fraction"]), s.fraction)
            and math.isclose(float(row["power_weight"]), s.power_weight)
            and math.isclose(float(row["risk_penalty"]), s.risk_penalty)
        ):
            return row
    return None


def build_report(out: Path, ledger: dict[str, Any], tables: dict[str, str]) -> list[rp.Block]:
    """The blocks of ``report.md``: one section per experiment recorded in ``out/reproduce.json``
    (``ledger``); fills ``tables`` with each experiment's Markdown table."""
    blocks: list[rp.Block] = [
        rp.Heading("Reproduction of the paper's experiments", 1),
        rp.Para(
            f"riskmarl {__version__}, Python {platform.python_version()}, {platform.platform()}, "
            f"{os.cpu_count()} CPU cores. Results below are ours, computed from the run folders under `runs/`; "
            "the paper's published values sit beside them where the paper gives one. Means are over training "
            "seeds (one dataset per setting, data seed 0) with 95 % percentile-bootstrap intervals "
            "(10,000 resamples, seed 0); `± h` is half the interval's width and `n` the number of seeds."
        ),
    ]
    for name in EXPERIMENTS:
        entry = ledger.get(name)
        if entry is None:
            continue
        profile = Profile.from_dict(entry["profile"])
        exp = EXPERIMENT_DEFS[name]
        cells = exp.cells(profile, int(entry["seeds"]))
        ctx = Context(out, exp, profile, int(entry["seeds"]), cells, table_rows(out, cells))
        blocks.append(rp.Heading(f"{exp.paper}: {exp.title}", 2))
        wall = entry.get("wall_s", entry.get("sweep_wall_s"))
        blocks.append(
            rp.Bullets(
                [
                    f"command: `{entry['command']}`",
                    f"profile `{profile.name}`: {profile.epochs} epochs, {profile.eval_episodes} test episodes per "
                    f"epoch, {entry['seeds']} training seeds, datasets from {profile.collect_episodes} episodes of "
                    "online-DQN experience",
                    f"wall time of that command: {_fmt_time(wall)} (backend {entry.get('backend')}, "
                    f"workers {entry.get('workers') or os.cpu_count()}; the cells it shares with other "
                    "experiments ran once)",
                    _status_line(ctx.rows),
                ]
            )
        )
        if profile.name != "full":
            blocks.append(
                rp.Para(
                    "**This is not the paper's protocol** (fewer epochs, seeds, test episodes and a shorter "
                    "collection): its numbers check that the pipeline runs, not the paper's claims."
                )
            )
        blocks += RENDERERS[name](ctx, tables)
        blocks.append(rp.Para("The paper's text about this experiment:"))
        blocks.append(rp.Bullets(PAPER_CLAIMS[name]))
    return blocks


def _fmt_time(seconds: Any) -> str:
    if seconds is None:
        return "n/a"
    s = float(seconds)
    return f"{s:.0f} s ({s / 60:.1f} min)"


def _status_line(rows: Sequence[dict[str, Any]]) -> str:
    done = sum(r["status"] == "done" for r in rows)
    failed = [r for r in rows if r["status"] == "failed"]
    text = f"cells: {done} of {len(rows)} done"
    if failed:
        text += f", {len(failed)} failed (first: `{failed[0]['name']}`: {failed[0]['error']})"
    pending = len(rows) - done - len(failed)
    if pending:
        text += f", {pending} not finished"
    return text


def _label(algo: str) -> str:
    return PAPER_NAMES.get(algo, algo)


def _est(row: dict[str, Any] | None, metric: str) -> Estimate:
    if row is None:
        return Estimate(math.nan, math.nan, math.nan, 0)
    return estimate_of(row, metric)


def _summary_table(ctx: Context, settings: Sequence[Setting], extra_keys: Sequence[str] = ()) -> rp.Table:
    """Final-epoch metrics per algorithm (and setting), mean ± CI, written as CSV too."""
    summary = ctx.summary()
    columns = [
        "algorithm",
        *extra_keys,
        "average return",
        "CVaR_0.15 return",
        "violations %",
        "sum-AoI",
        "sum-power (W)",
        "n",
    ]
    rows_md: list[list[str]] = []
    csv_rows: list[dict[str, Any]] = []
    for s in settings:
        for algo in ctx.exp.algos:
            row = _find(summary, algo, s)
            keys = [_setting_value(s, k) for k in extra_keys]
            rows_md.append(
                [
                    _label(algo),
                    *keys,
                    _est(row, "return_avg").format(4),
                    _est(row, "return_cvar").format(4),
                    _est(row, "violations_pct").format(2),
                    _est(row, "sum_aoi").format(1),
                    _est(row, "sum_power_w").format(4),
                    str(row["n"] if row else 0),
                ]
            )
            if row is not None:
                csv_rows.append({"algorithm": _label(algo), **row})
    write_csv(ctx.folder / f"{ctx.exp.name}.csv", csv_rows)
    table = rp.Table(
        columns,
        rows_md,
        caption=f"Final-epoch test metrics (returns / 1000). Also in `{ctx.exp.name}/{ctx.exp.name}.csv`.",
    )
    (ctx.folder / f"{ctx.exp.name}.md").write_text(rp.markdown_table(columns, rows_md) + "\n")
    return table


def _setting_value(s: Setting, key: str) -> str:
    if key == "fraction":
        return f"{100 * s.fraction:g} %"
    if key == "power_weight":
        return f"{s.power_weight:g}"
    if key == "risk_penalty":
        return f"{s.risk_penalty:g}"
    return str(getattr(s, key))


def _image(ctx: Context, paths: Sequence[Path], caption: str) -> rp.Image:
    png = next(p for p in paths if p.suffix == ".png")
    return rp.Image(ctx.rel(png), caption, links=[ctx.rel(p) for p in paths])


def convergence_epoch(c: Curve, tolerance: float = 0.05) -> float:
    """First epoch from which the mean curve stays within ``tolerance`` x (its range) of its final
    level (the mean of its last 10 % of epochs). NaN for an empty curve."""
    if c.epochs.size == 0:
        return math.nan
    tail = max(1, c.epochs.size // 10)
    final = float(np.mean(c.mean[-tail:]))
    span = float(np.max(c.mean) - np.min(c.mean))
    if span == 0.0:
        return float(c.epochs[0])
    inside = np.abs(c.mean - final) <= tolerance * span
    # The last epoch from which every later point is inside.
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return float(c.epochs[min(first, c.epochs.size - 1)])


# ---------------------------------------------------------------------------------- renderers
def render_curves(ctx: Context, tables: dict[str, str]) -> list[rp.Block]:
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
    stem = ctx.folder / ctx.exp.name
    paths = plot_curves(panels, stem, ylabel="average test return / 1000", suptitle=f"{ctx.exp.paper} (ours)")
    extra = ("fraction",) if len(settings) > 1 else ()
    table = _summary_table(ctx, settings, extra)
    tables[ctx.exp.name] = rp.markdown_table(table.columns, table.rows)
    blocks: list[rp.Block] = [
        _image(
            ctx,
            paths,
            f"{ctx.exp.paper} (ours): average test return over {ctx.profile.eval_episodes} test "
            "episodes after each epoch, divided by 1000; mean over seeds with its 95 % bootstrap band.",
        ),
        table,
        rp.Table(
            ["algorithm", "dataset", "final return", "best return", "converged at epoch"],
            conv_rows,
            caption="Convergence of the mean curve: the first epoch from which it stays within 5 % of its range "
            "of its final level (mean of the last 10 % of epochs).",
        ),
    ]
    blocks += _curve_comparison(ctx, settings, curves_by)
    return blocks


def _curve_comparison(
    ctx: Context, settings: Sequence[Setting], curves: dict[tuple[str, float], Curve]
) -> list[rp.Block]:
    items: list[str] = []
    summary = ctx.summary()
    if ctx.exp.name == "fig4":
        s = settings[0]
        finals = {a: _est(_find(summary, a, s), "return_avg") for a in ctx.exp.algos}
        cons = [a for a in ("ma-ciql", "ma-ciqr", "ma-ciqr-cvar") if finals[a].n]
        base = [a for a in ("ma-diqn", "ma-qr-diqn") if finals[a].n]
        if cons and base:
            worst_cons = min(cons, key=lambda a: finals[a].mean)
            best_base = max(base, key=lambda a: finals[a].mean)
            gap = finals[worst_cons].mean - finals[best_base].mean
            items.append(
                f"Final return of the weakest conservative algorithm ({_label(worst_cons)}) minus that of the best "
                f"non-conservative one ({_label(best_base)}): {gap:+.4f} (the paper: positive, the non-conservative "
                "ones fail)."
            )
        for a in ("ma-ciqr", "ma-ciqr-cvar", "ma-ciql"):
            c = curves.get((a, s.fraction))
            if c is not None and c.n:
                items.append(
                    f"{_label(a)} converges at epoch {convergence_epoch(c):g} by our measure "
                    f"(the paper: about 30 for MA-CIQR and MA-CIQR-CVaR, slower for MA-CIQL)."
                )
    else:
        for s in settings:
            for ind, cen in CENTRAL_OF.items():
                e_ind = _est(_find(summary, ind, s), "return_avg")
                e_cen = _est(_find(summary, cen, s), "return_avg")
                if e_ind.n and e_cen.n:
                    items.append(
                        f"{100 * s.fraction:g} %: {_label(cen)} minus {_label(ind)} final return: "
                        f"{e_cen.mean - e_ind.mean:+.4f}"
                    )
    if not items:
        return []
    return [rp.Para("Our numbers for the paper's claims (computed, not tuned):"), rp.Bullets(items)]


def idle_point(env_config: EnvConfig, episodes: int) -> tuple[float, float]:
    """(sum-power in W, sum-AoI) of the idle policy, every UAV hovering and serving no device,
    measured on the test episodes (so it uses exactly the figures' metrics)."""
    from riskmarl.evaluate import evaluate_policy

    idle_action = 5 * env_config.n_devices  # device M = "serve no device", direction 0 = hover

    def act(obs: np.ndarray) -> np.ndarray:
        return np.full((obs.shape[0], env_config.n_uavs), idle_action, dtype=np.int64)

    metrics = evaluate_policy(act, env_config, episodes=episodes)
    return float(metrics["sum_power_w"]), float(metrics["sum_aoi"])


def render_tradeoff(ctx: Context, tables: dict[str, str]) -> list[rp.Block]:
    """Figs. 5 and 8: sum-AoI against sum-power over the lambda sweep, with the idle point."""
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
    idle = idle_point(env, ctx.profile.eval_episodes)
    stem = ctx.folder / ctx.exp.name
    paths = plot_tradeoff(series, stem, idle=idle, title=f"{ctx.exp.paper} (ours): {ctx.exp.title}")
    table = _summary_table(ctx, settings, ("power_weight", "risk_penalty"))
    tables[ctx.exp.name] = rp.markdown_table(table.columns, table.rows)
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
    items.append(
        f"Idle point measured on the test episodes: sum-power {idle[0]:g} W, sum-AoI {idle[1]:.1f}. The paper "
        f"describes it as the maximum AoI, M x A_max = {m * env.aoi_max}; ours is lower because every episode "
        f"starts with AoI 1 and lasts {env.episode_length} steps, so the time-averaged sum-AoI of never serving "
        f"is M x mean(min(t + 1, A_max)) = {idle[1]:.1f}."
    )
    if ctx.exp.name == "fig8":
        for ind in ("ma-ciql", "ma-ciqr", "ma-ciqr-cvar"):
            cen = CENTRAL_OF[ind]
            diffs = [
                _est(_find(summary, cen, s), "return_avg").mean - _est(_find(summary, ind, s), "return_avg").mean
                for s in settings
            ]
            diffs = [d for d in diffs if not math.isnan(d)]
            if diffs:
                items.append(
                    f"{_label(cen)} minus {_label(ind)} average return, mean over lambda: {float(np.mean(diffs)):+.4f}"
                )
    return [
        _image(
            ctx,
            paths,
            f"{ctx.exp.paper} (ours): time-averaged sum-AoI against sum-power (W) of the final "
            "policies, one point per lambda (mean over seeds, 95 % bootstrap intervals as error bars); the star "
            "is the idle point.",
        ),
        table,
        rp.Para("Our numbers for the paper's claims (computed, not tuned):"),
        rp.Bullets(items),
    ]


def render_trajectories(ctx: Context, tables: dict[str, str]) -> list[rp.Block]:
    """Fig. 6: one test episode of the seed-0 policies of MA-CIQR and MA-CIQR-CVaR."""
    from riskmarl.evaluate import TEST_SEED, rollout
    from riskmarl.policy import load_policy

    s = ctx.exp.settings(ctx.profile)[0]
    env = resolve(s.scenario, power_weight=s.power_weight, risk_penalty=s.risk_penalty)
    panels = []
    items = []
    for algo in ctx.exp.algos:
        cell = next((c for c in ctx.cells if c.algo == algo and c.seed == 0), None)
        path = run_dir_of(ctx.out, cell) / "policy.pt" if cell is not None else None
        if path is None or not path.is_file():
            items.append(f"{_label(algo)}: no finished seed-0 policy")
            continue
        policy = load_policy(path)
        traj = rollout(policy, env, episodes=1, seed=TEST_SEED, record_positions=True)
        assert traj.positions is not None
        steps_in = int(traj.in_risk_region[:, 0].any(axis=1).sum())
        panels.append(
            TrajectoryPanel(
                f"{_label(algo)} (seed 0): {steps_in} of {traj.in_risk_region.shape[0]} steps in the risk region",
                traj.positions[:, 0],
            )
        )
    blocks: list[rp.Block] = []
    if panels:
        paths = plot_trajectories(env, panels, ctx.folder / ctx.exp.name, suptitle=f"{ctx.exp.paper} (ours)")
        blocks.append(
            _image(
                ctx,
                paths,
                f"{ctx.exp.paper} (ours): the first test episode (seed {TEST_SEED}) of "
                "each seed-0 policy; shaded: risk region, crosses: devices, circle: start, square: end.",
            )
        )
    table = _summary_table(ctx, [s])
    tables[ctx.exp.name] = rp.markdown_table(table.columns, table.rows)
    blocks.append(table)
    summary = ctx.summary()
    a, b = (
        _est(_find(summary, "ma-ciqr", s), "violations_pct"),
        _est(_find(summary, "ma-ciqr-cvar", s), "violations_pct"),
    )
    if a.n and b.n:
        items.append(
            f"Violations (time steps with a UAV in the risk region, over all test episodes and seeds): "
            f"MA-CIQR {a.format(2, ' %')}, MA-CIQR-CVaR {b.format(2, ' %')}; difference "
            f"{b.mean - a.mean:+.2f} points (the paper: the CVaR policy avoids the region)."
        )
    if items:
        blocks += [rp.Para("Our numbers for the paper's claims (computed, not tuned):"), rp.Bullets(items)]
    return blocks


def render_table3(ctx: Context, tables: dict[str, str]) -> list[rp.Block]:
    """Table III: ours (mean ± CI over seeds) beside the paper's values, with the differences."""
    s = ctx.exp.settings(ctx.profile)[0]
    summary = ctx.summary()
    algos = [BEHAVIOUR_ALGO, *ctx.exp.algos]
    columns = [
        "algorithm",
        "average return",
        "paper",
        "Δ",
        "CVaR_0.15 return",
        "paper",
        "Δ",
        "violations %",
        "paper",
        "Δ",
        "n",
    ]
    md_rows: list[list[str]] = []
    csv_rows: list[dict[str, Any]] = []
    diffs: list[str] = []
    metrics = ("return_avg", "return_cvar", "violations_pct")
    for algo in algos:
        row = _find(summary, algo, s)
        paper = PAPER_TABLE3[algo]
        cells_md = [_label(algo)]
        record: dict[str, Any] = {"algorithm": _label(algo), "algo": algo, "n": row["n"] if row else 0}
        for metric, published, digits in zip(metrics, paper, (4, 4, 2), strict=True):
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
            if est.n:
                inside = "inside" if est.contains(published) else "outside"
                rel = 100.0 * delta / abs(published) if published else math.nan
                ci = f"; the paper's value is {inside} our 95 % interval" if est.n >= 2 else ""
                diffs.append(
                    f"{_label(algo)}, {metric}: ours {est.mean:.4g}, paper {published:.4g}, "
                    f"difference {delta:+.4g} ({rel:+.0f} % of the paper's){ci}"
                )
        cells_md.append(str(record["n"]))
        md_rows.append(cells_md)
        csv_rows.append(record)
    write_csv(ctx.folder / "table3.csv", csv_rows)
    text = rp.markdown_table(columns, md_rows)
    (ctx.folder / "table3.md").write_text(text + "\n")
    tables["table3"] = text
    ours_order = sorted(
        (a for a in algos if _find(summary, a, s)), key=lambda a: -_est(_find(summary, a, s), "return_avg").mean
    )
    paper_order = sorted(algos, key=lambda a: -PAPER_TABLE3[a][0])
    blocks: list[rp.Block] = [
        rp.Table(
            columns,
            md_rows,
            caption="Table III, ours (mean ± half-width of the 95 % bootstrap interval over "
            "training seeds; the online MA-DQN row is the one behaviour policy that collected the dataset, "
            "so it has no interval) beside the paper's values; Δ = ours - paper. Also in `table3/table3.csv`.",
        ),
        rp.Para("Where our results differ from the paper's, and by how much:"),
        rp.Bullets(diffs),
        rp.Para(
            "Ranking by average return, ours: "
            + " > ".join(_label(a) for a in ours_order)
            + "; the paper's: "
            + " > ".join(_label(a) for a in paper_order)
            + "."
        ),
    ]
    return blocks


RENDERERS: dict[str, Callable[[Context, dict[str, str]], list[rp.Block]]] = {
    "fig4": render_curves,
    "fig5": render_tradeoff,
    "fig6": render_trajectories,
    "fig7": render_curves,
    "fig8": render_tradeoff,
    "table3": render_table3,
}


__all__ = [
    "CENTRALISED",
    "EXPERIMENTS",
    "EXPERIMENT_DEFS",
    "FULL",
    "INDEPENDENT",
    "QUICK",
    "TRADEOFF_POWER_WEIGHTS",
    "Experiment",
    "Profile",
    "ReproduceResult",
    "Setting",
    "build_report",
    "convergence_epoch",
    "experiment_cells",
    "idle_point",
    "reproduce",
    "resolve_profile",
]
