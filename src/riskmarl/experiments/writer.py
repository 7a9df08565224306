"""The one writer of a reproduction's outputs: figures, tables, ``report.md`` / ``report.html``
and the ledger ``reproduce.json``, every file atomically through :mod:`riskmarl.io`.

The renderers (:mod:`riskmarl.experiments.render`) return the content; this module puts it on
disk. The ledger records each experiment run into the folder (its command, profile, seeds,
backend and wall times), so that the report keeps every experiment of the folder.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from riskmarl.experiments import report as rp
from riskmarl.experiments.plots import save
from riskmarl.experiments.render import (
    TITLE,
    Artifact,
    CsvArtifact,
    FigureArtifact,
    Report,
    TextArtifact,
    report_blocks,
)
from riskmarl.experiments.sweep import write_csv
from riskmarl.io import atomic_write_json, atomic_write_text

#: The ledger of a reproduction folder.
LEDGER = "reproduce.json"


def read_ledger(out: str | os.PathLike[str]) -> dict[str, Any]:
    """The folder's ledger (``{}`` if it has none or an unreadable one)."""
    path = Path(out) / LEDGER
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def write_ledger(out: str | os.PathLike[str], ledger: dict[str, Any]) -> Path:
    return atomic_write_json(Path(out) / LEDGER, ledger)


def write_artifacts(out: str | os.PathLike[str], artifacts: Sequence[Artifact]) -> list[Path]:
    """Write every artifact under ``out``; returns the files written."""
    out = Path(out)
    written: list[Path] = []
    for artifact in artifacts:
        if isinstance(artifact, FigureArtifact):
            written += save(artifact.figure, out / artifact.stem)
        elif isinstance(artifact, TextArtifact):
            written.append(atomic_write_text(out / artifact.path, artifact.text))
        elif isinstance(artifact, CsvArtifact):
            write_csv(out / artifact.path, artifact.rows)
            written.append(out / artifact.path)
        else:  # pragma: no cover - the Artifact union is closed
            raise TypeError(f"artifact: {type(artifact).__name__} is not an artifact")
    return written


def write_report(out: str | os.PathLike[str], report: Report, ledger: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``out/report.md`` and ``out/report.html`` from the rendered ``report`` and the headers
    of ``ledger``, then the ledger itself; returns the two report paths."""
    out = Path(out)
    paths = rp.write_report(report_blocks(report, ledger), out, title=TITLE)
    write_ledger(out, ledger)
    return paths


__all__ = ["LEDGER", "read_ledger", "write_artifacts", "write_ledger", "write_report"]
