#!/usr/bin/env bash
# Installs the Python package `imfloco` (python/, built by maturin from crates/py) into a
# virtualenv, creating it if needed: ./scripts/install_python.sh [VENV] (default .venv).
# The package depends on PyPI's mujoco==3.17.0, whose libmujoco the extension loads; building
# needs the Rust toolchain and links against the same runtime, which setup_mujoco.sh unpacks.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${1:-$ROOT/.venv}"
cd "$ROOT"
./scripts/setup_mujoco.sh
./scripts/setup_mkl.sh
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "$ROOT/python"
"$VENV/bin/python" -c "import imfloco; print('imfloco', imfloco.__file__)"
