//! Retargeting keypoint trajectories to a robot, after Peng et al. 2020 as the paper did
//! (motion_imitation's `retarget_motion/retarget_motion.py`, cited per step below): the
//! keypoints rotated and scaled into the robot's world, the base pose from pelvis, neck and
//! hips, foot targets relative to the robot's own hips, damped least-squares IK on the robot's
//! MuJoCo model with a pull toward a rest pose, and finite-difference velocities.
//!
//! Input: the motion_imitation text format — one frame per line, 27 keypoints × 3 floats
//! (commas, tabs, spaces or brackets between them), at `fps` frames per second.

use crate::format::{LoopMode, MotionClip};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use sim::{Dynamics, Robot};

/// Keypoints per frame in the motion_imitation format.
pub const KEYPOINTS: usize = 27;

/// How keypoints map to the robot. `Default` is the convention of imfloco's synthetic gaits
/// (absolute toe targets, no scaling); [`RetargetConfig::preset`]`("dog")` is the one for the
/// AI4Animation dog clips that motion_imitation distributes. Legs are in imfloco's order FL,
/// FR, RL, RR throughout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RetargetConfig {
    pub pelvis: usize,
    pub neck: usize,
    /// Hip (shoulder) keypoints, FL, FR, RL, RR. motion_imitation's `REF_HIP_JOINT_IDS =
    /// [6, 16, 11, 20]` lists left shoulder, left hip, right shoulder, right hip: FL 6, RL 16,
    /// FR 11, RR 20.
    pub hips: [usize; 4],
    /// Toe keypoints, FL, FR, RL, RR (`REF_TOE_JOINT_IDS = [10, 19, 15, 23]`: FL 10, RL 19,
    /// FR 15, RR 23).
    pub toes: [usize; 4],
    /// Keypoints are rotated by `rotation_xyz` (Euler angles, rad: about x, then y, then z),
    /// then scaled by this (`process_ref_joint_pos_data`: `REF_COORD_ROT`, `REF_ROOT_ROT`,
    /// `REF_POS_SCALE`).
    pub scale: f64,
    pub rotation_xyz: [f64; 3],
    /// Added to neck − pelvis before it is normalised into the base's forward axis
    /// (`FORWARD_DIR_OFFSET`), world axes, m.
    pub forward_offset: [f64; 3],
    /// Offset of the base from the pelvis–neck midpoint, world axes (`SIM_ROOT_OFFSET`), m.
    pub root_offset: [f64; 3],
    /// Level the base's roll: its left axis kept horizontal (`retarget_root_pose`:
    /// `left_dir[2] = 0  # make the base more stable`).
    pub level_roll: bool,
    /// Foot targets relative to the robot's own hips: each target is the robot's hip plus the
    /// source's hip-to-toe vector, at the height of the source's toe (`retarget_pose`), so
    /// that the source's body proportions do not carry over. Off: the toe keypoints as they are.
    pub hip_relative: bool,
    /// The robot's hip frames (bodies or sites), FL, FR, RL, RR, for `hip_relative`; empty:
    /// for each foot the body of its leg that hangs from the base.
    pub robot_hips: Vec<String>,
    /// Offset of each foot target, in the base's heading frame (`SIM_TOE_OFFSET_LOCAL`), m.
    pub toe_offsets: [[f64; 3]; 4],
    pub fps: f64,
    pub ik_iterations: usize,
    pub ik_damping: f64,
    /// IK stops when every foot is this close to its target, m.
    pub ik_tolerance: f64,
    /// Rest pose of the actuated joints (the robot's actuated-joint order), toward which IK
    /// leans in the null space of the foot tasks (pybullet's `restPoses`, motion_imitation's
    /// `DEFAULT_JOINT_POSE`) and from which a hard frame is tried again; empty: the model's
    /// `stand` keyframe.
    pub rest_pose: Vec<f64>,
    /// Gain of that pull, per IK iteration.
    pub rest_weight: f64,
    /// A frame whose worst foot ends farther than this from its target is counted in the
    /// report (the clip keeps the closest reachable pose), m.
    pub report_error: f64,
    /// More than this share of frames over `report_error` makes the clip an error (keypoints
    /// the robot cannot follow: another skeleton, another scale, noise); 1 keeps any clip.
    pub max_share_over: f64,
    /// Shift the clip so that its first frame's base is at x = y = 0 (`retarget_motion`:
    /// `new_frames[:, 0:2] -= new_frames[0, 0:2]`).
    pub start_at_origin: bool,
    pub loop_mode: LoopMode,
    pub motion_weight: f64,
}

impl Default for RetargetConfig {
    fn default() -> Self {
        Self {
            pelvis: 0,
            neck: 3,
            hips: [6, 11, 16, 20],
            toes: [10, 15, 19, 23],
            scale: 1.0,
            rotation_xyz: [std::f64::consts::FRAC_PI_2, 0.0, 0.0],
            forward_offset: [0.0; 3],
            root_offset: [0.0; 3],
            level_roll: false,
            hip_relative: false,
            robot_hips: Vec::new(),
            toe_offsets: [[0.0; 3]; 4],
            fps: 60.0,
            ik_iterations: 300,
            ik_damping: 0.02,
            ik_tolerance: 1e-6,
            rest_pose: Vec::new(),
            rest_weight: 0.0,
            report_error: 0.02,
            max_share_over: 0.25,
            start_at_origin: false,
            loop_mode: LoopMode::Wrap,
            motion_weight: 1.0,
        }
    }
}

/// Names of the built-in presets.
pub const PRESETS: [&str; 2] = ["synthetic", "dog"];

impl RetargetConfig {
    /// A named preset: `synthetic` (the default), or `dog` — the AI4Animation dog clips of
    /// motion_imitation (`retarget_motion/data/dog_*_joint_pos.txt`: y up, 60 fps) onto the
    /// husky. motion_imitation's steps with the husky's numbers: the dog's hips stand about
    /// 0.39 m high and the husky's at 0.34 m in its stand pose, so `scale` 0.85; the base sits
    /// at the hips' height, 0.05 m under the scaled pelvis–neck midpoint; the feet aim at the
    /// husky's thigh joints, 0.115 m to each side, and IK leans toward the stand pose.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "synthetic" => Some(Self::default()),
            "dog" => Some(Self {
                scale: 0.85,
                rotation_xyz: [std::f64::consts::FRAC_PI_2, 0.0, 0.47 * std::f64::consts::PI],
                root_offset: [0.0, 0.0, -0.05],
                level_roll: true,
                hip_relative: true,
                robot_hips: ["FL_thigh", "FR_thigh", "RL_thigh", "RR_thigh"].map(String::from).to_vec(),
                rest_weight: 0.1,
                start_at_origin: true,
                ..Self::default()
            }),
            _ => None,
        }
    }

    /// This config with the fields a TOML document sets replaced (every field may be set;
    /// an unknown one is an error naming it).
    pub fn with_overrides(&self, toml_text: &str) -> Result<Self, RetargetError> {
        let config = |e: &dyn std::fmt::Display| RetargetError::Config(e.to_string());
        let over: toml::Table = toml_text.parse().map_err(|e: toml::de::Error| config(&e))?;
        let mut base = toml::Table::try_from(self).map_err(|e| config(&e))?;
        base.extend(over);
        toml::Value::Table(base).try_into().map_err(|e: toml::de::Error| config(&e))
    }

    /// The rotation applied to keypoints (before the scale).
    pub fn rotation(&self) -> Rotation3<f64> {
        let [x, y, z] = self.rotation_xyz;
        Rotation3::from_euler_angles(x, y, z)
    }

    /// A frame's keypoints in the robot's world: rotated, then scaled.
    fn transform(&self, frame: &[[f64; 3]]) -> Vec<Vector3<f64>> {
        let rot = self.rotation();
        frame.iter().map(|p| rot * Vector3::from(*p) * self.scale).collect()
    }
}

/// What keeps keypoints from becoming a clip; messages name the setting, line, frame or body.
#[derive(Debug, thiserror::Error)]
pub enum RetargetError {
    /// A `[retarget]` or `[synth]` setting that does not parse or is out of range.
    #[error("{0}")]
    Config(String),
    /// A keypoint line that is not 81 finite numbers, too few frames, or a cut outside the clip.
    #[error("{0}")]
    Keypoints(String),
    /// What the robot lacks: four feet, a named hip body, a keyframe.
    #[error("{0}")]
    Robot(String),
    /// The model refused a configuration.
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    /// The damped least-squares system of the IK has no Cholesky factor.
    #[error("IK: singular system")]
    Singular,
    #[error("frame {frame}: {cause}")]
    AtFrame { frame: usize, cause: Box<RetargetError> },
    /// Too many frames whose feet end far from their targets (`retarget.max_share_over`).
    #[error("{0}")]
    DoesNotFit(String),
}

/// The frames `A..B` (A included, B not; either end may be left out) of a clip of `n` frames.
pub fn frame_range(spec: &str, n: usize) -> Result<std::ops::Range<usize>, RetargetError> {
    let (a, b) = spec
        .split_once("..")
        .ok_or_else(|| RetargetError::Keypoints(format!("--frames '{spec}': expected A..B")))?;
    let num = |t: &str, default: usize| -> Result<usize, RetargetError> {
        if t.trim().is_empty() {
            Ok(default)
        } else {
            t.trim().parse().map_err(|_| {
                RetargetError::Keypoints(format!("--frames '{spec}': '{t}' is not a frame number"))
            })
        }
    };
    let (a, b) = (num(a, 0)?, num(b, n)?);
    if a.saturating_add(2) > b || b > n {
        return Err(RetargetError::Keypoints(format!(
            "--frames {a}..{b}: the clip has frames 0..{n}, and a cut needs at least 2"
        )));
    }
    Ok(a..b)
}

/// Parses keypoint frames; each non-empty line must hold 81 numbers.
pub fn parse_keypoints(text: &str) -> Result<Vec<Vec<[f64; 3]>>, RetargetError> {
    let mut frames = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let cleaned: String = line.chars().map(|c| if "[](),;".contains(c) { ' ' } else { c }).collect();
        if cleaned.trim().is_empty() {
            continue;
        }
        let nums: Vec<f64> = cleaned
            .split_whitespace()
            .map(|t| {
                t.parse::<f64>()
                    .map_err(|_| RetargetError::Keypoints(format!("line {}: '{t}' is not a number", k + 1)))
            })
            .collect::<Result<_, _>>()?;
        if nums.len() != 3 * KEYPOINTS {
            return Err(RetargetError::Keypoints(format!(
                "line {}: {} numbers, expected {} (27 keypoints × 3)",
                k + 1,
                nums.len(),
                3 * KEYPOINTS
            )));
        }
        if nums.iter().any(|v| !v.is_finite()) {
            return Err(RetargetError::Keypoints(format!("line {}: a value is not finite", k + 1)));
        }
        frames.push(nums.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect());
    }
    if frames.len() < 2 {
        return Err(RetargetError::Keypoints(format!("{} frames; a clip needs at least 2", frames.len())));
    }
    Ok(frames)
}

/// Base position and orientation from one frame's (transformed) keypoints
/// (`retarget_root_pose`): forward along neck − pelvis, left along the mean of the shoulders'
/// and the hips' left-minus-right, up completing them; with `level_roll` the left axis is
/// made horizontal. The position is the pelvis–neck midpoint plus `root_offset`.
pub fn base_pose(kp: &[Vector3<f64>], cfg: &RetargetConfig) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let (pelvis, neck) = (kp[cfg.pelvis], kp[cfg.neck]);
    let forward = (neck - pelvis + Vector3::from(cfg.forward_offset)).normalize();
    let front = (kp[cfg.hips[0]] - kp[cfg.hips[1]]).normalize();
    let rear = (kp[cfg.hips[2]] - kp[cfg.hips[3]]).normalize();
    let up = forward.cross(&((front + rear) * 0.5)).normalize();
    let mut left = up.cross(&forward);
    if cfg.level_roll {
        left.z = 0.0;
    }
    let left = left.normalize();
    // A rotation again: forward without its part along the (levelled) left axis.
    let forward = (forward - left * forward.dot(&left)).normalize();
    let up = forward.cross(&left);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[forward, left, up]));
    let pos = (pelvis + neck) * 0.5 + Vector3::from(cfg.root_offset);
    (pos, UnitQuaternion::from_rotation_matrix(&rot))
}

/// The rotation about z by the heading (yaw) of `q` (motion_imitation's `calc_heading_rot`).
pub fn heading(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let x = q * Vector3::x();
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), x.y.atan2(x.x))
}

/// How well the IK met the foot targets, per frame and over the clip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RetargetReport {
    /// Per frame: the largest distance of a foot from its target, m.
    pub foot_error: Vec<f64>,
    /// `RetargetConfig::report_error`, m.
    pub threshold: f64,
    /// Frames whose `foot_error` exceeds the threshold.
    pub frames_over: usize,
    /// Frames in which some actuated joint is at a limit of its range.
    pub frames_at_limit: usize,
}

impl RetargetReport {
    pub fn max_error(&self) -> f64 {
        self.foot_error.iter().copied().fold(0.0, f64::max)
    }

    pub fn mean_error(&self) -> f64 {
        self.foot_error.iter().sum::<f64>() / self.foot_error.len().max(1) as f64
    }

    /// One line: `61 frames, foot error mean 1.2 mm, max 8.0 mm; 0 frames over 20 mm; …`.
    pub fn summary(&self) -> String {
        format!(
            "{} frames, foot error mean {:.1} mm, max {:.1} mm; {} frames over {:.0} mm; {} frames with a joint at its limit",
            self.foot_error.len(),
            1e3 * self.mean_error(),
            1e3 * self.max_error(),
            self.frames_over,
            1e3 * self.threshold,
            self.frames_at_limit
        )
    }
}

/// The robot's actuated joints with their ranges, in the robot's order.
struct Actuated<'a> {
    joints: Vec<&'a sim::Joint>,
    ranges: Vec<Option<[f64; 2]>>,
}

impl<'a> Actuated<'a> {
    fn of(robot: &'a Robot) -> Self {
        let m = &robot.model;
        let joints: Vec<&sim::Joint> = robot.joints.iter().filter(|j| j.actuated).collect();
        let ranges = joints
            .iter()
            .map(|j| {
                m.name_to_id(sim::mujoco_rs::prelude::MjtObjBase::mjOBJ_JOINT, &j.name)
                    .and_then(|id| m.jnt_limited()[id].then(|| m.jnt_range()[id]))
            })
            .collect();
        Self { joints, ranges }
    }

    fn at_limit(&self, qpos: &[f64]) -> bool {
        self.joints.iter().zip(&self.ranges).any(|(j, r)| {
            r.is_some_and(|[lo, hi]| qpos[j.qpos_adr] <= lo + 1e-9 || qpos[j.qpos_adr] >= hi - 1e-9)
        })
    }
}

/// The rest pose as a full configuration: the config's actuated angles, else `stand`.
fn rest_configuration(
    robot: &Robot,
    act: &Actuated,
    cfg: &RetargetConfig,
) -> Result<Vec<f64>, RetargetError> {
    let mut q = robot.keyframe("stand").unwrap_or_else(|| robot.qpos0());
    if !cfg.rest_pose.is_empty() {
        if cfg.rest_pose.len() != act.joints.len() {
            return Err(RetargetError::Config(format!(
                "retarget.rest_pose: {} angles, the robot has {} actuated joints",
                cfg.rest_pose.len(),
                act.joints.len()
            )));
        }
        for (j, v) in act.joints.iter().zip(&cfg.rest_pose) {
            q[j.qpos_adr] = *v;
        }
    }
    for j in robot.joints.iter().filter(|j| !j.actuated) {
        q[j.qpos_adr] = 0.0;
    }
    Ok(q)
}

/// The robot's hip points in its base frame at the rest pose, FL, FR, RL, RR
/// (`RetargetConfig::robot_hips`; default: each foot's leg body that hangs from the base).
fn hips_in_base(
    robot: &Robot,
    rest: &[f64],
    cfg: &RetargetConfig,
) -> Result<Vec<Vector3<f64>>, RetargetError> {
    let mut d = Dynamics::new(robot);
    let mut q = rest.to_vec();
    q[..7].copy_from_slice(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
    d.set_qpos(&q)?;
    let parent = robot.model.body_parentid();
    (0..4)
        .map(|k| {
            let point = match cfg.robot_hips.get(k) {
                Some(name) => {
                    robot
                        .frame(name)
                        .ok_or_else(|| {
                            RetargetError::Robot(format!(
                                "retarget.robot_hips: no body or site '{name}' in the model"
                            ))
                        })?
                        .point
                }
                None => {
                    let mut b = robot.feet[k].body;
                    while parent[b] as usize != robot.base_body && parent[b] != 0 {
                        b = parent[b] as usize;
                    }
                    sim::FramePoint::Body(b)
                }
            };
            Ok(Vector3::from(d.point_position(point)))
        })
        .collect()
}

/// Retargets keypoint frames to `robot`: per frame the base pose, foot targets, and joint
/// angles by IK (passive joints held at 0, each frame starting from the previous one); foot
/// positions by forward kinematics, velocities by central differences. A frame IK cannot
/// meet keeps its closest pose, and the report counts it.
pub fn retarget(
    robot: &Robot,
    frames: &[Vec<[f64; 3]>],
    cfg: &RetargetConfig,
    source: &str,
) -> Result<(MotionClip, RetargetReport), RetargetError> {
    if robot.feet.len() != 4 {
        return Err(RetargetError::Robot(format!(
            "retargeting maps four toes; the robot has {} feet",
            robot.feet.len()
        )));
    }
    for (name, idx) in [("pelvis", cfg.pelvis), ("neck", cfg.neck)]
        .into_iter()
        .chain(cfg.hips.iter().chain(&cfg.toes).map(|&i| ("hips/toes", i)))
    {
        if idx >= KEYPOINTS {
            return Err(RetargetError::Config(format!(
                "retarget.{name}: keypoint {idx} does not exist (0..27)"
            )));
        }
    }
    if !(cfg.scale.is_finite() && cfg.scale > 0.0 && cfg.fps.is_finite() && cfg.fps > 0.0) {
        return Err(RetargetError::Config(format!(
            "retarget.scale {} and retarget.fps {} must be > 0",
            cfg.scale, cfg.fps
        )));
    }
    for (name, v, least) in [
        ("ik_damping", cfg.ik_damping, 0.0),
        ("rest_weight", cfg.rest_weight, 0.0),
        ("motion_weight", cfg.motion_weight, 0.0),
        ("max_share_over", cfg.max_share_over, 0.0),
    ] {
        if !(v.is_finite() && v >= least) {
            return Err(RetargetError::Config(format!(
                "retarget.{name} = {v} must be a finite number >= {least}"
            )));
        }
    }
    for (name, v) in [("ik_tolerance", cfg.ik_tolerance), ("report_error", cfg.report_error)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(RetargetError::Config(format!("retarget.{name} = {v} must be a finite number > 0")));
        }
    }
    if cfg.ik_iterations == 0 {
        return Err(RetargetError::Config("retarget.ik_iterations must be >= 1".into()));
    }
    if !cfg.robot_hips.is_empty() && cfg.robot_hips.len() != 4 {
        return Err(RetargetError::Config(format!(
            "retarget.robot_hips: {} names, expected 4 (FL, FR, RL, RR)",
            cfg.robot_hips.len()
        )));
    }
    let act = Actuated::of(robot);
    let rest = rest_configuration(robot, &act, cfg)?;
    let hips_b = hips_in_base(robot, &rest, cfg)?;
    let mut dynamics = Dynamics::new(robot);
    let mut qpos = rest.clone();
    let mut poses = Vec::with_capacity(frames.len());
    let mut report = RetargetReport {
        foot_error: Vec::new(),
        threshold: cfg.report_error,
        frames_over: 0,
        frames_at_limit: 0,
    };
    for (f, frame) in frames.iter().enumerate() {
        let kp = cfg.transform(frame);
        let (pos, q) = base_pose(&kp, cfg);
        let head = heading(&q);
        let targets: Vec<Vector3<f64>> = (0..4)
            .map(|k| {
                let toe = kp[cfg.toes[k]];
                let aim = if cfg.hip_relative {
                    let mut t = pos + q * hips_b[k] + (toe - kp[cfg.hips[k]]);
                    t.z = toe.z;
                    t
                } else {
                    toe
                };
                aim + head * Vector3::from(cfg.toe_offsets[k])
            })
            .collect();
        let place = |qpos: &mut Vec<f64>| {
            qpos[..3].copy_from_slice(pos.as_slice());
            qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
        };
        place(&mut qpos);
        let mut err = solve_ik(robot, &act, &mut dynamics, &mut qpos, &rest, &targets, cfg)
            .map_err(|e| RetargetError::AtFrame { frame: f, cause: Box::new(e) })?;
        if err > cfg.report_error {
            // A hard frame: try again from the rest pose and keep the closer of the two.
            let mut again = rest.clone();
            place(&mut again);
            let e2 = solve_ik(robot, &act, &mut dynamics, &mut again, &rest, &targets, cfg)
                .map_err(|e| RetargetError::AtFrame { frame: f, cause: Box::new(e) })?;
            if e2 < err {
                (qpos, err) = (again, e2);
            }
        }
        report.foot_error.push(err);
        report.frames_over += usize::from(err > cfg.report_error);
        report.frames_at_limit += usize::from(act.at_limit(&qpos));
        poses.push(qpos.clone());
    }
    let share = report.frames_over as f64 / report.foot_error.len().max(1) as f64;
    if share > cfg.max_share_over {
        return Err(RetargetError::DoesNotFit(format!(
            "{:.0} % of the frames end a foot more than {:.0} mm from its target (retarget.max_share_over = {}): \
             these keypoints do not fit the robot ({}); set max_share_over = 1 to keep the clip anyway",
            100.0 * share,
            1e3 * cfg.report_error,
            cfg.max_share_over,
            report.summary()
        )));
    }
    if cfg.start_at_origin {
        let (x0, y0) = (poses[0][0], poses[0][1]);
        for p in &mut poses {
            p[0] -= x0;
            p[1] -= y0;
        }
    }
    Ok((assemble(robot, &mut dynamics, &poses, cfg, source), report))
}

/// Largest change of a joint angle in one IK iteration, rad.
const MAX_IK_STEP: f64 = 0.2;

/// Damped least squares on the actuated joints with a pull toward the rest pose in the
/// null space of the foot tasks: `Δq = J⁺ e + (I − J⁺ J) w (q_rest − q)`,
/// `J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹`, clamped to the joint ranges, until every foot is within the
/// tolerance. Returns the largest remaining foot error, m.
fn solve_ik(
    robot: &Robot,
    act: &Actuated,
    dynamics: &mut Dynamics<&sim::mujoco_rs::prelude::MjModel>,
    qpos: &mut [f64],
    rest: &[f64],
    targets: &[Vector3<f64>],
    cfg: &RetargetConfig,
) -> Result<f64, RetargetError> {
    for j in robot.joints.iter().filter(|j| !j.actuated) {
        qpos[j.qpos_adr] = 0.0;
    }
    let nv = robot.nv();
    let (nf, n) = (targets.len(), act.joints.len());
    let mut worst = f64::INFINITY;
    for _ in 0..cfg.ik_iterations {
        dynamics.set_qpos(qpos)?;
        let mut e = DVector::zeros(3 * nf);
        let mut jac = DMatrix::zeros(3 * nf, n);
        worst = 0.0f64;
        for (k, foot) in robot.feet.iter().enumerate() {
            let p = Vector3::from(dynamics.point_position(foot.point));
            let err = targets[k] - p;
            worst = worst.max(err.norm());
            e.rows_mut(3 * k, 3).copy_from(&err);
            let full = dynamics.point_jacobian(foot.point);
            for (c, j) in act.joints.iter().enumerate() {
                for r in 0..3 {
                    jac[(3 * k + r, c)] = full[r * nv + j.dof_adr];
                }
            }
        }
        if worst < cfg.ik_tolerance {
            break;
        }
        let lambda2 = cfg.ik_damping * cfg.ik_damping;
        let jjt = &jac * jac.transpose() + DMatrix::identity(3 * nf, 3 * nf) * lambda2;
        let solve = jjt.cholesky().ok_or(RetargetError::Singular)?;
        let mut step = jac.transpose() * solve.solve(&e);
        if cfg.rest_weight > 0.0 {
            let pull = DVector::from_iterator(
                n,
                act.joints.iter().map(|j| cfg.rest_weight * (rest[j.qpos_adr] - qpos[j.qpos_adr])),
            );
            step += &pull - jac.transpose() * solve.solve(&(&jac * &pull));
        }
        // Small steps keep the iteration on the branch it started on (knees stay bent).
        let largest = step.amax();
        if largest > MAX_IK_STEP {
            step *= MAX_IK_STEP / largest;
        }
        for (c, j) in act.joints.iter().enumerate() {
            let mut v = qpos[j.qpos_adr] + step[c];
            if let Some([lo, hi]) = act.ranges[c] {
                v = v.clamp(lo, hi);
            }
            qpos[j.qpos_adr] = v;
        }
    }
    Ok(worst)
}

/// Frames from poses: foot positions by FK, velocities by central differences.
fn assemble(
    robot: &Robot,
    dynamics: &mut Dynamics<&sim::mujoco_rs::prelude::MjModel>,
    poses: &[Vec<f64>],
    cfg: &RetargetConfig,
    source: &str,
) -> MotionClip {
    let dt = 1.0 / cfg.fps;
    let n = poses.len();
    let mut quats: Vec<UnitQuaternion<f64>> = poses
        .iter()
        .map(|q| UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[4], q[5], q[6])))
        .collect();
    // One hemisphere, so differences and interpolation take the short way.
    for k in 1..n {
        if quats[k].coords.dot(&quats[k - 1].coords) < 0.0 {
            quats[k] = UnitQuaternion::new_unchecked(-quats[k].into_inner());
        }
    }
    let feet_b: Vec<Vec<Vector3<f64>>> = poses
        .iter()
        .zip(&quats)
        .map(|(q, r)| {
            dynamics.set_qpos(q).expect("a solved pose is valid");
            let base = Vector3::new(q[0], q[1], q[2]);
            robot
                .feet
                .iter()
                .map(|f| r.inverse() * (Vector3::from(dynamics.point_position(f.point)) - base))
                .collect()
        })
        .collect();
    let neighbours = |k: usize| (k.saturating_sub(1), (k + 1).min(n - 1));
    let mut frames = Vec::with_capacity(n);
    for k in 0..n {
        let (a, b) = neighbours(k);
        let h = (b - a) as f64 * dt;
        let q = &poses[k];
        let inv = quats[k].inverse();
        let v_w = (Vector3::new(poses[b][0], poses[b][1], poses[b][2])
            - Vector3::new(poses[a][0], poses[a][1], poses[a][2]))
            / h;
        let w_w = (quats[b] * quats[a].inverse()).scaled_axis() / h;
        let mut f = Vec::new();
        f.extend_from_slice(&q[..3]);
        f.extend_from_slice(&[quats[k].w, quats[k].i, quats[k].j, quats[k].k]);
        f.extend(robot.joints.iter().map(|j| q[j.qpos_adr]));
        f.extend(feet_b[k].iter().flat_map(|p| [p.x, p.y, p.z]));
        f.extend((inv * v_w).iter());
        f.extend((inv * w_w).iter());
        f.extend(robot.joints.iter().map(|j| (poses[b][j.qpos_adr] - poses[a][j.qpos_adr]) / h));
        f.extend((0..robot.feet.len()).flat_map(|i| {
            let d = (feet_b[b][i] - feet_b[a][i]) / h;
            [d.x, d.y, d.z]
        }));
        frames.push(f);
    }
    MotionClip {
        loop_mode: cfg.loop_mode,
        frame_duration: dt,
        motion_weight: cfg.motion_weight,
        joints: robot.joints.iter().map(|j| j.name.clone()).collect(),
        feet: robot.feet.iter().map(|f| f.name.clone()).collect(),
        source: source.to_string(),
        frames,
    }
}

/// Keypoints (27, in the source convention) that retarget to the base pose (`pos`, `q`) and
/// foot targets `soles` (FL, FR, RL, RR, world) under a config with absolute toe targets
/// (`hip_relative` off): what a synthetic gait or a test writes.
pub fn keypoints_for(
    pos: Vector3<f64>,
    q: UnitQuaternion<f64>,
    soles: &[Vector3<f64>; 4],
    cfg: &RetargetConfig,
) -> Vec<[f64; 3]> {
    let mid = pos - Vector3::from(cfg.root_offset);
    let half_body = q * Vector3::new(0.2, 0.0, 0.0);
    let mut kp = vec![mid; KEYPOINTS];
    // neck − pelvis + forward_offset points along the base's x axis.
    kp[cfg.pelvis] = mid - half_body + Vector3::from(cfg.forward_offset) * 0.5;
    kp[cfg.neck] = mid + half_body - Vector3::from(cfg.forward_offset) * 0.5;
    // Hips: left ones to the base's +y, right ones to −y, at the base's height.
    let sides = [1.0, -1.0, 1.0, -1.0];
    let fore_aft = [0.2, 0.2, -0.2, -0.2];
    let head = heading(&q);
    for k in 0..4 {
        kp[cfg.hips[k]] = mid + q * Vector3::new(fore_aft[k], 0.1 * sides[k], 0.0);
        kp[cfg.toes[k]] = soles[k] - head * Vector3::from(cfg.toe_offsets[k]);
    }
    let back = cfg.rotation().inverse();
    kp.iter().map(|p| (back * p / cfg.scale).into()).collect()
}
