//! The AMP discriminator's gradient penalty (eq. 13) through the exact input-gradient
//! expression of a piecewise-linear MLP, fused with the loss's backward pass.

use super::{Activation, LEAKY_SLOPE, Mlp, ROW_BLOCK, Real, with_simd};
use crate::blas::{Op, gemm_with};
use rayon::prelude::*;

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
        return linear_backward_with_penalty(net, dl_dd, weight, rows);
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
            top_chain(u, top_mask, act, w_out, width, mask);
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
    let n_in = sizes[top];
    scaled_rows_plus(r, dl_dd, &net.inputs[top][..n * n_in], v, n_in);
    top_layer_gradients(net, dl_dd, top_mask, r, du);
    net.grad_biases[layers - 1][0] += e_sum;
    net.gp = bufs;
    penalty
}

/// The linear discriminator D(x) = w·x + b: ∂D/∂x = w for every row, so the penalty is
/// `weight · ‖w‖²` (with any penalised row) and its gradient `2 weight w`.
fn linear_backward_with_penalty<T: Real>(net: &mut Mlp<T>, dl_dd: &[T], weight: f64, rows: usize) -> f64 {
    net.backward_params(dl_dd);
    if rows == 0 {
        return 0.0;
    }
    let w = &net.weights[0];
    let penalty = weight * w.iter().map(|v| v.to_f64() * v.to_f64()).sum::<f64>();
    let scale = T::from_f64(2.0 * weight);
    let g = &mut net.grad_weights[0];
    g.iter_mut().zip(w.iter()).for_each(|(g, w)| *g += scale * *w);
    penalty
}

/// The chain's top: `m = mask(a)` of the top hidden layer and `u = m ⊙ w_out` (broadcast over
/// rows), `width` wide, over the rayon pool.
fn top_chain<T: Real>(
    u: &mut [T],
    top_mask: &mut [T],
    act: &[T],
    w_out: &[T],
    width: usize,
    mask: impl Fn(T) -> T + Sync,
) {
    let block = width * ROW_BLOCK;
    u.par_chunks_mut(block).zip(top_mask.par_chunks_mut(block)).zip(act.par_chunks(block)).for_each(
        |((u, m), a)| {
            with_simd(
                #[inline(always)]
                || {
                    for ((u_row, m_row), a_row) in
                        u.chunks_exact_mut(width).zip(m.chunks_exact_mut(width)).zip(a.chunks_exact(width))
                    {
                        for (((u, m), a), w) in u_row.iter_mut().zip(m_row.iter_mut()).zip(a_row).zip(w_out) {
                            *m = mask(*a);
                            *u = *w * *m;
                        }
                    }
                },
            )
        },
    );
}

/// The top hidden layer's and the output's parameter gradients, where `u = m ⊙ w_out`: with
/// `M = m_topᵀ r` (width × in), ∂W_top += diag(w_out) M; ∂w_out_j += Σ_i W_top[j, i] M[j, i] +
/// b_top_j Σ_rows (∂L/∂D) m_j; ∂b_top += w_out ⊙ Σ_rows (∂L/∂D) m. `du` is scratch.
fn top_layer_gradients<T: Real>(net: &mut Mlp<T>, dl_dd: &[T], top_mask: &[T], r: &[T], du: &mut Vec<T>) {
    let layers = net.num_layers();
    let top = layers - 2;
    let (n, n_in, width, p) = (net.batch, net.sizes[top], net.sizes[top + 1], net.precision);
    du.resize(width * n_in, T::ZERO);
    gemm_with(p, width, n_in, n, Op::t(top_mask, width), Op::n(r, n_in), du, false);
    let mut em = vec![T::ZERO; width];
    gemm_with(p, 1, width, n, Op::n(dl_dd, n), Op::n(top_mask, width), &mut em, false);
    let (below, above) = net.grad_weights.split_at_mut(layers - 1);
    let (g_top, g_out) = (&mut below[top], &mut above[0]);
    let (w_top, b_top, w_out) = (&net.weights[top], &net.biases[top], &net.weights[layers - 1]);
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
