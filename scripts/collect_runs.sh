#!/usr/bin/env bash
# Copies every finished run (one with eval/eval.json) under runs/results/ into results/, without
# its checkpoints, so that it can be committed; runs already there with the same eval.json are
# left alone. Runs trained on the CC BY-NC dog clips (`*_dog` terrains) leave their policy out
# too: they are not shipped (docs/learning.md). Then `imfloco reproduce --report --results results` joins them into the report.
#
#     scripts/collect_runs.sh [TERRAIN ...]     # default: every terrain under runs/results
set -euo pipefail
cd "$(dirname "$0")/.."
src=runs/results
[ -d "$src" ] || { echo "no $src: nothing to collect"; exit 0; }
terrains=("$@")
[ ${#terrains[@]} -gt 0 ] || mapfile -t terrains < <(ls "$src")
for t in "${terrains[@]}"; do
  for run in "$src/$t"/*/seed_*; do
    [ -f "$run/eval/eval.json" ] || continue
    rel=${run#"$src"/}
    if cmp -s "$run/eval/eval.json" "results/$rel/eval/eval.json"; then continue; fi
    # The run's evaluation replaces the committed one whole (a run extended to a larger budget
    # evaluates other checkpoints than the record it replaces).
    rm -rf "results/$rel/eval"
    mkdir -p "results/$rel"
    skip=(--exclude=./checkpoints --exclude=./.lock)
    case $t in *_dog) skip+=(--exclude=./policy.safetensors) ;; esac
    tar -C "$run" "${skip[@]}" -cf - . | tar -C "results/$rel" -xf -
    echo "collected $rel"
  done
done
