#!/usr/bin/env bash
# The main job: set up .venv if needed, then run the end-to-end demonstration.
# Outputs go to outputs/demo/ (or $1); further arguments go to training.demo (e.g. --train-seconds 120).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 MPLBACKEND=Agg
out="${1:-outputs/demo}"
shift || true
.venv/bin/python -m training.demo --out "$out" "$@"
