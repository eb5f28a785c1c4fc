#!/usr/bin/env bash
# The main job: installs what it needs (the MuJoCo runtime, oneMKL for the learner), builds, and runs imfloco.
# With no arguments, the main job: train the paper's hand-crafted reward with and without the
# IMF term on flat ground (2.5 M environment steps each, about 8 minutes each on 2 cores),
# evaluate both with the paper's protocol and print the comparison (runs/demo/report.md).
#   ./scripts/imfloco.sh                      # main job
#   ./scripts/imfloco.sh imf --model M.urdf   # any other imfloco command
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup_mujoco.sh
./scripts/setup_mkl.sh
cargo build --release --quiet -p imfloco
if [ $# -eq 0 ]; then
  set -- reproduce --terrain flat --structures hand_crafted,hand_crafted_imf --budget 2500000 --seeds 1 --out runs/demo
fi
exec ./target/release/imfloco "$@"
