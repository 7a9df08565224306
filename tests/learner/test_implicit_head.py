"""The implicit quantile head (IQN): shapes, shared fractions, the loss, acting, refusals, files."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from riskmarl.algos import ALGORITHMS, PAPER_ALGORITHMS, LearnerConfig, learner_config
from riskmarl.data import OfflineDataset
from riskmarl.envs import EnvConfig
from riskmarl.errors import ConfigError
from riskmarl.learner import OfflineLearner, transitions_from
from riskmarl.losses import conservative_penalty, mix, offline_loss, quantile_huber_loss
from riskmarl.nets import AgentMLP, ImplicitQuantileMLP, NetSpec
from riskmarl.policy import GreedyActor, QPolicy, load_policy, save_policy
from riskmarl.risk import quantile_midpoints

SPEC = NetSpec(n_agents=2, in_dim=6, n_actions=3, n_quantiles=4, hidden=(16, 8), head="implicit", embedding_dim=5)


def implicit_net(seed: int = 0, spec: NetSpec = SPEC) -> ImplicitQuantileMLP:
    torch.manual_seed(seed)
    return ImplicitQuantileMLP(spec)


def test_shapes_and_batch_shared_fractions_match_per_transition_ones() -> None:
    net = implicit_net()
    obs = torch.randn(5, 6)
    taus = torch.rand(5, 7)
    assert net(obs, taus).shape == (5, 2, 3, 7)
    shared = torch.rand(1, 4)
    per_row = net(obs, shared.expand(5, 4))
    assert torch.allclose(net(obs, shared), per_row, atol=1e-6)  # the fixed-head fast path is the same function


def test_agents_share_the_fractions() -> None:
    """Agent 1 a copy of agent 0: the same fractions give the same values (so VDN sums at shared tau)."""
    net = implicit_net()
    with torch.no_grad():
        for p in net.parameters():
            p[1] = p[0]
    values = net(torch.randn(3, 6), torch.rand(3, 4))
    assert torch.equal(values[:, 0], values[:, 1])
    summed = mix(values[:, :, 0, :], "vdn")  # [B, 1, T]: the sum per fraction
    assert torch.allclose(summed[:, 0], 2 * values[:, 0, 0, :])


def test_cosine_embedding_by_hand() -> None:
    net = implicit_net()
    tau = torch.tensor([0.3])
    cos = torch.cos(torch.pi * 0.3 * torch.arange(5.0))
    expected = torch.relu(cos @ net.embed.weight[0] + net.embed.bias[0, 0])
    assert torch.allclose(net.embedding(tau)[0, 0], expected, atol=1e-6)


def test_folded_head_is_the_mean_over_the_acting_fractions() -> None:
    net = implicit_net()
    obs = torch.randn(9, 6)
    fractions = torch.tensor([0.05, 0.2, 0.7])
    explicit = net(obs, fractions.expand(9, 3)).mean(dim=-1)  # [B, I, A]
    assert torch.allclose(net.mean_values(obs, fractions), explicit, atol=1e-5)
    for risk in ("mean", "cvar:0.1", "wang:-0.75"):
        folded = GreedyActor(net, True, risk, 1.0, 8)
        exact = GreedyActor(net, False, risk, 1.0, 8)
        assert torch.allclose(folded.scores(obs), exact.scores(obs), atol=1e-5)
        assert np.array_equal(folded(obs.numpy()), exact(obs.numpy()))


def test_fixed_head_folds_any_measure_it_represents() -> None:
    torch.manual_seed(1)
    net = AgentMLP(NetSpec(n_agents=2, in_dim=6, n_actions=3, n_quantiles=8, hidden=(16,)))
    obs = torch.randn(50, 6)
    for risk in ("cvar:0.25", "wang:-0.75", "pow:-2"):
        folded, exact = GreedyActor(net, True, risk), GreedyActor(net, False, risk)
        assert torch.allclose(folded.scores(obs), exact.scores(obs), atol=1e-5)
        values = net(obs)
        w = torch.tensor([0.5, 0.5, 0, 0, 0, 0, 0, 0]) if risk == "cvar:0.25" else None
        if w is not None:
            assert torch.allclose(exact.scores(obs), (values * w).sum(-1), atol=1e-6)
    # the measures change the greedy actions somewhere on 50 random states
    acts = {r: GreedyActor(net, True, r)(obs.numpy()).tobytes() for r in ("mean", "cvar:0.25", "pow:3")}
    assert len(set(acts.values())) > 1


def test_implicit_loss_equals_the_fixed_loss_at_the_midpoints() -> None:
    """Sampled fractions that happen to be the midpoints give exactly the fixed-quantile loss."""
    torch.manual_seed(2)
    b, i, a, n = 6, 2, 3, 4
    values = torch.randn(b, i, a, n, requires_grad=True)
    target = torch.randn(b, i, a, n)
    actions = torch.randint(0, a, (b, i))
    rewards, dones = torch.randn(b), (torch.rand(b) < 0.3).float()
    mid = quantile_midpoints(n)
    kw = {"gamma": 0.9, "cql_alpha": 1.0}
    for mixing in ("independent", "vdn"):
        fixed = offline_loss(values, target, actions, rewards, dones, taus=mid, mixing=mixing, **kw)
        for taus in (mid.expand(b, n), mid.view(1, n)):
            sampled = offline_loss(
                values, target, actions, rewards, dones, taus=taus, mixing=mixing, distributional=True, **kw
            )
            assert torch.allclose(sampled.total, fixed.total, atol=1e-6)
            assert torch.allclose(sampled.cql, fixed.cql, atol=1e-6)
    # per-transition fractions: each row's loss is the fixed loss at that row's fractions
    pred, tgt = torch.randn(b, 1, n), torch.randn(b, 1, 3)
    taus = torch.rand(b, n)
    rows = torch.stack([quantile_huber_loss(pred[k], tgt[k], taus[k]) for k in range(b)])
    assert torch.allclose(quantile_huber_loss(pred, tgt, taus.unsqueeze(1)), rows, atol=1e-6)


def test_cql_penalty_per_sampled_fraction() -> None:
    values = torch.tensor([[[[0.0, 1.0], [math_log(3.0), 0.0]]]])  # [B=1, I=1, A=2, T=2]
    # fraction 0: lse(0, log 3) = log 4, data action 0 -> log 4 - 0; fraction 1: lse(1, 0) - 1
    expected = 0.5 * (float(np.log(4.0)) + float(np.log(np.e + 1.0)) - 1.0)
    assert float(conservative_penalty(values, torch.tensor([[0]]))) == pytest.approx(expected, rel=1e-6)


def math_log(x: float) -> float:
    return float(np.log(x))


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"quantile_head": "implicit", "risk_level": 0.5}, "^risk_level: .*implicit head"),
        ({"quantile_head": "iqn"}, "^quantile_head: "),
        ({"n_quantiles": 8, "risk_level": 0.15}, r"^risk: mean .*lowest 0.15"),
        ({"n_quantiles": 8, "risk_level": 0.15, "risk": "cvar:0.25"}, r"^risk: cvar:0.25 .*A <= 0.15"),
        ({"risk": "cvar:0.1"}, "expected-value Q-network"),
        ({"risk": "cvar:2"}, "^risk: "),
        ({"fraction_sampling": "episode"}, "^fraction_sampling: "),
        ({"n_acting_fractions": 0}, "^n_acting_fractions: "),
    ],
)
def test_learner_config_refusals(overrides: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        LearnerConfig(**overrides)  # type: ignore[arg-type]


def test_accepted_configs_and_old_dicts() -> None:
    assert LearnerConfig(n_quantiles=8, risk_level=0.15, risk="cvar:0.05").risk == "cvar:0.05"
    assert LearnerConfig(n_quantiles=8, risk="wang:-0.75").risk == "wang:-0.75"
    assert LearnerConfig(quantile_head="implicit", n_quantiles=8, risk="cvar:0.1").risk == "cvar:0.1"
    old = {k: v for k, v in ALGORITHMS["ma-ccqr-cvar"].config.to_dict().items() if k != "risk"}
    assert LearnerConfig.from_dict(old).risk == "cvar:0.15"  # a run written before the risk field


def test_paper_presets_act_on_their_own_rule() -> None:
    """The ten paper presets: fixed heads whose measure is the plain mean of their quantiles."""
    assert len(PAPER_ALGORITHMS) == 10 and "ma-ccqr-iqn" not in PAPER_ALGORITHMS
    for name in PAPER_ALGORITHMS:
        cfg = ALGORITHMS[name].config
        assert cfg.quantile_head == "fixed"
        assert cfg.risk == ("cvar:0.15" if cfg.risk_level < 1 else "mean")
        learner = OfflineLearner(cfg, 2, 6, 3)
        assert learner.next_weights is None  # the legacy greedy_actions path, bit for bit
    for name in ("ma-ciqr-iqn", "ma-ccqr-iqn"):
        cfg = ALGORITHMS[name].config
        assert (cfg.quantile_head, cfg.cql_alpha, cfg.risk) == ("implicit", 1.0, "mean")
    assert ALGORITHMS["ma-ccqr-iqn"].config.mixing == "vdn" and ALGORITHMS["ma-ciqr-iqn"].config.mixing == "independent"


def small_implicit(**overrides: object) -> LearnerConfig:
    base = {"hidden": (16, 16), "batch_size": 16, "n_quantiles": 4, "n_target_fractions": 3, "n_acting_fractions": 5}
    return learner_config("ma-ccqr-iqn", **{**base, **overrides})


@pytest.mark.parametrize("sampling", ["batch", "transition"])
def test_implicit_learner_trains_and_resumes_exactly(tiny_dataset: OfflineDataset, sampling: str) -> None:
    data = transitions_from(tiny_dataset)
    env = tiny_dataset.env_config
    cfg = small_implicit(fraction_sampling=sampling, risk="cvar:0.25")
    a = OfflineLearner.for_env(cfg, env, seed=3)
    rng_a = np.random.default_rng(0)
    first = a.train_epoch(data, rng_a)
    state = copy.deepcopy(a.state_dict())  # the optimiser's state is live until saved
    rng_state = rng_a.bit_generator.state
    second = a.train_epoch(data, rng_a)
    b = OfflineLearner.for_env(cfg, env, seed=99)
    b.load_state_dict(state)
    rng_b = np.random.default_rng(1)
    rng_b.bit_generator.state = rng_state
    assert b.train_epoch(data, rng_b) == second  # the sampled fractions resume with the checkpoint
    assert all(np.isfinite(v) for v in first.values())
    c = OfflineLearner.for_env(cfg, env, seed=3)
    assert c.train_epoch(data, np.random.default_rng(0)) == first  # seeded


def test_policy_files_keep_the_head_and_the_measure(tmp_path: Path, tiny_env: EnvConfig) -> None:
    spec = dataclasses.replace(SPEC, n_agents=tiny_env.n_uavs, in_dim=tiny_env.state_dim, n_actions=tiny_env.n_actions)
    net = implicit_net(0, spec)
    save_policy(tmp_path / "p.pt", net, tiny_env, 1.0, {"algo": "x"}, "cvar:0.1", 7)
    policy = load_policy(tmp_path / "p.pt")
    assert (policy.head, policy.risk, policy.n_acting_fractions) == ("implicit", "cvar:0.1", 7)
    obs = np.random.default_rng(0).normal(size=(20, tiny_env.state_dim)).astype(np.float32)
    assert np.array_equal(policy.act(obs), GreedyActor(net, True, "cvar:0.1", 1.0, 7)(obs))
    assert policy.with_risk("wang:-0.75").risk == "wang:-0.75"  # an implicit head takes any measure
    fixed = AgentMLP(
        NetSpec(tiny_env.n_uavs, tiny_env.state_dim, tiny_env.n_actions, n_quantiles=8, hidden=(8,))
    )
    tail = QPolicy(fixed, tiny_env, 0.15)
    assert tail.risk == "cvar:0.15"  # a xi-scaled head's own measure (eq. (19))
    assert tail.with_risk("cvar:0.05").risk == "cvar:0.05"
    with pytest.raises(ConfigError, match=r"^risk: cvar:0.5 .*lowest 0.15"):
        tail.with_risk("cvar:0.5")
    with pytest.raises(ConfigError, match="expected-value"):
        QPolicy(AgentMLP(NetSpec(tiny_env.n_uavs, tiny_env.state_dim, tiny_env.n_actions)), tiny_env).with_risk(
            "cvar:0.1"
        )
