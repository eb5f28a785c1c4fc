//! Impacts at touchdown, the middle of the paper's argument (a posture with a high ξ passes
//! less of the body's momentum into the foot, so less energy is lost at impact): for each
//! foot's first contact, found at the physics step where MuJoCo first reports it,
//! - the model's figures at that state, just before the contact force acts: the foot's
//!   velocity v⁻ = J q̇, its operational-space inertia Λ = (J H⁻¹ Jᵀ)⁻¹ and the locked-joint
//!   Λ_L, and the kinetic energy a perfectly plastic impact of the foot point removes,
//!   ½ v⁻ᵀ Λ v⁻ (joints free) and ½ v⁻ᵀ Λ_L v⁻ (every joint locked: the bound the IMF is the
//!   ratio to; Wensing et al. 2017, eq. 6–11);
//! - what MuJoCo did over the impact window (`window` physics steps from that state): the
//!   normal contact impulse on the foot, and the drop of the system's kinetic energy ½ q̇ᵀ H q̇
//!   (armature included), which also holds the work of gravity and of the servos over the
//!   window.
//!
//! Only read from the world's data after each physics step (mj_step leaves kinematics, H and
//! contacts at the state the step started from): the trajectory is the same with or without it.

use crate::dynamics::Dynamics;
use crate::robot::Robot;
use mujoco_rs::mujoco_c as ffi;
use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_model::traits::ModelType;

/// One touchdown.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Touchdown {
    pub foot: usize,
    /// |v⁻|, m/s, and its component into the ground (−v_z, world frame).
    pub speed: f64,
    pub normal_speed: f64,
    /// ½ v⁻ᵀ Λ v⁻ and ½ v⁻ᵀ Λ_L v⁻, J.
    pub loss_plastic: f64,
    pub loss_locked: f64,
    /// ξ of the foot at touchdown.
    pub xi: f64,
    /// Over the window: Σ h · (normal contact force on the foot), N·s, and KE before − after, J.
    pub impulse: f64,
    pub kinetic_drop: f64,
}

/// A touchdown whose window is still running.
#[derive(Debug, Clone, Copy)]
struct Open {
    record: Touchdown,
    kinetic_before: f64,
    steps: usize,
}

/// Finds touchdowns physics step by physics step and measures them (`World::track_impacts`).
#[derive(Debug, Clone)]
pub struct ImpactTracker {
    /// Physics steps of the impact window (≥ 1), and the physics steps a foot must have been
    /// out of contact for its next contact to be a touchdown (contacts that flicker for a step
    /// or two while a foot slides or settles are not impacts).
    window: usize,
    min_air: usize,
    air: Vec<usize>,
    /// Per foot: whether it has touched the ground since the world's last reset; a foot that was
    /// in the air at a reset lands once before its touchdowns count (that landing is the spawn
    /// drop, not a step).
    armed: Vec<bool>,
    /// Each foot's body and frame point.
    feet: Vec<(usize, crate::robot::FramePoint)>,
    in_contact: Vec<bool>,
    normal_force: Vec<f64>,
    open: Vec<Open>,
    /// Touchdowns whose window closed since the last [`Self::take`].
    done: Vec<Touchdown>,
}

impl ImpactTracker {
    pub fn new(robot: &Robot, window: usize, min_air: usize) -> Self {
        let nf = robot.feet.len();
        Self {
            window: window.max(1),
            min_air,
            air: vec![0; nf],
            armed: vec![true; nf],
            feet: robot.feet.iter().map(|f| (f.body, f.point)).collect(),
            in_contact: vec![false; nf],
            normal_force: vec![0.0; nf],
            open: Vec::new(),
            done: Vec::new(),
        }
    }

    /// Forgets open windows and takes the contacts of the current state, where measuring
    /// starts: every foot's next landing is a touchdown.
    pub fn start<M: ModelType>(&mut self, dynamics: &Dynamics<M>) {
        self.open.clear();
        self.contacts(dynamics.data());
        self.in_contact.iter_mut().zip(&self.normal_force).for_each(|(c, f)| *c = *f > 0.0);
        self.air.fill(0);
        self.armed.fill(true);
    }

    /// As [`Self::start`], after the world was reset to a new episode's state: a foot in the air
    /// there is falling from its spawn height, and its first landing is no touchdown.
    pub fn reset<M: ModelType>(&mut self, dynamics: &Dynamics<M>) {
        self.start(dynamics);
        self.armed.copy_from_slice(&self.in_contact);
    }

    /// The touchdowns measured since the last call.
    pub fn take(&mut self) -> Vec<Touchdown> {
        std::mem::take(&mut self.done)
    }

    /// Per foot: the normal force of its contacts with the world body (the ground).
    fn contacts<M: ModelType>(&mut self, data: &MjData<M>) {
        self.normal_force.fill(0.0);
        let geom_body = data.model().geom_bodyid();
        for (i, c) in data.contact().iter().enumerate() {
            let [b1, b2] = [geom_body[c.geom[0] as usize] as usize, geom_body[c.geom[1] as usize] as usize];
            let other = match (b1, b2) {
                (0, b) | (b, 0) => b,
                _ => continue,
            };
            for (k, &(body, _)) in self.feet.iter().enumerate() {
                if body == other {
                    let mut f = [0.0_f64; 6];
                    // SAFETY: i indexes the data's contacts; f holds the 6 entries MuJoCo writes.
                    unsafe { ffi::mj_contactForce(data.model().ffi(), data.ffi(), i as i32, &mut f) };
                    // Touching: a contact at all (its force may still be 0 at the first step).
                    self.normal_force[k] += f[0].max(f64::MIN_POSITIVE);
                }
            }
        }
    }

    /// After a physics step of length `h` that started from velocity `qvel` (the data's
    /// kinematics, H and contacts are that state's). A window opened at state s_k holds the
    /// impulse of the steps from s_k to s_{k+window} and closes at s_{k+window}.
    pub fn after_step<M: ModelType>(&mut self, dynamics: &mut Dynamics<M>, qvel: &[f64], h: f64) {
        self.contacts(dynamics.data());
        let touching: Vec<bool> = self.normal_force.iter().map(|f| *f > 0.0).collect();
        let new: Vec<usize> = (0..touching.len())
            .filter(|&k| touching[k] && !self.in_contact[k] && self.air[k] >= self.min_air && self.armed[k])
            .collect();
        self.armed.iter_mut().zip(&touching).for_each(|(a, t)| *a |= *t);
        for (a, t) in self.air.iter_mut().zip(&touching) {
            *a = if *t { 0 } else { *a + 1 };
        }
        self.in_contact.copy_from_slice(&touching);
        if new.is_empty() && self.open.is_empty() {
            return;
        }
        let kinetic = kinetic_energy(dynamics, qvel);
        let window = self.window;
        let (closing, open): (Vec<Open>, Vec<Open>) = self.open.drain(..).partition(|o| o.steps == window);
        self.open = open;
        self.done.extend(
            closing.into_iter().map(|o| Touchdown { kinetic_drop: o.kinetic_before - kinetic, ..o.record }),
        );
        for o in &mut self.open {
            o.record.impulse += h * self.normal_force[o.record.foot];
            o.steps += 1;
        }
        // Touchdowns at this state: the model's figures now, before the contact force acts.
        for k in new {
            if let Some(mut record) = self.touchdown(dynamics, qvel, k) {
                record.impulse = h * self.normal_force[k];
                self.open.push(Open { record, kinetic_before: kinetic, steps: 1 });
            }
        }
    }

    fn touchdown<M: ModelType>(
        &self,
        dynamics: &mut Dynamics<M>,
        qvel: &[f64],
        k: usize,
    ) -> Option<Touchdown> {
        let mut feet = Vec::new();
        dynamics.feet_imf(None, &mut feet).ok()?;
        let imf = feet.get(k)?;
        let nv = qvel.len();
        let j = dynamics.point_jacobian(self.feet[k].1);
        let v = nalgebra::Vector3::from_fn(|r, _| (0..nv).map(|c| j[r * nv + c] * qvel[c]).sum::<f64>());
        Some(Touchdown {
            foot: k,
            speed: v.norm(),
            normal_speed: -v.z,
            loss_plastic: 0.5 * v.dot(&(imf.lambda() * v)),
            loss_locked: 0.5 * v.dot(&(imf.lambda_locked() * v)),
            xi: imf.xi,
            impulse: 0.0,
            kinetic_drop: 0.0,
        })
    }
}

/// ½ q̇ᵀ H q̇ at the data's state (H armature included), J.
pub fn kinetic_energy<M: ModelType>(dynamics: &mut Dynamics<M>, qvel: &[f64]) -> f64 {
    let hm = dynamics.mass_matrix();
    let nv = qvel.len();
    0.5 * (0..nv).map(|r| qvel[r] * (0..nv).map(|c| hm[r * nv + c] * qvel[c]).sum::<f64>()).sum::<f64>()
}
