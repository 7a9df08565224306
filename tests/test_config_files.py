"""``--config FILE`` of collect, train, sweep and reproduce: flags over the file over the defaults,
the example files, one-line errors that name the file, the table and the key, a run folder's
config.json and an output folder's sweep.json read back; and two leftovers (the dataset commands'
environment help, the rollout file's eval_seed)."""

from __future__ import annotations

import argparse
import json
import shlex
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from riskmarl.cli import build_parser, main
from riskmarl.cli.sweep import build_cells, command_line
from riskmarl.data import collect_dataset
from riskmarl.envs import get_preset
from riskmarl.io import atomic_write_json, read_metrics_csv
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.policy import save_policy

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "configs"
ENV = get_preset("paper-2uav").replace(episode_length=10)


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """60 random transitions (6 episodes of 10 steps) of the 2-UAV scenario."""
    out = tmp_path_factory.mktemp("data") / "random.h5"
    return collect_dataset(ENV, out, behaviour="random", fraction=1.0, start=0.0, episodes=6, seed=1, progress=False)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def parse(*argv: str | Path) -> argparse.Namespace:
    return build_parser().parse_args([str(a) for a in argv])


def error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.startswith("riskmarl: error: ") and err.count("\n") == 1, err
    return err.strip()


# ------------------------------------------------------------------------------ precedence
TRAIN_FILE = """
[train]
algo = "ma-ccqr"
dataset = "d.h5"
out = "runs/from-file"
epochs = 5
seed = 3
eval_seed = 777

[learner]
cql_alpha = 2
hidden = [32, 32]
"""


def test_a_flag_wins_over_the_file_and_the_file_over_the_defaults(tmp_path: Path) -> None:
    config = write(tmp_path / "t.toml", TRAIN_FILE)
    # --seed 0 equals the default (and is a cached small integer): it still wins over the file's 3.
    args = parse("train", "--seed", "0", "--config", config, "--epochs=2", "--out", "runs/flag")
    assert (args.seed, args.epochs, args.out, args.eval_seed) == (0, 2, "runs/flag", 777)
    assert (args.algo, args.dataset) == ("ma-ccqr", "d.h5")  # required flags given by the file
    assert args.cql_alpha == 2.0 and isinstance(args.cql_alpha, float) and args.hidden == [32, 32]
    assert not hasattr(args, "eval_episodes")  # in neither: the config's own default applies
    assert args.resume is False and args.no_progress is False  # the flags' defaults stay
    # an abbreviated flag is a typed flag too
    assert parse("train", "--conf", config, "--eval-s", "5").eval_seed == 5
    # without --config nothing changes
    plain = parse("train", "--algo", "ma-ciql", "--dataset", "x.h5", "--out", "r")
    assert not hasattr(plain, "seed") and not hasattr(plain, "config_sources") and plain.config is None


def test_a_flag_drops_the_files_value_of_the_flags_it_excludes(tmp_path: Path) -> None:
    config = write(tmp_path / "c.toml", '[collect]\nout = "from-file.h5"\nbehaviour = "random"\n')
    args = parse("collect", "--config", config, "--name", "toy/x-v0")
    assert (args.name, args.out, args.behaviour) == ("toy/x-v0", None, "random")
    args = parse("collect", "--config", config)
    assert (args.name, args.out) == (None, Path("from-file.h5"))


def test_required_flags_missing_from_both_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = write(tmp_path / "t.toml", "[train]\nepochs = 3\n")
    with pytest.raises(SystemExit) as exc:
        parse("train", "--config", config, "--out", "r")
    assert exc.value.code == 2
    assert "required: --algo, --dataset (as a flag or in" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse("collect", "--config", write(tmp_path / "c.toml", "[collect]\nseed = 1\n"))
    assert "one of the arguments --out --name is required" in capsys.readouterr().err


def test_sweep_set_entries_are_replaced_per_key(tmp_path: Path) -> None:
    config = write(
        tmp_path / "s.toml",
        '[sweep]\nalgos = ["ma-ccqr"]\nout = "o"\nset = {power_weight = [100, 500], fraction = 0.06}\n',
    )
    args = parse("sweep", "--config", config, "--set", "fraction=0.16,0.5", "--set", "cql_alpha=0,1")
    assert args.sets == ["power_weight=100,500", "fraction=0.16,0.5", "cql_alpha=0,1"]


# ------------------------------------------------------------------------------ the examples
EXPECTED: dict[str, tuple[list[str], dict[str, Any]]] = {
    "collect.toml": (
        ["collect"],
        {
            "scenario": "paper-3uav",
            "risk_penalty": 200.0,
            "out": Path("data/p3-6.h5"),
            "name": None,
            "behaviour": "online-dqn",
            "episodes": 300,
            "fraction": 0.06,
            "start": 0.5,
            "seed": 0,
            "dqn_lr": 1e-4,
            "dqn_epsilon_decay_steps": 10_000,
        },
    ),
    "collect-custom.toml": (
        ["collect"],
        {
            "scenario": "examples/configs/scenario-two-zones.toml",
            "p_risk": 0.2,
            "out": Path("data/two-zones-random.h5"),
            "behaviour": "random",
            "episodes": 50,
            "fraction": 1.0,
            "start": 0.0,
            "seed": 7,
        },
    ),
    "train.toml": (
        ["train"],
        {
            "algo": "ma-ccqr-cvar",
            "dataset": "data/p3-6.h5",
            "out": "runs/p3-6-ccqr-cvar",
            "epochs": 150,
            "seed": 0,
            "eval_episodes": 100,
            "select_by": "return_cvar",
            "tensorboard": False,
            "cql_alpha": 1.0,
            "risk_level": 0.15,
            "hidden": [256, 256],
        },
    ),
    "sweep.toml": (
        ["sweep"],
        {
            "algos": "ma-ccqr,ma-ccqr-cvar",
            "seeds": "0-4",
            "sets": ["power_weight=100,500,1000", "fraction=0.06,0.16"],
            "out": "results/sweep",
            "workers": 2,
            "summary": True,
            "scenario": "paper-2uav",
            "risk_penalty": 300.0,
            "epochs": 150,
            "eval_episodes": 100,
            "backend": "local",
        },
    ),
    "reproduce.toml": (
        ["reproduce"],
        {
            "experiment": "table3",
            "quick": True,
            "seeds": 3,
            "out": "results/quick-table3",
            "workers": 2,
            "epochs": 20,
            "eval_episodes": 50,
            "collect_episodes": None,
        },
    ),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_each_example_gives_the_expected_flags(name: str) -> None:
    command, expected = EXPECTED[name]
    args = parse(*command, "--config", EXAMPLES / name)
    assert {key: getattr(args, key) for key in expected} == expected


def test_every_example_file_is_tested() -> None:
    assert sorted(p.name for p in EXAMPLES.glob("*.toml")) == sorted([*EXPECTED, "scenario-two-zones.toml"])


def test_the_sweep_example_is_its_documented_command() -> None:
    from_file = build_cells(parse("sweep", "--config", EXAMPLES / "sweep.toml"))
    flags = parse(
        "sweep", "--algos", "ma-ccqr,ma-ccqr-cvar", "--seeds", "0-4", "--set", "power_weight=100,500,1000",
        "--set", "fraction=0.06,0.16", "--scenario", "paper-2uav", "--risk-penalty", "300", "--out", "results/sweep",
        "--epochs", "150", "--eval-episodes", "100",
    )  # fmt: skip
    assert [c.to_dict() for c in from_file] == [c.to_dict() for c in build_cells(flags)]
    assert len(from_file) == 60 and from_file[0].env == {"risk_penalty": 300.0, "power_weight": 100.0}


def test_the_custom_collect_example_resolves_its_scenario_file(monkeypatch: pytest.MonkeyPatch) -> None:
    from riskmarl.cli.common import scenario_from_args

    monkeypatch.chdir(EXAMPLES.parent.parent)
    env = scenario_from_args(parse("collect", "--config", EXAMPLES / "collect-custom.toml"))
    assert (env.n_uavs, env.grid_size, env.p_risk, len(env.risk_cells)) == (4, 12, 0.2, 15)


# ------------------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    ("command", "text", "message"),
    [
        (["train"], "[train]\nepochz = 3\n", "[train] epochz: unknown key (did you mean 'epochs'?); allowed: algo,"),
        (["train"], '[train]\nepochs = "ten"\n', "[train] epochs: 'ten' is not an integer"),
        (["train"], "[learner]\nhidden = [32, true]\n", "[learner] hidden[1]: True is not an integer"),
        (["train"], '[learner]\nmixing = "sum"\n', "[learner] mixing: 'sum' is not allowed; allowed: independent, vdn"),
        (["train"], "[learner]\nepochs = 3\n", "[learner] epochs: not a key of [learner] (did you "
         "mean [train] epochs?)"),
        (["train"], '[train]\nbehaviour = "random"\n', "[train] behaviour: not a setting of riskmarl train (it "
         "belongs in [collect] of riskmarl collect)"),
        (["train"], "[collect]\nseed = 1\n", "[collect]: not a table of riskmarl train (riskmarl collect takes it); "
         "allowed: [train], [learner]"),
        (["train"], "[scenario]\np_risk = 0.5\n", "[scenario]: not a table of riskmarl train (training and its test "
         "episodes use the dataset's scenario)"),
        (["train"], "[trian]\nepochs = 3\n", "[trian]: not a table of riskmarl train (did you mean [train]?)"),
        (["train"], "epochs = 3\n", "epochs: a key outside any table (did you mean [train] epochs?)"),
        (["train"], "[train\n", "not valid TOML"),
        (["collect"], '[collect]\nout = "a.h5"\nname = "toy/a-v0"\n', "[collect] out and [collect] name exclude "
         "each other"),
        (["collect"], "[collect]\nepisodes = 1.5\n", "[collect] episodes: 1.5 is not an integer"),
        (["collect"], '[collect]\nbehaviour = "greedy"\n', "[collect] behaviour: 'greedy' is not allowed; allowed: "),
        (["collect"], "[scenario]\nrisk_penalty = true\n", "[scenario] risk_penalty: True is not a number"),
        (["collect"], "[dqn]\nlearning_rate = 1e-3\n", "[dqn] learning_rate: unknown key"),
        (["sweep"], '[sweep]\nset = [1, 2]\n', "[sweep] set: [1, 2] is not a table"),
        (["sweep"], "[sweep]\nset = {power_weight = []}\n", "[sweep] set.power_weight: no value"),
        (["sweep"], "[sweep.set]\nfraction = 0.1\n[sweep.dqn]\nlr = 1\n", "[sweep] dqn: unknown key"),
        (["reproduce"], '[reproduce]\nexperiment = "fig9"\n', "[reproduce] experiment: 'fig9' is not allowed"),
        (["reproduce"], '[reproduce]\nseeds = "0-4"\n', "[reproduce] seeds: '0-4' is not an integer"),
    ],
)  # fmt: skip
def test_bad_files_are_one_line_errors_naming_file_table_and_key(
    command: list[str], text: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = write(tmp_path / "bad.toml", text)
    extra = ["--out", str(tmp_path / "o")] if command != ["reproduce"] else ["table3"]
    assert main([*command, "--config", str(config), *extra]) == 2
    line = error_line(capsys)
    assert str(config) in line and message in line


def test_a_value_refused_later_is_named_with_its_file(
    tmp_path: Path, dataset_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = write(tmp_path / "t.toml", f'[train]\nalgo = "ma-ciql"\ndataset = "{dataset_file}"\nepochs = 0\n')
    assert main(["train", "--config", str(config), "--out", str(tmp_path / "run")]) == 2
    assert f"{config}: [train] epochs: 0 is out of range; allowed: an integer >= 1" in error_line(capsys)
    # the same value given as a flag is named as before
    assert main(["train", "--config", str(config), "--out", str(tmp_path / "run"), "--epochs", "-1"]) == 2
    assert error_line(capsys) == "riskmarl: error: epochs: -1 is out of range; allowed: an integer >= 1"
    config = write(tmp_path / "c.toml", '[scenario]\nname = "paper-4uav"\n[collect]\nbehaviour = "random"\n')
    assert main(["collect", "--config", str(config), "--out", str(tmp_path / "d.h5")]) == 2
    assert f"{config}: [scenario] name: unknown name 'paper-4uav'" in error_line(capsys)
    assert not (tmp_path / "run").exists() and not (tmp_path / "d.h5").exists()


def test_missing_files_and_unknown_suffixes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--config", str(tmp_path / "none.toml"), "--out", "o"]) == 2
    assert "none.toml: no such file" in error_line(capsys)
    assert main(["train", "--config", str(write(tmp_path / "c.yaml", "")), "--out", "o"]) == 2
    assert "unknown suffix '.yaml'; allowed: a .toml or .json file" in error_line(capsys)


# ------------------------------------------------------------------------------ run folders
TINY = ["--hidden", "[16, 16]", "--epochs", "2", "--eval-episodes", "4", "--no-progress", "--no-tensorboard"]


def timeless(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in row.items() if k not in ("train_s", "eval_s")} for row in rows]


def test_a_run_folders_config_json_trains_the_same_run_again(
    tmp_path: Path, dataset_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first, again = tmp_path / "first", tmp_path / "again"
    flags = ["--algo", "ma-ccqr-cvar", "--dataset", str(dataset_file), "--seed", "3", "--cql-alpha", "0.5", *TINY]
    assert main(["train", *flags, "--out", str(first)]) == 0
    assert main(["train", "--config", str(first / "config.json"), "--out", str(again), "--no-progress"]) == 0
    capsys.readouterr()
    assert timeless(read_metrics_csv(again / "metrics.csv")) == timeless(read_metrics_csv(first / "metrics.csv"))
    recorded = [json.loads((d / "config.json").read_text())["train"] for d in (first, again)]
    assert recorded[0] == recorded[1] and recorded[0]["learner"]["cql_alpha"] == 0.5
    # flags still override the recorded settings
    args = parse("train", "--config", first / "config.json", "--out", "x", "--seed", "4", "--cql-alpha", "1")
    assert (args.seed, args.cql_alpha, args.epochs, args.risk_level) == (4, 1.0, 2, 0.15)


def test_a_run_config_json_belongs_to_train_only(
    tmp_path: Path, dataset_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    record = {"format": "riskmarl-run", "train": {"algo": "ma-ciql", "dataset": "d.h5", "epochs": 2, "learner": {}}}
    config = tmp_path / "config.json"
    atomic_write_json(config, record)
    assert main(["sweep", "--config", str(config)]) == 2
    assert "a run folder's config.json" in error_line(capsys)
    atomic_write_json(config, {**record, "train": {**record["train"], "future_field": 1}})
    assert main(["train", "--config", str(config), "--out", "o"]) == 2
    assert f"{config}: train.future_field: unknown key" in error_line(capsys)


# ------------------------------------------------------------------------------ sweep.json
@pytest.fixture
def recorded_sweeps(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """Every run_sweep call of `riskmarl sweep`: its cells and command, written to DIR/sweep.json as the
    real one writes them (nothing is trained)."""
    from riskmarl.experiments import sweep as sweep_module

    calls: list[dict[str, Any]] = []

    def record(cells: Any, out: Any, command: str | None = None, **kwargs: Any) -> Any:
        cells = [c.to_dict() for c in cells]
        Path(out).mkdir(parents=True, exist_ok=True)
        atomic_write_json(Path(out) / sweep_module.SWEEP_JSON, {"command": command, "cells": cells})
        calls.append({"cells": cells, "command": command, **kwargs})
        return sweep_module.SweepResult(Path(out), [], 0.0)

    monkeypatch.setattr(sweep_module, "run_sweep", record)
    return calls


def test_a_sweeps_sweep_json_repeats_the_sweep(
    tmp_path: Path, recorded_sweeps: list[dict[str, Any]], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sweep"
    config = write(
        tmp_path / "s.toml",
        f'[sweep]\nalgos = ["ma-ccqr", "ma-ccql"]\nseeds = [0, 2]\nout = "{out}"\nworkers = 3\n'
        '[sweep.set]\nfraction = [0.06, 0.16]\n[scenario]\nname = "paper-3uav"\nrisk_penalty = 300\n'
        "time_limit_is_terminal = false\n[train]\nepochs = 4\n",
    )
    assert main(["sweep", "--config", str(config), "--no-progress"]) == 0
    assert main(["sweep", "--config", str(out / "sweep.json"), "--no-progress"]) == 0
    first, again = recorded_sweeps
    assert first["cells"] == again["cells"] and first["command"] == again["command"]
    assert (first["workers"], again["workers"]) == (3, 3)
    assert len(first["cells"]) == 8 and first["cells"][0]["env"] == {
        "risk_penalty": 300.0, "time_limit_is_terminal": False
    }  # fmt: skip
    # flags override the recorded command
    assert main(["sweep", "--config", str(out / "sweep.json"), "--seeds", "5", "--no-progress"]) == 0
    assert {c["seed"] for c in recorded_sweeps[-1]["cells"]} == {5}
    capsys.readouterr()


def test_a_sweep_json_of_another_command_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    record = tmp_path / "sweep.json"
    atomic_write_json(record, {"command": "riskmarl reproduce table3 --quick --out x", "cells": []})
    assert main(["sweep", "--config", str(record)]) == 2
    assert "a `riskmarl reproduce` command, not a `riskmarl sweep` one (use riskmarl reproduce --config" in (
        error_line(capsys)
    )
    atomic_write_json(record, {"command": "riskmarl sweep --algos ma-ccqr --no-such-flag 3", "cells": []})
    assert main(["sweep", "--config", str(record)]) == 2
    assert "command: --no-such-flag is not a flag of riskmarl sweep" in error_line(capsys)
    atomic_write_json(record, {"command": "riskmarl sweep --algos ma-ccqr --seeds", "cells": []})
    assert main(["sweep", "--config", str(record)]) == 2
    assert "command: does not parse (argument --seeds: expected one argument)" in error_line(capsys)
    assert main(["train", "--config", str(record), "--out", "o"]) == 2
    assert "the sweep.json of a sweep or reproduce output folder" in error_line(capsys)


def test_a_reproductions_sweep_json_repeats_the_reproduction(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from riskmarl.experiments import reproduce as reproduce_module

    calls: list[dict[str, Any]] = []

    def record(experiment: str, out: str, **kwargs: Any) -> Any:
        Path(out).mkdir(parents=True, exist_ok=True)
        atomic_write_json(Path(out) / "sweep.json", {"command": kwargs["command"], "cells": []})
        calls.append({"experiment": experiment, "out": out, **kwargs})
        return reproduce_module.ReproduceResult(Path(out), Path(out) / "r.md", Path(out) / "r.html", {}, [], 0.0)

    monkeypatch.setattr(reproduce_module, "reproduce", record)
    out = tmp_path / "quick"
    flags = ["table3", "--quick", "--seeds", "2", "--epochs", "3", "--workers", "1", "--out", str(out), "--no-progress"]
    assert main(["reproduce", *flags]) == 0
    assert main(["reproduce", "--config", str(out / "sweep.json"), "--no-progress"]) == 0
    assert main(["reproduce", "fig4", "--config", str(out / "sweep.json"), "--no-progress"]) == 0
    capsys.readouterr()
    first, again, other = calls
    assert {**first, "progress": None} == {**again, "progress": None}
    assert (first["seeds"], first["epochs"], first["quick"]) == (2, 3, True)
    assert other["experiment"] == "fig4" and other["seeds"] == 2


# ------------------------------------------------------------------------------ leftovers
@pytest.mark.parametrize("action", ["check", "import"])
def test_the_dataset_environment_flags_show_no_preset_defaults(action: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["dataset", action, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "default: the --scenario preset's value" in text
    assert "(default 2)" not in text and "(default 100.0)" not in text  # n_uavs, risk_penalty of paper-2uav
    assert "FILE.toml" in text


def test_a_saved_rollout_names_its_seed_eval_seed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    policy = tmp_path / "policy.pt"
    save_policy(policy, AgentMLP(NetSpec(ENV.n_uavs, ENV.state_dim, ENV.n_actions, 1, (4,))), ENV, 1.0, {"seed": 3})
    target = tmp_path / "rollout.npz"
    assert main(["evaluate", str(policy), "--episodes", "2", "--seed", "41", "--save-rollout", str(target)]) == 0
    capsys.readouterr()
    with np.load(target) as data:
        assert int(data["eval_seed"]) == 41 and "seed" not in data.files


def test_command_line_of_a_sweep_records_the_fixed_environment() -> None:
    args = parse("sweep", "--algos", "ma-ccqr", "--out", "o", "--risk-penalty", "300", "--devices", "[[1, 2], [3, 4]]")
    line = command_line(args)
    assert line.endswith("--scenario paper-2uav --devices '[[1,2],[3,4]]' --risk-penalty 300.0")
    again = parse(*shlex.split(line)[1:])
    assert [c.to_dict() for c in build_cells(again)] == [c.to_dict() for c in build_cells(args)]


def test_the_documentation_shows_the_example_files_as_they_are() -> None:
    import re
    import tomllib

    doc = (EXAMPLES.parent.parent / "docs" / "config-files.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", doc, re.S)
    shown = {m.group(1): block for block in blocks if (m := re.match(r"# riskmarl \w+ --config (\S+)", block))}
    assert sorted(shown) == sorted(f"examples/configs/{name}" for name in EXPECTED)
    for path, block in shown.items():
        assert block == (EXAMPLES.parent.parent / path).read_text()
    for block in blocks:
        tomllib.loads(block)


def test_a_grid_of_list_values(tmp_path: Path) -> None:
    config = write(
        tmp_path / "s.toml",
        '[sweep]\nalgos = "ma-ccqr"\nout = "o"\n'
        "set = {devices = [[[1, 2], [3, 4]], [[5, 6]]], behaviour = ['random', 'online-dqn'], tensorboard = false}\n",
    )
    cells = build_cells(parse("sweep", "--config", config))
    assert [(c.env["devices"], c.data["behaviour"], c.learner["tensorboard"]) for c in cells] == [
        ([[1, 2], [3, 4]], "random", False),
        ([[1, 2], [3, 4]], "online-dqn", False),
        ([[5, 6]], "random", False),
        ([[5, 6]], "online-dqn", False),
    ]
