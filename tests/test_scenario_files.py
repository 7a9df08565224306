"""Scenario files: ``riskmarl scenario save`` / ``show``, ``--scenario FILE.toml`` wherever a
preset name is taken, a config file's ``[scenario]`` table, and errors naming the file and field."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from riskmarl.cli import build_parser, main
from riskmarl.cli.common import scenario_from_args
from riskmarl.cli.sweep import build_cells
from riskmarl.configs import field_docs
from riskmarl.data import load_dataset
from riskmarl.envs import PRESETS, EnvConfig, get_preset, resolve
from riskmarl.envs.config import rectangle
from riskmarl.envs.presets import load_scenario_file, preset_and_overrides

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "configs" / "scenario-two-zones.toml"


def error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.startswith("riskmarl: error: ") and err.count("\n") == 1, err
    return err.strip()


def save(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, *flags: str) -> Path:
    target = tmp_path / f"{name}.toml"
    assert main(["scenario", "save", name, str(target), *flags]) == 0
    assert f"wrote {target}" in capsys.readouterr().out
    return target


# ------------------------------------------------------------------------------ save and show
@pytest.mark.parametrize("preset", list(PRESETS))
def test_a_saved_preset_reads_back_as_the_preset(
    preset: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = save(tmp_path, capsys, preset)
    assert load_scenario_file(path) == get_preset(preset) == resolve(str(path))
    text = path.read_text()
    table = tomllib.loads(text)["scenario"]
    assert table["name"] == preset
    assert table["risk_rectangles"] == [{"x": [3, 6], "y": [2, 6]}] and "risk_cells" not in table
    assert table["devices"] == [list(c) for c in get_preset(preset).devices]
    for field, doc in field_docs(EnvConfig).items():  # every field, with its documentation as a comment
        assert field in table or field == "risk_cells"
        assert "# " + " ".join(doc.split()[:4]) in text
    assert preset_and_overrides(path) == (preset, {})


def test_overrides_are_saved_and_a_region_that_is_no_rectangle_as_cells(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = save(
        tmp_path, capsys, "paper-3uav", "--risk-penalty", "300", "--risk-cells", "[[1, 1], [2, 2]]", "--n-uavs", "2"
    )
    expected = get_preset("paper-3uav").replace(risk_penalty=300.0, risk_cells=((1, 1), (2, 2)), n_uavs=2)
    assert load_scenario_file(path) == expected
    table = tomllib.loads(path.read_text())["scenario"]
    assert table["risk_cells"] == [[1, 1], [2, 2]] and "risk_rectangles" not in table
    assert preset_and_overrides(path) == (
        "paper-3uav",
        {"n_uavs": 2, "risk_cells": [[1, 1], [2, 2]], "risk_penalty": 300.0},
    )
    # a saved file saved again (with one more override) keeps its preset and its fields
    again = tmp_path / "again.toml"
    assert main(["scenario", "save", str(path), str(again), "--p-risk", "0.5"]) == 0
    assert load_scenario_file(again) == expected.replace(p_risk=0.5)
    assert tomllib.loads(again.read_text())["scenario"]["name"] == "paper-3uav"


def test_show_prints_what_save_writes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = save(tmp_path, capsys, "paper-2uav", "--power-weight", "100")
    assert main(["scenario", "show", "paper-2uav", "--power-weight", "100"]) == 0
    assert capsys.readouterr().out == path.read_text()
    assert main(["scenario", "show", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == get_preset("paper-2uav").replace(power_weight=100.0).to_dict()


def test_save_refuses_what_it_should_not_write(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = save(tmp_path, capsys, "paper-2uav")
    assert main(["scenario", "save", "paper-2uav", str(path)]) == 2
    assert "exists; allowed: a new path, or pass --overwrite" in error_line(capsys)
    assert main(["scenario", "save", "paper-2uav", str(path), "--overwrite", "--n-uavs", "3"]) == 0
    capsys.readouterr()
    assert load_scenario_file(path).n_uavs == 3
    assert main(["scenario", "save", "paper-2uav", str(tmp_path / "s.json")]) == 2
    assert "does not end in .toml" in error_line(capsys)
    assert main(["scenario", "save", "paper-2uav", str(tmp_path / "no" / "s.toml")]) == 2
    assert "does not exist" in error_line(capsys)
    assert main(["scenario", "save", "paper-2uav", str(tmp_path / "bad.toml"), "--risk-penalty", "-1"]) == 2
    assert "risk_penalty: -1.0 is out of range" in error_line(capsys)
    assert not (tmp_path / "bad.toml").exists()


# ------------------------------------------------------------------------------ hand-written files
def test_a_hand_written_file_keeps_the_presets_other_fields(tmp_path: Path) -> None:
    path = tmp_path / "edited.toml"
    path.write_text(
        '[scenario]\nname = "paper-3uav"\ngrid_size = 12\np_risk = 1\n'
        "risk_cells = [[0, 0], [3, 2]]\n"
        "risk_rectangles = [{x = [3, 4], y = [2, 2]}, {x = [10, 11], y = [10, 11]}]\n"
    )
    env = load_scenario_file(path)
    assert env.grid_size == 12 and env.p_risk == 1.0 and isinstance(env.p_risk, float)
    assert env.devices == get_preset("paper-3uav").devices and env.n_uavs == 3
    # the cells first, then each rectangle's row by row, each cell once
    assert env.risk_cells == ((0, 0), (3, 2), (4, 2), *rectangle(10, 11, 10, 11))
    # without a name: paper-2uav
    path.write_text("[scenario]\nrisk_penalty = 7\n")
    assert load_scenario_file(path) == get_preset("paper-2uav").replace(risk_penalty=7.0)


def test_the_example_scenario_file() -> None:
    env = load_scenario_file(EXAMPLE)
    assert (env.n_uavs, env.n_devices, env.grid_size, env.episode_length, env.risk_penalty) == (4, 14, 12, 120, 250.0)
    assert env.risk_cells == (*rectangle(3, 5, 3, 4), *rectangle(7, 9, 6, 8))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[scenario]\nrisk_penalty = -5\n", "[scenario] risk_penalty: -5.0 is out of range; allowed: a number in [0"),
        ('[scenario]\np_risk = "high"\n', "[scenario] p_risk: 'high' is not a number"),
        ("[scenario]\nrisk_penality = 5\n", "[scenario] risk_penality: unknown key (did you mean 'risk_penalty'?)"),
        ("[scenario]\ndevices = [[1, 2], [3]]\n", "[scenario] devices[1]: [3] has 1 entries"),
        ("[scenario]\ndevices = [[1, 2], [30, 3]]\n", "[scenario] devices[1]: cell (30, 3) is outside the 10x10 grid"),
        ('[scenario]\nname = "paper-4uav"\n', "[scenario] name: 'paper-4uav' is not a preset (did you mean"),
        ('[scenario]\nname = "other.toml"\n', "[scenario] name: 'other.toml' is not a preset"),
        ("[scenario]\nrisk_rectangles = [{x = [3, 1], y = [0, 0]}]\n", "[scenario] risk_rectangles[0].x: [3, 1] is "
         "not a range of cells"),
        ("[scenario]\nrisk_rectangles = [{x = [0, 1]}]\n", "[scenario] risk_rectangles[0]: {'x': [0, 1]} is not a "
         "rectangle"),
        ("[scenario]\nrisk_rectangles = [{x = [0, 20], y = [0, 0]}]\n", "[scenario] risk_cells[10]: cell (10, 0) is "
         "outside the 10x10 grid"),
        ("[scenario]\n[collect]\nseed = 1\n", "collect: not part of a scenario file; allowed: only the table "
         "[scenario]"),
        ("n_uavs = 3\n", "n_uavs: not part of a scenario file"),
        ("", "no [scenario] table"),
        ("[scenario\n", "not valid TOML"),
    ],
)  # fmt: skip
def test_errors_in_a_scenario_file_name_the_file_and_the_field(
    text: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["demo", "--scenario", str(path), "--steps", "1"]) == 2
    line = error_line(capsys)
    assert str(path) in line and message in line


def test_a_missing_scenario_file_and_an_unknown_name(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["demo", "--scenario", str(tmp_path / "none.toml")]) == 2
    assert "none.toml: no such file" in error_line(capsys)
    assert main(["demo", "--scenario", "paper-3"]) == 2
    assert "known: paper-2uav, paper-3uav, or a scenario file FILE.toml" in error_line(capsys)


# ------------------------------------------------------------------------------ --scenario FILE
def test_collect_and_dataset_check_take_a_scenario_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = save(tmp_path, capsys, "paper-3uav", "--episode-length", "10", "--risk-penalty", "250")
    out = tmp_path / "d.h5"
    flags = ["--behaviour", "random", "--episodes", "2", "--fraction", "1", "--start", "0", "--no-progress"]
    assert main(["collect", "--scenario", str(path), "--p-risk", "0.3", *flags, "--out", str(out)]) == 0
    capsys.readouterr()
    assert load_dataset(out).env_config == load_scenario_file(path).replace(p_risk=0.3)
    assert main(["dataset", "check", str(out), "--scenario", str(path), "--p-risk", "0.3"]) == 0
    assert "OK: " in capsys.readouterr().out
    assert main(["dataset", "check", str(out), "--scenario", str(path)]) == 2
    assert "p_risk" in error_line(capsys)


def test_a_config_files_scenario_table_may_name_a_scenario_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = save(tmp_path, capsys, "paper-3uav")
    config = tmp_path / "collect.toml"
    config.write_text(f'[scenario]\nname = "{path}"\nrisk_penalty = 400\n[collect]\nout = "x.h5"\n')
    args = build_parser().parse_args(["collect", "--config", str(config), "--power-weight", "100"])
    assert scenario_from_args(args) == get_preset("paper-3uav").replace(risk_penalty=400.0, power_weight=100.0)
    config.write_text('[scenario]\nrisk_rectangles = [{x = [0, 1], y = [0, 0]}]\n[collect]\nout = "x.h5"\n')
    args = build_parser().parse_args(["collect", "--config", str(config)])
    assert scenario_from_args(args).risk_cells == ((0, 0), (1, 0))
    # a --risk-cells flag wins over the file's rectangles
    args = build_parser().parse_args(["collect", "--config", str(config), "--risk-cells", "[[5, 5]]"])
    assert scenario_from_args(args).risk_cells == ((5, 5),)


def test_a_sweep_records_a_scenario_file_as_its_preset_and_changes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = save(tmp_path, capsys, "paper-3uav", "--risk-penalty", "250", "--p-risk", "0.2")
    parser = build_parser()
    base = ["sweep", "--algos", "ma-ccqr", "--scenario", str(path), "--out", str(tmp_path / "o")]
    cells = build_cells(parser.parse_args([*base, "--set", "risk_penalty=100,300"]))
    # the swept field replaces the file's; the file's other change is fixed for every cell
    assert [(c.scenario, c.env) for c in cells] == [
        ("paper-3uav", {"p_risk": 0.2, "risk_penalty": 100.0}),
        ("paper-3uav", {"p_risk": 0.2, "risk_penalty": 300.0}),
    ]
    assert cells[0].env_config() == load_scenario_file(path).replace(risk_penalty=100.0)
    assert main([*base, "--set", "risk_penalty=100,300", "--risk-penalty", "5"]) == 2
    assert "risk_penalty: fixed for every cell (--risk-penalty) and swept (--set risk_penalty)" in error_line(capsys)
