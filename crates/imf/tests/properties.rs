//! Properties of the IMF that a wrong implementation would break: analytic cases worked out
//! by hand, invariances, monotonicity in armature, bounds, and the paper's plain formula.

use imf::{
    FootImf, ImfError, ImfWorkspace, State, imf_reward, impact_mitigation_batch, impact_mitigation_factor,
};
use nalgebra::{DMatrix, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn skew(v: Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

fn rel_err(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

/// A random "robot-like" SPD `H` (nv × nv) and a random foot Jacobian (3 × nv).
fn random_case(rng: &mut ChaCha8Rng, nv: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let a = DMatrix::from_fn(nv + 3, nv, |_, _| rng.gen_range(-1.0..1.0));
    let h = a.transpose() * a + DMatrix::identity(nv, nv) * 0.05;
    let j = DMatrix::from_fn(3, nv, |_, _| rng.gen_range(-1.0..1.0));
    (h, j)
}

/// ξ by the paper's own route: dense inverses and `det(Λ_L − Λ) / det(Λ_L)`.
fn naive(h: &DMatrix<f64>, j: &DMatrix<f64>) -> (Matrix3<f64>, Matrix3<f64>, f64) {
    let hinv = h.clone().try_inverse().unwrap();
    let lambda = (j * hinv * j.transpose()).try_inverse().unwrap();
    let jb = j.columns(0, 6).into_owned();
    let hbb = h.view((0, 0), (6, 6)).into_owned();
    let lambda_l = (&jb * hbb.try_inverse().unwrap() * jb.transpose()).try_inverse().unwrap();
    let xi = (&lambda_l - &lambda).determinant() / lambda_l.determinant();
    let to3 = |m: DMatrix<f64>| Matrix3::from_fn(|r, c| m[(r, c)]);
    (to3(lambda), to3(lambda_l), xi)
}

fn with_armature(h: &DMatrix<f64>, a: f64) -> DMatrix<f64> {
    let mut h = h.clone();
    for i in 6..h.nrows() {
        h[(i, i)] += a;
    }
    h
}

#[test]
fn single_rigid_body_has_zero_xi_and_the_analytic_point_inertia() {
    // One body: mass m, COM c (from the base origin), central inertia I_c; base velocity is
    // the world-frame velocity of the origin and the angular velocity.
    let (m, c) = (3.2, Vector3::new(0.05, -0.02, 0.01));
    let ic = Matrix3::new(0.04, 0.002, 0.0, 0.002, 0.06, -0.001, 0.0, -0.001, 0.05);
    let mut h = DMatrix::zeros(6, 6);
    h.view_mut((0, 0), (3, 3)).copy_from(&(Matrix3::identity() * m));
    h.view_mut((0, 3), (3, 3)).copy_from(&(-m * skew(c)));
    h.view_mut((3, 0), (3, 3)).copy_from(&(m * skew(c)));
    h.view_mut((3, 3), (3, 3)).copy_from(&(ic - m * skew(c) * skew(c)));
    let r = Vector3::new(0.2, 0.1, -0.3); // the contact point
    let mut j = DMatrix::zeros(3, 6);
    j.view_mut((0, 0), (3, 3)).copy_from(&Matrix3::identity());
    j.view_mut((0, 3), (3, 3)).copy_from(&(-skew(r)));
    let f = impact_mitigation_factor(&h, &j).unwrap();
    // Point mobility of a rigid body: K = I/m − [d]× I_c⁻¹ [d]×, d = r − c.
    let d = skew(r - c);
    let k = Matrix3::identity() / m - d * ic.try_inverse().unwrap() * d;
    let expected = k.try_inverse().unwrap();
    assert!(f.xi.abs() < 1e-12, "xi = {}", f.xi);
    assert!(rel_err(&f.lambda(), &expected) < 1e-12);
    assert!(rel_err(&f.lambda_locked(), &expected) < 1e-12);
    assert_eq!(f.reward(1e-6), 0.0);
}

/// Base: mass `M`, central inertia diag(ix, iy, iz) at the origin. A hinge about y at the
/// origin swings a massless rod of length `l` with a point mass `m` at its tip, the foot,
/// hanging straight down; the hinge has armature `a`.
fn pendulum_leg(mb: f64, i: [f64; 3], m: f64, l: f64, a: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    // Tip velocity u = v + ω × p + θ̇ e_y × p with p = (0, 0, −l).
    let mut j = DMatrix::zeros(3, 7);
    j.view_mut((0, 0), (3, 3)).copy_from(&Matrix3::identity());
    j[(0, 4)] = -l; // −l ω_y
    j[(1, 3)] = l; //   l ω_x
    j[(0, 6)] = -l; // −l θ̇
    let mut h = m * j.transpose() * &j;
    for k in 0..3 {
        h[(k, k)] += mb;
        h[(3 + k, 3 + k)] += i[k];
    }
    h[(6, 6)] += a;
    (h, j)
}

#[test]
fn planar_pendulum_leg_matches_the_hand_computation() {
    let (mb, i, m, l, a) = (5.0, [0.08, 0.11, 0.09], 0.3, 0.25, 0.004);
    let (h, j) = pendulum_leg(mb, i, m, l, a);
    let f = impact_mitigation_factor(&h, &j).unwrap();
    // A point mass m at the contact, in series with the mechanism's mobility there:
    // Λ = m + 1/K. Along x the base, its pitch and the hinge add up: K = 1/M + l²/I_y + l²/a.
    // Along y only the base and its roll: K = 1/M + l²/I_x. Along z the rod is rigid: K = 1/M.
    let free_x = m + 1.0 / (1.0 / mb + l * l / i[1] + l * l / a);
    let locked_x = m + 1.0 / (1.0 / mb + l * l / i[1]);
    let yy = m + 1.0 / (1.0 / mb + l * l / i[0]);
    let zz = m + mb;
    let expected = Matrix3::from_diagonal(&Vector3::new(free_x, yy, zz));
    let expected_l = Matrix3::from_diagonal(&Vector3::new(locked_x, yy, zz));
    assert!(rel_err(&f.lambda(), &expected) < 1e-12, "{}", f.lambda());
    assert!(rel_err(&f.lambda_locked(), &expected_l) < 1e-12, "{}", f.lambda_locked());
    // Only x is mitigated, so Ξ = diag(1 − Λ_xx/Λ_L,xx, 0, 0) and ξ = det Ξ = 0.
    let xi_mat = f.mitigation_matrix();
    assert!((xi_mat[(0, 0)] - (1.0 - free_x / locked_x)).abs() < 1e-12);
    assert!(xi_mat[(1, 1)].abs() < 1e-12 && xi_mat[(2, 2)].abs() < 1e-12);
    assert!(f.xi.abs() < 1e-12);
}

/// Base of mass `M` (inertia diag 0.1) with a Cartesian leg: three sliders along x, y, z, each
/// with armature `a`, carrying a point mass `m` (the foot) at the base origin.
fn cartesian_leg(mb: f64, m: f64, a: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut j = DMatrix::zeros(3, 9);
    j.view_mut((0, 0), (3, 3)).copy_from(&Matrix3::identity());
    j.view_mut((0, 6), (3, 3)).copy_from(&Matrix3::identity());
    let mut h = m * j.transpose() * &j;
    for k in 0..3 {
        h[(k, k)] += mb;
        h[(3 + k, 3 + k)] += 0.1;
        h[(6 + k, 6 + k)] += a;
    }
    (h, j)
}

#[test]
fn cartesian_leg_has_the_closed_form_xi() {
    for &(mb, m, a) in &[(6.0, 0.4, 0.0), (6.0, 0.4, 0.7), (2.0, 1.5, 3.0), (6.7, 0.1, 1e3)] {
        let (h, j) = cartesian_leg(mb, m, a);
        let f = impact_mitigation_factor(&h, &j).unwrap();
        // Per axis Λ = m + M a/(M + a), Λ_L = m + M, so 1 − Λ/Λ_L = M² / ((M + a)(M + m)).
        let per_axis = mb * mb / ((mb + a) * (mb + m));
        let expected = per_axis.powi(3);
        assert!((f.xi - expected).abs() <= 1e-12 * expected.max(1e-300), "{} vs {expected}", f.xi);
        let lam = m + mb * a / (mb + a);
        assert!(rel_err(&f.lambda(), &(Matrix3::identity() * lam)) < 1e-12);
        assert!(rel_err(&f.lambda_locked(), &(Matrix3::identity() * (m + mb))) < 1e-12);
    }
}

#[test]
fn nearly_locked_joints_keep_full_relative_precision() {
    // At armature 1e6, 1 − Λ/Λ_L = M²/((M + a)(M + m)) ≈ 7e-6 per axis: Λ_L and Λ agree in
    // their first five digits, which a difference Λ_L − Λ would cancel; the Schur form never
    // subtracts them, and ξ (≈ 3e-16 here) keeps full relative precision.
    let (mb, m, a) = (6.7, 0.1, 1e6);
    let (h, j) = cartesian_leg(mb, m, a);
    let expected = (mb * mb / ((mb + a) * (mb + m))).powi(3);
    let f = impact_mitigation_factor(&h, &j).unwrap();
    assert!((f.xi - expected).abs() <= 1e-10 * expected, "{} vs {expected}", f.xi);
}

#[test]
fn imf_is_invariant_under_base_coordinate_change() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for nv in [7, 9, 12, 22] {
        let (h, j) = random_case(&mut rng, nv);
        let f = impact_mitigation_factor(&h, &j).unwrap();
        // q̇ = T ν with T = blockdiag(T_b, I): any invertible mix of the base coordinates.
        let mut t = DMatrix::identity(nv, nv);
        let tb: DMatrix<f64> =
            DMatrix::from_fn(6, 6, |r, c| rng.gen_range(-1.0..1.0) + if r == c { 2.0 } else { 0.0 });
        assert!(tb.determinant().abs() > 0.1);
        t.view_mut((0, 0), (6, 6)).copy_from(&tb);
        let h2 = t.transpose() * &h * &t;
        let h2 = (&h2 + h2.transpose()) * 0.5;
        let g = impact_mitigation_factor(&h2, &(&j * &t)).unwrap();
        assert!(rel_err(&g.lambda(), &f.lambda()) < 1e-9);
        assert!(rel_err(&g.lambda_locked(), &f.lambda_locked()) < 1e-9);
        assert!((g.xi - f.xi).abs() < 1e-9 * f.xi + 1e-15, "{} vs {}", g.xi, f.xi);
    }
}

#[test]
fn xi_falls_strictly_with_armature_and_vanishes_when_huge() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (h, j) = random_case(&mut rng, 22);
    let mut last = impact_mitigation_factor(&h, &j).unwrap().xi;
    assert!(last > 0.0);
    for a in [1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0] {
        let xi = impact_mitigation_factor(&with_armature(&h, a), &j).unwrap().xi;
        assert!(xi < last, "xi({a}) = {xi} is not below {last}");
        last = xi;
    }
    let huge = impact_mitigation_factor(&with_armature(&h, 1e9), &j).unwrap();
    assert!(huge.xi < 1e-20, "xi = {}", huge.xi);
    assert!(rel_err(&huge.lambda(), &huge.lambda_locked()) < 1e-6);
}

#[test]
fn xi_is_in_unit_interval_and_matches_the_paper_formula() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for k in 0..300 {
        let nv = rng.gen_range(6..30);
        let (h, j) = random_case(&mut rng, nv);
        let f = impact_mitigation_factor(&h, &j).unwrap();
        assert!((0.0..1.0).contains(&f.xi), "case {k}: xi = {}", f.xi);
        let (lam, lam_l, xi) = naive(&h, &j);
        assert!(rel_err(&f.lambda(), &lam) < 1e-9, "case {k}");
        assert!(rel_err(&f.lambda_locked(), &lam_l) < 1e-9, "case {k}");
        assert!((f.xi - xi).abs() < 1e-9 * xi.abs().max(1e-6), "case {k}: {} vs {xi}", f.xi);
        // det Ξ from the mitigation matrix agrees too.
        assert!((f.mitigation_matrix().determinant() - f.xi).abs() < 1e-8);
        // Λ ≤ Λ_L: the locked inertia dominates (its eigenvalues bound Λ's from above).
        let diff = f.lambda_locked() - f.lambda();
        assert!(diff.symmetric_eigenvalues().min() > -1e-9 * f.lambda_locked().norm());
    }
}

#[test]
fn reward_is_minus_log_one_minus_xi_with_a_floor() {
    assert_eq!(imf_reward(0.0, 1e-6), 0.0);
    assert!((imf_reward(0.5, 1e-6) - 2f64.ln()).abs() < 1e-15);
    assert!((imf_reward(1.0 - 1e-9, 1e-6) - 1e6f64.ln()).abs() < 1e-12);
    let f = FootImf { mobility: Matrix3::identity(), locked_mobility: Matrix3::identity(), xi: 0.75 };
    assert!((f.reward(1e-3) - 4f64.ln()).abs() < 1e-15);
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (h, j) = random_case(&mut rng, 9);
    let bad_shape = impact_mitigation_factor(&h, &DMatrix::zeros(3, 8));
    assert!(matches!(bad_shape, Err(ImfError::Shape { what: "J", .. })));
    assert!(matches!(
        impact_mitigation_factor(&DMatrix::zeros(9, 8), &j),
        Err(ImfError::Shape { what: "H", .. })
    ));
    assert!(matches!(ImfWorkspace::new(5), Err(ImfError::Shape { .. })));
    let mut nan = h.clone();
    nan[(2, 4)] = f64::NAN;
    nan[(4, 2)] = f64::NAN;
    assert!(matches!(
        impact_mitigation_factor(&nan, &j),
        Err(ImfError::NonFinite { what: "H", row: 2, col: 4, .. })
    ));
    let mut jnan = j.clone();
    jnan[(1, 3)] = f64::INFINITY;
    assert!(matches!(impact_mitigation_factor(&h, &jnan), Err(ImfError::NonFinite { what: "J", .. })));
    let mut asym = h.clone();
    asym[(0, 7)] += 0.5;
    assert!(matches!(impact_mitigation_factor(&asym, &j), Err(ImfError::NotSymmetric { .. })));
    let mut indefinite = h.clone();
    indefinite[(8, 8)] = -1.0;
    assert!(matches!(
        impact_mitigation_factor(&indefinite, &j),
        Err(ImfError::NotPositiveDefinite { what: "H", .. })
    ));
    // A foot Jacobian whose base block is zero has no locked mobility.
    let mut no_base = j.clone();
    no_base.columns_mut(0, 6).fill(0.0);
    assert!(matches!(impact_mitigation_factor(&h, &no_base), Err(ImfError::NotPositiveDefinite { .. })));
}

#[test]
fn batch_answers_each_state_and_isolates_bad_ones() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let nv = 12;
    let cases: Vec<_> = (0..4).map(|_| random_case(&mut rng, nv)).collect();
    let row_major = |m: &DMatrix<f64>| m.transpose().as_slice().to_vec();
    let hs: Vec<Vec<f64>> = cases.iter().map(|(h, _)| row_major(h)).collect();
    let mut js: Vec<Vec<f64>> = cases.iter().map(|(_, j)| row_major(j)).collect();
    js[2][5] = f64::NAN;
    let feet: Vec<Vec<&[f64]>> = js.iter().map(|j| vec![j.as_slice(), js[0].as_slice()]).collect();
    let states: Vec<State> = (0..4).map(|k| State { h: &hs[k], feet: &feet[k] }).collect();
    let out = impact_mitigation_batch(nv, &states).unwrap();
    assert_eq!(out.len(), 4);
    for (k, r) in out.iter().enumerate() {
        if k == 2 {
            assert!(matches!(r, Err(ImfError::NonFinite { what: "J", .. })));
            continue;
        }
        let r = r.as_ref().unwrap();
        let single = impact_mitigation_factor(&cases[k].0, &cases[k].1).unwrap();
        assert_eq!(r[0], single);
        assert_eq!(r[1], impact_mitigation_factor(&cases[k].0, &cases[0].1).unwrap());
    }
}
