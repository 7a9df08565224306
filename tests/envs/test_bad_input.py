"""Bad input gets a clear one-line error naming the field or agent, the value and what is allowed."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from riskmarl.cli import main
from riskmarl.envs import EnvConfig, make, make_vector
from riskmarl.envs.config import rectangle
from riskmarl.errors import ActionError, ConfigError, RiskmarlError


def test_action_outside_range_vector() -> None:
    env = make_vector(num_envs=4)
    env.reset(seed=0)
    actions = np.zeros((4, 2), dtype=np.int64)
    actions[2, 1] = 55
    with pytest.raises(ActionError, match=r"uav_1 \(episode 2\): 55 is outside \[0, 55\)"):
        env.step(actions)
    actions[2, 1] = -1
    with pytest.raises(ActionError, match="-1 is outside"):
        env.step(actions)


def test_action_outside_range_adapter() -> None:
    env = make()
    env.reset(seed=0)
    with pytest.raises(ActionError, match=r"action of uav_1: 99 is outside \[0, 55\)"):
        env.step({"uav_0": 0, "uav_1": 99})
    with pytest.raises(ActionError, match="no action for uav_1"):
        env.step({"uav_0": 0})
    with pytest.raises(ActionError, match="unknown agent 'uav_7'"):
        env.step({"uav_0": 0, "uav_1": 0, "uav_7": 0})
    with pytest.raises(ActionError, match="not an integer"):
        env.step({"uav_0": 0.5, "uav_1": 0})


def test_wrong_actions_shape() -> None:
    env = make_vector(num_envs=4)
    env.reset(seed=0)
    with pytest.raises(ActionError, match=r"expected shape \(4, 2\) \(episodes, UAVs\), found shape \(4,\)"):
        env.step(np.zeros(4, dtype=np.int64))
    with pytest.raises(ActionError, match="expected integers"):
        env.step(np.full((4, 2), 0.5))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"devices": ((3, 1), (10, 2))}, r"devices\[1\]: cell \(10, 2\) is outside the 10x10 grid"),
        ({"risk_cells": ((3, -1),)}, r"risk_cells\[0\]: cell \(3, -1\) is outside the 10x10 grid"),
        ({"risk_cells": rectangle(0, 9, 0, 9)}, "risk region covers all 100 cells"),
        ({"p_risk": 1.5}, r"p_risk: 1.5 is out of range; allowed: a number in \[0, 1\]"),
        ({"p_risk": -0.1}, "p_risk"),
        ({"n_uavs": 0}, r"n_uavs: 0 is out of range; allowed: an integer in \[1, 64\]"),
        ({"devices": ()}, "no device"),
        ({"devices": ((1, 1), (1, 1))}, "more than one device"),
        ({"power_weight": float("nan")}, "power_weight"),
    ],
)
def test_bad_config_values(overrides: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        EnvConfig(**overrides)  # type: ignore[arg-type]


def test_unknown_scenario_lists_known_names() -> None:
    with pytest.raises(ConfigError, match=r"unknown name 'paper-4uav'.*known: paper-2uav, paper-3uav"):
        make_vector("paper-4uav")


def test_unknown_override_field() -> None:
    with pytest.raises(ConfigError, match=r"p_rsk: unknown field of EnvConfig \(did you mean 'p_risk'\?\)"):
        make(p_rsk=0.2)


def test_step_before_reset_and_bad_seed() -> None:
    env = make_vector(num_envs=2)
    with pytest.raises(RiskmarlError, match="before reset"):
        env.step(np.zeros((2, 2), dtype=np.int64))
    with pytest.raises(RiskmarlError, match="seed"):
        env.reset(seed=-3)
    with pytest.raises(RiskmarlError, match="positions"):
        env.reset(seed=0, options={"positions": [[10, 0], [0, 0]]})


def test_cli_reports_bad_input_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--p-risk", "1.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["riskmarl: error: p_risk: 1.5 is out of range; allowed: a number in [0, 1]"]
    assert main(["demo", "--scenario", "nope"]) == 2
    assert "known: paper-2uav, paper-3uav" in capsys.readouterr().err


def test_cli_demo_prints_a_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--steps", "4", "--seed", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    head = next(i for i, ln in enumerate(lines) if "|" in ln)  # below the scenario line and the action legend
    assert lines[head].split("|")[0].strip() == "t"
    assert [ln.split("|")[0].strip() for ln in lines[head + 2 : head + 6]] == ["1", "2", "3", "4"]
    assert lines[-1].startswith("return over 4 steps:")


# ------------------------------------------------------------------------------ non-finite and huge values
def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("riskmarl: error: "), err
    return lines[0]


@pytest.mark.parametrize(
    ("flag", "value", "field"),
    [
        ("--devices", "[[NaN, 1]]", "devices[0]"),
        ("--devices", "[[3, 1], [1e400, 2]]", "devices[1]"),
        ("--risk-cells", "[[4, NaN]]", "risk_cells[0]"),
        ("--risk-cells", "[[4, -Infinity]]", "risk_cells[0]"),
        ("--risk-cells", "[[4, 1e400]]", "risk_cells[0]"),
    ],
)
def test_cli_nan_and_inf_cells(flag: str, value: str, field: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", flag, value]) == 2
    line = _one_error_line(capsys)
    assert field in line and "finite" in line


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--uav-height-m", "1e300", r"uav_height_m: 1e\+300 is out of range; allowed: a number in \[0, 20000\]"),
        ("--aoi-max", "1e20", r"aoi_max: 100000000000000000000 is out of range; allowed: an integer in \[1, 1000000\]"),
        ("--aoi-max", "100000000000000000000", r"aoi_max: .* is out of range"),
        ("--move-cells", "1e20", r"move_cells: .* allowed: an integer in \[0, 10\] \(at most grid_size\)"),
        ("--grid-size", "100000", r"grid_size: 100000 is out of range; allowed: an integer in \[1, 1000\]"),
        ("--n-uavs", "100000000", r"n_uavs: 100000000 is out of range; allowed: an integer in \[1, 64\]"),
        ("--episode-length", "1000000000000", r"episode_length: .* is out of range"),
        ("--cell-size-m", "1e300", r"cell_size_m: .* is out of range"),
        ("--bandwidth-hz", "1e-300", r"bandwidth_hz: .* is out of range"),
        ("--packet-bits", "1e300", r"packet_bits: .* is out of range"),
        ("--channel-gain-1m", "1e-300", r"channel_gain_1m: .* is out of range"),
        ("--power-weight", "1e308", r"power_weight: .* is out of range"),
        ("--noise-power-w", "1e30", r"noise_power_w: .* is out of range"),
        ("--risk-penalty", "1e300", r"risk_penalty: .* is out of range"),
    ],
)
def test_cli_upper_bounds(flag: str, value: str, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--steps", "2", flag, value]) == 2
    line = _one_error_line(capsys)
    assert re.search(message, line), line


def test_bounds_that_combine_fields() -> None:
    with pytest.raises(ConfigError, match=r"packet_bits / bandwidth_hz: 1000 bits per hertz is out of range"):
        EnvConfig(packet_bits=1e9, bandwidth_hz=1e6)
    with pytest.raises(ConfigError, match=r"grid_size x grid_size x \(M \+ 1\): 1000 x 1000 x 1001 power-table"):
        EnvConfig(grid_size=1000, devices=[(i, 0) for i in range(1000)])
    # Every field within its own bound, but the worst step cost overflows float32 (datasets).
    extreme = {"uav_height_m": 2e4, "cell_size_m": 1e4, "channel_gain_1m": 1e-12, "noise_power_w": 1e-3}
    with pytest.raises(ConfigError, match=r"worst step cost .* is out of range"):
        EnvConfig(grid_size=1000, power_weight=1e9, packet_bits=64e6, **extreme)
    with pytest.raises(ConfigError, match=r"devices: 1001 devices; allowed: at most 1000"):
        EnvConfig(grid_size=100, devices=[(i % 100, i // 100) for i in range(1001)])
    with pytest.raises(ConfigError, match=r"risk_cells: 1000001 cells; allowed: at most 1000\^2"):
        EnvConfig(risk_cells=[(1, 1)] * (1000**2 + 1))
    big = EnvConfig(n_uavs=64, grid_size=1000, devices=[(i, i) for i in range(30)], episode_length=100_000)
    assert big.state_dim == 2 * 64 + 30  # the bounds themselves are allowed


@pytest.mark.timeout(60)
def test_evaluate_and_collect_episode_bounds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from riskmarl.nets import AgentMLP, NetSpec
    from riskmarl.policy import save_policy

    env = EnvConfig(episode_length=5)
    policy = tmp_path / "p.pt"
    save_policy(policy, AgentMLP(NetSpec(n_agents=2, in_dim=14, n_actions=55, hidden=(8,))), env)
    assert main(["evaluate", str(policy), "--episodes", "1000000000"]) == 2
    line = _one_error_line(capsys)
    pattern = r"episodes: 1000000000 test episodes need about .* of memory; allowed: an integer in \[1, \d+\]"
    assert re.search(pattern, line)
    out = tmp_path / "d.h5"
    assert main(["collect", "--behaviour", "random", "--episodes", "1000000000", "--out", str(out)]) == 2
    pattern = r"episodes: 1000000000 episodes of 100 steps need about .*; allowed: an integer in"
    assert re.search(pattern, _one_error_line(capsys))
    assert list(tmp_path.iterdir()) == [policy]
