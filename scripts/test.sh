#!/usr/bin/env bash
# Set up .venv with the test extras and run the whole test suite: lint, types, import layers, tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh dev,ray,tensorboard,mpe
echo "== ruff"; .venv/bin/ruff check src tests benchmarks
echo "== mypy"; .venv/bin/mypy
echo "== import layers (docs/architecture.md)"; .venv/bin/lint-imports --no-cache --no-logo
echo "== pytest (default suite)"; .venv/bin/pytest -q "$@"
echo "== pytest (slow learning tests)"
status=0
.venv/bin/pytest -q -m slow "$@" || status=$?
# Exit status 5 means "no test selected": acceptable only while no slow test exists.
if [ "$status" -ne 0 ] && [ "$status" -ne 5 ]; then exit "$status"; fi
