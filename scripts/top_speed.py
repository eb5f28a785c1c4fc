#!/usr/bin/env python3
"""The top speed a policy tracks: `imfloco eval` of one checkpoint or `policy.safetensors` at a
sweep of commanded speeds (straight ahead, the paper's protocol otherwise), and the band it
tracks: the highest commanded speed that meets the criterion of `time_to_walk.walks` (measured
speed within 10 %, v_x RMSE ≤ 0.15 m/s, no falls; `--rough`: falls ≤ 5 % of worlds), and the
slowest speed from which every speed of the sweep up to it does. (The band need not reach the
slowest speed: 10 % of 0.25 m/s is 2.5 cm/s, which a policy trained for 0–2 m/s may miss while
it tracks 1 m/s.)
The energy issue's question for a robot under its servos' torque–speed limit (`sim.actuator =
"dc_motor"`): which speeds can it walk at, so that its pair is evaluated there (`[eval] speeds`).

    python3 scripts/top_speed.py CHECKPOINT [--speeds 0.25 0.5 0.75 1 1.25 1.5 1.75 2] [--worlds 100] [--out DIR]

The evaluation is written to DIR (default: next to the checkpoint, `top_speed/`) and kept for
the same sweep and world count.
"""
import argparse
import json
import subprocess
from pathlib import Path

from time_to_walk import walks  # one walking criterion (scripts/)

ROOT = Path(__file__).resolve().parent.parent


def tracked_band(results, worlds, rough):
    """(slowest, highest) commanded speed of the band the policy tracks: the highest speed that
    walks, and the slowest from which every speed of the sweep up to it walks; None if none
    walks."""
    ordered = sorted(results, key=lambda r: r["speed"])
    ok = [walks([r], worlds, rough) for r in ordered]
    if not any(ok):
        return None
    hi = max(i for i, w in enumerate(ok) if w)
    lo = hi
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    return ordered[lo]["speed"], ordered[hi]["speed"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0])
    ap.add_argument("--worlds", type=int, default=100)
    ap.add_argument("--rough", action="store_true", help="the rough criterion (falls <= 5 %% of worlds)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    checkpoint = args.checkpoint.resolve()
    out = (args.out or args.checkpoint.parent / "top_speed").resolve()
    record = json.loads((out / "eval.json").read_text()) if (out / "eval.json").exists() else None
    # A kept evaluation of another sweep or world count is not this one's: evaluate again.
    if not record or record["protocol"]["speeds"] != args.speeds or record["protocol"]["worlds"] != args.worlds:
        # From the repository's root: a policy's config names its robot model relative to it.
        subprocess.run([str(ROOT / "target/release/imfloco"), "eval", "--checkpoint", str(checkpoint),
                        "--worlds", str(args.worlds), "--speeds", ",".join(f"{s:g}" for s in args.speeds),
                        "--out", str(out)], check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
        record = json.loads((out / "eval.json").read_text())
    results, worlds = record["results"], record["protocol"]["worlds"]
    print("| commanded [m/s] | measured [m/s] | v_x RMSE [m/s] | falls | walks |\n|---|---|---|---|---|")
    for r in results:
        ok = walks([r], worlds, args.rough)
        print(f"| {r['speed']:g} | {r['mean_speed']:.2f} | {r['rmse'][0]:.3f} | {r['falls']} | {'yes' if ok else 'no'} |")
    band = tracked_band(results, worlds, args.rough)
    print("\ntop speed tracked: " + (f"{band[1]:g} m/s (every speed of the sweep from {band[0]:g} m/s up to it)"
                                     if band else "none (no speed of the sweep)"))


if __name__ == "__main__":
    main()
