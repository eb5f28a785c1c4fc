//! Statistics of a comparison over seeds: mean and sample standard deviation, the paired
//! percentage change of a treatment against its baseline with a percentile-bootstrap 95 %
//! confidence interval (seeds resampled with replacement, Efron & Tibshirani 1993, ch. 13),
//! and the probability of improvement `P(X < Y)` of rliable (Agarwal et al. 2021, "Deep RL at
//! the edge of the statistical precipice"), for metrics where lower is better (CoT, RMSE).
//!
//! The bootstrap draws from a fixed-seed generator, so the interval of the same numbers does
//! not move between runs. With as few seeds as RL studies have (3–5), the percentile bootstrap
//! is too narrow (at n = 5 it covers a normal mean about 85 % of the time, not 95 %: it is the
//! interval of the plug-in estimate, σ/√n with n − 1 → n and z for t), so every paired change
//! also carries Student's t interval, `mean ± t(0.975, n − 1) · s / √n` (exact for normal
//! per-seed changes at any n).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Bootstrap resamples.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
/// Seed of the bootstrap's generator.
pub const BOOTSTRAP_SEED: u64 = 0x1_3F_C1;

pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Sample standard deviation (n − 1); NaN below two values.
pub fn std(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return f64::NAN;
    }
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

/// Pearson's correlation of paired values; NaN below three pairs or without spread.
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    if n < 3 {
        return f64::NAN;
    }
    let (mx, my) = (mean(&x[..n]), mean(&y[..n]));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y).take(n) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx).powi(2);
        syy += (b - my).powi(2);
    }
    if sxx > 0.0 && syy > 0.0 { sxy / (sxx * syy).sqrt() } else { f64::NAN }
}

/// The `q`-quantile (0 ≤ q ≤ 1) of sorted values, linearly interpolated (NumPy's default).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Percentile-bootstrap confidence interval of the mean of `v` at level `level` (e.g. 0.95).
/// `None` below two values.
pub fn bootstrap_mean_ci(v: &[f64], level: f64) -> Option<(f64, f64)> {
    if v.len() < 2 || v.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(BOOTSTRAP_SEED);
    let n = v.len();
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| v[rng.gen_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let tail = (1.0 - level) / 2.0;
    Some((quantile(&means, tail), quantile(&means, 1.0 - tail)))
}

/// Student's t interval of the mean of `v` at level `level`: `mean ± t((1 + level)/2, n − 1) · s/√n`.
/// `None` below two values.
pub fn t_mean_ci(v: &[f64], level: f64) -> Option<(f64, f64)> {
    if v.len() < 2 || v.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let n = v.len() as f64;
    let half = student_t_quantile(0.5 + level / 2.0, n - 1.0) * std(v) / n.sqrt();
    Some((mean(v) - half, mean(v) + half))
}

/// The `p`-quantile of Student's t distribution with `dof` degrees of freedom (0.5 ≤ p < 1),
/// by bisection on its distribution function (`student_t_cdf`) to 1e-12.
pub fn student_t_quantile(p: f64, dof: f64) -> f64 {
    solve_increasing(|t| student_t_cdf(t, dof), p)
}

/// The x ≥ 0 where the increasing `f` reaches `target` (f(0) ≤ target): the bracket [0, 1]
/// doubled until it holds the root, then bisected to a relative width of 1e-12.
fn solve_increasing(f: impl Fn(f64) -> f64, target: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while f(hi) < target {
        hi *= 2.0;
    }
    while hi - lo > 1e-12 * hi.max(1.0) {
        let mid = 0.5 * (lo + hi);
        if f(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Student's t distribution function: `F(t) = 1 − ½ I_x(ν/2, ½)` with `x = ν / (ν + t²)` for
/// t ≥ 0, and `F(−t) = 1 − F(t)` (Abramowitz & Stegun 26.7.1 with 26.5.27).
pub fn student_t_cdf(t: f64, dof: f64) -> f64 {
    let tail = 0.5 * regularized_incomplete_beta(dof / (dof + t * t), dof / 2.0, 0.5);
    if t >= 0.0 { 1.0 - tail } else { tail }
}

/// The regularized incomplete beta function `I_x(a, b)`, by its continued fraction (modified
/// Lentz; Numerical Recipes, 3rd ed., §6.4), on the side where it converges fast.
fn regularized_incomplete_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front = (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_continued_fraction(x, a, b) / a
    } else {
        1.0 - front * beta_continued_fraction(1.0 - x, b, a) / b
    }
}

fn beta_continued_fraction(x: f64, a: f64, b: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let clamp = |v: f64| if v.abs() < TINY { TINY } else { v };
    let mut c = 1.0;
    let mut d = 1.0 / clamp(1.0 - (a + b) * x / (a + 1.0));
    let mut h = d;
    for m in 1..=300 {
        let m = m as f64;
        let even = m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m));
        d = 1.0 / clamp(1.0 + even * d);
        c = clamp(1.0 + even / c);
        h *= d * c;
        let odd = -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0));
        d = 1.0 / clamp(1.0 + odd * d);
        c = clamp(1.0 + odd / c);
        let delta = d * c;
        h *= delta;
        if (delta - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 coefficients; relative error below 1e-15).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x) Γ(1 − x) = π / sin(πx).
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + 7.5;
    let s = G[1..].iter().enumerate().fold(G[0], |s, (i, g)| s + g / (x + i as f64 + 1.0));
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + s.ln()
}

/// rliable's probability of improvement of `x` over `y` where lower is better:
/// `P(X < Y) = (1 / nm) Σᵢ Σⱼ [xᵢ < yⱼ] + ½ [xᵢ = yⱼ]`.
pub fn probability_of_improvement(x: &[f64], y: &[f64]) -> f64 {
    if x.is_empty() || y.is_empty() {
        return f64::NAN;
    }
    let s: f64 = x
        .iter()
        .flat_map(|a| {
            y.iter().map(move |b| {
                if a < b {
                    1.0
                } else if a == b {
                    0.5
                } else {
                    0.0
                }
            })
        })
        .sum();
    s / (x.len() * y.len()) as f64
}

/// A treatment against its baseline, paired by seed.
#[derive(Debug, Clone, PartialEq)]
pub struct PairedChange {
    /// Seeds in the comparison.
    pub seeds: usize,
    /// Mean over seeds of 100 (treatment − baseline) / baseline.
    pub mean_percent: f64,
    /// Its sample standard deviation over seeds (NaN for one seed).
    pub std_percent: f64,
    /// 95 % percentile-bootstrap interval of the mean (None below two seeds).
    pub ci95: Option<(f64, f64)>,
    /// 95 % Student's t interval of the mean (None below two seeds): the honest width at 3–5 seeds.
    pub t_ci95: Option<(f64, f64)>,
    /// P(treatment < baseline) over all seed pairs (lower is better).
    pub p_improvement: f64,
    /// Two-sided paired t-test p-value of a mean change of 0 (uncorrected; NaN below 2 seeds).
    pub p_value: f64,
}

/// The paired percentage change of `treatment` against `baseline` (same seeds, same order).
pub fn paired_change(baseline: &[f64], treatment: &[f64]) -> PairedChange {
    let n = baseline.len().min(treatment.len());
    let d: Vec<f64> = baseline[..n].iter().zip(&treatment[..n]).map(|(b, t)| 100.0 * (t - b) / b).collect();
    PairedChange {
        seeds: n,
        mean_percent: mean(&d),
        std_percent: std(&d),
        ci95: bootstrap_mean_ci(&d, 0.95),
        t_ci95: t_mean_ci(&d, 0.95),
        p_improvement: probability_of_improvement(&treatment[..n], &baseline[..n]),
        p_value: paired_t_p_value(&d),
    }
}

impl PairedChange {
    /// `−6.2 % [−9.1, −3.0] t [−11.0, −1.4], P = 0.84, p = 0.03 (Holm 0.09)`: the mean, the
    /// bootstrap interval, the t interval, P, and the paired t-test's p-value, uncorrected, with
    /// its Holm-adjusted value where one is given (the intervals and tests only where there are
    /// several seeds).
    pub fn cell(&self, holm_p: Option<f64>) -> String {
        if !self.mean_percent.is_finite() {
            return "–".into();
        }
        let p = |v: f64| if v.is_finite() { format!("{v:.3}") } else { "–".into() };
        match (self.ci95, self.t_ci95) {
            (Some((lo, hi)), Some((tlo, thi))) => format!(
                "{:+.1} % [{lo:+.1}, {hi:+.1}] t [{tlo:+.1}, {thi:+.1}], P = {:.2}, p = {}{}",
                self.mean_percent,
                self.p_improvement,
                p(self.p_value),
                holm_p.filter(|h| h.is_finite()).map(|h| format!(" (Holm {})", p(h))).unwrap_or_default()
            ),
            _ => format!("{:+.1} % (1 seed)", self.mean_percent),
        }
    }
}

/// Φ(x), the standard normal distribution function, through erfc by Numerical Recipes'
/// Chebyshev fit (2nd ed., §6.2, `erfcc`; relative error below 1.2e-7).
pub fn normal_cdf(x: f64) -> f64 {
    let z = (x / std::f64::consts::SQRT_2).abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = [
        -1.26551223,
        1.00002368,
        0.37409196,
        0.09678418,
        -0.18628806,
        0.27886807,
        -1.13520398,
        1.48851587,
        -0.82215223,
        0.17087277,
    ]
    .iter()
    .rev()
    .fold(0.0, |acc, c| acc * t + c);
    let erfc = t * (-z * z + poly).exp();
    if x >= 0.0 { 1.0 - 0.5 * erfc } else { 0.5 * erfc }
}

/// The two-sided p-value of the paired t-test of `d` (the per-seed differences) against a mean
/// of 0: `2 (1 − F_{n−1}(|t|))`, `t = mean / (s / √n)`. NaN below two values or with s = 0.
pub fn paired_t_p_value(d: &[f64]) -> f64 {
    let (n, s) = (d.len() as f64, std(d));
    if d.len() < 2 || !s.is_finite() || s == 0.0 {
        return f64::NAN;
    }
    let t = mean(d) / (s / n.sqrt());
    2.0 * (1.0 - student_t_cdf(t.abs(), n - 1.0))
}

/// `−3.1 % [−8.0, +1.8], p = 0.120 (Holm 0.960)`: a change in percent, its 95 % t interval and
/// its p-value, with the Holm-adjusted one where given; None without an interval.
pub fn short_cell(
    mean_percent: f64,
    t_ci95: Option<(f64, f64)>,
    p_value: f64,
    holm_p: Option<f64>,
) -> Option<String> {
    let p = |v: f64| if v.is_finite() { format!("{v:.3}") } else { "–".into() };
    let (lo, hi) = t_ci95?;
    Some(format!(
        "{mean_percent:+.1} % [{lo:+.1}, {hi:+.1}], p = {}{}",
        p(p_value),
        holm_p.filter(|h| h.is_finite()).map(|h| format!(" (Holm {})", p(h))).unwrap_or_default()
    ))
}

/// One group against a reference group of independent runs (different settings share no
/// trajectory, so nothing pairs them): Welch's unequal-variances t-test (Welch 1947).
#[derive(Debug, Clone, PartialEq)]
pub struct WelchChange {
    /// Runs in the reference group and in the other.
    pub runs: (usize, usize),
    /// 100 (mean of the other − mean of the reference) / mean of the reference.
    pub mean_percent: f64,
    /// Its 95 % Welch t interval (the difference's, over the reference's mean); None below two
    /// runs in either group or without spread.
    pub t_ci95: Option<(f64, f64)>,
    /// Two-sided p-value of a difference of 0 (NaN where the interval is None).
    pub p_value: f64,
    /// The Welch–Satterthwaite degrees of freedom (NaN where the interval is None).
    pub dof: f64,
}

/// Welch's t of `other` against `reference`: the difference of the means, its standard error
/// √(s_r²/n_r + s_o²/n_o) and the Welch–Satterthwaite degrees of freedom
/// (s_r²/n_r + s_o²/n_o)² / ((s_r²/n_r)²/(n_r − 1) + (s_o²/n_o)²/(n_o − 1)).
pub fn welch_change(reference: &[f64], other: &[f64]) -> WelchChange {
    let (nr, no) = (reference.len(), other.len());
    let (mr, mo) = (mean(reference), mean(other));
    let scale = 100.0 / mr;
    let mut out = WelchChange {
        runs: (nr, no),
        // No run on one side (every one flagged): no change to give, not −100 %.
        mean_percent: if nr == 0 || no == 0 { f64::NAN } else { (mo - mr) * scale },
        t_ci95: None,
        p_value: f64::NAN,
        dof: f64::NAN,
    };
    if nr < 2 || no < 2 {
        return out;
    }
    let (vr, vo) = (std(reference).powi(2) / nr as f64, std(other).powi(2) / no as f64);
    let se = (vr + vo).sqrt();
    if !(se.is_finite() && se > 0.0) {
        return out;
    }
    let dof = (vr + vo).powi(2) / (vr.powi(2) / (nr - 1) as f64 + vo.powi(2) / (no - 1) as f64);
    let half = student_t_quantile(0.975, dof) * se;
    let d = mo - mr;
    out.t_ci95 = Some(((d - half) * scale, (d + half) * scale));
    out.p_value = 2.0 * (1.0 - student_t_cdf((d / se).abs(), dof));
    out.dof = dof;
    out
}

/// Holm's step-down adjustment of the p-values of a family of tests (Holm 1979): sorted
/// ascending, the k-th (from 0) is multiplied by `m − k`, made non-decreasing, capped at 1;
/// returned in the input's order. A NaN stays NaN and does not count in `m`.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..p.len()).filter(|&i| p[i].is_finite()).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let m = order.len();
    let mut out = vec![f64::NAN; p.len()];
    let mut running = 0.0f64;
    for (k, &i) in order.iter().enumerate() {
        running = running.max(((m - k) as f64 * p[i]).min(1.0));
        out[i] = running;
    }
    out
}

/// The power of the two-sided one-sample (paired) t-test at level `alpha` with `n` values when
/// the true mean is `effect` standard deviations: `P(|T'| > t_{1−α/2, n−1})` for the noncentral
/// `T' = (Z + effect √n) / √(V / ν)`, V ~ χ²_ν, ν = n − 1, integrated over V (with V = w², by
/// Simpson's rule on 4,000 intervals). R's `power.t.test(type = "one.sample")` computes the same.
pub fn t_test_power(effect: f64, n: usize, alpha: f64) -> f64 {
    if n < 2 {
        return f64::NAN;
    }
    let nu = (n - 1) as f64;
    let c = student_t_quantile(1.0 - alpha / 2.0, nu);
    let lambda = effect.abs() * (n as f64).sqrt();
    // Density of w = √V: 2w f_χ²(w²).
    let ln_norm = -(nu / 2.0) * std::f64::consts::LN_2 - ln_gamma(nu / 2.0);
    let g = |w: f64| {
        if w <= 0.0 {
            return 0.0;
        }
        let dens = 2.0 * w * ((nu / 2.0 - 1.0) * (w * w).ln() - w * w / 2.0 + ln_norm).exp();
        let s = w / nu.sqrt();
        dens * (1.0 - normal_cdf(c * s - lambda) + normal_cdf(-c * s - lambda))
    };
    let top = (nu + 12.0 * (2.0 * nu).sqrt() + 40.0).sqrt();
    let steps = 4000;
    let h = top / steps as f64;
    let sum: f64 = (0..=steps)
        .map(|k| {
            let weight = if k == 0 || k == steps {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            weight * g(k as f64 * h)
        })
        .sum();
    sum * h / 3.0
}

/// The smallest true mean (in the units of `sd`, e.g. percent) that `n` paired seeds detect
/// with probability `power` in a two-sided t-test at level `alpha` (bisection on
/// `t_test_power`). NaN below two seeds or without a finite sd.
pub fn min_detectable_effect(sd: f64, n: usize, alpha: f64, power: f64) -> f64 {
    if n < 2 || !sd.is_finite() {
        return f64::NAN;
    }
    solve_increasing(|effect| t_test_power(effect, n, alpha), power) * sd
}

/// The fewest paired seeds (≥ 2) whose two-sided t-test at level `alpha` detects a true mean
/// `effect` with probability `power` when the seeds' differences have standard deviation `sd`;
/// `None` beyond `max_seeds`. The power grows with the seeds: the bracket is doubled, then
/// bisected, so the answer takes O(log n) power integrals.
pub fn seeds_needed(sd: f64, effect: f64, alpha: f64, power: f64, max_seeds: usize) -> Option<usize> {
    let enough = |n: usize| t_test_power(effect / sd, n, alpha) >= power;
    if max_seeds < 2 || !enough(max_seeds) {
        return None;
    }
    let (mut lo, mut hi) = (1usize, 2usize); // not enough at lo (1 seed has no test), enough at hi
    while !enough(hi) {
        lo = hi;
        hi = (2 * hi).min(max_seeds);
    }
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if enough(mid) { hi = mid } else { lo = mid }
    }
    Some(hi)
}
