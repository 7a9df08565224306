"""The user's own env code fails: riskmarl answers in one line naming the env and the call (an
import that calls sys.exit, a step() that raises, an episode that never ends), exit status 2."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

import riskmarl.envs.pz as pz
from cli_helpers import error_line
from riskmarl.cli import main

ENVS = {
    "exits_zero": "import sys\nsys.exit(0)\n",
    "exits_three": "import sys\nsys.exit(3)\n",
    "bad_step": """
        from flag_env import FlagEnv

        class BadStep(FlagEnv):
            def step(self, actions):
                if self.t == 2:
                    raise RuntimeError("the env broke")
                return super().step(actions)

        class ExitStep(FlagEnv):
            def step(self, actions):
                raise SystemExit(0)
    """,
    "endless": """
        from flag_env import FlagEnv

        class Endless(FlagEnv):
            def step(self, actions):
                obs, rewards, terms, truncs, infos = super().step(actions)
                self.agents = list(self.possible_agents)
                return obs, rewards, terms, {a: False for a in self.agents}, infos
    """,
}


@pytest.fixture(autouse=True)
def _envs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name, code in ENVS.items():
        (tmp_path / f"{name}.py").write_text(textwrap.dedent(code))
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    monkeypatch.syspath_prepend(str(tmp_path))


def _collect(tmp_path: Path, env: str) -> list[str]:
    out = tmp_path / "d.h5"
    return ["collect", "--env", env, "--behaviour", "random", "--episodes", "3", "--fraction", "1", "--start", "0",
            "--out", str(out), "--no-progress"]


@pytest.mark.parametrize(("module", "code"), [("exits_zero", 0), ("exits_three", 3)])
def test_an_env_module_that_exits_at_import_is_one_line(
    module: str, code: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_collect(tmp_path, f"{module}:Env")) == 2
    line = error_line(capsys)
    assert f"{module}:Env" in line and f"sys.exit({code})" in line
    assert not (tmp_path / "d.h5").exists()


@pytest.mark.parametrize(("env", "said"), [("bad_step:BadStep", "RuntimeError: the env broke"),
                                           ("bad_step:ExitStep", "sys.exit(0)")])
def test_an_env_whose_step_fails_is_one_line(
    env: str, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_collect(tmp_path, env)) == 2
    line = error_line(capsys)
    assert env in line and "step() failed" in line and said in line
    assert not (tmp_path / "d.h5").exists()


def test_an_episode_that_never_ends_is_bounded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(pz, "MAX_EPISODE_STEPS", 40)
    assert main(_collect(tmp_path, "endless:Endless")) == 2
    line = error_line(capsys)
    assert "endless:Endless" in line and "has not ended after 40 steps" in line
    assert not (tmp_path / "d.h5").exists()


def test_the_bound_is_in_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["collect", "--help"])
    assert f"{pz.MAX_EPISODE_STEPS:,} steps" in " ".join(capsys.readouterr().out.split())
