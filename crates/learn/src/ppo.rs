//! PPO as practitioners know it from rsl_rl: a Gaussian actor with a learned, state-independent
//! log-std, a critic, GAE, the clipped surrogate and clipped value loss, an entropy bonus,
//! an adaptive learning rate from the KL divergence, and gradient-norm clipping.

use crate::blas::Precision;
use crate::nn::{Activation, Adam, Mlp, Tensor, TensorError, clip_grad_norm, read_tensor};
use crate::normalizer::Normalizer;
use rand::Rng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// PPO settings; `Default` is rsl_rl's (and the paper's network sizes, Section VII).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    pub init_noise_std: f64,
    pub steps_per_env: usize,
    pub learning_epochs: usize,
    pub mini_batches: usize,
    pub learning_rate: f64,
    /// "adaptive" (from the KL divergence) or "fixed".
    pub schedule: Schedule,
    pub desired_kl: f64,
    pub gamma: f64,
    pub lambda: f64,
    pub clip_param: f64,
    pub value_loss_coef: f64,
    pub entropy_coef: f64,
    pub max_grad_norm: f64,
    pub use_clipped_value_loss: bool,
    /// Running normalisation of the observations (saved with the policy).
    pub normalize_observations: bool,
    /// Normalised observations are clipped to ± this — also with `normalize_observations`
    /// off, where the statistics stay at mean 0, variance 1 and the clip applies to the raw
    /// observations (the role of legged_gym's `normalization.clip_observations`, 100 there).
    pub obs_clip: f64,
    /// Bounds of the adaptive learning rate (rsl_rl: 1e-5 and 1e-2).
    pub min_learning_rate: f64,
    pub max_learning_rate: f64,
    /// The number format of the actor's and critic's products: "f32" (default) or "bf16"
    /// (bf16 operands, f32 accumulation and master weights; `crate::blas::Precision`). Left
    /// out of the written config while it is the default.
    #[serde(skip_serializing_if = "crate::blas::Precision::is_f32")]
    pub precision: Precision,
    /// How the gradient norm is clipped to `max_grad_norm`: "global" (default) or
    /// "per_network". Left out of the written config while it is the default.
    #[serde(skip_serializing_if = "GradClip::is_global")]
    pub grad_clip: GradClip,
    /// How the rollout is dealt into minibatches: "per_epoch" (default) or "once". Left out of
    /// the written config while it is the default.
    #[serde(skip_serializing_if = "MinibatchOrder::is_per_epoch")]
    pub minibatch_order: MinibatchOrder,
    /// When the observation normalisers learn: "per_step" (default) or "per_iteration". Left
    /// out of the written config while it is the default.
    #[serde(skip_serializing_if = "NormalizerUpdate::is_per_step")]
    pub normalizer_update: NormalizerUpdate,
}

/// When the running observation statistics fold in new observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormalizerUpdate {
    /// Every control step, before the step's actions are drawn (the rsl_rl 2.x–4.x runner's
    /// `EmpiricalNormalization` of each step's observations).
    #[default]
    PerStep,
    /// Once an iteration, after the update, with the whole rollout (the policy's and the
    /// critic's own observations): the rollout is normalised with the statistics the iteration
    /// began with (rsl-rl-lib 5.x, `PPO.update`'s `update_normalization`).
    PerIteration,
}

impl NormalizerUpdate {
    pub fn is_per_step(&self) -> bool {
        *self == NormalizerUpdate::PerStep
    }
}

/// What `max_grad_norm` bounds (one of the known differences between this PPO and rsl-rl-lib
/// 5.x, for the learners' side-by-side).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GradClip {
    /// One norm over the actor, log σ and the critic together: rsl_rl 1.x / legged_gym's
    /// `clip_grad_norm_(actor_critic.parameters(), max_grad_norm)`.
    #[default]
    Global,
    /// The actor (with log σ) and the critic each to `max_grad_norm`: rsl-rl-lib 5.x
    /// (`algorithms/ppo.py`: `clip_grad_norm_` on `actor.parameters()`, then on
    /// `critic.parameters()`).
    PerNetwork,
}

impl GradClip {
    pub fn is_global(&self) -> bool {
        *self == GradClip::Global
    }
}

/// How the epochs go through the rollout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MinibatchOrder {
    /// A new random permutation every epoch (CleanRL's and Stable-Baselines3's PPO).
    #[default]
    PerEpoch,
    /// One permutation for all epochs, the same minibatches in the same order each epoch:
    /// rsl_rl's `RolloutStorage.mini_batch_generator` (one `torch.randperm`).
    Once,
}

impl MinibatchOrder {
    pub fn is_per_epoch(&self) -> bool {
        *self == MinibatchOrder::PerEpoch
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    Adaptive,
    Fixed,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            actor_hidden: vec![512, 256, 128],
            critic_hidden: vec![512, 256, 128],
            init_noise_std: 1.0,
            steps_per_env: 24,
            learning_epochs: 5,
            mini_batches: 4,
            learning_rate: 1e-3,
            schedule: Schedule::Adaptive,
            desired_kl: 0.01,
            gamma: 0.99,
            lambda: 0.95,
            clip_param: 0.2,
            value_loss_coef: 1.0,
            entropy_coef: 0.01,
            max_grad_norm: 1.0,
            use_clipped_value_loss: true,
            normalize_observations: true,
            obs_clip: 5.0,
            min_learning_rate: 1e-5,
            max_learning_rate: 1e-2,
            precision: Precision::F32,
            grad_clip: GradClip::Global,
            minibatch_order: MinibatchOrder::PerEpoch,
            normalizer_update: NormalizerUpdate::PerStep,
        }
    }
}

impl PpoConfig {
    pub fn validate(&self) -> Result<(), crate::ConfigError> {
        if self.steps_per_env == 0 || self.learning_epochs == 0 || self.mini_batches == 0 {
            return Err(crate::ConfigError::Invalid(
                "ppo.steps_per_env, ppo.learning_epochs and ppo.mini_batches must be >= 1".into(),
            ));
        }
        crate::nn::check_hidden("ppo.actor_hidden", &self.actor_hidden)?;
        crate::nn::check_hidden("ppo.critic_hidden", &self.critic_hidden)?;
        for (name, v) in [
            ("learning_rate", self.learning_rate),
            ("init_noise_std", self.init_noise_std),
            ("clip_param", self.clip_param),
            ("obs_clip", self.obs_clip),
            ("min_learning_rate", self.min_learning_rate),
            ("max_learning_rate", self.max_learning_rate),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::ConfigError::Invalid(format!("ppo.{name} = {v} must be > 0")));
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.lambda) {
            return Err(crate::ConfigError::Invalid("ppo.gamma and ppo.lambda must be in [0, 1]".into()));
        }
        if self.min_learning_rate > self.max_learning_rate {
            return Err(crate::ConfigError::Invalid(format!(
                "ppo.min_learning_rate = {} exceeds ppo.max_learning_rate = {}",
                self.min_learning_rate, self.max_learning_rate
            )));
        }
        Ok(())
    }
}

/// The policy and value networks.
#[derive(Debug, Clone)]
pub struct ActorCritic {
    pub actor: Mlp<f32>,
    pub critic: Mlp<f32>,
    /// log σ per action.
    pub log_std: Vec<f32>,
    pub grad_log_std: Vec<f32>,
    pub obs_normalizer: Normalizer,
    /// The critic's own observation normaliser, where the critic reads an observation of its
    /// own (an asymmetric actor-critic, `observations.critic`); `None`: it reads the policy's.
    pub critic_obs_normalizer: Option<Normalizer>,
}

impl ActorCritic {
    /// `num_critic_obs`: the length of the critic's own observation, `None` where it reads the
    /// policy's.
    pub fn new(
        cfg: &PpoConfig,
        num_obs: usize,
        num_critic_obs: Option<usize>,
        num_actions: usize,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let sizes = |input: usize, hidden: &[usize], out: usize| {
            std::iter::once(input)
                .chain(hidden.iter().copied())
                .chain(std::iter::once(out))
                .collect::<Vec<_>>()
        };
        let mut actor = Mlp::new(
            &sizes(num_obs, &cfg.actor_hidden, num_actions),
            Activation::Elu,
            Activation::Identity,
            rng,
        );
        let critic_in = num_critic_obs.unwrap_or(num_obs);
        let mut critic =
            Mlp::new(&sizes(critic_in, &cfg.critic_hidden, 1), Activation::Elu, Activation::Identity, rng);
        actor.precision = cfg.precision;
        critic.precision = cfg.precision;
        Self {
            actor,
            critic,
            log_std: vec![cfg.init_noise_std.ln() as f32; num_actions],
            grad_log_std: vec![0.0; num_actions],
            obs_normalizer: Normalizer { clip: cfg.obs_clip, ..Normalizer::new(num_obs) },
            critic_obs_normalizer: num_critic_obs
                .map(|n| Normalizer { clip: cfg.obs_clip, ..Normalizer::new(n) }),
        }
    }

    pub fn num_actions(&self) -> usize {
        self.log_std.len()
    }

    /// The deterministic action (the mean) for raw observations: what a deployed policy does.
    pub fn act_inference(&mut self, obs: &[f32], batch: usize) -> Vec<f32> {
        let x = self.obs_normalizer.normalize(obs);
        self.actor.forward(&x, batch).to_vec()
    }

    /// The whole policy — actor, critic, log-std and observation normaliser — as tensors.
    pub fn named_tensors(&self, prefix: &str) -> Vec<Tensor> {
        // Actor, critic, log σ, normaliser: the order checkpoints have always had.
        let mut all = self.actor_tensors(prefix);
        let after_actor = 2 * self.actor.num_layers();
        all.splice(after_actor..after_actor, self.critic.named_tensors(&format!("{prefix}critic.")));
        if let Some(n) = &self.critic_obs_normalizer {
            all.extend(n.named_tensors(&format!("{prefix}{CRITIC_NORMALIZER}")));
        }
        all
    }

    pub fn load_tensors(&mut self, prefix: &str, st: &safetensors::SafeTensors) -> Result<(), TensorError> {
        self.critic.load_tensors(&format!("{prefix}critic."), st)?;
        if let Some(n) = &mut self.critic_obs_normalizer {
            n.load_tensors(&format!("{prefix}{CRITIC_NORMALIZER}"), st)?;
        }
        self.load_actor_tensors(prefix, st)
    }

    /// What a deployed policy needs: actor, log σ and observation normaliser (no critic).
    pub fn actor_tensors(&self, prefix: &str) -> Vec<Tensor> {
        let mut all = self.actor.named_tensors(&format!("{prefix}actor."));
        all.push(Tensor::f32(format!("{prefix}log_std"), vec![self.log_std.len()], &self.log_std));
        all.extend(self.obs_normalizer.named_tensors(&format!("{prefix}obs_normalizer.")));
        all
    }

    /// Reads `actor_tensors`; the critic is left as it is.
    pub fn load_actor_tensors(
        &mut self,
        prefix: &str,
        st: &safetensors::SafeTensors,
    ) -> Result<(), TensorError> {
        self.actor.load_tensors(&format!("{prefix}actor."), st)?;
        let n = self.log_std.len();
        read_tensor(st, &format!("{prefix}log_std"), &[n], &mut self.log_std)?;
        self.obs_normalizer.load_tensors(&format!("{prefix}obs_normalizer."), st)
    }

    /// Sizes of the parameter tensors in the order the optimiser sees them.
    pub fn param_sizes(&self) -> Vec<usize> {
        let mut out: Vec<usize> = Vec::new();
        for net in [&self.actor, &self.critic] {
            for (w, b) in net.weights.iter().zip(&net.biases) {
                out.push(w.len());
                out.push(b.len());
            }
        }
        out.push(self.log_std.len());
        out
    }
}

/// The tensor-name stem of the critic's own observation normaliser.
pub const CRITIC_NORMALIZER: &str = "critic_obs_normalizer.";

/// Standard normal draws by Box–Muller.
pub fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.r#gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// One rollout: `steps × envs` transitions, row-major by step.
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    pub envs: usize,
    pub num_obs: usize,
    pub num_actions: usize,
    pub obs: Vec<f32>,
    /// The critic's normalised observations (empty where it reads `obs`), `num_critic_obs` wide.
    pub critic_obs: Vec<f32>,
    pub num_critic_obs: usize,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub dones: Vec<bool>,
    pub values: Vec<f32>,
    pub log_probs: Vec<f32>,
    pub mu: Vec<f32>,
    pub returns: Vec<f32>,
    pub advantages: Vec<f32>,
}

impl Rollout {
    pub fn clear(&mut self, envs: usize, num_obs: usize, num_actions: usize) {
        *self = Self { envs, num_obs, num_actions, ..std::mem::take(self) };
        for v in [
            &mut self.obs,
            &mut self.critic_obs,
            &mut self.actions,
            &mut self.rewards,
            &mut self.values,
            &mut self.log_probs,
            &mut self.mu,
        ] {
            v.clear();
        }
        self.dones.clear();
    }

    pub fn steps(&self) -> usize {
        self.rewards.len() / self.envs.max(1)
    }
}

/// Generalised advantage estimation over `steps × envs` rewards (row-major by step), with the
/// values of the states after the last step. `dones[t][e]` ends the episode after step t.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    gamma: f64,
    lambda: f64,
) -> (Vec<f32>, Vec<f32>) {
    let envs = last_values.len();
    let steps = rewards.len() / envs;
    let mut advantages = vec![0.0f32; rewards.len()];
    let mut returns = vec![0.0f32; rewards.len()];
    for (e, &last) in last_values.iter().enumerate() {
        let mut next_value = f64::from(last);
        let mut next_adv = 0.0f64;
        for t in (0..steps).rev() {
            let k = t * envs + e;
            let not_done = if dones[k] { 0.0 } else { 1.0 };
            let delta = f64::from(rewards[k]) + gamma * next_value * not_done - f64::from(values[k]);
            next_adv = delta + gamma * lambda * not_done * next_adv;
            advantages[k] = next_adv as f32;
            returns[k] = (next_adv + f64::from(values[k])) as f32;
            next_value = f64::from(values[k]);
        }
    }
    (advantages, returns)
}

/// The mean over rows of KL(N(μ_old, σ_old²) ‖ N(μ, σ²)), summed over action dimensions
/// (rsl_rl's adaptive schedule's measure); `mu` rows of `log_std.len()` actions.
pub fn mean_gaussian_kl(old_mu: &[f32], old_log_std: &[f64], mu: &[f32], log_std: &[f64]) -> f64 {
    let na = log_std.len();
    let b = mu.len() / na;
    let mut kl = 0.0;
    for i in 0..b {
        for j in 0..na {
            let (s_new, s_old) = (log_std[j].exp(), old_log_std[j].exp());
            let dm = f64::from(old_mu[i * na + j] - mu[i * na + j]);
            kl += (s_new / s_old).ln() + (s_old * s_old + dm * dm) / (2.0 * s_new * s_new) - 0.5;
        }
    }
    kl / b as f64
}

/// rsl_rl's value loss over a minibatch: the mean of (V − R)², or with `clip` the mean of
/// max((V − R)², (V_clip − R)²), V_clip = V_old + clamp(V − V_old, ±clip); and its gradient
/// with respect to each V, times `coef` (the loss's weight).
pub fn value_loss(
    values: &[f32],
    old: &[f32],
    returns: &[f32],
    clip: Option<f64>,
    coef: f64,
) -> (f64, Vec<f32>) {
    let b = values.len();
    let scale = coef / b as f64;
    let mut loss = 0.0;
    let grad = (0..b)
        .map(|i| {
            let (v, v_old, target) = (f64::from(values[i]), f64::from(old[i]), f64::from(returns[i]));
            let Some(eps) = clip else {
                loss += (v - target).powi(2);
                return (2.0 * (v - target) * scale) as f32;
            };
            let v_clip = v_old + (v - v_old).clamp(-eps, eps);
            let (l1, l2) = ((v - target).powi(2), (v_clip - target).powi(2));
            loss += l1.max(l2);
            (if l1 >= l2 {
                2.0 * (v - target) * scale
            } else if (v - v_old).abs() < eps {
                2.0 * (v_clip - target) * scale
            } else {
                0.0
            }) as f32
        })
        .collect();
    (loss / b as f64, grad)
}

/// Log-density of `a` under N(μ, σ²) per row, summed over action dimensions.
pub fn gaussian_log_prob(a: &[f32], mu: &[f32], log_std: &[f32]) -> f32 {
    let mut s = 0.0f64;
    for ((a, m), ls) in a.iter().zip(mu).zip(log_std) {
        let sd = f64::from(*ls).exp();
        let z = (f64::from(*a) - f64::from(*m)) / sd;
        s += -0.5 * z * z - f64::from(*ls) - 0.5 * (std::f64::consts::TAU).ln();
    }
    s as f32
}

/// Clips the policy's gradients (actor, log σ, critic) to `max_norm` as `how` says; returns
/// their norm before clipping, over all of them.
pub fn clip_gradients(p: &mut ActorCritic, how: GradClip, max_norm: f64) -> f64 {
    match how {
        GradClip::Global => {
            let mut grads = p.actor.grads_mut();
            grads.extend(p.critic.grads_mut());
            grads.push(&mut p.grad_log_std);
            clip_grad_norm(&mut grads, max_norm)
        }
        GradClip::PerNetwork => {
            let mut actor = p.actor.grads_mut();
            actor.push(&mut p.grad_log_std);
            let a = clip_grad_norm(&mut actor, max_norm);
            let c = clip_grad_norm(&mut p.critic.grads_mut(), max_norm);
            a.hypot(c)
        }
    }
}

/// Statistics of one update.
#[derive(Debug, Clone, Default, Serialize)]
pub struct UpdateStats {
    pub surrogate_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub kl: f64,
    pub learning_rate: f64,
    pub grad_norm: f64,
    pub action_std: f64,
}

/// PPO: the networks, their optimiser and the rollout.
pub struct Ppo {
    pub cfg: PpoConfig,
    pub policy: ActorCritic,
    pub adam: Adam,
    pub learning_rate: f64,
    pub rollout: Rollout,
    /// log σ while the rollout was collected (σ changes only in updates): the "old" policy's.
    rollout_log_std: Vec<f64>,
    normalized_obs: Vec<f32>,
    normalized_critic_obs: Vec<f32>,
    /// The iteration's raw observations (policy's, critic's), for a per-iteration normaliser.
    pending_obs: Vec<f32>,
    pending_critic_obs: Vec<f32>,
}

impl Ppo {
    pub fn new(cfg: PpoConfig, num_obs: usize, num_actions: usize, rng: &mut ChaCha8Rng) -> Self {
        Self::with_critic_obs(cfg, num_obs, None, num_actions, rng)
    }

    /// PPO whose critic reads an observation of its own, `num_critic_obs` long (`None`: the
    /// policy's): AMP_for_hardware's and rsl_rl's privileged critic observation.
    pub fn with_critic_obs(
        cfg: PpoConfig,
        num_obs: usize,
        num_critic_obs: Option<usize>,
        num_actions: usize,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let policy = ActorCritic::new(&cfg, num_obs, num_critic_obs, num_actions, rng);
        let lr = cfg.learning_rate;
        Self {
            cfg,
            policy,
            adam: Adam::new(lr),
            learning_rate: lr,
            rollout: Rollout::default(),
            rollout_log_std: Vec::new(),
            normalized_obs: Vec::new(),
            normalized_critic_obs: Vec::new(),
            pending_obs: Vec::new(),
            pending_critic_obs: Vec::new(),
        }
    }

    /// Samples actions for `obs` (raw), records the transition's first half, returns actions.
    /// `critic_obs`: the critic's own raw observations, where it has its own normaliser.
    pub fn act(
        &mut self,
        obs: &[f32],
        critic_obs: Option<&[f32]>,
        envs: usize,
        rng: &mut ChaCha8Rng,
    ) -> Vec<f32> {
        let na = self.policy.num_actions();
        let per_step = self.cfg.normalizer_update.is_per_step();
        if self.cfg.normalize_observations && per_step {
            self.policy.obs_normalizer.update(obs);
        } else if self.cfg.normalize_observations {
            self.pending_obs.extend_from_slice(obs);
            self.pending_critic_obs.extend_from_slice(critic_obs.unwrap_or_default());
        }
        self.normalized_obs = self.policy.obs_normalizer.normalize(obs);
        let mu = self.policy.actor.forward(&self.normalized_obs, envs).to_vec();
        self.normalized_critic_obs = self.critic_input(critic_obs, per_step);
        let x = if self.normalized_critic_obs.is_empty() {
            &self.normalized_obs
        } else {
            &self.normalized_critic_obs
        };
        let values = self.policy.critic.forward(x, envs).to_vec();
        let mut actions = vec![0.0f32; envs * na];
        for (k, a) in actions.iter_mut().enumerate() {
            let sd = self.policy.log_std[k % na].exp();
            *a = mu[k] + sd * standard_normal(rng) as f32;
        }
        let r = &mut self.rollout;
        if r.obs.is_empty() {
            r.envs = envs;
            r.num_obs = obs.len() / envs;
            r.num_critic_obs = self.normalized_critic_obs.len() / envs;
            r.num_actions = na;
        }
        r.obs.extend_from_slice(&self.normalized_obs);
        r.critic_obs.extend_from_slice(&self.normalized_critic_obs);
        r.actions.extend_from_slice(&actions);
        for e in 0..envs {
            r.log_probs.push(gaussian_log_prob(
                &actions[e * na..(e + 1) * na],
                &mu[e * na..(e + 1) * na],
                &self.policy.log_std,
            ));
        }
        r.mu.extend_from_slice(&mu);
        r.values.extend_from_slice(&values);
        actions
    }

    /// Records the transition's second half. Time-outs bootstrap: the reward of a step that
    /// ended by its time limit gets `γ V(s)` added (rsl_rl's approximation with the value of
    /// the state the step started from).
    pub fn record(&mut self, rewards: &[f32], dones: &[bool], timeouts: &[bool]) {
        let envs = rewards.len();
        let start = self.rollout.values.len() - envs;
        for e in 0..envs {
            let mut r = rewards[e];
            if timeouts[e] {
                r += (self.cfg.gamma * f64::from(self.rollout.values[start + e])) as f32;
            }
            self.rollout.rewards.push(r);
            self.rollout.dones.push(dones[e]);
        }
    }

    /// The critic's normalised input for its own raw observations (folded into its
    /// normaliser where `update` and `normalize_observations`); empty where the critic reads
    /// the policy's observation.
    fn critic_input(&mut self, critic_obs: Option<&[f32]>, update: bool) -> Vec<f32> {
        match (&mut self.policy.critic_obs_normalizer, critic_obs) {
            (Some(n), Some(raw)) => {
                if update && self.cfg.normalize_observations {
                    n.update(raw);
                }
                n.normalize(raw)
            }
            (None, None) => Vec::new(),
            (Some(_), None) => panic!("the critic reads an observation of its own; none was given"),
            (None, Some(_)) => panic!("a critic observation was given to a critic that reads the policy's"),
        }
    }

    /// Returns and advantages (normalised over the whole batch) from the values of `last_obs`
    /// (and the critic's own `last_critic_obs`, where it has one).
    pub fn compute_returns(&mut self, last_obs: &[f32], last_critic_obs: Option<&[f32]>) {
        let envs = self.rollout.envs;
        let own = self.critic_input(last_critic_obs, false);
        let x = if own.is_empty() { self.policy.obs_normalizer.normalize(last_obs) } else { own };
        let last_values = self.policy.critic.forward(&x, envs).to_vec();
        let r = &mut self.rollout;
        let (mut adv, ret) =
            gae(&r.rewards, &r.values, &r.dones, &last_values, self.cfg.gamma, self.cfg.lambda);
        let n = adv.len() as f64;
        let mean = adv.iter().map(|v| f64::from(*v)).sum::<f64>() / n;
        let var = adv.iter().map(|v| (f64::from(*v) - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
        let sd = var.sqrt() + 1e-8;
        adv.iter_mut().for_each(|v| *v = ((f64::from(*v) - mean) / sd) as f32);
        r.advantages = adv;
        r.returns = ret;
        self.rollout_log_std = self.policy.log_std.iter().map(|v| f64::from(*v)).collect();
    }

    /// The minibatches of one epoch: shuffled row indices.
    pub fn minibatches(&self, rng: &mut ChaCha8Rng) -> Vec<Vec<usize>> {
        let n = self.rollout.rewards.len();
        let mut idx: Vec<usize> = (0..n).collect();
        idx.shuffle(rng);
        let size = n / self.cfg.mini_batches;
        (0..self.cfg.mini_batches).map(|k| idx[k * size..(k + 1) * size].to_vec()).collect()
    }

    /// One PPO update over the rollout: epochs × minibatches of the clipped surrogate, the
    /// clipped value loss and the entropy bonus; `between(k, rng)` runs after minibatch `k`
    /// (the AMP discriminator's update goes there).
    pub fn update(
        &mut self,
        rng: &mut ChaCha8Rng,
        mut between: impl FnMut(usize, &mut ChaCha8Rng),
    ) -> UpdateStats {
        let mut stats = UpdateStats::default();
        let mut count = 0usize;
        let once = match self.cfg.minibatch_order {
            MinibatchOrder::Once => Some(self.minibatches(rng)),
            MinibatchOrder::PerEpoch => None,
        };
        for _ in 0..self.cfg.learning_epochs {
            let batches = match &once {
                Some(b) => b.clone(),
                None => self.minibatches(rng),
            };
            for batch in batches {
                let s = self.update_minibatch(&batch);
                stats.surrogate_loss += s.surrogate_loss;
                stats.value_loss += s.value_loss;
                stats.entropy += s.entropy;
                stats.kl += s.kl;
                stats.grad_norm += s.grad_norm;
                between(count, rng);
                count += 1;
            }
        }
        let n = count.max(1) as f64;
        for v in [
            &mut stats.surrogate_loss,
            &mut stats.value_loss,
            &mut stats.entropy,
            &mut stats.kl,
            &mut stats.grad_norm,
        ] {
            *v /= n;
        }
        stats.learning_rate = self.learning_rate;
        stats.action_std = self.policy.log_std.iter().map(|l| f64::from(l.exp())).sum::<f64>()
            / self.policy.log_std.len() as f64;
        self.rollout.clear(self.rollout.envs, self.rollout.num_obs, self.rollout.num_actions);
        self.fold_pending_observations();
        stats
    }

    /// A per-iteration normaliser learns the iteration's observations (none pending otherwise).
    fn fold_pending_observations(&mut self) {
        if !self.pending_obs.is_empty() {
            self.policy.obs_normalizer.update(&self.pending_obs);
        }
        if let (Some(n), false) = (&mut self.policy.critic_obs_normalizer, self.pending_critic_obs.is_empty())
        {
            n.update(&self.pending_critic_obs);
        }
        self.pending_obs.clear();
        self.pending_critic_obs.clear();
    }

    /// Back-propagates the losses' gradients with respect to the actor's mean, the critic's
    /// value and log σ (the last forward passes'), clips their global norm
    /// (`ppo.max_grad_norm`) and takes one Adam step; returns the norm before clipping.
    fn apply_gradients(&mut self, d_mu: &[f32], d_v: &[f32], d_log_std: &[f64]) -> f64 {
        let p = &mut self.policy;
        p.actor.zero_grad();
        p.critic.zero_grad();
        p.actor.backward_params(d_mu);
        p.critic.backward_params(d_v);
        p.grad_log_std = d_log_std.iter().map(|g| *g as f32).collect();
        let grad_norm = clip_gradients(p, self.cfg.grad_clip, self.cfg.max_grad_norm);
        self.adam.lr = self.learning_rate;
        let mut params = p.actor.params_and_grads();
        params.extend(p.critic.params_and_grads());
        params.push((&mut p.log_std, &p.grad_log_std));
        self.adam.step(params);
        grad_norm
    }

    fn update_minibatch(&mut self, rows: &[usize]) -> UpdateStats {
        let cfg = &self.cfg;
        let r = &self.rollout;
        let (no, na, b) = (r.num_obs, r.num_actions, rows.len());
        let gather = |src: &[f32], w: usize| -> Vec<f32> {
            rows.iter().flat_map(|&i| src[i * w..(i + 1) * w].iter().copied()).collect()
        };
        let obs = gather(&r.obs, no);
        let critic_obs = (!r.critic_obs.is_empty()).then(|| gather(&r.critic_obs, r.num_critic_obs));
        let actions = gather(&r.actions, na);
        let old_mu = gather(&r.mu, na);
        let pick = |src: &[f32]| -> Vec<f32> { rows.iter().map(|&i| src[i]).collect() };
        let (old_logp, adv, ret, old_v) =
            (pick(&r.log_probs), pick(&r.advantages), pick(&r.returns), pick(&r.values));

        let p = &mut self.policy;
        let mu = p.actor.forward(&obs, b).to_vec();
        let log_std: Vec<f64> = p.log_std.iter().map(|v| f64::from(*v)).collect();
        // KL(old ‖ new), for the adaptive learning rate (rsl_rl computes it first).
        let kl = mean_gaussian_kl(&old_mu, &self.rollout_log_std, &mu, &log_std);
        if cfg.schedule == Schedule::Adaptive {
            if kl > 2.0 * cfg.desired_kl {
                self.learning_rate = (self.learning_rate / 1.5).max(cfg.min_learning_rate);
            } else if kl < cfg.desired_kl / 2.0 && kl > 0.0 {
                self.learning_rate = (self.learning_rate * 1.5).min(cfg.max_learning_rate);
            }
        }

        // Surrogate: L = mean max(−A r, −A clip(r, 1 ± ε)); gradient through the chosen branch.
        let p = &mut self.policy;
        let eps = cfg.clip_param;
        let mut d_mu = vec![0.0f32; b * na];
        let mut d_log_std = vec![0.0f64; na];
        let mut surrogate = 0.0;
        for i in 0..b {
            let a = &actions[i * na..(i + 1) * na];
            let m = &mu[i * na..(i + 1) * na];
            let logp = f64::from(gaussian_log_prob(a, m, &p.log_std));
            let ratio = (logp - f64::from(old_logp[i])).exp();
            let adv = f64::from(adv[i]);
            let (unclipped, clipped) = (-adv * ratio, -adv * ratio.clamp(1.0 - eps, 1.0 + eps));
            surrogate += unclipped.max(clipped);
            let active = unclipped >= clipped || (1.0 - eps..=1.0 + eps).contains(&ratio);
            if active {
                let dlogp = -adv * ratio / b as f64;
                for j in 0..na {
                    let sd = log_std[j].exp();
                    let z = (f64::from(a[j]) - f64::from(m[j])) / sd;
                    d_mu[i * na + j] = (dlogp * z / sd) as f32;
                    d_log_std[j] += dlogp * (z * z - 1.0);
                }
            }
        }
        surrogate /= b as f64;
        // Entropy of the Gaussian: Σ_j (log σ_j + ½ log 2πe); the loss has −c · H.
        let entropy: f64 =
            log_std.iter().map(|l| l + 0.5 * (std::f64::consts::TAU * std::f64::consts::E).ln()).sum();
        for g in &mut d_log_std {
            *g -= cfg.entropy_coef;
        }

        let values = p.critic.forward(critic_obs.as_deref().unwrap_or(&obs), b).to_vec();
        let clip = cfg.use_clipped_value_loss.then_some(eps);
        let (value_loss, d_v) = value_loss(&values, &old_v, &ret, clip, cfg.value_loss_coef);

        let grad_norm = self.apply_gradients(&d_mu, &d_v, &d_log_std);
        UpdateStats { surrogate_loss: surrogate, value_loss, entropy, kl, grad_norm, ..Default::default() }
    }
}
