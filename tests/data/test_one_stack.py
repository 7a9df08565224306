"""One collector stack for both envs: the one online DQN on per-agent inputs with masks (and on the
shared state, where it is the learner's offline_loss bit for bit), the one replay buffer, old
PettingZoo behaviour-policy files loading through policy.py, and the validator's table of kinds."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "envs"))  # the tiny env of test_pz_env

from riskmarl.data import collect_dataset, load_dataset
from riskmarl.data.collect import behaviour_policy_path
from riskmarl.data.dataset import KINDS, dataset_kind, validate_dataset
from riskmarl.data.online_dqn import OnlineDQN, OnlineDQNConfig, Replay
from riskmarl.data.pz_collect import collect_pz_dataset, load_pz_policy
from riskmarl.envs import get_preset
from riskmarl.envs.pz import PZEnvSpec, spec_from_cli
from riskmarl.errors import DatasetError
from riskmarl.losses import offline_loss
from riskmarl.nets import AgentMLP
from riskmarl.policy import load_policy
from riskmarl.risk import quantile_midpoints

TINY = "test_pz_env:TinyEnv"
SPREAD = "mpe2.simple_spread_v4:parallel_env"
SPREAD_KWARGS = '{"N": 2, "continuous_actions": false, "max_cycles": 5}'
UAV = get_preset("paper-2uav").replace(episode_length=5)


@pytest.fixture(scope="module")
def spread() -> PZEnvSpec:
    return spec_from_cli(SPREAD, SPREAD_KWARGS)


def _batch(b: int, i: int, o: int, a: int, per_agent: bool) -> tuple[torch.Tensor, ...]:
    gen = torch.Generator().manual_seed(1)
    shape = (b, i, o) if per_agent else (b, o)
    return (
        torch.randn(shape, generator=gen),
        torch.randint(0, a, (b, i), generator=gen),
        torch.randn(b, generator=gen),
        torch.randn(shape, generator=gen),
        (torch.rand(b, generator=gen) < 0.3).float(),
    )


def test_shared_state_loss_is_the_learners_offline_loss_bit_for_bit() -> None:
    agents = OnlineDQN(UAV, OnlineDQNConfig(hidden=(16,), gamma=0.9), seed=0)
    assert isinstance(agents.net, AgentMLP) and not agents.spec.per_agent_obs
    with torch.no_grad():
        for p in agents.target.parameters():
            p.add_(0.05)
    obs, actions, rewards, next_obs, dones = _batch(7, UAV.n_uavs, UAV.state_dim, UAV.n_actions, False)
    ours = agents.loss(obs, actions, rewards, next_obs, dones)
    with torch.no_grad():
        target_next = agents.target(next_obs)
    reference = offline_loss(
        agents.net(obs),
        target_next,
        actions,
        rewards,
        dones,
        taus=quantile_midpoints(1),
        gamma=0.9,
        mixing="independent",
        cql_alpha=0.0,
        report_penalty=False,
    ).total
    assert torch.equal(ours, reference)


def test_per_agent_dqn_with_masks_acts_and_learns_only_on_allowed_actions(spread: PZEnvSpec) -> None:
    agents = OnlineDQN(spread, OnlineDQNConfig(hidden=(8,), gamma=0.9, lr=1e-2), seed=0)
    assert agents.spec.per_agent_obs and agents.spec.in_dim == spread.obs_dim
    b, i, o, a = 6, spread.n_agents, spread.obs_dim, spread.n_actions
    obs = np.random.default_rng(0).normal(size=(b, i, o)).astype(np.float32)
    mask = np.zeros((b, i, a), bool)
    mask[:, :, 3] = True
    assert (agents.greedy(obs, mask) == 3).all()  # the only allowed action, whatever the values
    free = agents.greedy(obs)
    assert free.shape == (b, i) and not (free == 3).all()
    # the next max runs over the allowed next actions only: all masked but one = that action's value
    obs_t, actions, rewards, next_obs, _ = (torch.as_tensor(x) for x in _batch(b, i, o, a, True))
    dones = torch.zeros(b, i)
    only = torch.zeros(b, i, a, dtype=torch.bool)
    only[..., 2] = True
    loss = agents.loss(obs_t, actions, rewards, next_obs, dones, only)
    with torch.no_grad():
        q = agents.net(obs_t)[..., 0].gather(-1, actions[..., None])[..., 0]
        y = rewards[:, None] + 0.9 * agents.target(next_obs)[..., 2, 0]
    assert float(loss.detach()) == pytest.approx(float(0.5 * ((y - q) ** 2).sum(-1).mean()), rel=1e-6)
    # an agent that had left (weight 0) gets no gradient; a step moves only the acting agents
    weights = torch.ones(b, i)
    weights[:, 1] = 0.0
    before = [p.detach().clone() for p in agents.net.parameters()]
    agents.update(obs_t, actions, rewards, next_obs, dones, only, weights)
    after = list(agents.net.parameters())
    assert all(torch.equal(x[1], y[1]) for x, y in zip(before, after, strict=True))
    assert not all(torch.equal(x[0], y[0]) for x, y in zip(before, after, strict=True))


def test_one_replay_is_a_window_in_place_and_a_ring_when_copied_in() -> None:
    rng = np.random.default_rng(0)
    window = Replay([np.arange(10, dtype=np.int64)], batch_size=50, window=3)
    window.added(7)  # rows 0 .. 6 written in place: the window is rows 4 .. 6
    assert set(window.sample(rng)[0].tolist()) == {4, 5, 6}
    ring = Replay([np.zeros(4, np.int64)], batch_size=64)
    ring.add([np.arange(6, dtype=np.int64)])  # 6 rows into 4 slots: 4, 5 overwrite 0, 1
    assert ring.size == 4 and ring.arrays[0].tolist() == [4, 5, 2, 3]
    assert set(ring.sample(rng)[0].tolist()) == {2, 3, 4, 5}


def _legacy_blob(policy_file: Path) -> dict[str, object]:
    """The PettingZoo behaviour-policy layout written before policy.py wrote it (legacy)."""
    blob = torch.load(policy_file, weights_only=True)
    blob.update(env_config=None, observations="per-agent", n_acting_fractions=32)
    return blob


def test_old_pettingzoo_policy_files_load_with_the_hidden_width_from_the_file(
    spread: PZEnvSpec, tmp_path: Path
) -> None:
    path = collect_pz_dataset(
        spread,
        tmp_path / "o.h5",
        "online-dqn",
        episodes=3,
        seed=0,
        progress=False,
        num_envs=3,
        hidden=(12, 7),
        learning_starts=5,
        batch_size=4,
    )
    new = behaviour_policy_path(path)
    assert "env_config" not in torch.load(new, weights_only=True)  # policy.py's one layout
    old = tmp_path / "old.policy.pt"
    torch.save(_legacy_blob(new), old)
    policy = load_policy(old)
    assert policy.net.spec.hidden == (12, 7) and policy.env_spec == spread and policy.risk == "mean"
    obs = np.random.default_rng(1).normal(size=(5, spread.n_agents, spread.obs_dim)).astype(np.float32)
    mask = np.ones((5, spread.n_agents, spread.n_actions), bool)
    mask[:, :, 0] = False
    np.testing.assert_array_equal(load_pz_policy(old, spread)(obs, mask), load_pz_policy(new, spread)(obs, mask))
    assert (load_pz_policy(old, spread)(obs, mask) != 0).all()


def test_the_validator_reads_each_kinds_table(tmp_path: Path) -> None:
    uav = load_dataset(collect_dataset(UAV, tmp_path / "u.h5", "random", episodes=2, progress=False))
    pz_path = collect_pz_dataset(spec_from_cli(TINY), tmp_path / "p.h5", "random", episodes=2, progress=False)
    pz = load_dataset(pz_path)
    assert dataset_kind(uav.metadata) is KINDS["uav"] and dataset_kind(pz.metadata) is KINDS["pettingzoo"]
    for ds, kind in ((uav, KINDS["uav"]), (pz, KINDS["pettingzoo"])):
        assert set(ds.arrays()) == set(kind.arrays) and set(ds.infos) == set(kind.info_names)
        assert kind.env_key in ds.metadata and all(k in ds.metadata for k in kind.required)
    # an array of the other kind is refused in both directions (the table, not a parallel check)
    uav.states = np.zeros((uav.n_transitions, 3), np.float32)
    with pytest.raises(DatasetError, match=r"states: expected no such array in a UAV dataset, found present"):
        validate_dataset(uav, "u.h5")
    pz.infos["mean_aoi"] = np.zeros(pz.n_transitions, np.float32)
    with pytest.raises(DatasetError, match=r"infos/mean_aoi: expected no such array in a PettingZoo dataset"):
        validate_dataset(pz, "p.h5")
    # a shape refusal carries the kind's note only where the shape names the symbol
    uav.states = None
    uav.observations = uav.observations[:, :-1]
    with pytest.raises(DatasetError, match=r"observations.shape: expected .* \(state_dim = 2 I \+ M\), found"):
        validate_dataset(uav, "u.h5")
