//! The comparison statistics on synthetic data with known answers.

use experiment::stats::{
    bootstrap_mean_ci, mean, paired_change, probability_of_improvement, std, student_t_cdf,
    student_t_quantile, t_mean_ci,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn normal(rng: &mut ChaCha8Rng, mu: f64, sigma: f64) -> f64 {
    // Box–Muller.
    let (u1, u2): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen_range(0.0..1.0));
    mu + sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[test]
fn pearson_of_known_pairs() {
    use experiment::stats::pearson;
    // y = 2x + 1 exactly: r = 1; reversed: −1; x = (1, 2, 3, 4), y = (2, 1, 4, 3): r = 0.6.
    assert!((pearson(&[1.0, 2.0, 3.0, 4.0], &[3.0, 5.0, 7.0, 9.0]) - 1.0).abs() < 1e-12);
    assert!((pearson(&[1.0, 2.0, 3.0, 4.0], &[9.0, 7.0, 5.0, 3.0]) + 1.0).abs() < 1e-12);
    assert!((pearson(&[1.0, 2.0, 3.0, 4.0], &[2.0, 1.0, 4.0, 3.0]) - 0.6).abs() < 1e-12);
    assert!(pearson(&[1.0, 2.0], &[1.0, 2.0]).is_nan() && pearson(&[1.0; 4], &[1.0, 2.0, 3.0, 4.0]).is_nan());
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
    assert!(paired_change(&[2.0], &[1.0]).cell(None).contains("1 seed"));
}

#[test]
fn student_t_quantiles_match_the_printed_table() {
    // t(0.975, ν) from the printed tables (Abramowitz & Stegun, Table 26.10), and the closed
    // forms t(p, 1) = tan(π (p − ½)) (Cauchy) and t(p, 2) = α √(2 / (1 − α²)), α = 2p − 1.
    let table = [
        (1.0, (0.475 * std::f64::consts::PI).tan()),
        (2.0, 0.95 * (2.0f64 / (1.0 - 0.95 * 0.95)).sqrt()),
        (3.0, 3.182_446),
        (4.0, 2.776_445),
        (9.0, 2.262_157),
        (29.0, 2.045_230),
    ];
    for (dof, want) in table {
        let got = student_t_quantile(0.975, dof);
        assert!((got - want).abs() < 2e-6 * want, "t(0.975, {dof}) = {got}, want {want}");
    }
    // ν → ∞ is the normal quantile 1.959964.
    assert!((student_t_quantile(0.975, 1e7) - 1.959_964).abs() < 1e-5);
    // The distribution function: symmetric, ½ at 0, and Cauchy's arctan law at ν = 1.
    assert_eq!(student_t_cdf(0.0, 4.0), 0.5);
    assert!((student_t_cdf(-1.3, 6.0) + student_t_cdf(1.3, 6.0) - 1.0).abs() < 1e-14);
    for t in [0.2f64, 1.0, 3.0, 40.0] {
        let cauchy = 0.5 + t.atan() / std::f64::consts::PI;
        assert!((student_t_cdf(t, 1.0) - cauchy).abs() < 1e-13, "F({t}; 1)");
    }
}

#[test]
fn t_interval_is_mean_plus_minus_t_times_standard_error() {
    let v = [-3.0, -1.0, 0.5, -6.0, -2.5];
    let (lo, hi) = t_mean_ci(&v, 0.95).unwrap();
    let half = 2.776_445 * std(&v) / 5.0f64.sqrt();
    assert!((lo - (mean(&v) - half)).abs() < 1e-5 && (hi - (mean(&v) + half)).abs() < 1e-5);
    assert!(t_mean_ci(&[1.0], 0.95).is_none());
    assert_eq!(t_mean_ci(&[2.0; 3], 0.95), Some((2.0, 2.0)));
}

#[test]
fn at_five_seeds_the_t_interval_covers_95_percent_and_the_bootstrap_does_not() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let (mu, trials) = (3.0, 1000);
    let (mut t_cover, mut boot_cover) = (0, 0);
    for _ in 0..trials {
        let v: Vec<f64> = (0..5).map(|_| normal(&mut rng, mu, 4.0)).collect();
        let (lo, hi) = t_mean_ci(&v, 0.95).unwrap();
        t_cover += usize::from(lo <= mu && mu <= hi);
        let (lo, hi) = bootstrap_mean_ci(&v, 0.95).unwrap();
        boot_cover += usize::from(lo <= mu && mu <= hi);
    }
    let (t_rate, boot_rate) = (t_cover as f64 / trials as f64, boot_cover as f64 / trials as f64);
    // The README's coverage figures: `cargo test -p experiment --test stats -- --nocapture at_five`.
    eprintln!("coverage of the true mean at n = 5: t {t_rate}, bootstrap {boot_rate}");
    // Binomial sd of a 95 % rate over 1000 trials: 0.7 %; the bootstrap's is about 85 %
    // (the plug-in σ with n in place of n − 1, and z in place of t).
    assert!((0.93..=0.97).contains(&t_rate), "t coverage {t_rate}");
    assert!(boot_rate < 0.90, "bootstrap coverage {boot_rate}");
}

#[test]
fn the_paired_t_test_matches_r() {
    // R: t.test(1:5)$p.value = 0.01324 (t = 4.2426, df = 4).
    let p = experiment::stats::paired_t_p_value(&[1.0, 2.0, 3.0, 4.0, 5.0]);
    assert!((p - 0.013_24).abs() < 5e-5, "{p}");
    // Symmetric in sign; no spread, no test.
    assert_eq!(p, experiment::stats::paired_t_p_value(&[-1.0, -2.0, -3.0, -4.0, -5.0]));
    assert!(experiment::stats::paired_t_p_value(&[2.0, 2.0, 2.0]).is_nan());
    assert!(experiment::stats::paired_t_p_value(&[2.0]).is_nan());
}

#[test]
fn holm_steps_down_and_stays_monotone() {
    // Sorted 0.01, 0.03, 0.04 → × 3, 2, 1 = 0.03, 0.06, 0.04 → non-decreasing 0.03, 0.06, 0.06.
    let adj = experiment::stats::holm(&[0.01, 0.04, 0.03]);
    for (a, b) in adj.iter().zip([0.03, 0.06, 0.06]) {
        assert!((a - b).abs() < 1e-15, "{adj:?}");
    }
    assert_eq!(experiment::stats::holm(&[0.6, 0.5]), vec![1.0, 1.0]);
    let with_nan = experiment::stats::holm(&[0.02, f64::NAN]);
    assert_eq!(with_nan[0], 0.02);
    assert!(with_nan[1].is_nan());
}

#[test]
fn t_test_power_matches_r_and_its_limits() {
    use experiment::stats::{normal_cdf, t_test_power};
    // R: power.t.test(n = 10, delta = 1, sd = 1, type = "one.sample")$power = 0.8030962.
    assert!((t_test_power(1.0, 10, 0.05) - 0.803_096_2).abs() < 2e-4, "{}", t_test_power(1.0, 10, 0.05));
    // No effect: the test's level.
    assert!((t_test_power(0.0, 5, 0.05) - 0.05).abs() < 1e-4, "{}", t_test_power(0.0, 5, 0.05));
    // Many seeds: the normal approximation Φ(d√n − z) + Φ(−d√n − z).
    let (d, n, z) = (0.2, 400usize, 1.959_964);
    let normal = normal_cdf(d * (n as f64).sqrt() - z) + normal_cdf(-d * (n as f64).sqrt() - z);
    assert!((t_test_power(d, n, 0.05) - normal).abs() < 2e-3);
    assert!((normal_cdf(1.959_964) - 0.975).abs() < 1e-6);
}

#[test]
fn detectable_effect_and_seeds_needed_invert_the_power() {
    use experiment::stats::{min_detectable_effect, seeds_needed, t_test_power};
    let mde = min_detectable_effect(5.0, 5, 0.05, 0.8);
    assert!((t_test_power(mde / 5.0, 5, 0.05) - 0.8).abs() < 1e-6, "{mde}");
    // Five seeds detect about 1.6 sd (the t quantiles' sum 2.78 + 0.94 over √5 ≈ 1.66 sd).
    assert!((1.5..1.7).contains(&(mde / 5.0)), "{}", mde / 5.0);
    let n = seeds_needed(5.0, 3.0, 0.05, 0.8, 1000).unwrap();
    assert!(t_test_power(0.6, n, 0.05) >= 0.8 && t_test_power(0.6, n - 1, 0.05) < 0.8);
    assert_eq!(seeds_needed(5.0, 0.01, 0.05, 0.8, 50), None);
}

#[test]
fn welchs_test_is_the_pooled_test_at_equal_spread_and_counts_satterthwaites_freedom() {
    // Equal n and variance: Welch's t is Student's pooled t, df = 2 (n − 1). R:
    // t.test(c(2, 3, 4), c(1, 2, 3), var.equal = TRUE): t = 1.2247, df = 4, p = 0.2879, and the
    // difference's interval 1 ± t(0.975, 4) · √(2/3) = 1 ± 2.7764 · 0.8165 = [−1.267, 3.267],
    // over the reference's mean 2: +50 % [−63.3, +163.3].
    let w = experiment::stats::welch_change(&[1.0, 2.0, 3.0], &[2.0, 3.0, 4.0]);
    assert_eq!(w.runs, (3, 3));
    assert!((w.mean_percent - 50.0).abs() < 1e-12 && (w.dof - 4.0).abs() < 1e-12);
    let (lo, hi) = w.t_ci95.unwrap();
    assert!((lo + 63.35).abs() < 0.01 && (hi - 163.35).abs() < 0.01, "{lo} {hi}");
    assert!((w.p_value - 0.2879).abs() < 5e-4, "{}", w.p_value);
    // Unequal spread: variances 2.5 and 10 over 5 runs each, so the standard errors² 0.5 and 2
    // and df = 2.5² / (0.5² / 4 + 2² / 4) = 6.25 / 1.0625 = 5.882.
    let w = experiment::stats::welch_change(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 4.0, 6.0, 8.0, 10.0]);
    assert!((w.dof - 5.882_353).abs() < 1e-6, "{}", w.dof);
    // One run on a side, or no spread: no interval, no test.
    assert!(experiment::stats::welch_change(&[1.0], &[2.0, 3.0]).t_ci95.is_none());
    // No run on one side (all flagged): no change, not −100 %.
    assert!(experiment::stats::welch_change(&[1.0, 2.0], &[]).mean_percent.is_nan());
    assert!(experiment::stats::welch_change(&[], &[1.0, 2.0]).mean_percent.is_nan());
    assert!(experiment::stats::welch_change(&[1.0, 1.0], &[2.0, 2.0]).p_value.is_nan());
}
