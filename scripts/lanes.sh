#!/usr/bin/env bash
# Runs a plan's unfinished jobs on this machine, one lane per core, each lane nice'd and in the
# background, as the study's sessions run them (docs/machines.md; wip/README.md):
#
#     scripts/lanes.sh PLAN [LANES] [BIN]      # e.g. scripts/lanes.sh wip/plan_rough.jsonl 2
#
# First the runs carried in wip/ are copied into runs/ (a local copy with newer checkpoints is
# kept). A job is finished where its run folder, under runs/ or committed under results/, has
# eval/eval.json of a run trained to the job's budget; those are left out (a shorter run's
# job extends it from its newest checkpoint). The jobs that have a checkpoint already come first, then
# the rest in the plan's order, dealt to the lanes in turn: runs/lane_<i>.jsonl. Each lane is
# `imfloco reproduce --jobs runs/lane_<i>.jsonl --parallel 1`, logging to runs/lane_<i>.out.
# Never start it twice on the same plan: each run folder is locked while it trains (<run>/.lock), so a
# second lane reaching a run another trains fails that job (named at its end) and goes on.
set -euo pipefail
cd "$(dirname "$0")/.."
plan=${1:?usage: scripts/lanes.sh PLAN [LANES] [BIN]}
lanes=${2:-2}
bin=${3:-target/release/imfloco}
[ -f "$plan" ] || { echo "lanes.sh: no plan $plan" >&2; exit 1; }
[ -x "$bin" ] || { echo "lanes.sh: no binary $bin (cargo build --release -p imfloco)" >&2; exit 1; }
if pgrep -f "reproduce --jobs runs/lane_" > /dev/null; then
  echo "lanes.sh: lanes are running already (pgrep -af 'reproduce --jobs runs/lane_')" >&2
  exit 1
fi
mkdir -p runs
if [ -d wip/runs ]; then cp -rn wip/runs/. runs/; fi
python3 - "$plan" "$lanes" <<'EOF'
import json, os, sys
plan, lanes = sys.argv[1], int(sys.argv[2])
jobs = [json.loads(l) for l in open(plan) if l.strip()]
def committed(run_dir):
    # runs/results/<terrain>/... is committed as results/<terrain>/...
    parts = run_dir.split("/")
    return os.path.join(*parts[1:]) if parts[0] == "runs" else run_dir
def trained_to(path, budget):
    # a record short of the job's budget is a run the job extends (study::finished)
    return os.path.isfile(path) and json.load(open(path)).get("train_env_steps", 0) >= budget
def finished(j):
    return any(trained_to(os.path.join(d, "eval", "eval.json"), j["budget"]) for d in (j["run_dir"], committed(j["run_dir"])))
def started(j):
    c = os.path.join(j["run_dir"], "checkpoints")
    return os.path.isdir(c) and any(f.endswith(".safetensors") for f in os.listdir(c))
todo = [j for j in jobs if not finished(j)]
todo = [j for j in todo if started(j)] + [j for j in todo if not started(j)]
for i in range(lanes):
    mine = todo[i::lanes]
    with open(f"runs/lane_{i}.jsonl", "w") as f:
        f.writelines(json.dumps(j) + "\n" for j in mine)
    names = ", ".join(f"{j['structure']} s{j['seed']}" + (" (resumes)" if started(j) else "") for j in mine)
    print(f"lane {i}: {len(mine)} jobs: {names or 'none'}")
EOF
for ((i = 0; i < lanes; i++)); do
  [ -s "runs/lane_$i.jsonl" ] || continue
  nohup setsid nice -n 19 "$bin" reproduce --jobs "runs/lane_$i.jsonl" --parallel 1 --out runs/results \
    >> "runs/lane_$i.out" 2>&1 < /dev/null &
  echo "lane $i: pid $!, log runs/lane_$i.out"
done
