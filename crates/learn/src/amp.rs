//! Adversarial Motion Priors: the discriminator on (s_t, s_t+1) pairs with the least-squares
//! loss and gradient penalty of eq. 13, the style reward of eq. 14, a replay buffer of policy
//! transitions, and a running normaliser of discriminator states.

use crate::blas::Precision;
use crate::nn::{Activation, Adam, Mlp, Tensor, TensorError, backward_with_gradient_penalty};
use crate::normalizer::Normalizer;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// AMP settings; `Default`: the paper's discriminator (1024-512, LeakyReLU), w_gp = 10 and
/// style weight 2.0 (Section VII).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AmpConfig {
    /// AMP on (the AMP reward structures) or off (hand-crafted).
    pub enabled: bool,
    pub disc_hidden: Vec<usize>,
    pub learning_rate: f64,
    pub grad_penalty: f64,
    /// w_style of eq. 16.
    pub style_weight: f64,
    pub replay_capacity: usize,
    /// Reference motion files (JSON), relative to the working directory.
    pub motions: Vec<std::path::PathBuf>,
    /// The number format of the discriminator's products: "f32" (default) or "bf16" (see
    /// `crate::blas::Precision`); left out of the written config while it is the default.
    #[serde(skip_serializing_if = "Precision::is_f32")]
    pub precision: Precision,
    /// Policy pairs (and as many expert pairs) per discriminator step. Left out: the whole PPO
    /// minibatch, as AMP_for_hardware (`rsl_rl/algorithms/amp_ppo.py`: one step per PPO
    /// minibatch on the minibatch's size). IsaacLab's and IsaacGymEnvs' AMP configs call it
    /// `discriminator_batch_size` / `amp_minibatch_size` (4096 of a 32,768 minibatch).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub disc_batch_size: Option<usize>,
    /// How many of the PPO epochs take discriminator steps (one after each of their
    /// minibatches; the first `disc_epochs` epochs). Left out: every epoch (AMP_for_hardware).
    /// MimicKit (Peng) trains its discriminator 2 epochs an iteration.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub disc_epochs: Option<usize>,
    /// How the style reward of eq. 14 enters the reward: `"dt"` scales `style_weight` by the
    /// control period like every environment term (`rewards.scale_by_dt`, IsaacLab's reward
    /// manager); `"per_step"` does not, as AMP_for_hardware (`amp_discriminator.py`,
    /// `amp_reward_coef` 2.0 per step) and amp-rsl-rl (`Discriminator.predict_reward`) do.
    #[serde(skip_serializing_if = "StyleScale::is_dt")]
    pub style_scale: StyleScale,
    /// Left out: r = r_env + w_style r_style (eq. 16). Set to λ: r = (1 − λ) w_style r_style +
    /// λ r_env, AMP_for_hardware's `task_reward_lerp` (0.3 for the A1) and amp-rsl-rl's
    /// `(1 − style_weight) task + style_weight style`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub task_reward_lerp: Option<f64>,
    /// L2 weight decay of the discriminator's hidden layers and of its output layer, added to
    /// the gradient as `torch.optim.Adam(weight_decay=…)` does, weights and biases alike.
    /// AMP_for_hardware (`amp_ppo.py`): 10e-4 on the trunk, 10e-2 on `amp_linear`; it keeps D's
    /// outputs from running off to ±1 (legged_lab: `amp_trunk_weight_decay`,
    /// `amp_linear_weight_decay`). Left out of the written config while 0 (none).
    #[serde(skip_serializing_if = "is_zero")]
    pub trunk_weight_decay: f64,
    #[serde(skip_serializing_if = "is_zero")]
    pub head_weight_decay: f64,
    /// Leave the passive joints' angles and velocities out of D's state. A kinematic reference
    /// cannot carry them: retargeting (motion_imitation's IK, ours) holds them at 0, so D
    /// would tell policy from reference by them alone. The paper's 51-number state has them;
    /// its robot's references (AMP_for_hardware's A1) have no passive joints. Left out of the
    /// written config while false.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub exclude_passive_joints: bool,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Whether the style reward is scaled by the control period (see `AmpConfig::style_scale`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StyleScale {
    /// × dt when `rewards.scale_by_dt` (the environment's terms are): eq. 16 on one scale.
    #[default]
    Dt,
    /// Per control step, whatever the environment's terms do (AMP_for_hardware, amp-rsl-rl).
    PerStep,
}

impl StyleScale {
    pub fn is_dt(&self) -> bool {
        *self == StyleScale::Dt
    }
}

impl AmpConfig {
    /// Checks the discriminator's share and the reward mix against PPO's epochs.
    pub fn validate(&self, learning_epochs: usize) -> Result<(), crate::ConfigError> {
        if self.disc_batch_size == Some(0) {
            return Err(crate::ConfigError::Invalid(
                "amp.disc_batch_size = 0: a discriminator step needs at least 1 pair".into(),
            ));
        }
        match self.disc_epochs {
            Some(0) => {
                return Err(crate::ConfigError::Invalid(
                    "amp.disc_epochs = 0: the discriminator would never learn".into(),
                ));
            }
            Some(e) if e > learning_epochs => {
                return Err(crate::ConfigError::Invalid(format!(
                    "amp.disc_epochs = {e} exceeds ppo.learning_epochs = {learning_epochs}"
                )));
            }
            _ => {}
        }
        if let Some(l) = self.task_reward_lerp
            && !(0.0..=1.0).contains(&l)
        {
            return Err(crate::ConfigError::Invalid(format!(
                "amp.task_reward_lerp = {l}: expected a number in [0, 1]"
            )));
        }
        for (name, v) in [
            ("learning_rate", self.learning_rate),
            ("style_weight", self.style_weight),
            ("grad_penalty", self.grad_penalty),
            ("trunk_weight_decay", self.trunk_weight_decay),
            ("head_weight_decay", self.head_weight_decay),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(crate::ConfigError::Invalid(format!(
                    "amp.{name} = {v}: expected a finite number >= 0"
                )));
            }
        }
        if self.replay_capacity == 0 {
            return Err(crate::ConfigError::Invalid(
                "amp.replay_capacity = 0: the replay buffer needs room for 1 pair".into(),
            ));
        }
        Ok(())
    }

    /// Whether PPO's minibatch `k` (counted over every epoch, `mini_batches` per epoch) is
    /// followed by a discriminator step.
    pub fn steps_after(&self, k: usize, mini_batches: usize) -> bool {
        self.disc_epochs.is_none_or(|e| k / mini_batches.max(1) < e)
    }

    /// The factor of eq. 14's style reward in the reward: `style_weight`, × dt when
    /// `style_scale` is `"dt"` and the environment's terms are scaled by dt.
    pub fn style_factor(&self, env_scaled_by_dt: bool, dt: f64) -> f64 {
        let dt_factor = if self.style_scale == StyleScale::Dt && env_scaled_by_dt { dt } else { 1.0 };
        let mix = self.task_reward_lerp.map_or(1.0, |l| 1.0 - l);
        self.style_weight * dt_factor * mix
    }

    /// The factor of the environment's reward: 1, or λ with `task_reward_lerp`.
    pub fn env_factor(&self) -> f64 {
        self.task_reward_lerp.unwrap_or(1.0)
    }
}

impl Default for AmpConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            disc_hidden: vec![1024, 512],
            learning_rate: 1e-4,
            grad_penalty: 10.0,
            style_weight: 2.0,
            replay_capacity: 100_000,
            motions: vec![
                "models/husky/motions/trot_1.0.json".into(),
                "models/husky/motions/pace_1.5.json".into(),
            ],
            precision: Precision::F32,
            disc_batch_size: None,
            disc_epochs: None,
            style_scale: StyleScale::Dt,
            task_reward_lerp: None,
            trunk_weight_decay: 0.0,
            head_weight_decay: 0.0,
            exclude_passive_joints: false,
        }
    }
}

/// A ring buffer of policy transitions (rows of `dim` floats).
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    dim: usize,
    capacity: usize,
    data: Vec<f32>,
    head: usize,
    len: usize,
}

impl ReplayBuffer {
    pub fn new(dim: usize, capacity: usize) -> Self {
        Self { dim, capacity: capacity.max(1), data: vec![0.0; dim * capacity.max(1)], head: 0, len: 0 }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn insert(&mut self, rows: &[f32]) {
        for row in rows.chunks_exact(self.dim) {
            self.data[self.head * self.dim..(self.head + 1) * self.dim].copy_from_slice(row);
            self.head = (self.head + 1) % self.capacity;
            self.len = (self.len + 1).min(self.capacity);
        }
    }

    /// `n` rows drawn uniformly with replacement.
    pub fn sample(&self, n: usize, rng: &mut ChaCha8Rng, out: &mut Vec<f32>) {
        out.clear();
        for _ in 0..n {
            let k = rng.gen_range(0..self.len.max(1));
            out.extend_from_slice(&self.data[k * self.dim..(k + 1) * self.dim]);
        }
    }
}

/// Discriminator statistics of one update.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DiscStats {
    pub loss: f64,
    pub grad_penalty: f64,
    /// Mean D on expert and on policy pairs (targets +1 and −1).
    pub d_expert: f64,
    pub d_policy: f64,
}

/// The AMP discriminator.
#[derive(Debug, Clone)]
pub struct Discriminator {
    pub net: Mlp<f32>,
    pub adam: Adam,
    /// Normaliser of single states (applied to both halves of a pair).
    pub normalizer: Normalizer,
    pub cfg: AmpConfig,
    state_dim: usize,
    /// The entries of a state that D sees (all unless some are left out), in order.
    kept: Vec<usize>,
}

impl Discriminator {
    /// A discriminator on pairs of `state_dim`-long states, all of whose entries it sees.
    pub fn new(cfg: AmpConfig, state_dim: usize, rng: &mut ChaCha8Rng) -> Self {
        Self::with_kept(cfg, state_dim, (0..state_dim).collect(), rng)
    }

    /// A discriminator that sees only the entries `kept` of each state (e.g. without the
    /// passive joints, which a kinematic reference cannot carry): the pairs it is given stay
    /// `2 × state_dim` long, and it picks the entries itself.
    pub fn with_kept(cfg: AmpConfig, state_dim: usize, kept: Vec<usize>, rng: &mut ChaCha8Rng) -> Self {
        let k = kept.len();
        let sizes: Vec<usize> =
            std::iter::once(2 * k).chain(cfg.disc_hidden.iter().copied()).chain([1]).collect();
        let mut net = Mlp::new(&sizes, Activation::LeakyRelu, Activation::Identity, rng);
        net.precision = cfg.precision;
        Self { net, adam: Adam::new(cfg.learning_rate), normalizer: Normalizer::new(k), cfg, state_dim, kept }
    }

    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// The kept entries of both halves of every pair (the pairs themselves, uncopied, where
    /// D sees every entry).
    fn select<'a>(&self, pairs: &'a [f32]) -> std::borrow::Cow<'a, [f32]> {
        if self.kept.len() == self.state_dim {
            return std::borrow::Cow::Borrowed(pairs);
        }
        pairs.chunks_exact(self.state_dim).flat_map(|s| self.kept.iter().map(move |&i| s[i])).collect()
    }

    /// Normalised pairs (already selected): each half through the state normaliser.
    fn normalize_pairs(&self, pairs: &[f32]) -> Vec<f32> {
        let halves = self.normalizer.normalize(pairs);
        debug_assert_eq!(halves.len(), pairs.len());
        halves
    }

    /// D(s, s') for `pairs` (rows of 2 × state_dim).
    pub fn evaluate(&mut self, pairs: &[f32]) -> Vec<f32> {
        let n = pairs.len() / (2 * self.state_dim);
        let x = self.normalize_pairs(&self.select(pairs));
        self.net.forward(&x, n).to_vec()
    }

    /// The style reward of eq. 14, `max(0, 1 − ¼ (D − 1)²)`, per pair.
    pub fn style_reward(&mut self, pairs: &[f32]) -> Vec<f32> {
        self.evaluate(pairs).into_iter().map(|d| style_reward(f64::from(d)) as f32).collect()
    }

    /// One step on the loss of eq. 13: `E_expert[(D − 1)²] + E_policy[(D + 1)²] + w_gp
    /// E_expert[‖∇ₓD‖²]`, the penalty at the (normalised) expert inputs.
    pub fn update(&mut self, expert: &[f32], policy: &[f32]) -> DiscStats {
        let d2 = 2 * self.state_dim;
        let (ne, np) = (expert.len() / d2, policy.len() / d2);
        let (expert, policy) = (&*self.select(expert), &*self.select(policy));
        self.normalizer.update(expert);
        self.normalizer.update(policy);
        self.net.zero_grad();
        // One pass over expert and policy rows together (larger GEMMs); the penalty is taken
        // at the expert rows, which come first.
        let mut x = self.normalize_pairs(expert);
        x.extend(self.normalize_pairs(policy));
        let d = self.net.forward(&x, ne + np).to_vec();
        let (de, dp) = d.split_at(ne);
        let grad: Vec<f32> = de
            .iter()
            .map(|d| 2.0 * (d - 1.0) / ne as f32)
            .chain(dp.iter().map(|d| 2.0 * (d + 1.0) / np as f32))
            .collect();
        let gp = backward_with_gradient_penalty(&mut self.net, &grad, self.cfg.grad_penalty, ne);
        self.add_weight_decay();
        self.adam.step(self.net.params_and_grads());
        let mean = |v: &[f32]| v.iter().map(|x| f64::from(*x)).sum::<f64>() / v.len().max(1) as f64;
        let loss = de.iter().map(|d| f64::from((d - 1.0).powi(2))).sum::<f64>() / ne as f64
            + dp.iter().map(|d| f64::from((d + 1.0).powi(2))).sum::<f64>() / np as f64
            + gp;
        DiscStats { loss, grad_penalty: gp, d_expert: mean(de), d_policy: mean(dp) }
    }

    /// `grad += λ θ` per layer: `trunk_weight_decay` for the hidden layers, `head_weight_decay`
    /// for the output layer (torch Adam's coupled L2 decay, as AMP_for_hardware uses it).
    fn add_weight_decay(&mut self) {
        let net = &mut self.net;
        let last = net.weights.len().saturating_sub(1);
        for l in 0..net.weights.len() {
            let lambda =
                if l == last { self.cfg.head_weight_decay } else { self.cfg.trunk_weight_decay } as f32;
            if lambda == 0.0 {
                continue;
            }
            for (g, w) in net.grad_weights[l].iter_mut().zip(&net.weights[l]) {
                *g += lambda * w;
            }
            for (g, b) in net.grad_biases[l].iter_mut().zip(&net.biases[l]) {
                *g += lambda * b;
            }
        }
    }

    /// The network and the state normaliser as tensors.
    pub fn named_tensors(&self, prefix: &str) -> Vec<Tensor> {
        let mut all = self.net.named_tensors(&format!("{prefix}net."));
        all.extend(self.normalizer.named_tensors(&format!("{prefix}normalizer.")));
        all
    }

    pub fn load_tensors(&mut self, prefix: &str, st: &safetensors::SafeTensors) -> Result<(), TensorError> {
        self.net.load_tensors(&format!("{prefix}net."), st)?;
        self.normalizer.load_tensors(&format!("{prefix}normalizer."), st)
    }

    /// Sizes of the parameter tensors in the order the optimiser sees them.
    pub fn param_sizes(&self) -> Vec<usize> {
        self.net.weights.iter().zip(&self.net.biases).flat_map(|(w, b)| [w.len(), b.len()]).collect()
    }
}

/// Eq. 14: `max(0, 1 − ¼ (D − 1)²)`.
pub fn style_reward(d: f64) -> f64 {
    (1.0 - 0.25 * (d - 1.0).powi(2)).max(0.0)
}
