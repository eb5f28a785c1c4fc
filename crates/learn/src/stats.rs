//! Statistics of a comparison over seeds: mean and sample standard deviation, the paired
//! percentage change of a treatment against its baseline with a percentile-bootstrap 95 %
//! confidence interval (seeds resampled with replacement, Efron & Tibshirani 1993, ch. 13),
//! and the probability of improvement `P(X < Y)` of rliable (Agarwal et al. 2021, "Deep RL at
//! the edge of the statistical precipice"), for metrics where lower is better (CoT, RMSE).
//!
//! The bootstrap draws from a fixed-seed generator, so the interval of the same numbers does
//! not move between runs.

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
    /// P(treatment < baseline) over all seed pairs (lower is better).
    pub p_improvement: f64,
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
        p_improvement: probability_of_improvement(&treatment[..n], &baseline[..n]),
    }
}

impl PairedChange {
    /// `−6.2 % [−9.1, −3.0], P = 0.84` (the interval and P only where there are several seeds).
    pub fn cell(&self) -> String {
        if !self.mean_percent.is_finite() {
            return "–".into();
        }
        match self.ci95 {
            Some((lo, hi)) => {
                format!("{:+.1} % [{lo:+.1}, {hi:+.1}], P = {:.2}", self.mean_percent, self.p_improvement)
            }
            None => format!("{:+.1} % (1 seed)", self.mean_percent),
        }
    }
}
