#!/usr/bin/env python3
"""Which of the discriminator's inputs a reference clip holds constant. D's state is
`motion::write_amp_state`: θ and θ̇ of every joint, the feet in the base frame, v_b, ω_b and the
base height; a clip frame (`crates/motion/src/format.rs`) has base position, quaternion, θ, feet,
v_b, ω_b, θ̇, feet velocities. An input with no spread over a clip is one the policy can never
match exactly, so D can tell policy from reference by it alone.

    python3 scripts/disc_constant_inputs.py models/husky/motions/*.json [runs/dog/*.json]
"""
import json
import statistics
import sys


def state_columns(d):
    joints, feet = d["Joints"], d["Feet"]
    J, F = len(joints), len(feet)
    o = 7
    q = [(o + k, f"θ {j}") for k, j in enumerate(joints)]
    o += J
    fp = [(o + 3 * k + a, f"foot {f} {'xyz'[a]}") for k, f in enumerate(feet) for a in range(3)]
    o += 3 * F
    v = [(o + a, f"v_b {'xyz'[a]}") for a in range(3)]
    o += 3
    w = [(o + a, f"ω_b {'xyz'[a]}") for a in range(3)]
    o += 3
    qd = [(o + k, f"θ̇ {j}") for k, j in enumerate(joints)]
    return q + qd + fp + v + w + [(2, "base height")]


for path in sys.argv[1:]:
    d = json.load(open(path))
    cols = list(zip(*d["Frames"]))
    names = state_columns(d)
    constant = [n for i, n in names if statistics.pstdev(cols[i]) < 1e-9]
    print(f"{path}: {len(constant)} of {len(names)} inputs constant: {', '.join(constant)}")
