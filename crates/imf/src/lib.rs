//! The Impact Mitigation Factor (IMF) of a floating-base robot, from its joint-space inertia
//! matrix `H` and a foot point's Jacobian `J` — the paper's Section IV, equations (1)–(12),
//! after Wensing et al. (2017).
//!
//! With `nv = 6 + n` generalised velocities, base coordinates first:
//! - `Λ   = (J H⁻¹ Jᵀ)⁻¹`, the foot's operational-space inertia (eq. 5);
//! - `Λ_L = (J_b H_bb⁻¹ J_bᵀ)⁻¹`, the same with every joint locked, passive ones too (eq. 6);
//! - `Ξ = I − Λ Λ_L⁻¹` (eq. 10) and `ξ = det Ξ` (eq. 11), in `[0, 1)`;
//! - the reward `r_IMF = −log(1 − ξ)` (eq. 12), with `1 − ξ` floored at `ε`.
//!
//! # How it is computed
//! One Cholesky factorisation `H = L Lᵀ` (base block first) and one forward substitution
//! `Y = L⁻¹ Jᵀ` (nv × 3) give everything, with no inverse of `H` and no subtraction of
//! nearly equal matrices. Splitting `Y` into its base rows `Y_b` (6 × 3) and joint rows `Y_j`:
//! - `Λ_L⁻¹ = J_b H_bb⁻¹ J_bᵀ = Y_bᵀ Y_b`, because the leading block of `L` is the Cholesky
//!   factor of `H_bb`;
//! - `Λ⁻¹ = J H⁻¹ Jᵀ = Yᵀ Y = Λ_L⁻¹ + D` with `D = Y_jᵀ Y_j = K S⁻¹ Kᵀ` (positive semidefinite),
//!   `S` the Schur complement of `H_bb` and `K = J_j − J_b H_bb⁻¹ H_bj`;
//! - `ξ = det(I − Λ Λ_L⁻¹) = det(Λ (Λ⁻¹ − Λ_L⁻¹)) = det D / det Λ⁻¹`, which equals the
//!   paper's `det(Λ_L − Λ) / det Λ_L` exactly, but never forms the difference `Λ_L − Λ`
//!   that loses all digits when the joints are nearly locked (large armature).
//!
//! `ξ`, `Λ` and `Λ_L` do not depend on how the base velocity is parametrised (world- or
//! body-frame linear velocity, any invertible mix of the six base coordinates), only on the
//! joint coordinates: see the test `imf_is_invariant_under_base_coordinate_change`.

use nalgebra::{DMatrix, Matrix3, SymmetricEigen, Vector3};

/// Number of base (floating-joint) velocity coordinates that lead `H` and `J`.
pub const BASE_DOFS: usize = 6;

/// Default floor of `1 − ξ` in the reward: `r_IMF ≤ −log(1e-6) ≈ 13.8`.
pub const DEFAULT_EPSILON: f64 = 1e-6;

/// What can be wrong with the input of an IMF computation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImfError {
    #[error("{what} has shape {got}, expected {expected}")]
    Shape { what: &'static str, expected: String, got: String },
    #[error("{what} has a non-finite entry ({value}) at row {row}, column {col}")]
    NonFinite { what: &'static str, row: usize, col: usize, value: f64 },
    #[error("H is not symmetric: H[{row}][{col}] = {a} but H[{col}][{row}] = {b} (relative tolerance {tol})")]
    NotSymmetric { row: usize, col: usize, a: f64, b: f64, tol: f64 },
    #[error("{what} is not positive definite (pivot {pivot} of the Cholesky factorisation is {value})")]
    NotPositiveDefinite { what: &'static str, pivot: usize, value: f64 },
    #[error("the reward floor epsilon must be in (0, 1), got {0}")]
    Epsilon(f64),
}

/// The IMF of one foot in one configuration. It keeps the mobilities `Λ⁻¹` and `Λ_L⁻¹`
/// (what the computation produces); `Λ` and `Λ_L` are their inverses, on demand.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FootImf {
    /// `Λ⁻¹ = J H⁻¹ Jᵀ`, the foot's mobility, 1/kg, in the frame of `J`'s rows.
    pub mobility: Matrix3<f64>,
    /// `Λ_L⁻¹ = J_b H_bb⁻¹ J_bᵀ`, the locked-joint mobility.
    pub locked_mobility: Matrix3<f64>,
    /// `ξ = det(I − Λ Λ_L⁻¹)` (eq. 11), in `[0, 1)`.
    pub xi: f64,
}

impl FootImf {
    /// `Λ = (J H⁻¹ Jᵀ)⁻¹`, the foot's operational-space inertia (eq. 5), kg.
    pub fn lambda(&self) -> Matrix3<f64> {
        invert_spd3(&self.mobility)
    }

    /// `Λ_L = (J_b H_bb⁻¹ J_bᵀ)⁻¹`, the locked-joint operational-space inertia (eq. 6).
    pub fn lambda_locked(&self) -> Matrix3<f64> {
        invert_spd3(&self.locked_mobility)
    }

    /// `r_IMF = −log(max(1 − ξ, ε))` (eq. 12); `ε` keeps it finite as `ξ → 1`.
    pub fn reward(&self, epsilon: f64) -> f64 {
        imf_reward(self.xi, epsilon)
    }

    /// The impact mitigation matrix `Ξ = I − Λ Λ_L⁻¹` (eq. 10).
    pub fn mitigation_matrix(&self) -> Matrix3<f64> {
        Matrix3::identity() - self.lambda() * self.locked_mobility
    }

    /// Eigenvalues of `Λ`, ascending.
    pub fn lambda_eigenvalues(&self) -> Vector3<f64> {
        sorted_eigenvalues(&self.lambda())
    }

    /// Eigenvalues of `Λ_L`, ascending.
    pub fn lambda_locked_eigenvalues(&self) -> Vector3<f64> {
        sorted_eigenvalues(&self.lambda_locked())
    }
}

fn sorted_eigenvalues(m: &Matrix3<f64>) -> Vector3<f64> {
    let mut e = SymmetricEigen::new(*m).eigenvalues;
    e.as_mut_slice().sort_by(f64::total_cmp);
    e
}

/// `r_IMF = −log(max(1 − ξ, ε))` (eq. 12).
pub fn imf_reward(xi: f64, epsilon: f64) -> f64 {
    -(1.0 - xi).max(epsilon).ln()
}

/// Checks a reward floor: `ε ∈ (0, 1)`.
pub fn check_epsilon(epsilon: f64) -> Result<f64, ImfError> {
    if epsilon > 0.0 && epsilon < 1.0 { Ok(epsilon) } else { Err(ImfError::Epsilon(epsilon)) }
}

/// Reusable scratch space for the IMF of many feet and states with one `nv`: the Cholesky
/// factor of `H` and the solve buffer are allocated once. Factor `H` once per state with
/// [`ImfWorkspace::factor`], then call [`ImfWorkspace::foot`] for each foot.
#[derive(Debug, Clone)]
pub struct ImfWorkspace {
    nv: usize,
    /// Leading base (floating-joint) coordinates of `H` and `J`: 6 for a free-floating base.
    n_base: usize,
    /// Lower-triangular Cholesky factor of `H`, row-major nv × nv.
    l: Vec<f64>,
    /// `Y = L⁻¹ Jᵀ`, stored as 3 columns of length nv.
    y: Vec<f64>,
    factored: bool,
}

impl ImfWorkspace {
    /// Scratch space for `nv = 6 + n` velocities, `n ≥ 0` (`n = 0`: a single rigid body, `ξ = 0`).
    pub fn new(nv: usize) -> Result<Self, ImfError> {
        Self::with_base(nv, BASE_DOFS)
    }

    /// Scratch space for `nv` velocities of which the first `n_base` are the base's
    /// (`3 ≤ n_base ≤ nv`; 6 for a free-floating base, as [`Self::new`]).
    pub fn with_base(nv: usize, n_base: usize) -> Result<Self, ImfError> {
        if n_base < 3 || nv < n_base {
            return Err(ImfError::Shape {
                what: "H",
                expected: format!(
                    "nv × nv with nv ≥ n_base ≥ 3 (n_base = {n_base} base coordinates + joints)"
                ),
                got: format!("{nv} × {nv}"),
            });
        }
        Ok(Self { nv, n_base, l: vec![0.0; nv * nv], y: vec![0.0; 3 * nv], factored: false })
    }

    /// Number of velocity coordinates this workspace serves.
    pub fn nv(&self) -> usize {
        self.nv
    }

    /// Factors `H` (row-major nv × nv, symmetric positive definite, base coordinates first).
    pub fn factor(&mut self, h: &[f64]) -> Result<(), ImfError> {
        self.factor_impl(h, true)
    }

    /// [`Self::factor`] for an `H` known to be exactly symmetric (a simulator's mass matrix,
    /// as MuJoCo's `mj_fullM` writes it): skips the symmetry check; only the lower triangle
    /// is read. Non-finite or indefinite input is still an error.
    pub fn factor_symmetric(&mut self, h: &[f64]) -> Result<(), ImfError> {
        self.factor_impl(h, false)
    }

    fn factor_impl(&mut self, h: &[f64], check_symmetry: bool) -> Result<(), ImfError> {
        self.factored = false;
        let n = self.nv;
        if h.len() != n * n {
            return Err(ImfError::Shape {
                what: "H",
                expected: format!("{n} × {n} = {} entries", n * n),
                got: format!("{} entries", h.len()),
            });
        }
        check_finite("H", h, n)?;
        if check_symmetry {
            check_symmetric(h, n)?;
        }
        cholesky_lower(h, n, &mut self.l)?;
        self.factored = true;
        Ok(())
    }

    /// The IMF of the foot whose point Jacobian is `jac` (row-major 3 × nv, rows = world
    /// x, y, z of the foot point's velocity), for the `H` last passed to [`Self::factor`].
    pub fn foot(&mut self, jac: &[f64]) -> Result<FootImf, ImfError> {
        let mut out = [FootImf::default()];
        self.feet(jac, &mut out)?;
        Ok(out[0])
    }

    /// The IMF of `out.len()` feet at once: `jacs` holds their point Jacobians one after the
    /// other (each row-major 3 × nv). One forward substitution serves them all.
    pub fn feet(&mut self, jacs: &[f64], out: &mut [FootImf]) -> Result<(), ImfError> {
        let n = self.nv;
        assert!(self.factored, "ImfWorkspace::feet called before a successful factor()");
        let m = 3 * out.len();
        if jacs.len() != m * n {
            return Err(ImfError::Shape {
                what: "J",
                expected: format!("{} feet × 3 × {n} = {} entries", out.len(), m * n),
                got: format!("{} entries", jacs.len()),
            });
        }
        check_finite("J", jacs, n)?;
        // Y = L⁻¹ Jᵀ by forward substitution, row-major nv × m: row i of Y holds entry i of
        // every right-hand side, so the inner update is one contiguous axpy.
        if self.y.len() < n * m {
            self.y.resize(n * m, 0.0);
        }
        let y = &mut self.y[..n * m];
        for i in 0..n {
            let (done, rest) = y.split_at_mut(i * m);
            let yi = &mut rest[..m];
            for (c, v) in yi.iter_mut().enumerate() {
                *v = jacs[c * n + i];
            }
            for (k, &lik) in self.l[i * n..i * n + i].iter().enumerate() {
                for (v, yk) in yi.iter_mut().zip(&done[k * m..(k + 1) * m]) {
                    *v -= lik * yk;
                }
            }
            let d = self.l[i * n + i];
            yi.iter_mut().for_each(|v| *v /= d);
        }
        for (f, slot) in out.iter_mut().enumerate() {
            let gram = |rows: std::ops::Range<usize>| {
                // The six distinct entries of the symmetric 3 × 3 Gram matrix, in one pass.
                let mut g = [0.0; 6];
                for i in rows {
                    let r = &y[i * m + 3 * f..i * m + 3 * f + 3];
                    g[0] += r[0] * r[0];
                    g[1] += r[0] * r[1];
                    g[2] += r[0] * r[2];
                    g[3] += r[1] * r[1];
                    g[4] += r[1] * r[2];
                    g[5] += r[2] * r[2];
                }
                Matrix3::new(g[0], g[1], g[2], g[1], g[3], g[4], g[2], g[4], g[5])
            };
            let locked_mobility = gram(0..self.n_base);
            let d = gram(self.n_base..n);
            let mobility = locked_mobility + d;
            // Λ_L⁻¹ is a Gram matrix: positive definite unless J_b is rank-deficient, and
            // then Λ⁻¹ = Λ_L⁻¹ + D may still be; both must be.
            check_positive_definite(&locked_mobility, "J_b H_bb⁻¹ J_bᵀ (the locked mobility)")?;
            check_positive_definite(&mobility, "J H⁻¹ Jᵀ (the foot's mobility)")?;
            let xi = (d.determinant() / mobility.determinant()).clamp(0.0, 1.0);
            *slot = FootImf { mobility, locked_mobility, xi };
        }
        Ok(())
    }
}

/// The IMF of one foot from a dense `H` (nv × nv) and `J` (3 × nv). For many feet or states,
/// reuse an [`ImfWorkspace`].
pub fn impact_mitigation_factor(h: &DMatrix<f64>, jac: &DMatrix<f64>) -> Result<FootImf, ImfError> {
    let nv = h.nrows();
    if h.ncols() != nv {
        return Err(ImfError::Shape {
            what: "H",
            expected: "square".into(),
            got: format!("{} × {}", h.nrows(), h.ncols()),
        });
    }
    if jac.nrows() != 3 || jac.ncols() != nv {
        return Err(ImfError::Shape {
            what: "J",
            expected: format!("3 × {nv}"),
            got: format!("{} × {}", jac.nrows(), jac.ncols()),
        });
    }
    let mut ws = ImfWorkspace::new(nv)?;
    ws.factor(h.transpose().as_slice())?; // nalgebra is column-major: Hᵀ's storage is H row-major
    ws.foot(jac.transpose().as_slice())
}

/// One state of a batch: `H` row-major nv × nv and the feet's Jacobians, each row-major 3 × nv.
#[derive(Debug, Clone, Copy)]
pub struct State<'a> {
    pub h: &'a [f64],
    pub feet: &'a [&'a [f64]],
}

/// The IMF of every foot of every state, all with the same `nv`; a state whose input is bad
/// gets its own error and does not stop the others.
pub fn impact_mitigation_batch(
    nv: usize,
    states: &[State<'_>],
) -> Result<Vec<Result<Vec<FootImf>, ImfError>>, ImfError> {
    let mut ws = ImfWorkspace::new(nv)?;
    Ok(states
        .iter()
        .map(|s| {
            ws.factor(s.h)?;
            s.feet.iter().map(|j| ws.foot(j)).collect()
        })
        .collect())
}

fn check_finite(what: &'static str, m: &[f64], ncols: usize) -> Result<(), ImfError> {
    match m.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(k) => Err(ImfError::NonFinite { what, row: k / ncols, col: k % ncols, value: m[k] }),
    }
}

/// Relative tolerance of the symmetry check on `H`.
const SYMMETRY_TOL: f64 = 1e-9;

fn check_symmetric(h: &[f64], n: usize) -> Result<(), ImfError> {
    let scale = h.iter().fold(0.0_f64, |m, v| m.max(v.abs())).max(f64::MIN_POSITIVE);
    for i in 0..n {
        for j in 0..i {
            let (a, b) = (h[i * n + j], h[j * n + i]);
            if (a - b).abs() > SYMMETRY_TOL * scale {
                return Err(ImfError::NotSymmetric { row: i, col: j, a, b, tol: SYMMETRY_TOL });
            }
        }
    }
    Ok(())
}

/// Pivots below this fraction of their diagonal entry count as singular.
const PIVOT_TOL: f64 = 1e-13;

/// `H = L Lᵀ` from the lower triangle of `h` (row-major); `l` receives `L` row-major.
fn cholesky_lower(h: &[f64], n: usize, l: &mut [f64]) -> Result<(), ImfError> {
    l.fill(0.0);
    for j in 0..n {
        let (above, rest) = l.split_at_mut((j + 1) * n);
        let lj = &mut above[j * n..j * n + j + 1];
        let s = h[j * n + j] - dot(&lj[..j], &lj[..j]);
        if s.is_nan() || s <= PIVOT_TOL * h[j * n + j].abs() {
            return Err(ImfError::NotPositiveDefinite { what: "H", pivot: j, value: s });
        }
        let d = s.sqrt();
        lj[j] = d;
        for (r, row) in rest.chunks_exact_mut(n).enumerate() {
            let i = j + 1 + r;
            row[j] = (h[i * n + j] - dot(&row[..j], &lj[..j])) / d;
        }
    }
    Ok(())
}

/// Dot product with four independent partial sums (no serial dependency chain).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Sylvester's criterion on a symmetric 3 × 3: every leading minor, relative to the scale.
fn check_positive_definite(m: &Matrix3<f64>, what: &'static str) -> Result<(), ImfError> {
    let scale = m.diagonal().max().max(f64::MIN_POSITIVE);
    let minors = [m[(0, 0)], m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)], m.determinant()];
    for (k, v) in minors.iter().enumerate() {
        if v.is_nan() || *v <= PIVOT_TOL * scale.powi(k as i32 + 1) {
            return Err(ImfError::NotPositiveDefinite { what, pivot: k, value: *v });
        }
    }
    Ok(())
}

/// The inverse of a symmetric positive definite 3 × 3 (checked when it was made).
fn invert_spd3(m: &Matrix3<f64>) -> Matrix3<f64> {
    m.cholesky().map_or_else(|| m.try_inverse().unwrap_or_else(Matrix3::zeros), |c| c.inverse())
}
