"""Bad input gets a clear one-line error naming the field or agent, the value and what is allowed."""

from __future__ import annotations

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
        ({"p_risk": 1.5}, r"p_risk: 1.5 is not a probability; allowed: a number in \[0, 1\]"),
        ({"p_risk": -0.1}, "p_risk"),
        ({"n_uavs": 0}, r"n_uavs: 0 is out of range; allowed: an integer >= 1"),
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
    assert err == ["riskmarl: error: p_risk: 1.5 is not a probability; allowed: a number in [0, 1]"]
    assert main(["demo", "--scenario", "nope"]) == 2
    assert "known: paper-2uav, paper-3uav" in capsys.readouterr().err


def test_cli_demo_prints_a_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--steps", "4", "--seed", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split("|")[0].strip() == "t"
    assert [ln.split("|")[0].strip() for ln in lines[3:7]] == ["1", "2", "3", "4"]
    assert lines[-1].startswith("return over 4 steps:")
