//! The GEMM backends against a plain triple loop, on every transposition and on shapes that
//! take each split of the work (rows, columns, halves of k), and the same bits on one and two
//! threads.

use learn::blas::{Backend, Op, gemm_on, mkl_available};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn reference(m: usize, n: usize, k: usize, a: &Op<f64>, b: &Op<f64>, c0: &[f64], acc: bool) -> Vec<f64> {
    let at = |op: &Op<f64>, r: usize, c: usize| {
        if op.trans { op.data[c * op.ld + r] } else { op.data[r * op.ld + c] }
    };
    (0..m * n)
        .map(|idx| {
            let (i, j) = (idx / n, idx % n);
            let s: f64 = (0..k).map(|p| at(a, i, p) * at(b, p, j)).sum();
            if acc { c0[idx] + s } else { s }
        })
        .collect()
}

fn backends() -> Vec<Backend> {
    if mkl_available() { vec![Backend::Mkl, Backend::Gemm] } else { vec![Backend::Gemm] }
}

/// (m, n, k): small (one call), tall (rows split), wide (columns split), deep (k halves).
const SHAPES: [(usize, usize, usize); 5] =
    [(3, 4, 5), (700, 40, 30), (20, 900, 40), (40, 30, 1500), (256, 96, 80)];

#[test]
fn every_backend_and_split_matches_the_triple_loop() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for backend in backends() {
        for (m, n, k) in SHAPES {
            for (ta, tb, acc) in
                [(false, false, false), (false, true, true), (true, false, false), (true, true, true)]
            {
                let a: Vec<f64> = (0..m * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
                let b: Vec<f64> = (0..k * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
                let c0: Vec<f64> = (0..m * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
                let opa = Op { data: &a[..], ld: if ta { m } else { k }, trans: ta };
                let opb = Op { data: &b[..], ld: if tb { k } else { n }, trans: tb };
                let want = reference(m, n, k, &opa, &opb, &c0, acc);
                let mut c = c0.clone();
                gemm_on(backend, m, n, k, opa, opb, &mut c, acc);
                let err = c.iter().zip(&want).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
                assert!(err < 1e-10 * k as f64, "{backend:?} {m}×{n}×{k} ta={ta} tb={tb} acc={acc}: {err}");
                // f32 against the f64 product.
                let (a32, b32): (Vec<f32>, Vec<f32>) =
                    (a.iter().map(|v| *v as f32).collect(), b.iter().map(|v| *v as f32).collect());
                let mut c32: Vec<f32> = c0.iter().map(|v| *v as f32).collect();
                let (oa, ob) =
                    (Op { data: &a32[..], ..opa_meta(&opa) }, Op { data: &b32[..], ..opa_meta(&opb) });
                gemm_on(backend, m, n, k, oa, ob, &mut c32, acc);
                let err = c32.iter().zip(&want).map(|(x, y)| (f64::from(*x) - y).abs()).fold(0.0, f64::max);
                assert!(err < 1e-5 * k as f64, "f32 {backend:?} {m}×{n}×{k}: {err}");
            }
        }
    }
}

/// The layout of an f64 operand, for an f32 copy of it.
fn opa_meta(op: &Op<f64>) -> Op<'static, f32> {
    Op { data: &[], ld: op.ld, trans: op.trans }
}

#[test]
fn one_and_two_threads_give_the_same_bits() {
    if !mkl_available() {
        eprintln!("oneMKL is not installed (scripts/setup_mkl.sh): the gemm crate's threading is its own");
        return;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    {
        let backend = Backend::Mkl;
        for (m, n, k) in SHAPES {
            let a: Vec<f32> = (0..m * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut c = vec![0.5f32; m * n];
                pool.install(|| gemm_on(backend, m, n, k, Op::t(&a, m), Op::n(&b, n), &mut c, true));
                c
            };
            let (one, two) = (run(1), run(2));
            assert!(one.iter().zip(&two).all(|(x, y)| x.to_bits() == y.to_bits()), "{m}×{n}×{k}");
        }
    }
}

#[test]
fn bf16_rounding_is_to_nearest_even() {
    use learn::blas::bf16_bits;
    // bf16 keeps 8 bits of significand: 1 + 2⁻⁸ lies halfway between 1 and 1 + 2⁻⁷.
    let f = |bits: u32| bf16_bits(f32::from_bits(bits));
    assert_eq!(bf16_bits(1.0), 0x3f80);
    assert_eq!(bf16_bits(-2.5), 0xc020);
    assert_eq!(f(0x3f80_8000), 0x3f80, "tie, even below");
    assert_eq!(f(0x3f81_8000), 0x3f82, "tie, even above");
    assert_eq!(f(0x3f80_8001), 0x3f81, "above the tie");
    assert_eq!(f(0x3f80_7fff), 0x3f80, "below the tie");
    assert_eq!(bf16_bits(f32::INFINITY), 0x7f80);
    assert_eq!(f(0x7f7f_ffff), 0x7f80, "f32::MAX rounds to infinity");
    let nan = bf16_bits(f32::NAN);
    assert!(nan & 0x7f80 == 0x7f80 && nan & 0x007f != 0, "NaN stays NaN: {nan:#x}");
    assert!(bf16_bits(f32::from_bits(0x7f80_0001)) & 0x007f != 0, "a NaN with low payload bits only");
}

#[test]
fn bf16_products_are_the_f32_accumulated_products_of_rounded_operands() {
    use learn::blas::{Precision, gemm_with, precision_available};
    if let Err(e) = precision_available(Precision::Bf16) {
        eprintln!("bf16 products are not available here: {e}");
        return;
    }
    let round = |v: f64| f64::from(f32::from_bits(u32::from(learn::blas::bf16_bits(v as f32)) << 16));
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for (m, n, k) in SHAPES {
        for (ta, tb, acc) in
            [(false, false, false), (false, true, true), (true, false, false), (true, true, true)]
        {
            let a: Vec<f32> = (0..m * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let c0: Vec<f32> = (0..m * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let (lda, ldb) = (if ta { m } else { k }, if tb { k } else { n });
            let a64: Vec<f64> = a.iter().map(|v| round(f64::from(*v))).collect();
            let b64: Vec<f64> = b.iter().map(|v| round(f64::from(*v))).collect();
            let c64: Vec<f64> = c0.iter().map(|v| f64::from(*v)).collect();
            let want = reference(
                m,
                n,
                k,
                &Op { data: &a64[..], ld: lda, trans: ta },
                &Op { data: &b64[..], ld: ldb, trans: tb },
                &c64,
                acc,
            );
            let mut c = c0.clone();
            let (oa, ob) = (Op { data: &a[..], ld: lda, trans: ta }, Op { data: &b[..], ld: ldb, trans: tb });
            gemm_with(Precision::Bf16, m, n, k, oa, ob, &mut c, acc);
            let err = c.iter().zip(&want).map(|(x, y)| (f64::from(*x) - y).abs()).fold(0.0, f64::max);
            // Exact products of bf16 operands, summed in f32: f32 rounding only.
            assert!(err < 1e-5 * k as f64, "bf16 {m}×{n}×{k} ta={ta} tb={tb} acc={acc}: {err}");
            // And not the f32 product (the operands were rounded).
            let mut c32 = c0.clone();
            gemm_with(Precision::F32, m, n, k, oa, ob, &mut c32, acc);
            assert!(c32 != c, "bf16 {m}×{n}×{k}: identical to the f32 product");
        }
    }
}

#[test]
fn the_backend_follows_imfloco_gemm_and_the_cpu_vendor() {
    use learn::blas::choose;
    let backend = |want: &str, vendor: &str| choose(want, vendor).unwrap().0;
    assert_eq!(backend("", "GenuineIntel"), Backend::Mkl);
    assert_eq!(backend("auto", "GenuineIntel"), Backend::Mkl);
    assert_eq!(backend("", "AuthenticAMD"), Backend::Gemm);
    assert_eq!(backend("mkl", "AuthenticAMD"), Backend::Mkl, "asked for, on any CPU");
    assert_eq!(backend("gemm", "GenuineIntel"), Backend::Gemm);
    assert!(choose("openblas", "GenuineIntel").unwrap_err().contains("IMFLOCO_GEMM=\"openblas\""));
    // CPUID's vendor is a twelve-byte string on x86-64.
    if cfg!(target_arch = "x86_64") {
        assert_eq!(learn::blas::cpu_vendor().len(), 12, "{:?}", learn::blas::cpu_vendor());
    }
}
