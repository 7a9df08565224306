"""The console script and the config-to-flags machinery."""

from __future__ import annotations

import subprocess
import sys

import pytest

from riskmarl import __version__
from riskmarl.cli import main
from riskmarl.configs import field_docs, parse_value
from riskmarl.envs import EnvConfig
from riskmarl.errors import ConfigError


def test_version_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"riskmarl {__version__}"
    assert main([]) == 0
    assert "COMMAND" in capsys.readouterr().out


def test_console_script_runs_as_module() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "riskmarl.cli", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "demo" in out


def test_every_env_field_has_a_docstring() -> None:
    docs = field_docs(EnvConfig)
    missing = [f for f in EnvConfig.__dataclass_fields__ if not docs.get(f)]
    assert missing == []
    assert "metres" in docs["cell_size_m"]


def test_parse_value_converts_and_validates() -> None:
    assert parse_value(EnvConfig, "p_risk", "0.25") == 0.25
    assert parse_value(EnvConfig, "n_uavs", "3") == 3
    assert parse_value(EnvConfig, "time_limit_is_terminal", "false") is False
    assert parse_value(EnvConfig, "devices", "[[1, 2], [3, 4]]") == [[1, 2], [3, 4]]
    with pytest.raises(ConfigError, match="n_uavs: 'three' cannot be read as int"):
        parse_value(EnvConfig, "n_uavs", "three")
    with pytest.raises(ConfigError, match="did you mean 'power_weight'"):
        parse_value(EnvConfig, "power_wieght", "1")
