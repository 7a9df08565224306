"""Learning curves of run folders: a metric of ``metrics.csv`` per epoch, seeds grouped into one band.

Every run folder of :func:`riskmarl.training.train` holds ``metrics.csv``, one row per finished epoch
(:data:`riskmarl.runfolder.METRICS_COLUMNS`: ``epoch``, the losses, the test metrics of the
greedy evaluation after the epoch, the timings). :func:`plot_learning_curves` draws one panel per
metric with one line per *group* of runs:

- **What is read.** Each path is a run folder (its ``metrics.csv``), a ``metrics.csv`` file, or a
  folder searched for run folders: a sweep or reproduce output folder (``DIR/runs/<cell>/``,
  :mod:`riskmarl.experiments.sweep`) or any folder of runs. A run named directly must have a
  finished epoch; runs found by a search that have none yet (a sweep in progress) are skipped.
- **Groups.** Runs that differ only in their training seed form one group: the cells of a sweep by
  the sweep's own group (``cells.csv``'s ``group`` column, which is the cell's folder name without
  ``__seed=S``); other runs by their ``config.json`` (the ``TrainConfig`` without ``seed``,
  ``epochs``, ``threads``, ``tensorboard`` and the dataset's path, with the dataset's checksum in
  its place, so that one dataset given by two paths or by its name is one dataset).
- **Lines and bands.** The line is the mean over the group's runs, up to the last epoch they all
  have. The band (``band="ci"``, the default) is the pointwise 95 % percentile-bootstrap interval
  of that mean, the seeds resampled jointly over epochs
  (:func:`riskmarl.stats.bootstrap_band`), or (``band="range"``) the minimum and
  maximum over the runs. A group of one run has no band. Groups whose runs have one row each (a
  sweep's behaviour or idle cells, evaluated once at epoch 0) are drawn as a dotted horizontal
  line across the panel.
- **Labels.** A group is named by its algorithm, plus the fewest parameters that tell the groups
  apart (``ma-ccqr, risk_penalty=300``), and the number of runs. The returns are in each env's
  units (:class:`riskmarl.envs.meta.EnvMeta`, read from the runs' ``config.json``): the UAV
  world's are the paper's, the episode sum of the test reward divided by 1000, and their axes say
  ``/ 1000``; a PettingZoo env's are its own (the episode sum of the agents' rewards), and their
  axes say no more than that (:func:`return_unit`).

Without ``out`` the figure goes to ``learning-curves-<metric>[-<metric>...].png`` in the current
directory (never into the run or sweep folders, which hold only what riskmarl's runs wrote); the
file is written atomically (:func:`riskmarl.io.atomic_path`) and replaced if it exists.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from riskmarl.errors import CheckpointError, ConfigError
from riskmarl.io import atomic_path, is_temporary, read_metrics_csv
from riskmarl.stats import bootstrap_band

METRICS_FILE = "metrics.csv"
CONFIG_FILE = "config.json"
#: The table and the cell list of a sweep folder (beside its ``runs/``).
CELLS_FILE, SWEEP_FILE = "cells.csv", "sweep.json"
#: Fields of a run's ``TrainConfig`` that do not make another setting.
NOT_SETTING = ("seed", "epochs", "threads", "tensorboard", "dataset")
#: The two kinds of band.
BANDS = ("ci", "range")
BAND_TEXT = {
    "ci": "band: 95 % bootstrap CI of the mean over runs",
    "range": "band: min-max over runs",
}
#: Axis labels of the test metrics (the returns in the paper's units; :func:`axis_label` puts in
#: the unit of the runs' env).
AXIS_LABELS = {
    "return_avg": "mean test return / 1000",
    "return_cvar": "CVaR_0.15 of the test return / 1000",
    "violations_pct": "violations (% of test steps)",
    "mean_aoi": "mean AoI",
    "sum_aoi": "sum AoI",
    "sum_power_w": "sum power (W)",
    "sum_power": "lambda * sum power",
    "train_s": "training time per epoch (s)",
    "eval_s": "evaluation time per epoch (s)",
}
#: Parameters added to a label at most, to tell groups apart.
MAX_LABEL_KEYS = 4
DEFAULT_METRIC = "return_avg"


@dataclass(frozen=True)
class Run:
    """One run folder: its rows, its group and its seed."""

    path: Path
    rows: list[dict[str, Any]]
    key: tuple[str, ...]
    """The group it belongs to (runs with equal keys differ only in their seed)."""
    params: dict[str, Any]
    """The group's parameters (what the labels are made of)."""
    seed: Any


@dataclass(frozen=True)
class GroupCurve:
    """One metric of one group: the mean over its runs per epoch, and the band."""

    label: str
    runs: tuple[Path, ...]
    seeds: tuple[Any, ...]
    epochs: np.ndarray  # [E]
    mean: np.ndarray  # [E]
    low: np.ndarray  # [E] (NaN for a single run with band="ci")
    high: np.ndarray  # [E]

    @property
    def n(self) -> int:
        return len(self.runs)

    @property
    def evaluation_only(self) -> bool:
        """A group of runs evaluated once without training (one row, epoch 0: a sweep's behaviour
        and idle cells): drawn as a level across the panel."""
        return self.epochs.size == 1 and self.epochs[0] == 0


# ------------------------------------------------------------------------------------ finding runs
def find_runs(path: str | os.PathLike[str]) -> tuple[list[Path], bool]:
    """The run folders of ``path`` and whether it named a run itself (rather than a folder that
    was searched). :class:`CheckpointError` for a missing path or one without any ``metrics.csv``."""
    path = Path(path)
    if path.is_file() and path.name == METRICS_FILE:
        return [path.parent], True
    if not path.exists():
        raise CheckpointError(f"{path}: no such file or folder; allowed: a run folder, a sweep folder, a metrics.csv")
    if not path.is_dir():
        raise CheckpointError(f"{path}: not a run folder or a metrics.csv; allowed: a run folder or a sweep folder")
    if (path / METRICS_FILE).is_file():
        return [path], True
    found = sorted(
        p.parent
        for p in path.rglob(METRICS_FILE)
        if p.is_file() and not any(is_temporary(part) for part in p.relative_to(path).parts)
    )
    if not found:
        raise CheckpointError(
            f"{path}: no metrics.csv found; allowed: a run folder of `riskmarl train` (RUN/metrics.csv) or a "
            "sweep / reproduce output folder (DIR/runs/<cell>/metrics.csv)"
        )
    return found, False


def read_rows(run_dir: Path) -> list[dict[str, Any]]:
    """The rows of ``run_dir/metrics.csv`` (:func:`riskmarl.io.read_metrics_csv`); one line of
    :class:`CheckpointError` for a file that cannot be read or has no ``epoch`` column."""
    path = run_dir / METRICS_FILE
    try:
        rows = read_metrics_csv(path)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CheckpointError(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None
    if rows and not all(_is_number(row.get("epoch")) for row in rows):
        raise CheckpointError(f"{path}: epoch: expected a number in every row, found a row without one")
    return rows


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _sweep_of(run_dir: Path) -> Path | None:
    """The sweep folder of a cell's run folder ``DIR/runs/<cell>`` (DIR holds ``cells.csv``, or
    ``sweep.json`` while its first run is still going)."""
    parent = run_dir.parent
    if parent.name != "runs":
        return None
    return parent.parent if any((parent.parent / name).is_file() for name in (CELLS_FILE, SWEEP_FILE)) else None


def _cells(sweep: Path, cache: dict[Path, dict[str, dict[str, str]]]) -> dict[str, dict[str, str]]:
    """``cells.csv`` of a sweep by cell name (read once per sweep; an unreadable table is empty)."""
    if sweep not in cache:
        try:
            with open(sweep / CELLS_FILE, newline="", encoding="utf-8") as fh:
                cache[sweep] = {row["name"]: row for row in csv.DictReader(fh) if row.get("name")}
        except (OSError, UnicodeDecodeError, csv.Error, KeyError):
            cache[sweep] = {}
    return cache[sweep]


def _parse_group(group: str) -> dict[str, Any]:
    """A sweep group's name ``algo=A__k1=v1__k2=v2`` as ``{"algo": "A", "k1": "v1", ...}``."""
    params: dict[str, Any] = {}
    for part in group.split("__"):
        key, sep, value = part.partition("=")
        params[key if sep else "cell"] = value if sep else part
    return params


def _identify(
    run_dir: Path, cells: dict[Path, dict[str, dict[str, str]]]
) -> tuple[tuple[str, ...], dict[str, Any], Any]:
    """(group key, parameters, seed) of a run folder (see the module docstring)."""
    sweep = _sweep_of(run_dir)
    if sweep is not None:
        row = _cells(sweep, cells).get(run_dir.name, {})
        group = row.get("group") or run_dir.name.rsplit("__seed=", 1)[0]
        seed: Any = row.get("seed") or (run_dir.name.rsplit("__seed=", 1)[1] if "__seed=" in run_dir.name else None)
        seed = int(seed) if isinstance(seed, str) and seed.lstrip("-").isdigit() else seed
        params = {**_parse_group(group), "sweep": sweep.name}
        return ("sweep", str(sweep.resolve()), group), params, seed
    try:
        info = json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        info = None
    train = info.get("train") if isinstance(info, dict) else None
    if not isinstance(train, dict):
        return ("run", str(run_dir.resolve())), {"run": run_dir.name}, None
    params = {k: v for k, v in _flatten(train).items() if k.split(".", 1)[0] not in NOT_SETTING}
    params["dataset"] = str(info.get("dataset_sha256") or train.get("dataset"))[:12]
    return ("train", json.dumps(params, sort_keys=True, default=str)), params, train.get("seed")


def _flatten(value: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, item in value.items():
        if isinstance(item, dict):
            out.update(_flatten(item, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = item
    return out


def load_runs(paths: Sequence[str | os.PathLike[str]]) -> list[Run]:
    """Every run of ``paths`` (each counted once), with its rows, group and seed. A run named
    directly without any finished epoch, and paths without any run that has one, raise
    :class:`CheckpointError`."""
    if not paths:
        raise ConfigError("paths: none given; allowed: one or more run or sweep folders")
    runs: list[Run] = []
    seen: set[Path] = set()
    cells: dict[Path, dict[str, dict[str, str]]] = {}
    for path in paths:
        folders, direct = find_runs(path)
        found = 0
        for folder in folders:
            if folder.resolve() in seen:
                found += 1
                continue
            rows = read_rows(folder)
            if not rows:
                if direct:
                    raise CheckpointError(
                        f"{folder / METRICS_FILE}: an empty run (no finished epoch yet); allowed: a run with at "
                        "least one finished epoch"
                    )
                continue
            seen.add(folder.resolve())
            key, params, seed = _identify(folder, cells)
            runs.append(Run(folder, rows, key, params, seed))
            found += 1
        if not found:
            raise CheckpointError(
                f"{path}: every run found is empty (no finished epoch yet in any of its {len(folders)} metrics.csv)"
            )
    return runs


# ------------------------------------------------------------------------------------ curves
def numeric_columns(runs: Iterable[Run]) -> list[str]:
    """The columns (but ``epoch``) whose every value is a number in some run, in first-seen order."""
    out: dict[str, None] = {}
    for run in runs:
        for column in run.rows[0]:
            if column != "epoch" and all(_is_number(row.get(column)) for row in run.rows):
                out.setdefault(column, None)
    return list(out)


def _has(run: Run, metric: str) -> bool:
    return all(_is_number(row.get(metric)) for row in run.rows)


def check_metrics(runs: Sequence[Run], metrics: Sequence[str]) -> None:
    """:class:`ConfigError` (listing the numeric columns) for a metric that no run has as a number."""
    columns = numeric_columns(runs)
    if not metrics:
        raise ConfigError(f"--metric: none given; allowed: {', '.join(columns)}")
    for metric in metrics:
        if metric not in columns:
            raise ConfigError(
                f"--metric: {metric!r} is not a numeric column of the runs' metrics.csv; allowed: {', '.join(columns)}"
            )


def _labels(groups: list[list[Run]]) -> list[str]:
    """The label of each group: its algorithm (or run name), plus the fewest parameters (at most
    :data:`MAX_LABEL_KEYS`) that tell the groups apart; the folder name where they do not."""
    params = [g[0].params for g in groups]
    base = [str(p.get("algo", p.get("run", p.get("cell", "run")))) for p in params]
    keys = sorted({k for p in params for k in p if k not in ("algo", "run", "cell")})
    varying = [k for k in keys if len({json.dumps(p.get(k), default=str) for p in params}) > 1]
    chosen: list[str] = []

    def text(i: int, using: list[str]) -> str:
        extra = [f"{k}={_short(params[i][k])}" for k in using if k in params[i]]
        return ", ".join([base[i], *extra])

    def distinct(using: list[str]) -> int:
        return len({text(i, using) for i in range(len(groups))})

    while distinct(chosen) < len(groups) and len(chosen) < MAX_LABEL_KEYS:
        options = [k for k in varying if k not in chosen]
        if not options:
            break
        best = max(options, key=lambda k: (distinct([*chosen, k]), -options.index(k)))
        if distinct([*chosen, best]) == distinct(chosen):
            break
        chosen.append(best)
    labels = [text(i, chosen) for i in range(len(groups))]
    if len(set(labels)) < len(labels):
        labels = [f"{label} ({groups[i][0].path.name})" for i, label in enumerate(labels)]
    return labels


def _short(value: Any) -> str:
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return text if len(text) <= 40 else text[:37] + "..."


def group_runs(runs: Sequence[Run]) -> list[tuple[str, list[Run]]]:
    """The runs by group (in first-seen order), each group with its label."""
    groups: dict[tuple[str, ...], list[Run]] = {}
    for run in runs:
        groups.setdefault(run.key, []).append(run)
    members = list(groups.values())
    return list(zip(_labels(members), members, strict=True))


def group_curve(label: str, runs: Sequence[Run], metric: str, band: str = "ci") -> GroupCurve:
    """The mean of ``metric`` over ``runs`` per epoch, up to the last epoch they all have, with the
    band (``ci``: 95 % bootstrap interval of the mean; ``range``: min-max)."""
    if band not in BANDS:
        raise ConfigError(f"band: {band!r} is not a band; allowed: {', '.join(BANDS)}")
    length = min(len(r.rows) for r in runs)
    values = np.array([[row[metric] for row in r.rows[:length]] for r in runs], dtype=np.float64)  # [S, E]
    epochs = np.array([row["epoch"] for row in runs[0].rows[:length]], dtype=np.float64)
    if band == "ci":
        low, high = bootstrap_band(values)
    else:
        low, high = values.min(axis=0), values.max(axis=0)
    return GroupCurve(
        label=label,
        runs=tuple(r.path for r in runs),
        seeds=tuple(r.seed for r in runs),
        epochs=epochs,
        mean=values.mean(axis=0),
        low=low,
        high=high,
    )


def learning_curves(
    paths: Sequence[str | os.PathLike[str]], metrics: Sequence[str] = (DEFAULT_METRIC,), band: str = "ci"
) -> dict[str, list[GroupCurve]]:
    """For every metric, the curve of every group of runs of ``paths`` that has it (see the module
    docstring); errors as :func:`load_runs` and :func:`check_metrics`."""
    runs = load_runs(paths)
    check_metrics(runs, metrics)
    groups = group_runs(runs)
    out: dict[str, list[GroupCurve]] = {}
    for metric in dict.fromkeys(metrics):
        out[metric] = [
            group_curve(label, having, metric, band)
            for label, members in groups
            if (having := [r for r in members if _has(r, metric)])
        ]
    return out


# ------------------------------------------------------------------------------------ the figure
#: The unit of the UAV world's returns (the paper's, :data:`riskmarl.envs.meta.UAV_RETURN_SCALE`).
PAPER_UNIT = "/ 1000"


def axis_label(metric: str, unit: str = PAPER_UNIT) -> str:
    """The y-axis label of a metric; the returns say their env's ``unit`` (the UAV world's
    ``/ 1000``, the paper's units; a PettingZoo env's ``""``, its own units)."""
    if metric in AXIS_LABELS:
        label = AXIS_LABELS[metric]
    else:
        label = f"{metric} {PAPER_UNIT}" if metric.startswith("return") else metric
    if metric.startswith("return") and label.endswith(PAPER_UNIT) and unit != PAPER_UNIT:
        label = label[: -len(PAPER_UNIT)].rstrip()
        label = f"{label} {unit}" if unit else label
    return label


def run_env_meta(run_dir: Path) -> Any:
    """The :class:`riskmarl.envs.meta.EnvMeta` of a run folder's env, from its ``config.json``
    (``env_config``: a UAV scenario; ``env``: a PettingZoo spec); None if it names neither."""
    # lazy: import cost: gymnasium and PettingZoo only where an env is built
    from riskmarl.envs import EnvConfig
    from riskmarl.envs.meta import env_meta
    from riskmarl.envs.pz import PZEnvSpec

    try:
        record = json.loads((run_dir / CONFIG_FILE).read_text())
        if "env_config" in record:
            return env_meta(EnvConfig.from_dict(record["env_config"]))
        if "env" in record:
            return env_meta(PZEnvSpec.from_dict(record["env"]))
    except (OSError, ValueError, TypeError, KeyError, ConfigError):
        return None
    return None


def return_unit(runs: Iterable[Path]) -> str:
    """The unit of the returns of ``runs`` (:attr:`riskmarl.envs.meta.EnvMeta.return_unit`): their
    env's when they share one, ``(units of each env)`` for runs of envs with different units, and
    the paper's ``/ 1000`` for runs whose env is not recorded (older run folders of the UAV world)."""
    units = {meta.return_unit if (meta := run_env_meta(Path(r))) is not None else PAPER_UNIT for r in runs}
    if len(units) > 1:
        return "(units of each env)"
    return units.pop() if units else PAPER_UNIT


def curves_figure(curves: dict[str, list[GroupCurve]], band: str = "ci") -> Any:
    """One panel per metric (at most three side by side), one line and band per group; one legend."""
    # lazy: plotting only (import cost of matplotlib)
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    metrics = list(curves)
    ncols = min(3, len(metrics))
    nrows = math.ceil(len(metrics) / ncols)
    fig = Figure(figsize=(5.2 * ncols + 2.6, 3.9 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    colours = [f"C{i % 10}" for i in range(len({c.label for cs in curves.values() for c in cs}))]
    colour_of: dict[str, str] = {}
    for ax, metric in zip(axes, metrics, strict=False):
        trained = [c for c in curves[metric] if not c.evaluation_only]
        span = (
            (min(float(c.epochs[0]) for c in trained), max(float(c.epochs[-1]) for c in trained)) if trained else None
        )
        for c in curves[metric]:
            colour = colour_of.setdefault(c.label, colours[len(colour_of) % len(colours)])
            label = f"{c.label} (n={c.n})"
            if c.evaluation_only:
                label += ", evaluated once"
                ax.axhline(c.mean[0], color=colour, linestyle=":", linewidth=1.4, label=label)
                if c.n >= 2 and np.isfinite(c.low[0]):
                    ax.axhspan(c.low[0], c.high[0], color=colour, alpha=0.12, linewidth=0)
                continue
            ax.plot(
                c.epochs, c.mean, color=colour, linewidth=1.6, label=label, marker="o" if c.epochs.size == 1 else None
            )
            if c.n >= 2:
                ax.fill_between(c.epochs, c.low, c.high, color=colour, alpha=0.2, linewidth=0)
        if span is not None and span[0] < span[1]:
            ax.set_xlim(*span)
        ax.set_title(metric, fontsize=10)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("training epoch")
        ax.set_ylabel(axis_label(metric, return_unit(r for c in curves[metric] for r in c.runs)))
        ax.grid(True, alpha=0.3)
    for ax in axes[len(metrics) :]:
        ax.set_visible(False)
    handles: dict[str, Any] = {}
    for ax in axes[: len(metrics)]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    if handles:
        fig.legend(list(handles.values()), list(handles), fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 0.95))
    fig.suptitle(f"line: mean over runs (seeds); {BAND_TEXT[band]}", fontsize=9)
    fig.tight_layout()
    return fig


def default_output(metrics: Sequence[str]) -> Path:
    """``learning-curves-<metric>[-<metric>...].png`` in the current directory."""
    return Path.cwd() / f"learning-curves-{'-'.join(dict.fromkeys(metrics))}.png"


def supported_formats() -> dict[str, str]:
    """The image formats matplotlib writes (suffix without the dot -> description)."""
    # lazy: plotting only (import cost of matplotlib)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return dict(FigureCanvasAgg(Figure()).get_supported_filetypes())


def check_output(out: str | os.PathLike[str]) -> Path:
    """``out`` if it can take a figure: not a folder, and a suffix matplotlib writes (``.png``, ``.pdf``, ...)."""
    out = Path(out)
    if out.is_dir():
        raise ConfigError(f"--out: {out} is a folder; allowed: a file path such as {out / 'curves.png'}")
    formats = supported_formats()
    if out.suffix.lstrip(".").lower() not in formats:
        raise ConfigError(
            f"--out: {out} has no image suffix matplotlib writes; allowed: {', '.join('.' + f for f in formats)}"
        )
    return out


def save_figure(fig: Any, out: str | os.PathLike[str]) -> Path:
    """Write ``fig`` to ``out`` atomically (the format from its suffix; 150 dpi for raster images)."""
    # lazy: plotting only (import cost of matplotlib)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    out = check_output(out)
    FigureCanvasAgg(fig)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format=out.suffix.lstrip(".").lower(), dpi=150, bbox_inches="tight")
    return out


def plot_learning_curves(
    paths: Sequence[str | os.PathLike[str]],
    metrics: Sequence[str] = (DEFAULT_METRIC,),
    out: str | os.PathLike[str] | None = None,
    band: Literal["ci", "range"] = "ci",
) -> Path:
    """Draw the learning curves of the runs of ``paths`` (run folders, sweep folders, ``metrics.csv``
    files), one panel per metric, and write the figure to ``out`` (default :func:`default_output`);
    returns the path written. See the module docstring for the groups, bands and labels."""
    target = check_output(out if out is not None else default_output(metrics))
    curves = learning_curves(paths, metrics, band)
    return save_figure(curves_figure(curves, band), target)


__all__ = [
    "BANDS",
    "DEFAULT_METRIC",
    "GroupCurve",
    "Run",
    "axis_label",
    "check_metrics",
    "check_output",
    "curves_figure",
    "default_output",
    "find_runs",
    "group_curve",
    "group_runs",
    "learning_curves",
    "load_runs",
    "numeric_columns",
    "plot_learning_curves",
    "return_unit",
    "run_env_meta",
    "save_figure",
]
