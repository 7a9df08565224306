"""The configuration of the offline learner, and the paper's ten algorithms as presets of it.

Every algorithm of the paper is one :class:`LearnerConfig`: the number of quantiles N (1 = an
expected-value Q-function), the risk level xi, the conservative weight alpha and the mixing
(independent learning or the sum of the per-agent values). Nothing in the learner branches on a
preset's name; a preset is only a starting point whose fields stay overridable.

The defaults are the hyperparameters of the published experiments: Q-learning variants lr 1e-4,
soft target tau 1e-3, gradient norm clip 1, alpha 1 for the conservative ones; independent
quantile variants N = 8, lr 1e-5, soft target tau 1e-2, Huber threshold 1; centralised quantile
variants N = 8 with lr 1e-4, tau 1e-3 and clip 1 (what the published centralised runs used); the
CVaR variants xi = 0.15. ``docs/algorithms.md`` gives each algorithm's equation.

Three fields reproduce defects of the authors' published code as explicit ablation switches,
never on in a preset: ``quantile_loss``, ``central_reward`` and ``optimizer_reset_per_batch``
(``docs/algorithms.md``, "Published-code ablation switches").

Two baselines beyond the paper have fields of their own: ``objective`` (``td``, or ``bc``: behaviour
cloning, preset ``ma-bc``) and ``cql_penalty`` (``per-agent``, the paper's, or ``counterfactual``:
CFCQL's, Shao et al., NeurIPS 2023, with ``cfcql_temperature``; preset ``ma-cfcql``); their
equations are in :mod:`riskmarl.baselines` and ``docs/algorithms.md``.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass
from typing import Any, Literal

from riskmarl.errors import ConfigError
from riskmarl.nets import MIXINGS, QUANTILE_HEADS, Mixing, QuantileHead
from riskmarl.risk import RISK_FORMS, check_measure_fits, check_risk_level, parse_risk
from riskmarl.validation import MAX_QUANTILES, check_hidden, check_int, check_number, replace_config

#: The values of the published-code ablation switches (riskmarl.losses has the same Literals; the
#: learner passes the fields on, so mypy checks that the two agree).
_QUANTILE_LOSSES = ("paper", "published-code")
_CENTRAL_REWARDS = ("once", "per-agent", "halved")
#: The baselines' values (riskmarl.baselines has the same Literals).
_OBJECTIVES = ("td", "bc")
_CQL_PENALTIES = ("per-agent", "counterfactual")


@dataclass(frozen=True)
class LearnerConfig:
    """Hyperparameters of the offline learner. Frozen and validated on construction."""

    n_quantiles: int = 1
    """N, values per action and agent: 1 = an expected-value Q-function (MSE loss), N > 1 = quantiles
    (quantile Huber loss). With the implicit head: the fractions sampled per transition for the
    prediction."""

    risk_level: float = 1.0
    """xi in (0, 1]: the quantiles sit at tau_j = xi (2j - 1) / (2N) and the greedy action maximises
    their mean, the CVaR_xi estimate (eq. (19)). 1 = risk neutral. Only with n_quantiles > 1 and
    the fixed head."""

    quantile_head: QuantileHead = "fixed"
    """fixed: N quantiles at fixed fractions (the paper's heads); implicit: an implicit quantile
    network (IQN) that samples its fractions, so that one model serves any risk measure."""

    risk: str = "mean"
    """Risk measure of the return that the target's next action maximises (mean, cvar:A, wang:ETA,
    cpw:ETA, pow:ETA). A fixed head over the xi-tail (risk_level < 1) reads only measures inside
    that tail, cvar:A with A <= xi; the paper's CVaR variants use cvar:xi (eq. (19))."""

    n_target_fractions: int = 8
    """N', fractions sampled for the target (implicit head only)."""

    fraction_sampling: Literal["batch", "transition"] = "batch"
    """How the implicit head samples its N and N' fractions: transition, fresh ones for every
    transition (IQN); batch, one draw shared by the whole mini-batch, which makes the head cost a
    fixed head of N quantiles (docs/algorithms.md)."""

    n_acting_fractions: int = 32
    """K, fixed fractions beta((2k - 1) / 2K) at which the implicit head's measure is computed when
    acting and for the target's next action (implicit head only)."""

    embedding_dim: int = 64
    """E, cosines of the implicit head's fraction embedding (IQN: 64; implicit head only)."""

    cql_alpha: float = 0.0
    """alpha >= 0, the weight of the conservative (CQL) penalty (eqs. (14), (17), (23), (25));
    0 = no penalty."""

    objective: Literal["td", "bc"] = "td"
    """td (every preset but ma-bc): the paper's TD losses (with the penalty). bc: behaviour cloning,
    beyond the paper: each agent's network outputs one logit per action, fitted to the data's
    actions by cross-entropy, and the policy plays the most likely action. bc needs n_quantiles 1,
    the fixed head, risk mean, mixing independent, cql_alpha 0 and cql_penalty per-agent; it
    ignores gamma, target_tau and huber_kappa (docs/algorithms.md, "Baselines beyond the paper")."""

    cql_penalty: Literal["per-agent", "counterfactual"] = "per-agent"
    """per-agent (every preset but ma-cfcql): the paper's penalty on each agent's own values,
    summed over the agents (eqs. (14), (23)). counterfactual: CFCQL's (Shao et al., NeurIPS 2023),
    beyond the paper: the penalty of the mixed value with one agent's action counterfactual, the
    others' from the data, weighted over the agents by lambda_i; needs mixing vdn or qmix and
    cql_alpha > 0."""

    cfcql_temperature: float = 0.5
    """tau >= 0, the temperature parameter of CFCQL's agent weights
    lambda_i = softmax_i(tau KL(mu^i || beta^i)), beta^i a behaviour-cloning estimate; 0 = equal
    weights 1/I (no behaviour network). Only with cql_penalty counterfactual (CFCQL's code and
    tables: 0 to 1, 0.5 most often)."""

    mixing: Mixing = "independent"
    """independent: each agent's own TD error with the team reward (Sec. IV); vdn: the TD error of
    the sum of the agents' values or quantiles (value decomposition, eqs. (20), (24)); qmix: of a
    monotonic QMIX mixture of them, from the global state, per quantile (beyond the paper)."""

    lr: float = 1e-4
    """Adam learning rate in (0, 1]. Adam moves every weight by about lr per step, so larger rates
    only diverge; a run whose loss exceeds 1000 times its initial loss warns
    (:class:`riskmarl.training.DivergenceWarning`)."""

    gamma: float = 0.99
    """Discount factor gamma in [0, 1)."""

    batch_size: int = 128
    """Transitions per gradient step; an epoch is one pass over the shuffled dataset."""

    target_tau: float = 1e-3
    """Soft target update: target <- (1 - tau) target + tau online after every gradient step; in (0, 1]."""

    target_update_every: int = 0
    """K >= 0. 0 (every preset): the soft update with ``target_tau`` after every gradient step, as
    the paper. K > 0, beyond the paper: the target is a hard copy of the online networks every K
    gradient steps (DQN's schedule; ``target_tau`` is then ignored), so that the number of Bellman
    iterations a run makes is its gradient steps / K (docs/protocols.md)."""

    reward_scale: float = 1.0
    """c > 0, beyond the paper (1 in every preset): the loss sees the rewards times c, so that the
    networks learn c times the return distribution, on a scale at which Adam's steps (about lr per
    weight, whatever the target's size) and the Huber threshold ``huber_kappa`` fit it. Acting is
    unchanged: every risk measure is positively homogeneous, rho(c Z) = c rho(Z). The value is stored
    with the policy; :mod:`riskmarl.diagnostics` divides the learned values by it (docs/protocols.md)."""

    grad_clip: float = 1.0
    """Maximal gradient norm of each agent's network (clipped per agent); 0 = no clipping."""

    huber_kappa: float = 1.0
    """kappa > 0, the threshold of the quantile Huber loss (eq. (12) uses 1)."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of each agent's MLP (ReLU), as published: two layers of 256."""

    quantile_loss: Literal["paper", "published-code"] = "paper"
    """paper (every preset): the quantile Huber loss of eqs. (12), (17), (25), pair (j, j') weighted
    by the predicted quantile's tau_j. published-code: an ABLATION that reproduces a defect of the
    authors' code, not a recommendation: the weight is indexed by the target's tau_j' (so all N
    predicted quantiles receive the same loss and collapse to one value), and both terms are N
    times the paper's, summed as the code sums them: (1/N) sum_j sum_j' for the quantile term, the
    sum over quantiles for the penalty. Only with the fixed head and n_quantiles > 1
    (docs/algorithms.md, "Published-code ablation switches")."""

    central_reward: Literal["once", "per-agent", "halved"] = "once"
    """How the team reward r enters the centralised (mixing vdn) TD target. once (every preset):
    r + gamma sum_i theta_hat^i (eqs. (21), (26)). per-agent, I r, and halved, r / 2: ABLATIONS
    that reproduce defects of the published centralised quantile and CQL code, not
    recommendations; only with mixing vdn."""

    optimizer_reset_per_batch: bool = False
    """On: an ABLATION that reproduces a defect of the published centralised code,
    not a recommendation: Adam's state is discarded before every gradient step (a fresh optimiser
    per mini-batch), so that each step is a first Adam step, lr * g / (|g| + eps) per weight.
    Off (every preset): one Adam optimiser for the whole run."""

    clip_observations: bool = False
    """On: when the policy acts (the evaluation after each epoch, the saved
    policy, every later use of it), each state feature is first clipped to the range [min, max]
    it takes in the training dataset (its observations and next observations), so that the
    network is never asked for values at states beyond the data, e.g. ages of information the
    dataset never reached. Training is unchanged: every training input already lies in that
    range. Not in the paper: an option against the stuck episodes of docs/experiments.md.
    Off (every preset): the policy sees the raw state."""

    agent_id: bool = False
    """On: a one-hot agent index is appended to each agent's input (observation). Not in the paper;
    off in every preset."""

    mixer_embed_dim: int = 32
    """E, the hidden width of the QMIX mixing network and of its state-value network V(s)
    (mixing qmix only; QMIX: 32)."""

    def __post_init__(self) -> None:
        if isinstance(self.hidden, list):
            object.__setattr__(self, "hidden", tuple(self.hidden))
        self._validate()

    def _validate(self) -> None:
        check_int("n_quantiles", self.n_quantiles, 1, MAX_QUANTILES)
        check_risk_level(self.risk_level)
        if self.quantile_head not in QUANTILE_HEADS:
            raise ConfigError(
                f"quantile_head: {self.quantile_head!r} is not allowed; allowed: {', '.join(QUANTILE_HEADS)}"
            )
        if not isinstance(self.risk, str):
            raise ConfigError(f"risk: {self.risk!r} is not a risk spec; allowed: {', '.join(RISK_FORMS)}")
        measure = parse_risk(self.risk)
        object.__setattr__(self, "risk", measure.spec)
        check_int("n_target_fractions", self.n_target_fractions, 1, 4096)
        if self.fraction_sampling not in ("batch", "transition"):
            raise ConfigError(
                f"fraction_sampling: {self.fraction_sampling!r} is not allowed; allowed: batch, transition"
            )
        check_int("n_acting_fractions", self.n_acting_fractions, 1, 4096)
        check_int("embedding_dim", self.embedding_dim, 1, 4096)
        if self.quantile_head == "implicit" and float(self.risk_level) != 1.0:
            raise ConfigError(
                f"risk_level: {self.risk_level} with the implicit head; allowed: 1 (the implicit head "
                "samples fractions over the whole distribution: choose the tail with risk, e.g. cvar:0.15)"
            )
        if self.n_quantiles == 1 and float(self.risk_level) != 1.0:
            raise ConfigError(
                f"risk_level: {self.risk_level} needs quantiles, but n_quantiles is 1; "
                "allowed: risk_level 1 with n_quantiles 1, or n_quantiles > 1"
            )
        check_number("cql_alpha", self.cql_alpha, 0.0)
        if self.mixing not in MIXINGS:
            raise ConfigError(f"mixing: {self.mixing!r} is not allowed; allowed: {', '.join(MIXINGS)}")
        check_number("lr", self.lr, 0.0, 1.0, low_open=True)
        check_number("gamma", self.gamma, 0.0, 1.0, high_open=True)
        check_int("batch_size", self.batch_size, 1)
        check_number("target_tau", self.target_tau, 0.0, 1.0, low_open=True)
        check_int("target_update_every", self.target_update_every, 0, 10**9)
        check_number("reward_scale", self.reward_scale, 0.0, 1e6, low_open=True)
        check_number("grad_clip", self.grad_clip, 0.0)
        check_number("huber_kappa", self.huber_kappa, 0.0, low_open=True)
        object.__setattr__(self, "hidden", check_hidden("hidden", self.hidden))
        if self.quantile_head == "fixed":
            check_measure_fits(measure, self.n_quantiles, float(self.risk_level))
        self._validate_published_switches()
        self._validate_baselines()

    def _validate_baselines(self) -> None:
        """Behaviour cloning and CFCQL's penalty (beyond the paper): known values, and only where
        they mean something."""
        if self.objective not in _OBJECTIVES:
            raise ConfigError(f"objective: {self.objective!r} is not allowed; allowed: {', '.join(_OBJECTIVES)}")
        if self.cql_penalty not in _CQL_PENALTIES:
            raise ConfigError(
                f"cql_penalty: {self.cql_penalty!r} is not allowed; allowed: {', '.join(_CQL_PENALTIES)}"
            )
        check_number("cfcql_temperature", self.cfcql_temperature, 0.0)
        if self.cql_penalty == "counterfactual":
            if self.mixing == "independent":
                raise ConfigError(
                    "cql_penalty: 'counterfactual' penalises the mixed value and needs mixing vdn or qmix, found "
                    "mixing independent; allowed with independent mixing: per-agent"
                )
            if self.cql_alpha <= 0:
                raise ConfigError(
                    f"cql_penalty: 'counterfactual' needs cql_alpha > 0, found {self.cql_alpha}; "
                    "allowed with cql_alpha 0: per-agent"
                )
        if self.objective == "bc":
            # what would change the cloned policy or mean a TD learner; gamma, target_tau, huber_kappa are ignored
            needs = {
                "n_quantiles": (self.n_quantiles == 1, 1, self.n_quantiles),
                "quantile_head": (self.quantile_head == "fixed", "fixed", self.quantile_head),
                "risk": (self.risk == "mean", "mean", self.risk),
                "mixing": (self.mixing == "independent", "independent", self.mixing),
                "cql_alpha": (self.cql_alpha == 0, 0, f"{self.cql_alpha:g}"),
                "cql_penalty": (self.cql_penalty == "per-agent", "per-agent", self.cql_penalty),
            }
            for name, (ok, allowed, found) in needs.items():
                if not ok:
                    raise ConfigError(
                        f"objective: 'bc' (behaviour cloning) needs {name} {allowed}, found {name} {found}; "
                        f"allowed with {name} {found}: objective td"
                    )

    def _validate_published_switches(self) -> None:
        """The published-code ablations: known values, and only where they mean something."""
        if self.quantile_loss not in _QUANTILE_LOSSES:
            raise ConfigError(
                f"quantile_loss: {self.quantile_loss!r} is not allowed; allowed: {', '.join(_QUANTILE_LOSSES)}"
            )
        if self.quantile_loss == "published-code" and (self.quantile_head != "fixed" or self.n_quantiles == 1):
            raise ConfigError(
                f"quantile_loss: 'published-code' needs the fixed head with n_quantiles > 1, found quantile_head "
                f"{self.quantile_head} and n_quantiles {self.n_quantiles}; allowed here: paper"
            )
        if self.central_reward not in _CENTRAL_REWARDS:
            raise ConfigError(
                f"central_reward: {self.central_reward!r} is not allowed; allowed: {', '.join(_CENTRAL_REWARDS)}"
            )
        if self.central_reward != "once" and self.mixing != "vdn":
            raise ConfigError(
                f"central_reward: {self.central_reward!r} needs mixing vdn, found mixing {self.mixing}; "
                f"allowed with {self.mixing} mixing: once"
            )
        if not isinstance(self.optimizer_reset_per_batch, bool):
            raise ConfigError(
                f"optimizer_reset_per_batch: {self.optimizer_reset_per_batch!r} is not a boolean; allowed: true, false"
            )
        if not isinstance(self.clip_observations, bool):
            raise ConfigError(f"clip_observations: {self.clip_observations!r} is not a boolean; allowed: true, false")
        if not isinstance(self.agent_id, bool):
            raise ConfigError(f"agent_id: {self.agent_id!r} is not a boolean; allowed: true, false")
        check_int("mixer_embed_dim", self.mixer_embed_dim, 1, 4096)

    def to_dict(self) -> dict[str, Any]:
        """The fields as JSON values. The fields added beyond the paper's protocol
        (:data:`OPTIONAL_FIELDS`) are left out at their defaults, so that the config files of runs
        that do not use them are what they always were (and old runs still resume)."""
        out = dataclasses.asdict(self)
        out["hidden"] = list(self.hidden)
        for name, default in OPTIONAL_FIELDS.items():
            if out[name] == default:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LearnerConfig:
        d = dict(data)
        if "risk" not in d and isinstance(d.get("risk_level"), int | float) and d["risk_level"] < 1:
            d["risk"] = f"cvar:{d['risk_level']:g}"  # written before the risk field: the paper's rule
        return replace_config(cls(), **d)  # type: ignore[no-any-return]

    def replace(self, **overrides: Any) -> LearnerConfig:
        return replace_config(self, **overrides)  # type: ignore[no-any-return]


#: Fields beyond the paper's protocol and their defaults: :meth:`LearnerConfig.to_dict` leaves them
#: out at these values.
OPTIONAL_FIELDS: dict[str, Any] = {"target_update_every": 0, "reward_scale": 1.0}


@dataclass(frozen=True)
class Algorithm:
    """One of the paper's algorithms: its name, where the paper defines it, and its config."""

    name: str
    paper_name: str
    equations: str
    summary: str
    config: LearnerConfig


_Q = {"n_quantiles": 1, "lr": 1e-4, "target_tau": 1e-3, "grad_clip": 1.0}
_QR = {"n_quantiles": 8, "lr": 1e-5, "target_tau": 1e-2, "grad_clip": 0.0, "huber_kappa": 1.0}
#: The centralised quantile variants as the published experiments ran them: their training code
#: used learning rate 1e-4, target tau 1e-3 and clipping 1 for every centralised variant (the
#: paper's text gives 1e-5 for all distributional schemes). Its re-creation of the optimiser for
#: every mini-batch is a defect and is not copied (it is the ablation switch
#: ``optimizer_reset_per_batch``, off in every preset). docs/algorithms.md says more.
_QR_CENTRAL = {**_QR, "lr": 1e-4, "target_tau": 1e-3, "grad_clip": 1.0}
_CVAR = 0.15


def _algo(name: str, paper: str, eqs: str, summary: str, **fields: Any) -> Algorithm:
    return Algorithm(name, paper, eqs, summary, LearnerConfig(**fields))


#: The paper's ten algorithms by CLI name, in the order of its Secs. IV-V.
ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        _algo("ma-diqn", "MA-DIQN", "(13)", "independent offline DQN per agent", **_Q),
        _algo("ma-dcqn", "MA-DCQN", "(20)-(21)", "offline DQN on the sum of the agents' Q (VDN)", mixing="vdn", **_Q),
        _algo("ma-ciql", "MA-CIQL", "(15)", "independent conservative Q-learning", cql_alpha=1.0, **_Q),
        _algo(
            "ma-ccql", "MA-CCQL", "(23)", "conservative Q-learning on the sum of the agents' Q",
            cql_alpha=1.0, mixing="vdn", **_Q,
        ),
        _algo("ma-qr-diqn", "MA-QR-DIQN", "(17)-(18), alpha = 0", "independent QR-DQN per agent", **_QR),
        _algo(
            "ma-qr-dcqn", "MA-QR-DCQN", "(25)-(26), alpha = 0", "QR-DQN on the summed quantiles",
            mixing="vdn", **_QR_CENTRAL,
        ),
        _algo(
            "ma-ciqr", "MA-CIQR", "(17)-(18), xi = 1", "independent conservative quantile regression",
            cql_alpha=1.0, **_QR,
        ),
        _algo(
            "ma-ccqr", "MA-CCQR", "(25)-(26), xi = 1", "conservative quantile regression on the summed quantiles",
            cql_alpha=1.0, mixing="vdn", **_QR_CENTRAL,
        ),
        _algo(
            "ma-ciqr-cvar", "MA-CIQR-CVaR", "(17)-(19), xi = 0.15",
            "independent conservative quantile regression, greedy on CVaR_0.15",
            cql_alpha=1.0, risk_level=_CVAR, risk=f"cvar:{_CVAR}", **_QR,
        ),
        _algo(
            "ma-ccqr-cvar", "MA-CCQR-CVaR", "(25)-(26), (19), xi = 0.15",
            "conservative quantile regression on the summed quantiles, greedy on CVaR_0.15",
            cql_alpha=1.0, risk_level=_CVAR, risk=f"cvar:{_CVAR}", mixing="vdn", **_QR_CENTRAL,
        ),
    )
}
#: The paper's ten algorithms (Secs. IV-V); the presets after them go beyond the paper.
PAPER_ALGORITHMS: tuple[str, ...] = tuple(ALGORITHMS)

#: Implicit quantile heads (IQN), conservative, risk-neutral training: N = N' = 8 sampled fractions,
#: K = 32 acting fractions, with the quantile variants' step sizes (independent: lr 1e-5, tau 1e-2;
#: centralised: lr 1e-4, tau 1e-3, clip 1). Any risk measure is chosen when acting.
_IQN = {"quantile_head": "implicit", "n_target_fractions": 8, "n_acting_fractions": 32, "embedding_dim": 64}
ALGORITHMS.update(
    {
        a.name: a
        for a in (
            _algo(
                "ma-ciqr-iqn", "MA-CIQR-IQN", "(17)-(18) with implicit quantiles (IQN)",
                "independent conservative implicit quantile regression; any risk measure when acting",
                cql_alpha=1.0, **_QR, **_IQN,
            ),
            _algo(
                "ma-ccqr-iqn", "MA-CCQR-IQN", "(25)-(26) with implicit quantiles (IQN)",
                "conservative implicit quantile regression on the summed quantiles; any risk measure when acting",
                cql_alpha=1.0, mixing="vdn", **_QR_CENTRAL, **_IQN,
            ),
        )
    }
)


#: QMIX mixing (Rashid et al. 2018) instead of VDN's sum, beyond the paper: like MA-CCQL and MA-CCQR
#: otherwise (the per-agent penalty, the centralised step sizes); ``docs/algorithms.md``, "QMIX mixing".
ALGORITHMS.update(
    {
        a.name: a
        for a in (
            _algo(
                "ma-qmix-cql", "MA-QMIX-CQL (beyond the paper)",
                "beyond the paper: (23) with QMIX's mixer (Rashid et al. 2018)",
                "conservative Q-learning on a monotonic QMIX mixture of the agents' Q",
                cql_alpha=1.0, mixing="qmix", **_Q,
            ),
            _algo(
                "ma-qmix-cqr", "MA-QMIX-CQR (beyond the paper)",
                "beyond the paper: (25)-(26) with QMIX's mixer per quantile",
                "conservative quantile regression on a monotonic QMIX mixture of the quantiles",
                cql_alpha=1.0, mixing="qmix", **_QR_CENTRAL,
            ),
        )
    }
)

#: Baselines beyond the paper (``docs/algorithms.md``, "Baselines beyond the paper"): behaviour
#: cloning per agent, and CFCQL (Shao et al., NeurIPS 2023), MA-CCQL with the counterfactual penalty.
ALGORITHMS.update(
    {
        a.name: a
        for a in (
            _algo(
                "ma-bc", "MA-BC (beyond the paper)",
                "beyond the paper: per-agent behaviour cloning, sum_i -log pi^i(a^i | s)",
                "behaviour cloning: each agent's most likely data action",
                objective="bc", **_Q,
            ),
            _algo(
                "ma-cfcql", "CFCQL (beyond the paper)",
                "beyond the paper: (21) with CFCQL's counterfactual penalty (Shao et al., NeurIPS 2023)",
                "conservative Q-learning on the sum of the agents' Q, CFCQL's counterfactual penalty",
                cql_alpha=1.0, mixing="vdn", cql_penalty="counterfactual", cfcql_temperature=0.5, **_Q,
            ),
        )
    }
)


def get_algorithm(name: str) -> Algorithm:
    """The algorithm called ``name``; an unknown name raises :class:`ConfigError` with the closest one."""
    if name not in ALGORITHMS:
        key = name.strip().lower().replace("_", "-")
        if key in ALGORITHMS:
            return ALGORITHMS[key]
        close = difflib.get_close_matches(key, list(ALGORITHMS), n=1, cutoff=0.4)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"algo: unknown algorithm {name!r}{hint}; known: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def learner_config(name: str, **overrides: Any) -> LearnerConfig:
    """The preset ``name`` with some fields replaced (validated; unknown fields are named)."""
    base = get_algorithm(name).config
    return base.replace(**overrides) if overrides else base


__all__ = ["ALGORITHMS", "PAPER_ALGORITHMS", "Algorithm", "LearnerConfig", "get_algorithm", "learner_config"]
