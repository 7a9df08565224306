"""Tail diagnostics of a reproduction: the cells' tail evaluations, read and summarised over seeds.

Every train and behaviour cell ends with a *tail evaluation* of its final policy on its test
episodes (:func:`riskmarl.experiments.cell.record_tail`): ``tail.json`` (the tail metrics) and
``tail.npz`` (the episode returns in raw units and the UAVs' visits per cell). This module reads
them (:func:`read_tail`), groups a setting's seeds of one algorithm (:class:`TailGroup`) and
computes what the report shows from them: means and 95 % bootstrap intervals over seeds of the
tail metrics (:func:`riskmarl.stats.estimate`, as in every table), the pooled
episode returns (whose empirical CDF :func:`riskmarl.stats.ecdf` gives) and the
share of visits per cell (:func:`visit_share`). It reads files only: no rollout, nothing written.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from riskmarl.evaluate import RETURN_SCALE, STUCK_KEY, TAIL_KEYS
from riskmarl.experiments.outputs import TAIL_ARRAYS_FILE, TAIL_FILE
from riskmarl.io import number_or_nan
from riskmarl.stats import Estimate, estimate

#: The count of test episodes worse than the dataset's worst episode.
WORSE_KEY = "worse_than_data"
#: The CVaR keys of a tail evaluation (:data:`riskmarl.evaluate.TAIL_KEYS` but the count).
TAIL_CVAR_KEYS = tuple(k for k in TAIL_KEYS if k != WORSE_KEY)
#: Column titles of the tail metrics.
TAIL_LABELS = {
    "return_cvar_05": "CVaR_0.05 return",
    "return_cvar_15": "CVaR_0.15 return",
    "return_cvar_25": "CVaR_0.25 return",
    WORSE_KEY: "episodes worse than the dataset's worst",
    STUCK_KEY: "stuck episodes (%)",
}


@dataclass(frozen=True)
class TailRecord:
    """One cell's tail evaluation (``E`` test episodes on a ``grid x grid`` grid)."""

    name: str
    """The cell's name (its run folder)."""
    metrics: dict[str, float]
    """:data:`TAIL_CVAR_KEYS` (returns / 1000), :data:`WORSE_KEY` (NaN without a dataset worst) and
    :data:`STUCK_KEY` (percent; NaN in a tail evaluation written before it was recorded)."""
    dataset_worst: float | None
    """Return / 1000 of the worst complete episode of the cell's dataset (None: none complete)."""
    episode_returns: np.ndarray
    """``[E]`` episode returns, raw units (not divided by 1000)."""
    visit_counts: np.ndarray
    """``[grid, grid]`` int64: UAV-steps in cell ``(x, y)``, indexed ``[x, y]`` (``[0, 0]``: an env
    without cells)."""
    return_scale: float = RETURN_SCALE
    """What the returns are divided by in the metrics (``tail.json``'s ``return_scale``: the env's
    :attr:`~riskmarl.envs.meta.EnvMeta.return_scale`; 1000, the UAV world's, in older files)."""

    @property
    def episodes(self) -> int:
        return int(self.episode_returns.size)


def read_tail(run_dir: Path, name: str = "") -> TailRecord | None:
    """The tail evaluation in ``run_dir`` (``tail.json`` and ``tail.npz``); None when either file is
    missing or unreadable (a failed or unfinished cell, or one from before tail evaluations)."""
    json_path, npz_path = run_dir / TAIL_FILE, run_dir / TAIL_ARRAYS_FILE
    if not (json_path.is_file() and npz_path.is_file()):
        return None
    try:
        info = json.loads(json_path.read_text())
        with np.load(npz_path) as data:
            returns = np.asarray(data["episode_returns"], dtype=np.float64)
            visits = np.asarray(data["visit_counts"], dtype=np.int64)
        metrics = {key: number_or_nan(info[key]) for key in TAIL_CVAR_KEYS}  # null: NaN when written
        for key in (WORSE_KEY, STUCK_KEY):
            metrics[key] = float(info[key]) if info.get(key) is not None else math.nan
        worst = None if info.get("dataset_worst") is None else float(info["dataset_worst"])
        scale = float(info.get("return_scale", RETURN_SCALE))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if returns.ndim != 1 or visits.ndim != 2 or visits.shape[0] != visits.shape[1]:
        return None
    if not (math.isfinite(scale) and scale > 0):
        return None
    return TailRecord(name or run_dir.name, metrics, worst, returns, visits, scale)


@dataclass(frozen=True)
class TailGroup:
    """The tail evaluations of one algorithm at one setting, one per finished seed, and the cells
    that have none (with why)."""

    algo: str
    records: list[TailRecord]
    missing: list[tuple[str, str]] = field(default_factory=list)
    """``(cell name, why)`` of every cell of the group without a tail evaluation."""

    @property
    def n(self) -> int:
        """Seeds with a tail evaluation."""
        return len(self.records)

    def estimate(self, key: str) -> Estimate:
        """Mean over seeds and 95 % bootstrap interval of a tail metric (:data:`TAIL_LABELS`)."""
        return estimate(r.metrics[key] for r in self.records)

    def episodes(self) -> list[int]:
        """The distinct numbers of test episodes per seed (one value in a consistent folder)."""
        return sorted({r.episodes for r in self.records})

    def pooled_returns(self) -> np.ndarray:
        """``[sum of E]``: every seed's test-episode returns in report units (divided by each
        record's :attr:`TailRecord.return_scale`: 1000 in the UAV world), in seed order."""
        if not self.records:
            return np.zeros(0)
        return np.concatenate([r.episode_returns / r.return_scale for r in self.records])

    def visits(self) -> np.ndarray | None:
        """``[grid, grid]``: the visit counts summed over seeds (None without a record)."""
        if not self.records:
            return None
        return np.sum([r.visit_counts for r in self.records], axis=0)

    def dataset_worst(self) -> float | None:
        """The dataset's worst episode return / 1000 (every seed trains on one dataset)."""
        return next((r.dataset_worst for r in self.records if r.dataset_worst is not None), None)


def visit_share(counts: np.ndarray) -> np.ndarray:
    """``counts`` divided by their sum (all zeros when nothing was visited)."""
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum()
    return counts / total if total > 0 else np.zeros_like(counts)


def share_in(counts: np.ndarray, cells: Iterable[tuple[int, int]]) -> float:
    """The share of the visits (``counts`` indexed ``[x, y]``) that fell in ``cells``."""
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum()
    if total <= 0:
        return math.nan
    inside = sum(counts[x, y] for x, y in set(cells) if 0 <= x < counts.shape[0] and 0 <= y < counts.shape[1])
    return float(inside / total)


def tail_csv_row(group: TailGroup) -> dict[str, Any]:
    """The CSV columns of one group: ``n``, per metric ``<key>_mean / _ci_low / _ci_high``, the test
    episodes per seed, the dataset's worst return and how many cells have no tail evaluation."""
    row: dict[str, Any] = {"n": group.n}
    for key in (*TAIL_CVAR_KEYS, WORSE_KEY, STUCK_KEY):
        est = group.estimate(key)
        row.update({f"{key}_mean": est.mean, f"{key}_ci_low": est.low, f"{key}_ci_high": est.high})
    episodes = group.episodes()
    row["episodes"] = episodes[0] if len(episodes) == 1 else " ".join(map(str, episodes))
    worst = group.dataset_worst()
    row["dataset_worst"] = math.nan if worst is None else worst
    row["missing"] = len(group.missing)
    return row


__all__ = [
    "RETURN_SCALE",
    "STUCK_KEY",
    "TAIL_CVAR_KEYS",
    "TAIL_LABELS",
    "WORSE_KEY",
    "TailGroup",
    "TailRecord",
    "read_tail",
    "share_in",
    "tail_csv_row",
    "visit_share",
]
