#!/usr/bin/env python3
"""Trains an imfloco config with rsl_rl's PPO (rsl-rl-lib 5.x ``OnPolicyRunner``) on the same
Rust environment, at the config's ``[ppo]`` settings (``imfloco.rsl_rl.train_cfg``), and saves
the actor as ``OUT/policy.safetensors``, which ``imfloco eval`` and ``imfloco export`` read.

    pip install "./python[rsl_rl]"
    python scripts/train_rsl_rl.py configs/hand_crafted_flat.toml --iterations 150 --out runs/rsl_hc
    imfloco eval --checkpoint runs/rsl_hc/policy.safetensors --out runs/rsl_hc/eval

rsl_rl writes its own checkpoints (``model_<it>.pt``, every ``train.save_interval``) and
TensorBoard log into OUT; the policy file is written at the end. ``OUT/timing.jsonl`` has
rsl_rl's collection and learning seconds per iteration (environment + inference, and the
update).
"""

import argparse
import json
import sys
import time
from pathlib import Path

import torch
from rsl_rl.runners import OnPolicyRunner

from imfloco.rsl_rl import RslRlVecEnv, save_policy, train_cfg


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--iterations", type=int, help="PPO iterations (default: the config's train.iterations)")
    ap.add_argument("--seed", type=int, help="overrides train.seed and env.seed")
    ap.add_argument("--num-envs", type=int, help="overrides env.num_worlds")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--export-every", type=int, default=0, metavar="N",
                    help="also write the actor after every N-th iteration (and the last) as "
                         "OUT/policies/iter_<iterations done>.safetensors, on imfloco's checkpoint grid")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        env = RslRlVecEnv(args.config, args.num_envs, args.seed)
    except ValueError as e:
        sys.exit(f"error: {e}")
    cfg = train_cfg(env.cfg)
    iterations = args.iterations or env.cfg["train"]["iterations"]
    args.out.mkdir(parents=True, exist_ok=True)
    # rsl_rl leaves torch's generator to the caller (IsaacLab's train.py seeds it): seeded here, so the
    # same config and seed train the same actor.
    torch.manual_seed(cfg["seed"])
    runner = OnPolicyRunner(env, cfg, log_dir=str(args.out), device="cpu")
    steps = env.num_envs * cfg["num_steps_per_env"]
    timing = open(args.out / "timing.jsonl", "w")
    log = runner.logger.log
    env_s = [0.0]
    step = env.step

    def timed_step(actions):
        t = time.perf_counter()
        out = step(actions)
        env_s[0] += time.perf_counter() - t
        return out

    env.step = timed_step

    def log_and_time(**kw):
        # rsl_rl's own split of each iteration, collection (environment + inference) and update,
        # with the environment's share of the collection timed around `env.step`.
        timing.write(json.dumps({"iteration": kw["it"] + 1, "collect_s": kw["collect_time"],
                                 "learn_s": kw["learn_time"], "env_s": env_s[0]}) + "\n")
        timing.flush()
        env_s[0] = 0.0
        done = kw["it"] + 1
        if args.export_every and (done % args.export_every == 0 or done == kw["total_it"]):
            # After the update: the actor the iteration's checkpoint would hold.
            (args.out / "policies").mkdir(exist_ok=True)
            save_policy(runner.alg.actor, args.config, args.out / "policies" / f"iter_{done:06d}.safetensors",
                        iteration=done, env_steps=done * steps)
        return log(**kw)

    runner.logger.log = log_and_time
    t0 = time.time()
    runner.learn(iterations)
    timing.close()
    done = runner.current_learning_iteration + 1
    save_policy(runner.alg.actor, args.config, args.out / "policy.safetensors", iteration=done,
                env_steps=done * steps)
    print(f"{args.out / 'policy.safetensors'}: {done} iterations, {done * steps:,} environment steps, "
          f"{time.time() - t0:.1f} s")


if __name__ == "__main__":
    main()
