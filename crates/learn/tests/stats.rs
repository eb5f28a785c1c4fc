//! The comparison statistics on synthetic data with known answers.

use learn::stats::{bootstrap_mean_ci, mean, paired_change, probability_of_improvement, std};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn normal(rng: &mut ChaCha8Rng, mu: f64, sigma: f64) -> f64 {
    // Box–Muller.
    let (u1, u2): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen_range(0.0..1.0));
    mu + sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[test]
fn mean_and_sample_standard_deviation() {
    assert_eq!(mean(&[1.0, 2.0, 3.0, 6.0]), 3.0);
    assert!((std(&[1.0, 2.0, 3.0, 6.0]) - (14.0f64 / 3.0).sqrt()).abs() < 1e-12);
    assert!(std(&[1.0]).is_nan());
}

#[test]
fn bootstrap_interval_of_constant_data_is_that_constant() {
    let (lo, hi) = bootstrap_mean_ci(&[-4.0; 5], 0.95).unwrap();
    assert_eq!((lo, hi), (-4.0, -4.0));
    assert!(bootstrap_mean_ci(&[1.0], 0.95).is_none());
    assert!(bootstrap_mean_ci(&[1.0, f64::NAN], 0.95).is_none());
}

#[test]
fn bootstrap_interval_is_fixed_and_has_the_normal_width() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let v: Vec<f64> = (0..40).map(|_| normal(&mut rng, 2.0, 1.0)).collect();
    let a = bootstrap_mean_ci(&v, 0.95).unwrap();
    assert_eq!(a, bootstrap_mean_ci(&v, 0.95).unwrap(), "the interval moved between calls");
    // The mean's 95 % interval is about ± 1.96 s / √n wide.
    let half = 1.96 * std(&v) / (v.len() as f64).sqrt();
    let m = mean(&v);
    assert!(
        (a.0 - (m - half)).abs() < 0.15 * half && (a.1 - (m + half)).abs() < 0.15 * half,
        "{a:?} vs {m} ± {half}"
    );
}

#[test]
fn bootstrap_interval_covers_the_true_mean_about_95_percent_of_the_time() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let (mu, trials) = (-5.0, 300);
    let covered = (0..trials)
        .filter(|_| {
            let v: Vec<f64> = (0..15).map(|_| normal(&mut rng, mu, 3.0)).collect();
            let (lo, hi) = bootstrap_mean_ci(&v, 0.95).unwrap();
            lo <= mu && mu <= hi
        })
        .count();
    // The percentile bootstrap under-covers a little at n = 15 (≈ 0.92–0.94).
    let rate = covered as f64 / trials as f64;
    assert!((0.88..=0.98).contains(&rate), "coverage {rate}");
}

#[test]
fn probability_of_improvement_counts_pairs_and_ties() {
    assert_eq!(probability_of_improvement(&[1.0, 2.0], &[3.0, 4.0]), 1.0);
    assert_eq!(probability_of_improvement(&[3.0, 4.0], &[1.0, 2.0]), 0.0);
    assert_eq!(probability_of_improvement(&[1.0, 2.0, 3.0], &[2.0, 2.0]), 0.5);
    assert!((probability_of_improvement(&[1.0], &[2.0, 3.0, 0.0]) - 2.0 / 3.0).abs() < 1e-15);
}

#[test]
fn paired_change_is_the_mean_of_per_seed_percentages() {
    let c = paired_change(&[2.0, 4.0], &[1.0, 4.0]);
    assert_eq!(c.seeds, 2);
    assert_eq!(c.mean_percent, -25.0);
    assert!((c.std_percent - 50.0f64.hypot(0.0) / 2.0f64.sqrt()).abs() < 1e-12);
    let (lo, hi) = c.ci95.unwrap();
    assert!(lo >= -50.0 && hi <= 0.0 && lo < hi);
    assert_eq!(c.p_improvement, 0.5 * (1.0 + 1.0 + 0.0 + 0.5) / 2.0);
    assert!(paired_change(&[2.0], &[1.0]).cell().contains("1 seed"));
}
