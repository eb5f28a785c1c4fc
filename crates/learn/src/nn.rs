//! A small MLP engine: Linear layers with fused bias and activation (ELU, LeakyReLU,
//! identity), backward by strided GEMM calls on the `gemm` crate, Adam, gradient-norm
//! clipping, safetensors save/load, and the AMP discriminator's gradient penalty through the
//! exact input-gradient expression. Generic over `f32` (training) and `f64` (gradient checks).
//!
//! Layout: row-major batches (`batch × features`); weights as PyTorch stores them
//! (`out × in`, row-major), so `y = x Wᵀ + b`.

use crate::blas::{Op, Precision, gemm_with};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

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
pub fn check_hidden(field: &str, hidden: &[usize]) -> Result<(), String> {
    if hidden.is_empty() {
        return Err(format!(
            "{field} = []: at least one hidden layer (the paper's actor and critic are [512, 256, 128])"
        ));
    }
    if let Some(i) = hidden.iter().position(|&h| h == 0) {
        return Err(format!("{field}[{i}] = 0: every hidden layer needs at least 1 unit"));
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
    for (i, (dst, chunk)) in target.iter_mut().zip(t.data().chunks_exact(size)).enumerate() {
        *dst = T::from_le_bytes(chunk);
        if !dst.to_f64().is_finite() {
            return Err(format!("tensor '{name}' holds a non-finite value ({:?}) at index {i}", *dst));
        }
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

/// The metadata key of a file's content checksum.
pub const CHECKSUM_KEY: &str = "content_fnv1a64";

/// FNV-1a (64 bit) over every tensor's name and bytes, in name order: detects a file damaged
/// after it was written (not tampering).
fn content_checksum<'a>(named: impl Iterator<Item = (&'a str, &'a [u8])>) -> String {
    let mut h = util::Fnv1a64::default();
    for (name, bytes) in named {
        h.update(name.as_bytes());
        h.update(bytes);
    }
    h.hex()
}

/// The metadata key of the whole file's checksum: every other metadata entry (the config, the
/// counters, the content checksum, which covers every tensor) in key order.
pub const FILE_CHECKSUM_KEY: &str = "file_fnv1a64";

fn file_checksum(metadata: &std::collections::HashMap<String, String>) -> String {
    let mut entries: Vec<(&String, &String)> =
        metadata.iter().filter(|(k, _)| *k != FILE_CHECKSUM_KEY).collect();
    entries.sort();
    let mut h = util::Fnv1a64::default();
    for (k, v) in entries {
        h.update(k.as_bytes());
        h.update(&[0]);
        h.update(v.as_bytes());
        h.update(&[0]);
    }
    h.hex()
}

/// How much of a file its checksums cover.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrity {
    /// Header and tensors (files written from the header checksum on).
    Whole,
    /// The tensors only: the header (config, normaliser sizes, counters) is not checked.
    TensorsOnly,
    /// Nothing (files written before checksums existed).
    Unchecked,
}

impl Integrity {
    /// A warning for a file whose header is not covered, naming it; `None` for a whole one.
    pub fn warning(&self, path: &std::path::Path) -> Option<String> {
        let what = match self {
            Integrity::Whole => return None,
            Integrity::TensorsOnly => "its checksum covers the tensors, not the header",
            Integrity::Unchecked => "it has no checksum",
        };
        Some(format!(
            "warning: {}: written by an older imfloco, {what}: its config and counters are used unchecked",
            path.display()
        ))
    }
}

/// Checks a loaded file against the checksums it was written with: the whole file's (header
/// included) where it has one, the tensors' in any case where present.
pub fn verify_checksum(
    st: &safetensors::SafeTensors,
    metadata: &std::collections::HashMap<String, String>,
) -> Result<Integrity, String> {
    if let Some(want) = metadata.get(FILE_CHECKSUM_KEY) {
        let got = file_checksum(metadata);
        if &got != want {
            return Err(format!(
                "header checksum {got} does not match the {want} it was written with: its config or counters were changed"
            ));
        }
    }
    let Some(want) = metadata.get(CHECKSUM_KEY) else { return Ok(Integrity::Unchecked) };
    let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
    names.sort();
    let views: Vec<(String, safetensors::tensor::TensorView)> =
        names.into_iter().filter_map(|n| st.tensor(&n).ok().map(|t| (n, t))).collect();
    let got = content_checksum(views.iter().map(|(n, t)| (n.as_str(), t.data())));
    if &got != want {
        return Err(format!(
            "content checksum {got} does not match the {want} it was written with: the file is damaged"
        ));
    }
    Ok(if metadata.contains_key(FILE_CHECKSUM_KEY) { Integrity::Whole } else { Integrity::TensorsOnly })
}

/// Writes tensors (and string metadata) to a safetensors buffer; with metadata, a content
/// checksum is added to it.
pub fn write_tensors(
    tensors: &[Tensor],
    metadata: Option<std::collections::HashMap<String, String>>,
) -> Result<Vec<u8>, String> {
    for t in tensors {
        let bad = match &t.data {
            TensorData::F32(v) => v.iter().position(|x| !x.is_finite()),
            TensorData::F64(v) => v.iter().position(|x| !x.is_finite()),
        };
        if let Some(i) = bad {
            return Err(format!(
                "tensor '{}' holds a non-finite value at index {i} (training diverged); not written",
                t.name
            ));
        }
    }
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
    let mut metadata = metadata;
    if let Some(m) = metadata.as_mut() {
        let mut named: Vec<(&str, &[u8])> =
            tensors.iter().zip(&encoded).map(|(t, (_, b))| (t.name.as_str(), b.as_slice())).collect();
        named.sort_by(|a, b| a.0.cmp(b.0));
        m.insert(CHECKSUM_KEY.into(), content_checksum(named.into_iter()));
        let whole = file_checksum(m);
        m.insert(FILE_CHECKSUM_KEY.into(), whole);
    }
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

/// `out = v ⊙ mask(a)` elementwise, over the rayon pool.
fn mask_product<T: Real>(out: &mut Vec<T>, a: &[T], v: &[T], mask: impl Fn(T) -> T + Sync) {
    out.resize(a.len(), T::ZERO);
    out.par_chunks_mut(4096).zip(a.par_chunks(4096)).zip(v.par_chunks(4096)).for_each(|((o, a), v)| {
        with_simd(
            #[inline(always)]
            || {
                for ((o, a), v) in o.iter_mut().zip(a).zip(v) {
                    *o = *v * mask(*a);
                }
            },
        )
    });
}

/// `out ⊙= mask(a)` elementwise, over the rayon pool.
fn mask_in_place<T: Real>(out: &mut [T], a: &[T], mask: impl Fn(T) -> T + Sync) {
    out.par_chunks_mut(4096).zip(a.par_chunks(4096)).for_each(|(o, a)| {
        with_simd(
            #[inline(always)]
            || {
                for (o, a) in o.iter_mut().zip(a) {
                    *o = *o * mask(*a);
                }
            },
        )
    });
}

/// The discriminator's gradient penalty `w · mean_b ‖∂D/∂x_b‖²` over the first `rows` rows of
/// the last forward pass, its parameter gradient added to the network's (see
/// [`backward_with_gradient_penalty`], which this is with ∂L/∂D = 0). Returns the penalty.
pub fn gradient_penalty<T: Real>(net: &mut Mlp<T>, weight: f64, rows: usize) -> f64 {
    let zeros = vec![T::ZERO; net.batch];
    backward_with_gradient_penalty(net, &zeros, weight, rows)
}

/// The backward pass of a loss `L(D)` on the last forward pass (`dl_dd` = ∂L/∂D per row) plus
/// the gradient penalty `w · mean_b ‖∂D/∂x_b‖²` over its first `rows` rows, for an MLP with
/// LeakyReLU (or identity) hidden layers and one identity output — eq. 13's discriminator
/// loss. Adds both parameter gradients to the network's and returns the penalty.
///
/// For piecewise-linear activations the input gradient is a product of the weights with the
/// (locally constant) activation masks, `g = ((m_L ⊙ w_out) W_L ⊙ … ⊙ m_1) W_1`, so the
/// penalty's parameter gradient follows by first-order backpropagation through that
/// expression (what `torch.autograd.grad(create_graph=True)` then `backward()` computes,
/// without the gradient with respect to the input). The chain `u_l = ∂D/∂z_l` is the same for
/// both terms — the loss's backward pass is `δ_l = (∂L/∂D) u_l` — so it is formed once over all
/// rows, and each layer's two weight gradients are one product: `∂W_l = u_lᵀ ((∂L/∂D) ⊙ a_l +
/// ρ_l)`, with `ρ_l` the penalty's gradient with respect to `v_l = ∂D/∂a_l` (zero outside the
/// penalised rows). Against a backward pass and a separate penalty this saves the penalty's
/// own chain and its top-layer product: for the paper's 102-1024-512-1 discriminator on 4096 +
/// 4096 pairs, 15.5 G multiply-adds per step where there were 20.2 G.
pub fn backward_with_gradient_penalty<T: Real>(
    net: &mut Mlp<T>,
    dl_dd: &[T],
    weight: f64,
    rows: usize,
) -> f64 {
    assert_eq!(net.output_dim(), 1, "the gradient penalty is for a scalar output");
    assert!(
        matches!(net.hidden, Activation::LeakyRelu | Activation::Identity)
            && net.output == Activation::Identity,
        "the exact input gradient needs piecewise-linear activations"
    );
    let n = net.batch;
    assert_eq!(dl_dd.len(), n, "∂L/∂D: one value per row of the last forward pass");
    assert!(rows <= n, "gradient penalty over {rows} rows of a batch of {n}");
    let c = if rows == 0 { 0.0 } else { weight / rows as f64 };
    let layers = net.num_layers();
    let hidden = layers - 1;
    if hidden == 0 {
        // D(x) = w·x + b: ∂D/∂x = w for every row.
        net.backward_params(dl_dd);
        if rows == 0 {
            return 0.0;
        }
        let w = &net.weights[0];
        let penalty = weight * w.iter().map(|v| v.to_f64() * v.to_f64()).sum::<f64>();
        let scale = T::from_f64(2.0 * weight);
        let g = &mut net.grad_weights[0];
        g.iter_mut().zip(w.iter()).for_each(|(g, w)| *g += scale * *w);
        return penalty;
    }
    let sizes = net.sizes.clone();
    let p = net.precision;
    // Buffers: us[0..hidden] (u_l over all rows), the top layer's mask, v (then ρ), du, r.
    let mut bufs = std::mem::take(&mut net.gp);
    bufs.resize(hidden + 4, Vec::new());
    let (us, rest) = bufs.split_at_mut(hidden);
    let [top_mask, v, du, r] = rest else { unreachable!("four buffers") };
    // Masks m_l = f'(z_l) of the hidden layers (detached: piecewise constant in x), read off
    // the activations (sign of a = sign of z).
    let slope = T::from_f64(if net.hidden == Activation::Identity { 1.0 } else { LEAKY_SLOPE });
    let mask = move |a: T| if a > T::ZERO { T::ONE } else { slope };
    let top = hidden - 1;
    let w_out = &net.weights[layers - 1];
    // The chain, top down: u_top = m_top ⊙ w_out (broadcast), u_l = m_l ⊙ v_l, v_{l−1} = u_l W_l
    // over all rows, and at the bottom g = u_0 W_0 over the penalised rows only.
    for l in (0..hidden).rev() {
        let width = sizes[l + 1];
        let act = &net.inputs[l + 1][..n * width];
        let u = &mut us[l];
        u.resize(n * width, T::ZERO);
        if l == top {
            top_mask.resize(n * width, T::ZERO);
            let block = width * ROW_BLOCK;
            u.par_chunks_mut(block).zip(top_mask.par_chunks_mut(block)).zip(act.par_chunks(block)).for_each(
                |((u, m), a)| {
                    with_simd(
                        #[inline(always)]
                        || {
                            for ((u_row, m_row), a_row) in u
                                .chunks_exact_mut(width)
                                .zip(m.chunks_exact_mut(width))
                                .zip(a.chunks_exact(width))
                            {
                                for (((u, m), a), w) in
                                    u_row.iter_mut().zip(m_row.iter_mut()).zip(a_row).zip(w_out)
                                {
                                    *m = mask(*a);
                                    *u = *w * *m;
                                }
                            }
                        },
                    )
                },
            );
        } else {
            mask_product(u, act, v, mask);
        }
        let (n_in, m_rows) = (sizes[l], if l == 0 { rows } else { n });
        v.resize(m_rows * n_in, T::ZERO);
        gemm_with(p, m_rows, n_in, width, Op::n(u, width), Op::n(&net.weights[l], n_in), v, false);
    }
    // v is now g = ∂D/∂x over the penalised rows, and ρ_0 = 2c g.
    let penalty = c * v.iter().map(|g| g.to_f64() * g.to_f64()).sum::<f64>();
    let two_c = T::from_f64(2.0 * c);
    v.iter_mut().for_each(|g| *g = *g * two_c);
    let e_sum = dl_dd.iter().fold(T::ZERO, |acc, e| acc + *e);
    // Bottom up: r_l = (∂L/∂D) ⊙ a_l + ρ_l; ∂W_l += u_lᵀ r_l; ∂b_l += (∂L/∂D)ᵀ u_l;
    // ρ_{l+1} = (ρ_l W_lᵀ) ⊙ m_l over the penalised rows.
    for l in 0..top {
        let (n_in, width) = (sizes[l], sizes[l + 1]);
        scaled_rows_plus(r, dl_dd, &net.inputs[l][..n * n_in], v, n_in);
        let u = &us[l];
        gemm_with(p, width, n_in, n, Op::t(u, width), Op::n(r, n_in), &mut net.grad_weights[l], true);
        gemm_with(p, 1, width, n, Op::n(dl_dd, n), Op::n(u, width), &mut net.grad_biases[l], true);
        du.resize(rows * width, T::ZERO);
        gemm_with(p, rows, width, n_in, Op::n(v, n_in), Op::t(&net.weights[l], n_in), du, false);
        mask_in_place(du, &net.inputs[l + 1][..rows * width], mask);
        std::mem::swap(v, du);
    }
    // The top hidden layer, where u = m ⊙ w_out: with M = m_topᵀ r (width × in),
    // ∂W_top += diag(w_out) M; ∂w_out_j += Σ_i W_top[j, i] M[j, i] + b_top_j Σ_rows (∂L/∂D) m_j
    // (the loss's part Σ (∂L/∂D) a_j, as a_j = m_j z_j); ∂b_top += w_out ⊙ Σ_rows (∂L/∂D) m;
    // ∂b_out += Σ ∂L/∂D.
    let (n_in, width) = (sizes[top], sizes[top + 1]);
    scaled_rows_plus(r, dl_dd, &net.inputs[top][..n * n_in], v, n_in);
    du.resize(width * n_in, T::ZERO);
    gemm_with(p, width, n_in, n, Op::t(top_mask, width), Op::n(r, n_in), du, false);
    let mut em = vec![T::ZERO; width];
    gemm_with(p, 1, width, n, Op::n(dl_dd, n), Op::n(top_mask, width), &mut em, false);
    let (below, above) = net.grad_weights.split_at_mut(layers - 1);
    let (g_top, g_out) = (&mut below[top], &mut above[0]);
    let (w_top, b_top) = (&net.weights[top], &net.biases[top]);
    for (j, ((m_row, g_row), w_row)) in
        du.chunks_exact(n_in).zip(g_top.chunks_exact_mut(n_in)).zip(w_top.chunks_exact(n_in)).enumerate()
    {
        let mut dot = T::ZERO;
        for ((m, g), w) in m_row.iter().zip(g_row.iter_mut()).zip(w_row) {
            *g += w_out[j] * *m;
            dot += *w * *m;
        }
        g_out[j] += dot + b_top[j] * em[j];
        net.grad_biases[top][j] += w_out[j] * em[j];
    }
    net.grad_biases[layers - 1][0] += e_sum;
    net.gp = bufs;
    penalty
}

/// `r = e ⊙ a + ρ` row by row (`e` one value per row of `a`; `ρ` covers the first rows only),
/// over the rayon pool.
fn scaled_rows_plus<T: Real>(r: &mut Vec<T>, e: &[T], a: &[T], rho: &[T], width: usize) {
    r.resize(a.len(), T::ZERO);
    let block = width * ROW_BLOCK;
    r.par_chunks_mut(block).zip(a.par_chunks(block)).enumerate().for_each(|(b, (r, a))| {
        let first = b * ROW_BLOCK;
        with_simd(
            #[inline(always)]
            || {
                for (i, (r_row, a_row)) in r.chunks_exact_mut(width).zip(a.chunks_exact(width)).enumerate() {
                    let (row, e) = (first + i, e[first + i]);
                    match rho.get(row * width..(row + 1) * width) {
                        Some(rho_row) => {
                            for ((r, a), q) in r_row.iter_mut().zip(a_row).zip(rho_row) {
                                *r = e * *a + *q;
                            }
                        }
                        None => {
                            for (r, a) in r_row.iter_mut().zip(a_row) {
                                *r = e * *a;
                            }
                        }
                    }
                }
            },
        )
    });
}
