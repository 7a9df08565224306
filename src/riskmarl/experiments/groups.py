"""The paper's algorithm groups, derived from the presets of :data:`riskmarl.algos.ALGORITHMS`.

Nothing here names an algorithm: each group is read off the presets' config fields, so a preset
that is added or changed lands in the right group by itself.

- *training style*: ``mixing`` ``independent`` (Sec. IV) or a centralised mixing (``vdn``, Sec. V);
- *family*: the fields an independent algorithm and its centralised variant share,
  ``(n_quantiles, cql_alpha, risk_level)``: e.g. MA-CIQR and MA-CCQR are both N = 8, alpha = 1,
  xi = 1 (their learning rates may differ, the family does not);
- order: by family, expected-value before quantile variants, non-conservative before
  conservative, risk-neutral before CVaR (MA-DIQN, MA-QR-DIQN, MA-CIQL, MA-CIQR, MA-CIQR-CVaR),
  the order of the paper's figures and tables.
"""

from __future__ import annotations

from riskmarl.algos import ALGORITHMS, PAPER_ALGORITHMS, Algorithm
from riskmarl.experiments.spec import BEHAVIOUR_ALGO

#: A family: (n_quantiles, cql_alpha, risk_level), the fields independent and centralised share.
Family = tuple[int, float, float]


def family_of(algo: Algorithm) -> Family:
    c = algo.config
    return (c.n_quantiles, float(c.cql_alpha), float(c.risk_level))


def _order(algo: Algorithm) -> tuple[bool, bool, bool]:
    c = algo.config
    return (c.cql_alpha > 0, c.n_quantiles > 1, c.risk_level < 1)


def is_centralised(algo: Algorithm) -> bool:
    return algo.config.mixing != "independent"


def is_conservative(algo: Algorithm) -> bool:
    return algo.config.cql_alpha > 0


def is_quantile(algo: Algorithm) -> bool:
    return algo.config.n_quantiles > 1


def _names(pred: object) -> tuple[str, ...]:
    chosen = [ALGORITHMS[n] for n in PAPER_ALGORITHMS if pred(ALGORITHMS[n])]  # type: ignore[operator]
    return tuple(a.name for a in sorted(chosen, key=_order))


#: The independent algorithms (Sec. IV), in the paper's order.
INDEPENDENT: tuple[str, ...] = _names(lambda a: not is_centralised(a))
#: The centralised algorithms (Sec. V), in the same family order.
CENTRALISED: tuple[str, ...] = _names(is_centralised)
#: Independent -> its centralised variant (the one of the same family).
CENTRAL_OF: dict[str, str] = {
    ind: next(c for c in CENTRALISED if family_of(ALGORITHMS[c]) == family_of(ALGORITHMS[ind])) for ind in INDEPENDENT
}
#: The conservative (CQL-penalised) independent algorithms: MA-CIQL, MA-CIQR, MA-CIQR-CVaR.
CONSERVATIVE_INDEPENDENT: tuple[str, ...] = tuple(a for a in INDEPENDENT if is_conservative(ALGORITHMS[a]))
#: The non-conservative independent algorithms: MA-DIQN, MA-QR-DIQN.
PLAIN_INDEPENDENT: tuple[str, ...] = tuple(a for a in INDEPENDENT if not is_conservative(ALGORITHMS[a]))
#: The conservative independent quantile algorithms (Fig. 6): MA-CIQR, MA-CIQR-CVaR.
CONSERVATIVE_QUANTILE_INDEPENDENT: tuple[str, ...] = tuple(
    a for a in CONSERVATIVE_INDEPENDENT if is_quantile(ALGORITHMS[a])
)
#: Each conservative independent algorithm followed by its centralised variant (Fig. 8).
CONSERVATIVE_PAIRS: tuple[str, ...] = tuple(x for a in CONSERVATIVE_INDEPENDENT for x in (a, CENTRAL_OF[a]))

#: The paper's names: every preset's ``paper_name`` and the online behaviour row of Table III.
PAPER_NAMES: dict[str, str] = {
    BEHAVIOUR_ALGO: "MA-DQN (online)",
    **{name: a.paper_name for name, a in ALGORITHMS.items()},
}


def paper_name(algo: str) -> str:
    """The paper's name of a preset (or of ``online-dqn``); other names unchanged."""
    return PAPER_NAMES.get(algo, algo)


#: Plot families: one colour per family, shared by an algorithm and its centralised variant
#: (the implicit-quantile presets, beyond the paper, are the family ``iqn``).
FAMILY_NAMES: dict[tuple[bool, bool, bool], str] = {
    (False, False, False): "dqn",
    (False, True, False): "qr-dqn",
    (True, False, False): "cql",
    (True, True, False): "cqr",
    (True, True, True): "cqr-cvar",
}


def plot_family(algo: str) -> str:
    """``dqn``, ``qr-dqn``, ``cql``, ``cqr``, ``cqr-cvar`` from the preset's fields; ``online``
    for any other name (the behaviour row)."""
    if algo not in ALGORITHMS:
        return "online"
    if ALGORITHMS[algo].config.quantile_head == "implicit":
        return "iqn"
    return FAMILY_NAMES.get(_order(ALGORITHMS[algo]), "online")


def centralised(algo: str) -> bool:
    """Whether ``algo`` is a centralised preset (False for any other name)."""
    return algo in ALGORITHMS and is_centralised(ALGORITHMS[algo])


__all__ = [
    "CENTRALISED",
    "CENTRAL_OF",
    "CONSERVATIVE_INDEPENDENT",
    "CONSERVATIVE_PAIRS",
    "CONSERVATIVE_QUANTILE_INDEPENDENT",
    "INDEPENDENT",
    "PAPER_NAMES",
    "PLAIN_INDEPENDENT",
    "centralised",
    "family_of",
    "paper_name",
    "plot_family",
]
