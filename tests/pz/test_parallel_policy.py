"""ParallelPolicy on any env: dict in, dict out, with the agents, per-agent observations and action
masks of the policy's own env, as the env's test episodes act."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pz_policy_helpers import SPREAD_STEPS, random_policy, spread_spec

from riskmarl.envs.pz import VectorEnv, spec_from_cli
from riskmarl.errors import ConfigError
from riskmarl.policy import ParallelPolicy


@pytest.fixture(autouse=True)
def _masked_env_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).parent))


def test_a_full_mpe2_episode_through_the_envs_own_parallel_api() -> None:
    spec = spread_spec()
    policy = random_policy(spec, seed=3)
    act = ParallelPolicy(policy)
    assert act.agents == ["agent_0", "agent_1"]
    env = spec.ref.make()
    obs, infos = env.reset(seed=7)
    # the same episode as the test episodes step it (VectorEnv, copy 0 with seed 7)
    venv = VectorEnv(spec, 1)
    batch = venv.reset(7)
    steps = 0
    while env.agents:
        actions = act(obs, infos)
        assert set(actions) == set(env.agents) and all(isinstance(a, int) for a in actions.values())
        now = batch.acting()
        expected = policy.act(now.obs, now.mask)[0]
        assert [actions[a] for a in env.possible_agents] == expected.tolist()
        obs, _, _, _, infos = env.step(actions)
        batch, *_ = venv.step(expected[None])
        steps += 1
    assert steps == SPREAD_STEPS
    with pytest.raises(ConfigError, match=r"unknown agents \['uav_0'\]"):
        act({"uav_0": np.zeros(spec.obs_dim, np.float32)})
    with pytest.raises(ConfigError, match="do not fit"):
        act({"agent_0": np.zeros(spec.obs_dim + 3, np.float32)})


def test_masks_from_dict_observations_and_an_agent_that_has_left() -> None:
    spec = spec_from_cli("masked_env:MaskedEnv")
    assert (spec.mask_source, spec.obs_sizes, spec.action_sizes) == ("obs", (2, 3), (3, 4))
    for seed in range(4):  # several networks: every choice must be allowed
        env = spec.ref.make()
        given = seed % 2 == 1
        act = ParallelPolicy(random_policy(spec, seed=seed), env=env if given else None)
        obs, infos = env.reset(seed=0)
        while env.agents:
            actions = act(obs, infos)
            # one action per agent in the dict (with the env: per agent still in it); none for one that left
            assert set(actions) == (set(obs) & set(env.agents) if given else set(obs))
            obs, _, _, _, infos = env.step(actions)  # the env refuses a masked action
        # a leaves after 2 steps; its final observation (step 2) gets an action only without the env
        third = ["b"] if given else ["a", "b"]
        assert [sorted(r) for r in env.received] == [["a", "b"], ["a", "b"], third, ["b"]]
        assert all(r["b"] in (1, 3) for r in env.received)
        assert [r["a"] for r in env.received[:2]] == [0, 1]  # a's only allowed action, t % 3


def test_info_masks_need_the_infos_and_method_masks_the_env(monkeypatch: pytest.MonkeyPatch) -> None:
    import riskmarl.envs.pz as pz

    spec = spread_spec()
    info_spec = pz.PZEnvSpec(**{**_fields(spec), "has_action_masks": True, "mask_source": "info"})
    with pytest.raises(ConfigError, match=r"infos\[agent\]\['action_mask'\]; allowed: policy\(observations, infos\)"):
        ParallelPolicy(random_policy(info_spec))({"agent_0": np.zeros(spec.obs_sizes[0], np.float32)})
    method_spec = pz.PZEnvSpec(**{**_fields(spec), "has_action_masks": True, "mask_source": "method"})
    with pytest.raises(ConfigError, match=r"env.action_mask\(agent\); allowed: ParallelPolicy\(policy, env=THE_ENV\)"):
        ParallelPolicy(random_policy(method_spec))


def _fields(spec: object) -> dict[str, object]:
    from dataclasses import fields

    return {f.name: getattr(spec, f.name) for f in fields(spec)}  # type: ignore[arg-type]


def test_a_pettingzoo_policy_asked_for_a_uav_scenario_names_its_env() -> None:
    spec = spread_spec()
    with pytest.raises(ConfigError) as caught:
        random_policy(spec).env_config  # noqa: B018 (the property raises)
    message = str(caught.value)
    assert "bound method" not in message and spec.ref.text() in message
