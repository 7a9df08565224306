"""QMIX mixing (Rashid et al. 2018) per quantile: the mixer by hand, monotonicity, the learner, resume."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import torch

from riskmarl.algos import ALGORITHMS, PAPER_ALGORITHMS, LearnerConfig, learner_config
from riskmarl.cli import main
from riskmarl.data import OfflineDataset
from riskmarl.errors import ConfigError, DatasetError
from riskmarl.io import read_metrics_csv
from riskmarl.learner import OfflineLearner, Transitions, transitions_from
from riskmarl.losses import action_values, greedy_next_values, mix, offline_loss
from riskmarl.mixers import QMixer
from riskmarl.policy import load_policy
from riskmarl.risk import quantile_midpoints
from riskmarl.training import load_checkpoint, policy_from_checkpoint, train, train_config

T = torch.tensor


def hand_mixer() -> QMixer:
    """I = 2, S = 1, E = 1 with chosen weights (see test_mixer_by_hand)."""
    m = QMixer(n_agents=2, state_dim=1, embed_dim=1)
    with torch.no_grad():
        m.hyper_w1.weight.copy_(T([[-2.0], [3.0]]))  # W_1(s) = |(-2 s, 3 s)|
        m.hyper_w1.bias.zero_()
        m.hyper_b1.weight.copy_(T([[0.5]]))  # b_1(s) = 0.5 s - 1
        m.hyper_b1.bias.copy_(T([-1.0]))
        m.hyper_w2.weight.copy_(T([[-1.0]]))  # W_2(s) = |-s|
        m.hyper_w2.bias.zero_()
        m.value[0].weight.copy_(T([[1.0]]))  # V(s) = 2 relu(s) + 0.5
        m.value[0].bias.zero_()
        m.value[2].weight.copy_(T([[2.0]]))
        m.value[2].bias.copy_(T([0.5]))
    return m


def test_mixer_by_hand() -> None:
    m = hand_mixer()
    # s = 1: W_1 = (2, 3), b_1 = -0.5, W_2 = 1, V = 2.5
    q = T([[[1.0, 2.0], [-2.0, 1.0]]])  # [B=1, I=2, N=2]: quantile 0 = (1, -2), quantile 1 = (2, 1)
    out = m(q, T([[1.0]]))
    assert out.shape == (1, 1, 2)
    elu_branch = math.exp(2 * 1 + 3 * -2 - 0.5) - 1.0  # ELU(-4.5) = e^-4.5 - 1
    assert out[0, 0, 0].item() == pytest.approx(1.0 * elu_branch + 2.5)
    assert out[0, 0, 1].item() == pytest.approx(1.0 * (2 * 2 + 3 * 1 - 0.5) + 2.5)  # 9
    # s = -2: W_1 = (4, 6), b_1 = -2, W_2 = 2, V = 2 relu(-2) + 0.5 = 0.5
    out = m(T([[[1.0], [0.5]]]), T([[-2.0]]))
    assert out.item() == pytest.approx(2.0 * (4 * 1 + 6 * 0.5 - 2) + 0.5)


def test_ordered_quantiles_stay_ordered_and_the_mixer_is_monotone() -> None:
    torch.manual_seed(0)
    m = QMixer(n_agents=3, state_dim=5, embed_dim=8)
    q = torch.randn(64, 3, 6).sort(dim=-1).values.requires_grad_(True)  # each agent's quantiles ordered
    states = torch.randn(64, 5)
    out = m(q, states)  # [64, 1, 6]
    assert bool((out.diff(dim=-1) >= 0).all())
    grad = torch.autograd.grad(out.sum(), q)[0]
    assert bool((grad >= 0).all()) and bool((grad > 0).any())  # dQ_tot / dQ^i >= 0 (QMIX eq. (5))
    w1, _, w2, _ = m.weights(states)
    assert bool((w1 >= 0).all()) and bool((w2 >= 0).all())


def test_the_same_weights_for_every_quantile_index() -> None:
    torch.manual_seed(1)
    m = QMixer(n_agents=2, state_dim=3)
    q, states = torch.randn(10, 2, 4), torch.randn(10, 3)
    together = m(q, states)
    apart = torch.cat([m(q[:, :, j : j + 1], states) for j in range(4)], dim=-1)
    assert torch.allclose(together, apart, atol=1e-6)
    assert mix(q, "qmix", lambda v: m(v, states)).shape == (10, 1, 4)
    with pytest.raises(ValueError, match="needs a mixer"):
        mix(q, "qmix")


def test_offline_loss_with_qmix_by_hand() -> None:
    m = hand_mixer()
    values = T([[[[1.0], [0.0]], [[-2.0], [3.0]]]])  # [B=1, I=2, A=2, N=1]
    target_next = T([[[[0.0], [1.0]], [[2.0], [-1.0]]]])  # greedy next: agent 0 action 1 (1), agent 1 action 0 (2)
    actions, r, d = T([[0, 0]]), T([1.0]), T([0.0])
    s, s_next = T([[1.0]]), T([[-2.0]])
    terms = offline_loss(
        values, target_next, actions, r, d, taus=quantile_midpoints(1), gamma=0.5, mixing="qmix", cql_alpha=0.0,
        mixer=lambda q: m(q, s), target_mixer=lambda q: m(q, s_next),
    )
    pred = 1.0 * (math.exp(2 * 1 + 3 * -2 - 0.5) - 1.0) + 2.5  # Q_tot((1, -2), s = 1)
    target = 1.0 + 0.5 * (2.0 * (4 * 1 + 6 * 2 - 2) + 0.5)  # r + gamma Q_tot^-((1, 2), s' = -2)
    assert terms.td.item() == pytest.approx((target - pred) ** 2, rel=1e-6)
    assert greedy_next_values(target_next).view(-1).tolist() == [1.0, 2.0]
    assert action_values(values, actions).view(-1).tolist() == [1.0, -2.0]


def uav_batch(t: int, seed: int, s: int = 6, i: int = 2, a: int = 5) -> Transitions:
    g = torch.Generator().manual_seed(seed)
    return Transitions(
        torch.rand(t, s, generator=g), torch.randint(0, a, (t, i), generator=g), -torch.rand(t, generator=g),
        torch.rand(t, s, generator=g), (torch.rand(t, generator=g) < 0.1).float(),
    )


def small(name: str = "ma-qmix-cqr", **kw: Any) -> LearnerConfig:
    return learner_config(name, hidden=(16,), batch_size=16, mixer_embed_dim=4, **kw)


def test_the_mixer_is_trained_clipped_and_followed_by_its_target() -> None:
    learner = OfflineLearner(small(grad_clip=1e-3, target_tau=0.25), 2, 6, 5, seed=0)
    assert learner.mixer is not None and learner.target_mixer is not None
    optimised = {id(p) for group in learner.optimizer.param_groups for p in group["params"]}
    assert {id(p) for p in learner.mixer.parameters()} <= optimised
    assert not any(p.requires_grad for p in learner.target_mixer.parameters())
    before = [p.detach().clone() for p in learner.mixer.parameters()]
    target_before = [p.detach().clone() for p in learner.target_mixer.parameters()]
    learner.update(uav_batch(16, 0))
    after = [p.detach() for p in learner.mixer.parameters()]
    assert all(not torch.equal(x, y) for x, y in zip(before, after, strict=True))
    for old, new, tgt in zip(target_before, after, learner.target_mixer.parameters(), strict=True):
        assert torch.allclose(tgt, 0.75 * old + 0.25 * new, atol=1e-7)  # the soft update with target_tau
    # the gradients stay until the next step: the mixer's norm was clipped to grad_clip on its own,
    # each agent's network to grad_clip on its own
    mixer_norm = torch.sqrt(sum(p.grad.pow(2).sum() for p in learner.mixer.parameters() if p.grad is not None))
    assert mixer_norm.item() == pytest.approx(1e-3, rel=1e-3)
    per_agent = torch.sqrt(sum(p.grad.pow(2).flatten(1).sum(1) for p in learner.net.parameters() if p.grad is not None))
    assert per_agent.tolist() == pytest.approx([1e-3, 1e-3], rel=1e-3)


def test_uav_states_are_the_observations_and_per_agent_data_needs_states() -> None:
    a = OfflineLearner(small(), 2, 6, 5, seed=0)
    b = uav_batch(16, 1)
    with_states = Transitions(
        b.observations, b.actions, b.rewards, b.next_observations, b.dones, b.observations, b.next_observations
    )
    assert a.loss(b).total.item() == a.loss(with_states).total.item()
    other = Transitions(
        b.observations, b.actions, b.rewards, b.next_observations, b.dones, b.observations + 1, b.next_observations
    )
    assert a.loss(other).total.item() != a.loss(b).total.item()  # the mixer reads the states
    spec = SimpleNamespace(n_agents=2, obs_dim=3, state_dim=4, n_actions=5, has_action_masks=False)
    pz = OfflineLearner.for_spec(small(), spec, seed=0)
    assert pz.mixer is not None and pz.mixer.state_dim == 4
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(8, 2, 3, generator=g)
    bare = Transitions(obs, b.actions[:8], b.rewards[:8], obs, b.dones[:8])
    with pytest.raises(DatasetError, match=r"^states: mixing 'qmix' needs the global state"):
        pz.loss(bare)
    full = Transitions(obs, b.actions[:8], b.rewards[:8], obs, b.dones[:8], torch.randn(8, 4), torch.randn(8, 4))
    assert math.isfinite(pz.loss(full).total.item())


def test_config_and_presets() -> None:
    with pytest.raises(ConfigError, match=r"^central_reward: 'per-agent' needs mixing vdn.*allowed with qmix mixing"):
        LearnerConfig(mixing="qmix", central_reward="per-agent")
    with pytest.raises(ConfigError, match=r"^mixer_embed_dim: "):
        LearnerConfig(mixer_embed_dim=0)
    cql, cqr = ALGORITHMS["ma-qmix-cql"], ALGORITHMS["ma-qmix-cqr"]
    assert cql.config == ALGORITHMS["ma-ccql"].config.replace(mixing="qmix")
    assert cqr.config == ALGORITHMS["ma-ccqr"].config.replace(mixing="qmix")
    for a in (cql, cqr):
        assert "beyond the paper" in a.paper_name and "beyond the paper" in a.equations
        assert a.name not in PAPER_ALGORITHMS


def test_algos_command_lists_the_qmix_presets(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["algos"]) == 0
    table = capsys.readouterr().out
    assert "ma-qmix-cql" in table and "ma-qmix-cqr" in table and "qmix" in table
    assert main(["algos", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert listed["ma-qmix-cqr"]["config"]["mixing"] == "qmix"


def tiny_config(algo: str, epochs: int) -> Any:
    return train_config(
        algo, "memory.h5", epochs=epochs, tensorboard=False, eval_episodes=8, hidden=(32, 32), batch_size=64,
        mixer_embed_dim=8,
    )


@pytest.mark.parametrize("algo", ["ma-qmix-cqr"])
def test_a_resumed_qmix_run_equals_the_uninterrupted_one(
    tmp_path: Path, tiny_dataset: OfflineDataset, algo: str
) -> None:
    """The pattern of test_learner_train.py's resume test, with the mixer in the checkpoint."""
    drop = ("train_s", "eval_s")
    train(tiny_config(algo, 3), tmp_path / "full", dataset=tiny_dataset, progress=False)
    train(tiny_config(algo, 2), tmp_path / "cut", dataset=tiny_dataset, progress=False)
    csv = tmp_path / "cut" / "metrics.csv"
    csv.write_text("\n".join(csv.read_text().splitlines()[:2]) + "\n")  # killed before epoch 2's row
    (tmp_path / "cut" / "policy.pt").unlink()
    torch.manual_seed(999)
    train(tiny_config(algo, 3), tmp_path / "cut", resume=True, dataset=tiny_dataset, progress=False)
    full = [{k: v for k, v in r.items() if k not in drop} for r in read_metrics_csv(tmp_path / "full" / "metrics.csv")]
    cut = [{k: v for k, v in r.items() if k not in drop} for r in read_metrics_csv(csv)]
    assert cut == full
    blobs = [load_checkpoint(tmp_path / x / "checkpoints" / "last.pt")["learner"] for x in ("full", "cut")]
    for key in ("mixer", "target_mixer"):
        assert all(torch.equal(blobs[0][key][k], blobs[1][key][k]) for k in blobs[0][key])
    a = load_policy(tmp_path / "full" / "policy.pt").net.state_dict()
    b = load_policy(tmp_path / "cut" / "policy.pt").net.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert policy_from_checkpoint(tmp_path / "cut" / "checkpoints" / "best.pt").net.spec.n_agents == 2
    data = transitions_from(tiny_dataset)
    learner = OfflineLearner.for_env(tiny_config(algo, 1).learner, tiny_dataset.env_config, seed=0)
    learner.load_state_dict(load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt")["learner"])
    assert math.isfinite(learner.mean_loss(data))
    assert np.isfinite(read_metrics_csv(csv)[-1]["loss"])
