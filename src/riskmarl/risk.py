"""Risk measures over quantiles and over samples of returns.

**The paper's xi-scaled heads.** The quantile networks of the paper estimate only the lower tail of
the return distribution, up to the risk tolerance level xi (Sec. IV-B): quantile ``j`` of ``N``
estimates ``F^{-1}(tau_j)`` at the midpoint

    tau_j = (tau'_{j-1} + tau'_j) / 2 = xi (2 j - 1) / (2 N),   with tau'_j = xi j / N,  j = 1..N.

The uniform mixture of those N Diracs (eq. (16)) is then a distribution over the xi-tail, and its
mean is an estimate of CVaR_xi by eq. (5), ``CVaR_xi = (1 / xi) int_0^xi F^{-1}(u) du``: the greedy
policy of eq. (19) maximises that mean. With ``xi = 1`` the midpoints are QR-DQN's ``(2 j - 1) / 2N``
and the mean estimates the expected return.

**Distortion risk measures** (:class:`RiskMeasure`, parsed from a spec string by
:func:`parse_risk`). Each measure is a distorted expectation of the return ``Z``

    rho(Z) = int_0^1 F_Z^{-1}(u) dg(u) = E_{tau ~ U[0, 1]} [ F_Z^{-1}(beta(tau)) ]

with ``g`` a distortion of [0, 1] onto itself (increasing, ``g(0) = 0``, ``g(1) = 1``) and
``beta = g^{-1}`` the transform of sampled fractions that IQN uses (Dabney et al. 2018, eq. (2)
and Sec. 3.1). A measure gives both:

* :meth:`RiskMeasure.bin_weights`, the exact weights of a fixed-quantile head: quantile ``j``
  stands for the bin ``[xi (j - 1) / N, xi j / N]`` of the CDF, and its weight is the distortion's
  mass on that bin, ``w_j = g(xi j / N) - g(xi (j - 1) / N)``. The weights sum to 1 exactly when the
  measure lives inside the head's xi-tail (``g(xi) = 1``); otherwise the head cannot represent the
  measure and :class:`ConfigError` says why. ``cvar:A`` with ``A <= xi`` lives inside the tail.
* :meth:`RiskMeasure.transform`, ``beta(tau)``, for an implicit quantile head: the measure is the
  mean of the quantiles at ``beta(tau)`` over uniform ``tau``; :meth:`RiskMeasure.acting_fractions`
  gives K fixed fractions ``beta((2 k - 1) / (2 K))`` (the midpoint rule).

The measures (``eta < 0`` is risk-averse for ``wang`` and ``pow``):

==============  ======================================  =============================================
spec            beta(tau) (fractions)                   g(u) (the CDF's distortion)
==============  ======================================  =============================================
``mean``        tau                                     u
``cvar:A``      A tau                                   min(u / A, 1)                (Rockafellar-Uryasev)
``wang:ETA``    Phi(Phi^{-1}(tau) + ETA)                Phi(Phi^{-1}(u) - ETA)       (Wang 2000)
``cpw:ETA``     tau^ETA / (tau^ETA + (1 - tau)^ETA)^(1/ETA)   beta^{-1}, by bisection   (Tversky-Kahneman)
``pow:ETA``     tau^(1/(1+ETA)), ETA >= 0;              u^(1+ETA), ETA >= 0;
                1 - (1 - tau)^(1/(1-ETA)), ETA < 0      1 - (1 - u)^(1-ETA), ETA < 0
==============  ======================================  =============================================

``cpw`` is defined for ``0.28 <= ETA <= 5`` (below about 0.279 the weighting function is not
monotone, so it is not a distortion).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from riskmarl.errors import ConfigError
from riskmarl.validation import check_int, check_number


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


# ---------------------------------------------------------------------------------- risk measures
#: The spec forms :func:`parse_risk` accepts, as listed in its error messages.
RISK_FORMS = (
    "mean",
    "cvar:A (0 < A <= 1)",
    "wang:ETA (-5 <= ETA <= 5, < 0 risk-averse)",
    "cpw:ETA (0.28 <= ETA <= 5)",
    "pow:ETA (-10 <= ETA <= 10, < 0 risk-averse)",
)
_BOUNDS = {"cvar": (0.0, 1.0), "wang": (-5.0, 5.0), "cpw": (0.28, 5.0), "pow": (-10.0, 10.0)}


@dataclass(frozen=True)
class RiskMeasure:
    """A distortion risk measure of the return (see the module docstring). Frozen; build with
    :func:`parse_risk`. ``name`` is one of ``mean``, ``cvar``, ``wang``, ``cpw``, ``pow``;
    ``param`` its parameter (``None`` for ``mean``)."""

    name: str
    param: float | None = None

    def __post_init__(self) -> None:
        if self.name == "mean":
            if self.param is not None:
                raise ConfigError(f"risk: 'mean' takes no parameter; allowed: {', '.join(RISK_FORMS)}")
            return
        if self.name not in _BOUNDS:
            raise ConfigError(f"risk: unknown measure {self.name!r}; allowed: {', '.join(RISK_FORMS)}")
        low, high = _BOUNDS[self.name]
        p = self.param
        ok = isinstance(p, int | float) and not isinstance(p, bool) and math.isfinite(p)
        if ok and self.name == "cvar":
            ok = low < float(p) <= high  # type: ignore[arg-type]
        elif ok:
            ok = low <= float(p) <= high  # type: ignore[arg-type]
        if not ok:
            raise ConfigError(f"risk: {self.name}:{p!r} is out of range; allowed: {', '.join(RISK_FORMS)}")
        object.__setattr__(self, "param", float(p))  # type: ignore[arg-type]

    @property
    def spec(self) -> str:
        """The spec string (``"cvar:0.1"``); :func:`parse_risk` of it gives this measure back."""
        return "mean" if self.param is None else f"{self.name}:{self.param:g}"

    def __str__(self) -> str:
        return self.spec

    @property
    def is_mean(self) -> bool:
        """Whether this is the expectation (``mean``, ``wang:0``, ``pow:0``, ``cvar:1``, ``cpw:1``)."""
        return self.param is None or (self.name in ("wang", "pow") and self.param == 0.0) or (
            self.name in ("cvar", "cpw") and self.param == 1.0
        )

    @property
    def support(self) -> float:
        """The smallest ``u`` with ``g(u) = 1``: the part ``[0, u]`` of the CDF the measure reads
        (``A`` for ``cvar:A``, 1 otherwise, and 1 for ``mean``)."""
        if self.name == "cvar" and self.param is not None:
            return self.param
        return 1.0

    def transform(self, tau: torch.Tensor) -> torch.Tensor:
        """``beta(tau)``: sampled fractions in [0, 1] to the fractions the measure reads (same shape)."""
        t = tau.to(torch.float64)
        p = self.param
        if self.is_mean or p is None:
            out = t
        elif self.name == "cvar":
            out = p * t
        elif self.name == "wang":
            out = torch.special.ndtr(torch.special.ndtri(t) + p)
        elif self.name == "cpw":
            num = t.pow(p)
            out = num / (num + (1.0 - t).pow(p)).pow(1.0 / p)
        else:  # pow
            out = t.pow(1.0 / (1.0 + p)) if p >= 0 else 1.0 - (1.0 - t).pow(1.0 / (1.0 - p))
        return out.clamp(0.0, 1.0).to(tau.dtype)

    def distortion(self, u: torch.Tensor) -> torch.Tensor:
        """``g(u)``: the distortion of the CDF (``g = beta^{-1}``), float64, same shape as ``u``."""
        x = u.to(torch.float64).clamp(0.0, 1.0)
        p = self.param
        if self.is_mean or p is None:
            return x
        if self.name == "cvar":
            return (x / p).clamp(max=1.0)
        if self.name == "wang":
            return torch.special.ndtr(torch.special.ndtri(x) - p)
        if self.name == "pow":
            return x.pow(1.0 + p) if p >= 0 else 1.0 - (1.0 - x).pow(1.0 - p)
        # cpw: invert the increasing beta by bisection (60 halvings: float64 resolution)
        low, high = torch.zeros_like(x), torch.ones_like(x)
        for _ in range(60):
            mid = 0.5 * (low + high)
            below = self.transform(mid) < x
            low, high = torch.where(below, mid, low), torch.where(below, high, mid)
        out = 0.5 * (low + high)
        return torch.where(x <= 0, torch.zeros_like(x), torch.where(x >= 1, torch.ones_like(x), out))

    def bin_weights(self, n_quantiles: int, risk_level: float = 1.0) -> torch.Tensor:
        """Weights ``[N]`` (float32) of the N quantiles of a fixed head over the xi-tail:
        ``w_j = g(xi j / N) - g(xi (j - 1) / N)``; they sum to 1.

        Raises :class:`ConfigError` when the measure reads the CDF beyond the head's tail
        (``g(xi) < 1``), naming the measure, the head and what it accepts.
        """
        check_int("n_quantiles", n_quantiles, 1)
        check_risk_level(risk_level)
        _check_tail(self, risk_level)
        edges = risk_level * torch.arange(0, n_quantiles + 1, dtype=torch.float64) / n_quantiles
        g = self.distortion(edges)
        g[-1] = 1.0  # g(xi) = 1 by check_measure_fits; remove its rounding
        weights = (g[1:] - g[:-1]).clamp(min=0.0)
        return (weights / weights.sum()).to(torch.float32)

    def acting_fractions(self, k: int) -> torch.Tensor:
        """K fixed fractions ``beta((2 k - 1) / (2 K))`` (float32 ``[K]``): an implicit head's value
        at these, averaged, is the midpoint-rule estimate of the measure."""
        check_int("n_acting_fractions", k, 1)
        mid = (2.0 * torch.arange(1, k + 1, dtype=torch.float64) - 1.0) / (2.0 * k)
        return self.transform(mid).to(torch.float32)


MEAN = RiskMeasure("mean")


def parse_risk(spec: str | RiskMeasure) -> RiskMeasure:
    """The measure of a spec string: ``mean``, ``cvar:A``, ``wang:ETA``, ``cpw:ETA``, ``pow:ETA``.

    Any error (an unknown name, a missing, non-numeric or out-of-range parameter) raises
    :class:`ConfigError` with one line naming the spec and listing :data:`RISK_FORMS`.
    """
    if isinstance(spec, RiskMeasure):
        return spec
    allowed = f"allowed: {', '.join(RISK_FORMS)}"
    if not isinstance(spec, str):
        raise ConfigError(f"risk: {spec!r} is not a risk spec; {allowed}")
    text = spec.strip().lower()
    name, sep, value = text.partition(":")
    if name == "mean":
        if sep:
            raise ConfigError(f"risk: {spec!r}: mean takes no parameter; {allowed}")
        return MEAN
    if name not in _BOUNDS:
        raise ConfigError(f"risk: {spec!r}: unknown measure {name!r}; {allowed}")
    if not sep or not value.strip():
        raise ConfigError(f"risk: {spec!r}: {name} needs a parameter ({name}:VALUE); {allowed}")
    try:
        param = float(value)
    except ValueError:
        raise ConfigError(f"risk: {spec!r}: {value!r} is not a number; {allowed}") from None
    try:
        return RiskMeasure(name, param)
    except ConfigError:
        raise ConfigError(f"risk: {spec!r} is out of range; {allowed}") from None


def parse_risk_list(text: str) -> list[RiskMeasure]:
    """``"mean,cvar:0.1,wang:-0.75"`` to measures (each checked by :func:`parse_risk`); no duplicates."""
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"--risk: {text!r} is empty; allowed: a comma-separated list of {', '.join(RISK_FORMS)}")
    measures = [parse_risk(part) for part in text.split(",")]
    specs = [m.spec for m in measures]
    dup = next((s for s in specs if specs.count(s) > 1), None)
    if dup is not None:
        raise ConfigError(f"--risk: {dup} is listed twice")
    return measures


def check_measure_fits(measure: RiskMeasure, n_quantiles: int, risk_level: float) -> None:
    """A fixed head with N quantiles over the xi-tail represents ``measure`` only if ``g(xi) = 1``:
    with ``xi = 1`` every measure; with ``xi < 1`` only ``cvar:A`` with ``A <= xi`` (and an
    expected-value head, N = 1, only the mean). Raises :class:`ConfigError` with the reason."""
    if n_quantiles == 1 and not measure.is_mean:
        raise ConfigError(
            f"risk: {measure.spec} needs a return distribution, but this model is an expected-value "
            "Q-network (n_quantiles 1); allowed: mean (or a quantile model)"
        )
    _check_tail(measure, risk_level)


def _check_tail(measure: RiskMeasure, risk_level: float) -> None:
    """Raise :class:`ConfigError` unless ``measure`` reads the CDF only inside ``[0, xi]``."""
    if risk_level < 1.0 and measure.support > risk_level + 1e-12:
        raise ConfigError(
            f"risk: {measure.spec} reads the return distribution up to u = {measure.support:g}, but this "
            f"head holds only the lowest {risk_level:g} of it (risk_level {risk_level:g}); allowed: cvar:A "
            f"with A <= {risk_level:g} (or a model with risk_level 1 or an implicit quantile head)"
        )


def head_weights(measure: RiskMeasure, n_quantiles: int, risk_level: float = 1.0) -> torch.Tensor | None:
    """The weights a fixed head's greedy action uses for ``measure``, or ``None`` when they are the
    uniform mean of its quantiles (the paper's rule, eq. (19): ``mean`` on a ``xi = 1`` head,
    ``cvar:xi`` on a xi-scaled one), computed then by :func:`greedy_actions` exactly as before."""
    check_measure_fits(measure, n_quantiles, risk_level)
    uniform = (risk_level >= 1.0 and measure.is_mean) or (
        measure.name == "cvar" and measure.param is not None and abs(measure.param - risk_level) <= 1e-12
    )
    if uniform or n_quantiles == 1:
        return None
    return measure.bin_weights(n_quantiles, risk_level)


def weighted_greedy_actions(values: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    """``values [B, I, A, N] -> actions [B, I]``: argmax over actions of ``sum_j w_j theta_j``;
    ``weights None``: of the mean (:func:`greedy_actions`)."""
    if weights is None:
        return greedy_actions(values)
    return (values * weights.to(values.dtype)).sum(dim=-1).argmax(dim=-1)


__all__ = [
    "MEAN",
    "RISK_FORMS",
    "RiskMeasure",
    "check_measure_fits",
    "check_risk_level",
    "cvar_from_quantiles",
    "empirical_cvar",
    "greedy_actions",
    "head_weights",
    "parse_risk",
    "parse_risk_list",
    "quantile_midpoints",
    "tail_count",
    "weighted_greedy_actions",
]
