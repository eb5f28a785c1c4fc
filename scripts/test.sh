#!/usr/bin/env bash
# The whole test suite: installs what it needs (the MuJoCo runtime, the offscreen-rendering
# libraries), then formatting, lints
# and every test of the workspace.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup_mujoco.sh
./scripts/setup_mkl.sh
./scripts/setup_render.sh
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --quiet -- -D warnings
cargo test --workspace
