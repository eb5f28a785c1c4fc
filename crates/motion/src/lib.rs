//! Reference motion for AMP: a JSON clip format close to AMP-for-hardware's, a sampler of
//! discriminator states, retargeting of keypoint trajectories to a robot by damped
//! least-squares IK on its MuJoCo model, and synthetic gaits that go through that same
//! retargeting.

pub mod format;
pub mod library;
pub mod retarget;
pub mod synth;

pub use format::{FrameLayout, LoopMode, MotionClip, MotionError};
pub use library::MotionLibrary;

use nalgebra::Vector3;

/// Length of the discriminator state (the paper's Section VI): θ, θ̇, foot positions in the
/// base frame, v_b, ω_b, base height — 51 for the husky.
pub fn amp_state_dim(joints: usize, feet: usize) -> usize {
    2 * joints + 3 * feet + 3 + 3 + 1
}

/// Writes the discriminator state `[θ, θ̇, p_feet (base frame), v_b, ω_b, z_b]`, unscaled.
/// The environment and the reference motion both go through this one function.
pub fn write_amp_state(
    dof_pos: &[f64],
    dof_vel: &[f64],
    feet_b: &[Vector3<f64>],
    lin_vel_b: &Vector3<f64>,
    ang_vel_b: &Vector3<f64>,
    base_height: f64,
    out: &mut [f32],
) {
    assert_eq!(out.len(), amp_state_dim(dof_pos.len(), feet_b.len()));
    let values = dof_pos
        .iter()
        .chain(dof_vel)
        .copied()
        .chain(feet_b.iter().flat_map(|p| [p.x, p.y, p.z]))
        .chain(lin_vel_b.iter().copied())
        .chain(ang_vel_b.iter().copied())
        .chain([base_height]);
    for (o, v) in out.iter_mut().zip(values) {
        *o = v as f32;
    }
}
