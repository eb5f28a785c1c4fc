#!/usr/bin/env bash
# The main job: installs what it needs (the MuJoCo runtime), builds, and runs imfloco.
# With no arguments: the IMF of the bundled husky robot in its standing pose.
#   ./scripts/imfloco.sh                      # main job
#   ./scripts/imfloco.sh imf --model M.urdf   # any other imfloco command
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup_mujoco.sh
cargo build --release --quiet -p imfloco
if [ $# -eq 0 ]; then
  set -- imf --model models/husky/husky.xml --pose stand
fi
exec ./target/release/imfloco "$@"
