"""The trade-off scenarios (docs/scenarios.md): entering the risk region pays in the mean, not in the tail."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from riskmarl.cli import main
from riskmarl.envs import PRESETS, EnvConfig, get_preset, make_vector, resolve
from riskmarl.envs.config import rectangle
from riskmarl.envs.dynamics import power_table, risk_mask
from riskmarl.envs.presets import (
    PAPER_2UAV_DEVICES,
    PAPER_3UAV_DEVICES,
    TRADEOFF_CVAR_LEVEL,
    TRADEOFF_PRESETS,
    load_scenario_file,
    named_scenarios,
    preset_and_overrides,
)
from riskmarl.errors import ConfigError


def test_the_paper_presets_are_unchanged() -> None:
    assert list(PRESETS) == ["paper-2uav", "paper-3uav"]
    assert PRESETS["paper-2uav"] == EnvConfig(n_uavs=2, devices=PAPER_2UAV_DEVICES, risk_penalty=100.0)
    assert PRESETS["paper-3uav"] == EnvConfig(n_uavs=3, devices=PAPER_3UAV_DEVICES, risk_penalty=200.0)
    assert EnvConfig() == EnvConfig(
        n_uavs=2, devices=PAPER_2UAV_DEVICES, grid_size=10, power_weight=500.0, aoi_max=100, episode_length=100,
        risk_cells=rectangle(3, 6, 2, 6), p_risk=0.1, risk_penalty=100.0, move_cells=2,
    )  # fmt: skip


@pytest.mark.parametrize("name", list(TRADEOFF_PRESETS))
def test_a_trade_off_scenario_resolves_by_name(name: str) -> None:
    assert get_preset(name) is TRADEOFF_PRESETS[name] == resolve(name) == named_scenarios()[name]
    assert resolve(name, risk_penalty=20.0).risk_penalty == 20.0


def _saving_in_region(env: EnvConfig) -> float:
    """The smallest saving, over the devices inside the region, of serving a device from the best
    region cell instead of the best cell outside: lambda (P_out - P_in)."""
    power = power_table(env)[..., : env.n_devices] * env.power_weight  # [G, G, M]
    mask = risk_mask(env)
    gain = power[~mask].min(axis=0) - power[mask].min(axis=0)  # [M]
    return float(gain[gain > 0].min())


def _saving_across_the_wall(env: EnvConfig) -> float:
    """The small scenario's: the far device (4, 2) served from the wall's centre (2, 2) instead of
    from the best cell on the near side of the wall (x < 2)."""
    power = power_table(env)[..., 1] * env.power_weight  # [G, G]
    return float(power[:2].min() - power[2, 2])


SAVINGS = {
    "tradeoff-1uav-small": _saving_across_the_wall,
    "tradeoff-2uav-small": _saving_in_region,
    "tradeoff-2uav": _saving_in_region,
}


def test_every_trade_off_scenario_has_its_saving() -> None:
    assert set(SAVINGS) == set(TRADEOFF_PRESETS)


@pytest.mark.parametrize("name", list(TRADEOFF_PRESETS))
def test_the_saving_lies_between_the_mean_and_the_cvar_penalty(name: str) -> None:
    env, a = get_preset(name), TRADEOFF_CVAR_LEVEL
    s = SAVINGS[name](env)
    assert env.p_risk * env.risk_penalty < s < env.risk_penalty * min(env.p_risk, a) / a


def test_the_paper_scenario_has_no_device_served_better_from_its_region() -> None:
    paper = get_preset("paper-2uav")
    power = power_table(paper)[..., : paper.n_devices]
    assert (power[risk_mask(paper)].min(axis=0) >= power[~risk_mask(paper)].min(axis=0)).all()


def test_the_documented_numbers() -> None:
    env = get_preset("tradeoff-1uav-small")
    power = power_table(env) * env.power_weight
    assert power[2, 2, 1] == pytest.approx(3.1) and power[1, 2, 1] == pytest.approx(6.2)
    assert _saving_across_the_wall(env) == pytest.approx(3.1)
    big = get_preset("tradeoff-2uav")
    assert _saving_in_region(big) == pytest.approx(2.48)
    assert set(big.devices) & set(big.risk_cells) == {(4, 4), (5, 4)}
    two = get_preset("tradeoff-2uav-small")
    power = power_table(two)[..., 0] * two.power_weight  # the centre device (2, 2)
    assert (power[2, 2], power[2, 1], power[2, 0]) == pytest.approx((0.62, 1.24, 3.1))
    assert _saving_in_region(two) == pytest.approx(2.48)


def test_the_small_scenario_starts_outside_its_wall() -> None:
    env = get_preset("tradeoff-1uav-small")
    vec = make_vector(env, num_envs=500)
    obs, _ = vec.reset(seed=0)
    cells = {(int(x), int(y)) for x, y in obs[:, :2].astype(int)}
    assert cells == {(x, y) for x in range(5) for y in range(5)} - set(env.risk_cells)


def test_an_unknown_name_lists_the_trade_off_scenarios() -> None:
    with pytest.raises(ConfigError, match=r"tradeoff-1uav-small, tradeoff-2uav-small, tradeoff-2uav"):
        get_preset("tradeoff-3uav")
    with pytest.raises(ConfigError, match=r"did you mean 'tradeoff-2uav'"):
        get_preset("tradeof-2uav")


@pytest.mark.parametrize("name", list(TRADEOFF_PRESETS))
def test_a_saved_trade_off_scenario_reads_back(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.toml"
    assert main(["scenario", "save", name, str(path)]) == 0
    assert load_scenario_file(path) == get_preset(name)
    assert tomllib.loads(path.read_text())["scenario"]["name"] == name
    assert preset_and_overrides(path) == (name, {})
    edited = tmp_path / "e.toml"
    edited.write_text(f'[scenario]\nname = "{name}"\nrisk_penalty = 30.0\n')
    assert preset_and_overrides(edited) == (name, {"risk_penalty": 30.0})
    capsys.readouterr()
    assert main(["scenario", "show", name, "--json"]) == 0
    shown = capsys.readouterr().out
    assert json.loads(shown)["power_weight"] == get_preset(name).power_weight
