#!/usr/bin/env bash
# Carries the unfinished runs under runs/results/ into wip/ for a later session on a fresh machine
# (wip/README.md): for each run folder with checkpoints but no eval/eval.json, its config.toml,
# log.jsonl and newest checkpoint go to wip/runs/results/<terrain>/<structure>/seed_<k>/,
# replacing what an earlier carry left there. Runs trained on the CC BY-NC dog clips
# (`*_dog` terrains) are not carried. A carried run whose results are committed under
# results/ at its budget is removed from wip/. Prints what it did; `git add wip` is left to you.
#
#     scripts/carry_wip.sh [RUNS_RESULTS_DIR]     # default runs/results
set -euo pipefail
cd "$(dirname "$0")/.."
src=${1:-runs/results}
dst=wip/runs/results

# Carried runs that have landed under results/ are done.
if [ -d "$dst" ]; then
  for run in "$dst"/*/*/seed_*; do
    [ -d "$run" ] || continue
    rel=${run#"$dst"/}
    # Landed: a committed record of the carried run's budget (its config's train.iterations);
    # a run carried while it extends a committed one to a larger budget has not landed.
    if [ -f "results/$rel/eval/eval.json" ] && python3 - "results/$rel/eval/eval.json" "$run/config.toml" <<'EOF'
import json, re, sys, tomllib
record = int(re.search(r"iter_(\d+)", json.load(open(sys.argv[1]))["checkpoint"]).group(1))
budget = tomllib.load(open(sys.argv[2], "rb"))["train"]["iterations"]
sys.exit(0 if record >= budget else 1)
EOF
    then
      rm -rf "$run"
      echo "removed $run (its results are in results/$rel)"
    fi
  done
  find "$dst" -type d -empty -delete
fi

[ -d "$src" ] || { echo "no $src: nothing to carry"; exit 0; }
for run in "$src"/*/*/seed_*; do
  [ -d "$run/checkpoints" ] || continue
  [ -f "$run/eval/eval.json" ] && continue
  rel=${run#"$src"/}
  case "${rel%%/*}" in *_dog) echo "skipped $rel (trained on the CC BY-NC dog clips)"; continue ;; esac
  newest=$(ls "$run"/checkpoints/iter_*.safetensors 2>/dev/null | sort | tail -n 1)
  [ -n "$newest" ] || continue
  out="$dst/$rel"
  rm -rf "$out"
  mkdir -p "$out/checkpoints"
  cp "$run/config.toml" "$run/log.jsonl" "$out/"
  cp "$newest" "$out/checkpoints/"
  echo "carried $rel at $(basename "$newest")"
done
