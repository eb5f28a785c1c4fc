//! A small MLP engine: Linear layers with fused bias and activation (ELU, LeakyReLU,
//! identity), backward by strided GEMM calls on the `gemm` crate; in files of their own Adam
//! and gradient-norm clipping (`optim`), safetensors save/load with checksums (`tensors`),
//! and the AMP discriminator's gradient penalty through the exact input-gradient expression
//! (`penalty`). Generic over `f32` (training) and `f64` (gradient checks).
//!
//! Layout: row-major batches (`batch × features`); weights as PyTorch stores them
//! (`out × in`, row-major), so `y = x Wᵀ + b`.

use crate::blas::{Op, Precision, gemm_with};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

mod optim;
mod penalty;
mod tensors;

pub use optim::{Adam, clip_grad_norm, grad_norm};
pub use penalty::{backward_with_gradient_penalty, gradient_penalty};
pub use tensors::*;

/// The floating-point types the engine runs on.
pub trait Real:
    crate::blas::Scalar
    + Copy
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
    #[inline(always)]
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
    #[inline(always)]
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

/// `eˣ` for `f32` without branches or libm: `2ⁿ · p(r)` with `x = n ln 2 + r`, `|r| ≤ ln2/2`
/// (`n` rounded to even, which is one vector instruction),
/// `p` a degree-6 polynomial; inputs are clamped to [−87.3, 88.7].
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let x = x.clamp(-87.3, 88.7);
    let n = (x * std::f32::consts::LOG2_E).round_ties_even();
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5 + r * (0.166_666_67 + r * (0.041_666_668 + r * (0.008_333_334 + r * 0.001_388_889)))));
    // SAFETY: n is an integer in [−126, 128] after the clamp, so the conversion is exact; the
    // unchecked form vectorises where `as` (saturating) does not.
    let n: i32 = unsafe { n.to_int_unchecked() };
    f32::from_bits(((n + 127) as u32) << 23) * p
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
    /// Derivative `f'(z)` from the output `a = f(z)` alone: ELU's is 1 where a > 0 and
    /// `eᶻ = a + 1` elsewhere, LeakyReLU's 1 or the slope by the sign of `a`.
    fn df<T: Real>(a: T) -> T;
}

struct Elu;
struct Leaky;
struct Ident;

impl Act for Elu {
    #[inline(always)]
    fn f<T: Real>(z: T) -> T {
        // Both sides computed, then selected: vectorises.
        let neg = if z < T::ZERO { z } else { T::ZERO };
        let e = neg.exp() - T::ONE;
        if z > T::ZERO { z } else { e }
    }
    #[inline(always)]
    fn df<T: Real>(a: T) -> T {
        if a > T::ZERO { T::ONE } else { a + T::ONE }
    }
}

impl Act for Leaky {
    #[inline(always)]
    fn f<T: Real>(z: T) -> T {
        if z > T::ZERO { z } else { z * T::from_f64(LEAKY_SLOPE) }
    }
    #[inline(always)]
    fn df<T: Real>(a: T) -> T {
        if a > T::ZERO { T::ONE } else { T::from_f64(LEAKY_SLOPE) }
    }
}

impl Act for Ident {
    #[inline(always)]
    fn f<T: Real>(z: T) -> T {
        z
    }
    #[inline(always)]
    fn df<T: Real>(_: T) -> T {
        T::ONE
    }
}

/// Rows per block of the elementwise passes: blocks are split over the rayon pool, and the
/// bias gradient is summed block by block in a fixed order, so results do not depend on the
/// number of threads.
const ROW_BLOCK: usize = 64;

/// Elements below which elementwise passes stay on one thread.
const PAR_MIN: usize = 1 << 15;

/// Runs `f` compiled for AVX-512 or AVX2 + FMA where the CPU has them: the elementwise
/// kernels are inlined into these, so one binary uses the widest vectors the machine has.
#[inline(always)]
pub(crate) fn with_simd<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512dq") {
            // SAFETY: the CPU has the features the function is compiled for.
            return unsafe { simd_avx512(f) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            return unsafe { simd_avx2(f) };
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx512bw,avx2,fma,bmi2")]
unsafe fn simd_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi2")]
unsafe fn simd_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// `a ← f(a + b)` row by row: `a` holds `x Wᵀ` on entry (one pass, in place).
fn bias_act<T: Real, A: Act>(a: &mut [T], b: &[T]) {
    let width = b.len();
    let block = |a: &mut [T]| {
        with_simd(
            #[inline(always)]
            || {
                for row in a.chunks_exact_mut(width) {
                    for (a, b) in row.iter_mut().zip(b) {
                        *a = A::f(*a + *b);
                    }
                }
            },
        )
    };
    if a.len() >= PAR_MIN {
        a.par_chunks_mut(width * ROW_BLOCK).for_each(block);
    } else {
        block(a);
    }
}

/// `δ ⊙= f'(a)` and `∂b += Σ_rows δ`, in one pass over δ. The derivative is read off the
/// activation's output alone (see [`Act::df`]).
fn act_grad_bias<T: Real, A: Act>(delta: &mut [T], a: &[T], grad_bias: &mut [T]) {
    let width = grad_bias.len();
    let block = |(d, a): (&mut [T], &[T])| -> Vec<T> {
        let mut sum = vec![T::ZERO; width];
        with_simd(
            #[inline(always)]
            || {
                for (d, a) in d.chunks_exact_mut(width).zip(a.chunks_exact(width)) {
                    for ((d, a), s) in d.iter_mut().zip(a).zip(sum.iter_mut()) {
                        *d = *d * A::df(*a);
                        *s += *d;
                    }
                }
            },
        );
        sum
    };
    let sums: Vec<Vec<T>> = if delta.len() >= PAR_MIN {
        delta.par_chunks_mut(width * ROW_BLOCK).zip(a.par_chunks(width * ROW_BLOCK)).map(block).collect()
    } else {
        delta.chunks_mut(width * ROW_BLOCK).zip(a.chunks(width * ROW_BLOCK)).map(block).collect()
    };
    for sum in &sums {
        for (g, s) in grad_bias.iter_mut().zip(sum) {
            *g += *s;
        }
    }
}

fn dispatch_bias_act<T: Real>(act: Activation, a: &mut [T], b: &[T]) {
    match act {
        Activation::Elu => bias_act::<T, Elu>(a, b),
        Activation::LeakyRelu => bias_act::<T, Leaky>(a, b),
        Activation::Identity => bias_act::<T, Ident>(a, b),
    }
}

fn dispatch_act_grad_bias<T: Real>(act: Activation, delta: &mut [T], a: &[T], grad_bias: &mut [T]) {
    match act {
        Activation::Elu => act_grad_bias::<T, Elu>(delta, a, grad_bias),
        Activation::LeakyRelu => act_grad_bias::<T, Leaky>(delta, a, grad_bias),
        Activation::Identity => act_grad_bias::<T, Ident>(delta, a, grad_bias),
    }
}

/// Hidden layer sizes of a config field: at least one layer, every one at least 1 wide (the
/// paper's networks are 512-256-128 and 1024-512; a network without hidden layers is linear).
pub fn check_hidden(field: &str, hidden: &[usize]) -> Result<(), crate::ConfigError> {
    if hidden.is_empty() {
        return Err(crate::ConfigError::Invalid(format!(
            "{field} = []: at least one hidden layer (the paper's actor and critic are [512, 256, 128])"
        )));
    }
    if let Some(i) = hidden.iter().position(|&h| h == 0) {
        return Err(crate::ConfigError::Invalid(format!(
            "{field}[{i}] = 0: every hidden layer needs at least 1 unit"
        )));
    }
    Ok(())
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
    /// `inputs[l]`: the input of layer `l`, i.e. the activation of layer `l − 1` (the last:
    /// the network's output). Pre-activations are not kept: every derivative the engine needs
    /// is a function of the activation.
    inputs: Vec<Vec<T>>,
    delta: Vec<T>,
    delta_next: Vec<T>,
    /// Buffers of [`backward_with_gradient_penalty`], kept between calls.
    gp: Vec<Vec<T>>,
    /// The number format of every product of this network (f32 unless set).
    pub precision: Precision,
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
            delta: Vec::new(),
            delta_next: Vec::new(),
            gp: Vec::new(),
            precision: Precision::F32,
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
            let (before, after) = self.inputs.split_at_mut(l + 1);
            let out = &mut after[0];
            out.resize(batch * n_out, T::ZERO);
            // a = f(x Wᵀ + b): x is batch × in, W is out × in (used transposed).
            let (x, w) = (Op::n(&before[l], n_in), Op::t(&self.weights[l], n_in));
            gemm_with(self.precision, batch, n_out, n_in, x, w, out, false);
            dispatch_bias_act(act, out, &self.biases[l]);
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
        self.backprop(dy, true);
        &self.delta
    }

    /// [`Self::backward`] without ∂L/∂x (one GEMM fewer, for training, where the input is data).
    pub fn backward_params(&mut self, dy: &[T]) {
        self.backprop(dy, false);
    }

    fn backprop(&mut self, dy: &[T], input_grad: bool) {
        let batch = self.batch;
        assert_eq!(dy.len(), batch * self.output_dim());
        self.delta.clear();
        self.delta.extend_from_slice(dy);
        for l in (0..self.num_layers()).rev() {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let act = self.activation(l);
            dispatch_act_grad_bias(act, &mut self.delta, &self.inputs[l + 1], &mut self.grad_biases[l]);
            // ∂L/∂W (out × in) += δᵀ (out × batch) · x (batch × in).
            let (delta, input) = (&self.delta, &self.inputs[l]);
            gemm_with(
                self.precision,
                n_out,
                n_in,
                batch,
                Op::t(delta, n_out),
                Op::n(input, n_in),
                &mut self.grad_weights[l],
                true,
            );
            if l == 0 && !input_grad {
                break;
            }
            // ∂L/∂x (batch × in) = δ (batch × out) · W (out × in).
            self.delta_next.resize(batch * n_in, T::ZERO);
            gemm_with(
                self.precision,
                batch,
                n_in,
                n_out,
                Op::n(delta, n_out),
                Op::n(&self.weights[l], n_in),
                &mut self.delta_next,
                false,
            );
            std::mem::swap(&mut self.delta, &mut self.delta_next);
        }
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
    pub fn load_tensors(
        &mut self,
        prefix: &str,
        tensors: &safetensors::SafeTensors,
    ) -> Result<(), TensorError> {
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
