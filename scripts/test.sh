#!/usr/bin/env bash
# The test command: set up .venv if needed, then lint and run the whole test suite; then the RLlib
# tests in their own venv (.venv-rllib: RLlib pins another gymnasium; about 75 s to build, 1.7 GB).
# PIN_ENV_SKIP_RLLIB=1 leaves the RLlib step out (local runs only; CI runs it). The wheel step
# (scripts/check_wheel.sh) builds and installs the wheel outside the checkout.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# one BLAS thread per test worker: faster here than BLAS threads competing for 2 cores
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 MPLBACKEND=Agg
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/python -m pytest -n "${PYTEST_WORKERS:-2}" "$@"
# the wheel as a user gets it, in a clean venv outside the checkout (PIN_ENV_SKIP_WHEEL=1: local runs only)
if [ "${PIN_ENV_SKIP_WHEEL:-0}" != "1" ]; then
  bash scripts/check_wheel.sh
fi
if [ "${PIN_ENV_SKIP_RLLIB:-0}" != "1" ]; then
  bash scripts/setup.sh --rllib
  .venv-rllib/bin/python -m pytest -p no:cacheprovider tests_rllib
fi
