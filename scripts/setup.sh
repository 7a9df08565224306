#!/usr/bin/env bash
# Create .venv (if needed) and install riskmarl into it, editable, with the given extras.
# Usage: bash scripts/setup.sh [EXTRAS]     e.g. bash scripts/setup.sh dev,ray,tensorboard
# Torch is pinned by constraints.txt to the CPU build that lies in /opt/wheels on our machines,
# so that no multi-GB CUDA build is downloaded. Set PYTHON to choose the interpreter.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
extras="${1:-}"
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
find_links=()
if [ -d /opt/wheels ]; then
  find_links=(--find-links /opt/wheels)
fi
target="."
if [ -n "$extras" ]; then
  target=".[$extras]"
fi
# pip warns about every package an extra index of the machine's own pip configuration lacks;
# those lines say nothing about this project and are filtered out (every other line stays).
quiet_pip() {
  .venv/bin/python -m pip install --quiet --disable-pip-version-check "${find_links[@]}" -c constraints.txt "$@" \
    2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
}
# Torch first, from the pin, so that nothing later can pull in another build.
quiet_pip torch==2.13.0
quiet_pip -e "$target"
