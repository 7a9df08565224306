"""Statistics across seeds: means and 95 % bootstrap confidence intervals, grouped tables.

The confidence interval of a mean over seeds is the **percentile bootstrap**: draw
``n_resamples`` (default 10,000) samples of the n seeds' values with replacement, take each
sample's mean, and report the 2.5 % and 97.5 % quantiles of those means (numpy's default linear
interpolation). The resampling generator is ``numpy.random.default_rng(BOOTSTRAP_SEED)`` (0), so
the same numbers always give the same interval. With one seed there is no interval (NaN). With few
seeds (the paper's 5) the percentile bootstrap is known to be somewhat too narrow; the report
says how many seeds each number rests on.

For curves (a metric per epoch, :func:`bootstrap_band`), the seeds are resampled *jointly* over
epochs: each bootstrap sample picks n whole seed curves, so the band at every epoch uses the same
draws.

numpy only, no riskmarl import: the frontier, the learning curves and the experiments' reports all
use these numbers.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Seed of the bootstrap resampling (fixed, so CIs are reproducible).
BOOTSTRAP_SEED = 0
#: Bootstrap samples per interval.
N_RESAMPLES = 10_000
#: Two-sided confidence level of every interval.
CONFIDENCE = 0.95


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval ``(low, high)`` of the mean of ``values``.

    NaN values are dropped; fewer than two values give ``(nan, nan)``.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    x = x[~np.isnan(x)]
    if x.size < 2:
        return (math.nan, math.nan)
    low, high = bootstrap_band(x[:, None], confidence, n_resamples, seed)
    return float(low[0]), float(high[0])


def bootstrap_band(
    curves: np.ndarray,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise percentile-bootstrap band of the mean curve of ``curves [S seeds, E points]``.

    Seeds are resampled jointly over points (one draw of S seed indices per bootstrap sample).
    Returns ``(low [E], high [E])``; NaN everywhere when S < 2.
    """
    curves = np.asarray(curves, dtype=np.float64)
    if curves.ndim != 2:
        raise ValueError(f"curves: expected a [seeds, points] array, found shape {curves.shape}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: {confidence} is not in (0, 1)")
    n_seeds, n_points = curves.shape
    if n_seeds < 2:
        nan = np.full(n_points, math.nan)
        return nan, nan.copy()
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n_seeds, size=(n_resamples, n_seeds))  # [R, S] seeds drawn per sample
    counts = np.zeros((n_resamples, n_seeds))  # [R, S] how often each seed was drawn
    np.add.at(counts, (np.arange(n_resamples)[:, None], idx), 1.0)
    means = counts @ curves / n_seeds  # [R, E]: the mean curve of each bootstrap sample
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha], axis=0)  # [E] each
    return low, high


@dataclass(frozen=True)
class Estimate:
    """A mean over seeds with its bootstrap interval."""

    mean: float
    low: float
    high: float
    n: int

    @property
    def half_width(self) -> float:
        """Half the interval's width (the ``±`` of a table)."""
        return (self.high - self.low) / 2.0 if self.n >= 2 else math.nan

    def format(self, digits: int = 4, suffix: str = "") -> str:
        """``-1.4028 ± 0.0312`` (the interval's half-width), or the mean alone with ``(n=1)``."""
        if math.isnan(self.mean):
            return "n/a"
        if self.n < 2:
            return f"{self.mean:.{digits}f}{suffix} (n=1)"
        return f"{self.mean:.{digits}f}{suffix} ± {self.half_width:.{digits}f}{suffix}"

    def contains(self, value: float) -> bool:
        return self.n >= 2 and self.low <= value <= self.high


def estimate(values: Iterable[float]) -> Estimate:
    """Mean and 95 % bootstrap CI of ``values`` (NaN dropped)."""
    x = np.asarray([v for v in values if v is not None], dtype=np.float64)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    low, high = bootstrap_ci(x)
    return Estimate(float(x.mean()), low, high, int(x.size))


def ecdf(values: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The empirical CDF of ``values``: ``(x, F)`` with ``x`` the values sorted ascending and
    ``F[k] = (k + 1) / n``, the share of values ``<= x[k]`` (ties: the last of them has the full
    share). Empty input gives two empty arrays."""
    x = np.sort(np.asarray(values, dtype=np.float64).ravel())
    return x, np.arange(1, x.size + 1, dtype=np.float64) / max(x.size, 1)


# ------------------------------------------------------------------------------- tables
def group_rows(rows: Sequence[Mapping[str, Any]], by: Sequence[str]) -> dict[tuple[Any, ...], list[Mapping[str, Any]]]:
    """Rows by the values of the columns ``by`` (in first-seen order)."""
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(k) for k in by), []).append(row)
    return groups


def aggregate(rows: Sequence[Mapping[str, Any]], by: Sequence[str], metrics: Sequence[str]) -> list[dict[str, Any]]:
    """One row per group of ``rows`` (equal values of ``by``): the group's keys, ``n`` and, for
    every metric, ``<metric>_mean``, ``<metric>_ci_low``, ``<metric>_ci_high`` and ``<metric>_n``
    (the seeds that have a value). Rows whose status
    is not ``done`` are left out; numbers given as text are converted."""
    out: list[dict[str, Any]] = []
    done = [r for r in rows if r.get("status", "done") == "done"]
    for key, members in group_rows(done, by).items():
        row: dict[str, Any] = dict(zip(by, key, strict=True))
        row["n"] = len(members)
        for metric in metrics:
            est = estimate(_number(m.get(metric)) for m in members)
            row[f"{metric}_mean"] = est.mean
            row[f"{metric}_ci_low"] = est.low
            row[f"{metric}_ci_high"] = est.high
            row[f"{metric}_n"] = est.n
        out.append(row)
    return out


def estimate_of(row: Mapping[str, Any], metric: str) -> Estimate:
    """The :class:`Estimate` of ``metric`` stored in an :func:`aggregate` row (n = 0 if the metric
    is missing from every seed)."""
    mean = _number(row.get(f"{metric}_mean"))
    n = 0 if math.isnan(mean) else int(row.get(f"{metric}_n", row["n"]))
    return Estimate(mean, _number(row.get(f"{metric}_ci_low")), _number(row.get(f"{metric}_ci_high")), n)


def _number(value: Any) -> float:
    if value is None or value == "":
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


__all__ = [
    "BOOTSTRAP_SEED",
    "CONFIDENCE",
    "N_RESAMPLES",
    "Estimate",
    "aggregate",
    "bootstrap_band",
    "bootstrap_ci",
    "ecdf",
    "estimate",
    "estimate_of",
    "group_rows",
]
