"""The layering of docs/architecture.md is a check that can fail: the import-linter contract of
pyproject.toml holds on the tree, and breaks on a copy of the package given an upward import, a
lazy (function-level) upward import or an import cycle."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "riskmarl"
CHECK = (
    "import sys\n"
    "from importlinter.cli import lint_imports\n"
    "sys.exit(lint_imports(config_filenames=(sys.argv[1],), no_cache=True, no_logo=True))\n"
)


def lint(source_root: Path, config: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` with ``config`` on the package ``riskmarl`` found under ``source_root``."""
    env = {**os.environ, "PYTHONPATH": str(source_root)}
    return subprocess.run(
        [sys.executable, "-c", CHECK, str(config)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=source_root,
    )


def test_the_contract_holds_on_the_tree() -> None:
    done = lint(ROOT / "src", ROOT / "pyproject.toml")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "BROKEN" not in done.stdout and "0 broken" in done.stdout


@pytest.mark.parametrize(
    ("module", "added", "reported"),
    [
        # a module-level upward import: the bottom layer importing the top one
        ("errors.py", "\nimport riskmarl.cli  # noqa\n", "riskmarl.errors -> riskmarl.cli"),
        # a lazy one, inside a function: grimp sees those too
        (
            "envs/parallel.py",
            "\n\ndef _upward() -> None:\n    import riskmarl.learner  # noqa\n",
            "riskmarl.envs.parallel -> riskmarl.learner",
        ),
        # a cycle inside a package: the registry of names reading the dataset file
        (
            "data/registry.py",
            "\n\ndef _cycle() -> None:\n    from riskmarl.data.dataset import load_dataset  # noqa\n",
            "riskmarl.data.registry -> riskmarl.data.dataset",
        ),
    ],
)
def test_the_contract_breaks_on_an_upward_import(tmp_path: Path, module: str, added: str, reported: str) -> None:
    copy = tmp_path / "src" / "riskmarl"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    with (copy / module).open("a", encoding="utf-8") as f:
        f.write(added)
    config = tmp_path / "pyproject.toml"
    shutil.copyfile(ROOT / "pyproject.toml", config)
    done = lint(tmp_path / "src", config)
    assert done.returncode != 0, done.stdout
    assert "BROKEN" in done.stdout and reported in done.stdout, done.stdout
