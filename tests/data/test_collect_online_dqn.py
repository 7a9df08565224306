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
from riskmarl.data.online_dqn import OnlineDQN, OnlineDQNConfig, run_online_dqn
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


@pytest.mark.parametrize(
    ("max_grad_norm", "adam_eps"),
    [(0.5, 1e-8), (0.0, 1e-3)],  # the clip on (the default eps), the clip off (another eps)
)
def test_batched_update_equals_independent_per_agent_dqn(max_grad_norm: float, adam_eps: float) -> None:
    """Six batched steps == I separate DQNs, each with its own Adam, clip_grad_norm_ and soft update.

    Large lr, a small clip norm and a large tau make every part of the update matter; about one
    transition in three is terminal. Tolerance: both sides compute the same float32 sums in other
    orders (bmm on the stacked agents vs mm per agent, fused vs single-tensor Adam), so they agree
    to a few float32 ulps, not bit for bit. Measured: parameters (|theta| < 1) within 9e-8 after
    six steps (float32 spacing is 6e-8 at 0.5), the loss within 2e-7 relative. atol 1e-6 on the
    parameters (and rtol 1e-6 on the loss) leaves room for other BLAS kernels, while each mistake moves
    the parameters by 1e-3 or more (measured by breaking the update on purpose: a global instead
    of a per-agent clip 1e-2, no clip 3e-2, bootstrapping through terminals 5e-2, Adam's default
    eps instead of 1e-3 4e-2, tau 0.19 instead of 0.2 1e-3).
    """
    env = resolve("paper-2uav")
    config = OnlineDQNConfig(
        lr=1e-2, max_grad_norm=max_grad_norm, adam_eps=adam_eps, tau=0.2, gamma=0.9, hidden=(32, 16)
    )
    agents = OnlineDQN(env, config, seed=0)
    i_count, b = env.n_uavs, 16
    refs = [_reference_agent(agents, i) for i in range(i_count)]
    targets = [copy.deepcopy(r) for r in refs]
    opts = [torch.optim.Adam(r.parameters(), lr=config.lr, eps=config.adam_eps, foreach=False) for r in refs]
    gen = torch.Generator().manual_seed(1)
    clipped = 0
    for _ in range(6):
        obs = torch.randint(0, 10, (b, env.state_dim), generator=gen).float()
        next_obs = torch.randint(0, 10, (b, env.state_dim), generator=gen).float()
        actions = torch.randint(0, env.n_actions, (b, i_count), generator=gen)
        rewards = -torch.rand(b, generator=gen) * 30
        dones = (torch.rand(b, generator=gen) < 0.3).float()
        loss = agents.update(obs, actions, rewards, next_obs, dones)
        ref_loss = torch.zeros(())
        for i in range(i_count):
            with torch.no_grad():
                y = rewards + config.gamma * (1 - dones) * targets[i](next_obs).max(dim=1).values  # [B]
            q = refs[i](obs).gather(1, actions[:, i : i + 1])[:, 0]  # [B]
            loss_i = 0.5 * ((y - q) ** 2).mean()  # eq. (13)
            ref_loss += loss_i.detach()
            opts[i].zero_grad()
            loss_i.backward()
            if max_grad_norm > 0:
                norm = nn.utils.clip_grad_norm_(refs[i].parameters(), max_grad_norm)
                clipped += int(norm > max_grad_norm)
            opts[i].step()
            with torch.no_grad():
                for pt, p in zip(targets[i].parameters(), refs[i].parameters(), strict=True):
                    pt.mul_(1 - config.tau).add_(config.tau * p)  # theta_target <- (1 - tau) theta_target + tau theta
        torch.testing.assert_close(loss, ref_loss, rtol=1e-6, atol=0)  # the returned sum_i L_i
    if max_grad_norm > 0:
        assert clipped > 0  # the clip was exercised
    for net, ref_nets in ((agents.net, refs), (agents.target, targets)):
        for k, block in enumerate([*net.hidden, net.head]):
            for i in range(i_count):
                linear = ref_nets[i][2 * k]
                torch.testing.assert_close(block.weight.detach()[i], linear.weight.detach().T, rtol=0, atol=1e-6)
                torch.testing.assert_close(block.bias.detach()[i, 0], linear.bias.detach(), rtol=0, atol=1e-6)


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
    their difference and about 10 % of the random return. Measured (last 20 episodes of seeds
    0 / 1 / 2 vs the random baseline of this test, -1.18): -0.93 / -0.94 / -0.97, i.e. margins
    0.25 / 0.24 / 0.21. The DQN's best 20-episode stretch (-0.79 / -0.76 / -0.71, from episodes
    179 / 206 / 252) is better than its last one: the published hyperparameters drift late in the
    run, one reason the paper's datasets are cut from the middle of the experience.
    """
    env = resolve("paper-2uav")
    returns: list[float] = []
    run_online_dqn(env, OnlineDQNConfig(), 300, 0, lambda _, r: returns.append(r / 1000))
    random_log = rollout(env, None, 100, seed=10_000, epsilon=1.0, progress=False)
    random_returns = random_log.infos["test_reward"].astype(np.float64).reshape(100, -1).sum(axis=1) / 1000
    learned = float(np.mean(returns[-20:]))
    baseline = float(random_returns.mean())
    assert learned > baseline + 0.1, (learned, baseline)


def test_published_procedure_warmup_schedule_and_updates(monkeypatch: pytest.MonkeyPatch) -> None:
    """As the published collector: the warm-up's random steps fill the replay but are not logged
    and do not advance epsilon; epsilon(k) is asked at every run step k from 0; every agent
    learns at every run step except the one that ends an episode (99 of 100 per episode)."""
    env = resolve("paper-2uav", episode_length=10)
    asked: list[int] = []
    real_epsilon = OnlineDQNConfig.epsilon
    monkeypatch.setattr(OnlineDQNConfig, "epsilon", lambda self, step: asked.append(step) or real_epsilon(self, step))
    updates = {"n": 0, "window": []}
    real_update = OnlineDQN.update

    def counting_update(self: OnlineDQN, obs: torch.Tensor, *rest: torch.Tensor) -> torch.Tensor:
        updates["n"] += 1
        return real_update(self, obs, *rest)

    monkeypatch.setattr(OnlineDQN, "update", counting_update)
    log, _ = run_online_dqn(env, OnlineDQNConfig(learning_starts=35, batch_size=8, hidden=(8,)), 4, 2)
    assert asked == list(range(40))  # 4 episodes x 10 steps, the warm-up not counted
    assert updates["n"] == 4 * 9  # no update on each episode's last step
    assert log.observations.shape[0] == 40  # the warm-up is not logged
    # every logged episode starts from a reset: all ages of information are 1
    starts = log.observations[::10, 2 * env.n_uavs :]
    assert np.all(starts == 1.0)
    assert log.terminals[9::10].all() and not log.terminals[np.arange(40) % 10 != 9].any()


def test_no_warmup_learns_once_a_batch_is_there(monkeypatch: pytest.MonkeyPatch) -> None:
    env = resolve("paper-2uav", episode_length=10)
    count = {"n": 0}
    real_update = OnlineDQN.update

    def counting_update(self: OnlineDQN, *b: torch.Tensor) -> torch.Tensor:
        count["n"] += 1
        return real_update(self, *b)

    monkeypatch.setattr(OnlineDQN, "update", counting_update)
    run_online_dqn(env, OnlineDQNConfig(learning_starts=0, batch_size=8, hidden=(8,)), 2, 0)
    # rows 7 .. 19 have a full batch; rows 9 and 19 end episodes
    assert count["n"] == len([r for r in range(7, 20) if r % 10 != 9])
