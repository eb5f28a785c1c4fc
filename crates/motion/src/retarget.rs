//! Retargeting keypoint trajectories to a robot (after Peng et al. 2020, as the paper did):
//! the base pose from pelvis, neck and hips, toe targets, damped least-squares IK on the
//! robot's MuJoCo model, and finite-difference velocities.
//!
//! Input: the motion_imitation text format — one frame per line, 27 keypoints × 3 floats
//! (commas, spaces or brackets between them), at `fps` frames per second.

use crate::format::{LoopMode, MotionClip};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use sim::{Dynamics, Robot};

/// Keypoints per frame in the motion_imitation format.
pub const KEYPOINTS: usize = 27;

/// How keypoints map to the robot; `Default`: motion_imitation's dog mapping (its A1 config),
/// with legs in imfloco's order FL, FR, RL, RR.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RetargetConfig {
    pub pelvis: usize,
    pub neck: usize,
    /// Hip (shoulder) keypoints, FL, FR, RL, RR.
    pub hips: [usize; 4],
    /// Toe keypoints, FL, FR, RL, RR.
    pub toes: [usize; 4],
    /// Keypoints are scaled by this, then rotated by `rotation_xyz` (Euler angles, rad).
    pub scale: f64,
    pub rotation_xyz: [f64; 3],
    /// Offset of the base from the pelvis–neck midpoint, in the base frame, m.
    pub root_offset: [f64; 3],
    /// Offset of each foot target from its toe keypoint, in the base frame, m.
    pub toe_offsets: [[f64; 3]; 4],
    pub fps: f64,
    pub ik_iterations: usize,
    pub ik_damping: f64,
    /// IK stops when every foot is this close to its target, m.
    pub ik_tolerance: f64,
    pub loop_mode: LoopMode,
    pub motion_weight: f64,
}

impl Default for RetargetConfig {
    fn default() -> Self {
        Self {
            pelvis: 0,
            neck: 3,
            hips: [16, 6, 20, 11],
            toes: [19, 10, 23, 15],
            scale: 0.825,
            rotation_xyz: [std::f64::consts::FRAC_PI_2, 0.0, 0.0],
            root_offset: [0.0, 0.0, 0.0],
            toe_offsets: [[0.0; 3]; 4],
            fps: 60.0,
            ik_iterations: 300,
            ik_damping: 0.02,
            ik_tolerance: 1e-6,
            loop_mode: LoopMode::Wrap,
            motion_weight: 1.0,
        }
    }
}

impl RetargetConfig {
    /// The rotation applied to (scaled) keypoints.
    pub fn rotation(&self) -> Rotation3<f64> {
        let [x, y, z] = self.rotation_xyz;
        Rotation3::from_euler_angles(x, y, z)
    }
}

/// Parses keypoint frames; each non-empty line must hold 81 numbers.
pub fn parse_keypoints(text: &str) -> Result<Vec<Vec<[f64; 3]>>, String> {
    let mut frames = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let cleaned: String = line.chars().map(|c| if "[](),;".contains(c) { ' ' } else { c }).collect();
        if cleaned.trim().is_empty() {
            continue;
        }
        let nums: Vec<f64> = cleaned
            .split_whitespace()
            .map(|t| t.parse::<f64>().map_err(|_| format!("line {}: '{t}' is not a number", k + 1)))
            .collect::<Result<_, _>>()?;
        if nums.len() != 3 * KEYPOINTS {
            return Err(format!(
                "line {}: {} numbers, expected {} (27 keypoints × 3)",
                k + 1,
                nums.len(),
                3 * KEYPOINTS
            ));
        }
        if nums.iter().any(|v| !v.is_finite()) {
            return Err(format!("line {}: a value is not finite", k + 1));
        }
        frames.push(nums.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect());
    }
    if frames.len() < 2 {
        return Err(format!("{} frames; a clip needs at least 2", frames.len()));
    }
    Ok(frames)
}

/// Base position and orientation from one frame's (transformed) keypoints.
pub fn base_pose(kp: &[Vector3<f64>], cfg: &RetargetConfig) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let (pelvis, neck) = (kp[cfg.pelvis], kp[cfg.neck]);
    let forward = (neck - pelvis).normalize();
    let front = (kp[cfg.hips[0]] - kp[cfg.hips[1]]).normalize();
    let rear = (kp[cfg.hips[2]] - kp[cfg.hips[3]]).normalize();
    let left_raw = (front + rear) * 0.5;
    let up = forward.cross(&left_raw).normalize();
    let left = up.cross(&forward).normalize();
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[forward, left, up]));
    let q = UnitQuaternion::from_rotation_matrix(&rot);
    let pos = (pelvis + neck) * 0.5 + q * Vector3::from(cfg.root_offset);
    (pos, q)
}

/// Retargets keypoint frames to `robot`: joint angles by IK (passive joints held at 0),
/// foot positions by forward kinematics, velocities by central differences.
pub fn retarget(
    robot: &Robot,
    frames: &[Vec<[f64; 3]>],
    cfg: &RetargetConfig,
    source: &str,
) -> Result<MotionClip, String> {
    if robot.feet.len() != 4 {
        return Err(format!("retargeting maps four toes; the robot has {} feet", robot.feet.len()));
    }
    for (name, idx) in [("pelvis", cfg.pelvis), ("neck", cfg.neck)]
        .into_iter()
        .chain(cfg.hips.iter().chain(&cfg.toes).map(|&i| ("hips/toes", i)))
    {
        if idx >= KEYPOINTS {
            return Err(format!("retarget.{name}: keypoint {idx} does not exist (0..27)"));
        }
    }
    let rot = cfg.rotation();
    let mut dynamics = Dynamics::new(robot);
    let mut qpos = robot.keyframe("stand").unwrap_or_else(|| robot.qpos0());
    let mut poses = Vec::with_capacity(frames.len());
    for (f, frame) in frames.iter().enumerate() {
        let kp: Vec<Vector3<f64>> = frame.iter().map(|p| rot * (Vector3::from(*p) * cfg.scale)).collect();
        let (pos, q) = base_pose(&kp, cfg);
        let targets: Vec<Vector3<f64>> =
            (0..4).map(|k| kp[cfg.toes[k]] + q * Vector3::from(cfg.toe_offsets[k])).collect();
        qpos[..3].copy_from_slice(pos.as_slice());
        qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
        solve_ik(robot, &mut dynamics, &mut qpos, &targets, cfg).map_err(|e| format!("frame {f}: {e}"))?;
        poses.push(qpos.clone());
    }
    Ok(assemble(robot, &mut dynamics, &poses, cfg, source))
}

/// Largest change of a joint angle in one IK iteration, rad.
const MAX_IK_STEP: f64 = 0.2;

/// Damped least squares on the actuated joints: `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`, clamped to the
/// joint ranges, until every foot is within the tolerance.
fn solve_ik(
    robot: &Robot,
    dynamics: &mut Dynamics<&sim::mujoco_rs::prelude::MjModel>,
    qpos: &mut [f64],
    targets: &[Vector3<f64>],
    cfg: &RetargetConfig,
) -> Result<(), String> {
    let m = &robot.model;
    let joints: Vec<&sim::Joint> = robot.joints.iter().filter(|j| j.actuated).collect();
    for j in robot.joints.iter().filter(|j| !j.actuated) {
        qpos[j.qpos_adr] = 0.0;
    }
    let ranges: Vec<Option<[f64; 2]>> = joints
        .iter()
        .map(|j| {
            let id = m
                .name_to_id(sim::mujoco_rs::prelude::MjtObjBase::mjOBJ_JOINT, &j.name)
                .expect("a model joint");
            m.jnt_limited()[id].then(|| m.jnt_range()[id])
        })
        .collect();
    let nv = robot.nv();
    let nf = targets.len();
    let mut worst = f64::INFINITY;
    for _ in 0..cfg.ik_iterations {
        dynamics.set_qpos(qpos).map_err(|e| e.to_string())?;
        let mut e = DVector::zeros(3 * nf);
        let mut jac = DMatrix::zeros(3 * nf, joints.len());
        worst = 0.0f64;
        for (k, foot) in robot.feet.iter().enumerate() {
            let p = Vector3::from(dynamics.point_position(foot.point));
            let err = targets[k] - p;
            worst = worst.max(err.norm());
            e.rows_mut(3 * k, 3).copy_from(&err);
            let full = dynamics.point_jacobian(foot.point);
            for (c, j) in joints.iter().enumerate() {
                for r in 0..3 {
                    jac[(3 * k + r, c)] = full[r * nv + j.dof_adr];
                }
            }
        }
        if worst < cfg.ik_tolerance {
            return Ok(());
        }
        let lambda2 = cfg.ik_damping * cfg.ik_damping;
        let jjt = &jac * jac.transpose() + DMatrix::identity(3 * nf, 3 * nf) * lambda2;
        let mut step = jac.transpose() * jjt.cholesky().ok_or("IK: singular system")?.solve(&e);
        // Small steps keep the iteration on the branch it started on (knees stay bent).
        let largest = step.amax();
        if largest > MAX_IK_STEP {
            step *= MAX_IK_STEP / largest;
        }
        for (c, j) in joints.iter().enumerate() {
            let mut v = qpos[j.qpos_adr] + step[c];
            if let Some([lo, hi]) = ranges[c] {
                v = v.clamp(lo, hi);
            }
            qpos[j.qpos_adr] = v;
        }
    }
    // Unreachable targets end at the closest reachable pose; report only gross failures.
    if worst > 0.02 {
        let angles: Vec<String> =
            joints.iter().map(|j| format!("{} {:.2}", j.name, qpos[j.qpos_adr])).collect();
        Err(format!("IK left a foot {worst:.3} m from its target (joints: {})", angles.join(", ")))
    } else {
        Ok(())
    }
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
/// foot targets `soles` (FL, FR, RL, RR, world): what a synthetic gait or a test writes.
pub fn keypoints_for(
    pos: Vector3<f64>,
    q: UnitQuaternion<f64>,
    soles: &[Vector3<f64>; 4],
    cfg: &RetargetConfig,
) -> Vec<[f64; 3]> {
    let mid = pos - q * Vector3::from(cfg.root_offset);
    let half_body = q * Vector3::new(0.2, 0.0, 0.0);
    let mut kp = vec![mid; KEYPOINTS];
    kp[cfg.pelvis] = mid - half_body;
    kp[cfg.neck] = mid + half_body;
    // Hips: left ones to the base's +y, right ones to −y, at the base's height.
    let sides = [1.0, -1.0, 1.0, -1.0];
    let fore_aft = [0.2, 0.2, -0.2, -0.2];
    for k in 0..4 {
        kp[cfg.hips[k]] = mid + q * Vector3::new(fore_aft[k], 0.1 * sides[k], 0.0);
        kp[cfg.toes[k]] = soles[k] - q * Vector3::from(cfg.toe_offsets[k]);
    }
    let back = cfg.rotation().inverse();
    kp.iter().map(|p| (back * p / cfg.scale).into()).collect()
}
