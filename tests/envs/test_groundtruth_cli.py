"""``riskmarl scenario groundtruth``: the exact policies' table, and its JSON."""

from __future__ import annotations

import json

import pytest

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.envs import get_preset
from riskmarl.groundtruth import enumerate_states, evaluate_exact, solve


def test_the_table_of_the_small_trade_off_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenario", "groundtruth", "tradeoff-1uav-small", "--episodes", "200", "--seed", "3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("ground truth of tradeoff-1uav-small: 1597 states x 15 joint actions, gamma 0.99")
    assert lines[1].split("  ")[0] == "objective" and "violations %" in lines[1]
    mean, mean_sim, cvar, cvar_sim = lines[2:6]
    assert mean.split()[0] == "mean" and mean.split()[4] == "20.00" and cvar.split()[4] == "0.00"
    assert mean_sim.split()[0] == "simulated" and len(mean_sim.split()) == 5  # no CVaR column
    assert cvar_sim.split()[3] == "0.00"
    assert lines[-1] == "simulated: 200 episodes of the real env (seed 3); their CVaR is not estimated"


def test_json_gives_the_exact_rows(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["scenario", "groundtruth", "tradeoff-1uav-small", "--objective", "cvar:0.5", "--gamma", "0.95", "--json"]
    assert main([*args, "--risk-penalty", "20"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "tradeoff-1uav-small with risk_penalty = 20.0"
    assert out["gamma"] == 0.95 and out["horizon"] == "episode" and out["penalty"]["risk_penalty"] == 20.0
    (row,) = out["policies"]
    env = get_preset("tradeoff-1uav-small").replace(risk_penalty=20.0)
    space = enumerate_states(env)
    expected = evaluate_exact(space, solve(space, "cvar:0.5", gamma=0.95))
    assert row["objective"] == "cvar:0.5" and "simulated" not in row
    for key, value in expected.items():
        assert row[key] == pytest.approx(value), key


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["paper-2uav"], "groundtruth: positions x AoI vectors do not fit"),
        (["tradeoff-1uav-small", "--objective", "wang:0.5"], "allowed: mean or cvar:ALPHA"),
        (["tradeoff-1uav-small", "--gamma", "1.5"], "gamma"),
        (["tradeoff-1uav-small", "--episodes", "-1"], "--episodes"),
        (["tradeoff-2uav"], "groundtruth:"),
    ],
)
def test_bad_input_is_one_line(flags: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenario", "groundtruth", *flags]) == 2
    assert message in error_line(capsys)
