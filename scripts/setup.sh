#!/usr/bin/env bash
# Create .venv (if missing) and install pin_env with every extra at the pinned versions.
# Safe to re-run: an up-to-date venv installs nothing new.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
stamp=.venv/.pin_env-installed
want=$(cat pyproject.toml requirements/constraints.txt | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  # torch==2.13.0 is the CPU build on this machine's disk; a bare 'torch' pulls a CUDA build.
  .venv/bin/python -m pip install --quiet -c requirements/constraints.txt torch==2.13.0 -e ".[dev]"
  echo "$want" > "$stamp"
fi
