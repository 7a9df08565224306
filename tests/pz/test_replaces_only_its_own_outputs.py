"""`frontier --out DIR` and `sweep --out DIR` replace only riskmarl's own files there: a user's
frontier.csv (or figure), cells.csv or sweep.json is refused in one line and kept."""

from __future__ import annotations

from pathlib import Path

import pytest
from pz_policy_helpers import saved_run

from cli_helpers import error_line
from riskmarl.cli import main
from riskmarl.envs.pz import spec_from_cli

FLAG = "flag_env:FlagEnv"


@pytest.fixture(autouse=True)
def _flag_env_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).parent))


def test_frontier_keeps_a_users_frontier_csv_and_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = saved_run(tmp_path / "run", spec_from_cli(FLAG))
    out = tmp_path / "mine"
    out.mkdir()
    (out / "frontier.csv").write_text("my,own,table\n1,2,3\n")
    args = ["frontier", str(run), "--risk", "mean", "--episodes", "2", "--out", str(out), "--no-progress"]
    assert main(args) == 2
    line = error_line(capsys)
    assert str(out / "frontier.csv") in line and "not a frontier table" in line and "--overwrite" in line
    assert (out / "frontier.csv").read_text() == "my,own,table\n1,2,3\n"
    (out / "frontier.csv").unlink()
    (out / "frontier.png").write_bytes(b"my picture")
    assert main(args) == 2
    assert "frontier.png" in error_line(capsys)
    assert (out / "frontier.png").read_bytes() == b"my picture"
    # --overwrite replaces them; then the folder holds a frontier's own files, replaced by a new run
    assert main([*args, "--overwrite"]) == 0
    assert (out / "frontier.csv").read_text().startswith("run,seed,risk,")
    assert main(args) == 0
    capsys.readouterr()


@pytest.mark.parametrize(
    ("name", "text", "what"),
    [("cells.csv", "a,b\n1,2\n", "a sweep's table"), ("sweep.json", '{"mine": 1}', "a sweep's record")],
)
def test_sweep_keeps_a_users_cells_csv_and_sweep_json(
    name: str, text: str, what: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "results"
    out.mkdir()
    (out / name).write_text(text)
    args = ["sweep", "--algos", "ma-bc", "--out", str(out), "--epochs", "1", "--no-progress"]
    assert main(args) == 2
    line = error_line(capsys)
    assert str(out / name) in line and what in line
    assert (out / name).read_text() == text
    assert sorted(p.name for p in out.iterdir()) == [name]  # nothing else written
