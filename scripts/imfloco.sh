#!/usr/bin/env bash
# The main job: installs what it needs (the MuJoCo runtime, oneMKL for the learner), builds, and runs imfloco.
# With no arguments, the main job, in two parts:
#  1. the study so far: the report with confidence intervals joined from the finished runs
#     committed under results/, and the shipped policy of seed 1 of every structure evaluated
#     again now, against the evaluation recorded when it finished (same numbers expected on the
#     same machine; `imfloco reproduce --report --results results --verify` checks every run);
#  2. one short training run, to show that training works here: the hand-crafted reward on flat
#     ground, 3 M environment steps (about 6 minutes on 2 cores), evaluated with the paper's
#     protocol (runs/demo/report.md).
#   ./scripts/imfloco.sh                      # main job
#   ./scripts/imfloco.sh imf --model M.urdf   # any other imfloco command
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
./scripts/setup_mujoco.sh
./scripts/setup_mkl.sh
cargo build --release --quiet -p imfloco
if [ $# -eq 0 ]; then
  echo "== 1/2: the study so far (results/), seed 1 of each structure evaluated again now" >&2
  ./target/release/imfloco reproduce --report --results results --verify --verify-seeds 1
  echo "== 2/2: training one policy (hand-crafted reward, flat ground, 3 M steps) and evaluating it" >&2
  set -- reproduce --terrain flat --structures hand_crafted --seeds 1 --budget 3000000 --last-checkpoints 1 --out runs/demo
fi
exec ./target/release/imfloco "$@"
