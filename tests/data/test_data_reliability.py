"""Reliability faults of collection, dataset files and evaluation, each driven end to end.

Every test here failed before its fix: data loss of the behaviour policy file, datasets whose
arrays live outside the file (external storage, virtual datasets, external links), escape codes
and huge strings in metadata reaching the terminal, NaN / inf cells in a file's env_config, a
full disk during ``collect``, the checks of ``evaluate --save-rollout`` and its format dispatch.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import torch

import riskmarl.cli.evaluate as cli_evaluate
import riskmarl.training
from riskmarl.cli import main
from riskmarl.data import behaviour_policy_path, collect_dataset, load_dataset
from riskmarl.data.dataset import INFO_ARRAYS, MAIN_ARRAYS
from riskmarl.envs import resolve
from riskmarl.errors import DatasetError
from riskmarl.nets import AgentMLP, NetSpec
from riskmarl.policy import QPolicy, save_policy

torch.set_num_threads(1)

SMALL = ["--episode-length", "10", "--episodes", "4", "--no-progress"]
ONLINE = [*SMALL, "--dqn-learning-starts", "20", "--dqn-hidden", "[8]"]
ENV = resolve("paper-2uav", episode_length=10)


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("riskmarl: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rel") / "d.h5"
    return collect_dataset(ENV, out, "random", fraction=0.5, start=0.0, episodes=4, seed=1, progress=False)


@pytest.fixture
def copy(dataset_file: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "copy.h5"
    shutil.copy(dataset_file, dst)
    return dst


def _rewrite_metadata_text(path: Path, edit: Callable[[str], str]) -> None:
    """Edit the metadata JSON text and keep its own checksum right."""
    with h5py.File(path, "a") as f:
        text = edit(f.attrs["metadata"].decode()).encode()
        f.attrs["metadata"] = np.bytes_(text)
        f.attrs["metadata_sha256"] = np.bytes_(hashlib.sha256(text).hexdigest().encode())


def _edit_metadata(path: Path, edit: Callable[[dict[str, Any]], None]) -> None:
    def change(text: str) -> str:
        meta = json.loads(text)
        edit(meta)
        return json.dumps(meta, sort_keys=True, separators=(",", ":"))

    _rewrite_metadata_text(path, change)


# ------------------------------------------------------------------------------ collect: data loss
def test_collect_refuses_an_existing_policy_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "pol"
    folder.mkdir()
    policy = folder / "x.policy.pt"
    policy.write_bytes(b"a policy trained for a week")
    assert main(["collect", "--out", str(folder / "x.h5"), *ONLINE]) == 2
    line = _error_line(capsys)
    assert str(policy) in line and "--overwrite" in line
    assert policy.read_bytes() == b"a policy trained for a week"
    assert sorted(p.name for p in folder.iterdir()) == ["x.policy.pt"]


def test_collect_overwrite_replaces_dataset_and_policy(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.h5"
    with h5py.File(out, "w") as f:  # an old dataset and policy file of riskmarl's (their format tags)
        f.attrs["format"] = np.bytes_(b"riskmarl-dataset")
    torch.save({"format": "riskmarl-policy"}, behaviour_policy_path(out))
    assert main(["collect", "--out", str(out), "--overwrite", *ONLINE]) == 0
    assert load_dataset(out).metadata["behaviour"]["policy_file"] == "x.policy.pt"
    assert torch.load(behaviour_policy_path(out), weights_only=True)["format"] == "riskmarl-policy"


def test_collect_writes_no_policy_when_the_dataset_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The dataset is written first: a failure there leaves no new policy file either."""
    original = h5py.Group.create_dataset

    def failing(self: h5py.Group, *args: Any, **kwargs: Any) -> Any:
        if args and args[0] == "rewards":
            raise KeyboardInterrupt  # killed mid-write
        return original(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    out = tmp_path / "x.h5"
    with pytest.raises(KeyboardInterrupt):
        collect_dataset(ENV, out, episodes=4, progress=False, learning_starts=20, hidden=(8,))
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------ collect: full disk
def _enospc(*args: object, **kwargs: object) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("where", ["dataset", "policy"])
def test_collect_full_disk_keeps_existing_files(
    where: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "x.h5"
    assert main(["collect", "--out", str(out), "--seed", "1", *ONLINE]) == 0
    policy = behaviour_policy_path(out)
    before = out.read_bytes(), policy.read_bytes()
    capsys.readouterr()
    if where == "dataset":  # the HDF5 write of the arrays hits the full disk
        original = h5py.Group.create_dataset

        def full(self: h5py.Group, *args: Any, **kwargs: Any) -> Any:
            if args and args[0] == "infos/penalty":
                _enospc()
            return original(self, *args, **kwargs)

        monkeypatch.setattr(h5py.Group, "create_dataset", full)
    else:  # the flush of a finished temporary hits it (delayed allocation reports ENOSPC at fsync)
        monkeypatch.setattr(os, "fsync", _enospc)
    assert main(["collect", "--out", str(out), "--seed", "2", "--overwrite", *ONLINE]) == 2
    line = _error_line(capsys)
    assert "no space left on the device" in line and "intact" in line
    assert (out.read_bytes(), policy.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.h5", "x.policy.pt"]


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    """A 256 KiB tmpfs (needs root and mount; skipped elsewhere)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode(errors='replace').strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def test_collect_on_a_real_full_disk(tiny_disk: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tiny_disk / "r.h5"
    args = ["collect", "--behaviour", "random", "--episode-length", "20", "--no-progress", "--out", str(out)]
    assert main([*args, "--episodes", "10", "--fraction", "0.5"]) == 0
    before = out.read_bytes()
    capsys.readouterr()
    # 100 x 20 steps at ~160 bytes each do not fit beside the old file on 256 KiB.
    assert main([*args, "--episodes", "100", "--fraction", "1", "--start", "0", "--overwrite"]) == 2
    assert "no space left on the device" in _error_line(capsys)
    assert out.read_bytes() == before
    assert [p.name for p in tiny_disk.iterdir()] == ["r.h5"]


# ------------------------------------------------------------------------------ arrays outside the file
def _raw_arrays(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        return {name: f[name][()] for name in [*MAIN_ARRAYS, *(f"infos/{k}" for k in INFO_ARRAYS)]}


def _assert_refused(path: Path, capsys: pytest.CaptureFixture[str], *words: str) -> None:
    with pytest.raises(DatasetError) as exc:
        load_dataset(path)
    message = str(exc.value)
    assert "\n" not in message and str(path) in message
    for word in words:
        assert word in message, message
    for action in ("check", "info"):
        assert main(["dataset", action, str(path)]) == 2
        line = _error_line(capsys)
        assert all(word in line for word in words), line


def test_external_storage_is_refused(copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # The arrays' bytes live in another local file (the attack would point it at /etc/passwd);
    # here they are the true values, so that every other check, the checksum included, passes.
    rewards = _raw_arrays(copy)["rewards"]
    outside = tmp_path / "outside.bin"
    outside.write_bytes(rewards.astype("<f4").tobytes())
    with h5py.File(copy, "a") as f:
        del f["rewards"]
        f.create_dataset("rewards", shape=rewards.shape, dtype="<f4", external=[(str(outside), 0, rewards.nbytes)])
    np.testing.assert_array_equal(_raw_arrays(copy)["rewards"], rewards)  # h5py reads the outside file
    _assert_refused(copy, capsys, "rewards", "external storage")


def test_virtual_dataset_is_refused(copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arrays = _raw_arrays(copy)
    source = tmp_path / "source.h5"
    with h5py.File(source, "w") as f:
        f["data"] = arrays["actions"]
    layout = h5py.VirtualLayout(shape=arrays["actions"].shape, dtype=arrays["actions"].dtype)
    layout[...] = h5py.VirtualSource(str(source), "data", shape=arrays["actions"].shape)
    with h5py.File(copy, "a") as f:
        del f["actions"]
        f.create_virtual_dataset("actions", layout)
    np.testing.assert_array_equal(_raw_arrays(copy)["actions"], arrays["actions"])
    _assert_refused(copy, capsys, "actions", "virtual dataset")


def test_external_link_is_refused(copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arrays = _raw_arrays(copy)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["m"] = arrays["infos/mean_aoi"]
    with h5py.File(copy, "a") as f:
        del f["infos/mean_aoi"]
        f["infos/mean_aoi"] = h5py.ExternalLink(str(other), "m")
    _assert_refused(copy, capsys, "infos/mean_aoi", "link")


# ------------------------------------------------------------------------------ metadata on the screen
def test_info_escapes_control_characters_and_cuts_long_values(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    huge = "v" * 1_000_000

    def edit(meta: dict[str, Any]) -> None:
        meta["behaviour"]["name"] = "random\x1b[2J\x1b]0;owned\x07"
        meta["package_version"] = huge
        meta["slice"]["fraction"] = "\x1b[31mnot a number"

    _edit_metadata(copy, edit)
    assert main(["dataset", "info", str(copy)]) == 0
    text = capsys.readouterr().out
    assert "\x1b" not in text and "\x07" not in text
    assert "random\\x1b[2J" in text
    assert max(len(line) for line in text.splitlines()) < 400
    assert "1000000 characters" in text
    assert main(["dataset", "info", str(copy), "--json"]) == 0
    out = capsys.readouterr().out
    assert len(out) < 20_000 and "1000000 characters" in json.loads(out)["package_version"]


def test_errors_quote_metadata_escaped_and_short(copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _edit_metadata(copy, lambda m: m.update(format="\x1b[2J" + "x" * 100_000))
    assert main(["dataset", "check", str(copy)]) == 2
    line = _error_line(capsys)
    assert "\x1b" not in line and len(line) < 600 and "metadata.format" in line


@pytest.mark.parametrize(
    ("field", "text"),
    [
        ("devices", "[[NaN,1]]"),
        ("devices", "[[1e400,1]]"),
        ("risk_cells", "[[3,Infinity]]"),
        ("risk_cells", "[[-1e400,1]]"),
    ],
)
def test_env_config_with_nan_or_inf_cells(
    copy: Path, field: str, text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    def edit(metadata: str) -> str:
        meta = json.loads(metadata)
        meta["env_config"][field] = "@CELLS@"
        return json.dumps(meta, sort_keys=True, separators=(",", ":")).replace('"@CELLS@"', text)

    _rewrite_metadata_text(copy, edit)
    with pytest.raises(DatasetError) as exc:
        load_dataset(copy)
    assert "\n" not in str(exc.value) and str(copy) in str(exc.value)
    assert main(["dataset", "check", str(copy)]) == 2
    assert "metadata" in _error_line(capsys)


# ------------------------------------------------------------------------------ evaluate
@pytest.fixture(scope="module")
def policy_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    env = resolve("paper-2uav", episode_length=5)
    torch.manual_seed(0)
    net = AgentMLP(NetSpec(n_agents=2, in_dim=env.state_dim, n_actions=env.n_actions, hidden=(8,)))
    path = tmp_path_factory.mktemp("pol") / "p.policy.pt"
    save_policy(path, net, env, 1.0, {"label": "tiny"})
    return path


@pytest.fixture
def no_rollout(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    calls: list[int] = []

    def fake(*args: object, **kwargs: object) -> None:
        calls.append(1)
        raise AssertionError("the rollout ran before the target was checked")

    monkeypatch.setattr(cli_evaluate, "rollout", fake)
    return calls


def test_save_rollout_to_a_missing_folder_fails_first(
    policy_file: Path, tmp_path: Path, no_rollout: list[int], capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "missing" / "r.npz"
    assert main(["evaluate", str(policy_file), "--episodes", "3", "--save-rollout", str(target)]) == 2
    line = _error_line(capsys)
    assert "--save-rollout" in line and str(target.parent) in line
    assert no_rollout == []


def test_save_rollout_to_a_folder_is_refused(
    policy_file: Path, tmp_path: Path, no_rollout: list[int], capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "plots"
    folder.mkdir()
    assert main(["evaluate", str(policy_file), "--episodes", "3", "--save-rollout", str(folder)]) == 2
    assert "is a folder" in _error_line(capsys)
    assert no_rollout == [] and list(tmp_path.iterdir()) == [folder]


def test_save_rollout_names_the_final_path(
    policy_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["evaluate", str(policy_file), "--episodes", "3", "--save-rollout", str(tmp_path / "r")]) == 0
    assert f"rollout saved to {tmp_path / 'r.npz'}" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]  # written atomically, no temporary left
    with np.load(tmp_path / "r.npz") as data:
        assert data["positions"].shape == (6, 3, 2, 2) and data["episode_returns"].shape == (3,)


def test_evaluate_dispatches_on_the_format_tag(
    policy_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    foreign = tmp_path / "foreign.pt"
    torch.save({"format": "someone-elses-model", "version": 1}, foreign)
    assert main(["evaluate", str(foreign)]) == 2
    line = _error_line(capsys)
    for word in (str(foreign), "'someone-elses-model'", "riskmarl-policy", "riskmarl-checkpoint"):
        assert word in line, line

    checkpoint = tmp_path / "best.pt"
    torch.save({"format": riskmarl.training.CHECKPOINT_FORMAT, "version": 1}, checkpoint)
    policy, _ = cli_evaluate.resolve_policy(policy_file)
    seen: list[Path] = []

    def from_checkpoint(path: Path) -> QPolicy:
        seen.append(Path(path))
        return policy

    monkeypatch.setattr(riskmarl.training, "policy_from_checkpoint", from_checkpoint)
    assert cli_evaluate.resolve_policy(checkpoint) == (policy, checkpoint)
    assert seen == [checkpoint]
