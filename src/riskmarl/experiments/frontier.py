"""The risk frontier: one trained model acting on several risk measures, and what each costs.

A policy acts greedily on a risk measure ``rho`` of its return distribution
(:mod:`riskmarl.risk`): the paper's fixed heads maximise the mean of their N quantiles (the
CVaR_xi estimate of eq. (19)), any other measure inside their xi-tail by the measure's bin weights
``w_j = g(xi j / N) - g(xi (j - 1) / N)``, and an implicit quantile head any distortion measure at
its K acting fractions ``beta((2k - 1) / 2K)`` (:meth:`riskmarl.policy.QPolicy.with_risk`). The
frontier evaluates each run on each measure of a list with one batched greedy rollout of the same
test episodes (episode ``b`` on the environment seed ``seed + b``, :func:`riskmarl.evaluate.rollout`)
and records the paper's metrics: average return and CVaR_0.15 of the return (divided by 1000),
violations (% of time steps with a UAV in the risk region), mean AoI and sum power, plus the tail
diagnostics CVaR_0.05 / CVaR_0.25 of the return.

Runs are grouped by their algorithm (``meta["algo"]`` of the policy file). Each group's point at a
measure is the mean over its runs with a 95 % percentile-bootstrap interval over the runs
(:func:`riskmarl.stats.estimate`: 10,000 resamples, seed 0), on both axes of the
figure: average return against violations, and CVaR_0.15 against violations, a group's measures
connected in the order given. *Reference* runs (e.g. the paper's fixed-xi MA-CCQR-CVaR) are
evaluated on their own measure only and drawn as single points.

A fixed head that cannot represent a measure (a xi-scaled head and a measure reading beyond its
xi-tail) is skipped for that measure with a warning; a measure no run can represent is an error.

The figure, the JSON rows and the output folder are :mod:`riskmarl.experiments.frontier_figure`'s.

Layers: this module is part of :mod:`riskmarl.experiments`, above its names of the presets
(:mod:`~riskmarl.experiments.groups`) and below its figure
(:mod:`~riskmarl.experiments.frontier_figure`) and the cells and renderers of ``riskmarl reproduce
frontier``; its statistics are :mod:`riskmarl.stats` and the CLI (``riskmarl frontier``) sits above
it. It takes loaded policies, not paths.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from riskmarl import evaluate as ev
from riskmarl.envs.meta import env_meta
from riskmarl.errors import ConfigError
from riskmarl.io import atomic_write_csv
from riskmarl.policy import QPolicy
from riskmarl.risk import RiskMeasure, parse_risk
from riskmarl.stats import BOOTSTRAP_SEED, CONFIDENCE, N_RESAMPLES, Estimate, aggregate, estimate_of
from riskmarl.validation import check_int, check_seed

#: The measures of ``riskmarl frontier`` by default (``--risk``).
DEFAULT_MEASURES = "mean,cvar:0.5,cvar:0.25,cvar:0.1,cvar:0.05,wang:-0.75"
#: The first columns of ``frontier.csv``, in this order.
FRONTIER_COLUMNS = ("run", "seed", "risk", "return_avg", "return_cvar", "violations_pct", "mean_aoi", "sum_power_w")
#: The further columns of ``frontier.csv``, after :data:`FRONTIER_COLUMNS`.
EXTRA_COLUMNS = ("algo", "head", "role", "return_cvar_05", "return_cvar_25", "episodes", "test_seed", "policy_sha256")
COLUMNS = (*FRONTIER_COLUMNS, *EXTRA_COLUMNS)
#: The metrics of a frontier row (floats), aggregated over a group's runs.
METRICS = ("return_avg", "return_cvar", "violations_pct", "mean_aoi", "sum_power_w", "return_cvar_05", "return_cvar_25")
#: The columns that identify a row: a cached row with the same values is the same evaluation.
KEY_COLUMNS = ("run", "risk", "role", "episodes", "test_seed", "policy_sha256")
#: ``role`` of a run: on every measure of the list, or on its own measure only.
Role = Literal["frontier", "reference"]
ROLES: tuple[Role, ...] = ("frontier", "reference")

Warn = Callable[[str], None]


def warn_stderr(message: str) -> None:
    """Print ``riskmarl: warning: MESSAGE`` on stderr (the default of :func:`run_frontier`)."""
    print(f"riskmarl: warning: {message}", file=sys.stderr)


# ================================================================================ runs and tasks
@dataclass(frozen=True)
class FrontierRun:
    """One trained policy in the frontier: ``label`` names it in ``frontier.csv`` (the path as
    given), ``role`` says whether it acts on every measure or on its own only, ``sha256`` is its
    file's hash (empty if unknown; the cache key)."""

    label: str
    policy: QPolicy
    role: Role = "frontier"
    sha256: str = ""

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ConfigError(f"role: {self.role!r} is not allowed; allowed: {', '.join(ROLES)}")

    @property
    def algo(self) -> str:
        """The group of the run: the algorithm of the policy's metadata (``unnamed`` if none)."""
        algo = self.policy.meta.get("algo")
        return str(algo) if algo else "unnamed"

    @property
    def seed(self) -> int | str:
        """The run's training seed from the policy's metadata, ``""`` if it does not say."""
        seed = self.policy.meta.get("seed")
        return int(seed) if isinstance(seed, int | np.integer) and not isinstance(seed, bool) else ""

    def describe(self) -> str:
        """``RUN (ALGO, fixed head, risk_level 0.15)``, for warnings."""
        level = f", risk_level {self.policy.risk_level:g}" if self.policy.head == "fixed" else ""
        return f"{self.label} ({self.algo}, {self.policy.head} head{level})"


@dataclass(frozen=True)
class Task:
    """One rollout of the frontier: ``run`` acting on ``measure``."""

    run: FrontierRun
    measure: RiskMeasure

    @property
    def policy(self) -> QPolicy:
        return self.run.policy.with_risk(self.measure)


def plan(
    runs: Sequence[FrontierRun], measures: Sequence[RiskMeasure | str], warn: Warn | None = warn_stderr
) -> list[Task]:
    """The rollouts of the frontier: each ``frontier`` run on each measure its head can represent
    (run-major, measures in the order given), each ``reference`` run on its own measure.

    A run whose head cannot represent a measure is skipped for it, with ``warn(reason)``; a measure
    that no ``frontier`` run can represent raises :class:`ConfigError` naming it and the first
    refusal's reason. Duplicate runs (the same label) raise :class:`ConfigError`.
    """
    wanted = [parse_risk(m) for m in measures]
    labels = [r.label for r in runs]
    dup = next((label for label in labels if labels.count(label) > 1), None)
    if dup is not None:
        raise ConfigError(f"RUN: {dup} is listed twice (as a run or a reference); allowed: each run once")
    frontier = [r for r in runs if r.role == "frontier"]
    if wanted and not frontier:
        raise ConfigError("RUN: no run to evaluate on the measures; allowed: at least one run (besides references)")
    tasks: list[Task] = []
    skipped: list[tuple[FrontierRun, RiskMeasure, str]] = []
    for run in frontier:
        for measure in wanted:
            try:
                run.policy.with_risk(measure)
            except ConfigError as exc:
                skipped.append((run, measure, str(exc).removeprefix("risk: ")))
                continue
            tasks.append(Task(run, measure))
    for measure in wanted:
        reasons = [why for _, m, why in skipped if m == measure]
        if len(reasons) == len(frontier):
            raise ConfigError(
                f"--risk: {measure.spec} cannot be represented by any of the {len(frontier)} runs "
                f"(first: {reasons[0]})"
            )
    if warn is not None:
        for run, measure, why in skipped:
            warn(f"{run.describe()} cannot act on {measure.spec}: skipped ({why})")
    tasks += [Task(run, run.policy.measure) for run in runs if run.role == "reference"]
    return tasks


def check_frontier_episodes(runs: Iterable[FrontierRun], episodes: Any, seed: Any) -> int:
    """``episodes`` must fit a rollout of every run's scenario (:func:`riskmarl.evaluate.check_episodes`)
    and ``seed`` start that many episodes; returns ``episodes`` as an ``int``."""
    count = 0
    for run in runs:
        try:
            if run.policy.env_spec is not None:  # a PettingZoo env's policy: episode lengths are its own
                check_int("episodes", episodes, 1)
                count = int(episodes)
                continue
            count = ev.check_episodes(episodes, run.policy.env_config)
        except ConfigError as exc:
            raise ConfigError("--episodes: " + str(exc).removeprefix("episodes: ")) from None
    check_seed("--seed", seed, max(count, 1))
    return count


# ================================================================================ evaluation
def evaluate_task(
    task: Task, episodes: int, seed: int = ev.TEST_SEED, violation_info: str | None = None
) -> dict[str, Any]:
    """One row of ``frontier.csv``: the run on the measure, ``episodes`` test episodes from ``seed``.

    The policy runs on its own env (:func:`riskmarl.evaluate.rollout`): returns in the env's report
    units, violations from ``violation_info`` for a PettingZoo env (refused for a UAV policy,
    whose violations are the risk region's). A metric the env does not report (a PettingZoo env's
    AoI and power; violations without a key) is NaN in the row."""
    policy = task.policy
    if violation_info is not None and env_meta(policy.env).has_violations:
        raise ConfigError("--violation-info: is for policies of PettingZoo envs; a UAV policy's violations "
                          "are the risk region's")
    key: dict[str, Any] = {} if violation_info is None else {"violation_key": violation_info}
    result = ev.rollout(policy, policy.env, episodes=episodes, seed=seed, **key)
    metrics, tail = result.metrics(), result.tail_metrics()
    row: dict[str, Any] = {"run": task.run.label, "seed": task.run.seed, "risk": task.measure.spec}
    row.update({k: float(metrics.get(k, math.nan)) for k in FRONTIER_COLUMNS[3:]})
    row.update(
        {
            "algo": task.run.algo,
            "head": policy.head,
            "role": task.run.role,
            "return_cvar_05": float(tail["return_cvar_05"]),
            "return_cvar_25": float(tail["return_cvar_25"]),
            "episodes": int(episodes),
            "test_seed": int(seed),
            "policy_sha256": task.run.sha256,
        }
    )
    return row


def row_key(row: Mapping[str, Any]) -> tuple[str, ...]:
    """The identity of a row (:data:`KEY_COLUMNS`), as text, so that rows read back from a CSV match."""
    return tuple(str(row.get(k, "")) for k in KEY_COLUMNS)


def _progress_bar(total: int, progress: bool) -> Any:
    if not progress or not sys.stderr.isatty():
        return None
    from tqdm.auto import tqdm  # lazy: import cost, only with a progress bar

    return tqdm(total=total, unit="rollout", desc="frontier", dynamic_ncols=True, leave=False)


def run_frontier(
    runs: Sequence[FrontierRun],
    measures: Sequence[RiskMeasure | str],
    episodes: int = 1000,
    seed: int = ev.TEST_SEED,
    progress: bool = False,
    warn: Warn | None = warn_stderr,
    cached: Iterable[Mapping[str, Any]] = (),
    threads: int = 1,
    violation_info: str | None = None,
) -> list[dict[str, Any]]:
    """The frontier's rows (:data:`COLUMNS`), one per rollout of :func:`plan`, in its order.

    ``cached``: rows of an earlier ``frontier.csv`` (:func:`read_frontier_csv`); a task whose
    :func:`row_key` (run, measure, role, episodes, test seed and the policy file's hash) is among
    them reuses that row instead of a rollout. ``progress``: a tqdm bar over the rollouts, only on
    a terminal. ``threads``: torch intra-op threads of the rollouts (default 1, as the learner's
    per-epoch evaluation: the same numbers on any machine; 0 = torch's default, faster on an idle
    machine with several cores, much slower on a busy one). ``violation_info``: PettingZoo envs'
    violation key (:func:`evaluate_task`); cached rows are not reused with it (they do not record it).
    """
    check_int("--threads", threads, 0)
    episodes = check_frontier_episodes(runs, episodes, seed)
    tasks = plan(runs, measures, warn)
    reuse = {row_key(r): dict(r) for r in cached}
    rows: list[dict[str, Any]] = []
    bar = _progress_bar(len(tasks), progress)
    try:
        for task in tasks:
            key = row_key(
                {
                    "run": task.run.label,
                    "risk": task.measure.spec,
                    "role": task.run.role,
                    "episodes": episodes,
                    "test_seed": seed,
                    "policy_sha256": task.run.sha256,
                }
            )
            hit = reuse.get(key) if task.run.sha256 and violation_info is None else None
            if hit is None:
                with ev.torch_threads(threads):
                    hit = evaluate_task(task, episodes, seed, violation_info)
            rows.append(dict(hit))
            if bar is not None:
                bar.set_postfix_str(f"{task.run.algo} {task.measure.spec}", refresh=False)
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return rows


# ================================================================================ files
def _cell(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return ""
    if isinstance(value, float):
        return repr(value)
    return value


def frontier_csv_text_rows(rows: Sequence[Mapping[str, Any]]) -> list[list[Any]]:
    """``rows`` as CSV cells in the order of :data:`COLUMNS` (floats exact, NaN empty)."""
    return [[_cell(row.get(c, "")) for c in COLUMNS] for row in rows]


def write_frontier_csv(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write ``frontier.csv`` (:data:`COLUMNS`) atomically."""
    return atomic_write_csv(path, COLUMNS, frontier_csv_text_rows(rows))


def read_frontier_csv(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a ``frontier.csv`` with the metrics as floats and ``episodes`` / ``test_seed`` /
    ``seed`` as integers; no rows for a missing or unreadable file or one with other columns."""
    path = Path(path)
    if not path.is_file():
        return []
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            if tuple(reader.fieldnames or ())[: len(COLUMNS)] != COLUMNS:
                return []
            raw = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error):
        return []
    rows = []
    for r in raw:
        try:
            row: dict[str, Any] = {k: r.get(k, "") for k in COLUMNS}
            for k in METRICS:
                row[k] = float(row[k]) if row[k] != "" else math.nan
            for k in ("episodes", "test_seed"):
                row[k] = int(row[k])
            row["seed"] = int(row["seed"]) if row["seed"] != "" else ""
        except (TypeError, ValueError):
            continue
        rows.append(row)
    return rows


# ================================================================================ aggregation
def summarise(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (role, algo, risk), in first-seen order: ``n`` runs and, for every metric of
    :data:`METRICS`, ``<metric>_mean``, ``_ci_low``, ``_ci_high`` (the 95 % bootstrap interval of the
    mean over the runs; NaN with one run) and ``_n`` (:func:`riskmarl.stats.aggregate`)."""
    return aggregate(rows, ("role", "algo", "risk"), METRICS)


def point(
    summary: Sequence[Mapping[str, Any]], algo: str, risk: str, role: Role = "frontier"
) -> Mapping[str, Any] | None:
    """The :func:`summarise` row of ``algo`` on ``risk`` (None if no run of it was evaluated there)."""
    spec = parse_risk(risk).spec
    for row in summary:
        if row["role"] == role and row["algo"] == algo and row["risk"] == spec:
            return row
    return None


def values(
    rows: Sequence[Mapping[str, Any]], algo: str, risk: str, metric: str, role: Role = "frontier"
) -> dict[str, float]:
    """``{run: value}`` of ``metric`` for the runs of ``algo`` on ``risk``."""
    spec = parse_risk(risk).spec
    return {
        str(r["run"]): float(r[metric])
        for r in rows
        if r["role"] == role and r["algo"] == algo and r["risk"] == spec
    }


def _percentile_interval(samples: np.ndarray, confidence: float) -> tuple[float, float]:
    finite = samples[np.isfinite(samples)]
    if finite.size == 0:
        return (math.nan, math.nan)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(finite, [alpha, 1.0 - alpha])
    return float(low), float(high)


def paired_relative_change(
    treated: Sequence[float] | np.ndarray,
    baseline: Sequence[float] | np.ndarray,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> Estimate:
    """The relative change ``(mean(x) - mean(y)) / |mean(y)|`` of paired values (run ``k`` gives
    ``x_k`` on one measure and ``y_k`` on the other), with a percentile-bootstrap interval that
    resamples the runs (pairs kept together). NaN when ``mean(y) = 0``; no interval with one run."""
    x = np.asarray(treated, dtype=np.float64).ravel()
    y = np.asarray(baseline, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"treated and baseline: paired values of the same runs expected, found {x.size} and {y.size}")
    n = x.size
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_y = y.mean()
        rel = (x.mean() - mean_y) / abs(mean_y) if mean_y != 0 else math.nan
        if n < 2 or math.isnan(rel):
            return Estimate(float(rel), math.nan, math.nan, n)
        idx = np.random.default_rng(seed).integers(0, n, size=(n_resamples, n))  # [R, n] runs drawn
        xm, ym = x[idx].mean(axis=1), y[idx].mean(axis=1)
        samples = (xm - ym) / np.abs(ym)
    low, high = _percentile_interval(samples, confidence)
    return Estimate(float(rel), low, high, n)


def difference_of_means(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> Estimate:
    """``mean(a) - mean(b)`` of two independent groups of runs, with a percentile-bootstrap
    interval that resamples each group on its own; no interval when a group has one run
    (``n`` is the smaller group's size)."""
    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    n = min(x.size, y.size)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    diff = float(x.mean() - y.mean())
    if n < 2:
        return Estimate(diff, math.nan, math.nan, n)
    rng = np.random.default_rng(seed)
    xm = x[rng.integers(0, x.size, size=(n_resamples, x.size))].mean(axis=1)
    ym = y[rng.integers(0, y.size, size=(n_resamples, y.size))].mean(axis=1)
    low, high = _percentile_interval(xm - ym, confidence)
    return Estimate(diff, low, high, n)


TABLE_COLUMNS = ("algorithm", "risk", "n", "average return", "CVaR_0.15 return", "violations %")


def summary_table(summary: Sequence[Mapping[str, Any]], measures: Sequence[RiskMeasure | str]) -> list[list[str]]:
    """Rows of :data:`TABLE_COLUMNS`: per group (the reference runs last, marked) and measure, in
    the order of ``measures``, the mean ± half-width of the 95 % interval over the runs."""
    order = [parse_risk(m).spec for m in measures]
    out: list[list[str]] = []
    for role in ROLES:
        for algo in dict.fromkeys(str(r["algo"]) for r in summary if r["role"] == role):
            specs = order if role == "frontier" else [str(r["risk"]) for r in summary if r["algo"] == algo]
            for spec in dict.fromkeys(specs):
                row = point(summary, algo, spec, role)
                if row is None:
                    continue
                name = _label(algo) + (" (reference)" if role == "reference" else "")
                out.append(
                    [
                        name,
                        spec,
                        str(row["n"]),
                        estimate_of(row, "return_avg").format(4),
                        estimate_of(row, "return_cvar").format(4),
                        estimate_of(row, "violations_pct").format(2),
                    ]
                )
    return out


def _label(algo: str) -> str:
    from riskmarl.experiments.groups import paper_name  # lazy: plotting only

    return paper_name(algo)


__all__ = [
    "COLUMNS",
    "DEFAULT_MEASURES",
    "EXTRA_COLUMNS",
    "FRONTIER_COLUMNS",
    "KEY_COLUMNS",
    "METRICS",
    "ROLES",
    "TABLE_COLUMNS",
    "FrontierRun",
    "Task",
    "check_frontier_episodes",
    "difference_of_means",
    "evaluate_task",
    "paired_relative_change",
    "plan",
    "point",
    "read_frontier_csv",
    "row_key",
    "run_frontier",
    "summarise",
    "summary_table",
    "values",
    "warn_stderr",
    "write_frontier_csv",
]
