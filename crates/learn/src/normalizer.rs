//! Running mean and variance of observations (rsl_rl's empirical normalisation), saved with
//! the policy.

use crate::nn::{Tensor, TensorError, read_tensor};

/// ε of the normalisation: rsl_rl's `EmpiricalNormalization` value, which keeps features that
/// barely vary (a constant command, a passive joint at rest) from being blown up into noise.
pub const NORMALIZER_EPS: f64 = 1e-2;

/// Per-feature running mean and variance (Chan et al.'s parallel update, in f64).
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
    /// Normalised values are clipped to ± this.
    pub clip: f64,
}

impl Normalizer {
    pub fn new(dim: usize) -> Self {
        Self { mean: vec![0.0; dim], var: vec![1.0; dim], count: 0.0, clip: 5.0 }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Folds in a batch of rows.
    pub fn update(&mut self, rows: &[f32]) {
        let d = self.dim();
        let n = (rows.len() / d) as f64;
        if n == 0.0 {
            return;
        }
        let mut sum = vec![0.0; d];
        for row in rows.chunks_exact(d) {
            for (s, v) in sum.iter_mut().zip(row) {
                *s += f64::from(*v);
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let mut sq = vec![0.0; d];
        for row in rows.chunks_exact(d) {
            for ((s, v), m) in sq.iter_mut().zip(row).zip(&mean) {
                let e = f64::from(*v) - m;
                *s += e * e;
            }
        }
        let total = self.count + n;
        for k in 0..d {
            let delta = mean[k] - self.mean[k];
            let m2 = self.var[k] * self.count + sq[k] + delta * delta * self.count * n / total;
            self.mean[k] += delta * n / total;
            self.var[k] = m2 / total;
        }
        self.count = total;
    }

    /// `(x − mean) / (std + ε)`, clipped (the division as a product with `1 / (std + ε)`,
    /// computed once per feature).
    pub fn normalize(&self, rows: &[f32]) -> Vec<f32> {
        use rayon::prelude::*;
        let d = self.dim();
        let inv: Vec<f64> = self.var.iter().map(|v| 1.0 / (v.sqrt() + NORMALIZER_EPS)).collect();
        let mut out = vec![0.0f32; rows.len()];
        let block = |(o, r): (&mut [f32], &[f32])| {
            for (o_row, row) in o.chunks_exact_mut(d).zip(r.chunks_exact(d)) {
                for (((o, v), m), s) in o_row.iter_mut().zip(row).zip(&self.mean).zip(&inv) {
                    *o = ((f64::from(*v) - m) * s).clamp(-self.clip, self.clip) as f32;
                }
            }
        };
        const ROWS: usize = 256;
        if rows.len() >= 1 << 15 {
            out.par_chunks_mut(d * ROWS).zip(rows.par_chunks(d * ROWS)).for_each(block);
        } else {
            block((&mut out, rows));
        }
        out
    }

    /// Named f64 tensors (exact, so a resumed run normalises exactly as before).
    pub fn named_tensors(&self, prefix: &str) -> Vec<Tensor> {
        let d = self.dim();
        vec![
            Tensor::f64(format!("{prefix}mean"), vec![d], &self.mean),
            Tensor::f64(format!("{prefix}var"), vec![d], &self.var),
            Tensor::f64(format!("{prefix}count"), vec![1], &[self.count]),
        ]
    }

    pub fn load_tensors(&mut self, prefix: &str, st: &safetensors::SafeTensors) -> Result<(), TensorError> {
        let d = self.dim();
        let mut count = [0.0f64];
        read_tensor(st, &format!("{prefix}mean"), &[d], &mut self.mean)?;
        read_tensor(st, &format!("{prefix}var"), &[d], &mut self.var)?;
        read_tensor(st, &format!("{prefix}count"), &[1], &mut count)?;
        self.count = count[0];
        Ok(())
    }
}
