//! The joint-space inertia matrix `H` and foot point Jacobians from MuJoCo's own data, and
//! the IMF of each foot (the paper's Section IV) through the `imf` crate.

use crate::SimError;
use crate::robot::{FramePoint, Robot};
use imf::{FootImf, ImfWorkspace};
use mujoco_rs::mujoco_c as ffi;
use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_model::traits::ModelType;

/// Per-world scratch space: one `MjData` and every buffer the IMF needs, allocated once.
/// `M` is how the data holds its model (`&MjModel` for one robot, `Arc<MjModel>` for worlds).
pub struct Dynamics<M: ModelType> {
    data: MjData<M>,
    /// The robot's feet, in its order.
    feet: Vec<FramePoint>,
    /// `H`, row-major nv × nv.
    h: Vec<f64>,
    /// One foot's point Jacobian, row-major 3 × nv.
    jac: Vec<f64>,
    /// Every foot's point Jacobian, one after the other.
    feet_jac: Vec<f64>,
    ws: ImfWorkspace,
}

impl<'r> Dynamics<&'r MjModel> {
    /// Scratch space on the robot's own model.
    pub fn new(robot: &'r Robot) -> Self {
        Self::with_data(robot.model.make_data(), robot)
    }
}

impl<M: ModelType> Dynamics<M> {
    /// Scratch space around `data`, whose model must be `robot`'s (or a copy of it with other
    /// parameters, as domain randomisation makes).
    pub fn with_data(data: MjData<M>, robot: &Robot) -> Self {
        let nv = robot.nv();
        assert_eq!(data.model().nv() as usize, nv, "the data belongs to another model");
        Self {
            data,
            feet: robot.feet.iter().map(|f| f.point).collect(),
            h: vec![0.0; nv * nv],
            jac: vec![0.0; 3 * nv],
            feet_jac: Vec::new(),
            ws: ImfWorkspace::new(nv).expect("a floating-base model has nv >= 6"),
        }
    }

    fn model_ptr(&self) -> *const ffi::mjModel {
        self.data.model().ffi()
    }

    fn nv(&self) -> usize {
        self.data.model().nv() as usize
    }

    /// Sets the configuration and runs MuJoCo's position stage (kinematics, COM frames, the
    /// mass matrix and its factorisation), so that `H`, Jacobians and positions all describe
    /// this `qpos`. The base quaternion is normalised; it must not be zero.
    pub fn set_qpos(&mut self, qpos: &[f64]) -> Result<(), SimError> {
        let nq = self.data.model().nq() as usize;
        if qpos.len() != nq {
            return Err(SimError::State(format!("qpos has {} entries, the model has nq = {nq}", qpos.len())));
        }
        if let Some(i) = qpos.iter().position(|v| !v.is_finite()) {
            return Err(SimError::State(format!("qpos[{i}] = {} is not finite", qpos[i])));
        }
        let q = self.data.qpos_mut();
        q.copy_from_slice(qpos);
        let norm = q[3..7].iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-9 {
            return Err(SimError::State("the base quaternion (qpos[3..7]) is zero".into()));
        }
        q[3..7].iter_mut().for_each(|v| *v /= norm);
        self.position_stage();
        Ok(())
    }

    /// `mj_kinematics`, `mj_comPos`, `mj_makeM`: the minimum after which positions,
    /// Jacobians and `H` are valid for the current `qpos`.
    pub fn position_stage(&mut self) {
        let m = self.model_ptr();
        // SAFETY: model and data belong together and stay alive across these calls.
        unsafe {
            let d = self.data.ffi_mut();
            ffi::mj_kinematics(m, d);
            ffi::mj_comPos(m, d);
            ffi::mj_makeM(m, d);
        }
    }

    /// The MuJoCo data, for reading positions after [`Self::set_qpos`].
    pub fn data(&self) -> &MjData<M> {
        &self.data
    }

    /// The MuJoCo data, to step or change; run [`Self::position_stage`] before reading `H`
    /// or Jacobians after a change of `qpos`.
    pub fn data_mut(&mut self) -> &mut MjData<M> {
        &mut self.data
    }

    /// `H` (row-major nv × nv, armature included) at the current configuration, from
    /// MuJoCo's sparse mass matrix (`mj_fullM`).
    pub fn mass_matrix(&mut self) -> &[f64] {
        // SAFETY: h holds nv*nv entries; model and data belong together.
        unsafe { ffi::mj_fullM(self.model_ptr(), self.data.ffi(), self.h.as_mut_ptr()) };
        &self.h
    }

    /// World positions of the robot's feet, in its order.
    pub fn foot_positions(&self) -> Vec<[f64; 3]> {
        self.feet.iter().map(|&p| self.point_position(p)).collect()
    }

    /// World position of foot `k`.
    pub fn foot_position(&self, k: usize) -> [f64; 3] {
        self.point_position(self.feet[k])
    }

    /// `mj_kinematics` alone: positions and orientations, no mass matrix.
    pub fn kinematics(&mut self) {
        let m = self.model_ptr();
        // SAFETY: model and data belong together.
        unsafe { ffi::mj_kinematics(m, self.data.ffi_mut()) };
    }

    /// World position of a frame point.
    pub fn point_position(&self, point: FramePoint) -> [f64; 3] {
        match point {
            FramePoint::Site(s) => self.data.site_xpos()[s],
            FramePoint::Body(b) => self.data.xpos()[b],
        }
    }

    /// The 3 × nv linear-velocity Jacobian of a frame point (MuJoCo's `mj_jac`: world-frame
    /// rows; free-joint columns are world linear then body angular velocity).
    pub fn point_jacobian(&mut self, point: FramePoint) -> &[f64] {
        let body = match point {
            FramePoint::Site(s) => self.data.model().site_bodyid()[s] as usize,
            FramePoint::Body(b) => b,
        };
        let p = self.point_position(point);
        // SAFETY: jac holds 3*nv entries; jacr may be null.
        unsafe {
            ffi::mj_jac(
                self.model_ptr(),
                self.data.ffi(),
                self.jac.as_mut_ptr(),
                std::ptr::null_mut(),
                &p,
                body as i32,
            )
        };
        &self.jac
    }

    /// Factors `H` for the IMF; with `armature = Some(a)` every non-base coordinate's
    /// armature is replaced by `a` (`H + diag(0₆, a − armatureᵢ)`, exact since MuJoCo adds
    /// armature to the diagonal).
    pub fn factor(&mut self, armature: Option<f64>) -> Result<(), SimError> {
        self.mass_matrix();
        let nv = self.nv();
        if let Some(a) = armature {
            if !(a.is_finite() && a >= 0.0) {
                return Err(SimError::State(format!("armature {a} must be a finite number >= 0")));
            }
            let current = self.data.model().dof_armature();
            for (i, armature) in current.iter().enumerate().skip(imf::BASE_DOFS) {
                self.h[i * nv + i] += a - armature;
            }
        }
        self.ws.factor_symmetric(&self.h).map_err(|e| SimError::Imf(e.to_string()))
    }

    /// The IMF of the frame point `point` for the `H` last passed to [`Self::factor`].
    pub fn point_imf(&mut self, point: FramePoint) -> Result<FootImf, SimError> {
        self.point_jacobian(point);
        self.ws.foot(&self.jac).map_err(|e| SimError::Imf(e.to_string()))
    }

    /// The IMF of every foot of the robot at the current configuration, into `out`.
    pub fn feet_imf(&mut self, armature: Option<f64>, out: &mut Vec<FootImf>) -> Result<(), SimError> {
        self.factor(armature)?;
        let nv = self.nv();
        let nf = self.feet.len();
        self.feet_jac.resize(3 * nv * nf, 0.0);
        for k in 0..nf {
            self.point_jacobian(self.feet[k]);
            self.feet_jac[3 * nv * k..3 * nv * (k + 1)].copy_from_slice(&self.jac);
        }
        out.resize(nf, FootImf::default());
        self.ws.feet(&self.feet_jac, out).map_err(|e| SimError::Imf(e.to_string()))
    }

    /// `Λ = (J H⁻¹ Jᵀ)⁻¹` through MuJoCo's own factorisation (`mj_solveM`), as a check on
    /// the `imf` crate's route; row-major 3 × 3.
    pub fn lambda_via_solve_m(&mut self, point: FramePoint) -> [[f64; 3]; 3] {
        let nv = self.nv();
        self.point_jacobian(point);
        let mut x = vec![0.0; 3 * nv];
        // SAFETY: x and jac hold 3 rows of nv; mj_factorM factors the M of the position stage.
        unsafe {
            ffi::mj_factorM(self.model_ptr(), self.data.ffi_mut());
            ffi::mj_solveM(self.model_ptr(), self.data.ffi_mut(), x.as_mut_ptr(), self.jac.as_ptr(), 3)
        };
        let a = nalgebra::Matrix3::from_fn(|r, c| {
            (0..nv).map(|k| self.jac[r * nv + k] * x[c * nv + k]).sum::<f64>()
        });
        let l = a.try_inverse().unwrap_or_else(nalgebra::Matrix3::zeros);
        [
            [l[(0, 0)], l[(0, 1)], l[(0, 2)]],
            [l[(1, 0)], l[(1, 1)], l[(1, 2)]],
            [l[(2, 0)], l[(2, 1)], l[(2, 2)]],
        ]
    }
}
