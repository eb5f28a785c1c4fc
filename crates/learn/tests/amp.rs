//! AMP: the style reward and a discriminator that separates two distributions.

use learn::amp::{AmpConfig, Discriminator, ReplayBuffer, style_reward};
use learn::ppo::standard_normal;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn style_reward_is_eq_14() {
    assert_eq!(style_reward(1.0), 1.0);
    assert!((style_reward(0.0) - 0.75).abs() < 1e-15);
    assert_eq!(style_reward(-1.0), 0.0);
    assert_eq!(style_reward(-5.0), 0.0);
    assert!((style_reward(2.0) - 0.75).abs() < 1e-15);
}

#[test]
fn discriminator_separates_two_gaussians() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let cfg = AmpConfig { disc_hidden: vec![64, 32], learning_rate: 1e-3, ..Default::default() };
    let dim = 4; // a pair is 8 numbers
    let mut disc = Discriminator::new(cfg, dim, &mut rng);
    let draw = |mean: f64, n: usize, rng: &mut ChaCha8Rng| -> Vec<f32> {
        (0..n * 2 * dim).map(|_| (mean + 0.5 * standard_normal(rng)) as f32).collect()
    };
    let mut last = Default::default();
    for _ in 0..300 {
        let expert = draw(1.0, 128, &mut rng);
        let policy = draw(-1.0, 128, &mut rng);
        last = disc.update(&expert, &policy);
    }
    assert!(last.d_expert > 0.6 && last.d_policy < -0.6, "{last:?}");
    // Fresh samples: the style reward is high on expert-like pairs, low on policy-like ones.
    let (e, p) = (draw(1.0, 256, &mut rng), draw(-1.0, 256, &mut rng));
    let mean = |v: Vec<f32>| v.iter().sum::<f32>() / v.len() as f32;
    let (re, rp) = (mean(disc.style_reward(&e)), mean(disc.style_reward(&p)));
    assert!(re > 0.8 && rp < 0.3, "style reward expert {re}, policy {rp}");
}

#[test]
fn replay_buffer_keeps_the_newest_rows() {
    let mut b = ReplayBuffer::new(2, 3);
    b.insert(&[1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0]);
    assert_eq!(b.len(), 3);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut out = Vec::new();
    b.sample(200, &mut rng, &mut out);
    assert!(out.chunks(2).all(|r| r[0] == r[1] && (2.0..=4.0).contains(&r[0])), "row 1 was overwritten");
    assert!(out.chunks(2).any(|r| r[0] == 2.0) && out.chunks(2).any(|r| r[0] == 4.0));
}

#[test]
fn discriminator_share_follows_disc_epochs() {
    // Every epoch by default (AMP_for_hardware): a step after each of 5 × 2 minibatches.
    let all = AmpConfig::default();
    assert_eq!((0..10).filter(|&k| all.steps_after(k, 2)).count(), 10);
    // The first epoch only: minibatches 0 and 1 of 2 per epoch, none after.
    let one = AmpConfig { disc_epochs: Some(1), ..Default::default() };
    let taken: Vec<usize> = (0..10).filter(|&k| one.steps_after(k, 2)).collect();
    assert_eq!(taken, vec![0, 1]);
    let three = AmpConfig { disc_epochs: Some(3), ..Default::default() };
    assert_eq!((0..20).filter(|&k| three.steps_after(k, 4)).count(), 12);
}

#[test]
fn style_and_environment_factors_follow_the_reference_mixes() {
    let dt = 0.02;
    // Eq. 16 on one scale: w_style × dt when the environment's terms are scaled by dt.
    let eq16 = AmpConfig::default();
    assert!((eq16.style_factor(true, dt) - 2.0 * dt).abs() < 1e-15);
    assert_eq!(eq16.style_factor(false, dt), 2.0);
    assert_eq!(eq16.env_factor(), 1.0);
    // AMP_for_hardware: 2.0 per step whatever the environment does.
    let per_step = AmpConfig { style_scale: learn::amp::StyleScale::PerStep, ..Default::default() };
    assert_eq!(per_step.style_factor(true, dt), 2.0);
    // Its lerp with λ = 0.3: (1 − 0.3) · 2.0 · style + 0.3 · task.
    let lerp = AmpConfig { task_reward_lerp: Some(0.3), ..per_step };
    assert!((lerp.style_factor(true, dt) - 1.4).abs() < 1e-12);
    assert!((lerp.env_factor() - 0.3).abs() < 1e-15);
}

#[test]
fn discriminator_share_is_validated() {
    let bad = [
        (AmpConfig { disc_batch_size: Some(0), ..Default::default() }, "amp.disc_batch_size"),
        (AmpConfig { disc_epochs: Some(0), ..Default::default() }, "amp.disc_epochs = 0"),
        (AmpConfig { disc_epochs: Some(6), ..Default::default() }, "exceeds ppo.learning_epochs = 5"),
        (AmpConfig { task_reward_lerp: Some(1.5), ..Default::default() }, "amp.task_reward_lerp"),
        (AmpConfig { task_reward_lerp: Some(f64::NAN), ..Default::default() }, "amp.task_reward_lerp"),
        (AmpConfig { style_weight: f64::NAN, ..Default::default() }, "amp.style_weight"),
        (AmpConfig { replay_capacity: 0, ..Default::default() }, "amp.replay_capacity"),
    ];
    for (cfg, needle) in bad {
        let e = cfg.validate(5).unwrap_err();
        assert!(matches!(&e, learn::ConfigError::Invalid(m) if m.contains(needle)), "{e:?}");
    }
    let good = AmpConfig { disc_batch_size: Some(1024), disc_epochs: Some(5), ..Default::default() };
    assert!(good.validate(5).is_ok());
}

#[test]
fn weight_decay_keeps_the_discriminator_from_saturating() {
    // The two-Gaussian problem of `discriminator_separates_two_gaussians`, with and without
    // AMP_for_hardware's decay scaled up: the decayed output layer separates less far.
    let train = |trunk: f64, head: f64| {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let cfg = AmpConfig {
            disc_hidden: vec![64, 32],
            learning_rate: 1e-3,
            trunk_weight_decay: trunk,
            head_weight_decay: head,
            ..Default::default()
        };
        let mut disc = Discriminator::new(cfg, 4, &mut rng);
        let draw = |mean: f64, rng: &mut ChaCha8Rng| -> Vec<f32> {
            (0..128 * 8).map(|_| (mean + 0.5 * standard_normal(rng)) as f32).collect()
        };
        let mut last = Default::default();
        for _ in 0..300 {
            let (e, p) = (draw(1.0, &mut rng), draw(-1.0, &mut rng));
            last = disc.update(&e, &p);
        }
        let head_norm: f32 = disc.net.weights.last().unwrap().iter().map(|w| w * w).sum();
        (last, head_norm)
    };
    let (free, free_norm) = train(0.0, 0.0);
    let (decayed, decayed_norm) = train(1e-2, 1.0);
    assert!(decayed_norm < 0.5 * free_norm, "output-layer ‖W‖² {decayed_norm} vs {free_norm}");
    assert!(decayed.d_expert - decayed.d_policy < free.d_expert - free.d_policy, "{decayed:?} vs {free:?}");
    let bad = AmpConfig { head_weight_decay: -1.0, ..Default::default() };
    let err = bad.validate(5).unwrap_err();
    assert!(matches!(&err, learn::ConfigError::Invalid(m) if m.contains("amp.head_weight_decay")), "{err:?}");
}
