"""The CLI's user-facing details: help that states the profiles and the real defaults, advice in
the caller's own terms, seeds and overrides named apart, natural sort order, boolean flag pairs,
a closed pipe, a readable end of training, the dataset card's two returns, the demo's actions."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import pytest
import torch

from riskmarl.cli import build_parser, main
from riskmarl.cli.demo import action_text
from riskmarl.cli.reproduce import PROFILE_TEXT, epilog
from riskmarl.cli.sweep import build_cells
from riskmarl.configs import parse_value
from riskmarl.data import collect_dataset, dataset_card, format_card, load_dataset
from riskmarl.data.card import TEAM_RETURN_LABEL, TEST_RETURN_LABEL
from riskmarl.envs import EnvConfig, get_preset
from riskmarl.errors import ConfigError
from riskmarl.experiments.registry import FULL, QUICK, Profile, frontier_episodes
from riskmarl.experiments.spec import CellSpec
from riskmarl.experiments.summary import natural_key
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.policy import save_policy
from riskmarl.runfolder import CLI_OPTIONS, RunFolder, refusals_name
from riskmarl.training import TrainConfig, train, train_config

ENV = get_preset("paper-2uav").replace(episode_length=10)


@pytest.fixture(autouse=True)
def _one_thread() -> Any:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """60 random transitions (6 episodes of 10 steps) of the 2-UAV scenario."""
    out = tmp_path_factory.mktemp("data") / "random.h5"
    return collect_dataset(ENV, out, behaviour="random", fraction=1.0, start=0.0, episodes=6, seed=1, progress=False)


@pytest.fixture
def policy_file(tmp_path: Path) -> Path:
    """An untrained expected-value network on ENV, trained (says its metadata) with seed 3."""
    path = tmp_path / "policy.pt"
    net = AgentMLP(NetSpec(ENV.n_uavs, ENV.state_dim, ENV.n_actions, 1, (4,)))
    save_policy(path, net, ENV, 1.0, {"algo": "ma-dcqn", "seed": 3})
    return path


def subparser(name: str) -> argparse.ArgumentParser:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]  # type: ignore[no-any-return]


def help_of(capsys: pytest.CaptureFixture[str], *command: str) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main([*command, "--help"])
    assert exit_info.value.code == 0
    return capsys.readouterr().out


# ------------------------------------------------------------------------ 1. reproduce --help
def profile_entry(text: str, label: str) -> str:
    """The entry ``label`` of the help's "profiles" section, as one line."""
    section = text[text.index("\nprofiles") :]
    match = re.search(rf"^  {re.escape(label)} +(.*?)(?=^  \S|^\S|\Z)", section, re.M | re.S)
    assert match, f"no profile entry {label!r} in:\n{section}"
    return " ".join(match.group(1).split())


def numbers_in(entry: str) -> dict[str, Any]:
    """What a profile entry states, read back from its text."""

    def one(pattern: str) -> str:
        found = re.search(pattern, entry)
        assert found, f"{pattern!r} not in {entry!r}"
        return found.group(1)

    scale = re.search(r"dataset fractions x ([\d.]+)", entry)
    return {
        "epochs": int(one(r"(\d+) epochs")),
        "eval_episodes": int(one(r"(\d+) test episodes after each")),
        "seeds": int(one(r"(\d+) training seeds")),
        "collect_episodes": int(one(r"from (\d+) episodes of online-DQN experience")),
        "epsilon_decay_steps": int(one(r"decays over ([\d,]+) steps").replace(",", "")),
        "fraction_scale": float(scale.group(1)) if scale else 1.0,
        "power_weights": tuple(float(w) for w in one(r"lambda of Figs\. 5 and 8: ([\d., ]+?)[;,] [a-z]").split(", ")),
        "frontier": int(one(r"the frontier: (\d+) test episodes per run and measure")),
    }


def expected(profile: Profile) -> dict[str, Any]:
    return {
        "epochs": profile.epochs,
        "eval_episodes": profile.eval_episodes,
        "seeds": profile.seeds,
        "collect_episodes": profile.collect_episodes,
        "epsilon_decay_steps": profile.epsilon_decay_steps or 10_000,  # None: the DQN's default
        "fraction_scale": profile.fraction_scale,
        "power_weights": profile.power_weights,
        "frontier": frontier_episodes(profile),
    }


def test_reproduce_help_states_the_profiles_as_they_are(capsys: pytest.CaptureFixture[str]) -> None:
    text = help_of(capsys, "reproduce")
    quick, full = profile_entry(text, "--quick"), profile_entry(text, "full")
    assert numbers_in(quick) == expected(QUICK)
    assert numbers_in(full) == expected(FULL)
    assert "(6 % -> 30 %, 16 % -> 50 %)" in quick and "at most 50 %" in quick
    assert "(the DQN's default)" in full and "(6 %, 16 %)" in full
    assert f"(default {FULL.seeds}; with --quick {QUICK.seeds})" in " ".join(text.split())


def test_every_profile_field_is_described() -> None:
    assert set(PROFILE_TEXT) == {f.name for f in fields(Profile)} - {"name"}


def test_the_help_follows_the_profile_objects() -> None:
    other = replace(
        QUICK,
        epochs=7,
        eval_episodes=3,
        seeds=4,
        collect_episodes=11,
        epsilon_decay_steps=1234,
        fraction_scale=2.0,
        power_weights=(42.0, 4200.0),
    )
    entry = profile_entry(epilog(FULL, other), "--quick")
    assert numbers_in(entry) == expected(other)
    assert "x 2, at most 50 %" in entry and "(6 % -> 12 %, 16 % -> 32 %)" in entry


# ------------------------------------------------------------------------ 2. advice in the caller's terms
def tiny_config(dataset: Path) -> TrainConfig:
    return train_config("ma-ccql", dataset, epochs=1, eval_episodes=2, hidden=[8], tensorboard=False)


def test_python_callers_get_keywords_and_the_cli_its_flags(
    dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    train(tiny_config(dataset_file), out, progress=False)
    with pytest.raises(ConfigError) as refused:
        train(tiny_config(dataset_file), out, progress=False)
    message = str(refused.value)
    assert "allowed: resume=True to continue it, overwrite=True to replace it, or another out_dir" in message
    assert "--" not in message
    flags = ["--algo", "ma-ccql", "--dataset", str(dataset_file), "--out", str(out), "--epochs", "1"]
    assert main(["train", *flags, "--eval-episodes", "2", "--hidden", "[8]", "--no-tensorboard"]) == 2
    err = capsys.readouterr().err
    assert "allowed: --resume to continue it, --overwrite to replace it, or another --out" in err
    assert "=True" not in err
    with pytest.raises(ConfigError, match=r"the same config with resume=True, overwrite=True to replace it"):
        train(replace(tiny_config(dataset_file), seed=9), out, resume=True, progress=False)


def test_the_run_folder_takes_the_callers_options(tmp_path: Path) -> None:
    old, new = {"dataset_sha256": "a" * 64}, "b" * 64
    with pytest.raises(ConfigError, match=r"allowed: the run's dataset, or overwrite=True$"):
        RunFolder(tmp_path).check_dataset(old, new, "d.h5")
    with pytest.raises(ConfigError, match=r"allowed: the run's dataset, or --overwrite$"):
        RunFolder(tmp_path, options=CLI_OPTIONS).check_dataset(old, new, "d.h5")
    with refusals_name(CLI_OPTIONS), pytest.raises(ConfigError, match=r"or --overwrite$"):
        RunFolder(tmp_path).check_dataset(old, new, "d.h5")
    with pytest.raises(ConfigError, match=r"or overwrite=True$"):  # the context is over
        RunFolder(tmp_path).check_dataset(old, new, "d.h5")


# ------------------------------------------------------------------------ 3. and 5. evaluate: seeds, overrides
def test_evaluate_names_the_test_seed_and_the_training_seed_apart(
    policy_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["evaluate", str(policy_file), "--episodes", "3", "--seed", "5", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert (out["eval_seed"], out["train_seed"]) == (5, 3) and "seed" not in out
    assert out["overrides"] == {} and captured.err == ""
    assert main(["evaluate", str(policy_file), "--episodes", "3", "--seed", "5"]) == 0
    text = capsys.readouterr().out
    assert "train_seed 3" in text and "3 test episodes, eval_seed 5 (environment seeds 5 .. 7)" in text
    assert not re.search(r"\bseed 3\b", text)


def test_evaluate_names_its_overrides(policy_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["evaluate", str(policy_file), "--episodes", "3", "--p-risk", "0.5", "--risk-penalty", "300"]
    assert main([*args, "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == (
        "riskmarl: evaluating with overrides: p_risk 0.5 (policy's scenario: 0.1), "
        "risk_penalty 300 (policy's scenario: 100)\n"
    )
    assert json.loads(captured.out)["overrides"] == {
        "p_risk": {"value": 0.5, "policy": 0.1},
        "risk_penalty": {"value": 300.0, "policy": 100.0},
    }


def test_override_flags_show_no_misleading_default() -> None:
    env_fields = {f.name for f in fields(EnvConfig)}
    evaluate = [a for a in subparser("evaluate")._actions if a.dest in env_fields]
    assert len(evaluate) == len(env_fields)
    assert all("(default" not in (a.help or "") for a in evaluate), [a.help for a in evaluate if "(default" in a.help]
    learner = [a for a in subparser("train")._actions if a.dest in ("lr", "n_quantiles", "risk_level")]
    assert learner and all("(default" not in (a.help or "") for a in learner)
    demo = {a.dest: a.help for a in subparser("demo")._actions}  # here the default is the preset's: shown
    assert demo["n_uavs"] is not None and demo["n_uavs"].endswith("(default 2)")


# ------------------------------------------------------------------------ 4. summarize: natural order
def test_natural_key() -> None:
    names = ["ma-ccqr-iqn", "ma-ccqr-cvar", "ma-ccqr", "ma-ccql", ""]
    assert sorted(names, key=natural_key) == ["ma-ccql", "ma-ccqr", "ma-ccqr-cvar", "ma-ccqr-iqn", ""]
    assert sorted([1000.0, 100.0, 500.0], key=natural_key) == [100.0, 500.0, 1000.0]
    assert sorted(["1000", "100", "500", "2.5"], key=natural_key) == ["2.5", "100", "500", "1000"]
    assert sorted(["p10", "p9"], key=natural_key) == ["p9", "p10"]


def fake_sweep(out: Path, algos: list[str], weights: list[float]) -> None:
    """Finished cells (seed 0) of every algorithm and lambda, without training."""
    for algo in algos:
        for weight in weights:
            cell = CellSpec(algo=algo, seed=0, env={"power_weight": weight}, name_keys=("power_weight",))
            run = out / "runs" / cell.name
            run.mkdir(parents=True)
            (run / "cell.json").write_text(json.dumps(cell.to_dict()))
            (run / "summary.json").write_text("{}")
            (run / "metrics.csv").write_text(
                "epoch,return_avg,return_cvar,violations_pct,sum_aoi,sum_power_w\n1,-1,-2,3,40,0.5\n"
            )


def test_summarize_sorts_numbers_by_value_and_names_before_their_extensions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fake_sweep(tmp_path, ["ma-ccqr-cvar", "ma-ccqr", "ma-ccqr-iqn"], [1000.0, 100.0, 500.0])
    assert main(["summarize", str(tmp_path)]) == 0
    rows = [line.split("|")[1:3] for line in capsys.readouterr().out.splitlines() if line.startswith("| ma-")]
    order = [(algo.strip(), float(weight)) for algo, weight in rows]
    assert order == [(a, w) for a in ("ma-ccqr", "ma-ccqr-cvar", "ma-ccqr-iqn") for w in (100.0, 500.0, 1000.0)]
    csv_lines = (tmp_path / "summary.csv").read_text().splitlines()[1:]
    assert [line.split(",")[1] for line in csv_lines[:3]] == ["ma-ccqr"] * 3


# ------------------------------------------------------------------------ 6. boolean flag pairs
def test_boolean_fields_are_flag_pairs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    base = ["train", "--algo", "ma-ccqr", "--dataset", "d.h5", "--out", "o"]
    assert parser.parse_args([*base, "--no-tensorboard"]).tensorboard is False
    assert parser.parse_args([*base, "--tensorboard", "--optimizer-reset-per-batch"]).tensorboard is True
    assert parser.parse_args([*base, "--optimizer-reset-per-batch"]).optimizer_reset_per_batch is True
    assert not hasattr(parser.parse_args(base), "tensorboard")  # not given: the config's value
    assert parser.parse_args(["demo", "--no-time-limit-is-terminal"]).time_limit_is_terminal is False
    with pytest.raises(SystemExit):
        parser.parse_args([*base, "--tensorboard", "false"])  # the old form is refused by argparse
    capsys.readouterr()
    text = " ".join(help_of(capsys, "train").split())
    assert "--tensorboard, --no-tensorboard" in text and "{true,false}" not in text
    # --set keeps its key=value form
    assert parse_value(TrainConfig, "tensorboard", "false") is False
    args = parser.parse_args(
        ["sweep", "--algos", "ma-ccqr", "--set", "optimizer_reset_per_batch=true,false", "--out", str(tmp_path)]
    )
    assert [c.learner["optimizer_reset_per_batch"] for c in build_cells(args)] == [True, False]


# ------------------------------------------------------------------------ 7. a closed pipe
def test_a_closed_stdout_ends_the_command_quietly(dataset_file: Path) -> None:
    child = subprocess.Popen(
        [sys.executable, "-m", "riskmarl.cli", "dataset", "info", str(dataset_file), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert child.stdout is not None and child.stderr is not None
    child.stdout.close()  # the reader leaves before the command has printed anything
    err = child.stderr.read().decode()
    assert child.wait(timeout=120) == 0 and err == ""


class ClosedPipe:
    def write(self, text: str) -> int:
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self) -> None:
        raise BrokenPipeError(32, "Broken pipe")


def test_a_closed_stdout_in_process(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    assert main(["algos"]) == 0
    assert main(["--version"]) == 0  # argparse's own output (then SystemExit) is covered too


# ------------------------------------------------------------------------ 8. the end of training
def test_train_prints_a_readable_summary_and_json_on_request(
    dataset_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    flags = ["train", "--algo", "ma-ccql", "--dataset", str(dataset_file), "--out", str(run), "--epochs", "2"]
    flags += ["--eval-episodes", "2", "--hidden", "[8]", "--no-tensorboard", "--no-progress"]
    assert main(flags) == 0
    text = capsys.readouterr().out
    summary = json.loads((run / "summary.json").read_text())
    assert "{" not in text  # no raw JSON line
    assert "final (epoch 2)" in text and f"best (epoch {summary['best']['epoch']}, highest return_avg)" in text
    assert "return / 1000" in text and "CVaR_0.15 / 1000" in text and f"{summary['final']['return_avg']:.4f}" in text
    assert f"run folder: {run} " in text and f"policy:     {run / 'policy.pt'} " in text
    assert re.search(r"^time: +training [\d.]+ s, evaluation [\d.]+ s over 2 epochs$", text, re.M)
    assert main([*flags, "--resume", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads((run / "summary.json").read_text())


# ------------------------------------------------------------------------ 9. the dataset card's returns
def test_the_card_says_which_return_is_the_papers(dataset_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    card = dataset_card(load_dataset(dataset_file))
    assert card["behaviour_return"]["label"] == TEST_RETURN_LABEL == "test return (the paper's)"
    assert card["team_return"]["label"] == TEAM_RETURN_LABEL == "team return (training reward)"
    assert {"mean", "cvar_0.15", "min", "max", "units", "description"} <= set(card["behaviour_return"])
    lines = format_card(card).splitlines()
    test_line = next(line for line in lines if TEST_RETURN_LABEL in line)
    team_line = next(line for line in lines if TEAM_RETURN_LABEL in line)
    assert f"mean {card['behaviour_return']['mean']:.4f}" in test_line
    assert f"mean {card['team_return']['mean']:.4f}" in team_line
    assert main(["dataset", "info", str(dataset_file), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["behaviour_return"]["label"] == TEST_RETURN_LABEL


# ------------------------------------------------------------------------ 10. the demo's actions
def test_demo_actions_describe_themselves(capsys: pytest.CaptureFixture[str]) -> None:
    m = ENV.n_devices
    assert action_text(5 * m, ENV) == "none:hover"
    assert action_text(5 * 9 + 1, ENV) == "d9:+x"
    assert [action_text(a, ENV) for a in range(1, 5)] == ["d0:+x", "d0:-x", "d0:+y", "d0:-y"]
    assert main(["demo", "--steps", "3", "--move-cells", "1"]) == 0
    out = capsys.readouterr().out
    assert "dK = serves device K (0 .. 9), none = serves no device" in out
    assert "then the move: hover, +x, -x, +y, -y (by 1 cell, clipped to the grid)" in out
    actions = [line.split("|")[2].split() for line in out.splitlines() if re.match(r" +\d+ \|", line)]
    assert len(actions) == 3 and all(re.fullmatch(r"(d\d|none):(hover|[+-][xy])", a) for row in actions for a in row)
