"""Helpers of the tests that drive the ``riskmarl`` command line in-process."""

from __future__ import annotations

import pytest


def error_line(capsys: pytest.CaptureFixture[str]) -> str:
    """The one line a refused command printed on stderr: no traceback, exactly one non-empty line,
    starting with ``riskmarl: error: ``."""
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("riskmarl: error: ")
    return lines[0]
