#!/usr/bin/env bash
# Regenerates the husky's default reference motions (synthetic gaits, retargeted like motion
# capture): ./scripts/make_motions.sh
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup_mujoco.sh
cargo build --release --quiet -p imfloco
for spec in walk:0.5 trot:1.0 trot:1.5 pace:1.5; do
  gait=${spec%%:*}; speed=${spec##*:}
  ./target/release/imfloco motion synth --gait "$gait" --speed "$speed" --duration 4 \
    --model models/husky/husky.xml --out "models/husky/motions/${gait}_${speed}.json"
done
