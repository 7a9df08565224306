"""Named datasets: the registry folder, name syntax, ``collect --name``, name resolution in
``load_dataset`` and the commands, ``dataset list`` and ``dataset list --cache``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.data import load_dataset, registered_names, registered_path, resolve_dataset
from riskmarl.data.catalog import list_cache
from riskmarl.data.registry import DatasetName, dataset_root, dataset_source, parse_name
from riskmarl.errors import ConfigError, DatasetError

torch.set_num_threads(1)

#: A fast collection: 10 random episodes of 20 steps, all kept.
RANDOM = ["--behaviour", "random", "--episode-length", "20", "--episodes", "10", "--fraction", "1", "--start", "0"]


@pytest.fixture
def registry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty registry folder, set through RISKMARL_DATASETS; the working directory elsewhere."""
    root = tmp_path / "registry"
    monkeypatch.setenv("RISKMARL_DATASETS", str(root))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return root


def _collect(name: str, *extra: str) -> int:
    return main(["collect", "--name", name, *RANDOM, "--no-progress", *extra])


# ------------------------------------------------------------------------------------ names, root
def test_names_parse_and_bad_names_are_refused() -> None:
    assert parse_name("paper-3uav/online-dqn-6pct-v0") == DatasetName("paper-3uav", "online-dqn-6pct", 0)
    assert parse_name("a/b/x.y_z-v12") == DatasetName("a/b", "x.y_z", 12)
    assert parse_name("ns/foo-v1-v2") == DatasetName("ns", "foo-v1", 2)
    for bad in (
        "x-v0",
        "ns/x",
        "Ns/x-v0",
        "ns/x-v01",
        "ns/x-v",
        "../x-v0",
        "ns/../x-v0",
        "ns/.x-v0",
        "ns//x-v0",
        "/ns/x-v0",
        "ns/x-v0/",
        "ns/x y-v0",
        "ns/" + "x" * 250 + "-v0",
        "",
    ):
        with pytest.raises(ConfigError) as exc:
            parse_name(bad, "--name")
        text = str(exc.value)
        assert text.startswith("--name: ") and "NAMESPACE/NAME-vN" in text and "\n" not in text


def test_root_from_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RISKMARL_DATASETS", str(tmp_path / "reg"))
    assert dataset_root() == tmp_path / "reg"
    assert registered_path("ns/x-v3") == tmp_path / "reg" / "ns" / "x-v3" / "dataset.h5"
    monkeypatch.setenv("RISKMARL_DATASETS", "")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert dataset_root() == tmp_path / "home" / ".riskmarl" / "datasets"
    monkeypatch.delenv("RISKMARL_DATASETS")
    assert dataset_root() == tmp_path / "home" / ".riskmarl" / "datasets"


# ------------------------------------------------------------------------------------ collect --name
def test_collect_name_registers_and_names_resolve(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _collect("toy/random-v0") == 0
    out = capsys.readouterr().out
    path = registry / "toy" / "random-v0" / "dataset.h5"
    assert f"wrote {path}" in out and "registered as toy/random-v0" in out
    assert registered_names() == ["toy/random-v0"]
    assert resolve_dataset("toy/random-v0") == path
    ds = load_dataset("toy/random-v0")
    assert ds.n_transitions == 200 and ds.metadata["behaviour"]["name"] == "random"

    assert _collect("toy/random-v1", "--seed", "1") == 0
    assert registered_names() == ["toy/random-v0", "toy/random-v1"]
    # Without -vN: the highest registered version.
    assert resolve_dataset("toy/random") == registry / "toy" / "random-v1" / "dataset.h5"
    assert load_dataset("toy/random").metadata["seed"] == 1


def test_existing_path_wins_over_a_name(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _collect("toy/random-v0") == 0
    assert main(["collect", "--out", "other.h5", *RANDOM, "--seed", "5", "--no-progress"]) == 0
    local = Path("toy/random-v0")  # a file at the name's relative path, in the working directory
    local.parent.mkdir()
    shutil.copy("other.h5", local)
    assert resolve_dataset("toy/random-v0") == local
    assert load_dataset("toy/random-v0").metadata["seed"] == 5


def test_unknown_name_lists_close_names(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _collect("toy/random-v0") == 0
    with pytest.raises(DatasetError) as exc:
        load_dataset("toy/randon-v0")
    text = str(exc.value)
    assert "no such file" in text and str(registry) in text and "close names: toy/random-v0" in text
    assert "\n" not in text
    with pytest.raises(DatasetError, match="no such file"):
        resolve_dataset("data/missing.h5")
    capsys.readouterr()
    assert main(["dataset", "info", "toy/random-v9"]) == 2
    assert "close names: toy/random-v0" in error_line(capsys)


def test_overwrite_refused_without_the_flag(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _collect("toy/random-v0") == 0
    before = load_dataset("toy/random-v0").metadata["sha256"]
    capsys.readouterr()
    assert _collect("toy/random-v0", "--seed", "7") == 2
    line = error_line(capsys)
    assert "--name: toy/random-v0 is already registered" in line and "--overwrite" in line
    assert load_dataset("toy/random-v0").metadata["sha256"] == before
    assert _collect("toy/random-v0", "--seed", "7", "--overwrite") == 0
    assert load_dataset("toy/random-v0").metadata["seed"] == 7


def test_collect_name_errors(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _collect("Toy/random") == 2
    assert "--name: 'Toy/random' is not a dataset name" in error_line(capsys)
    with pytest.raises(SystemExit) as exc:  # argparse: --out and --name exclude each other
        main(["collect", "--name", "toy/x-v0", "--out", "x.h5", *RANDOM])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["collect", *RANDOM])  # one of them is required
    assert not registry.exists()


def test_a_replaced_entry_loses_the_old_behaviour_policy(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _collect("toy/random-v0") == 0
    stale = registry / "toy" / "random-v0" / "dataset.policy.pt"
    stale.write_bytes(b"the policy of the data that is replaced")
    assert _collect("toy/random-v0", "--overwrite") == 0
    assert not stale.exists()


# ------------------------------------------------------------------------------------ commands
def test_commands_accept_names(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _collect("toy/random-v0") == 0
    capsys.readouterr()
    assert main(["dataset", "check", "toy/random-v0"]) == 0
    assert capsys.readouterr().out.startswith("OK: toy/random-v0: 200 transitions")
    assert main(["dataset", "info", "toy/random-v0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["transitions"] == 200


def test_train_cli_accepts_a_name_and_records_it(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _collect("toy/random-v0") == 0
    args = ["train", "--algo", "ma-ciql", "--dataset", "toy/random-v0", "--out", "run", "--epochs", "1"]
    assert main([*args, "--eval-episodes", "2", "--no-tensorboard", "--no-progress"]) == 0
    info = json.loads(Path("run/config.json").read_text())
    assert info["train"]["dataset"] == "toy/random-v0"
    source = info["dataset_source"]
    assert source["name"] == "toy/random-v0"
    assert source["path"] == str(registry / "toy" / "random-v0" / "dataset.h5")
    assert info["dataset_sha256"] == load_dataset(source["path"]).metadata["sha256"]


def test_dataset_source_of_paths_and_unknown_text(registry: Path) -> None:
    assert dataset_source("nowhere.h5") == {"given": "nowhere.h5", "name": None, "path": None}
    Path("d.h5").write_bytes(b"")
    assert dataset_source("d.h5") == {"given": "d.h5", "name": None, "path": str(Path("d.h5").absolute())}


# ------------------------------------------------------------------------------------ dataset list
def test_list_text_and_json(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dataset", "list"]) == 0
    assert "no datasets registered in" in capsys.readouterr().out
    assert _collect("toy/random-v0") == 0
    assert _collect("toy/three-v0", "--scenario", "paper-3uav", "--risk-penalty", "300") == 0
    capsys.readouterr()
    assert main(["dataset", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"2 datasets in {registry}:"
    assert lines[1].split() == [
        "NAME",
        "SCENARIO",
        "BEHAVIOUR",
        "TRANSITIONS",
        "EPISODES",
        "RETURN",
        "CVaR_0.15",
        "SIZE",
    ]
    first, second = lines[2], lines[3]
    assert first.startswith("toy/random-v0") and "paper-2uav episode_length=20" in first
    assert "random 100 % from 0 %" in first and " 200 " in first and " 10 " in first and "KiB" in first
    assert second.startswith("toy/three-v0") and "paper-3uav episode_length=20 risk_penalty=300" in second

    assert main(["dataset", "list", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert listing["root"] == str(registry)
    card = listing["datasets"][0]
    assert card["name"] == "toy/random-v0" and card["transitions"] == 200 and card["episodes"] == 10
    ds = load_dataset("toy/random-v0")
    returns = ds.infos["test_reward"].reshape(10, 20).astype("float64").sum(axis=1) / 1000
    assert card["return_mean"] == pytest.approx(returns.mean())
    assert card["return_cvar"] == pytest.approx(np.sort(returns)[:2].mean())  # the worst ceil(0.15 * 10) = 2
    assert card["size_bytes"] == (registry / "toy" / "random-v0" / "dataset.h5").stat().st_size


def test_list_shows_an_invalid_entry(registry: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _collect("toy/random-v0") == 0
    path = registry / "toy" / "random-v0" / "dataset.h5"
    path.write_bytes(path.read_bytes()[:2000])
    capsys.readouterr()
    assert main(["dataset", "list"]) == 0
    out = capsys.readouterr().out
    assert "toy/random-v0" in out and "invalid: " in out and str(path) in out


# ------------------------------------------------------------------------------------ --cache
def _fake_cache(tmp_path: Path) -> Path:
    """A sweep folder whose cache has two entries with records of fields the listing does not know,
    one folder without a record (a collection in progress) and a lock file."""
    sweep = tmp_path / "sweep"
    assert _collect("toy/a-v0") == 0
    assert _collect("toy/b-v0", "--risk-penalty", "300", "--seed", "4") == 0
    for key, name, record in (
        ("0123abcd", "a-v0", {"recipe": {"behaviour": "random", "knob": 1}, "made_by": "test", "file": "dataset.h5"}),
        ("4567ef01", "b-v0", {"recipe": {"behaviour": "random", "knob": 2}, "made_by": "test"}),
    ):
        entry = sweep / "datasets" / key
        entry.mkdir(parents=True)
        shutil.copy(registered_path(f"toy/{name}"), entry / "dataset.h5")
        (entry / "key.json").write_text(json.dumps(record))
    (sweep / "datasets" / "89abcdef").mkdir()
    (sweep / "datasets" / "0123abcd.lock").write_text("")
    return sweep


def test_list_cache(registry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sweep = _fake_cache(tmp_path)
    capsys.readouterr()
    assert main(["dataset", "list", "--cache", str(sweep)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0] == f"2 cache entries in {sweep / 'datasets'}:"
    assert lines[2].startswith("0123abcd") and "paper-2uav episode_length=20" in lines[2]
    assert lines[3].startswith("4567ef01") and "risk_penalty=300" in lines[3]
    assert "89abcdef" not in out
    shared = out.split("shared by all 2 entries:\n", 1)[1]
    assert 'made_by="test"' in shared.splitlines()[0] and 'recipe.behaviour="random"' in shared.splitlines()[0]
    assert "0123abcd other parameters (key.json):\n" in out and "recipe.knob=1" in out and "recipe.knob=2" in out

    assert main(["dataset", "list", "--cache", str(sweep / "datasets"), "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert [e["hash"] for e in listing["entries"]] == ["0123abcd", "4567ef01"]
    first = listing["entries"][0]
    assert first["record"] == {"recipe": {"behaviour": "random", "knob": 1}, "made_by": "test", "file": "dataset.h5"}
    assert first["transitions"] == 200 and first["path"] == str(sweep / "datasets" / "0123abcd" / "dataset.h5")
    assert [e["hash"] for e in list_cache(sweep)] == ["0123abcd", "4567ef01"]


def test_list_cache_errors(registry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dataset", "list", "--cache", str(tmp_path / "nowhere")]) == 2
    assert "is not a folder" in error_line(capsys)
    (tmp_path / "plain").mkdir()
    assert main(["dataset", "list", "--cache", str(tmp_path / "plain")]) == 2
    assert "holds no dataset cache" in error_line(capsys)
    broken = tmp_path / "broken" / "datasets" / "ffff0000"
    broken.mkdir(parents=True)
    (broken / "key.json").write_text("{not json")
    assert main(["dataset", "list", "--cache", str(tmp_path / "broken")]) == 0
    out = capsys.readouterr().out
    assert "ffff0000" in out and "invalid: " in out and "unreadable" in out
