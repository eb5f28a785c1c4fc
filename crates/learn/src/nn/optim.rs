//! Adam and PyTorch's gradient-norm clipping over the engine's parameter tensors.

use super::{Real, Tensor, read_tensor};
use rayon::prelude::*;

/// Global L2 norm of a set of gradients.
pub fn grad_norm<T: Real>(grads: &[&[T]]) -> f64 {
    grads.iter().flat_map(|g| g.iter()).map(|v| v.to_f64() * v.to_f64()).sum::<f64>().sqrt()
}

/// Scales the gradients so that their global norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`); returns the norm before clipping.
pub fn clip_grad_norm<T: Real>(grads: &mut [&mut [T]], max_norm: f64) -> f64 {
    let norm = grads.iter().flat_map(|g| g.iter()).map(|v| v.to_f64() * v.to_f64()).sum::<f64>().sqrt();
    let scale = max_norm / (norm + 1e-6);
    if scale < 1.0 {
        let s = T::from_f64(scale);
        grads.iter_mut().for_each(|g| g.iter_mut().for_each(|v| *v = *v * s));
    }
    norm
}

/// Adam (Kingma & Ba) with bias correction, over a fixed list of parameter tensors.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub t: u64,
    m: Vec<Vec<f64>>,
    v: Vec<Vec<f64>>,
}

impl Adam {
    pub fn new(lr: f64) -> Self {
        Self { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: Vec::new(), v: Vec::new() }
    }

    /// The moment estimates as tensors `{prefix}m.{k}`, `{prefix}v.{k}` (f64, exact).
    pub fn named_tensors(&self, prefix: &str) -> Vec<Tensor> {
        let mut out = Vec::new();
        for (k, (m, v)) in self.m.iter().zip(&self.v).enumerate() {
            out.push(Tensor::f64(format!("{prefix}m.{k}"), vec![m.len()], m));
            out.push(Tensor::f64(format!("{prefix}v.{k}"), vec![v.len()], v));
        }
        out
    }

    /// Restores the moments written by [`Self::named_tensors`] for parameters of `sizes`.
    pub fn load_tensors(
        &mut self,
        prefix: &str,
        st: &safetensors::SafeTensors,
        sizes: &[usize],
        t: u64,
    ) -> Result<(), super::TensorError> {
        self.m = sizes.iter().map(|&n| vec![0.0; n]).collect();
        self.v = self.m.clone();
        for (k, &n) in sizes.iter().enumerate() {
            read_tensor(st, &format!("{prefix}m.{k}"), &[n], &mut self.m[k])?;
            read_tensor(st, &format!("{prefix}v.{k}"), &[n], &mut self.v[k])?;
        }
        self.t = t;
        Ok(())
    }

    /// One step over `params` (each with its gradient), always given in the same order.
    pub fn step<T: Real>(&mut self, params: Vec<(&mut [T], &[T])>) {
        if self.m.is_empty() {
            self.m = params.iter().map(|(p, _)| vec![0.0; p.len()]).collect();
            self.v = self.m.clone();
        }
        assert_eq!(self.m.len(), params.len(), "Adam was built for another parameter list");
        self.t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let step = self.lr * (1.0 - b2.powi(self.t as i32)).sqrt() / (1.0 - b1.powi(self.t as i32));
        for (((p, g), m), v) in params.into_iter().zip(&mut self.m).zip(&mut self.v) {
            p.par_iter_mut()
                .zip(g.par_iter())
                .zip(m.par_iter_mut())
                .zip(v.par_iter_mut())
                .with_min_len(4096)
                .for_each(|(((p, g), m), v)| {
                    let g = g.to_f64();
                    *m = b1 * *m + (1.0 - b1) * g;
                    *v = b2 * *v + (1.0 - b2) * g * g;
                    *p -= T::from_f64(step * *m / (v.sqrt() + self.eps));
                });
        }
    }
}
