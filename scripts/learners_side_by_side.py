#!/usr/bin/env python3
"""imfloco's PPO against rsl_rl's (rsl-rl-lib 5.x ``OnPolicyRunner`` on ``imfloco.rsl_rl``), on
one config at the same settings, seed by seed: iterations to walking, final tracking and CoT,
and the wall time of an iteration split into environment, inference and update.

    python scripts/learners_side_by_side.py configs/hand_crafted_flat.toml --seeds 1 2 3 \\
        --iterations 245 --out runs/learners
    # one known difference at a time, imfloco's learner only:
    python scripts/learners_side_by_side.py configs/hand_crafted_flat.toml --learners imfloco \\
        --ppo 'grad_clip = "per_network"' --out runs/learners_grad_clip

Each learner trains on one core (``sim.threads = 1``; imfloco's learner on a one-thread pool,
rsl_rl with ``torch.set_num_threads(1)``), one run after the other, so the two see the same
machine. The effective config (``OUT/config.toml``) is the given one with ``sim.threads = 1``
and ``train.save_interval`` = ``--save-interval``; nothing else changes. Every checkpoint is
evaluated at 1 m/s (``imfloco eval``, 100 worlds; rsl_rl's actor written as an imfloco policy
file after the same iterations, ``train_rsl_rl.py --export-every``), the last at 1, 1.5 and
2 m/s. "Walking" is ``time_to_walk.walks``: measured speed within 10 % of 1 m/s, v_x RMSE
≤ 0.15 m/s, no falls. Runs and evaluations already
in OUT are kept (re-running continues where it stopped; a cut-off run restarts from scratch
for rsl_rl, from its checkpoint for imfloco). Writes ``OUT/summary.json`` and prints the table,
then, with both learners at two or more seeds, rsl_rl's change against imfloco's per measure:
Welch's t over the seeds (the two learners' runs share no randomness, so nothing pairs them),
Holm-adjusted over the measures (``imfloco.welch``, ``imfloco.holm``: the report's code).
"""

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

import imfloco
from time_to_walk import walks  # the walking criterion of the AMP issue, one definition (scripts/)

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target/release/imfloco"
ONE_CORE = {**os.environ, "RAYON_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def effective_config(config: Path, save_interval: int, out: Path, ppo: list[str]) -> Path:
    """The config's full effective TOML with one world thread, the checkpoint interval set, and
    the `[ppo]` settings `ppo` ("key = value" lines) added: imfloco's switches for the known
    differences from rsl_rl (`grad_clip = "per_network"`, `minibatch_order = "once"`,
    `normalizer_update = "per_iteration"` with `obs_clip = 1e9`), for an ablation of one
    difference at a time."""
    text = subprocess.run([str(BIN), "train", "--config", str(config), "--print-config"], check=True,
                          capture_output=True, text=True).stdout
    given = {p.split("=", 1)[0].strip(): p for p in ppo}
    sections, section = [], None
    for line in text.splitlines():
        m = re.match(r"^\[(.+)\]$", line)
        section = m.group(1) if m else section
        sections.append(section)
    written = {l.split("=", 1)[0].strip() for l, sec in zip(text.splitlines(), sections) if sec == "ppo" and "=" in l}
    lines = []
    for line, section in zip(text.splitlines(), sections):
        key = line.split("=", 1)[0].strip() if "=" in line else None
        if section == "sim" and key == "threads":
            line = "threads = 1"
        if section == "train" and key == "save_interval":
            line = f"save_interval = {save_interval}"
        if section == "ppo" and key in given:
            line = given[key]
        lines.append(line)
        if line == "[ppo]":
            # The settings the printed config does not write (the switches at their defaults).
            lines.extend(p for k, p in given.items() if k not in written)
    path = out / "config.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def train_imfloco(config: Path, seed: int, iterations: int, run: Path) -> None:
    if (run / "checkpoints" / f"iter_{iterations:06d}.safetensors").exists():
        return
    cmd = [str(BIN), "train", "--config", str(config), "--seed", str(seed), "--iterations", str(iterations),
           "--out", str(run), "--quiet"]
    if (run / "checkpoints").exists():
        cmd.append("--resume")
    subprocess.run(cmd, check=True, env=ONE_CORE)


def train_rsl_rl(config: Path, seed: int, iterations: int, run: Path, save_interval: int) -> None:
    if (run / "policy.safetensors").exists():
        return
    run.mkdir(parents=True, exist_ok=True)
    with open(run / "train.out", "w") as out:
        subprocess.run([sys.executable, str(ROOT / "scripts/train_rsl_rl.py"), str(config), "--seed", str(seed),
                        "--iterations", str(iterations), "--threads", "1", "--out", str(run),
                        "--export-every", str(save_interval)], check=True, env=ONE_CORE, stdout=out)


def checkpoints(run: Path, learner: str) -> list[tuple[int, Path]]:
    """(iteration, policy or checkpoint file) of a run, in order."""
    folder = run / ("checkpoints" if learner == "imfloco" else "policies")
    found = [(int(re.search(r"iter_(\d+)", p.name).group(1)), p) for p in folder.glob("iter_*.safetensors")]
    return sorted(found)


def evaluate(policy: Path, out: Path, speeds: list[float]) -> list[dict]:
    if not (out / "eval.json").exists():
        subprocess.run([str(BIN), "eval", "--checkpoint", str(policy), "--worlds", "100", "--speeds",
                        ",".join(f"{s:g}" for s in speeds), "--out", str(out)], check=True, capture_output=True,
                       env=ONE_CORE)
    return json.loads((out / "eval.json").read_text())["results"]


def timing(run: Path, learner: str) -> dict:
    """Mean seconds per iteration: environment, inference, update, all."""
    if learner == "imfloco":
        rows = [json.loads(l) for l in (run / "log.jsonl").read_text().splitlines()]
        rows = [r for r in rows if "time_sim_s" in r]
        env = [r["time_sim_s"] for r in rows]
        inf = [r["time_inference_s"] for r in rows]
        upd = [r["time_update_s"] for r in rows]
    else:
        rows = [json.loads(l) for l in (run / "timing.jsonl").read_text().splitlines()]
        env = [r["env_s"] for r in rows]
        inf = [r["collect_s"] - r["env_s"] for r in rows]
        upd = [r["learn_s"] for r in rows]
    m = statistics.fmean
    return {"env_s": m(env), "inference_s": m(inf), "update_s": m(upd), "iteration_s": m(env) + m(inf) + m(upd)}


def summarise(run: Path, learner: str) -> dict:
    steps = []
    found = checkpoints(run, learner)
    for it, policy in found:
        r = evaluate(policy, run / "walk" / f"iter_{it:06d}", [1.0])[0]
        steps.append({"iteration": it, "speed": r["mean_speed"], "rmse": r["rmse"][0], "walks": walks([r], 100, False)})
    first = next((s["iteration"] for s in steps if s["walks"]), None)
    final = evaluate(found[-1][1], run / "eval", [1.0, 1.5, 2.0])
    return {"checkpoints": steps, "first_walking": first, "timing": timing(run, learner),
            "final": [{"speed": r["speed"], "mean_speed": r["mean_speed"], "rmse": r["rmse"][0],
                       "cot": r["cost_of_transport"], "falls": r["falls"]} for r in final]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config", type=Path)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--iterations", type=int, default=245, help="PPO iterations (245 × 512 × 24 ≈ 3.0 M steps)")
    ap.add_argument("--save-interval", type=int, default=25)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--learners", nargs="+", choices=["imfloco", "rsl_rl"], default=["imfloco", "rsl_rl"])
    ap.add_argument("--ppo", action="append", default=[], metavar="'KEY = VALUE'",
                    help="a [ppo] setting for imfloco's learner, e.g. 'grad_clip = \"per_network\"' (repeatable)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    config = effective_config(args.config, args.save_interval, args.out, args.ppo)
    summary = {"config": str(args.config), "iterations": args.iterations, "runs": {}}
    for seed in args.seeds:
        runs = {learner: args.out / learner / f"seed_{seed}" for learner in args.learners}
        if "imfloco" in runs:
            train_imfloco(config, seed, args.iterations, runs["imfloco"])
        if "rsl_rl" in runs:
            train_rsl_rl(config, seed, args.iterations, runs["rsl_rl"], args.save_interval)
        for learner, run in runs.items():
            summary["runs"][f"{learner}/seed_{seed}"] = summarise(run, learner)
            (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
    print_table(summary)
    print_comparison(summary)


def measures(run: dict) -> dict[str, float]:
    """The compared figures of one run: first walking iteration (NaN if it never walked),
    final CoT and v_x RMSE per speed, seconds per iteration."""
    out = {"first walking iteration": float(run["first_walking"] or "nan")}
    for r in run["final"]:
        out[f"CoT {r['speed']:g} m/s"] = r["cot"]
    for r in run["final"]:
        out[f"v_x RMSE {r['speed']:g} m/s"] = r["rmse"]
    out["s / iteration"] = run["timing"]["iteration_s"]
    return out


def comparison(summary: dict) -> list[tuple[str, list[float], list[float], dict, float]]:
    """(measure, imfloco's values, rsl_rl's values, Welch's change of rsl_rl against imfloco,
    its Holm-adjusted p) per measure; a run that never walked is left out of that measure."""
    groups = {"imfloco": [], "rsl_rl": []}
    for name, run in summary["runs"].items():
        groups[name.split("/")[0]].append(measures(run))
    if min(len(g) for g in groups.values()) < 2:
        return []
    rows = []
    for key in groups["imfloco"][0]:
        a, b = ([m[key] for m in groups[g] if m[key] == m[key]] for g in ("imfloco", "rsl_rl"))
        rows.append((key, a, b, imfloco.welch(a, b)))
    adjusted = imfloco.holm([w["p_value"] for *_, w in rows])
    return [(*row, h) for row, h in zip(rows, adjusted)]


def print_comparison(summary: dict) -> None:
    rows = comparison(summary)
    if not rows:
        return
    print("\n| measure | imfloco, mean ± sd | rsl_rl, mean ± sd | rsl_rl against imfloco: change "
          "[95 % Welch t interval], p (Holm over the measures) |")
    print("|---|---|---|---|")
    def group(v: list[float]) -> str:
        if not v:
            return "– (0 runs)"
        sd = f" ± {statistics.stdev(v):.2g}" if len(v) > 1 else ""
        return f"{statistics.fmean(v):.3g}{sd} ({len(v)} runs)"

    def change(w: dict, h: float) -> str:
        if not w["t_ci95"]:
            return "–" if w["mean_percent"] != w["mean_percent"] else f"{w['mean_percent']:+.1f} % (no interval)"
        return "{:+.1f} % [{:+.1f}, {:+.1f}], p = {:.3f} (Holm {:.3f})".format(
            w["mean_percent"], *w["t_ci95"], w["p_value"], h)

    for key, a, b, w, h in rows:
        print(f"| {key} | {group(a)} | {group(b)} | {change(w, h)} |")


def print_table(summary: dict) -> None:
    print("| learner, seed | first walking checkpoint | speed at 1 / 1.5 / 2 m/s | v_x RMSE | CoT | "
          "s / iteration: env + inference + update = all |")
    print("|---|---|---|---|---|---|")
    for name, s in summary["runs"].items():
        f, t = s["final"], s["timing"]
        cells = [" / ".join(f"{r[key]:.{digits}f}" for r in f) for key, digits in
                 (("mean_speed", 2), ("rmse", 3), ("cot", 3))]
        print(f"| {name} | {s['first_walking'] or 'none'} | {' | '.join(cells)} | "
              f"{t['env_s']:.2f} + {t['inference_s']:.2f} + {t['update_s']:.2f} = {t['iteration_s']:.2f} |")

if __name__ == "__main__":
    main()
