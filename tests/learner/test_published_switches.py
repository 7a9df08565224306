"""The published-code ablation switches of the offline learner against hand calculations.

``quantile_loss="published-code"`` (target-indexed weights, the code's sums), ``central_reward``
(``r``, ``I r`` or ``r / 2`` in the VDN target) and ``optimizer_reset_per_batch`` (a fresh Adam for
every mini-batch) reproduce defects of the authors' code (docs/algorithms.md); they are never on
by default, and with their defaults the loss is the one of ``offline_loss`` without them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from riskmarl.algos import ALGORITHMS, LearnerConfig, learner_config
from riskmarl.cli import main
from riskmarl.data import OfflineDataset
from riskmarl.envs import EnvConfig
from riskmarl.errors import ConfigError
from riskmarl.io import read_metrics_csv
from riskmarl.learner import OfflineLearner, Transitions, transitions_from
from riskmarl.losses import conservative_penalty, offline_loss, quantile_huber_loss, td_target
from riskmarl.optim import clip_grad_norm_per_agent_, make_adam
from riskmarl.policy import load_policy
from riskmarl.risk import quantile_midpoints
from riskmarl.training import TrainConfig, _normalised, train, train_config

T = torch.tensor
SWITCHES = ("quantile_loss", "central_reward", "optimizer_reset_per_batch")
SMALL = (16, 16)


# ---------------------------------------------------------------------------------- quantile loss
def test_published_quantile_loss_by_hand() -> None:
    # N = 2, tau = (1/4, 3/4); predicted quantiles (0, 1), target atoms (0.5, 0.5): every huber is 0.125.
    taus = quantile_midpoints(2)
    pred, target = T([[0.0, 1.0]]), T([[0.5, 0.5]])
    # j = 0: u = +0.5, weights |tau_j' - 0| = 0.25, 0.75; j = 1: u = -0.5, weights |tau_j' - 1| = 0.75, 0.25
    # sum over the 4 pairs = 0.125 * 2 = 0.25, divided by N = 2 (the paper divides by N^2 and weights by tau_j)
    assert quantile_huber_loss(pred, target, taus, variant="published-code").item() == pytest.approx(0.125)
    assert quantile_huber_loss(pred, target, taus).item() == pytest.approx(0.03125)


def test_published_quantile_loss_gives_every_predicted_quantile_the_same_gradient_by_hand() -> None:
    taus = quantile_midpoints(2)
    target = T([[2.0, 2.0]])
    grads = {}
    for variant in ("paper", "published-code"):
        pred = T([[0.0, 0.0]], requires_grad=True)
        loss = quantile_huber_loss(pred, target, taus, variant=variant)  # type: ignore[arg-type]
        loss.backward()
        assert pred.grad is not None
        grads[variant] = pred.grad
    # u = 2 everywhere, huber 1.5, slope 1. Published: loss = 1.5 (0.25 + 0.75) 2 / 2 = 1.5 and
    # d/dpred_j = -(1/2) (tau_1 + tau_2) = -0.5 for both j; the paper: -(1/4) 2 tau_j = -0.125, -0.375.
    assert quantile_huber_loss(T([[0.0, 0.0]]), target, taus, variant="published-code").item() == pytest.approx(1.5)
    assert torch.allclose(grads["published-code"], T([[-0.5, -0.5]]))
    assert torch.allclose(grads["paper"], T([[-0.125, -0.375]]))


def _values_with_equal_data_quantiles(mixing: str) -> tuple[torch.Tensor, ...]:
    """One transition, I = 2, A = 3, N = 4; the data action's 4 quantiles of each agent are equal."""
    gen = torch.Generator().manual_seed(5)
    values = torch.randn(1, 2, 3, 4, generator=gen)
    actions = T([[1, 2]])
    values[0, 0, 1, :] = 0.3
    values[0, 1, 2, :] = -0.7
    target_next = torch.randn(1, 2, 3, 4, generator=gen) * 2
    return values, target_next, actions, T([0.4]), T([0.0])


@pytest.mark.parametrize("mixing", ["independent", "vdn"])
def test_under_published_code_every_predicted_quantile_receives_the_same_td_gradient(mixing: str) -> None:
    taus = quantile_midpoints(4)
    grads = {}
    for variant in ("paper", "published-code"):
        values, target_next, actions, rewards, dones = _values_with_equal_data_quantiles(mixing)
        values.requires_grad_(True)
        terms = offline_loss(
            values, target_next, actions, rewards, dones, taus=taus, gamma=0.9, mixing=mixing,  # type: ignore[arg-type]
            cql_alpha=0.0, quantile_loss=variant,  # type: ignore[arg-type]
        )
        terms.total.backward()  # alpha = 0: the TD term alone
        assert values.grad is not None
        grads[variant] = torch.stack([values.grad[0, 0, 1], values.grad[0, 1, 2]])  # [I, N] data actions
    published, paper = grads["published-code"], grads["paper"]
    assert published.abs().min() > 0
    assert torch.allclose(published, published[:, :1].expand_as(published), rtol=0, atol=1e-7)
    # the paper's weights tau_j differ per quantile: so do the gradients
    assert (paper.max(dim=1).values - paper.min(dim=1).values).min() > 1e-3


def test_published_code_loss_is_blind_to_which_quantile_is_which() -> None:
    """The published loss is sum_j f(pred_j) with the same f for every j: permuting the quantiles of
    the prediction leaves it unchanged (the paper's loss changes)."""
    gen = torch.Generator().manual_seed(2)
    values = torch.randn(5, 2, 3, 4, generator=gen)
    target_next = torch.randn(5, 2, 3, 4, generator=gen)
    actions, rewards, dones = torch.randint(0, 3, (5, 2), generator=gen), torch.randn(5, generator=gen), torch.zeros(5)
    kw: dict[str, Any] = {"taus": quantile_midpoints(4, 0.15), "gamma": 0.9, "mixing": "vdn", "cql_alpha": 0.0}
    flipped = values.flip(-1)
    for variant, blind in (("published-code", True), ("paper", False)):
        a = offline_loss(values, target_next, actions, rewards, dones, quantile_loss=variant, **kw).td
        b = offline_loss(flipped, target_next, actions, rewards, dones, quantile_loss=variant, **kw).td
        assert bool(torch.isclose(a, b, rtol=1e-6)) is blind


def _published_reference(values, target_next, actions, rewards, dones, taus, gamma, mixing, alpha):  # type: ignore[no-untyped-def]
    """The published code's objective with loops (numpy float64): weights |tau_j' - 1{u < 0}|, the
    pairs summed and divided by N, the penalty summed over the quantiles."""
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
            for j in range(n):
                for jp in range(n):
                    u = target[k, m, jp] - chosen[k, m, j]
                    h = 0.5 * u * u if abs(u) <= 1 else abs(u) - 0.5
                    td += abs(float(taus[jp]) - (u < 0)) * h / n
    td /= b
    cql = 0.0
    for k in range(b):
        for ag in range(i):
            for j in range(n):
                q = v[k, ag, :, j]
                cql += np.log(np.exp(q - q.max()).sum()) + q.max() - q[actions[k, ag]]
    cql /= b
    return 0.5 * td + alpha * cql, td, cql


@pytest.mark.parametrize("mixing", ["independent", "vdn"])
def test_published_code_objective_matches_the_loop_reference_and_scales_the_penalty_by_n(mixing: str) -> None:
    gen = torch.Generator().manual_seed(1)
    b, i, a, n = 6, 3, 5, 4
    values = torch.randn(b, i, a, n, generator=gen)
    target_next = torch.randn(b, i, a, n, generator=gen)
    actions = torch.randint(0, a, (b, i), generator=gen)
    rewards = torch.randn(b, generator=gen)
    dones = T([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    taus = quantile_midpoints(n, 0.15)
    kw: dict[str, Any] = {"taus": taus, "gamma": 0.9, "mixing": mixing, "cql_alpha": 0.7}
    terms = offline_loss(values, target_next, actions, rewards, dones, quantile_loss="published-code", **kw)
    total, td, cql = _published_reference(values, target_next, actions, rewards, dones, taus, 0.9, mixing, 0.7)
    assert terms.td.item() == pytest.approx(td, rel=1e-5)
    assert terms.cql.item() == pytest.approx(cql, rel=1e-5)
    assert terms.total.item() == pytest.approx(total, rel=1e-5)
    paper = offline_loss(values, target_next, actions, rewards, dones, **kw)
    assert terms.cql.item() == pytest.approx(n * paper.cql.item(), rel=1e-6)
    assert torch.allclose(conservative_penalty(values, actions, "sum"), n * conservative_penalty(values, actions))


# ---------------------------------------------------------------------------------- central reward
def test_td_target_reward_scale_by_hand() -> None:
    rewards, next_values, dones = T([2.0, -1.0]), T([[[1.0]], [[4.0]]]), T([0.0, 1.0])
    # r + gamma (1 - done) next with gamma 0.5: (2 + 0.5, -1); c = 3: (6 + 0.5, -3); c = 1/2: (1 + 0.5, -0.5)
    assert td_target(rewards, next_values, dones, 0.5).flatten().tolist() == [2.5, -1.0]
    assert td_target(rewards, next_values, dones, 0.5, reward_scale=3.0).flatten().tolist() == [6.5, -3.0]
    assert td_target(rewards, next_values, dones, 0.5, reward_scale=0.5).flatten().tolist() == [1.5, -0.5]


@pytest.mark.parametrize(("central_reward", "factor"), [("once", 1.0), ("per-agent", 3.0), ("halved", 0.5)])
def test_central_reward_in_the_vdn_target_by_hand(central_reward: str, factor: float) -> None:
    # I = 3 agents whose values are all 0, a terminal transition with r = 2: the target is c r and
    # the squared TD error (c r - 0)^2: once 4, per-agent (3 * 2)^2 = 36, halved (2 / 2)^2 = 1.
    values, target_next = torch.zeros(1, 3, 2, 1), torch.zeros(1, 3, 2, 1)
    actions, rewards, dones = torch.zeros(1, 3, dtype=torch.int64), T([2.0]), T([1.0])
    terms = offline_loss(
        values, target_next, actions, rewards, dones, taus=T([0.5]), gamma=0.9, mixing="vdn", cql_alpha=0.0,
        central_reward=central_reward,  # type: ignore[arg-type]
    )
    assert terms.td.item() == pytest.approx((factor * 2.0) ** 2)
    # with quantiles the whole target distribution shifts by c r: N = 2 atoms at c r + gamma (1 + 1 + 1)
    values, target_next = torch.zeros(1, 3, 2, 2), torch.ones(1, 3, 2, 2)
    quantile = offline_loss(
        values, target_next, actions, rewards, T([0.0]), taus=quantile_midpoints(2), gamma=0.5, mixing="vdn",
        cql_alpha=0.0, central_reward=central_reward,  # type: ignore[arg-type]
    )
    u = factor * 2.0 + 0.5 * 3.0  # every pair: u > 1, huber u - 1/2, weights tau_j: (0.25 + 0.75) * 2 / 4
    assert quantile.td.item() == pytest.approx((u - 0.5) * 0.5)


def _random_batch(n: int, state_dim: int, n_agents: int, n_actions: int, seed: int) -> Transitions:
    gen = torch.Generator().manual_seed(seed)
    return Transitions(
        torch.randn(n, state_dim, generator=gen),
        torch.randint(0, n_actions, (n, n_agents), generator=gen),
        torch.randn(n, generator=gen) * 3,
        torch.randn(n, state_dim, generator=gen),
        (torch.rand(n, generator=gen) < 0.3).float(),
    )


@pytest.mark.parametrize("n_quantiles", [1, 4])
def test_the_learner_scales_the_reward_by_the_number_of_agents_or_a_half(n_quantiles: int) -> None:
    """``per-agent`` with I = 3 on rewards r is ``once`` on rewards 3 r; ``halved`` is ``once`` on r / 2."""
    base = LearnerConfig(n_quantiles=n_quantiles, mixing="vdn", hidden=(8,))
    batch = _random_batch(16, 4, 3, 5, seed=3)

    def td(config: LearnerConfig, rewards: torch.Tensor) -> torch.Tensor:
        learner = OfflineLearner(config, n_agents=3, state_dim=4, n_actions=5, seed=0)
        b = Transitions(batch.observations, batch.actions, rewards, batch.next_observations, batch.dones)
        with torch.no_grad():
            return learner.loss(b).td

    once = td(base, batch.rewards)
    assert torch.allclose(td(base.replace(central_reward="per-agent"), batch.rewards), td(base, 3 * batch.rewards))
    assert torch.allclose(td(base.replace(central_reward="halved"), batch.rewards), td(base, batch.rewards / 2))
    assert not torch.allclose(td(base.replace(central_reward="per-agent"), batch.rewards), once)


# ---------------------------------------------------------------------------------- optimiser reset
def _two_batches(data: OfflineDataset) -> tuple[Transitions, Transitions]:
    trans = transitions_from(data)
    return trans.batch(torch.arange(0, 64)), trans.batch(torch.arange(64, 128))


def _params(learner: OfflineLearner) -> list[torch.Tensor]:
    return [p.detach().clone() for p in learner.params]


def test_optimizer_reset_makes_every_step_the_first_step_of_a_fresh_adam(
    tiny_env: EnvConfig, tiny_dataset: OfflineDataset
) -> None:
    first, second = _two_batches(tiny_dataset)
    cfg = learner_config("ma-ccqr", hidden=SMALL)
    reset = OfflineLearner.for_env(cfg.replace(optimizer_reset_per_batch=True), tiny_env, seed=0)
    fresh = OfflineLearner.for_env(cfg, tiny_env, seed=0)  # its Adam is rebuilt by hand before step 2
    kept = OfflineLearner.for_env(cfg, tiny_env, seed=0)  # one Adam for both steps
    for learner in (reset, fresh, kept):
        learner.update(first)
    assert all(torch.equal(a, b) for a, b in zip(_params(reset), _params(kept), strict=True))
    fresh.optimizer = make_adam(fresh.params, cfg.lr)
    for learner in (reset, fresh, kept):
        learner.update(second)
    assert all(torch.equal(a, b) for a, b in zip(_params(reset), _params(fresh), strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(_params(reset), _params(kept), strict=True))
    assert reset.updates == 2


@pytest.mark.parametrize("reset", [True, False])
def test_the_second_step_with_a_reset_is_lr_g_over_abs_g_plus_eps(
    reset: bool, tiny_env: EnvConfig, tiny_dataset: OfflineDataset
) -> None:
    """Adam's first step is lr * m_hat / (sqrt(v_hat) + eps) = lr * g / (|g| + eps) per weight, g the
    clipped gradient; with the reset the second step is that as well (without it, it is not)."""
    first, second = _two_batches(tiny_dataset)
    lr, eps = 1e-2, 1e-8  # a large lr: float32 rounding of the parameters is far below the step
    cfg = learner_config("ma-ccqr", hidden=SMALL, lr=lr, grad_clip=0.5, optimizer_reset_per_batch=reset)
    learner = OfflineLearner.for_env(cfg, tiny_env, seed=1)
    learner.update(first)
    learner.optimizer.zero_grad(set_to_none=True)
    learner.loss(second).total.backward()  # the gradient the second update will compute (deterministic)
    clip_grad_norm_per_agent_(learner.params, cfg.grad_clip)
    grads = [p.grad.detach().clone() for p in learner.params]  # type: ignore[union-attr]
    before = _params(learner)
    learner.update(second)
    errors = [
        ((new - old) - (-lr * g / (g.abs() + eps))).abs().max().item()
        for new, old, g in zip(_params(learner), before, grads, strict=True)
    ]
    if reset:
        assert max(errors) < 1e-6
    else:
        assert max(errors) > 1e-3


# ---------------------------------------------------------------------------------- refusals, defaults
@pytest.mark.parametrize(
    ("overrides", "field", "why"),
    [
        ({"quantile_loss": "published-code"}, "quantile_loss", "n_quantiles 1"),
        ({"quantile_loss": "published-code", "n_quantiles": 8, "quantile_head": "implicit"}, "quantile_loss",
         "quantile_head implicit"),
        ({"quantile_loss": "code", "n_quantiles": 8}, "quantile_loss", "allowed: paper, published-code"),
        ({"central_reward": "per-agent"}, "central_reward", "needs mixing vdn, found mixing independent"),
        ({"central_reward": "halved", "n_quantiles": 8}, "central_reward", "needs mixing vdn"),
        ({"central_reward": "twice", "mixing": "vdn"}, "central_reward", "allowed: once, per-agent, halved"),
        ({"optimizer_reset_per_batch": 1}, "optimizer_reset_per_batch", "not a boolean"),
        ({"optimizer_reset_per_batch": "yes"}, "optimizer_reset_per_batch", "not a boolean"),
    ],
)
def test_refusals_name_the_field_the_value_and_what_is_allowed(
    overrides: dict[str, object], field: str, why: str
) -> None:
    with pytest.raises(ConfigError, match=f"^{field}: ") as info:
        LearnerConfig(**overrides)  # type: ignore[arg-type]
    assert why in str(info.value) and "allowed" in str(info.value) and "\n" not in str(info.value)


def test_presets_refuse_the_switches_where_they_mean_nothing() -> None:
    with pytest.raises(ConfigError, match=r"^quantile_loss: 'published-code' needs the fixed head"):
        learner_config("ma-ccqr-iqn", quantile_loss="published-code")
    with pytest.raises(ConfigError, match=r"^central_reward: 'per-agent' needs mixing vdn"):
        learner_config("ma-ciqr", central_reward="per-agent")
    assert learner_config("ma-ccqr-cvar", quantile_loss="published-code", central_reward="per-agent").mixing == "vdn"
    assert learner_config("ma-ccqr-iqn", central_reward="halved").central_reward == "halved"


def test_offline_loss_refuses_what_the_config_refuses() -> None:
    z = torch.zeros(2, 2, 3, 1)
    actions, r = torch.zeros(2, 2, dtype=torch.int64), torch.zeros(2)
    kw: dict[str, Any] = {"taus": T([0.5]), "gamma": 0.9, "cql_alpha": 0.0}
    with pytest.raises(ValueError, match=r"^central_reward: 'per-agent' needs mixing 'vdn'"):
        offline_loss(z, z, actions, r, r, mixing="independent", central_reward="per-agent", **kw)
    with pytest.raises(ValueError, match=r"^quantile_loss: 'published-code' needs quantiles"):
        offline_loss(z, z, actions, r, r, mixing="vdn", quantile_loss="published-code", **kw)
    with pytest.raises(ValueError, match=r"^quantile_loss: 'published-code' needs fixed fractions"):
        quantile_huber_loss(torch.zeros(2, 3), torch.zeros(2, 4), T([[0.2, 0.5, 0.8]]), variant="published-code")


def test_no_preset_turns_a_switch_on() -> None:
    for name, c in [("LearnerConfig()", LearnerConfig()), *((n, a.config) for n, a in ALGORITHMS.items())]:
        assert (c.quantile_loss, c.central_reward, c.optimizer_reset_per_batch) == ("paper", "once", False), name


@pytest.mark.parametrize("n_quantiles", [1, 4])
@pytest.mark.parametrize("mixing", ["independent", "vdn"])
def test_the_defaults_leave_the_loss_unchanged(n_quantiles: int, mixing: str) -> None:
    gen = torch.Generator().manual_seed(7)
    values = torch.randn(6, 3, 5, n_quantiles, generator=gen)
    target_next = torch.randn(6, 3, 5, n_quantiles, generator=gen)
    actions = torch.randint(0, 5, (6, 3), generator=gen)
    rewards, dones = torch.randn(6, generator=gen), T([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    kw: dict[str, Any] = {"taus": quantile_midpoints(n_quantiles), "gamma": 0.9, "mixing": mixing, "cql_alpha": 0.5}
    grads = []
    terms = []
    for extra in ({}, {"quantile_loss": "paper", "central_reward": "once"}):
        v = values.clone().requires_grad_(True)
        t = offline_loss(v, target_next, actions, rewards, dones, **kw, **extra)
        t.total.backward()
        grads.append(v.grad)
        terms.append(t)
    assert torch.equal(terms[0].total, terms[1].total) and torch.equal(terms[0].td, terms[1].td)
    assert torch.equal(terms[0].cql, terms[1].cql) and torch.equal(grads[0], grads[1])  # type: ignore[arg-type]


def test_the_default_learner_loss_is_offline_loss_without_the_switches(
    tiny_env: EnvConfig, tiny_dataset: OfflineDataset
) -> None:
    learner = OfflineLearner.for_env(learner_config("ma-ccqr", hidden=SMALL), tiny_env, seed=0)
    batch, _ = _two_batches(tiny_dataset)
    cfg = learner.config
    with torch.no_grad():
        got = learner.loss(batch)
        want = offline_loss(
            learner.net(batch.observations), learner.target(batch.next_observations), batch.actions, batch.rewards,
            batch.dones, taus=learner.taus, gamma=cfg.gamma, mixing=cfg.mixing, cql_alpha=cfg.cql_alpha,
            huber_kappa=cfg.huber_kappa,
        )
    assert torch.equal(got.total, want.total) and torch.equal(got.td, want.td) and torch.equal(got.cql, want.cql)


# ---------------------------------------------------------------------------------- runs, resume, CLI
def _config(epochs: int, **switches: Any) -> TrainConfig:
    return train_config(
        "ma-ccqr", "memory.h5", epochs=epochs, tensorboard=False, eval_episodes=4, hidden=SMALL, batch_size=64,
        **switches,
    )


def _rows(run: Path) -> list[dict[str, float]]:
    timings = ("train_s", "eval_s")
    return [{k: v for k, v in r.items() if k not in timings} for r in read_metrics_csv(run / "metrics.csv")]


def test_a_run_with_every_switch_on_resumes_exactly(tmp_path: Path, tiny_dataset: OfflineDataset) -> None:
    on = {"quantile_loss": "published-code", "central_reward": "per-agent", "optimizer_reset_per_batch": True}
    train(_config(2, **on), tmp_path / "full", dataset=tiny_dataset, progress=False)
    train(_config(1, **on), tmp_path / "cut", dataset=tiny_dataset, progress=False)
    stored = json.loads((tmp_path / "cut" / "config.json").read_text())["train"]["learner"]
    assert {k: stored[k] for k in SWITCHES} == on
    train(_config(2, **on), tmp_path / "cut", resume=True, dataset=tiny_dataset, progress=False)
    assert _rows(tmp_path / "cut") == _rows(tmp_path / "full")
    a = load_policy(tmp_path / "full" / "policy.pt").net.state_dict()
    b = load_policy(tmp_path / "cut" / "policy.pt").net.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_run_stored_before_the_switches_existed_resumes(tmp_path: Path, tiny_dataset: OfflineDataset) -> None:
    cfg = _config(2)
    stripped = cfg.to_dict()
    for key in SWITCHES:
        del stripped["learner"][key]
    assert _normalised("train", stripped) == cfg.to_dict()
    train(cfg, tmp_path / "full", dataset=tiny_dataset, progress=False)
    run = tmp_path / "old"
    train(_config(1), run, dataset=tiny_dataset, progress=False)
    info = json.loads((run / "config.json").read_text())
    last = run / "checkpoints" / "last.pt"
    blob = torch.load(last, weights_only=True)
    for key in SWITCHES:
        del info["train"]["learner"][key]
        del blob["config"]["learner"][key]
    (run / "config.json").write_text(json.dumps(info))
    torch.save(blob, last)
    train(cfg, run, resume=True, dataset=tiny_dataset, progress=False)
    assert _rows(run) == _rows(tmp_path / "full")


def test_the_switches_are_train_flags(
    tiny_dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    common = ["train", "--dataset", str(tiny_dataset_file), "--out", str(run), "--no-progress"]
    flags = ["--epochs", "1", "--eval-episodes", "2", "--hidden", "[8]", "--no-tensorboard"]
    switches = ["--central-reward", "halved", "--optimizer-reset-per-batch"]
    assert main([*common, "--algo", "ma-ccql", *flags, *switches]) == 0
    learner = json.loads((run / "config.json").read_text())["train"]["learner"]
    assert (learner["quantile_loss"], learner["central_reward"], learner["optimizer_reset_per_batch"]) == (
        "paper", "halved", True,
    )
    capsys.readouterr()
    assert main([*common, "--algo", "ma-ciql", "--quantile-loss", "published-code"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("riskmarl: error: quantile_loss: 'published-code' needs") and err.count("\n") == 1
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--quantile-loss {paper,published-code}" in help_text
    assert "--central-reward {once,per-agent,halved}" in help_text
    assert "--optimizer-reset-per-batch" in help_text and help_text.count("ABLATION") == 3
