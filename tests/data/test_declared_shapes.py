"""A dataset file that declares arrays larger than it stores (a 300 KB file declaring a
(10^9, 14) array) is refused in one line before any array is read, not allocated."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.data import collect_dataset, load_dataset
from riskmarl.envs import resolve
from riskmarl.errors import DatasetError

HUGE = 10**9


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    env = resolve("paper-2uav", episode_length=5)
    path = tmp_path_factory.mktemp("declared") / "small.h5"
    return collect_dataset(env, path, behaviour="random", fraction=1.0, start=0.0, episodes=2, progress=False)


def _declare_huge(src: Path, dst: Path, rows_in_metadata: int | None) -> Path:
    """A copy of ``src`` whose observations are replaced by a declared (HUGE, S) array with no data
    written (chunked and compressed: the file stays small); optionally the metadata says so too."""
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "r+") as f:
        width = f["observations"].shape[1]
        del f["observations"]
        f.create_dataset("observations", shape=(HUGE, width), dtype="f4", chunks=(1024, width), compression="gzip")
        if rows_in_metadata is not None:
            meta = json.loads(bytes(f.attrs["metadata"]).decode())
            meta["n_transitions"] = rows_in_metadata
            text = json.dumps(meta, sort_keys=True, separators=(",", ":")).encode()
            f.attrs["metadata"] = np.bytes_(text)
            f.attrs["metadata_sha256"] = np.bytes_(hashlib.sha256(text).hexdigest().encode())
    assert dst.stat().st_size < 1_000_000
    return dst


def test_a_declared_shape_other_than_the_metadatas_is_refused_before_reading(small: Path, tmp_path: Path) -> None:
    bad = _declare_huge(small, tmp_path / "bad.h5", None)
    with pytest.raises(DatasetError, match=r"observations\.shape: expected \[T=10, S=14\]"):
        load_dataset(bad)


def test_a_huge_array_the_file_does_not_store_is_refused_in_one_line(
    small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = _declare_huge(small, tmp_path / "bad.h5", HUGE)  # the metadata agrees: the file's size does not
    with pytest.raises(DatasetError, match="bytes stored"):
        load_dataset(bad)
    assert main(["dataset", "check", str(bad)]) == 2
    line = error_line(capsys)
    assert "observations: expected [1000000000, 14] float32 stored in the file" in line
    run = tmp_path / "run"
    assert main(["train", "--algo", "ma-bc", "--dataset", str(bad), "--out", str(run), "--epochs", "1"]) == 2
    assert "bytes stored" in error_line(capsys)
    assert load_dataset(small).n_transitions == 10  # a real file still loads
