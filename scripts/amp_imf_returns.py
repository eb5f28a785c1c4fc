#!/usr/bin/env python3
"""Standing still in a high-ξ posture against walking at the command, under the paper's AMP
weights (task 2.5 / 1.5 on eq. 15, IMF 10.0, style 2.0), per control step and as a discounted
return. ξ comes from `imfloco imf --cases` (the same MuJoCo H and Jacobians as training) on a
grid of symmetric postures; the task reward's expectation over the config's command ranges is
sampled. Usage (from the repository root, after `cargo build --release -p imfloco`):

    python3 scripts/amp_imf_returns.py [--config configs/amp_imf_flat.toml]

It prints, for the model's armature and for the armature-free H, the per-step rewards of both
behaviours with the style reward scaled by dt (eq. 16 on one scale, `amp.style_scale = "dt"`)
and per step (`"per_step"`, AMP_for_hardware / amp-rsl-rl), and the style margin walking needs
to out-earn standing.
"""
import argparse
import itertools
import json
import math
import random
import subprocess
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LEGS = ["FL", "FR", "RL", "RR"]
STAND = ((0.6, -1.2), (0.6, -1.2))  # the model's `stand` keyframe: (hip pitch, knee) front, rear


def xi_grid(model: Path, armature):
    """Mean ξ over the 4 feet for each posture of a grid: (hip pitch, knee) of the front pair and
    of the rear pair independently (left and right alike, abduction 0), and the stand keyframe."""
    legs = list(itertools.product([-1.5 + 0.25 * k for k in range(17)], [-2.6 + 0.2 * k for k in range(12)]))
    grid = [(f, r) for f in legs for r in legs] + [STAND]
    cases = []
    for i, (front, rear) in enumerate(grid):
        joints = {}
        for leg in LEGS:
            hp, kn = front if leg[0] == "F" else rear
            joints.update({f"{leg}_hip_abduction": 0.0, f"{leg}_hip_pitch": hp, f"{leg}_knee": kn})
        for leg in LEGS:
            case = {"id": [i, leg], "model": model.name, "base_pos": [0, 0, 0.34],
                    "base_quat_wxyz": [1, 0, 0, 0], "joints": joints, "foot": f"{leg}_foot"}
            if armature is not None:
                case["armature"] = armature
            cases.append(json.dumps(case))
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "cases.jsonl"
        src.write_text("\n".join(cases) + "\n")
        out = subprocess.run([str(ROOT / "target/release/imfloco"), "imf", "--cases", str(src),
                              "--models", str(model.parent)], check=True, capture_output=True,
                             text=True).stdout
    xi = {}
    for line in out.splitlines():
        row = json.loads(line)
        if "error" in row:
            raise SystemExit(f"imfloco imf: {row}")
        xi.setdefault(row["id"][0], []).append(row["xi"])
    means = {grid[i]: sum(v) / len(v) for i, v in xi.items()}
    return means


def r_imf(xi, eps=1e-6):
    return -math.log(max(1.0 - xi, eps))


def standing_task(cfg, n=200_000, seed=0):
    """E[2.5 exp(−‖v_cmd‖) + 1.5 exp(−|ω_cmd|)] for a robot at rest, over the command ranges."""
    c, w = cfg["commands"], cfg["rewards"]["weights"]
    rng = random.Random(seed)
    total = 0.0
    for _ in range(n):
        vx, vy = rng.uniform(*c["lin_vel_x"]), rng.uniform(*c["lin_vel_y"])
        wz = rng.uniform(*c["ang_vel_yaw"])
        if math.hypot(vx, vy) < cfg["commands"].get("zero_below", 0.0):
            vx = vy = 0.0
        total += w["task_lin_vel"] * math.exp(-math.hypot(vx, vy)) + w["task_ang_vel"] * math.exp(-abs(wz))
    return total / n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/amp_imf_flat.toml")
    ap.add_argument("--walking-xi", type=float, nargs=2, default=None, metavar=("MODEL", "FREE"),
                    help="mean ξ of a walking gait with the model's and the armature-free H "
                         "(default: the model's `stand` keyframe)")
    args = ap.parse_args()
    printed = subprocess.run([str(ROOT / "target/release/imfloco"), "train", "--config", args.config,
                              "--print-config"], check=True, capture_output=True, text=True).stdout
    cfg = tomllib.loads(printed)
    w = cfg["rewards"]["weights"]
    dt = cfg["sim"]["timestep"] * cfg["sim"]["decimation"]
    gamma = cfg["ppo"]["gamma"]
    style_w = cfg["amp"]["style_weight"]
    walk_task = w["task_lin_vel"] + w["task_ang_vel"]
    stand_task = standing_task(cfg)
    model = ROOT / cfg["robot"]["model"]
    print(f"{args.config}: dt {dt} s, γ {gamma}, weights task {w['task_lin_vel']} / {w['task_ang_vel']}, "
          f"IMF {w.get('imf', 0.0)}, style {style_w}")
    print(f"task reward per step (unscaled): walking at the command {walk_task:.3f}, "
          f"standing still {stand_task:.3f} (expectation over the command ranges)")
    for k, (label, arm) in enumerate([("model armature", None), ("armature-free H", 0.0)]):
        means = xi_grid(model, arm)
        best = max(means, key=means.get)
        stand_keyframe = means[STAND]
        walk_xi = args.walking_xi[k] if args.walking_xi is not None else stand_keyframe
        print(f"\n{label}: highest mean ξ on the grid {means[best]:.3f} at (hip pitch, knee) front "
              f"{best[0][0]:.2f}, {best[0][1]:.2f}, rear {best[1][0]:.2f}, {best[1][1]:.2f}; "
              f"at the stand keyframe {stand_keyframe:.3f}; "
              f"walking gait assumed at ξ {walk_xi:.3f}")
        imf_w = w.get("imf", 0.0)
        stand_env = dt * (stand_task + imf_w * r_imf(means[best]))
        walk_env = dt * (walk_task + imf_w * r_imf(walk_xi))
        print(f"  environment reward per step (× dt): standing {stand_env:.4f}, walking {walk_env:.4f}; "
              f"returns /(1−γ): {stand_env / (1 - gamma):.2f} vs {walk_env / (1 - gamma):.2f}")
        gap = stand_env - walk_env
        for scale, factor in [("dt", dt), ("per_step", 1.0)]:
            need = gap / (style_w * factor)
            verdict = ("walking out-earns standing with no style reward at all" if need <= 0 else
                       f"walking out-earns standing only if its style reward exceeds standing's by {need:.3f}"
                       + (" (> 1, the style reward's whole range: impossible)" if need > 1 else ""))
            print(f"  style_scale = \"{scale}\": {verdict}")


if __name__ == "__main__":
    main()
