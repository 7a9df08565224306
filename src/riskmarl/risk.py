"""Risk measures over quantiles and over samples of returns.

The quantile networks of the paper estimate only the lower tail of the return distribution, up to
the risk tolerance level xi (Sec. IV-B): quantile ``j`` of ``N`` estimates ``F^{-1}(tau_j)`` at the
midpoint

    tau_j = (tau'_{j-1} + tau'_j) / 2 = xi (2 j - 1) / (2 N),   with tau'_j = xi j / N,  j = 1..N.

The uniform mixture of those N Diracs (eq. (16)) is then a distribution over the xi-tail, and its
mean is an estimate of CVaR_xi by eq. (5), ``CVaR_xi = (1 / xi) int_0^xi F^{-1}(u) du``: the greedy
policy of eq. (19) maximises that mean. With ``xi = 1`` the midpoints are QR-DQN's ``(2 j - 1) / 2N``
and the mean estimates the expected return.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from riskmarl.errors import ConfigError
from riskmarl.validation import check_number


def quantile_midpoints(n_quantiles: int, risk_level: float = 1.0) -> torch.Tensor:
    """``tau_j = xi (2 j - 1) / (2 N)`` for ``j = 1..N`` (Sec. IV-B), a float32 tensor ``[N]``."""
    if isinstance(n_quantiles, bool) or not isinstance(n_quantiles, int) or n_quantiles < 1:
        raise ConfigError(f"n_quantiles: {n_quantiles!r} is not allowed; allowed: an integer >= 1")
    check_risk_level(risk_level)
    j = torch.arange(1, n_quantiles + 1, dtype=torch.float64)
    return (risk_level * (2.0 * j - 1.0) / (2.0 * n_quantiles)).to(torch.float32)


def check_risk_level(risk_level: float, name: str = "risk_level") -> None:
    """Raise :class:`ConfigError` unless ``0 < xi <= 1``."""
    check_number(name, risk_level, 0.0, 1.0, low_open=True)


def cvar_from_quantiles(quantiles: torch.Tensor) -> torch.Tensor:
    """``[..., N] -> [...]``: the mean of the N xi-scaled quantiles, the CVaR_xi estimate of eq. (19).

    With midpoints ``xi (2 j - 1) / (2 N)`` the mean approximates ``(1 / xi) int_0^xi F^{-1}(u) du``
    (eq. (5)) by the midpoint rule; with ``N = 1`` it is the Q-value itself.
    """
    return quantiles.mean(dim=-1)


def greedy_actions(values: torch.Tensor) -> torch.Tensor:
    """``values [B, I, A, N] -> actions [B, I]``: argmax over actions of the mean over quantiles.

    The mean of the N xi-scaled quantiles is the CVaR_xi estimate of :func:`cvar_from_quantiles`, so
    this is the greedy action of eq. (19) (with N = 1, the argmax of the Q-value, eq. (13)).
    """
    return cvar_from_quantiles(values).argmax(dim=-1)


def tail_count(n: int, level: float) -> int:
    """How many of ``n`` samples form the worst ``level`` fraction: ``ceil(level * n)``, at least 1.

    ``level * n`` is rounded to 9 decimals first so that e.g. ``0.15 * 100`` counts 15, not 16.
    """
    return max(1, min(n, math.ceil(round(level * n, 9))))


def empirical_cvar(samples: np.ndarray, level: float = 0.15) -> float:
    """CVaR_level of samples (e.g. episode returns): the mean of the worst ``ceil(level n)`` of them.

    This is the paper's "CVaR_0.15 of the return" of Table III: the mean of the worst 15 % of the
    test episodes' returns (see :func:`tail_count` for the rounding).
    """
    check_risk_level(level, "level")
    values = np.sort(np.asarray(samples, dtype=np.float64).ravel())
    if values.size == 0:
        raise ConfigError("samples: empty; allowed: at least one sample")
    return float(values[: tail_count(values.size, level)].mean())


__all__ = [
    "check_risk_level",
    "cvar_from_quantiles",
    "empirical_cvar",
    "greedy_actions",
    "quantile_midpoints",
    "tail_count",
]
