//! A small MLP engine: Linear layers with fused bias and activation (ELU, LeakyReLU,
//! identity), backward by strided GEMM calls on the `gemm` crate, Adam, gradient-norm
//! clipping, safetensors save/load, and the AMP discriminator's gradient penalty through the
//! exact input-gradient expression. Generic over `f32` (training) and `f64` (gradient checks).
//!
//! Layout: row-major batches (`batch × features`); weights as PyTorch stores them
//! (`out × in`, row-major), so `y = x Wᵀ + b`.

use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// The floating-point types the engine runs on.
pub trait Real:
    Copy
    + Send
    + Sync
    + Debug
    + Default
    + PartialOrd
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
{
    const ZERO: Self;
    const ONE: Self;
    const DTYPE: safetensors::Dtype;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    /// `eˣ`; for `f32` a branch-free polynomial that vectorises (≈ 2 ulp).
    fn exp(self) -> Self;
    fn sqrt(self) -> Self;
    fn to_le_bytes(self, out: &mut Vec<u8>);
    fn from_le_bytes(b: &[u8]) -> Self;
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const DTYPE: safetensors::Dtype = safetensors::Dtype::F32;
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    fn exp(self) -> Self {
        fast_exp(self)
    }
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    fn to_le_bytes(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&f32::to_le_bytes(self));
    }
    fn from_le_bytes(b: &[u8]) -> Self {
        f32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const DTYPE: safetensors::Dtype = safetensors::Dtype::F64;
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    fn to_le_bytes(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&f64::to_le_bytes(self));
    }
    fn from_le_bytes(b: &[u8]) -> Self {
        f64::from_le_bytes(b[..8].try_into().expect("8 bytes"))
    }
}

/// `eˣ` for `f32` without branches or libm: `2ⁿ · p(r)` with `x = n ln 2 + r`, `|r| ≤ ln2/2`,
/// `p` a degree-6 polynomial; inputs are clamped to [−87.3, 88.7].
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let x = x.clamp(-87.3, 88.7);
    let n = (x * std::f32::consts::LOG2_E).round();
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5 + r * (0.166_666_67 + r * (0.041_666_668 + r * (0.008_333_334 + r * 0.001_388_889)))));
    f32::from_bits(((n as i32 + 127) as u32) << 23) * p
}

/// Hidden or output activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    Elu,
    /// Slope 0.2 for negative inputs.
    LeakyRelu,
    Identity,
}

/// Negative slope of [`Activation::LeakyRelu`].
pub const LEAKY_SLOPE: f64 = 0.2;

/// An activation as a type, so hot loops are compiled once per activation.
trait Act {
    fn f<T: Real>(z: T) -> T;
    /// Derivative at pre-activation `z` with output `a = f(z)`.
    fn df<T: Real>(z: T, a: T) -> T;
}

struct Elu;
struct Leaky;
struct Ident;

impl Act for Elu {
    #[inline(always)]
    fn f<T: Real>(z: T) -> T {
        if z > T::ZERO { z } else { z.exp() - T::ONE }
    }
    #[inline(always)]
    fn df<T: Real>(z: T, a: T) -> T {
        if z > T::ZERO { T::ONE } else { a + T::ONE }
    }
}

impl Act for Leaky {
    #[inline(always)]
    fn f<T: Real>(z: T) -> T {
        if z > T::ZERO { z } else { z * T::from_f64(LEAKY_SLOPE) }
    }
    #[inline(always)]
    fn df<T: Real>(z: T, _: T) -> T {
        if z > T::ZERO { T::ONE } else { T::from_f64(LEAKY_SLOPE) }
    }
}

impl Act for Ident {
    #[inline(always)]
    fn f<T: Real>(z: T) -> T {
        z
    }
    #[inline(always)]
    fn df<T: Real>(_: T, _: T) -> T {
        T::ONE
    }
}

/// Rows of work below which elementwise passes stay on one thread.
const PAR_MIN: usize = 1 << 15;

/// `a = f(z + b)` row by row (z holds `x Wᵀ` on entry and `x Wᵀ + b` on exit).
fn bias_act<T: Real, A: Act>(z: &mut [T], a: &mut [T], b: &[T]) {
    let width = b.len();
    let row = |(z, a): (&mut [T], &mut [T])| {
        for ((z, a), b) in z.iter_mut().zip(a.iter_mut()).zip(b) {
            *z += *b;
            *a = A::f(*z);
        }
    };
    if z.len() >= PAR_MIN {
        z.par_chunks_mut(width).zip(a.par_chunks_mut(width)).for_each(row);
    } else {
        z.chunks_mut(width).zip(a.chunks_mut(width)).for_each(row);
    }
}

/// `d ⊙= f'(z)`.
fn act_grad<T: Real, A: Act>(d: &mut [T], z: &[T], a: &[T]) {
    let f = |((d, z), a): ((&mut T, &T), &T)| *d = *d * A::df(*z, *a);
    if d.len() >= PAR_MIN {
        d.par_iter_mut().zip(z.par_iter()).zip(a.par_iter()).for_each(f);
    } else {
        d.iter_mut().zip(z).zip(a).for_each(f);
    }
}

fn dispatch_bias_act<T: Real>(act: Activation, z: &mut [T], a: &mut [T], b: &[T]) {
    match act {
        Activation::Elu => bias_act::<T, Elu>(z, a, b),
        Activation::LeakyRelu => bias_act::<T, Leaky>(z, a, b),
        Activation::Identity => bias_act::<T, Ident>(z, a, b),
    }
}

fn dispatch_act_grad<T: Real>(act: Activation, d: &mut [T], z: &[T], a: &[T]) {
    match act {
        Activation::Elu => act_grad::<T, Elu>(d, z, a),
        Activation::LeakyRelu => act_grad::<T, Leaky>(d, z, a),
        Activation::Identity => act_grad::<T, Ident>(d, z, a),
    }
}

/// `dst (m × n) = [dst +] lhs (m × k) · rhs (k × n)`, each given by (pointer, row stride,
/// column stride).
#[allow(clippy::too_many_arguments)]
fn matmul<T: Real>(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [T],
    accumulate: bool,
    lhs: &[T],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[T],
    (rhs_rs, rhs_cs): (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(dst.len() >= m * n);
    assert!(k == 0 || lhs.len() > (m - 1) * lhs_rs + (k - 1) * lhs_cs);
    assert!(k == 0 || rhs.len() > (k - 1) * rhs_rs + (n - 1) * rhs_cs);
    let threads = if m * n * k >= 1 << 18 { gemm::Parallelism::Rayon(0) } else { gemm::Parallelism::None };
    // SAFETY: the asserts above keep every strided access inside the slices; T is f32 or f64.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            T::ONE,
            T::ONE,
            false,
            false,
            false,
            threads,
        )
    }
}

/// A multilayer perceptron: `sizes[0]` inputs, hidden layers with `hidden`, output with
/// `output` activation.
#[derive(Debug, Clone)]
pub struct Mlp<T: Real> {
    pub sizes: Vec<usize>,
    pub hidden: Activation,
    pub output: Activation,
    /// Per layer: weights (`out × in`, row-major) and bias.
    pub weights: Vec<Vec<T>>,
    pub biases: Vec<Vec<T>>,
    pub grad_weights: Vec<Vec<T>>,
    pub grad_biases: Vec<Vec<T>>,
    batch: usize,
    /// `inputs[l]`: the input of layer `l` (the last: the network's output).
    inputs: Vec<Vec<T>>,
    /// `pre[l]`: layer `l`'s pre-activation.
    pre: Vec<Vec<T>>,
    delta: Vec<T>,
    delta_next: Vec<T>,
}

impl<T: Real> Mlp<T> {
    /// PyTorch's default initialisation of `nn.Linear`: `U(−1/√in, 1/√in)` for weights and biases.
    pub fn new(sizes: &[usize], hidden: Activation, output: Activation, rng: &mut impl Rng) -> Self {
        assert!(
            sizes.len() >= 2 && sizes.iter().all(|&s| s > 0),
            "an MLP needs at least an input and an output size"
        );
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for w in sizes.windows(2) {
            let bound = 1.0 / (w[0] as f64).sqrt();
            weights.push((0..w[0] * w[1]).map(|_| T::from_f64(rng.gen_range(-bound..bound))).collect());
            biases.push((0..w[1]).map(|_| T::from_f64(rng.gen_range(-bound..bound))).collect());
        }
        let grad_weights = weights.iter().map(|w: &Vec<T>| vec![T::ZERO; w.len()]).collect();
        let grad_biases = biases.iter().map(|b: &Vec<T>| vec![T::ZERO; b.len()]).collect();
        Self {
            sizes: sizes.to_vec(),
            hidden,
            output,
            weights,
            biases,
            grad_weights,
            grad_biases,
            batch: 0,
            inputs: vec![Vec::new(); sizes.len()],
            pre: vec![Vec::new(); sizes.len() - 1],
            delta: Vec::new(),
            delta_next: Vec::new(),
        }
    }

    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }

    pub fn output_dim(&self) -> usize {
        *self.sizes.last().expect("sizes has an output")
    }

    pub fn num_layers(&self) -> usize {
        self.weights.len()
    }

    fn activation(&self, layer: usize) -> Activation {
        if layer + 1 == self.num_layers() { self.output } else { self.hidden }
    }

    /// Forward pass of `batch` rows of `x`; keeps what [`Self::backward`] needs.
    pub fn forward(&mut self, x: &[T], batch: usize) -> &[T] {
        assert_eq!(x.len(), batch * self.input_dim(), "input: expected {batch} × {}", self.input_dim());
        self.batch = batch;
        self.inputs[0].clear();
        self.inputs[0].extend_from_slice(x);
        for l in 0..self.num_layers() {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let act = self.activation(l);
            self.pre[l].resize(batch * n_out, T::ZERO);
            let (before, after) = self.inputs.split_at_mut(l + 1);
            let input = &before[l];
            // z = x Wᵀ: x is batch × in (rs in, cs 1); Wᵀ is in × out of W (out × in): rs 1, cs in.
            matmul(
                batch,
                n_out,
                n_in,
                &mut self.pre[l],
                false,
                input,
                (n_in, 1),
                &self.weights[l],
                (1, n_in),
            );
            let out = &mut after[0];
            out.resize(batch * n_out, T::ZERO);
            dispatch_bias_act(act, &mut self.pre[l], out, &self.biases[l]);
        }
        &self.inputs[self.num_layers()]
    }

    /// The output of the last forward pass.
    pub fn output(&self) -> &[T] {
        &self.inputs[self.num_layers()]
    }

    /// Backward pass for the last forward pass: `dy` is ∂L/∂output (batch × out). Adds
    /// ∂L/∂W and ∂L/∂b to the gradients and returns ∂L/∂x (batch × in).
    pub fn backward(&mut self, dy: &[T]) -> &[T] {
        let batch = self.batch;
        assert_eq!(dy.len(), batch * self.output_dim());
        self.delta.clear();
        self.delta.extend_from_slice(dy);
        for l in (0..self.num_layers()).rev() {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let act = self.activation(l);
            dispatch_act_grad(act, &mut self.delta, &self.pre[l], &self.inputs[l + 1]);
            // ∂L/∂W (out × in) += δᵀ (out × batch) · x (batch × in).
            let input = &self.inputs[l];
            matmul(
                n_out,
                n_in,
                batch,
                &mut self.grad_weights[l],
                true,
                &self.delta,
                (1, n_out),
                input,
                (n_in, 1),
            );
            for row in self.delta.chunks_exact(n_out) {
                for (g, d) in self.grad_biases[l].iter_mut().zip(row) {
                    *g += *d;
                }
            }
            // ∂L/∂x (batch × in) = δ (batch × out) · W (out × in).
            self.delta_next.resize(batch * n_in, T::ZERO);
            matmul(
                batch,
                n_in,
                n_out,
                &mut self.delta_next,
                false,
                &self.delta,
                (n_out, 1),
                &self.weights[l],
                (n_in, 1),
            );
            std::mem::swap(&mut self.delta, &mut self.delta_next);
        }
        &self.delta
    }

    pub fn zero_grad(&mut self) {
        for g in self.grad_weights.iter_mut().chain(self.grad_biases.iter_mut()) {
            g.fill(T::ZERO);
        }
    }

    /// Parameters and their gradients, layer by layer (weights, then bias).
    pub fn params_and_grads(&mut self) -> Vec<(&mut [T], &[T])> {
        let mut out = Vec::new();
        for (((w, b), gw), gb) in
            self.weights.iter_mut().zip(self.biases.iter_mut()).zip(&self.grad_weights).zip(&self.grad_biases)
        {
            out.push((w.as_mut_slice(), gw.as_slice()));
            out.push((b.as_mut_slice(), gb.as_slice()));
        }
        out
    }

    /// Gradients, layer by layer (weights, then bias), to scale.
    pub fn grads_mut(&mut self) -> Vec<&mut [T]> {
        let mut out = Vec::new();
        for (gw, gb) in self.grad_weights.iter_mut().zip(self.grad_biases.iter_mut()) {
            out.push(gw.as_mut_slice());
            out.push(gb.as_mut_slice());
        }
        out
    }

    /// Named tensors (PyTorch's `Sequential` names: `{prefix}{2l}.weight`, `{prefix}{2l}.bias`).
    pub fn named_tensors(&self, prefix: &str) -> Vec<Tensor>
    where
        T: IntoTensor,
    {
        let mut out = Vec::new();
        for l in 0..self.num_layers() {
            out.push(T::tensor(
                format!("{prefix}{}.weight", 2 * l),
                vec![self.sizes[l + 1], self.sizes[l]],
                &self.weights[l],
            ));
            out.push(T::tensor(format!("{prefix}{}.bias", 2 * l), vec![self.sizes[l + 1]], &self.biases[l]));
        }
        out
    }

    /// Replaces the parameters from named tensors, checking every name and shape.
    pub fn load_tensors(&mut self, prefix: &str, tensors: &safetensors::SafeTensors) -> Result<(), String> {
        for l in 0..self.num_layers() {
            for (suffix, shape, target) in [
                ("weight", vec![self.sizes[l + 1], self.sizes[l]], &mut self.weights[l]),
                ("bias", vec![self.sizes[l + 1]], &mut self.biases[l]),
            ] {
                let name = format!("{prefix}{}.{suffix}", 2 * l);
                read_tensor(tensors, &name, &shape, target)?;
            }
        }
        Ok(())
    }
}

/// Element types a [`Tensor`] can hold.
pub trait IntoTensor: Real {
    fn tensor(name: String, shape: Vec<usize>, data: &[Self]) -> Tensor;
}

impl IntoTensor for f32 {
    fn tensor(name: String, shape: Vec<usize>, data: &[f32]) -> Tensor {
        Tensor::f32(name, shape, data)
    }
}

impl IntoTensor for f64 {
    fn tensor(name: String, shape: Vec<usize>, data: &[f64]) -> Tensor {
        Tensor::f64(name, shape, data)
    }
}

/// Reads tensor `name` into `target`, checking dtype and shape.
pub fn read_tensor<T: Real>(
    tensors: &safetensors::SafeTensors,
    name: &str,
    shape: &[usize],
    target: &mut [T],
) -> Result<(), String> {
    let t = tensors.tensor(name).map_err(|_| format!("tensor '{name}' is missing"))?;
    if t.shape() != shape {
        return Err(format!("tensor '{name}' has shape {:?}, expected {shape:?}", t.shape()));
    }
    if t.dtype() != T::DTYPE {
        return Err(format!("tensor '{name}' has dtype {:?}, expected {:?}", t.dtype(), T::DTYPE));
    }
    let size = std::mem::size_of::<T>();
    for (dst, chunk) in target.iter_mut().zip(t.data().chunks_exact(size)) {
        *dst = T::from_le_bytes(chunk);
    }
    Ok(())
}

/// A tensor's values.
#[derive(Debug, Clone, PartialEq)]
pub enum TensorData {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// A named tensor, as saved in safetensors files.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: TensorData,
}

impl Tensor {
    pub fn f32(name: impl Into<String>, shape: Vec<usize>, data: &[f32]) -> Self {
        Self { name: name.into(), shape, data: TensorData::F32(data.to_vec()) }
    }

    pub fn f64(name: impl Into<String>, shape: Vec<usize>, data: &[f64]) -> Self {
        Self { name: name.into(), shape, data: TensorData::F64(data.to_vec()) }
    }
}

/// Writes tensors (and string metadata) to a safetensors buffer.
pub fn write_tensors(
    tensors: &[Tensor],
    metadata: Option<std::collections::HashMap<String, String>>,
) -> Result<Vec<u8>, String> {
    let encoded: Vec<(safetensors::Dtype, Vec<u8>)> = tensors
        .iter()
        .map(|t| {
            let mut b = Vec::new();
            match &t.data {
                TensorData::F32(v) => {
                    v.iter().for_each(|x| Real::to_le_bytes(*x, &mut b));
                    (safetensors::Dtype::F32, b)
                }
                TensorData::F64(v) => {
                    v.iter().for_each(|x| Real::to_le_bytes(*x, &mut b));
                    (safetensors::Dtype::F64, b)
                }
            }
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .zip(&encoded)
        .map(|(t, (dtype, b))| {
            safetensors::tensor::TensorView::new(*dtype, t.shape.clone(), b)
                .map(|v| (t.name.clone(), v))
                .map_err(|e| format!("tensor '{}': {e}", t.name))
        })
        .collect::<Result<_, _>>()?;
    safetensors::serialize(views, metadata).map_err(|e| e.to_string())
}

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
    ) -> Result<(), String> {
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

/// The discriminator's gradient penalty `w · mean_b ‖∂D/∂x_b‖²` for an MLP with LeakyReLU (or
/// identity) hidden layers and a single identity output, at the rows of the last forward
/// pass. For piecewise-linear activations the input gradient is a product of the weights
/// with the (locally constant) activation masks, `g = ((m_L ⊙ w_out) W_L ⊙ … ⊙ m_1) W_1`, so its
/// parameter gradient follows by first-order backpropagation through that expression; it is
/// added to the network's gradients. Returns the penalty.
pub fn gradient_penalty<T: Real>(net: &mut Mlp<T>, weight: f64) -> f64 {
    assert_eq!(net.output_dim(), 1, "the gradient penalty is for a scalar output");
    assert!(
        matches!(net.hidden, Activation::LeakyRelu | Activation::Identity)
            && net.output == Activation::Identity,
        "the exact input gradient needs piecewise-linear activations"
    );
    let batch = net.batch;
    let layers = net.num_layers();
    let hidden = layers - 1;
    // Masks m_l = f'(z_l) of the hidden layers (detached: piecewise constant in x).
    let slope = T::from_f64(LEAKY_SLOPE);
    let mask = |z: T| if z > T::ZERO || net.hidden == Activation::Identity { T::ONE } else { slope };
    // u_l = m_l ⊙ v_l, with v_hidden = w_out broadcast, v_{l−1} = u_l W_l.
    let mut us: Vec<Vec<T>> = vec![Vec::new(); hidden];
    let w_out = &net.weights[layers - 1];
    let mut v: Vec<T> = (0..batch).flat_map(|_| w_out.iter().copied()).collect();
    for l in (0..hidden).rev() {
        let width = net.sizes[l + 1];
        let u: Vec<T> = v.iter().zip(&net.pre[l]).map(|(v, z)| *v * mask(*z)).collect();
        let n_in = net.sizes[l];
        let mut next = vec![T::ZERO; batch * n_in];
        matmul(batch, n_in, width, &mut next, false, &u, (width, 1), &net.weights[l], (n_in, 1));
        us[l] = u;
        v = next;
    }
    // v is now g = ∂D/∂x (batch × in).
    let c = weight / batch.max(1) as f64;
    let penalty = c * v.iter().map(|g| g.to_f64() * g.to_f64()).sum::<f64>();
    // Backward: δ_0 = 2c g; for each hidden layer l: ∂W_l += u_lᵀ δ, ∂u_l = δ W_lᵀ, δ ← ∂u_l ⊙ m_l.
    let two_c = T::from_f64(2.0 * c);
    let mut delta: Vec<T> = v.iter().map(|g| *g * two_c).collect();
    for (l, u) in us.iter().enumerate() {
        let (n_in, width) = (net.sizes[l], net.sizes[l + 1]);
        matmul(width, n_in, batch, &mut net.grad_weights[l], true, u, (1, width), &delta, (n_in, 1));
        let mut du = vec![T::ZERO; batch * width];
        matmul(batch, width, n_in, &mut du, false, &delta, (n_in, 1), &net.weights[l], (1, n_in));
        for (d, z) in du.iter_mut().zip(&net.pre[l]) {
            *d = *d * mask(*z);
        }
        delta = du;
    }
    // v_hidden = w_out for every row: ∂w_out = Σ_b δ_b.
    let g_out = &mut net.grad_weights[layers - 1];
    for row in delta.chunks_exact(g_out.len()) {
        for (g, d) in g_out.iter_mut().zip(row) {
            *g += *d;
        }
    }
    penalty
}
