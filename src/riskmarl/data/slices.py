"""Where a dataset lies in its behaviour run: the rows of a slice and their metadata
(``docs/datasets.md``, "The slice"). :mod:`riskmarl.data.collect` cuts every dataset with these."""

from __future__ import annotations

from typing import Any

import numpy as np

from riskmarl.errors import ConfigError
from riskmarl.validation import check_number


def slice_rows(total: int, fraction: float, start: float) -> tuple[int, int]:
    """``(first_row, n_rows)`` of the slice: ``n_rows = round(fraction * total)`` rows from
    ``first_row = round(start * total)``. E.g. 30,000 transitions, fraction 0.16, start 0.5:
    rows 15,000 .. 19,799 (4,800 rows); fraction 0.06: 1,800 rows.
    """
    check_number("fraction", fraction, 0.0, 1.0, low_open=True)
    check_number("start", start, 0.0, 1.0, high_open=True)
    first = round(start * total)
    n_rows = round(fraction * total)
    if n_rows < 1:
        raise ConfigError(
            f"fraction: {fraction} of {total} transitions is {fraction * total:g} rows; allowed: at least 1 row"
        )
    if first + n_rows > total:
        raise ConfigError(
            f"fraction: {fraction} starting at start = {start} needs rows {first} .. {first + n_rows - 1} but the "
            f"run has {total} transitions (rows 0 .. {total - 1}); allowed: fraction + start <= 1"
        )
    return first, n_rows


def slice_metadata(
    fraction: float, start: float, first_row: int, n_rows: int, total: int, episodes: int, dones: np.ndarray
) -> dict[str, Any]:
    """A dataset's ``metadata["slice"]``: where its rows lie in the behaviour run's ``total``
    transitions (``dones [total]`` marks the episode ends), and whether its first row starts an episode."""
    return {
        "fraction": float(fraction),
        "start": float(start),
        "first_row": first_row,
        "n_rows": n_rows,
        "total_transitions": total,
        "episodes": episodes,
        "first_row_starts_episode": bool(first_row == 0 or dones[first_row - 1]),
    }


__all__ = ["slice_metadata", "slice_rows"]
