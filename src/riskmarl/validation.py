"""Range checks for config values, shared by every config of the project.

Each raises :class:`~riskmarl.errors.ConfigError` with one line naming the field, the value found
and what is allowed, e.g. ``lr: -0.001 is out of range; allowed: a number in (0, inf)``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from typing import Any

import numpy as np

from riskmarl.errors import ConfigError


def check_int(name: str, value: Any, minimum: int, maximum: int | None = None) -> None:
    """``value`` must be an integer (not a bool) with ``minimum <= value <= maximum``."""
    allowed = f"an integer >= {minimum}" if maximum is None else f"an integer in [{minimum}, {maximum}]"
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name}: {value!r} is not an integer; allowed: {allowed}")
    if value < minimum or (maximum is not None and value > maximum):
        raise ConfigError(f"{name}: {value!r} is out of range; allowed: {allowed}")


#: The most quantiles (``n_quantiles``) a network may have: 4096, as many as the implicit head's
#: fraction counts (far beyond the 8 to 200 of the literature).
MAX_QUANTILES = 4096
#: The widest hidden layer a network may have, and the most hidden layers.
MAX_WIDTH = 65_536
MAX_LAYERS = 64


def check_hidden(name: str, value: Any) -> tuple[int, ...]:
    """``value`` must be a non-empty list of hidden layer widths, each an integer in
    ``[1, MAX_WIDTH]``, at most :data:`MAX_LAYERS` of them; returns it as a tuple."""
    allowed = f"a non-empty list of at most {MAX_LAYERS} integers in [1, {MAX_WIDTH}]"
    if not isinstance(value, list | tuple) or not value or len(value) > MAX_LAYERS:
        raise ConfigError(f"{name}: {_short(value)} is not allowed; allowed: {allowed}")
    for h in value:
        if isinstance(h, bool) or not isinstance(h, int) or not 1 <= h <= MAX_WIDTH:
            raise ConfigError(f"{name}: {_short(value)} is not allowed; allowed: {allowed}")
    return tuple(int(h) for h in value)


def _short(value: Any, limit: int = 80) -> str:
    text = repr(list(value)) if isinstance(value, tuple) else repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


#: Every seed of riskmarl (environment, collection, training, evaluation) lies in [0, SEED_LIMIT).
#: Episode ``b`` of a batch reset with seed ``s`` uses ``s + b``, so a seed that starts ``n``
#: consecutive episodes must leave room for them: ``s + n <= SEED_LIMIT``.
SEED_LIMIT = 2**62


def check_seed(name: str, value: Any, span: int = 1) -> int:
    """``value`` must be an integer seed with ``0 <= value`` and ``value + span <= SEED_LIMIT``
    (``span``: how many consecutive seeds it starts); returns it as an ``int``."""
    high = SEED_LIMIT - max(int(span), 1)
    allowed = f"an integer in [0, 2^62 - {max(int(span), 1)}]"
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigError(f"{name}: {value!r} is not an integer; allowed: {allowed}")
    if not 0 <= int(value) <= high:
        raise ConfigError(f"{name}: {value!r} is out of range; allowed: {allowed}")
    return int(value)


def check_number(
    name: str,
    value: Any,
    low: float,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """``value`` must be a finite number in the interval from ``low`` to ``high`` (``None``: no
    upper bound), each end excluded when its ``*_open`` flag is set."""
    lo = ("(" if low_open else "[") + f"{low:g}"
    hi = (f"{high:g}" + (")" if high_open else "]")) if high is not None else "inf)"
    allowed = f"a number in {lo}, {hi}"
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name}: {value!r} is not a finite number; allowed: {allowed}")
    bad = value <= low if low_open else value < low
    if high is not None:
        bad = bad or (value >= high if high_open else value > high)
    if bad:
        raise ConfigError(f"{name}: {value!r} is out of range; allowed: {allowed}")


def replace_config(config: Any, **overrides: Any) -> Any:
    """``dataclasses.replace`` that names an unknown field (with the closest known name)."""
    names = [f.name for f in dataclasses.fields(config)]
    for key in overrides:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(
                f"{key}: unknown field of {type(config).__name__}{hint}; known: {', '.join(names)}"
            )
    return dataclasses.replace(config, **overrides)
