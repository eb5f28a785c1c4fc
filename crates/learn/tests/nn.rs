//! Every engine gradient against central finite differences, in f64.
#![allow(clippy::needless_range_loop)] // finite differences walk parameters by index

use learn::nn::{
    Activation, Adam, Mlp, TensorError, backward_with_gradient_penalty, clip_grad_norm, fast_exp,
    gradient_penalty, read_tensor, write_tensors,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// L = Σ c ⊙ net(x) for fixed random c.
fn loss(net: &mut Mlp<f64>, x: &[f64], batch: usize, c: &[f64]) -> f64 {
    net.forward(x, batch).iter().zip(c).map(|(y, c)| y * c).sum()
}

fn check_gradients(hidden: Activation, output: Activation) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let sizes = [5, 7, 6, 3];
    let batch = 4;
    let mut net = Mlp::<f64>::new(&sizes, hidden, output, &mut rng);
    let x: Vec<f64> = (0..batch * 5).map(|_| rng.gen_range(-1.5..1.5)).collect();
    let c: Vec<f64> = (0..batch * 3).map(|_| rng.gen_range(-1.0..1.0)).collect();
    net.zero_grad();
    loss(&mut net, &x, batch, &c);
    let dx = net.backward(&c).to_vec();
    let eps = 1e-6;
    let rel = |a: f64, b: f64| (a - b).abs() / (a.abs() + b.abs()).max(1e-6);
    for l in 0..net.num_layers() {
        for k in 0..net.weights[l].len() {
            let w0 = net.weights[l][k];
            net.weights[l][k] = w0 + eps;
            let up = loss(&mut net, &x, batch, &c);
            net.weights[l][k] = w0 - eps;
            let down = loss(&mut net, &x, batch, &c);
            net.weights[l][k] = w0;
            let fd = (up - down) / (2.0 * eps);
            assert!(
                rel(fd, net.grad_weights[l][k]) < 1e-6,
                "{hidden:?}/{output:?} W{l}[{k}]: {fd} vs {}",
                net.grad_weights[l][k]
            );
        }
        for k in 0..net.biases[l].len() {
            let b0 = net.biases[l][k];
            net.biases[l][k] = b0 + eps;
            let up = loss(&mut net, &x, batch, &c);
            net.biases[l][k] = b0 - eps;
            let down = loss(&mut net, &x, batch, &c);
            net.biases[l][k] = b0;
            let fd = (up - down) / (2.0 * eps);
            assert!(rel(fd, net.grad_biases[l][k]) < 1e-6, "b{l}[{k}]: {fd} vs {}", net.grad_biases[l][k]);
        }
    }
    let mut xp = x.clone();
    for k in 0..x.len() {
        xp[k] = x[k] + eps;
        let up = loss(&mut net, &xp, batch, &c);
        xp[k] = x[k] - eps;
        let down = loss(&mut net, &xp, batch, &c);
        xp[k] = x[k];
        assert!(rel((up - down) / (2.0 * eps), dx[k]) < 1e-6, "dx[{k}]");
    }
}

#[test]
fn elu_network_gradients_match_finite_differences() {
    check_gradients(Activation::Elu, Activation::Identity);
}

#[test]
fn leaky_relu_network_gradients_match_finite_differences() {
    check_gradients(Activation::LeakyRelu, Activation::Identity);
}

#[test]
fn elu_output_and_identity_hidden_gradients_match_finite_differences() {
    check_gradients(Activation::Identity, Activation::Elu);
}

/// The penalty against its definition (w · mean ‖∂D/∂x‖², ∂D/∂x by backprop of D itself) and
/// its parameter gradient against central finite differences, over the first `rows` rows of
/// a forward pass of `batch` rows.
fn check_gradient_penalty(sizes: &[usize], batch: usize, rows: usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let w = 10.0;
    let n_in = sizes[0];
    let mut net = Mlp::<f64>::new(sizes, Activation::LeakyRelu, Activation::Identity, &mut rng);
    let x: Vec<f64> = (0..batch * n_in).map(|_| rng.gen_range(-1.0..1.0)).collect();
    net.forward(&x[..rows * n_in], rows);
    net.zero_grad();
    let input_grad = net.backward(&vec![1.0; rows]).to_vec();
    let direct = w * input_grad.iter().map(|g| g * g).sum::<f64>() / rows as f64;
    let gp = |net: &mut Mlp<f64>| {
        net.forward(&x, batch);
        gradient_penalty(net, w, rows)
    };
    net.zero_grad();
    let value = gp(&mut net);
    assert!((value - direct).abs() < 1e-12 * direct, "{sizes:?}: {value} vs {direct}");
    let analytic = net.grad_weights.clone();
    let eps = 1e-6;
    for l in 0..net.num_layers() {
        for k in 0..net.weights[l].len() {
            let w0 = net.weights[l][k];
            net.weights[l][k] = w0 + eps;
            let mut scratch = net.clone();
            let up = gp(&mut scratch);
            net.weights[l][k] = w0 - eps;
            let mut scratch = net.clone();
            let down = gp(&mut scratch);
            net.weights[l][k] = w0;
            let fd = (up - down) / (2.0 * eps);
            let a = analytic[l][k];
            assert!(
                (fd - a).abs() <= 1e-6 * (fd.abs() + a.abs()).max(1e-4),
                "{sizes:?} GP W{l}[{k}]: {fd} vs {a}"
            );
        }
    }
    // Biases do not enter ∂D/∂x: their penalty gradient is zero.
    assert!(net.grad_biases.iter().flatten().all(|g| *g == 0.0));
}

#[test]
fn gradient_penalty_and_its_parameter_gradient_match_finite_differences() {
    check_gradient_penalty(&[6, 9, 7, 1], 5, 5);
}

#[test]
fn gradient_penalty_over_the_first_rows_ignores_the_others() {
    check_gradient_penalty(&[6, 9, 7, 1], 8, 3);
}

#[test]
fn gradient_penalty_holds_for_one_three_and_no_hidden_layers() {
    check_gradient_penalty(&[6, 9, 1], 4, 4);
    check_gradient_penalty(&[6, 5, 4, 3, 1], 4, 4);
    check_gradient_penalty(&[6, 1], 3, 3);
}

/// `F = Σ_b e_b D(x_b) + w · mean_{b < rows} ‖∂D/∂x_b‖²` from forward and backward passes alone
/// (the penalty by its definition), for central finite differences.
fn loss_and_penalty(net: &Mlp<f64>, x: &[f64], e: &[f64], w: f64, rows: usize) -> f64 {
    let mut net = net.clone();
    let n_in = net.input_dim();
    let batch = e.len();
    let d = net.forward(x, batch).to_vec();
    let loss: f64 = d.iter().zip(e).map(|(d, e)| d * e).sum();
    if rows == 0 {
        return loss;
    }
    net.forward(&x[..rows * n_in], rows);
    let g = net.backward(&vec![1.0; rows]).to_vec();
    loss + w * g.iter().map(|g| g * g).sum::<f64>() / rows as f64
}

/// The fused backward pass of a loss and the penalty against central finite differences of
/// [`loss_and_penalty`], for every weight and bias.
fn check_backward_with_penalty(sizes: &[usize], batch: usize, rows: usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let w = 10.0;
    let mut net = Mlp::<f64>::new(sizes, Activation::LeakyRelu, Activation::Identity, &mut rng);
    let x: Vec<f64> = (0..batch * sizes[0]).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let e: Vec<f64> = (0..batch).map(|_| rng.gen_range(-1.0..1.0)).collect();
    net.forward(&x, batch);
    net.zero_grad();
    let penalty = backward_with_gradient_penalty(&mut net, &e, w, rows);
    let d: f64 = net.output().iter().zip(&e).map(|(d, e)| d * e).sum();
    let value = loss_and_penalty(&net, &x, &e, w, rows);
    assert!((d + penalty - value).abs() < 1e-12 * value.abs().max(1.0), "{sizes:?}: penalty {penalty}");
    let eps = 1e-6;
    let check = |analytic: f64, up: f64, down: f64, what: String| {
        let fd = (up - down) / (2.0 * eps);
        assert!(
            (fd - analytic).abs() <= 1e-6 * (fd.abs() + analytic.abs()).max(1e-4),
            "{what}: {fd} vs {analytic}"
        );
    };
    for l in 0..net.num_layers() {
        for k in 0..net.weights[l].len() {
            let mut probe = net.clone();
            probe.weights[l][k] += eps;
            let up = loss_and_penalty(&probe, &x, &e, w, rows);
            probe.weights[l][k] -= 2.0 * eps;
            let down = loss_and_penalty(&probe, &x, &e, w, rows);
            check(net.grad_weights[l][k], up, down, format!("{sizes:?} W{l}[{k}]"));
        }
        for k in 0..net.biases[l].len() {
            let mut probe = net.clone();
            probe.biases[l][k] += eps;
            let up = loss_and_penalty(&probe, &x, &e, w, rows);
            probe.biases[l][k] -= 2.0 * eps;
            let down = loss_and_penalty(&probe, &x, &e, w, rows);
            check(net.grad_biases[l][k], up, down, format!("{sizes:?} b{l}[{k}]"));
        }
    }
}

#[test]
fn loss_and_penalty_backward_matches_finite_differences() {
    check_backward_with_penalty(&[6, 9, 7, 1], 8, 3);
    check_backward_with_penalty(&[6, 9, 7, 1], 5, 5);
    check_backward_with_penalty(&[6, 5, 4, 3, 1], 6, 4);
    check_backward_with_penalty(&[6, 9, 1], 4, 2);
    check_backward_with_penalty(&[6, 1], 3, 3);
    check_backward_with_penalty(&[6, 9, 7, 1], 4, 0);
}

/// Forward, backward and the gradient penalty of the paper's discriminator at a training
/// batch, on a pool of `threads`: every output and gradient, as bits.
fn discriminator_bits(threads: usize, precision: learn::blas::Precision) -> Vec<u32> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut net =
            Mlp::<f32>::new(&[102, 1024, 512, 1], Activation::LeakyRelu, Activation::Identity, &mut rng);
        net.precision = precision;
        let batch = 600;
        let x: Vec<f32> = (0..batch * 102).map(|_| rng.gen_range(-2.0..2.0)).collect();
        let dy: Vec<f32> = (0..batch).map(|_| rng.gen_range(-1.0..1.0)).collect();
        net.zero_grad();
        let mut bits: Vec<u32> = net.forward(&x, batch).iter().map(|v| v.to_bits()).collect();
        bits.push((backward_with_gradient_penalty(&mut net, &dy, 10.0, 400) as f32).to_bits());
        bits.extend(net.grad_weights.iter().chain(&net.grad_biases).flatten().map(|v| v.to_bits()));
        bits
    })
}

#[test]
fn one_and_two_threads_give_the_same_bits() {
    if !learn::blas::mkl_available() {
        eprintln!("oneMKL is not installed (scripts/setup_mkl.sh): the gemm crate's threading is its own");
        return;
    }
    use learn::blas::Precision;
    assert!(discriminator_bits(1, Precision::F32) == discriminator_bits(2, Precision::F32));
    if learn::blas::precision_available(Precision::Bf16).is_ok() {
        let bf16 = discriminator_bits(1, Precision::Bf16);
        assert!(bf16 == discriminator_bits(2, Precision::Bf16), "bf16: 1 vs 2 threads");
        assert!(bf16 != discriminator_bits(1, Precision::F32), "bf16 products are not f32's");
    }
}

#[test]
fn f32_engine_matches_f64() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let sizes = [56, 512, 256, 128, 12];
    let mut net64 = Mlp::<f64>::new(&sizes, Activation::Elu, Activation::Identity, &mut rng);
    let mut net32 = Mlp::<f32>::new(&sizes, Activation::Elu, Activation::Identity, &mut rng);
    for l in 0..net64.num_layers() {
        net32.weights[l] = net64.weights[l].iter().map(|v| *v as f32).collect();
        net32.biases[l] = net64.biases[l].iter().map(|v| *v as f32).collect();
    }
    let batch = 300;
    let x: Vec<f64> = (0..batch * 56).map(|_| rng.gen_range(-2.0..2.0)).collect();
    let x32: Vec<f32> = x.iter().map(|v| *v as f32).collect();
    let y64 = net64.forward(&x, batch).to_vec();
    let y32 = net32.forward(&x32, batch).to_vec();
    let err = y64.iter().zip(&y32).map(|(a, b)| (a - f64::from(*b)).abs()).fold(0.0, f64::max);
    assert!(err < 1e-4, "max |f32 − f64| = {err}");
}

#[test]
fn fast_exp_is_accurate() {
    let mut worst: f64 = 0.0;
    for k in -8000..8000 {
        let x = k as f32 * 0.01;
        let (a, b) = (fast_exp(x) as f64, (x as f64).exp());
        worst = worst.max((a - b).abs() / b);
    }
    assert!(worst < 5e-7, "relative error {worst}");
}

#[test]
fn adam_minimises_a_quadratic_and_clipping_bounds_the_norm() {
    let mut p = vec![3.0f64, -2.0, 0.5];
    let mut adam = Adam::new(0.05);
    for _ in 0..2000 {
        let g: Vec<f64> = p.iter().map(|v| 2.0 * v).collect();
        adam.step(vec![(p.as_mut_slice(), g.as_slice())]);
    }
    assert!(p.iter().all(|v| v.abs() < 1e-3), "{p:?}");
    let (mut a, mut b) = (vec![3.0f64, 4.0], vec![12.0f64]);
    let norm = clip_grad_norm(&mut [a.as_mut_slice(), b.as_mut_slice()], 1.0);
    assert!((norm - 13.0).abs() < 1e-12);
    let after = (a[0] * a[0] + a[1] * a[1] + b[0] * b[0]).sqrt();
    assert!((after - 1.0).abs() < 1e-6);
}

#[test]
fn save_and_load_round_trip_and_check_shapes() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let net = Mlp::<f32>::new(&[4, 8, 2], Activation::Elu, Activation::Identity, &mut rng);
    let bytes = write_tensors(&net.named_tensors(""), None).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut other = Mlp::<f32>::new(&[4, 8, 2], Activation::Elu, Activation::Identity, &mut rng);
    other.load_tensors("", &st).unwrap();
    assert_eq!(other.weights, net.weights);
    assert_eq!(other.biases, net.biases);
    let mut wrong = Mlp::<f32>::new(&[4, 9, 2], Activation::Elu, Activation::Identity, &mut rng);
    let err = wrong.load_tensors("", &st).unwrap_err();
    assert!(
        matches!(&err, TensorError::Shape { name, found, expected } if name == "0.weight" && found == &[8, 4] && expected == &[9, 4]),
        "{err:?}"
    );
    assert!(err.to_string().contains("0.weight") && err.to_string().contains("[8, 4]"), "{err}");
    let mut missing = vec![0.0f32; 3];
    let err = read_tensor(&st, "actor.0.weight", &[3], &mut missing).unwrap_err();
    assert_eq!(err, TensorError::Missing("actor.0.weight".into()));
}

#[test]
fn non_finite_weights_are_neither_written_nor_read() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut net = Mlp::<f32>::new(&[4, 8, 2], Activation::Elu, Activation::Identity, &mut rng);
    net.weights[1][3] = f32::NAN;
    let err = write_tensors(&net.named_tensors(""), None).unwrap_err();
    assert!(
        matches!(&err, learn::nn::TensorError::Diverged { name, index: 3 } if name.contains("2.weight")),
        "{err:?}"
    );
    assert!(err.to_string().contains("2.weight") && err.to_string().contains("index 3"), "{err}");
    // A file written by another tool with an infinity in it is refused on load.
    let mut bad = vec![0u8; 0];
    for v in [1.0f32, f32::INFINITY, 2.0] {
        bad.extend_from_slice(&v.to_le_bytes());
    }
    let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![3], &bad).unwrap();
    let bytes = safetensors::serialize(vec![("x".to_string(), view)], None).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out = vec![0.0f32; 3];
    let err = read_tensor(&st, "x", &[3], &mut out).unwrap_err();
    assert!(matches!(&err, TensorError::NonFinite { name, index: 1, .. } if name == "x"), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("'x'") && msg.contains("non-finite") && msg.contains("index 1"), "{msg}");
}

/// bf16 products (f32 accumulation) give every one of the discriminator's loss-and-penalty
/// gradient tensors to within bf16's precision of the f32 ones, and do change them.
#[test]
fn bf16_discriminator_gradients_stay_close_to_f32() {
    use learn::blas::{Precision, precision_available};
    if let Err(e) = precision_available(Precision::Bf16) {
        eprintln!("bf16 products are not available here: {e}");
        return;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut net =
        Mlp::<f32>::new(&[102, 1024, 512, 1], Activation::LeakyRelu, Activation::Identity, &mut rng);
    let batch = 512;
    let x: Vec<f32> = (0..batch * 102).map(|_| rng.gen_range(-2.0..2.0)).collect();
    let e: Vec<f32> = (0..batch).map(|_| rng.gen_range(-1.0..1.0) / batch as f32).collect();
    // Every weight and bias tensor, one by one.
    let grads = |net: &mut Mlp<f32>, p: Precision| {
        net.precision = p;
        net.forward(&x, batch);
        net.zero_grad();
        let gp = backward_with_gradient_penalty(net, &e, 10.0, batch / 2);
        (gp, net.grad_weights.iter().chain(&net.grad_biases).cloned().collect::<Vec<_>>())
    };
    let (gp32, g32) = grads(&mut net, Precision::F32);
    let (gp16, g16) = grads(&mut net, Precision::Bf16);
    let norm = |v: &[f32]| v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
    let (mut diff_sq, mut ref_sq) = (0.0, 0.0);
    for (t, (a, b)) in g32.iter().zip(&g16).enumerate() {
        let diff: Vec<f32> = a.iter().zip(b).map(|(a, b)| a - b).collect();
        let rel = norm(&diff) / norm(a);
        eprintln!("gradient tensor {t}: relative difference {rel:.2e}");
        // bf16 keeps 8 significant bits (2⁻⁹ relative per operand); sums over rows of mixed
        // sign magnify that to 1–4 % here. A wrong index or transposition gives O(1).
        assert!(rel < 0.1, "gradient tensor {t} (weights of each layer, then biases): {rel}");
        diff_sq += norm(&diff).powi(2);
        ref_sq += norm(a).powi(2);
    }
    // Over all tensors together, as strict as before: bf16 did change the gradients.
    let rel = (diff_sq / ref_sq).sqrt();
    assert!(rel > 1e-5 && rel < 2e-2, "relative gradient difference {rel}");
    assert!((gp16 - gp32).abs() < 1e-2 * gp32, "penalty {gp16} vs {gp32}");
}
