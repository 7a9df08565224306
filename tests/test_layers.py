"""The layering of docs/architecture.md is a check that can fail: the import-linter contract of
pyproject.toml holds on the tree, and breaks on a copy of the package given an upward import, a
lazy (function-level) upward import or an import cycle. Every lazy import says why it is lazy."""

from __future__ import annotations

import ast
import io
import os
import shutil
import subprocess
import sys
import tokenize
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


def lazy_import_groups(source: str) -> list[tuple[int, int]]:
    """``(first line, last line)`` of every run of consecutive import statements inside a function."""
    groups: list[tuple[int, int]] = []

    def walk(node: ast.AST, in_function: bool) -> None:
        for name in ("body", "orelse", "finalbody", "handlers"):
            statements = getattr(node, name, None)
            if not isinstance(statements, list):
                continue
            run: list[int] | None = None
            for stmt in statements:
                if in_function and isinstance(stmt, ast.Import | ast.ImportFrom):
                    end = stmt.end_lineno or stmt.lineno
                    run = [run[0], end] if run else [stmt.lineno, end]
                    continue
                if run:
                    groups.append((run[0], run[1]))
                    run = None
                walk(stmt, in_function or isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef))
            if run:
                groups.append((run[0], run[1]))

    walk(ast.parse(source), False)
    return groups


def uncommented_lazy_imports(source: str) -> list[int]:
    """The first lines of the lazy import groups with no comment: none on their lines, and no comment
    line right above them."""
    comments = {
        tok.start[0]: tok.line.strip().startswith("#")
        for tok in tokenize.generate_tokens(io.StringIO(source).readline)
        if tok.type == tokenize.COMMENT
    }
    return [
        first
        for first, last in lazy_import_groups(source)
        if not any(line in comments for line in range(first, last + 1)) and not comments.get(first - 1)
    ]


def test_every_lazy_import_says_why() -> None:
    missing = [
        f"{path.relative_to(ROOT)}:{line}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for line in uncommented_lazy_imports(path.read_text(encoding="utf-8"))
    ]
    assert not missing, f"lazy imports without a comment saying why: {missing}"


def test_the_lazy_import_check_finds_one_without_a_reason() -> None:
    source = (
        "import os\n\n\n"
        "def a():\n    import json\n\n    return json\n\n\n"
        "def b():\n    # lazy: import cost\n    import torch\n    import numpy\n\n\n"
        "def c():\n    if True:\n        from x import y  # lazy: optional dependency\n"
    )
    assert lazy_import_groups(source) == [(5, 5), (12, 13), (18, 18)]
    assert uncommented_lazy_imports(source) == [5]
