"""Collection in PettingZoo envs (riskmarl.data.pz_collect): the rows of a batched run, the online
DQN's loss (eq. (13) with masks) against a per-agent loop, its policy file, and the CLI's refusals."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "envs"))  # the tiny env of test_pz_env

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.data import load_dataset
from riskmarl.data.collect import behaviour_policy_path
from riskmarl.data.online_dqn import OnlineDQN, OnlineDQNConfig
from riskmarl.data.pz_collect import collect_pz_dataset, load_pz_policy
from riskmarl.envs.pz import PZEnvSpec, spec_from_cli
from riskmarl.errors import CheckpointError, ConfigError

TINY = "test_pz_env:TinyEnv"
SPREAD = "mpe2.simple_spread_v4:parallel_env"
SPREAD_KWARGS = '{"N": 2, "continuous_actions": false, "max_cycles": 5}'
SMALL_DQN = {"hidden": (16,), "learning_starts": 10, "batch_size": 8}


@pytest.fixture(autouse=True)
def _one_thread() -> object:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def tiny() -> PZEnvSpec:
    return spec_from_cli(TINY)


@pytest.fixture(scope="module")
def spread() -> PZEnvSpec:
    return spec_from_cli(SPREAD, SPREAD_KWARGS)


def test_random_rows_in_episode_order_with_the_departure_convention(tiny: PZEnvSpec, tmp_path: Path) -> None:
    path = collect_pz_dataset(
        tiny, tmp_path / "r.h5", "random", fraction=1.0, start=0.0, episodes=5, seed=3, progress=False, num_envs=2
    )
    ds = load_dataset(path)
    assert ds.n_transitions == 20 and [e[:2] for e in ds.episodes()] == [(4 * k, 4 * k + 4) for k in range(5)]
    np.testing.assert_array_equal(ds.observations[::4, 0, 0], [3, 4, 5, 6, 7])  # episode e seeded 3 + e
    np.testing.assert_array_equal(ds.observations[:4, 0, 1], [0, 1, 0, 0])  # a: t = 0, 1, then gone
    active = ds.infos["active"].reshape(5, 4, 2)
    assert active[:, :2].all() and not active[:, 2:, 0].any() and active[:, :, 1].all()
    gone = ~ds.infos["active"]
    assert (ds.actions[gone] == 0).all() and (ds.observations[gone] == 0).all()
    np.testing.assert_array_equal(ds.action_masks[gone], [[True, False, False, False]] * int(gone.sum()))
    # a's last transition has its real final observation; b's masks come from the env
    np.testing.assert_array_equal(ds.next_observations[1::4, 0, :3], [[s, 2, 1] for s in range(3, 8)])
    np.testing.assert_array_equal(ds.infos["agent_terminals"][1::4, 0], True)
    np.testing.assert_array_equal(ds.action_masks[:4, 1], [[1, 0, 1, 1], [0, 1, 0, 0]] * 2)
    # team reward: the sum of the agents' rewards (a: action + 1, b: 10 action)
    np.testing.assert_allclose(ds.rewards, ds.infos["agent_rewards"].sum(axis=1))
    np.testing.assert_allclose(ds.infos["agent_rewards"][~gone[:, 0], 0], ds.actions[~gone[:, 0], 0] + 1)
    np.testing.assert_allclose(ds.infos["agent_rewards"][:, 1], 10 * ds.actions[:, 1])
    assert ds.truncations[3::4].all() and not ds.terminals.any()
    inside = np.ones(20, bool)
    inside[3::4] = False  # rows whose successor starts a new episode
    np.testing.assert_array_equal(ds.states[1:][inside[:-1]], ds.next_states[:-1][inside[:-1]])


def test_the_dqn_loss_is_eq_13_per_agent_with_masks_dones_and_weights(spread: PZEnvSpec) -> None:
    agents = OnlineDQN(spread, OnlineDQNConfig(hidden=(8,), gamma=0.9), seed=0)
    with torch.no_grad():  # a target that differs from the online network
        for p in agents.target.parameters():
            p.add_(0.1)
    gen = torch.Generator().manual_seed(0)
    b, i, o, a = 6, spread.n_agents, spread.obs_dim, spread.n_actions
    obs, next_obs = torch.randn(b, i, o, generator=gen), torch.randn(b, i, o, generator=gen)
    actions = torch.randint(0, a, (b, i), generator=gen)
    rewards = torch.randn(b, generator=gen)
    next_mask = torch.rand(b, i, a, generator=gen) < 0.6
    next_mask[..., 0] = True
    dones = (torch.rand(b, i, generator=gen) < 0.3).float()
    weights = (torch.rand(b, i, generator=gen) < 0.8).float()
    loss = agents.loss(obs, actions, rewards, next_obs, dones, next_mask, weights)
    # the same by hand: agent by agent, sample by sample, max over the allowed next actions only
    expected = 0.0
    with torch.no_grad():
        q_all, nq_all = agents.net(obs), agents.target(next_obs)
    for k in range(i):
        total = 0.0
        for n in range(b):
            allowed = [float(nq_all[n, k, x]) for x in range(a) if next_mask[n, k, x]]
            y = float(rewards[n]) + 0.9 * (1 - float(dones[n, k])) * max(allowed)
            total += float(weights[n, k]) * (y - float(q_all[n, k, int(actions[n, k])])) ** 2
        expected += 0.5 * total / b
    assert float(loss.detach()) == pytest.approx(expected, rel=1e-5)
    loss.backward()  # agent 0's loss reaches only agent 0's parameters
    first = agents.net.hidden[0].weight.grad
    assert first is not None and first.shape[0] == i


def test_online_dqn_writes_its_policy_and_expert_rolls_it_out(spread: PZEnvSpec, tmp_path: Path) -> None:
    kwargs = {"episodes": 6, "seed": 1, "progress": False, "num_envs": 3, **SMALL_DQN}
    path = collect_pz_dataset(spread, tmp_path / "o.h5", "online-dqn", **kwargs)  # type: ignore[arg-type]
    ds = load_dataset(path, expected_env=spread)
    assert ds.n_transitions == round(0.16 * 30) and ds.metadata["slice"]["first_row"] == 15
    assert ds.metadata["behaviour"]["num_envs"] == 3 and ds.metadata["behaviour"]["updates_per_step"] == 1
    policy = behaviour_policy_path(path)
    again = collect_pz_dataset(spread, tmp_path / "o2.h5", "online-dqn", **kwargs)  # type: ignore[arg-type]
    np.testing.assert_array_equal(load_dataset(again).observations, ds.observations)  # same seed, same data
    nets = (torch.load(p, weights_only=True)["state_dict"] for p in (policy, behaviour_policy_path(again)))
    first_net, second_net = nets
    assert all(torch.equal(first_net[k], second_net[k]) for k in first_net)

    act = load_pz_policy(policy, spread)
    mask = np.ones((4, 2, 5), bool)
    mask[:, :, 2:] = False
    chosen = act(np.zeros((4, 2, 12), np.float32), mask)
    assert chosen.shape == (4, 2) and (chosen < 2).all()  # masked actions never chosen
    expert = collect_pz_dataset(
        spread, tmp_path / "e.h5", "expert", fraction=1.0, start=0.0, episodes=3, seed=2, progress=False, policy=policy
    )
    meta = load_dataset(expert).metadata["behaviour"]
    assert meta["policy_file"] == policy.name and meta["epsilon"] == 0.05
    other = spec_from_cli(SPREAD, '{"N": 2, "continuous_actions": false, "max_cycles": 6}')
    with pytest.raises(CheckpointError, match=r"env: the dataset is of .* expected .*max_cycles.: 6"):
        load_pz_policy(policy, other)


def test_online_dqn_in_an_env_with_masks_and_an_agent_that_leaves(tiny: PZEnvSpec, tmp_path: Path) -> None:
    path = collect_pz_dataset(
        tiny, tmp_path / "t.h5", "replay", episodes=4, seed=0, progress=False, num_envs=2, **SMALL_DQN
    )
    ds = load_dataset(path, expected_env=tiny)  # every action allowed by its mask (validated)
    assert ds.n_transitions == 16


def test_bad_options_are_refused(tiny: PZEnvSpec, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="rollout_batch: unknown option of behaviour random; allowed: num_envs"):
        collect_pz_dataset(tiny, tmp_path / "x.h5", "random", episodes=2, progress=False, rollout_batch=3)
    with pytest.raises(ConfigError, match="policy: missing"):
        collect_pz_dataset(tiny, tmp_path / "x.h5", "medium", episodes=2, progress=False)
    with pytest.raises(ConfigError, match="num_envs"):
        collect_pz_dataset(tiny, tmp_path / "x.h5", "random", episodes=2, progress=False, num_envs=0)


def test_cli_collect_and_check_with_env(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "c.h5"
    args = ["collect", "--env", SPREAD, "--env-kwargs", SPREAD_KWARGS, "--behaviour", "random", "--episodes", "4"]
    assert main([*args, "--num-envs", "2", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert f"env             {SPREAD} " in text and "2 env copies" in text
    assert main(["dataset", "check", str(out), "--env", SPREAD, "--env-kwargs", SPREAD_KWARGS]) == 0
    assert "matches env mpe2.simple_spread_v4:parallel_env" in capsys.readouterr().out
    assert main(["dataset", "info", str(out), "--json"]) == 0
    assert '"import_path": "mpe2.simple_spread_v4:parallel_env"' in capsys.readouterr().out
    wrong = '{"N": 3, "continuous_actions": false}'
    assert main(["dataset", "check", str(out), "--env", SPREAD, "--env-kwargs", wrong]) == 2
    line = error_line(capsys)
    assert f"{out}: env: the dataset is of {SPREAD} " in line and '"N": 3' in line
    assert main(["dataset", "check", str(out), "--scenario", "paper-2uav"]) == 2
    assert "env: expected a UAV dataset (env_config), found a dataset of the PettingZoo env" in error_line(capsys)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--env", "foo.bar:baz"], "--env: 'foo.bar:baz' does not resolve (ModuleNotFoundError: No module named"),
        (["--env", SPREAD, "--env-kwargs", '{"continuous_actions": true}'], "agent_0's action space is Box(0.0, 1.0"),
        (["--env", SPREAD, "--env-kwargs", '{"N": "x"}'], '--env-kwargs: {"N": "x"} rejected by ' + SPREAD),
        (["--env", SPREAD, "--env-kwargs", "{"], "--env-kwargs: '{' is not valid JSON"),
        (["--env-kwargs", '{"N": 3}'], "--env-kwargs: only with --env MODULE:CALLABLE"),
        (["--num-envs", "4"], "--num-envs: only with --env"),
        (["--env", SPREAD, "--risk-penalty", "3"], "--scenario/environment overrides: only for the UAV env"),
    ],
)
def test_cli_refusals_are_one_line_with_exit_2(
    flags: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["collect", *flags, "--out", str(tmp_path / "x.h5"), "--no-progress"]) == 2
    assert message in error_line(capsys)
    assert not (tmp_path / "x.h5").exists()


def test_the_behaviour_network_is_the_learners_per_agent_mlp(spread: PZEnvSpec) -> None:
    from riskmarl.nets import AgentMLP

    agents = OnlineDQN(spread, OnlineDQNConfig(hidden=(8,)), seed=0)
    net = AgentMLP(agents.spec)  # NetSpec(per_agent_obs=True): the same parameters, the same function
    net.load_state_dict(agents.net.state_dict())
    obs = torch.randn(4, spread.n_agents, spread.obs_dim)
    torch.testing.assert_close(net(obs), agents.net(obs))
