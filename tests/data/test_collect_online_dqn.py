"""The online independent DQN behaviour policy: its update against a per-agent reference, its
schedule and config, the saved policy file, and (slow) that it learns."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from riskmarl.data import behaviour_policy_path, collect_dataset, load_dataset
from riskmarl.data.collect import rollout
from riskmarl.data.online_dqn import FlatAdam, OnlineDQN, OnlineDQNConfig, run_online_dqn
from riskmarl.envs import resolve
from riskmarl.errors import ConfigError
from riskmarl.policy import load_policy

torch.set_num_threads(1)


def _reference_agent(agents: OnlineDQN, i: int) -> nn.Sequential:
    """Agent i's network as a plain nn.Sequential of nn.Linear (weights copied)."""
    layers: list[nn.Module] = []
    blocks = [*agents.net.hidden, agents.net.head]
    for k, block in enumerate(blocks):
        w = block.weight.detach()[i]  # [in, out]
        linear = nn.Linear(w.shape[0], w.shape[1])
        with torch.no_grad():
            linear.weight.copy_(w.T)
            linear.bias.copy_(block.bias.detach()[i, 0])
        layers.append(linear)
        if k < len(blocks) - 1:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def test_batched_update_equals_independent_per_agent_dqn() -> None:
    """One batched step == I separate DQNs, each with its own Adam, clip_grad_norm_ and soft update.

    Large lr, a small clip norm and a large tau make every part of the update matter.
    """
    env = resolve("paper-2uav")
    config = OnlineDQNConfig(lr=1e-2, max_grad_norm=0.5, tau=0.2, gamma=0.9, hidden=(32, 16))
    agents = OnlineDQN(env, config, seed=0)
    i_count, b = env.n_uavs, 16
    refs = [_reference_agent(agents, i) for i in range(i_count)]
    targets = [copy.deepcopy(r) for r in refs]
    opts = [torch.optim.Adam(r.parameters(), lr=config.lr, eps=config.adam_eps, foreach=False) for r in refs]
    gen = torch.Generator().manual_seed(1)
    clipped = 0
    for _ in range(4):
        obs = torch.randint(0, 10, (b, env.state_dim), generator=gen).float()
        next_obs = torch.randint(0, 10, (b, env.state_dim), generator=gen).float()
        actions = torch.randint(0, env.n_actions, (b, i_count), generator=gen)
        rewards = -torch.rand(b, generator=gen) * 30
        not_done = (torch.rand(b, generator=gen) > 0.3).float()
        agents.update(obs, actions, rewards, next_obs, not_done)
        for i in range(i_count):
            with torch.no_grad():
                y = rewards + config.gamma * not_done * targets[i](next_obs).max(dim=1).values  # [B]
            q = refs[i](obs).gather(1, actions[:, i : i + 1])[:, 0]  # [B]
            loss = 0.5 * ((q - y) ** 2).mean()  # eq. (13)
            opts[i].zero_grad()
            loss.backward()
            norm = nn.utils.clip_grad_norm_(refs[i].parameters(), config.max_grad_norm)
            clipped += int(norm > config.max_grad_norm)
            opts[i].step()
            with torch.no_grad():
                for pt, p in zip(targets[i].parameters(), refs[i].parameters(), strict=True):
                    pt.mul_(1 - config.tau).add_(config.tau * p)
    assert clipped > 0  # the clip was exercised
    probe = torch.randint(0, 10, (64, env.state_dim), generator=gen).float()
    with torch.no_grad():
        online = agents.net(probe)[..., 0]  # [B, I, A]
        target = agents.target(probe)[..., 0]
        for i in range(i_count):
            torch.testing.assert_close(online[:, i], refs[i](probe), rtol=1e-4, atol=1e-4)
            torch.testing.assert_close(target[:, i], targets[i](probe), rtol=1e-4, atol=1e-4)


def test_flat_adam_matches_torch_adam() -> None:
    gen = torch.Generator().manual_seed(0)
    p_ref = nn.Parameter(torch.randn(3, 50, generator=gen))
    p_flat = p_ref.detach().clone()
    ref = torch.optim.Adam([p_ref], lr=1e-2, eps=1e-8, foreach=False)
    flat = FlatAdam(p_flat, lr=1e-2, eps=1e-8)
    for _ in range(6):
        grad = torch.randn(3, 50, generator=gen)
        grad[0, :10] = 0.0  # zero moments too
        p_ref.grad = grad.clone()
        ref.step()
        flat.step(grad)
    torch.testing.assert_close(p_flat, p_ref.detach(), rtol=1e-6, atol=1e-7)


def test_epsilon_schedule_and_config_validation() -> None:
    cfg = OnlineDQNConfig()
    assert cfg.epsilon(0) == 1.0
    assert cfg.epsilon(5_000) == pytest.approx(0.505)
    assert cfg.epsilon(10_000) == pytest.approx(0.01)
    assert cfg.epsilon(25_000) == pytest.approx(0.01)
    assert (cfg.lr, cfg.gamma, cfg.batch_size, cfg.buffer_size, cfg.learning_starts) == (1e-4, 0.99, 32, 100_000, 500)
    assert (cfg.tau, cfg.max_grad_norm, cfg.hidden) == (1e-3, 1.0, (256, 256))
    for bad, message in (
        ({"lr": 0.0}, "lr: 0.0 is out of range"),
        ({"batch_size": 0}, "batch_size: 0 is out of range"),
        ({"epsilon_end": 2.0}, "epsilon_end: 2.0 is out of range"),
        ({"hidden": (256, -1)}, "hidden"),
        ({"tau": 1.5}, "tau: 1.5 is out of range"),
    ):
        with pytest.raises(ConfigError, match=message):
            OnlineDQNConfig(**bad)  # type: ignore[arg-type]


def test_buffer_window_and_policy_file(tmp_path: Path) -> None:
    """The saved policy is the run's final online network; it loads and acts in the env's space."""
    env = resolve("paper-2uav", episode_length=20)
    out = tmp_path / "d.h5"
    collect_dataset(env, out, episodes=6, seed=4, progress=False, learning_starts=30, buffer_size=50)
    ds = load_dataset(out)
    policy_path = behaviour_policy_path(out)
    assert ds.metadata["behaviour"]["policy_file"] == policy_path.name == "d.policy.pt"
    assert ds.metadata["behaviour"]["config"]["buffer_size"] == 50
    policy = load_policy(policy_path)
    assert policy.env_config == env
    assert policy.meta["label"] == "MA-DQN (online)"
    _, agents = run_online_dqn(env, OnlineDQNConfig(learning_starts=30, buffer_size=50), 6, 4)
    for (name, saved), live in zip(policy.net.state_dict().items(), agents.net.state_dict().values(), strict=True):
        torch.testing.assert_close(saved, live, rtol=0, atol=0, msg=name)
    acts = policy.act(ds.observations)
    assert acts.shape == (len(ds), env.n_uavs) and acts.min() >= 0 and acts.max() < env.n_actions
    # The expert tier rolls that policy out epsilon-greedily through the batched env.
    expert = load_dataset(
        collect_dataset(
            env, tmp_path / "e.h5", "expert", 1.0, 0.0, episodes=5, progress=False, policy=policy_path, epsilon=0.0
        )
    )
    np.testing.assert_array_equal(expert.actions, policy.act(expert.observations))
    assert expert.metadata["behaviour"]["policy_file"] == "d.policy.pt"
    assert expert.metadata["behaviour"]["epsilon"] == 0.0


def test_expert_rejects_a_policy_of_another_scenario(tmp_path: Path) -> None:
    two = resolve("paper-2uav", episode_length=10)
    out = tmp_path / "two.h5"
    collect_dataset(two, out, episodes=2, progress=False, learning_starts=10)
    three = resolve("paper-3uav", episode_length=10)
    with pytest.raises(ConfigError, match="policy: network n_agents is 2 but the environment needs 3"):
        collect_dataset(
            three, tmp_path / "x.h5", "medium", episodes=2, progress=False, policy=behaviour_policy_path(out)
        )


@pytest.mark.slow
def test_online_dqn_learns(tmp_path: Path) -> None:
    """The paper's collection (paper-2uav, 300 episodes, published hyperparameters) learns.

    Its last 20 episodes must beat a uniform random policy by at least 0.1 in the paper's
    test-return units (episode sum of test_reward / 1000). Why this margin: a random policy
    returns about -1.18 here, with episodes spread by ~0.1, so the mean of 100 random episodes is
    known to ~0.01 and the mean of 20 DQN episodes to ~0.03; 0.1 is over 3 standard errors of
    their difference and about 10 % of the random return. Measured (last 20 vs random, seeds
    0 / 1 / 2): -1.04 vs -1.18, -0.91 vs -1.19, -0.93 vs -1.18, i.e. margins 0.13 / 0.28 / 0.25.
    The DQN's best 20-episode stretch (about -0.8, around episode 200) is better than its last
    one: the published hyperparameters drift late in the run, one reason the paper's datasets are
    cut from the middle of the experience.
    """
    env = resolve("paper-2uav")
    returns: list[float] = []
    run_online_dqn(env, OnlineDQNConfig(), 300, 0, lambda _, r: returns.append(r / 1000))
    random_log = rollout(env, None, 100, seed=10_000, epsilon=1.0, progress=False)
    random_returns = random_log.infos["test_reward"].astype(np.float64).reshape(100, -1).sum(axis=1) / 1000
    learned = float(np.mean(returns[-20:]))
    baseline = float(random_returns.mean())
    assert learned > baseline + 0.1, (learned, baseline)
