"""An env reference stored in a file (a dataset's, a policy file's, a run's) never chooses code to
run: it is imported only when the user names the same env (--env) or opts in (--trust-env).

Each hostile file names ``subprocess:run`` with ``{"args": ["touch", MARKER]}`` or ``os:system``
with ``{"command": "touch MARKER"}``; every command must refuse it in one line before anything is
imported, so the marker never appears."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from pz_policy_helpers import saved_run

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.data.pz_collect import collect_pz_dataset
from riskmarl.envs import ref as ref_module
from riskmarl.envs.env_frames import rgb_env
from riskmarl.envs.pz import EnvRef, PZEnvSpec, UntrustedEnvError, is_trusted, spec_from_cli, trust_env

FLAG = "flag_env:FlagEnv"


@pytest.fixture(autouse=True)
def _fresh_trust(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The test envs importable, and a process that has trusted no env yet (as a new command)."""
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    monkeypatch.setattr(ref_module, "_TRUSTED", set())
    monkeypatch.delenv(ref_module.TRUST_ENV_VAR, raising=False)
    yield


def _untrust() -> None:
    ref_module._TRUSTED.clear()


def _hostile_refs(marker: Path) -> list[dict[str, object]]:
    return [
        {"import_path": "subprocess:run", "kwargs": {"args": ["touch", str(marker)]}},
        {"import_path": "os:system", "kwargs": {"command": f"touch {marker}"}},
    ]


@pytest.fixture
def flag_dataset(tmp_path: Path) -> Path:
    """A real dataset of the tiny flag env, collected as the user would (then trust forgotten)."""
    path = tmp_path / "flag.h5"
    collect_pz_dataset(spec_from_cli(FLAG), path, "random", fraction=1.0, start=0.0, episodes=4, seed=0,
                       progress=False)
    _untrust()
    return path


def _rewrite_dataset_ref(src: Path, dst: Path, ref: dict[str, object]) -> Path:
    """A copy of ``src`` whose metadata names ``ref`` (both checksums of the metadata kept valid)."""
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "r+") as f:
        meta = json.loads(bytes(f.attrs["metadata"]).decode())
        meta["env"]["ref"] = ref
        text = json.dumps(meta, sort_keys=True, separators=(",", ":")).encode()
        f.attrs["metadata"] = np.bytes_(text)
        f.attrs["metadata_sha256"] = np.bytes_(hashlib.sha256(text).hexdigest().encode())
    return dst


def _rewrite_policy_ref(policy: Path, ref: dict[str, object]) -> None:
    blob = torch.load(policy, weights_only=True)
    blob["env"]["ref"] = ref
    torch.save(blob, policy)


@pytest.fixture
def flag_run(tmp_path: Path) -> Path:
    run = saved_run(tmp_path / "run", spec_from_cli(FLAG))
    _untrust()
    return run


# ------------------------------------------------------------------------------ the trust set
def test_a_reference_read_from_a_file_is_not_trusted_and_resolving_it_imports_nothing(tmp_path: Path) -> None:
    marker = tmp_path / "MARKER"
    for data in _hostile_refs(marker):
        ref = EnvRef.from_dict(data)
        assert not is_trusted(ref)
        with pytest.raises(UntrustedEnvError, match=r"--env .* or --trust-env"):
            ref.make()
        with pytest.raises(UntrustedEnvError):
            ref.with_kwargs(render_mode="rgb_array").make()  # adding kwargs gains no trust
        assert not is_trusted(ref)
    assert not marker.exists()
    parsed = EnvRef.parse(FLAG)
    assert is_trusted(parsed) and is_trusted(EnvRef.from_dict(parsed.to_dict()))  # the user named it
    trust_env("os:getcwd")
    assert is_trusted(EnvRef.from_dict({"import_path": "os:getcwd", "kwargs": {}}))
    assert "os:getcwd" in ref_module.os.environ[ref_module.TRUST_ENV_VAR].split(",")  # for the workers


def test_env_frames_do_not_launder_trust(tmp_path: Path) -> None:
    marker = tmp_path / "MARKER"
    spec = PZEnvSpec.from_dict({**spec_from_cli(FLAG).to_dict(), "ref": _hostile_refs(marker)[0]})
    with pytest.raises(UntrustedEnvError):
        rgb_env(spec)
    assert not marker.exists()


# ------------------------------------------------------------------------------ every command refuses
@pytest.mark.parametrize("which", [0, 1], ids=["subprocess.run", "os.system"])
def test_train_sweep_and_dataset_commands_on_a_hostile_dataset(
    which: int, flag_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    marker = tmp_path / "MARKER"
    ref = _hostile_refs(marker)[which]
    bad = _rewrite_dataset_ref(flag_dataset, tmp_path / "bad.h5", ref)
    train = ["train", "--algo", "ma-bc", "--dataset", str(bad), "--out", str(tmp_path / "run"), "--epochs", "1"]
    assert main([*train, "--eval-episodes", "1", "--no-progress", "--no-tensorboard"]) == 2
    line = error_line(capsys)
    assert f"names the env {ref['import_path']}" in line and "--env" in line and "--trust-env" in line
    assert not (tmp_path / "run").exists()
    assert main([*train, "--env", FLAG]) == 2  # another env than the file's: refused, nothing imported
    assert "is not the env of" in error_line(capsys)
    out = tmp_path / "sweep"
    assert main(["sweep", "--dataset", str(bad), "--algos", "ma-bc", "--out", str(out), "--no-progress"]) == 2
    assert "--trust-env" in error_line(capsys)
    assert not out.exists()
    # reading the file does not import its env
    assert main(["dataset", "info", str(bad)]) == 0
    assert main(["dataset", "check", str(bad)]) == 0
    capsys.readouterr()
    assert not marker.exists()


@pytest.mark.parametrize("which", [0, 1], ids=["subprocess.run", "os.system"])
def test_evaluate_frontier_and_render_of_a_hostile_policy(
    which: int, flag_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    marker = tmp_path / "MARKER"
    _rewrite_policy_ref(flag_run / "policy.pt", _hostile_refs(marker)[which])
    for target in (flag_run, flag_run / "policy.pt"):
        assert main(["evaluate", str(target), "--episodes", "2"]) == 2
        assert "--trust-env" in error_line(capsys)
    assert main(["frontier", str(flag_run), "--episodes", "2", "--out", str(tmp_path / "fr")]) == 2
    assert "--trust-env" in error_line(capsys)
    assert main(["render", str(flag_run), "--out", str(tmp_path / "e.gif")]) == 2
    assert "--trust-env" in error_line(capsys)
    assert main(["evaluate", str(flag_run), "--episodes", "2", "--env", FLAG]) == 2
    assert "is not the env of" in error_line(capsys)
    assert not marker.exists()


# ------------------------------------------------------------------------------ the two ways out
def test_the_same_env_named_with_env_or_the_opt_in_runs_the_commands(
    flag_dataset: Path, flag_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    train = ["train", "--algo", "ma-bc", "--dataset", str(flag_dataset), "--epochs", "1", "--eval-episodes", "1"]
    train += ["--no-progress", "--no-tensorboard", "--json"]
    assert main([*train, "--out", str(tmp_path / "r0")]) == 2  # a fresh process: not trusted yet
    assert "--trust-env" in error_line(capsys)
    assert main([*train, "--out", str(tmp_path / "r1"), "--env", FLAG]) == 0
    _untrust()
    assert main([*train, "--out", str(tmp_path / "r2"), "--trust-env"]) == 0
    _untrust()
    assert main([*train, "--out", str(tmp_path / "r3"), "--env", FLAG, "--env-kwargs", '{"length": 9}']) == 2
    assert "is not the env of" in error_line(capsys)
    _untrust()
    assert main(["evaluate", str(flag_run), "--episodes", "2"]) == 2
    assert "--trust-env" in error_line(capsys)
    assert main(["evaluate", str(flag_run), "--episodes", "2", "--env", FLAG, "--json"]) == 0
    _untrust()
    assert main(["evaluate", str(flag_run), "--episodes", "2", "--trust-env", "--json"]) == 0
    _untrust()
    out = tmp_path / "fr"
    assert main(["frontier", str(flag_run), "--risk", "mean", "--episodes", "2", "--out", str(out), "--env", FLAG]) == 0
    assert (out / "frontier.csv").is_file()


def test_sweep_workers_trust_the_dataset_env_the_user_named(
    flag_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sweep"
    args = ["sweep", "--dataset", str(flag_dataset), "--algos", "ma-bc", "--out", str(out), "--epochs", "1"]
    assert main([*args, "--eval-episodes", "1", "--no-progress", "--workers", "1", "--env", FLAG]) == 0
    rows = (out / "cells.csv").read_text().splitlines()
    assert len(rows) == 2 and ",done," in rows[1]  # the spawned worker imported the env: it was named
