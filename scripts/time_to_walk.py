#!/usr/bin/env python3
"""Time to walk: evaluates every checkpoint of a training run (`imfloco eval`, the paper's
protocol: 100 worlds, 1 / 1.5 / 2 m/s straight ahead) and prints, per checkpoint, the measured
speed, v_x RMSE and falls per speed, the discriminator's mean D on expert and policy pairs and
the style reward per step from the run's log, and whether the checkpoint walks: measured speed
within 10 % of every command, v_x RMSE ≤ 0.15 m/s, no falls (the AMP issue's criterion). With
--rough the rough issue's criterion (speed within 10 %, at most 5 % of the worlds fell), checked at
each speed alone as well (that issue asks for 1.5 m/s), and the curriculum's ceiling.

    python3 scripts/time_to_walk.py RUN_DIR [--speeds 1 1.5 2] [--worlds 100] [--every 1] [--rough]

RUN_DIR is an `imfloco train --out` folder (its `checkpoints/` and `log.jsonl`). The
evaluations are written to RUN_DIR/walk/iter_<k>/ (kept: the script does not evaluate a
checkpoint twice). Training wall time is the log's `wall_s` at the checkpoint's iteration, the
time the run trained (it includes whatever else shared the machine with it).
"""
import argparse
import json
import re
import subprocess
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def walks(results, worlds, rough, tol=0.10, rmse_max=0.15):
    """Flat (the AMP issue's): speed within 10 %, v_x RMSE <= 0.15 m/s, no falls. Rough (the rough
    issue's, on the evaluation terrain of docs/rough.md): speed within 10 %, at most 5 % of the
    worlds fell."""
    if rough:
        # The share of worlds that fell; a record from before that count gives its falls (episodes
        # ended early, a world counted once per fall), an upper bound.
        return all(abs(r["mean_speed"] - r["speed"]) <= tol * r["speed"]
                   and (r.get("worlds_fallen") if r.get("worlds_fallen") is not None else r["falls"]) <= 0.05 * worlds
                   for r in results)
    return all(abs(r["mean_speed"] - r["speed"]) <= tol * r["speed"] and r["rmse"][0] <= rmse_max
               and r["falls"] == 0 for r in results)


def falls(r):
    """Falls (episodes ended early), with the worlds that fell where the record counts them."""
    return f"{r['falls']} ({r['worlds_fallen']} worlds)" if r.get("worlds_fallen") is not None else f"{r['falls']}"


def curriculum_levels(run):
    """The training terrain's difficulty levels, from the run's effective config."""
    with open(run / "config.toml", "rb") as f:
        return tomllib.load(f)["terrain"]["levels"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run", type=Path)
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 1.5, 2.0])
    ap.add_argument("--worlds", type=int, default=100)
    ap.add_argument("--every", type=int, default=1, help="evaluate every k-th checkpoint")
    ap.add_argument("--rough", action="store_true",
                    help="the rough criterion (at most 5 %% of the worlds fell, no RMSE bound) and the curriculum level")
    args = ap.parse_args()
    log = {}
    for line in (args.run / "log.jsonl").read_text().splitlines():
        row = json.loads(line)
        if "iteration" in row and "mean_speed" in row:
            log[row["iteration"]] = row
    ckpts = sorted(args.run.glob("checkpoints/iter_*.safetensors"))[:: args.every]
    rule = "at most 5 % of the worlds fell" if args.rough else "v_x RMSE ≤ 0.15 m/s, no falls"
    print(f"{args.run}: {len(ckpts)} checkpoints; criterion: speed within 10 %, {rule}, "
          f"at {' / '.join(f'{s:g}' for s in args.speeds)} m/s")
    extra = "curriculum level (mean) / top-level share" if args.rough else "D expert / policy | style / step"
    print("| iteration | env steps | train wall [s] | " + " | ".join(
        f"{s:g} m/s: speed, RMSE v_x, falls" for s in args.speeds) + f" | {extra} | walks |")
    print("|---" * (4 + len(args.speeds) + (1 if args.rough else 2)) + "|")
    first = None
    first_at = {}  # speed -> the first checkpoint meeting the criterion at that speed alone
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
        ok = walks(res, args.worlds, args.rough)
        first = first or (ok and it)
        passing = [r["speed"] for r in res if walks([r], args.worlds, args.rough)]
        for v in passing:
            first_at.setdefault(v, it)
        cells = " | ".join(f"{r['mean_speed']:.2f}, {r['rmse'][0]:.3f}, {falls(r)}" for r in res)
        if args.rough:
            extra = f"{row.get('terrain_level', float('nan')):.2f} / {row.get('top_level_share', float('nan')):.2f}"
        else:
            d = f"{disc['d_expert']:.2f} / {disc['d_policy']:.2f}" if disc else "–"
            extra = f"{d} | {row.get('mean_style_reward', float('nan')):.3f}"
        verdict = "yes" if ok else (f"at {', '.join(f'{v:g}' for v in passing)} m/s" if passing else "no")
        print(f"| {it} | {row.get('env_steps', 0):,} | {row.get('wall_s', float('nan')):.0f} | {cells} | {extra} | "
              f"{verdict} |")
    print(f"\nfirst walking checkpoint: {('iteration ' + str(first)) if first else 'none'}")
    for v in args.speeds:
        print(f"first checkpoint meeting the criterion at {v:g} m/s alone: "
              f"{('iteration ' + str(first_at[v])) if v in first_at else 'none'}")
    if args.rough:
        levels = curriculum_levels(args.run)
        print(f"curriculum ceiling at {levels} levels (a world that solves every level, legged_gym's rule: "
              f"the top level's solvers go to a random level): mean level {2 * (levels - 1) / 3:.2f}, "
              f"top-level share {2 / (levels + 1):.2f}")


if __name__ == "__main__":
    main()
