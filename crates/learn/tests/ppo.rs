//! PPO: GAE by hand, and learning a small control task.
#![allow(clippy::needless_range_loop)] // finite differences walk parameters by index

use learn::env::{Step, VecEnv};
use learn::ppo::{Ppo, PpoConfig, gae};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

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
/// −(a − t)² for 8 steps, then a time-out. With `bonus`, each episode also draws b = ±1 (from
/// a stream of its own), paid every step whatever the action and shown to no policy: the
/// critic's observation `[t, b]` has it.
struct TargetEnv {
    targets: Vec<f32>,
    bonus: Option<(Vec<f32>, ChaCha8Rng)>,
    critic_obs: Vec<f32>,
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
            bonus: None,
            critic_obs: Vec::new(),
            targets,
            steps: vec![0; n],
            rng,
            rewards: vec![0.0; n],
            dones: vec![false; n],
            timeouts: vec![false; n],
        }
    }
}

impl TargetEnv {
    fn with_bonus(n: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xb0_0b);
        let bonus: Vec<f32> = (0..n).map(|_| if rng.r#gen::<bool>() { 1.0 } else { -1.0 }).collect();
        let mut env = Self::new(n, seed);
        env.critic_obs = env.targets.iter().zip(&bonus).flat_map(|(t, b)| [*t, *b]).collect();
        env.bonus = Some((bonus, rng));
        env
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
        if let Some((bonus, rng)) = &mut self.bonus {
            for e in 0..self.targets.len() {
                self.rewards[e] += bonus[e];
                if self.dones[e] {
                    bonus[e] = if rng.r#gen::<bool>() { 1.0 } else { -1.0 };
                }
            }
            self.critic_obs = self.targets.iter().zip(bonus.iter()).flat_map(|(t, b)| [*t, *b]).collect();
        }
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
            let actions = ppo.act(&obs, None, 64, &mut rng);
            let s = env.step(&actions);
            total += s.rewards.iter().map(|r| f64::from(*r)).sum::<f64>();
            let (r, d, t) = (s.rewards.to_vec(), s.dones.to_vec(), s.timeouts.to_vec());
            ppo.record(&r, &d, &t);
        }
        let obs = env.observations().to_vec();
        ppo.compute_returns(&obs, None);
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

/// An asymmetric actor-critic (AMP_for_hardware's `num_privileged_obs`, rsl_rl's `critic`
/// observation group): a critic that reads the episode's bonus predicts the return, one that
/// reads only the policy's observation cannot — its value loss stays near the bonus's
/// variance.
#[test]
fn a_critic_with_its_own_observation_predicts_what_the_policy_cannot_see() {
    let value_loss = |privileged: bool| {
        let cfg = PpoConfig {
            actor_hidden: vec![32, 32],
            critic_hidden: vec![32, 32],
            steps_per_env: 8,
            gamma: 0.5,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut env = TargetEnv::with_bonus(64, 3);
        let mut ppo = Ppo::with_critic_obs(cfg, 1, privileged.then_some(2), 1, &mut rng);
        let critic = |env: &TargetEnv| privileged.then(|| env.critic_obs.clone());
        let mut losses = Vec::new();
        for _ in 0..60 {
            for _ in 0..8 {
                let (obs, c) = (env.observations().to_vec(), critic(&env));
                let actions = ppo.act(&obs, c.as_deref(), 64, &mut rng);
                let s = env.step(&actions);
                let (r, d, t) = (s.rewards.to_vec(), s.dones.to_vec(), s.timeouts.to_vec());
                ppo.record(&r, &d, &t);
            }
            let (obs, c) = (env.observations().to_vec(), critic(&env));
            ppo.compute_returns(&obs, c.as_deref());
            losses.push(ppo.update(&mut rng, |_, _| {}).value_loss);
        }
        losses[50..].iter().sum::<f64>() / 10.0
    };
    let (blind, seeing) = (value_loss(false), value_loss(true));
    eprintln!("value loss: critic without the bonus {blind:.4}, with it {seeing:.4}");
    assert!(seeing < 0.25 * blind, "value loss {seeing} with the bonus against {blind} without");
}

/// The clipped value loss's gradient against finite differences of the loss itself, on
/// values inside, at and beyond the clip range (rsl_rl's `use_clipped_value_loss`).
#[test]
fn the_value_loss_gradient_matches_finite_differences() {
    let old = [0.0f32, 0.5, -0.3, 1.0, 0.2];
    let returns = [1.0f32, 0.4, -1.0, 0.0, 0.25];
    let values = [0.1f32, 0.9, -0.1, 1.35, 0.15];
    for clip in [None, Some(0.2)] {
        let (_, grad) = learn::ppo::value_loss(&values, &old, &returns, clip, 0.7);
        for i in 0..values.len() {
            let h = 1e-3f32;
            let at = |d: f32| {
                let mut v = values;
                v[i] += d;
                learn::ppo::value_loss(&v, &old, &returns, clip, 0.7).0 * 0.7
            };
            let fd = (at(h) - at(-h)) / (2.0 * f64::from(h));
            assert!(
                (fd - f64::from(grad[i])).abs() < 1e-3,
                "clip {clip:?}, value {i}: {fd} against {}",
                grad[i]
            );
        }
    }
    // Beyond the clip on the side where the clipped loss is the larger, V gets no gradient.
    let (_, g) = learn::ppo::value_loss(&[0.9], &[0.0], &[1.0], Some(0.2), 1.0);
    assert_eq!(g, vec![0.0]);
}

/// One rollout of `ppo` on `env` (its own critic observation given where `privileged`), its
/// returns computed; the raw policy and critic observations it acted on.
fn rollout(
    ppo: &mut Ppo,
    env: &mut TargetEnv,
    privileged: bool,
    rng: &mut ChaCha8Rng,
) -> (Vec<f32>, Vec<f32>) {
    let n = env.num_envs();
    let (mut seen, mut seen_critic) = (Vec::new(), Vec::new());
    for _ in 0..ppo.cfg.steps_per_env {
        let (obs, critic) = (env.observations().to_vec(), privileged.then(|| env.critic_obs.clone()));
        seen.extend_from_slice(&obs);
        seen_critic.extend_from_slice(critic.as_deref().unwrap_or_default());
        let actions = ppo.act(&obs, critic.as_deref(), n, rng);
        let s = env.step(&actions);
        let (r, d, t) = (s.rewards.to_vec(), s.dones.to_vec(), s.timeouts.to_vec());
        ppo.record(&r, &d, &t);
    }
    let (obs, critic) = (env.observations().to_vec(), privileged.then(|| env.critic_obs.clone()));
    ppo.compute_returns(&obs, critic.as_deref());
    (seen, seen_critic)
}

/// A Ppo on the target task (16 worlds) with one rollout recorded and its returns computed.
fn ppo_with_a_rollout(cfg: PpoConfig, rng: &mut ChaCha8Rng) -> Ppo {
    let mut env = TargetEnv::new(16, 8);
    let mut ppo = Ppo::new(cfg, 1, 1, rng);
    rollout(&mut ppo, &mut env, false, rng);
    ppo
}

#[test]
fn minibatches_are_dealt_per_epoch_or_once_as_rsl_rl_deals_them() {
    use learn::ppo::MinibatchOrder;
    // The update draws nothing from the generator but the minibatches' permutations, so what
    // it leaves of the stream counts them: one per epoch, or one in all (rsl_rl).
    for (order, shuffles) in [(MinibatchOrder::PerEpoch, 3), (MinibatchOrder::Once, 1)] {
        let cfg = PpoConfig {
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            steps_per_env: 4,
            learning_epochs: 3,
            mini_batches: 2,
            minibatch_order: order,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut ppo = ppo_with_a_rollout(cfg, &mut rng);
        let mut expected = rng.clone();
        for _ in 0..shuffles {
            ppo.minibatches(&mut expected);
        }
        ppo.update(&mut rng, |_, _| {});
        assert_eq!(rng, expected, "{order:?}");
    }
}

#[test]
fn the_gradient_is_clipped_over_both_networks_or_each_as_rsl_rl_5_does() {
    use learn::ppo::{GradClip, clip_gradients};
    let cfg = PpoConfig { actor_hidden: vec![4], critic_hidden: vec![4], ..Default::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let base = Ppo::new(cfg, 2, 1, &mut rng).policy;
    let norm = |g: Vec<&mut [f32]>| {
        g.iter().flat_map(|x| x.iter()).map(|v| f64::from(*v).powi(2)).sum::<f64>().sqrt()
    };
    // Every actor gradient (log σ's too) set so that its norm is 3, the critic's 4: 5 together.
    let set = |p: &mut learn::ppo::ActorCritic| {
        let na = p.actor.grads_mut().iter().map(|g| g.len()).sum::<usize>() + p.grad_log_std.len();
        let nc = p.critic.grads_mut().iter().map(|g| g.len()).sum::<usize>();
        let (a, c) = (3.0 / (na as f64).sqrt(), 4.0 / (nc as f64).sqrt());
        p.actor.grads_mut().into_iter().for_each(|g| g.fill(a as f32));
        p.grad_log_std = vec![a as f32; p.log_std.len()];
        p.critic.grads_mut().into_iter().for_each(|g| g.fill(c as f32));
    };
    for (how, actor, critic) in [(GradClip::Global, 0.6, 0.8), (GradClip::PerNetwork, 1.0, 1.0)] {
        let mut p = base.clone();
        set(&mut p);
        let before = clip_gradients(&mut p, how, 1.0);
        assert!((before - 5.0).abs() < 1e-5, "{how:?}: {before}");
        let mut a = p.actor.grads_mut();
        a.push(&mut p.grad_log_std);
        let a = norm(a);
        let c = norm(p.critic.grads_mut());
        assert!((a - actor).abs() < 1e-5 && (c - critic).abs() < 1e-5, "{how:?}: {a} {c}");
    }
}

#[test]
fn a_per_iteration_normaliser_learns_the_rollout_after_the_update_as_rsl_rl_5_does() {
    use learn::ppo::NormalizerUpdate;
    for how in [NormalizerUpdate::PerStep, NormalizerUpdate::PerIteration] {
        let cfg = PpoConfig {
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            steps_per_env: 4,
            normalizer_update: how,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut env = TargetEnv::with_bonus(16, 2);
        // A critic with its own observation (target and bonus): both normalisers alike.
        let mut ppo = Ppo::with_critic_obs(cfg, 1, Some(2), 1, &mut rng);
        let (mut seen, mut seen_critic) = (Vec::new(), Vec::new());
        for iteration in 1..=2 {
            let (obs, critic) = rollout(&mut ppo, &mut env, true, &mut rng);
            seen.extend(obs);
            seen_critic.extend(critic);
            let counts = |p: &Ppo| {
                (p.policy.obs_normalizer.count, p.policy.critic_obs_normalizer.as_ref().unwrap().count)
            };
            let during = counts(&ppo);
            ppo.update(&mut rng, |_, _| {});
            // 64 observations an iteration. Per step: each iteration's are in before its
            // update; per iteration: none of them until the update, then all at once.
            let before = if how == NormalizerUpdate::PerStep {
                64.0 * iteration as f64
            } else {
                64.0 * (iteration - 1) as f64
            };
            assert_eq!(during, (before, before), "{how:?}, iteration {iteration}");
            assert_eq!(counts(&ppo), (64.0 * iteration as f64, 64.0 * iteration as f64), "{how:?}");
        }
        // Either way the statistics are those of every observation once.
        let mean = |v: &[f32], d: usize, k: usize| {
            v.iter().skip(k).step_by(d).map(|x| f64::from(*x)).sum::<f64>() / (v.len() / d) as f64
        };
        assert!((ppo.policy.obs_normalizer.mean[0] - mean(&seen, 1, 0)).abs() < 1e-9, "{how:?}");
        let critic = ppo.policy.critic_obs_normalizer.as_ref().unwrap();
        assert!((critic.mean[1] - mean(&seen_critic, 2, 1)).abs() < 1e-9, "{how:?}");
    }
}

#[test]
fn the_ppo_switches_parse_and_are_written_only_off_their_defaults_and_used() {
    use learn::ppo::GradClip;
    let defaults = toml::to_string(&PpoConfig::default()).unwrap();
    for key in ["grad_clip", "minibatch_order", "normalizer_update"] {
        assert!(!defaults.contains(key), "{key} written at its default");
    }
    let set: PpoConfig = toml::from_str(
        "grad_clip = \"per_network\"\nminibatch_order = \"once\"\nnormalizer_update = \"per_iteration\"\n",
    )
    .unwrap();
    let text = toml::to_string(&set).unwrap();
    assert_eq!(toml::from_str::<PpoConfig>(&text).unwrap(), set);
    assert!(toml::from_str::<PpoConfig>("grad_clip = \"per_layer\"\n").is_err());
    // The update uses the clip it is given: the same rollout and seed train the same actor
    // whichever clip where nothing is clipped, and different ones where the clip bites.
    let trained = |how: GradClip, max_grad_norm: f64| {
        let cfg = PpoConfig {
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            steps_per_env: 4,
            grad_clip: how,
            max_grad_norm,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut ppo = ppo_with_a_rollout(cfg, &mut rng);
        ppo.update(&mut rng, |_, _| {});
        ppo.policy.actor.forward(&[0.3], 1).to_vec()
    };
    assert_eq!(trained(GradClip::Global, 1e9), trained(GradClip::PerNetwork, 1e9));
    assert_ne!(trained(GradClip::Global, 1e-3), trained(GradClip::PerNetwork, 1e-3));
}
