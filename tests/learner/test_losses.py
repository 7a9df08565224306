"""The losses and risk readouts against hand calculations."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from riskmarl.losses import (
    action_values,
    conservative_penalty,
    greedy_next_values,
    huber,
    mix,
    offline_loss,
    quantile_huber_loss,
    squared_td_loss,
    td_target,
)
from riskmarl.risk import cvar_from_quantiles, empirical_cvar, greedy_actions, quantile_midpoints, tail_count

T = torch.tensor


def test_huber_both_branches() -> None:
    u = T([-3.0, -1.0, -0.5, 0.0, 0.5, 1.0, 3.0])
    assert torch.allclose(huber(u, 1.0), T([2.5, 0.5, 0.125, 0.0, 0.125, 0.5, 2.5]))
    assert torch.allclose(huber(u, 2.0), T([4.0, 0.5, 0.125, 0.0, 0.125, 0.5, 4.0]))


def test_quantile_huber_worked_example_where_tau_indexing_matters() -> None:
    # N = 2, tau = (1/4, 3/4); predicted quantiles (0, 1) bracket the target atoms (0.5, 0.5).
    taus = quantile_midpoints(2)
    assert torch.allclose(taus, T([0.25, 0.75]))
    pred, target = T([[0.0, 1.0]]), T([[0.5, 0.5]])
    # j = 0: u = +0.5 twice, weight |0.25 - 0| = 0.25, huber 0.125 -> 2 * 0.03125
    # j = 1: u = -0.5 twice, weight |0.75 - 1| = 0.25, huber 0.125 -> 2 * 0.03125; mean over 4 pairs
    assert quantile_huber_loss(pred, target, taus).item() == pytest.approx(0.03125)
    # (The published code's target-indexed weights would give (0.125 * (0.25 + 0.75) * 2) / 4 = 0.0625.)


def test_quantile_huber_gradient_is_per_predicted_quantile() -> None:
    taus = quantile_midpoints(2)
    pred = T([[0.0, 0.0]], requires_grad=True)
    target = T([[2.0, 2.0]])
    loss = quantile_huber_loss(pred, target, taus)
    # u = 2 everywhere: huber = 1.5, d huber / du = kappa = 1, weights tau_j: (0.25 + 0.75) ... per j
    assert loss.item() == pytest.approx(1.5 * (0.25 * 2 + 0.75 * 2) / 4)
    loss.backward()
    assert pred.grad is not None
    # d/dpred_j = -(1/4) sum_j' tau_j: -0.125 for tau 1/4 and -0.375 for tau 3/4 (target-indexing: -0.25 both)
    assert torch.allclose(pred.grad, T([[-0.125, -0.375]]))


def test_quantile_huber_linear_branch_and_kappa() -> None:
    taus = T([0.5])
    assert quantile_huber_loss(T([[0.0]]), T([[3.0]]), taus, kappa=1.0).item() == pytest.approx(0.5 * 2.5)
    assert quantile_huber_loss(T([[0.0]]), T([[3.0]]), taus, kappa=2.0).item() == pytest.approx(0.5 * 4.0 / 2.0)
    # u < 0 with tau = 0.1: weight |0.1 - 1| = 0.9, u = -0.5: huber 0.125
    assert quantile_huber_loss(T([[0.5]]), T([[0.0]]), T([0.1])).item() == pytest.approx(0.9 * 0.125)


def test_quantile_huber_matches_explicit_double_loop() -> None:
    gen = torch.Generator().manual_seed(0)
    pred, target = torch.randn(5, 3, 4, generator=gen) * 2, torch.randn(5, 3, 4, generator=gen) * 2
    taus = quantile_midpoints(4, 0.3)
    got = quantile_huber_loss(pred, target, taus)
    assert got.shape == (5, 3)
    want = torch.zeros(5, 3)
    for j in range(4):
        for jp in range(4):
            u = target[..., jp] - pred[..., j]
            h = torch.where(u.abs() <= 1, 0.5 * u**2, u.abs() - 0.5)
            want += (taus[j] - (u < 0).float()).abs() * h / 16
    assert torch.allclose(got, want, atol=1e-6)


def test_taus_for_xi_one_and_cvar_level() -> None:
    assert torch.allclose(quantile_midpoints(8, 1.0), torch.arange(1, 16, 2) / 16.0)
    assert torch.allclose(quantile_midpoints(8, 0.15), 0.15 * torch.arange(1, 16, 2) / 16.0)
    assert quantile_midpoints(1).tolist() == [0.5]


def test_cql_penalty_two_zero_actions_is_ln2() -> None:
    values = torch.zeros(1, 1, 2, 1)  # [B, I, A, N]: Q = [0, 0]
    pen = conservative_penalty(values, torch.zeros(1, 1, dtype=torch.int64))
    assert pen.shape == (1, 1)
    assert pen.item() == pytest.approx(math.log(2))


def test_cql_penalty_per_agent_and_mean_over_quantiles() -> None:
    # agent 0: Q = [1, 2, 3], data action 2 -> log(e + e^2 + e^3) - 3; agent 1: quantiles differ per j.
    values = torch.zeros(1, 2, 3, 2)
    values[0, 0, :, 0] = values[0, 0, :, 1] = T([1.0, 2.0, 3.0])
    values[0, 1, :, 0] = T([0.0, 0.0, 0.0])
    values[0, 1, :, 1] = T([0.0, math.log(2.0), 0.0])
    pen = conservative_penalty(values, T([[2, 0]]))
    want0 = math.log(math.e + math.e**2 + math.e**3) - 3
    want1 = 0.5 * (math.log(3) + math.log(4))  # data action 0 has value 0 in both quantiles
    assert pen[0, 0].item() == pytest.approx(want0, rel=1e-6)
    assert pen[0, 1].item() == pytest.approx(want1, rel=1e-6)


def test_vdn_sum_and_independent_identity() -> None:
    v = torch.arange(2 * 3 * 4, dtype=torch.float32).view(2, 3, 4)  # [B, I, N]
    assert torch.equal(mix(v, "independent"), v)
    summed = mix(v, "vdn")
    assert summed.shape == (2, 1, 4)
    assert torch.equal(summed[:, 0], v[:, 0] + v[:, 1] + v[:, 2])


def test_centralised_target_counts_reward_once() -> None:
    # I = 3 agents whose next values are 2, 3, 4; r = 1, gamma = 0.5: r + gamma * 9 = 5.5 (not 3 r + ...).
    next_per_agent = T([[[2.0], [3.0], [4.0]]])  # [B, I, N]
    target = td_target(T([1.0]), mix(next_per_agent, "vdn"), T([0.0]), gamma=0.5)
    assert target.shape == (1, 1, 1)
    assert target.item() == pytest.approx(5.5)
    # independent: each agent gets r + gamma * own value
    ind = td_target(T([1.0]), mix(next_per_agent, "independent"), T([0.0]), gamma=0.5)
    assert ind.flatten().tolist() == pytest.approx([2.0, 2.5, 3.0])
    # a terminal transition does not bootstrap
    assert td_target(T([1.0]), mix(next_per_agent, "vdn"), T([1.0]), gamma=0.5).item() == pytest.approx(1.0)


def test_next_action_is_argmax_of_target_mean_over_quantiles() -> None:
    # action 0: quantiles (-10, 10) mean 0; action 1: (1, 1) mean 1 -> action 1, although action 0 has the top quantile
    target_next = T([[[[-10.0, 10.0], [1.0, 1.0]]]])  # [B=1, I=1, A=2, N=2]
    assert greedy_next_values(target_next).tolist() == [[[1.0, 1.0]]]


def test_greedy_action_is_argmax_of_cvar_estimate() -> None:
    # With xi-scaled quantiles the mean of the N values is the CVaR estimate (eq. (19)).
    values = T([[[[-5.0, 9.0, 9.0], [0.0, 1.0, 2.0], [-1.0, 0.5, 4.0]]]])  # [1, 1, A=3, N=3]
    cvar = cvar_from_quantiles(values)  # means: 13/3, 1, 3.5/3
    assert greedy_actions(values).item() == 0 == int(cvar.argmax())
    risky = T([[[[-30.0, 9.0, 9.0], [0.0, 1.0, 2.0]]]])  # means -4 vs 1: the safer action wins
    assert greedy_actions(risky).item() == 1
    # the max over actions of the best quantile would pick action 0: not what the policy does
    assert int(risky[0, 0].max(dim=-1).values.argmax()) == 0


def test_empirical_cvar_rounding() -> None:
    returns = np.arange(1, 101, dtype=float)
    assert tail_count(100, 0.15) == 15
    assert tail_count(10, 0.15) == 2  # ceil(1.5)
    assert tail_count(3, 0.15) == 1
    assert empirical_cvar(returns, 0.15) == pytest.approx(8.0)  # mean of 1..15
    assert empirical_cvar(np.array([5.0, -1.0]), 1.0) == pytest.approx(2.0)


def test_squared_td_and_action_values_shapes() -> None:
    values = torch.arange(2 * 2 * 3, dtype=torch.float32).view(2, 2, 3, 1)
    chosen = action_values(values, T([[0, 2], [1, 1]]))
    assert chosen.shape == (2, 2, 1)
    assert chosen.flatten().tolist() == [0.0, 5.0, 7.0, 10.0]
    assert squared_td_loss(T([[1.0]]), T([[3.0]])).item() == 4.0
    with pytest.raises(AssertionError):
        action_values(values, T([[0, 1, 2]]))


def _manual_loss(values, target_next, actions, rewards, dones, taus, gamma, mixing, alpha):  # type: ignore[no-untyped-def]
    """The objective written out with loops over agents and quantile pairs (numpy float64)."""
    v, tn = values.double().numpy(), target_next.double().numpy()
    b, i, _a, n = v.shape
    chosen = np.stack([[v[k, ag, actions[k, ag], :] for ag in range(i)] for k in range(b)])  # [B, I, N]
    nxt = np.stack([[tn[k, ag, tn[k, ag].mean(-1).argmax(), :] for ag in range(i)] for k in range(b)])
    if mixing == "vdn":
        chosen, nxt = chosen.sum(1, keepdims=True), nxt.sum(1, keepdims=True)
    target = rewards.numpy()[:, None, None] + gamma * (1 - dones.numpy())[:, None, None] * nxt
    td = 0.0
    for k in range(b):
        for m in range(chosen.shape[1]):
            if n == 1:
                td += (target[k, m, 0] - chosen[k, m, 0]) ** 2
            else:
                for j in range(n):
                    for jp in range(n):
                        u = target[k, m, jp] - chosen[k, m, j]
                        h = 0.5 * u * u if abs(u) <= 1 else abs(u) - 0.5
                        td += abs(float(taus[j]) - (u < 0)) * h / n**2
    td /= b
    cql = 0.0
    for k in range(b):
        for ag in range(i):
            for j in range(n):
                q = v[k, ag, :, j]
                cql += (np.log(np.exp(q - q.max()).sum()) + q.max() - q[actions[k, ag]]) / n
    cql /= b
    return 0.5 * td + alpha * cql, td, cql


@pytest.mark.parametrize("n_quantiles", [1, 4])
@pytest.mark.parametrize("mixing", ["independent", "vdn"])
def test_offline_loss_matches_hand_written_objective(n_quantiles: int, mixing: str) -> None:
    gen = torch.Generator().manual_seed(1)
    b, i, a = 6, 3, 5
    values = torch.randn(b, i, a, n_quantiles, generator=gen)
    target_next = torch.randn(b, i, a, n_quantiles, generator=gen)
    actions = torch.randint(0, a, (b, i), generator=gen)
    rewards = torch.randn(b, generator=gen)
    dones = T([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    taus = quantile_midpoints(n_quantiles, 0.15 if n_quantiles > 1 else 1.0)
    terms = offline_loss(
        values, target_next, actions, rewards, dones, taus=taus, gamma=0.9, mixing=mixing, cql_alpha=0.7  # type: ignore[arg-type]
    )
    total, td, cql = _manual_loss(values, target_next, actions, rewards, dones, taus, 0.9, mixing, 0.7)
    assert terms.td.item() == pytest.approx(td, rel=1e-5)
    assert terms.cql.item() == pytest.approx(cql, rel=1e-5)
    assert terms.total.item() == pytest.approx(total, rel=1e-5)


def test_offline_loss_asserts_shapes() -> None:
    values = torch.zeros(4, 2, 3, 2)
    with pytest.raises(AssertionError):
        offline_loss(
            values, torch.zeros(4, 2, 3, 1), torch.zeros(4, 2, dtype=torch.int64), torch.zeros(4), torch.zeros(4),
            taus=quantile_midpoints(2), gamma=0.9, mixing="vdn", cql_alpha=1.0,
        )
    with pytest.raises(AssertionError):
        offline_loss(
            values, torch.zeros(4, 2, 3, 2), torch.zeros(4, 2, dtype=torch.int64), torch.zeros(4), torch.zeros(4),
            taus=quantile_midpoints(3), gamma=0.9, mixing="vdn", cql_alpha=1.0,
        )


def test_penalty_is_skipped_only_when_asked_and_alpha_is_zero() -> None:
    """alpha = 0 still reports the penalty by default; report_penalty=False gives 0 and the same total."""
    torch.manual_seed(0)
    values = torch.randn(4, 2, 3, 1, requires_grad=True)
    target = torch.randn(4, 2, 3, 1)
    actions = torch.tensor([[0, 1], [2, 0], [1, 1], [0, 2]])
    rewards, dones = torch.randn(4), torch.zeros(4)
    kw = {"taus": torch.tensor([0.5]), "gamma": 0.9, "mixing": "independent"}
    full = offline_loss(values, target, actions, rewards, dones, cql_alpha=0.0, **kw)  # type: ignore[arg-type]
    skip = offline_loss(values, target, actions, rewards, dones, cql_alpha=0.0, report_penalty=False, **kw)  # type: ignore[arg-type]
    want = conservative_penalty(values, actions).sum(dim=1).mean()
    assert torch.allclose(full.cql, want) and float(want.detach()) > 0
    assert float(skip.cql) == 0.0 and torch.equal(skip.total, full.total)
    with_alpha = offline_loss(values, target, actions, rewards, dones, cql_alpha=1.0, report_penalty=False, **kw)  # type: ignore[arg-type]
    assert torch.allclose(with_alpha.cql, want)  # alpha > 0: the penalty is part of the loss
