#!/usr/bin/env python3
"""Recompute the README's claims on the hand-crafted flat-ground study from the per-run files.

Stdlib only; reads results/flat/<structure>/seed_<k>/eval/eval.json and log.jsonl.
Prints, per IMF structure and speed, for the primary CoT (sum |tau qdot| / (m g v)) and the
signed CoT (sum tau qdot / (m g v), the paper's): the per-seed paired change
100 (treatment - baseline) / baseline, its mean, sd, 95 % Student-t interval, the paired t-test
p against 0 (Holm over the pair's three speeds, as report.md), the one-sample t-test p against
the paper's change (Holm over the four cells at 1 and 2 m/s), the smallest change detectable
with 80 % power and the seeds a 3 % change needs; then the IMF term's share of the tracking
reward in the training logs.

    python3 scripts/check_claims.py [RESULTS_DIR]
"""
import json
import math
import os
import sys

RESULTS = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "results")
BASELINE = "hand_crafted"
TREATMENTS = [("hand_crafted_imf", "IMF, model armature"), ("hand_crafted_imf_arm0", "IMF, armature-free H")]
SEEDS = [1, 2, 3, 4, 5]
SPEEDS = [1.0, 1.5, 2.0]
# Paper, Table II, flat ground, hand-crafted w/o -> w/ IMF.
PAPER = {1.0: (1.08, 0.96), 1.5: (0.89, 0.86), 2.0: (0.83, 0.66)}
PAPER_CHANGE = {v: 100.0 * (b - a) / a for v, (a, b) in PAPER.items()}
VARIANTS = [("cost_of_transport", "primary CoT, sum |tau qdot|"), ("cost_of_transport_signed", "signed CoT, sum tau qdot (the paper's)")]
T975_4 = 2.7764  # t(0.975, 4), hardcoded; checked against the quantile below


def mean(v):
    return sum(v) / len(v)


def sd(v):
    m = mean(v)
    return math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1))


def t_density(x, nu):
    c = math.lgamma((nu + 1) / 2) - math.lgamma(nu / 2) - 0.5 * math.log(nu * math.pi)
    return math.exp(c - (nu + 1) / 2 * math.log1p(x * x / nu))


def t_cdf(t, nu, steps=1000):
    """Student-t distribution function: 1/2 + the density integrated over [0, |t|] (Simpson)."""
    a = abs(t)
    if a == 0:
        return 0.5
    h = a / steps
    s = t_density(0, nu) + t_density(a, nu)
    s += sum((4 if k % 2 else 2) * t_density(k * h, nu) for k in range(1, steps))
    half = min(s * h / 3, 0.5)
    return 0.5 + half if t > 0 else 0.5 - half


_QUANTILES = {}


def t_quantile(p, nu):
    if (p, nu) not in _QUANTILES:
        _QUANTILES[(p, nu)] = _t_quantile(p, nu)
    return _QUANTILES[(p, nu)]


def solve_increasing(f, target, iterations=60):
    """The x >= 0 where an increasing f reaches target: doubling, then bisection."""
    lo, hi = 0.0, 1.0
    while f(hi) < target:
        hi *= 2
    for _ in range(iterations):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if f(mid) < target else (lo, mid)
    return hi


def _t_quantile(p, nu):
    return solve_increasing(lambda t: t_cdf(t, nu), p)


def p_two_sided(d, mu0):
    n = len(d)
    t = (mean(d) - mu0) / (sd(d) / math.sqrt(n))
    return 2 * (1 - t_cdf(abs(t), n - 1))


def holm(ps):
    order = sorted(range(len(ps)), key=lambda i: ps[i])
    out, run = [0.0] * len(ps), 0.0
    for k, i in enumerate(order):
        run = max(run, min(1.0, (len(ps) - k) * ps[i]))
        out[i] = run
    return out


def phi(x):
    return 0.5 * math.erfc(-x / math.sqrt(2))


def power(effect_sd, n, alpha=0.05, steps=600):
    """Power of the two-sided one-sample t-test, true mean = effect_sd standard deviations:
    P(|Z + d sqrt(n)| > c S), S = sqrt(V / nu), V ~ chi^2_nu, integrated over s = sqrt(V) (Simpson)."""
    nu = n - 1
    c = t_quantile(1 - alpha / 2, nu)
    lam = abs(effect_sd) * math.sqrt(n)
    lnorm = -(nu / 2) * math.log(2) - math.lgamma(nu / 2)

    def f(s):  # density of s = sqrt(V) times the rejection probability given s
        if s <= 0:
            return 0.0
        dens = 2 * s * math.exp((nu / 2 - 1) * math.log(s * s) - s * s / 2 + lnorm)
        k = c * s / math.sqrt(nu)
        return dens * (1 - phi(k - lam) + phi(-k - lam))

    top = math.sqrt(nu) + 12.0
    h = top / steps
    tot = f(0) + f(top) + sum((4 if k % 2 else 2) * f(k * h) for k in range(1, steps))
    return tot * h / 3


def min_detectable(s, n, pw=0.8):
    return solve_increasing(lambda d: power(d, n), pw, iterations=40) * s


def seeds_needed(s, effect=3.0, pw=0.8):
    """The fewest seeds (>= 2) with power >= pw (power grows with n: doubling, then bisection)."""
    lo, hi = 1, 2
    while power(effect / s, hi) < pw:
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if power(effect / s, mid) < pw else (lo, mid)
    return hi


def load_eval(structure, seed):
    with open(os.path.join(RESULTS, "flat", structure, f"seed_{seed}", "eval", "eval.json")) as f:
        rows = json.load(f)["results"]
    return {r["speed"]: r for r in rows}


def main():
    print(f"t(0.975, 4): hardcoded {T975_4}, from the CDF {t_quantile(0.975, 4):.4f}")
    print("paper's changes (Table II):", ", ".join(f"{v:g} m/s {c:+.1f} %" for v, c in PAPER_CHANGE.items()))
    base = {k: load_eval(BASELINE, k) for k in SEEDS}
    for key, label in VARIANTS:
        print(f"\n== {label} ({key}); change in %, seeds {SEEDS} ==")
        print("structure             speed  per-seed changes                        mean    sd   t 95 % CI          p(0)  Holm3  p(paper) Holm4  80%-MDE  n(3%)")
        cells = []  # (index into rows, p vs paper) for the 1 and 2 m/s cells
        rows = []
        for st, name in TREATMENTS:
            tr = {k: load_eval(st, k) for k in SEEDS}
            p0 = []
            for v in SPEEDS:
                d = [100 * (tr[k][v][key] - base[k][v][key]) / base[k][v][key] for k in SEEDS]
                m, s = mean(d), sd(d)
                half = T975_4 * s / math.sqrt(len(d))
                pp = p_two_sided(d, PAPER_CHANGE[v])
                row = dict(name=name, v=v, d=d, m=m, s=s, lo=m - half, hi=m + half, p0=p_two_sided(d, 0.0), pp=pp)
                rows.append(row)
                p0.append(row["p0"])
                if v in (1.0, 2.0):
                    cells.append((len(rows) - 1, pp))
            for r, h in zip(rows[-3:], holm(p0)):
                r["h3"] = h
        for (i, _), h in zip(cells, holm([p for _, p in cells])):
            rows[i]["h4"] = h
        for r in rows:
            h4 = f"{r['h4']:.3f}" if "h4" in r else "  -  "
            print(
                f"{r['name']:<21} {r['v']:>4g}  {' '.join(f'{x:+6.1f}' for x in r['d'])}   {r['m']:+6.1f} {r['s']:5.1f}  [{r['lo']:+6.1f}, {r['hi']:+6.1f}]"
                f"  {r['p0']:.3f} {r['h3']:.3f}  {r['pp']:.4f}  {h4}  ±{min_detectable(r['s'], 5):5.1f}  {seeds_needed(r['s']):>4}"
            )
            excl = not (r["lo"] <= PAPER_CHANGE[r["v"]] <= r["hi"])
            print(f"{'':27}paper's {PAPER_CHANGE[r['v']]:+.1f} % {'outside' if excl else 'inside'} the t interval")
    print("\n== IMF term's share of the tracking reward (training logs, step_terms) ==")
    print("per run: mean over its last 10 % of iterations (the last ceil(N/10) iteration rows) of step_terms")
    print("'imf' and of 'tracking_lin_vel' + 'tracking_ang_vel'; share = ratio of those two means; then the mean over seeds.")
    for st, name in TREATMENTS:
        shares, maxshares = [], []
        for k in SEEDS:
            with open(os.path.join(RESULTS, "flat", st, f"seed_{k}", "log.jsonl")) as f:
                it = [r for r in map(json.loads, f) if "iteration" in r]
            last = it[-math.ceil(len(it) / 10):]
            imf = mean([r["step_terms"]["imf"] for r in last])
            trk = mean([r["step_terms"]["tracking_lin_vel"] + r["step_terms"]["tracking_ang_vel"] for r in last])
            shares.append(100 * imf / trk)
            # The tracking terms' per-step maximum: weight x dt = (1.5 + 0.75) x 0.02 s.
            maxshares.append(100 * imf / ((1.5 + 0.75) * 0.02))
            print(f"  {name}, seed {k}: iterations {last[0]['iteration']}-{last[-1]['iteration']}, imf {imf:.6f}, tracking {trk:.6f}, share {shares[-1]:.2f} %")
        print(f"  {name}: share {mean(shares):.2f} % (seeds {min(shares):.2f}-{max(shares):.2f} %); of the maximum tracking reward {mean(maxshares):.2f} %")
    print("\n== resume events in the logs ==")
    for st in [BASELINE] + [s for s, _ in TREATMENTS]:
        for k in SEEDS:
            with open(os.path.join(RESULTS, "flat", st, f"seed_{k}", "log.jsonl")) as f:
                ev = [r for r in map(json.loads, f) if "event" in r]
            if ev:
                print(f"  {st} seed {k}: {ev}")
    print("  (runs not listed have no event row)")


if __name__ == "__main__":
    main()
