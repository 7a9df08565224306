"""Stuck episodes (evaluate.stuck_episodes) and the clip_observations option: hand-made cases."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from riskmarl.algos import LearnerConfig, learner_config
from riskmarl.data import OfflineDataset
from riskmarl.envs import EnvConfig, make
from riskmarl.errors import ConfigError
from riskmarl.evaluate import STUCK_KEY, evaluate_policy, rollout, stuck_episodes
from riskmarl.learner import OfflineLearner
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.policy import GreedyActor, ParallelPolicy, QPolicy, load_policy, observation_box, save_policy
from riskmarl.training import policy_from_checkpoint, train, train_config


def _positions(tracks: list[list[list[tuple[int, int]]]]) -> np.ndarray:
    """tracks[e][i] = the cells of UAV i in episode e, start cell first -> [T + 1, E, I, 2]."""
    return np.asarray(tracks, dtype=np.int64).transpose(2, 0, 1, 3)


def test_stuck_episodes_by_hand() -> None:
    # T = 4 steps: the second half is positions[2 .. 4].
    parked = [(1, 1), (0, 1), (0, 0), (0, 0), (0, 0)]  # reaches the corner at step 2 and stays
    moving = [(1, 1), (2, 1), (3, 1), (4, 1), (5, 1)]
    late = [(1, 1), (2, 1), (3, 1), (3, 1), (3, 1)]  # still from step 2 on: stuck as well
    leaves = [(0, 0), (0, 0), (0, 0), (0, 0), (1, 0)]  # still until the last step only
    pos = _positions([[parked, moving], [moving, moving], [late, moving], [leaves, moving], [moving, parked]])
    assert stuck_episodes(pos).tolist() == [True, False, True, False, True]


def test_stuck_episodes_refuses_bad_shapes() -> None:
    with pytest.raises(ConfigError, match="positions"):
        stuck_episodes(np.zeros((5, 2, 2)))
    with pytest.raises(ConfigError, match="positions"):
        stuck_episodes(np.zeros((1, 2, 2, 2)))


def test_rollout_tail_metrics_count_stuck_episodes(tiny_env: EnvConfig) -> None:
    hover = lambda obs: np.zeros((obs.shape[0], tiny_env.n_uavs), dtype=np.int64)  # noqa: E731  direction 0
    r = rollout(hover, tiny_env, episodes=4, seed=0, record_positions=True)
    assert r.tail_metrics()[STUCK_KEY] == 100.0
    right = lambda obs: np.ones((obs.shape[0], tiny_env.n_uavs), dtype=np.int64)  # noqa: E731  +x, clipped
    assert rollout(right, tiny_env, episodes=4, seed=0, record_positions=True).tail_metrics()[STUCK_KEY] == 100.0
    assert STUCK_KEY not in rollout(hover, tiny_env, episodes=2, seed=0).tail_metrics()


def _net(env: EnvConfig, seed: int = 0) -> AgentMLP:
    torch.manual_seed(seed)
    return AgentMLP(NetSpec(env.n_uavs, env.state_dim, env.n_actions, 1, (16,)))


def test_actor_clips_to_the_box(tiny_env: EnvConfig) -> None:
    net = _net(tiny_env)
    low = np.zeros(tiny_env.state_dim, np.float32)
    high = np.full(tiny_env.state_dim, 5.0, np.float32)
    obs = np.random.default_rng(0).uniform(-20, 60, (64, tiny_env.state_dim)).astype(np.float32)
    clipped = GreedyActor(net, obs_box=(low, high))(obs)
    assert np.array_equal(clipped, GreedyActor(net)(np.clip(obs, low, high)))
    assert not np.array_equal(clipped, GreedyActor(net)(obs))  # the box changes something here
    scores = GreedyActor(net, obs_box=(low, high)).scores(torch.from_numpy(obs))
    assert torch.equal(scores, GreedyActor(net).scores(torch.from_numpy(np.clip(obs, low, high))))


def test_bad_boxes_are_refused(tiny_env: EnvConfig) -> None:
    net = _net(tiny_env)
    s = tiny_env.state_dim
    with pytest.raises(ConfigError, match="obs_box"):
        QPolicy(net, tiny_env, obs_box=(np.zeros(s - 1), np.ones(s - 1)))
    with pytest.raises(ConfigError, match="obs_box"):
        QPolicy(net, tiny_env, obs_box=(np.ones(s), np.zeros(s)))
    with pytest.raises(ConfigError, match="clip_observations"):
        LearnerConfig(clip_observations="yes")  # type: ignore[arg-type]


def test_policy_file_keeps_the_box(tiny_env: EnvConfig, tmp_path: Path) -> None:
    net = _net(tiny_env)
    box = (np.arange(tiny_env.state_dim, dtype=np.float32), np.arange(tiny_env.state_dim, dtype=np.float32) + 3)
    save_policy(tmp_path / "p.pt", net, tiny_env, obs_box=box)
    loaded = load_policy(tmp_path / "p.pt")
    assert loaded.obs_box is not None
    assert np.array_equal(loaded.obs_box[0], box[0]) and np.array_equal(loaded.obs_box[1], box[1])
    again = loaded.with_risk("mean").obs_box
    assert again is not None and np.array_equal(again[1], box[1])
    save_policy(tmp_path / "raw.pt", net, tiny_env)
    assert load_policy(tmp_path / "raw.pt").obs_box is None
    blob = torch.load(tmp_path / "raw.pt", weights_only=True)
    del blob["obs_box"]  # a file written before the field
    torch.save(blob, tmp_path / "old.pt")
    assert load_policy(tmp_path / "old.pt").obs_box is None


def test_observation_box_is_the_data_range() -> None:
    obs = np.array([[0, 5], [2, 1]], np.float32)
    nxt = np.array([[1, 7], [-1, 2]], np.float32)
    low, high = observation_box(obs, nxt)
    assert low.tolist() == [-1, 1] and high.tolist() == [2, 7]


def test_train_with_clip_observations(tiny_dataset: OfflineDataset, tiny_dataset_file: Path, tmp_path: Path) -> None:
    config = train_config(
        "ma-ccql", tiny_dataset_file, epochs=2, eval_episodes=3, tensorboard=False, hidden=(16,), clip_observations=True
    )
    train(config, tmp_path / "run", progress=False, dataset=tiny_dataset)
    policy = load_policy(tmp_path / "run" / "policy.pt")
    low, high = observation_box(tiny_dataset.observations, tiny_dataset.next_observations)
    assert policy.obs_box is not None
    assert np.array_equal(policy.obs_box[0], low) and np.array_equal(policy.obs_box[1], high)
    # the last epoch's metrics are those of the saved (clipped) policy
    with open(tmp_path / "run" / "metrics.csv") as f:
        last = list(csv.DictReader(f))[-1]
    again = evaluate_policy(policy, policy.env_config, 3, config.eval_seed)
    assert float(last["return_avg"]) == pytest.approx(again["return_avg"], rel=1e-6)
    from_ckpt = policy_from_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert from_ckpt.obs_box is not None and np.array_equal(from_ckpt.obs_box[1], high)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["train"]["learner"]["clip_observations"] is True


def test_learner_without_the_option_has_no_box(tiny_env: EnvConfig) -> None:
    learner = OfflineLearner.for_env(learner_config("ma-ccqr"), tiny_env)
    assert learner.obs_box is None and "obs_box" not in learner.state_dict()


def test_parallel_policy_plays_the_pettingzoo_env(tiny_env: EnvConfig) -> None:
    net = _net(tiny_env)
    policy = QPolicy(net, tiny_env)
    act = ParallelPolicy(policy)
    env = make(tiny_env)
    obs, _ = env.reset(seed=4)
    steps = 0
    while env.agents:
        actions = act(obs)
        state = next(iter(obs.values()))
        assert [actions[a] for a in env.possible_agents] == policy.act(state[None, :])[0].tolist()
        obs, *_ = env.step(actions)
        steps += 1
    assert steps == tiny_env.episode_length
    with pytest.raises(ConfigError, match="unknown agents"):
        act({"drone_7": np.zeros(tiny_env.state_dim, np.float32)})
    with pytest.raises(ConfigError, match="names"):
        ParallelPolicy(policy, ["a"])
