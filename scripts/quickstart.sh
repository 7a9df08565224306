#!/usr/bin/env bash
# Set up .venv and run the main job on its defaults: a quick reproduction of Table III
# (riskmarl reproduce table3 --quick), which prints the table and the report's path.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/riskmarl reproduce table3 --quick "$@"
