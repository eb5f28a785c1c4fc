#!/usr/bin/env python3
"""The top speed a policy tracks: `imfloco eval` of one checkpoint or `policy.safetensors` at a
sweep of commanded speeds (straight ahead, the paper's protocol otherwise), and the highest
commanded speed up to which every speed of the sweep meets the criterion of `time_to_walk.walks`
(measured speed within 10 %, v_x RMSE ≤ 0.15 m/s, no falls; `--rough`: falls ≤ 5 % of worlds).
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


def top_speed(results, worlds, rough):
    """The highest commanded speed below which (it included) every result walks; None if the
    slowest does not."""
    top = None
    for r in sorted(results, key=lambda r: r["speed"]):
        if not walks([r], worlds, rough):
            break
        top = r["speed"]
    return top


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
    top = top_speed(results, worlds, args.rough)
    print(f"\ntop speed tracked: {f'{top:g} m/s' if top is not None else 'none (not even the slowest)'}")


if __name__ == "__main__":
    main()
