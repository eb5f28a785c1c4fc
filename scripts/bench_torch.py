#!/usr/bin/env python3
"""The PyTorch peer of `imfloco bench learn --peer PYTHON`: the same two workloads, timed the
same way, printed as one JSON object for the bench to read.

Set-up (once, outside the repository): `python3 -m venv torchenv && torchenv/bin/pip install torch numpy`
(PyPI's Linux wheel is a CUDA build; it runs on the CPU). Then
`imfloco bench learn --peer torchenv/bin/python`, or this script alone.

Workloads (the paper's sizes; crates/imfloco/src/bench.rs times the same):
  actor step: 56-512-256-128-12 ELU, minibatch 4096, forward + MSE loss + backward + Adam
  discriminator step: 102-1024-512-1 LeakyReLU(0.2), 4096 expert + 4096 policy pairs, LSGAN loss
      (D(expert)-1)^2 + (D(policy)+1)^2 plus w_gp * mean ||dD/dx||^2 at the expert samples
      (create_graph=True), backward + Adam
  inference: the actor's forward pass under no_grad at a rollout batch (the number of worlds)
With --bf16, every forward pass and loss runs under torch.autocast("cpu", dtype=torch.bfloat16)
(PyTorch's mixed precision: bf16 products, f32 master weights and optimiser) — the peer of
imfloco's precision = "bf16".
Rates are samples/s: the median of --samples timings of several steps each, after warm-up.
"""
import argparse
import json
import statistics
import time

import torch
import torch.nn as nn


def mlp(sizes, act):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(act())
    return nn.Sequential(*layers)


def timed(step, n_steps, samples, batch):
    for _ in range(3):
        step()
    rates = []
    for _ in range(samples):
        t = time.perf_counter()
        for _ in range(n_steps):
            step()
        rates.append(batch * n_steps / (time.perf_counter() - t))
    return statistics.median(rates)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--samples", type=int, default=5)
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--inference-batch", type=int, default=256)
    ap.add_argument("--bf16", action="store_true")
    args = ap.parse_args()
    autocast = lambda: torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.bf16)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    b = args.batch

    actor = mlp([56, 512, 256, 128, 12], nn.ELU)
    opt = torch.optim.Adam(actor.parameters(), lr=1e-5)
    x = torch.rand(b, 56) * 2 - 1
    y = torch.zeros(b, 12)

    def actor_step():
        opt.zero_grad(set_to_none=True)
        with autocast():
            loss = ((actor(x).float() - y) ** 2).mean()
        loss.backward()
        opt.step()

    disc = mlp([102, 1024, 512, 1], lambda: nn.LeakyReLU(0.2))
    dopt = torch.optim.Adam(disc.parameters(), lr=1e-4)
    xe = torch.rand(b, 102) * 2 - 1
    xp = torch.rand(b, 102) * 2 - 1

    def disc_step():
        dopt.zero_grad(set_to_none=True)
        e = xe.clone().requires_grad_(True)
        with autocast():
            de = disc(e).float()
            dp = disc(xp).float()
            loss = ((de - 1) ** 2).mean() + ((dp + 1) ** 2).mean()
            g = torch.autograd.grad(de.sum(), e, create_graph=True)[0]
            loss = loss + 10.0 * (g.float().pow(2).sum(dim=1)).mean()
        loss.backward()
        dopt.step()

    xi = torch.rand(args.inference_batch, 56) * 2 - 1

    def inference():
        with torch.no_grad(), autocast():
            actor(xi)

    out = {
        "peer": f"PyTorch {torch.__version__}",
        "threads": torch.get_num_threads(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "blas": "MKL" if torch.backends.mkl.is_available() else "other",
        "actor_step": timed(actor_step, 20, args.samples, b),
        "disc_step": timed(disc_step, 10, args.samples, 2 * b),
        "inference": timed(inference, 200, args.samples, args.inference_batch),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
