#!/usr/bin/env bash
# Set up .venv and run the main job on its defaults (currently: a short demo episode).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/riskmarl demo "$@"
