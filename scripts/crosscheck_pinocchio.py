#!/usr/bin/env python3
"""Cross-check `imfloco imf --cases` against Pinocchio on real quadruped URDFs.

Optional, not part of the test suite (it needs `pip install pin example-robot-data`).
For each URDF it draws random configurations (base pose, joint angles inside their limits,
an armature), asks imfloco for the IMF of each foot through the batch mode, and computes the
same with Pinocchio (free-flyer model, crba, LOCAL_WORLD_ALIGNED frame Jacobians). Prints
the largest relative differences of xi and Lambda.

    python3 scripts/crosscheck_pinocchio.py [--n 50] [--imfloco target/release/imfloco]
"""
import argparse, json, pathlib, shutil, subprocess, sys, tempfile
import numpy as np
import pinocchio as pin

ROBOTS = {  # name -> (URDF inside example-robot-data's robots/ folder, foot links)
    "solo12": ("solo_description/robots/solo12.urdf", ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]),
    "anymal_c": ("anymal_c_simple_description/urdf/anymal.urdf", ["LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"]),
    "go1": ("go1_description/urdf/go1.urdf", ["FL_foot", "FR_foot", "RL_foot", "RR_foot"]),
    "a1": ("a1_description/urdf/a1.urdf", ["FL_foot", "FR_foot", "RL_foot", "RR_foot"]),
    "hyq": ("hyq_description/robots/hyq_no_sensors.urdf", ["lf_foot", "rf_foot", "lh_foot", "rh_foot"]),
}

def robots_dir():
    """example-robot-data installs its URDFs under <prefix>/share/example-robot-data/robots."""
    for base in map(pathlib.Path, sys.path):
        for d in (base / "cmeel.prefix/share/example-robot-data/robots", base.parent.parent.parent / "share/example-robot-data/robots"):
            if d.is_dir():
                return d
    raise SystemExit("example-robot-data not found: pip install example-robot-data")

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--imfloco", default="target/release/imfloco")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    tmp = pathlib.Path(tempfile.mkdtemp())
    cases, expected = [], {}
    root = robots_dir()
    for name, (rel, feet) in ROBOTS.items():
        urdf_path = root / rel
        shutil.copy(urdf_path, tmp / f"{name}.urdf")
        model = pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer())
        data = model.createData()
        feet = [f for f in feet if model.existFrame(f)]
        for k in range(args.n):
            q = random_q(model, rng)
            arm = float(rng.choice([0.0, 1e-3, 0.03]))
            model.armature[:] = 0.0
            model.armature[6:] = arm
            pin.crba(model, data, q)
            H = np.triu(data.M) + np.triu(data.M, 1).T
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            for foot in feet:
                fid = model.getFrameId(foot)
                J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
                lam = np.linalg.inv(J @ np.linalg.solve(H, J.T))
                Jb = J[:, :6]
                lamL = np.linalg.inv(Jb @ np.linalg.solve(H[:6, :6], Jb.T))
                xi = np.linalg.det(np.eye(3) - lam @ np.linalg.inv(lamL))
                cid = f"{name}-{k}-{foot}"
                expected[cid] = (xi, lam, lamL)
                jq = {model.names[j]: float(q[model.joints[j].idx_q]) for j in range(2, model.njoints)}
                # Pinocchio's free-flyer quaternion is x y z w.
                cases.append({"id": cid, "model": f"{name}.urdf", "base_pos": q[:3].tolist(),
                              "base_quat_wxyz": [q[6], q[3], q[4], q[5]], "joints": jq,
                              "foot": foot, "armature": arm})
    (tmp / "cases.jsonl").write_text("".join(json.dumps(c) + "\n" for c in cases))
    out = subprocess.run([args.imfloco, "imf", "--cases", str(tmp / "cases.jsonl"), "--models", str(tmp)],
                         capture_output=True, text=True)
    if out.stderr.strip():
        print(out.stderr.strip())
    worst = {}
    for line in out.stdout.splitlines():
        row = json.loads(line)
        if "error" in row:
            print("error:", row); continue
        xi, lam, lamL = expected[row["id"]]
        robot = row["id"].split("-")[0]
        e_xi = abs(row["xi"] - xi) / max(abs(xi), 1e-300)
        e_l = np.abs(np.array(row["Lambda"]) - lam).max() / np.abs(lam).max()
        e_ll = np.abs(np.array(row["Lambda_L"]) - lamL).max() / np.abs(lamL).max()
        w = worst.setdefault(robot, [0, 0.0, 0.0, 0.0, 1.0, 0.0])
        w[0] += 1; w[1] = max(w[1], e_xi); w[2] = max(w[2], e_l); w[3] = max(w[3], e_ll)
        w[4] = min(w[4], xi); w[5] = max(w[5], xi)
    print(f"{'robot':8} {'cases':>5} {'max rel err xi':>15} {'Lambda':>10} {'Lambda_L':>10}   xi range")
    for robot, (n, a, b, c, lo, hi) in worst.items():
        print(f"{robot:8} {n:5d} {a:15.2e} {b:10.2e} {c:10.2e}   [{lo:.3g}, {hi:.3g}]")
    return 0 if worst and max(max(w[1:4]) for w in worst.values()) < 1e-9 else 1

def random_q(model, rng):
    q = pin.neutral(model)
    q[:3] = rng.uniform(-1, 1, 3)
    quat = rng.normal(size=4); quat /= np.linalg.norm(quat)
    q[3:7] = quat
    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    lo = np.where(np.isfinite(lo) & (lo > -10), lo, -np.pi); hi = np.where(np.isfinite(hi) & (hi < 10), hi, np.pi)
    q[7:] = rng.uniform(lo, hi)
    return q

if __name__ == "__main__":
    sys.exit(main())
