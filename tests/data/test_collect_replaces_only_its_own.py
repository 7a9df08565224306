"""`collect --overwrite` replaces only riskmarl's own files: a dataset (its HDF5 format tag) and the
behaviour policy file beside it (its format tag); a file of the user's is refused in one line and kept."""

from __future__ import annotations

from pathlib import Path

import pytest

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.data import behaviour_policy_path, load_dataset

SMALL = ["--episode-length", "10", "--episodes", "4", "--no-progress"]
RANDOM = ["--behaviour", "random", "--fraction", "1", "--start", "0", *SMALL]
ONLINE = [*SMALL, "--dqn-learning-starts", "20", "--dqn-hidden", "[8]"]


def test_overwrite_refuses_a_file_that_is_not_a_riskmarl_dataset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "thesis.h5"
    out.write_bytes(b"three years of writing")
    assert main(["collect", "--out", str(out), "--overwrite", *RANDOM]) == 2
    line = error_line(capsys)
    assert str(out) in line and "not a riskmarl dataset" in line
    assert out.read_bytes() == b"three years of writing"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis.h5"]
    # riskmarl's own dataset is replaced
    ours = tmp_path / "ours.h5"
    assert main(["collect", "--out", str(ours), *RANDOM]) == 0
    assert main(["collect", "--out", str(ours), "--overwrite", *RANDOM, "--seed", "4"]) == 0
    assert load_dataset(ours).metadata["seed"] == 4


def test_overwrite_refuses_a_policy_file_of_the_users(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.h5"
    assert main(["collect", "--out", str(out), *RANDOM]) == 0  # a riskmarl dataset ...
    policy = behaviour_policy_path(out)
    policy.write_bytes(b"a policy trained for a week")  # ... beside a file of the user's
    capsys.readouterr()
    before = out.read_bytes()
    assert main(["collect", "--out", str(out), "--overwrite", *ONLINE]) == 2
    line = error_line(capsys)
    assert str(policy) in line and "not a riskmarl policy file" in line
    assert policy.read_bytes() == b"a policy trained for a week" and out.read_bytes() == before


def test_overwrite_of_a_registered_name_refuses_a_foreign_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("RISKMARL_DATASETS", str(tmp_path / "registry"))
    target = tmp_path / "registry" / "me" / "data-v0" / "dataset.h5"
    target.parent.mkdir(parents=True)
    target.write_text("not a dataset")
    assert main(["collect", "--name", "me/data-v0", "--overwrite", *RANDOM]) == 2
    assert "not a riskmarl dataset" in error_line(capsys)
    assert target.read_text() == "not a dataset"
