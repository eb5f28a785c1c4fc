#!/usr/bin/env bash
# The Python side's environment: a virtualenv in .venv with the pinned packages of
# python/requirements-test.txt (Ray for the study driver python/imfloco/ray_study.py, pytest,
# rsl-rl-lib with PyTorch for python/imfloco/rsl_rl.py: PyPI's torch wheel brings its CUDA
# libraries, about 5.5 GB and 3–4 minutes of a fresh install on a 2-core machine).
# Idempotent: a second run does nothing unless the requirements changed. Needs python3 (≥ 3.10)
# with venv and pip.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
REQ="$ROOT/python/requirements-test.txt"
STAMP="$VENV/.requirements-test.txt"
if [ -x "$VENV/bin/python" ] && cmp -s "$REQ" "$STAMP"; then
  exit 0
fi
echo "setup: creating $VENV with $(tr '\n' ' ' < "$REQ")" >&2
python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$REQ"
cp "$REQ" "$STAMP"
