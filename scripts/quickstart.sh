#!/usr/bin/env bash
# Set up .venv and run the main job on its defaults: a quick reproduction of Table III.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/riskmarl demo "$@"
