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
