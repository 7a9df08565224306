"""The losses of the paper's offline learners as small pure functions.

Shapes: ``B`` batch, ``I`` agents, ``A`` actions per agent, ``N`` quantiles (``N = 1``: an
expected-value Q-function), ``K`` the "mixed" agent dimension: ``K = I`` for independent learning
(every agent has its own TD error with the team reward) and ``K = 1`` for value decomposition
(VDN, the per-agent contributions are summed into one joint value).

The whole objective, :func:`offline_loss`, is

    loss = 1/2 * TD + alpha * CQL

with ``TD`` the squared Bellman error (eq. (13); ``N = 1``) or the quantile Huber loss averaged
over the ``N x N`` pairs (eqs. (12), (17), (25); ``N > 1``), summed over the ``K`` mixed values and
averaged over the batch, and ``CQL`` the conservative penalty of eq. (14) computed per agent and per
quantile, averaged over the quantiles, summed over the agents and averaged over the batch
(eqs. (15), (17), (23), (25)). Independent learning sums the I per-agent losses into one scalar:
agent i's parameters appear only in agent i's term, so the gradients stay per agent.

**Published-code ablations** (never defaults; each reproduces a defect of the authors' published
code, for measuring what the defect costs, not as a recommendation; ``docs/algorithms.md``,
"Published-code ablation switches"): ``quantile_loss="published-code"`` weights pair (j, j') by
the target's ``tau_j'`` and sums as the code does (both terms N times the paper's), and
``central_reward`` adds ``I r`` or ``r / 2`` instead of ``r`` to the summed (VDN) target.

**Mixing networks and masks** (beyond the paper): ``mixing="qmix"`` mixes the per-agent values
with a monotonic network of the global state (QMIX, :mod:`riskmarl.mixers`), passed in as a
callable ``[B, I, N] -> [B, 1, N]``. Action masks ``[B, I, A]`` (True: allowed) restrict the
penalty's log-sum-exp and the target's greedy next action to the allowed actions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch

from riskmarl.nets import MIXINGS, Mixing
from riskmarl.risk import greedy_actions, weighted_greedy_actions

#: A mixing network bound to its states: per-agent values ``[B, I, N] -> [B, 1, N]``.
Mixer = Callable[[torch.Tensor], torch.Tensor]

#: How the quantile Huber loss and the penalty are computed. ``paper``: eqs. (12), (17), (25), the
#: pair (j, j') weighted by the predicted ``tau_j``, averages over pairs and quantiles.
#: ``published-code``: the authors' code, a defect kept as an ablation: the weight indexed by the
#: target's ``tau_j'`` and both terms summed over one index (N times the paper's).
QuantileLoss = Literal["paper", "published-code"]
QUANTILE_LOSSES: tuple[QuantileLoss, ...] = ("paper", "published-code")

#: How often the team reward enters the centralised (VDN) TD target. ``once``: ``r`` (eqs. (21),
#: (26)); ``per-agent``: ``I r`` (the published centralised quantile code); ``halved``: ``r / 2``
#: (the published centralised CQL code). The last two are defects kept as ablations.
CentralReward = Literal["once", "per-agent", "halved"]
CENTRAL_REWARDS: tuple[CentralReward, ...] = ("once", "per-agent", "halved")


def huber(u: torch.Tensor, kappa: float = 1.0) -> torch.Tensor:
    """The Huber function ``L_kappa(u) = u^2 / 2`` if ``|u| <= kappa``, else ``kappa (|u| - kappa / 2)``."""
    abs_u = u.abs()
    return torch.where(abs_u <= kappa, 0.5 * u * u, kappa * (abs_u - 0.5 * kappa))


def quantile_huber_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    taus: torch.Tensor,
    kappa: float = 1.0,
    variant: QuantileLoss = "paper",
) -> torch.Tensor:
    """Quantile Huber loss averaged over all pairs: ``[..., N], [..., N'] -> [...]`` (eqs. (11), (12), (17)).

    ``1 / (N N') sum_j sum_j' zeta_{tau_j}(Delta_jj')`` with ``Delta_jj' = target_j' - pred_j`` (the TD
    error of eq. (11) / (18) / (26) once ``target`` holds ``r + gamma theta_hat_j'``) and

        zeta_tau(u) = |tau - 1{u < 0}| * L_kappa(u) / kappa        (QR-DQN's rho^kappa_tau)

    The weight is indexed by the PREDICTED quantile's fraction ``tau_j`` (``taus[j]``), as in eq. (12)
    and QR-DQN; the published code used the target's ``tau_j'``, which makes every predicted quantile
    receive the same loss. With ``kappa = 1`` this is eq. (12) with ``+u^2 / 2`` (the paper prints
    ``-u^2 / 2``, a sign typo: the loss must be non-negative). ``target`` is treated as a constant.

    ``taus`` is ``[N]`` (fixed fractions) or broadcasts against ``pred`` (``[B, 1, N]``: fractions
    sampled per transition, the implicit quantile loss of IQN, Dabney et al. 2018, eq. (3)); the
    loss is the same function of the fractions either way, and ``N'`` may differ from ``N``.

    ``variant="published-code"`` (an ablation reproducing a defect, fixed fractions ``taus [N]`` and
    ``N' = N`` only): ``(1/N) sum_j sum_j' |tau_j' - 1{Delta_jj' < 0}| L_kappa(Delta_jj') / kappa``,
    the weight indexed by the TARGET's fraction and the pairs summed over one index, i.e. N times
    the paper's average. Each ``pred_j`` then minimises the same function of itself, so all N
    predicted quantiles receive the same loss and collapse to one value.
    """
    n, n_target = pred.shape[-1], target.shape[-1]
    assert taus.shape[-1] == n, f"taus: expected [..., {n}], found {tuple(taus.shape)}"
    assert pred.shape[:-1] == target.shape[:-1], f"pred {tuple(pred.shape)} vs target {tuple(target.shape)}"
    u = target.detach().unsqueeze(-2) - pred.unsqueeze(-1)  # [..., N, N'] u_jj' = target_j' - pred_j
    if variant == "paper":
        pair_taus, pairs = taus.unsqueeze(-1), n * n_target  # tau_j of the predicted quantile; the average
    elif variant == "published-code":
        if taus.dim() != 1 or n_target != n:
            raise ValueError(
                f"quantile_loss: 'published-code' needs fixed fractions taus [N] and N' = N; "
                f"found taus {tuple(taus.shape)}, N = {n}, N' = {n_target}"
            )
        pair_taus, pairs = taus, n  # tau_j' of the target; N times the paper's 1 / N^2 average
    else:
        raise ValueError(f"quantile_loss: {variant!r}; allowed: {', '.join(QUANTILE_LOSSES)}")
    weight = (pair_taus - (u.detach() < 0).to(pred.dtype)).abs()  # [..., N, N'] |tau - 1{u<0}|
    per_pair = weight * huber(u, kappa) / kappa  # [..., N, N']
    return per_pair.sum(dim=(-2, -1)) / pairs  # [...]


def squared_td_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Squared TD error ``(target - pred)^2``, ``[..., 1], [..., 1] -> [...]`` (eqs. (13), (21)).

    ``target`` (``r + gamma max_a' Q_hat(s', a')``) is treated as a constant.
    """
    assert pred.shape == target.shape and pred.shape[-1] == 1, f"pred {tuple(pred.shape)}, target {tuple(target.shape)}"
    return (target.detach() - pred).pow(2).squeeze(-1)


def action_values(values: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """The values of the given actions: ``[B, I, A, N], [B, I] -> [B, I, N]``."""
    b, i, _, n = values.shape
    assert actions.shape == (b, i), f"actions: expected shape {(b, i)}, found {tuple(actions.shape)}"
    index = actions.reshape(b, i, 1, 1).expand(b, i, 1, n)
    return values.gather(2, index).squeeze(2)  # [B, I, N]


def masked_greedy_actions(
    values: torch.Tensor, weights: torch.Tensor | None = None, masks: torch.Tensor | None = None
) -> torch.Tensor:
    """``values [B, I, A, N] -> actions [B, I]``: the argmax over the ALLOWED actions of
    ``sum_j w_j theta_j`` (``weights None``: of the mean over the quantiles, eqs. (18), (26)).

    ``masks [B, I, A]`` bool (True: allowed); None: every action (exactly
    :func:`riskmarl.risk.weighted_greedy_actions`). An agent with no allowed action gets action 0.
    """
    if masks is None:
        return weighted_greedy_actions(values, weights)
    scores = values.mean(dim=-1) if weights is None else (values * weights.to(values.dtype)).sum(dim=-1)
    return scores.masked_fill(~masks, float("-inf")).argmax(dim=-1)  # [B, I]


def greedy_next_values(
    target_next_values: torch.Tensor, next_actions: torch.Tensor | None = None, next_masks: torch.Tensor | None = None
) -> torch.Tensor:
    """The target network's values at its own greedy next action: ``[B, I, A, N] -> [B, I, N]``.

    ``a'^i = argmax_a (1/N) sum_j' theta_hat^i_j'(s', a)`` (eqs. (18), (26)); with ``N = 1`` this is
    ``max_a Q_hat^i(s', a)`` (eqs. (13), (21)). ``next_masks [B, I, A]`` bool: the argmax runs over
    the allowed next actions only (:func:`masked_greedy_actions`). ``next_actions [B, I]``: the next
    actions chosen by the caller instead (the argmax of another risk measure, :mod:`riskmarl.risk`;
    the caller applies any masks).
    """
    if next_actions is None:
        if next_masks is None:
            next_actions = greedy_actions(target_next_values)  # [B, I]
        else:
            next_actions = masked_greedy_actions(target_next_values, None, next_masks)
    return action_values(target_next_values, next_actions)  # [B, I, N]


def mix(values: torch.Tensor, mixing: Mixing, mixer: Mixer | None = None) -> torch.Tensor:
    """Per-agent values to the values the TD error is computed on: ``[B, I, N] -> [B, K, N]``.

    ``independent``: unchanged (``K = I``). ``vdn``: the sum over agents, ``K = 1``: the value
    decomposition ``Q = sum_i Q~^i`` of eq. (20), applied per quantile as in eq. (24). ``qmix``:
    ``mixer(values)``, QMIX's monotonic network of the state applied per quantile index
    (:class:`riskmarl.mixers.QMixer`), ``K = 1``.
    """
    if mixing == "independent":
        return values
    if mixing == "vdn":
        return values.sum(dim=1, keepdim=True)
    if mixing == "qmix":
        if mixer is None:
            raise ValueError("mixing: 'qmix' needs a mixer (a QMixer bound to the states)")
        return mixer(values)
    raise ValueError(f"mixing: {mixing!r}; allowed: {', '.join(MIXINGS)}")


def td_target(
    rewards: torch.Tensor, next_values: torch.Tensor, dones: torch.Tensor, gamma: float, reward_scale: float = 1.0
) -> torch.Tensor:
    """``c r + gamma (1 - done) theta_hat``: ``[B], [B, K, N], [B] -> [B, K, N]`` (eqs. (18), (21), (26)).

    The team reward is added ONCE (``c = reward_scale = 1``) to each mixed value: once per agent in
    independent learning (each agent's own TD error, eq. (18)), and once to the summed value with
    VDN (``r + gamma sum_i theta_hat^i``, eqs. (21), (26)). ``reward_scale`` other than 1 only
    serves the published-code ablations (``c = I`` or ``c = 1/2``, :data:`CENTRAL_REWARDS`).
    A terminal transition does not bootstrap.
    """
    b = rewards.shape[0]
    assert next_values.shape[0] == b and rewards.shape == (b,) and dones.shape == (b,)
    not_done = (1.0 - dones.to(next_values.dtype)).view(b, 1, 1)
    reward = rewards.view(b, 1, 1).to(next_values.dtype)
    if reward_scale != 1.0:
        reward = reward_scale * reward
    return reward + gamma * not_done * next_values


def central_reward_scale(central_reward: CentralReward, mixing: Mixing, n_agents: int) -> float:
    """The factor ``c`` of the team reward in the TD target: ``once`` 1 (eqs. (18), (21), (26));
    with ``mixing="vdn"`` only, ``per-agent`` ``I`` and ``halved`` ``1/2`` (published-code ablations)."""
    if central_reward == "once":
        return 1.0
    if central_reward not in CENTRAL_REWARDS:
        raise ValueError(f"central_reward: {central_reward!r}; allowed: {', '.join(CENTRAL_REWARDS)}")
    if mixing != "vdn":
        raise ValueError(f"central_reward: {central_reward!r} needs mixing 'vdn', found {mixing!r}; allowed: once")
    return float(n_agents) if central_reward == "per-agent" else 0.5


def conservative_penalty(
    values: torch.Tensor,
    actions: torch.Tensor,
    over_quantiles: Literal["mean", "sum"] = "mean",
    masks: torch.Tensor | None = None,
) -> torch.Tensor:
    """CQL penalty per agent: ``[B, I, A, N], [B, I] -> [B, I]`` (eqs. (14), (15), (17), (23), (25)).

    ``(1/N) sum_j [log sum_a exp theta^i_j(s, a) - theta^i_j(s, a^i)]`` with ``a^i`` the dataset's
    action of agent i: the log-sum-exp over the agent's own actions, per quantile, minus the value
    of the data action, averaged over the quantiles (with ``N = 1``: eq. (14) on ``Q^i``).
    ``over_quantiles="sum"``: summed over the quantiles instead (N times eq. (17)), as the
    published code does (the ``published-code`` quantile loss ablation).
    ``masks [B, I, A]`` bool (True: allowed): the log-sum-exp runs over the allowed actions only,
    ``log sum_{a allowed} exp theta^i_j(s, a)``; the data action always counts as allowed.
    """
    if masks is None:
        lse = torch.logsumexp(values, dim=2)  # [B, I, N]
    else:
        b, i, _, _ = values.shape
        allowed = masks.clone()
        allowed[torch.arange(b).unsqueeze(1), torch.arange(i).unsqueeze(0), actions] = True
        lse = torch.logsumexp(values.masked_fill(~allowed.unsqueeze(-1), float("-inf")), dim=2)  # [B, I, N]
    gap = lse - action_values(values, actions)  # [B, I, N]
    return gap.sum(dim=-1) if over_quantiles == "sum" else gap.mean(dim=-1)  # [B, I]


@dataclass(frozen=True)
class LossTerms:
    """The scalar terms of one mini-batch's loss (tensors; ``total`` carries the gradient)."""

    total: torch.Tensor
    """``1/2 * td + cql_alpha * cql``."""

    td: torch.Tensor
    """The TD term (squared or quantile Huber), summed over mixed values, averaged over the batch."""

    cql: torch.Tensor
    """The conservative penalty, summed over agents, averaged over the batch (before ``alpha``)."""


def offline_loss(
    values: torch.Tensor,
    target_next_values: torch.Tensor,
    actions: torch.Tensor,
    rewards: torch.Tensor,
    dones: torch.Tensor,
    *,
    taus: torch.Tensor,
    gamma: float,
    mixing: Mixing,
    cql_alpha: float | torch.Tensor,
    huber_kappa: float = 1.0,
    report_penalty: bool = True,
    next_actions: torch.Tensor | None = None,
    distributional: bool | None = None,
    quantile_loss: QuantileLoss = "paper",
    central_reward: CentralReward = "once",
    masks: torch.Tensor | None = None,
    next_masks: torch.Tensor | None = None,
    mixer: Mixer | None = None,
    target_mixer: Mixer | None = None,
) -> LossTerms:
    """The loss of all ten algorithms (eqs. (13)-(15), (17)-(18), (21), (23), (25)-(26)).

    ``values [B, I, A, N]``: the online network at ``s``; ``target_next_values [B, I, A, N]``: the
    target network at ``s'`` (no gradient); ``actions [B, I]`` the data's joint action;
    ``rewards [B]`` the team reward; ``dones [B]`` terminals; ``taus [N]`` the quantile midpoints.
    ``report_penalty``: with ``cql_alpha = 0`` the penalty is still computed for the metrics
    (``cql_loss``) unless this is False (then ``LossTerms.cql`` is 0).

    Implicit quantiles (IQN): ``taus [B, N]`` are the fractions sampled for each transition (or
    ``[1, N]``, sampled once for the whole batch), shared by the agents (so that VDN sums quantiles
    at the same fractions), ``target_next_values [B, I, A, N']`` the target's values at its own N'
    sampled fractions, ``next_actions [B, I]`` the next actions of the training risk measure and
    ``distributional=True`` (the quantile loss even for N = 1). The CQL penalty is then computed
    per sampled fraction and averaged over them.
    ``next_actions None``: the argmax of the mean of the target's quantiles (the paper's rule).

    Beyond the paper: ``masks [B, I, A]`` / ``next_masks [B, I, A]`` (bool, True: allowed) restrict
    the penalty's log-sum-exp to the allowed actions at ``s`` and the greedy next action (when
    ``next_actions`` is None) to the allowed actions at ``s'``. ``mixing="qmix"``: ``mixer`` and
    ``target_mixer`` (callables ``[B, I, N] -> [B, 1, N]``, the online and target QMIX networks
    bound to ``s`` and ``s'``) mix the prediction and the target; the target is
    ``r + gamma (1 - done) Q_tot^-(theta_hat(s', a'), s')`` per quantile index.

    Published-code ablations (defects of the authors' code, never defaults):
    ``quantile_loss="published-code"`` (fixed fractions, N > 1): the TD term is
    ``(1/N) sum_j sum_j' |tau_j' - 1{Delta_jj' < 0}| L_kappa(Delta_jj') / kappa`` and the penalty is
    summed over the quantiles, so both are N times the paper's (:func:`quantile_huber_loss`,
    :func:`conservative_penalty`). ``central_reward`` (vdn only): the target is ``c r + gamma sum_i
    theta_hat^i`` with ``c = I`` (``per-agent``) or ``1/2`` (``halved``) instead of 1 (``once``).

    * ``N = 1``, independent, alpha = 0: MA-DIQN, ``sum_i 1/2 E (r + gamma max Q_hat^i - Q^i)^2``.
    * ``N = 1``, independent, alpha > 0: MA-CIQL, eq. (15) summed over agents.
    * ``N = 1``, vdn: MA-DCQN / MA-CCQL, eqs. (21), (23).
    * ``N > 1``, independent: MA-QR-DIQN / MA-CIQR(-CVaR), eqs. (17)-(18) summed over agents.
    * ``N > 1``, vdn: MA-QR-DCQN / MA-CCQR(-CVaR), eqs. (25)-(26).
    """
    b, i, a, n = values.shape
    assert target_next_values.shape[:3] == (b, i, a), (
        f"target_next_values: expected {(b, i, a)} + (N',), found {tuple(target_next_values.shape)}"
    )
    assert taus.shape in ((n,), (b, n), (1, n)), f"taus: expected ({n},), ({b}, {n}) or (1, {n}): {tuple(taus.shape)}"
    assert taus.dim() == 2 or target_next_values.shape[-1] == n, "fixed fractions: the target has the same N"
    distributional = n > 1 if distributional is None else distributional
    assert distributional or target_next_values.shape[-1] == n == 1, "an expected-value loss needs N = N' = 1"
    if quantile_loss not in QUANTILE_LOSSES:
        raise ValueError(f"quantile_loss: {quantile_loss!r}; allowed: {', '.join(QUANTILE_LOSSES)}")
    if quantile_loss == "published-code" and (not distributional or n == 1):
        raise ValueError(f"quantile_loss: 'published-code' needs quantiles (N > 1), found N = {n}; allowed: paper")
    reward_scale = central_reward_scale(central_reward, mixing, i)
    with torch.no_grad():
        next_values = greedy_next_values(target_next_values, next_actions, next_masks)  # [B, I, N']
        next_mixed = mix(next_values, mixing, target_mixer)  # [B, K, N']
        target = td_target(rewards, next_mixed, dones, gamma, reward_scale)  # [B, K, N']
    pred = mix(action_values(values, actions), mixing, mixer)  # [B, K, N]
    pred_taus = taus if taus.dim() == 1 else taus.unsqueeze(1)  # [N] or [B, 1, N]
    # [B, K]: eq. (13) / (21) for an expected-value Q, eq. (12) averaged over pairs for quantiles
    td_per = (
        quantile_huber_loss(pred, target, pred_taus, huber_kappa, quantile_loss)
        if distributional
        else squared_td_loss(pred, target)
    )
    td = td_per.sum(dim=1).mean()
    over_quantiles: Literal["mean", "sum"] = "sum" if quantile_loss == "published-code" else "mean"
    # a tensor alpha: stacked runs' own weights (riskmarl.stacked), all > 0 by construction
    penalised = True if isinstance(cql_alpha, torch.Tensor) else cql_alpha > 0
    if penalised:
        cql = conservative_penalty(values, actions, over_quantiles, masks).sum(dim=1).mean()
    elif report_penalty:  # still reported; no gradient needed
        with torch.no_grad():
            cql = conservative_penalty(values, actions, over_quantiles, masks).sum(dim=1).mean()
    else:  # alpha = 0 and nobody reads it (the online behaviour DQN): skip the log-sum-exp
        cql = torch.zeros((), dtype=values.dtype)
    total = 0.5 * td + cql_alpha * cql if penalised else 0.5 * td
    return LossTerms(total=total, td=td.detach(), cql=cql.detach())


__all__ = [
    "CENTRAL_REWARDS",
    "MIXINGS",
    "QUANTILE_LOSSES",
    "CentralReward",
    "LossTerms",
    "Mixer",
    "Mixing",
    "QuantileLoss",
    "action_values",
    "central_reward_scale",
    "conservative_penalty",
    "greedy_next_values",
    "huber",
    "masked_greedy_actions",
    "mix",
    "offline_loss",
    "quantile_huber_loss",
    "squared_td_loss",
    "td_target",
]
