#!/usr/bin/env python3
"""Time to walk: evaluates every checkpoint of a training run (`imfloco eval`, the paper's
protocol: 100 worlds, 1 / 1.5 / 2 m/s straight ahead) and prints, per checkpoint, the measured
speed, v_x RMSE and falls per speed, the discriminator's mean D on expert and policy pairs and
the style reward per step from the run's log, and whether the checkpoint walks: measured speed
within 10 % of every command, v_x RMSE ≤ 0.15 m/s, no falls (the AMP issue's criterion).

    python3 scripts/time_to_walk.py RUN_DIR [--speeds 1 1.5 2] [--worlds 100] [--every 1]

RUN_DIR is an `imfloco train --out` folder (its `checkpoints/` and `log.jsonl`). The
evaluations are written to RUN_DIR/walk/iter_<k>/ (kept: the script does not evaluate a
checkpoint twice). Training wall time is the log's `wall_s` at the checkpoint's iteration, the
time the run trained (it includes whatever else shared the machine with it).
"""
import argparse
import json
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def walks(results, tol=0.10, rmse_max=0.15):
    return all(abs(r["mean_speed"] - r["speed"]) <= tol * r["speed"] and r["rmse"][0] <= rmse_max
               and r["falls"] == 0 for r in results)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run", type=Path)
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 1.5, 2.0])
    ap.add_argument("--worlds", type=int, default=100)
    ap.add_argument("--every", type=int, default=1, help="evaluate every k-th checkpoint")
    args = ap.parse_args()
    log = {}
    for line in (args.run / "log.jsonl").read_text().splitlines():
        row = json.loads(line)
        if "iteration" in row and "mean_speed" in row:
            log[row["iteration"]] = row
    ckpts = sorted(args.run.glob("checkpoints/iter_*.safetensors"))[:: args.every]
    print(f"{args.run}: {len(ckpts)} checkpoints; criterion: speed within 10 %, v_x RMSE ≤ 0.15 m/s, "
          f"no falls, at {' / '.join(f'{s:g}' for s in args.speeds)} m/s")
    print("| iteration | env steps | train wall [s] | " + " | ".join(
        f"{s:g} m/s: speed, RMSE v_x, falls" for s in args.speeds) + " | D expert / policy | style / step | walks |")
    print("|---" * (5 + len(args.speeds)) + "|")
    first = None
    for c in ckpts:
        it = int(re.search(r"iter_(\d+)", c.name).group(1))
        out = args.run / "walk" / f"iter_{it:06d}"
        if not (out / "eval.json").exists():
            subprocess.run([str(ROOT / "target/release/imfloco"), "eval", "--checkpoint", str(c),
                            "--worlds", str(args.worlds), "--speeds", ",".join(str(s) for s in args.speeds),
                            "--out", str(out)], check=True, capture_output=True)
        res = json.loads((out / "eval.json").read_text())["results"]
        row = log.get(it, {})
        disc = row.get("disc") or {}
        ok = walks(res)
        first = first or (ok and it)
        cells = " | ".join(f"{r['mean_speed']:.2f}, {r['rmse'][0]:.3f}, {r['falls']}" for r in res)
        d = f"{disc['d_expert']:.2f} / {disc['d_policy']:.2f}" if disc else "–"
        print(f"| {it} | {row.get('env_steps', 0):,} | {row.get('wall_s', float('nan')):.0f} | {cells} | {d} | "
              f"{row.get('mean_style_reward', float('nan')):.3f} | {'yes' if ok else 'no'} |")
    print(f"\nfirst walking checkpoint: {('iteration ' + str(first)) if first else 'none'}")


if __name__ == "__main__":
    main()
