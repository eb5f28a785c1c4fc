#!/usr/bin/env bash
# The whole test suite: installs what it needs (the MuJoCo runtime, oneMKL, the
# offscreen-rendering libraries, the Python test environment), then formatting, lints, every
# test of the workspace, and the Python tests (pytest) against the binary those built.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup_mujoco.sh
./scripts/setup_mkl.sh
./scripts/setup_render.sh
./scripts/setup_python.sh
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --quiet -- -D warnings
cargo test --workspace
./scripts/install_python.sh .venv
IMFLOCO_BIN="$ROOT/target/debug/imfloco" .venv/bin/python -m pytest -q python/tests
