#!/usr/bin/env bash
# Create .venv (if missing) and install pin_env with every extra at the pinned versions.
# Safe to re-run: an up-to-date venv installs nothing new.
#   bash scripts/setup.sh --rllib   also (only) makes .venv-rllib/: pin_env + ray[rllib] with the gymnasium that
#                                   RLlib pins (requirements/rllib-constraints.txt); see README "RLlib".
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ "${1:-}" = "--rllib" ]; then
  venv=.venv-rllib
  constraints=requirements/rllib-constraints.txt
  packages=("ray[rllib]==2.60.0" -e ".[marl]" "stable-baselines3>=2.4" "pytest>=8")
else
  venv=.venv
  constraints=requirements/constraints.txt
  packages=(-e ".[dev]")
fi
if [ ! -x "$venv/bin/python" ]; then
  "$PYTHON" -m venv "$venv"
fi
stamp=$venv/.pin_env-installed
want=$(cat pyproject.toml "$constraints" | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  # torch==2.13.0 is the CPU build on this machine's disk; a bare 'torch' pulls a CUDA build.
  "$venv/bin/python" -m pip install --quiet -c "$constraints" torch==2.13.0 "${packages[@]}"
  echo "$want" > "$stamp"
fi
