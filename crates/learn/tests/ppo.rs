//! PPO: GAE by hand, and learning a small control task.
#![allow(clippy::needless_range_loop)] // finite differences walk parameters by index

use learn::ppo::{Ppo, PpoConfig, gae};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use task::{Step, VecEnv};

#[test]
fn gae_matches_a_hand_computed_sequence() {
    // One env, three steps, the episode ending after the second.
    let (rewards, values, dones) = ([1.0f32, 2.0, 3.0], [0.5f32, 1.0, 1.5], [false, true, false]);
    let (adv, ret) = gae(&rewards, &values, &dones, &[2.0], 0.9, 0.8);
    // δ₂ = 3 + 0.9·2 − 1.5 = 3.3; δ₁ = 2 − 1 = 1 (done); δ₀ = 1 + 0.9·1 − 0.5 = 1.4,
    // A₀ = 1.4 + 0.9·0.8·1 = 2.12.
    let expected = [2.12f32, 1.0, 3.3];
    for k in 0..3 {
        assert!((adv[k] - expected[k]).abs() < 1e-6, "A[{k}] = {}", adv[k]);
        assert!((ret[k] - (expected[k] + values[k])).abs() < 1e-6);
    }
    // Two envs interleaved row-major by step give the same per-env answers.
    let r2 = [1.0f32, 0.0, 2.0, 0.0, 3.0, 0.0];
    let v2 = [0.5f32, 0.0, 1.0, 0.0, 1.5, 0.0];
    let d2 = [false, false, true, false, false, false];
    let (a2, _) = gae(&r2, &v2, &d2, &[2.0, 0.0], 0.9, 0.8);
    assert!((a2[0] - 2.12).abs() < 1e-6 && (a2[2] - 1.0).abs() < 1e-6 && (a2[4] - 3.3).abs() < 1e-6);
}

/// Each episode draws a target t ∈ U(−1, 1), shown as the observation; the reward is
/// −(a − t)² for 8 steps, then a time-out.
struct TargetEnv {
    targets: Vec<f32>,
    steps: Vec<usize>,
    rng: ChaCha8Rng,
    obs: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
    timeouts: Vec<bool>,
}

impl TargetEnv {
    fn new(n: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let targets: Vec<f32> = (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect();
        Self {
            obs: targets.clone(),
            targets,
            steps: vec![0; n],
            rng,
            rewards: vec![0.0; n],
            dones: vec![false; n],
            timeouts: vec![false; n],
        }
    }
}

impl VecEnv for TargetEnv {
    fn num_envs(&self) -> usize {
        self.targets.len()
    }
    fn num_obs(&self) -> usize {
        1
    }
    fn num_actions(&self) -> usize {
        1
    }
    fn observations(&self) -> &[f32] {
        &self.obs
    }
    fn step(&mut self, actions: &[f32]) -> Step<'_> {
        for e in 0..self.targets.len() {
            self.rewards[e] = -(actions[e] - self.targets[e]).powi(2);
            self.steps[e] += 1;
            self.timeouts[e] = self.steps[e] == 8;
            self.dones[e] = self.timeouts[e];
            if self.dones[e] {
                self.steps[e] = 0;
                self.targets[e] = self.rng.gen_range(-1.0..1.0);
            }
        }
        self.obs.copy_from_slice(&self.targets);
        Step { obs: &self.obs, rewards: &self.rewards, dones: &self.dones, timeouts: &self.timeouts }
    }
}

#[test]
fn ppo_learns_to_reach_the_target() {
    let cfg = PpoConfig {
        actor_hidden: vec![32, 32],
        critic_hidden: vec![32, 32],
        steps_per_env: 8,
        ..Default::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut env = TargetEnv::new(64, 8);
    let mut ppo = Ppo::new(cfg, 1, 1, &mut rng);
    let mut first = None;
    let mut last = 0.0;
    for iteration in 0..150 {
        let mut total = 0.0;
        for _ in 0..8 {
            let obs = env.observations().to_vec();
            let actions = ppo.act(&obs, 64, &mut rng);
            let s = env.step(&actions);
            total += s.rewards.iter().map(|r| f64::from(*r)).sum::<f64>();
            let (r, d, t) = (s.rewards.to_vec(), s.dones.to_vec(), s.timeouts.to_vec());
            ppo.record(&r, &d, &t);
        }
        let obs = env.observations().to_vec();
        ppo.compute_returns(&obs);
        ppo.update(&mut rng, |_, _| {});
        last = total / (8.0 * 64.0);
        first.get_or_insert(last);
        if last > -0.02 {
            eprintln!("reached {last:.4} per step at iteration {iteration}");
            break;
        }
    }
    let first = first.unwrap();
    // A random policy (σ = 1) earns about −(1/3 + 1) per step; the mean action must follow t.
    assert!(first < -0.8, "first iteration already earned {first}");
    assert!(last > -0.02, "after training the mean reward per step is {last}");
    let mut policy = ppo.policy.clone();
    let a = policy.act_inference(&[0.5, -0.5], 2);
    assert!((a[0] - 0.5).abs() < 0.15 && (a[1] + 0.5).abs() < 0.15, "{a:?}");
}
