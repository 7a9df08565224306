"""Files a command replaces in an output folder must be riskmarl's own: ``frontier --out DIR``
(``DIR/frontier.csv`` and its figures) and ``sweep --out DIR`` (``DIR/cells.csv``,
``DIR/sweep.json``). A file is riskmarl's when its format is: a CSV whose header starts with the
columns riskmarl writes, a ``sweep.json`` holding the command and the cells. A file of the user's
under one of those names is refused in one line and kept (``docs/security.md``)."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path

from riskmarl.errors import ConfigError
from riskmarl.text import printable

#: The most bytes of a file read to recognise it.
_HEAD_BYTES = 1 << 16


def csv_is_ours(path: Path, columns: Sequence[str]) -> bool:
    """Whether the CSV file ``path`` starts with the header ``columns`` (riskmarl's own table)."""
    try:
        with open(path, encoding="utf-8", newline="") as handle:
            head = handle.read(_HEAD_BYTES)
    except (OSError, UnicodeDecodeError):
        return False
    lines = head.splitlines()
    if not lines:
        return False
    header = next(csv.reader([lines[0]]), [])
    return tuple(header[: len(columns)]) == tuple(columns)


def sweep_json_is_ours(path: Path) -> bool:
    """Whether ``path`` is the ``sweep.json`` of a sweep (a JSON object with its command and cells)."""
    try:
        if path.stat().st_size > 256 * 1024 * 1024:
            return False
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(data, dict) and isinstance(data.get("command"), str) and isinstance(data.get("cells"), list)


def refuse_foreign(flag: str, path: Path, what: str, hint: str) -> None:
    """One line: ``path`` exists and is not riskmarl's ``what``, so it is kept."""
    raise ConfigError(
        f"{flag}: {printable(path, 400)} exists and is not {what} written by riskmarl; riskmarl replaces only "
        f"its own files; allowed: {hint}"
    )


def check_frontier_outputs(out: Path, overwrite: bool) -> None:
    """``frontier --out DIR``: an existing ``DIR/frontier.csv`` must be a frontier table (then its
    figures are the frontier's too); without one, an existing ``frontier.png`` / ``.pdf`` is the
    user's. Either is refused unless ``overwrite``."""
    # lazy: import cost: the experiments only for this command
    from riskmarl.experiments.frontier import FRONTIER_COLUMNS
    from riskmarl.experiments.frontier_figure import CSV_FILE, FIGURE_STEM

    if overwrite or not out.is_dir():
        return
    hint = "another --out folder, or --overwrite to replace it"
    table = out / CSV_FILE
    if table.exists():
        if table.is_dir() or not csv_is_ours(table, FRONTIER_COLUMNS):
            refuse_foreign("--out", table, "a frontier table", hint)
        return
    for suffix in (".png", ".pdf"):
        figure = out / (FIGURE_STEM + suffix)
        if figure.exists():
            refuse_foreign("--out", figure, "a frontier figure (the folder has no frontier.csv)", hint)


def check_sweep_outputs(out: Path) -> None:
    """``sweep --out DIR``: an existing ``DIR/cells.csv`` must be a sweep's table and an existing
    ``DIR/sweep.json`` a sweep's record (a sweep folder resumes; nothing else is replaced)."""
    # lazy: import cost: the experiments only for this command
    from riskmarl.experiments.sweep import CELLS_CSV, SWEEP_JSON

    if not out.is_dir():
        return
    hint = "another --out folder (a new one, or one of a sweep)"
    table = out / CELLS_CSV
    if table.exists() and (table.is_dir() or not csv_is_ours(table, SWEEP_COLUMNS)):
        refuse_foreign("--out", table, "a sweep's table", hint)
    record = out / SWEEP_JSON
    if record.exists() and (record.is_dir() or not sweep_json_is_ours(record)):
        refuse_foreign("--out", record, "a sweep's record", hint)


#: The first columns of every ``cells.csv`` (:func:`riskmarl.experiments.cell.cell_row`).
SWEEP_COLUMNS = ("name", "group", "algo", "seed", "kind")
