"""Timings of the Python package, each against a peer measured in the same run:

1. ``imfloco.imf_from_matrices`` for N = 4096 states x 4 feet of an nv = 18 robot (a
   Go1/ANYmal-sized H) against the same formula in batched numpy (``np.linalg``);
2. ``imfloco.VecEnv.step`` against the Rust environment's own rate (``imfloco bench env``,
   "env + IMF" column) for the same config and number of worlds.

    .venv/bin/python scripts/bench_python.py [--imfloco target/release/imfloco] [--config C] [--worlds 256]
"""

import argparse
import re
import subprocess
import time
from pathlib import Path

import numpy as np

import imfloco

ROOT = Path(__file__).resolve().parents[1]


def median_time(f, repeats=7):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def numpy_xi(H, J, n_base=6):
    """ξ = det(I − Λ Λ_L⁻¹), Λ = (J H⁻¹ Jᵀ)⁻¹, Λ_L⁻¹ = J_b H_bb⁻¹ J_bᵀ, batched."""
    Hinv = np.linalg.inv(H)[:, None]
    lam = np.linalg.inv(J @ Hinv @ J.swapaxes(-1, -2))
    Jb = J[..., :n_base]
    mob_l = Jb @ np.linalg.inv(H[:, :n_base, :n_base])[:, None] @ Jb.swapaxes(-1, -2)
    return np.linalg.det(np.eye(3) - lam @ mob_l)


def bench_imf(n=4096, feet=4, nv=18):
    rng = np.random.default_rng(0)
    A = rng.normal(size=(n, nv, nv))
    H = A @ A.swapaxes(1, 2) + nv * np.eye(nv)
    J = rng.normal(size=(n, feet, 3, nv))
    ours = median_time(lambda: imfloco.imf_from_matrices(H, J))
    peer = median_time(lambda: numpy_xi(H, J))
    err = np.abs(imfloco.imf_from_matrices(H, J)[0] - numpy_xi(H, J)).max()
    print(f"imf_from_matrices, N = {n} x {feet} feet, nv = {nv}: imfloco {1e6 * ours / n:.2f} us/env, "
          f"numpy {1e6 * peer / n:.2f} us/env = {peer / ours:.1f}x (largest |xi difference| {err:.1e})")


def bench_env(imfloco_bin, config, worlds, steps=50, rounds=5):
    # The workload of `imfloco bench env`: zero actions (the default pose) after 10 steps;
    # rounds alternate between VecEnv.step from Python and the same worlds stepped natively.
    env = imfloco.VecEnv(config, num_envs=worlds, seed=1)
    env.reset(seed=1)
    zeros = np.zeros(env.action_space.shape, np.float32)
    for _ in range(10):
        env.step(zeros)
    py, native = [], []
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(steps):
            env.step(zeros)
        py.append(worlds * steps / (time.perf_counter() - t))
        native.append(env._env.native_rate(steps))
    ours, rust = float(np.median(py)), float(np.median(native))
    out = subprocess.run([imfloco_bin, "bench", "env", "--config", str(config), "--worlds", str(worlds), "--steps",
                          str(steps)], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    rows = [l.split() for l in out.splitlines() if re.match(rf"\s*{worlds}\s+\d+\s", l)]
    cli = float(rows[-1][4].rstrip("/s"))  # "env + IMF", most threads
    print(f"VecEnv.step, {config}, {worlds} worlds: Python {ours:.0f} control steps/s, the same worlds stepped "
          f"natively {rust:.0f}/s = {ours / rust:.2f}x (imfloco bench env, env + IMF: {cli:.0f}/s)")


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--imfloco", default=str(ROOT / "target" / "release" / "imfloco"))
    p.add_argument("--config", default=str(ROOT / "configs" / "hand_crafted_imf_flat.toml"))
    p.add_argument("--worlds", type=int, default=256)
    a = p.parse_args()
    bench_imf()
    bench_env(a.imfloco, a.config, a.worlds)
