//! Adversarial Motion Priors: the discriminator on (s_t, s_t+1) pairs with the least-squares
//! loss and gradient penalty of eq. 13, the style reward of eq. 14, a replay buffer of policy
//! transitions, and a running normaliser of discriminator states.

use crate::blas::Precision;
use crate::nn::{Activation, Adam, Mlp, Tensor, backward_with_gradient_penalty};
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
}

impl Discriminator {
    pub fn new(cfg: AmpConfig, state_dim: usize, rng: &mut ChaCha8Rng) -> Self {
        let sizes: Vec<usize> =
            std::iter::once(2 * state_dim).chain(cfg.disc_hidden.iter().copied()).chain([1]).collect();
        let mut net = Mlp::new(&sizes, Activation::LeakyRelu, Activation::Identity, rng);
        net.precision = cfg.precision;
        Self {
            net,
            adam: Adam::new(cfg.learning_rate),
            normalizer: Normalizer::new(state_dim),
            cfg,
            state_dim,
        }
    }

    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Normalised pairs: each half through the state normaliser.
    fn normalize_pairs(&self, pairs: &[f32]) -> Vec<f32> {
        let halves = self.normalizer.normalize(pairs);
        debug_assert_eq!(halves.len(), pairs.len());
        halves
    }

    /// D(s, s') for `pairs` (rows of 2 × state_dim).
    pub fn evaluate(&mut self, pairs: &[f32]) -> Vec<f32> {
        let n = pairs.len() / (2 * self.state_dim);
        let x = self.normalize_pairs(pairs);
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
        self.adam.step(self.net.params_and_grads());
        let mean = |v: &[f32]| v.iter().map(|x| f64::from(*x)).sum::<f64>() / v.len().max(1) as f64;
        let loss = de.iter().map(|d| f64::from((d - 1.0).powi(2))).sum::<f64>() / ne as f64
            + dp.iter().map(|d| f64::from((d + 1.0).powi(2))).sum::<f64>() / np as f64
            + gp;
        DiscStats { loss, grad_penalty: gp, d_expert: mean(de), d_policy: mean(dp) }
    }

    /// The network and the state normaliser as tensors.
    pub fn named_tensors(&self, prefix: &str) -> Vec<Tensor> {
        let mut all = self.net.named_tensors(&format!("{prefix}net."));
        all.extend(self.normalizer.named_tensors(&format!("{prefix}normalizer.")));
        all
    }

    pub fn load_tensors(&mut self, prefix: &str, st: &safetensors::SafeTensors) -> Result<(), String> {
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
