"""The mixed behaviour tier (epsilon drawn per episode) and the card's risk-event counts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.data import collect_dataset, dataset_card, format_card, load_dataset
from riskmarl.data.collect import collect, mixed_epsilons
from riskmarl.data.dataset import arrays_sha256
from riskmarl.envs import EnvConfig, resolve
from riskmarl.errors import ConfigError
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.policy import load_policy, save_policy

torch.set_num_threads(1)

ENV = resolve("tradeoff-1uav-small", episode_length=20)
PAPER = resolve("paper-2uav", episode_length=20)


def _policy(folder: Path, env: EnvConfig = ENV) -> Path:
    torch.manual_seed(0)
    net = AgentMLP(NetSpec(n_agents=env.n_uavs, in_dim=env.state_dim, n_actions=env.n_actions, hidden=(8,)))
    path = folder / "p.policy.pt"
    save_policy(path, net, env, 1.0, {"label": "tiny"})
    return path


def _collect(folder: Path, behaviour: str, seed: int = 3, env: EnvConfig = ENV, **options: object) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    return collect_dataset(
        env,
        folder / "d.h5",
        behaviour,
        fraction=1.0,
        start=0.0,
        episodes=40,
        seed=seed,
        progress=False,
        **options,
    )


def test_the_existing_tiers_keep_their_bytes(tmp_path: Path) -> None:
    """The arrays of a random dataset at seed 7 (paper-2uav, 20-step episodes, 8 episodes, half from
    the midpoint), as the collector wrote them before the mixed tier (numpy only, so the same on
    every machine)."""
    path = collect_dataset(
        PAPER, tmp_path / "d.h5", "random", fraction=0.5, start=0.5, episodes=8, seed=7, progress=False
    )
    assert load_dataset(path).metadata["sha256"] == "857eeeb2b32ab9c5451ff1d25401160d5d3b893fac3c8d01d9d2aa3b0ab87c0f"


def test_mixed_draws_a_rate_per_episode_and_is_seeded(tmp_path: Path) -> None:
    policy = _policy(tmp_path)
    a = load_dataset(_collect(tmp_path / "a", "mixed", policy=policy))
    b = load_dataset(_collect(tmp_path / "b", "mixed", policy=policy))
    assert arrays_sha256(a.arrays()) == arrays_sha256(b.arrays()) and a.metadata == b.metadata
    beh = a.metadata["behaviour"]
    assert beh["name"] == "mixed" and beh["epsilon"] == 1.0 and "uniform in [0, epsilon]" in beh["epsilon_draw"]
    rates = mixed_epsilons(3, 40, 1.0)
    assert rates.min() >= 0.0 and rates.max() <= 1.0 and rates.std() > 0.2
    # the share of actions that differ from the policy's grows with the episode's rate
    greedy = load_policy(policy).act(a.observations)[:, 0]
    differ = (a.actions[:, 0] != greedy).reshape(40, ENV.episode_length).mean(axis=1)
    expected = rates * (1 - 1 / ENV.n_actions)  # a random action is the policy's with chance 1 / A
    assert np.corrcoef(differ, rates)[0, 1] > 0.9
    assert np.abs(differ - expected).mean() < 0.1
    c = load_dataset(_collect(tmp_path / "c", "mixed", seed=4, policy=policy))
    assert not np.array_equal(c.actions, a.actions)


def test_mixed_at_rate_zero_is_the_policy(tmp_path: Path) -> None:
    policy = _policy(tmp_path)
    mixed = load_dataset(_collect(tmp_path / "m", "mixed", policy=policy, epsilon=0.0))
    expert = load_dataset(_collect(tmp_path / "e", "expert", policy=policy, epsilon=0.0))
    for name, arr in mixed.arrays().items():
        assert arr.tobytes() == expert.arrays()[name].tobytes(), name


def test_mixed_needs_a_policy_and_a_rate_in_range(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="need a policy file"):
        _collect(tmp_path / "a", "mixed")
    with pytest.raises(ConfigError, match="epsilon"):
        _collect(tmp_path / "b", "mixed", policy=_policy(tmp_path), epsilon=1.5)


class _NoMixedStepper:
    """An env's stepping without per-episode rates (as the PettingZoo collector's)."""

    env_entry: dict[str, object] = {}

    def extra_options(self, behaviour: str) -> dict[str, int]:
        return {}

    def check_episodes(self, episodes: object) -> int:
        return 100

    def policy(self, source: object) -> tuple[object, dict[str, object]]:
        return (lambda obs: obs), {}


def test_mixed_is_refused_where_the_env_has_no_per_episode_rates(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="mixed is for the UAV grid world"):
        collect(_NoMixedStepper(), tmp_path / "d.h5", "mixed", episodes=10, policy="p.pt")  # type: ignore[arg-type]


def test_the_card_counts_risk_events(tmp_path: Path) -> None:
    ds = load_dataset(_collect(tmp_path / "r", "random", env=ENV))
    card = dataset_card(ds)
    events, in_region = ds.infos["risk_event"], ds.infos["in_risk_region"]
    assert card["risk_events"] == int(events.sum()) > 0
    assert card["risk_event_transitions"] == int(events.any(axis=1).sum())
    assert card["violation_transitions"] == int(in_region.any(axis=1).sum()) > card["risk_events"]
    assert card["violation_rate"] == pytest.approx(card["violation_transitions"] / ds.n_transitions)
    text = format_card(card)
    assert (
        f"risk events     {card['risk_events']} penalties drawn, in {card['risk_event_transitions']} transitions; "
        f"{card['violation_transitions']} transitions with a UAV in the risk region"
    ) in text
    old = {k: v for k, v in card.items() if k not in ("risk_events", "risk_event_transitions", "violation_transitions")}
    assert "risk events" not in format_card(old)  # a card stored before the counts still prints


def test_collect_cli_mixed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    policy = _policy(tmp_path)
    out = tmp_path / "m.h5"
    args = ["collect", "--scenario", "tradeoff-1uav-small", "--episode-length", "20", "--episodes", "10"]
    assert main([*args, "--out", str(out), "--behaviour", "mixed", "--policy", str(policy), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "behaviour       mixed (policy file p.policy.pt), epsilon per episode uniform in [0, 1]" in text
    assert "risk events" in text
    assert main([*args, "--out", str(tmp_path / "x.h5"), "--behaviour", "mixed"]) == 2
    assert "--policy: missing" in error_line(capsys)
    assert main([*args, "--out", str(tmp_path / "y.h5"), "--behaviour", "random", "--epsilon", "0.5"]) == 2
    assert "only for expert, medium and mixed" in error_line(capsys)
