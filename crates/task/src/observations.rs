//! Observations as the paper states them (Section VI): the policy observation, its AMP
//! variant, and the discriminator state.

use crate::config::{ObservationConfig, PolicyObservation};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// The base's pose and velocities, from MuJoCo's free-joint coordinates (world-frame linear,
/// body-frame angular velocity).
#[derive(Debug, Clone, Copy)]
pub struct BaseState {
    pub pos: Vector3<f64>,
    pub orientation: UnitQuaternion<f64>,
    /// Linear velocity in the world and in the base frame.
    pub lin_vel_w: Vector3<f64>,
    pub lin_vel_b: Vector3<f64>,
    /// Angular velocity in the base frame.
    pub ang_vel_b: Vector3<f64>,
    /// The unit gravity direction in the base frame (`(0, 0, −1)` when upright).
    pub gravity_b: Vector3<f64>,
}

impl BaseState {
    pub fn from_free_joint(qpos: &[f64], qvel: &[f64]) -> Self {
        let orientation =
            UnitQuaternion::from_quaternion(Quaternion::new(qpos[3], qpos[4], qpos[5], qpos[6]));
        let lin_vel_w = Vector3::new(qvel[0], qvel[1], qvel[2]);
        let inv = orientation.inverse();
        Self {
            pos: Vector3::new(qpos[0], qpos[1], qpos[2]),
            orientation,
            lin_vel_w,
            lin_vel_b: inv * lin_vel_w,
            ang_vel_b: Vector3::new(qvel[3], qvel[4], qvel[5]),
            gravity_b: inv * Vector3::new(0.0, 0.0, -1.0),
        }
    }

    /// Angle between the base's z axis and the world's, rad.
    pub fn tilt(&self) -> f64 {
        (-self.gravity_b.z).clamp(-1.0, 1.0).acos()
    }
}

/// Length of the policy observation for `joints` joints and `actions` actions:
/// 56 (full) or 50 (AMP) for the husky.
pub fn policy_dim(kind: PolicyObservation, joints: usize, actions: usize) -> usize {
    let velocities = if kind == PolicyObservation::Full { 6 } else { 0 };
    velocities + 3 + 3 + 2 * joints + actions
}

pub use motion::amp_state_dim;

/// Uniform noise in ±1, drawn per entry; `None` adds none.
pub type Noise<'a> = Option<&'a mut dyn FnMut() -> f64>;

/// Writes the policy observation of `kind` (the policy's `cfg.policy`, or the critic's
/// `cfg.critic`): `[v_b, ω_b,] g_b, command, θ − θ_default, θ̇, a_{t−1}`, each scaled, with
/// optional noise.
#[allow(clippy::too_many_arguments)]
pub fn policy_observation(
    cfg: &ObservationConfig,
    kind: PolicyObservation,
    base: &BaseState,
    command: &[f64; 3],
    dof_pos: &[f64],
    default_dof_pos: &[f64],
    dof_vel: &[f64],
    last_actions: &[f64],
    mut noise: Noise,
    out: &mut [f32],
) {
    let mut k = 0;
    let mut put = |v: f64, scale: f64, amp: f64, noise: &mut Noise| {
        let n = noise.as_mut().map_or(0.0, |f| f() * amp);
        out[k] = ((v + n) * scale) as f32;
        k += 1;
    };
    if kind == PolicyObservation::Full {
        for v in base.lin_vel_b.iter() {
            put(*v, cfg.lin_vel_scale, cfg.noise_lin_vel, &mut noise);
        }
        for v in base.ang_vel_b.iter() {
            put(*v, cfg.ang_vel_scale, cfg.noise_ang_vel, &mut noise);
        }
    }
    for v in base.gravity_b.iter() {
        put(*v, 1.0, cfg.noise_gravity, &mut noise);
    }
    let command_scales = [cfg.lin_vel_scale, cfg.lin_vel_scale, cfg.ang_vel_scale];
    for (v, s) in command.iter().zip(command_scales) {
        put(*v, s, 0.0, &mut None);
    }
    for (q, d) in dof_pos.iter().zip(default_dof_pos) {
        put(q - d, cfg.dof_pos_scale, cfg.noise_dof_pos, &mut noise);
    }
    for v in dof_vel {
        put(*v, cfg.dof_vel_scale, cfg.noise_dof_vel, &mut noise);
    }
    for a in last_actions {
        put(*a, 1.0, 0.0, &mut None);
    }
    debug_assert_eq!(k, out.len());
}

/// Writes the discriminator state `[θ, θ̇, p_feet (base frame), v_b, ω_b, z_b]` of the base
/// state — through the same function the reference motion uses.
pub fn amp_state(
    dof_pos: &[f64],
    dof_vel: &[f64],
    feet_b: &[Vector3<f64>],
    base: &BaseState,
    base_height: f64,
    out: &mut [f32],
) {
    motion::write_amp_state(dof_pos, dof_vel, feet_b, &base.lin_vel_b, &base.ang_vel_b, base_height, out);
}
