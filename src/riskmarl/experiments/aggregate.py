"""Aggregation across seeds of curves: a metric per epoch, its mean over seeds and its band.

The band is the pointwise 95 % percentile bootstrap of the mean curve, the seeds resampled jointly
over epochs (:func:`riskmarl.stats.bootstrap_band`); the means and intervals of single numbers
are :mod:`riskmarl.stats`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from riskmarl.stats import bootstrap_band


@dataclass(frozen=True)
class Curve:
    """A metric per epoch, averaged over seeds, with its 95 % bootstrap band."""

    label: str
    epochs: np.ndarray  # [E]
    mean: np.ndarray  # [E]
    low: np.ndarray  # [E]
    high: np.ndarray  # [E]
    n: int


def curve(label: str, runs: Sequence[Sequence[Mapping[str, float]]], metric: str, x: str = "epoch") -> Curve:
    """The mean curve of ``metric`` over runs (each a list of metrics rows, as
    :func:`riskmarl.io.read_metrics_csv` reads them) with its band.

    Runs are cut to the epochs they all have (the shortest run), so that every point averages
    the same seeds.
    """
    runs = [r for r in runs if r]
    if not runs:
        empty = np.zeros(0)
        return Curve(label, empty, empty, empty, empty, 0)
    length = min(len(r) for r in runs)
    values = np.array([[row[metric] for row in r[:length]] for r in runs], dtype=np.float64)  # [S, E]
    epochs = np.array([row[x] for row in runs[0][:length]], dtype=np.float64)
    low, high = bootstrap_band(values)
    return Curve(label, epochs, values.mean(axis=0), low, high, len(runs))


__all__ = ["Curve", "curve"]
