"""The Gymnasium-style batched core and the PettingZoo adapter: API, seeding, equivalence."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from riskmarl.envs import PRESETS, make, make_vector
from riskmarl.envs.presets import PAPER_3UAV_DEVICES, PAPER_3UAV_PLACEMENT_SEED, seeded_placement


@pytest.mark.parametrize("scenario", list(PRESETS))
def test_pettingzoo_parallel_api(scenario: str) -> None:
    parallel_api_test(make(scenario), num_cycles=1000)


def test_pettingzoo_seed_test() -> None:
    parallel_seed_test(lambda: make("paper-2uav"), num_cycles=200)


@pytest.mark.parametrize("scenario", list(PRESETS))
def test_same_seed_same_actions_identical_whole_episode(scenario: str) -> None:
    envs = [make(scenario), make(scenario)]
    resets = [env.reset(seed=123) for env in envs]
    np.testing.assert_array_equal(resets[0][0]["uav_0"], resets[1][0]["uav_0"])
    rng = np.random.default_rng(7)
    space = envs[0].action_space("uav_0")
    steps = 0
    while envs[0].agents:
        actions = {a: int(rng.integers(space.n)) for a in envs[0].agents}
        outs = [env.step(actions) for env in envs]
        for part_a, part_b in zip(outs[0], outs[1], strict=True):
            assert part_a.keys() == part_b.keys()
            for agent in part_a:
                if isinstance(part_a[agent], np.ndarray):
                    np.testing.assert_array_equal(part_a[agent], part_b[agent])
                else:
                    assert part_a[agent] == part_b[agent]
        steps += 1
    assert steps == PRESETS[scenario].episode_length
    assert not envs[1].agents


def test_observation_is_the_raw_state_vector() -> None:
    env = make("paper-2uav")
    obs, _ = env.reset(seed=5, options={"positions": [[2, 8], [9, 0]]})
    expected = np.array([2, 8, 9, 0] + [1] * 10, dtype=np.float32)
    for agent in env.possible_agents:
        assert obs[agent].dtype == np.float32
        np.testing.assert_array_equal(obs[agent], expected)
    np.testing.assert_array_equal(env.state(), expected)
    obs, rewards, _, _, infos = env.step({"uav_0": 5 * 10 + 1, "uav_1": 5 * 3 + 0})
    assert obs["uav_0"][:4].tolist() == [4, 8, 9, 0]
    assert obs["uav_0"][4 + 3] == 1 and obs["uav_0"][4] == 2
    assert rewards["uav_0"] == rewards["uav_1"]
    for key in ("test_reward", "in_risk_region", "risk_event", "mean_aoi", "sum_power"):
        assert key in infos["uav_0"]


def test_vector_core_matches_adapter_for_64_episodes() -> None:
    """Slot b of a vector env reset with seed s is the adapter reset with seed s + b, step for step.

    Two episodes per slot are run, so the auto-reset's next episode is compared too (the adapter
    gets ``reset()`` without a seed for its second episode).
    """
    n, seed = 64, 1000
    vec = make_vector("paper-2uav", num_envs=n)
    singles = [make("paper-2uav") for _ in range(n)]
    obs_v, _ = vec.reset(seed=seed)
    obs_s = [env.reset(seed=seed + b)[0]["uav_0"] for b, env in enumerate(singles)]
    np.testing.assert_array_equal(obs_v, np.stack(obs_s))
    rng = np.random.default_rng(0)
    risk_events = 0
    for episode in range(2):
        if episode == 1:
            obs_s = [env.reset()[0]["uav_0"] for env in singles]
            np.testing.assert_array_equal(obs_v, np.stack(obs_s))
        for _ in range(vec.config.episode_length):
            actions = rng.integers(0, vec.n_actions, size=(n, 2))
            obs_v, rew_v, term_v, _, info_v = vec.step(actions)
            for b, env in enumerate(singles):
                o, r, t, _, inf = env.step({"uav_0": int(actions[b, 0]), "uav_1": int(actions[b, 1])})
                np.testing.assert_array_equal(info_v["final_obs"][b], o["uav_0"])
                assert rew_v[b] == r["uav_0"]
                assert term_v[b] == t["uav_0"]
                assert info_v["test_reward"][b] == inf["uav_0"]["test_reward"]
                assert info_v["risk_event"][b].tolist() == [inf[a]["risk_event"] for a in ("uav_0", "uav_1")]
            risk_events += int(info_v["risk_event"].sum())
    assert risk_events > 0  # the comparison covered random penalty draws


def test_auto_reset_same_step() -> None:
    vec = make_vector("paper-2uav", num_envs=3, episode_length=2)
    vec.reset(seed=0)
    zeros = np.zeros((3, 2), dtype=np.int64)
    vec.step(zeros)
    obs, _, term, _, info = vec.step(zeros)
    assert term.all() and info["_final_obs"].all()
    # The returned observation starts the next episode: every AoI is back to 1.
    assert (obs[:, 4:] == 1).all()
    assert (info["final_obs"][:, 4:] != 1).any()
    fresh = make_vector("paper-2uav", num_envs=3, episode_length=2)
    fresh.reset(seed=0)
    second, _ = fresh.reset()  # next episode of each slot
    np.testing.assert_array_equal(obs, second)


@pytest.mark.parametrize("scenario", list(PRESETS))
def test_start_cells_never_in_risk_region(scenario: str) -> None:
    vec = make_vector(scenario, num_envs=2000)
    obs, _ = vec.reset(seed=3)
    risk = set(PRESETS[scenario].risk_cells)
    cells = obs[:, : 2 * vec.n_uavs].reshape(-1, 2).astype(int)
    assert not any((int(x), int(y)) in risk for x, y in cells)
    # Every cell outside the region occurs as a start cell (uniform over 80 cells, 4000+ draws).
    assert len({(int(x), int(y)) for x, y in cells}) == 100 - len(risk)


def test_penalty_rate_matches_p_risk() -> None:
    vec = make_vector("paper-2uav", num_envs=1000, p_risk=0.1)
    vec.reset(seed=11, options={"positions": [[4, 4], [5, 5]]})  # both inside the region
    hover = np.full((1000, 2), 5 * 10, dtype=np.int64)
    events = np.zeros(2)
    steps = 50
    for _ in range(steps):
        _, _, _, _, info = vec.step(hover)
        assert info["in_risk_region"].all()
        events += info["risk_event"].sum(axis=0)
    rate = events / (1000 * steps)
    sigma = np.sqrt(0.1 * 0.9 / (1000 * steps))
    assert np.all(np.abs(rate - 0.1) < 4 * sigma), rate


def test_reset_without_seed_is_random_and_seeded_reset_repeats() -> None:
    a, b = make_vector(num_envs=50), make_vector(num_envs=50)
    assert not np.array_equal(a.reset()[0], b.reset()[0])
    np.testing.assert_array_equal(a.reset(seed=9)[0], b.reset(seed=9)[0])


def test_render_rgb_array() -> None:
    env = make("paper-2uav", render_mode="rgb_array")
    env.reset(seed=0, options={"positions": [[0, 0], [9, 9]]})
    img = env.render()
    assert img is not None and img.shape == (320, 320, 3) and img.dtype == np.uint8
    # A risk cell (4, 4) is shaded, the UAV cells carry their colours, a device cell has its cross.
    assert tuple(img[(9 - 4) * 32 + 16, 4 * 32 + 3]) == (250, 200, 200)
    assert tuple(img[9 * 32 + 16, 16]) == (31, 119, 180)
    assert tuple(img[0 * 32 + 16, 9 * 32 + 16]) == (44, 160, 44)
    x, y = PRESETS["paper-2uav"].devices[0]
    assert tuple(img[(9 - y) * 32 + 16, x * 32 + 16]) == (30, 30, 30)
    assert make("paper-2uav").render() is None


def test_paper_3uav_placement_is_the_recorded_seeded_draw() -> None:
    assert seeded_placement(15, 10, PAPER_3UAV_PLACEMENT_SEED) == PAPER_3UAV_DEVICES
    # The derived sizes: state_dim = 2 I + M, n_actions = 5 (M + 1).
    assert (PRESETS["paper-3uav"].state_dim, PRESETS["paper-3uav"].n_actions) == (21, 80)
    assert (PRESETS["paper-2uav"].state_dim, PRESETS["paper-2uav"].n_actions) == (14, 55)
