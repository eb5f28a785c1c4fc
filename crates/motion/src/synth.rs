//! Synthetic gaits as keypoint trajectories (in the retargeting's source convention), so that
//! they go through the same retargeting as motion capture: a base moving straight ahead at a
//! constant speed and height, and feet that stay put in stance and swing forward in an arc.

use crate::retarget::{RetargetConfig, RetargetError, keypoints_for};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use sim::{Dynamics, Robot};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gait {
    Trot,
    Pace,
    Walk,
}

impl std::str::FromStr for Gait {
    type Err = util::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "trot" => Ok(Self::Trot),
            "pace" => Ok(Self::Pace),
            "walk" => Ok(Self::Walk),
            _ => Err(util::UnknownName { what: "gait", name: s.into(), choices: "trot, pace, walk" }),
        }
    }
}

impl Gait {
    /// Phase offsets of FL, FR, RL, RR in the gait cycle, and the duty factor.
    pub fn pattern(self) -> ([f64; 4], f64) {
        match self {
            Gait::Trot => ([0.0, 0.5, 0.5, 0.0], 0.5),
            Gait::Pace => ([0.0, 0.5, 0.0, 0.5], 0.5),
            // Lateral-sequence walk: FL, RR, FR, RL.
            Gait::Walk => ([0.0, 0.5, 0.75, 0.25], 0.75),
        }
    }
}

/// Settings of a synthetic clip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    pub gait: Gait,
    /// Forward speed, m/s.
    pub speed: f64,
    /// Clip length, s.
    pub duration: f64,
    /// Gait period, s; 0: `clamp(0.5 − 0.1 v, 0.25, 0.5)` (0.6 s for walking), shortened so
    /// that a stance stroke stays within `max_stride`.
    pub period: f64,
    /// Longest distance a foot travels relative to the body during stance, m (the leg's reach).
    pub max_stride: f64,
    /// Swing foot clearance, m.
    pub step_height: f64,
    /// Keyframe of the robot whose base height and foot placement the gait keeps.
    pub pose: String,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            gait: Gait::Trot,
            speed: 1.0,
            duration: 4.0,
            period: 0.0,
            max_stride: 0.16,
            step_height: 0.05,
            pose: "stand".into(),
        }
    }
}

impl SynthConfig {
    pub fn period(&self) -> f64 {
        if self.period > 0.0 {
            return self.period;
        }
        let natural = if self.gait == Gait::Walk { 0.6 } else { (0.5 - 0.1 * self.speed).clamp(0.25, 0.5) };
        let duty = self.gait.pattern().1;
        if self.speed > 0.0 { natural.min(self.max_stride / (self.speed * duty)) } else { natural }
    }
}

/// Keypoint frames of the gait at `rcfg.fps`, ready for [`crate::retarget::retarget`].
pub fn synth_keypoints(
    robot: &Robot,
    cfg: &SynthConfig,
    rcfg: &RetargetConfig,
) -> Result<Vec<Vec<[f64; 3]>>, RetargetError> {
    if robot.feet.len() != 4 {
        return Err(RetargetError::Robot(format!(
            "synthetic gaits move four feet; the robot has {}",
            robot.feet.len()
        )));
    }
    if rcfg.hip_relative {
        return Err(RetargetError::Config(
            "synthetic gaits write absolute toe targets: retarget them with hip_relative = false".into(),
        ));
    }
    if !(cfg.speed.is_finite() && cfg.speed >= 0.0 && cfg.duration > 0.0) {
        return Err(RetargetError::Config(format!(
            "synth: speed {} and duration {} must be >= 0 and > 0",
            cfg.speed, cfg.duration
        )));
    }
    let pose = robot.keyframe(&cfg.pose).ok_or_else(|| {
        RetargetError::Robot(format!("{}: no keyframe '{}'", robot.path.display(), cfg.pose))
    })?;
    let mut d = Dynamics::new(robot);
    d.set_qpos(&pose)?;
    let base0 = Vector3::new(pose[0], pose[1], pose[2]);
    // Nominal feet relative to the base, on the ground.
    let nominal: Vec<Vector3<f64>> =
        robot.feet.iter().map(|f| Vector3::from(d.point_position(f.point)) - base0).collect();
    let (offsets, duty) = cfg.gait.pattern();
    let period = cfg.period();
    let stance_len = cfg.speed * period * duty;
    let frames = (cfg.duration * rcfg.fps).round() as usize + 1;
    let q = UnitQuaternion::identity();
    Ok((0..frames)
        .map(|i| {
            let t = i as f64 / rcfg.fps;
            let base = Vector3::new(cfg.speed * t, 0.0, base0.z);
            let mut soles = [Vector3::zeros(); 4];
            for k in 0..4 {
                let phase = (t / period + offsets[k]).rem_euclid(1.0);
                let (dx, dz) = if phase < duty {
                    // Stance: the foot stays on the ground while the body passes over it.
                    (stance_len / 2.0 - phase / duty * stance_len, 0.0)
                } else {
                    let s = (phase - duty) / (1.0 - duty);
                    (
                        -stance_len / 2.0 + stance_len * (1.0 - (std::f64::consts::PI * s).cos()) / 2.0,
                        cfg.step_height * (std::f64::consts::PI * s).sin(),
                    )
                };
                let n = nominal[k];
                soles[k] = Vector3::new(base.x + n.x + dx, n.y, base0.z + n.z + dz);
            }
            keypoints_for(base, q, &soles, rcfg)
        })
        .collect())
}
