//! The reward table: every term is a small function named after it; the config's weights
//! pick the active ones (weight 0 drops a term at start-up). Terms follow the paper's
//! Table I (hand-crafted), eq. 15 (the AMP task reward) and eq. 12 (the IMF reward).
//!
//! Table I is IsaacLab's locomotion velocity-task reward set (its weights match
//! `isaaclab_tasks/manager_based/locomotion/velocity/velocity_env_cfg.py` term for term), and
//! the paper ran IsaacLab, so every term that IsaacLab defines is computed as
//! `isaaclab/envs/mdp/rewards.py` computes it — its `_l2` terms are sums of squares, not norms.
//! Each function names the IsaacLab function it follows; `base_height` and `stand_still`
//! follow legged_gym (`_reward_base_height`, `_reward_stand_still`), which IsaacLab's
//! velocity task does not use. Where the paper's weight differs from IsaacLab's default it is
//! said at the term.

use crate::config::RewardConfig;
use nalgebra::Vector3;

/// What the terms read, for one world at one control step.
#[derive(Debug, Clone)]
pub struct RewardInputs<'a> {
    /// Base linear and angular velocity in the base frame.
    pub lin_vel_b: Vector3<f64>,
    pub ang_vel_b: Vector3<f64>,
    /// Gravity direction in the base frame (unit).
    pub gravity_b: Vector3<f64>,
    /// Command (v_x, v_y, ω_z).
    pub command: [f64; 3],
    /// Base height above the ground under it, m.
    pub base_height: f64,
    /// Actuator torques, N·m.
    pub torques: &'a [f64],
    /// Joint angles, their defaults, accelerations and soft limits (all joints below the base).
    pub dof_pos: &'a [f64],
    pub default_dof_pos: &'a [f64],
    pub dof_acc: &'a [f64],
    pub soft_limits: &'a [[f64; 2]],
    pub actions: &'a [f64],
    pub last_actions: &'a [f64],
    /// How many penalised bodies (thighs, calves, …) touch the ground.
    pub undesired_contacts: usize,
    /// Per foot: touched down at this step, and how long it was in the air before.
    pub first_contact: &'a [bool],
    pub air_time: &'a [f64],
    /// The IMF reward of this step: the mean over the counted feet of −log(1 − ξ).
    pub imf: f64,
}

/// A reward term.
pub type TermFn = fn(&RewardInputs, &RewardConfig) -> f64;

fn squared_norm(a: &[f64]) -> f64 {
    a.iter().map(|v| v * v).sum()
}

/// Table I: exp(−‖v̂_xy − v_xy‖² / σ²); IsaacLab's `track_lin_vel_xy_exp` with σ² = std² = 0.25.
pub fn tracking_lin_vel(r: &RewardInputs, c: &RewardConfig) -> f64 {
    let e = (r.lin_vel_b.x - r.command[0]).powi(2) + (r.lin_vel_b.y - r.command[1]).powi(2);
    (-e / c.tracking_sigma).exp()
}

/// Table I: exp(−(ω̂_z − ω_z)² / σ²); IsaacLab's `track_ang_vel_z_exp`.
pub fn tracking_ang_vel(r: &RewardInputs, c: &RewardConfig) -> f64 {
    (-(r.ang_vel_b.z - r.command[2]).powi(2) / c.tracking_sigma).exp()
}

/// Table I: v̂_z²; IsaacLab's `lin_vel_z_l2`.
pub fn lin_vel_z(r: &RewardInputs, _: &RewardConfig) -> f64 {
    r.lin_vel_b.z.powi(2)
}

/// Table I: ‖ω̂_xy‖²; IsaacLab's `ang_vel_xy_l2`.
pub fn ang_vel_xy(r: &RewardInputs, _: &RewardConfig) -> f64 {
    r.ang_vel_b.x.powi(2) + r.ang_vel_b.y.powi(2)
}

/// Table I: ‖proj_xy(g_b)‖²; IsaacLab's `flat_orientation_l2` (sum of squares of the projected
/// gravity's x and y). IsaacLab's velocity task sets its weight to 0 (its flat variants −2.5 to
/// −5); the paper uses −0.5.
pub fn orientation(r: &RewardInputs, _: &RewardConfig) -> f64 {
    r.gravity_b.x.powi(2) + r.gravity_b.y.powi(2)
}

/// Table I: (h − H_desired)²; legged_gym's `_reward_base_height` (IsaacLab's `base_height_l2`
/// is the same square), with h above the ground under the base.
pub fn base_height(r: &RewardInputs, c: &RewardConfig) -> f64 {
    (r.base_height - c.base_height_target).powi(2)
}

/// Table I: ‖τ‖²; IsaacLab's `joint_torques_l2` (Σ τᵢ², weight −1e-5 in both).
pub fn torques(r: &RewardInputs, _: &RewardConfig) -> f64 {
    squared_norm(r.torques)
}

/// Table I: ‖q̈‖²; IsaacLab's `joint_acc_l2` (Σ q̈ᵢ²). The paper's weight is −1e-7, IsaacLab's
/// default −2.5e-7.
pub fn dof_acc(r: &RewardInputs, _: &RewardConfig) -> f64 {
    squared_norm(r.dof_acc)
}

/// Table I: Σᵢ penalty(qᵢ), the distance outside the soft joint limits; IsaacLab's
/// `joint_pos_limits` (`−clip(q − lo, max 0) + clip(q − hi, min 0)`, summed).
pub fn dof_pos_limits(r: &RewardInputs, _: &RewardConfig) -> f64 {
    r.dof_pos.iter().zip(r.soft_limits).map(|(q, [lo, hi])| (lo - q).max(0.0) + (q - hi).max(0.0)).sum()
}

/// Table I: ‖a_t − a_{t−1}‖²; IsaacLab's `action_rate_l2` (Σ (aᵢ − a'ᵢ)², weight −0.01 in both).
pub fn action_rate(r: &RewardInputs, _: &RewardConfig) -> f64 {
    r.actions.iter().zip(r.last_actions).map(|(a, b)| (a - b).powi(2)).sum::<f64>()
}

/// Table I: contacts on undesired areas; IsaacLab's `undesired_contacts`, which counts the
/// penalised bodies in contact (weight −1.0 in both).
pub fn collision(r: &RewardInputs, _: &RewardConfig) -> f64 {
    r.undesired_contacts as f64
}

/// Table I: Σ_feet (t_last_air − thr) · 1{first contact}, zero while the planar command is
/// below `air_time_min_command`; IsaacLab's `feet_air_time` (threshold 0.5 s, command gate
/// 0.1 m/s). IsaacLab's weight is 0.125, the paper's 0.01.
pub fn feet_air_time(r: &RewardInputs, c: &RewardConfig) -> f64 {
    if r.command[0].hypot(r.command[1]) <= c.air_time_min_command {
        return 0.0;
    }
    r.first_contact.iter().zip(r.air_time).filter(|(f, _)| **f).map(|(_, t)| t - c.air_time_threshold).sum()
}

/// Table I: Σᵢ |qᵢ − qᵢ_default|, while the planar command is (near) zero; legged_gym's
/// `_reward_stand_still`.
pub fn stand_still(r: &RewardInputs, c: &RewardConfig) -> f64 {
    if r.command[0].hypot(r.command[1]) >= c.stand_still_below {
        return 0.0;
    }
    r.dof_pos.iter().zip(r.default_dof_pos).map(|(q, d)| (q - d).abs()).sum()
}

/// Eq. 15, first part: exp(−‖v̂_xy − v_xy‖).
pub fn task_lin_vel(r: &RewardInputs, c: &RewardConfig) -> f64 {
    task_kernel((r.lin_vel_b.x - r.command[0]).hypot(r.lin_vel_b.y - r.command[1]), c)
}

/// exp(−‖e‖) (eq. 15), or exp(−‖e‖² / σ²) with `rewards.task_tracking_sigma` (legged_gym).
fn task_kernel(e: f64, c: &RewardConfig) -> f64 {
    match c.task_tracking_sigma {
        None => (-e).exp(),
        Some(s) => (-e * e / s).exp(),
    }
}

/// Eq. 15, second part: exp(−|ω̂_z − ω_z|).
pub fn task_ang_vel(r: &RewardInputs, c: &RewardConfig) -> f64 {
    task_kernel((r.ang_vel_b.z - r.command[2]).abs(), c)
}

/// Eq. 12, averaged over the counted feet: mean −log(1 − ξ).
pub fn imf(r: &RewardInputs, _: &RewardConfig) -> f64 {
    r.imf
}

/// Every term, by its config name.
pub const TERMS: &[(&str, TermFn)] = &[
    ("tracking_lin_vel", tracking_lin_vel),
    ("tracking_ang_vel", tracking_ang_vel),
    ("lin_vel_z", lin_vel_z),
    ("ang_vel_xy", ang_vel_xy),
    ("orientation", orientation),
    ("base_height", base_height),
    ("torques", torques),
    ("dof_acc", dof_acc),
    ("dof_pos_limits", dof_pos_limits),
    ("action_rate", action_rate),
    ("collision", collision),
    ("feet_air_time", feet_air_time),
    ("stand_still", stand_still),
    ("task_lin_vel", task_lin_vel),
    ("task_ang_vel", task_ang_vel),
    ("imf", imf),
];

/// The active terms with their weights (times the control period when `scale_by_dt`).
#[derive(Debug, Clone)]
pub struct RewardTable {
    names: Vec<&'static str>,
    terms: Vec<TermFn>,
    weights: Vec<f64>,
}

impl RewardTable {
    pub fn new(cfg: &RewardConfig, control_dt: f64) -> Self {
        let scale = if cfg.scale_by_dt { control_dt } else { 1.0 };
        let mut t = Self { names: Vec::new(), terms: Vec::new(), weights: Vec::new() };
        for (name, f) in TERMS {
            match cfg.weights.get(*name) {
                Some(&w) if w != 0.0 => {
                    t.names.push(name);
                    t.terms.push(*f);
                    t.weights.push(w * scale);
                }
                _ => {}
            }
        }
        t
    }

    /// Names of the active terms, in table order.
    pub fn names(&self) -> &[&'static str] {
        &self.names
    }

    /// Whether the IMF term is active (so ξ must be computed).
    pub fn uses_imf(&self) -> bool {
        self.names.contains(&"imf")
    }

    /// The total reward; `per_term[k]` receives the weighted value of active term `k`.
    pub fn evaluate(&self, r: &RewardInputs, cfg: &RewardConfig, per_term: &mut [f64]) -> f64 {
        let mut total = 0.0;
        for (k, (f, w)) in self.terms.iter().zip(&self.weights).enumerate() {
            let v = w * f(r, cfg);
            per_term[k] = v;
            total += v;
        }
        total
    }
}
