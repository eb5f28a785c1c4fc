//! Reference motion: interpolation, retargeting, synthetic gaits, the file format.

use motion::retarget::{RetargetConfig, keypoints_for, parse_keypoints, retarget};
use motion::synth::{Gait, SynthConfig, synth_keypoints};
use motion::{FrameLayout, LoopMode, MotionClip, MotionLibrary};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::{Dynamics, Robot, RobotOptions};

const HUSKY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/husky/husky.xml");

fn husky() -> Robot {
    Robot::load(HUSKY, &RobotOptions::default()).unwrap()
}

fn two_frame_clip() -> MotionClip {
    let layout = FrameLayout { joints: 1, feet: 1 };
    let mut f0 = vec![0.0; layout.len()];
    let mut f1 = vec![0.0; layout.len()];
    f0[3] = 1.0; // identity
    let yaw = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
    f1[3..7].copy_from_slice(&[yaw.w, yaw.i, yaw.j, yaw.k]);
    f0[0] = 0.0;
    f1[0] = 1.0;
    f0[7] = -0.4;
    f1[7] = 0.6;
    MotionClip {
        loop_mode: LoopMode::Clamp,
        frame_duration: 0.1,
        motion_weight: 1.0,
        joints: vec!["j".into()],
        feet: vec!["f".into()],
        source: "test".into(),
        frames: vec![f0, f1],
    }
}

#[test]
fn frames_interpolate_linearly_and_quaternions_slerp() {
    let lib = MotionLibrary::new(vec![two_frame_clip()], &["j".into()], &["f".into()]).unwrap();
    let f = lib.frame_at(0, 0.025);
    assert!((f[0] - 0.25).abs() < 1e-12);
    assert!((f[7] - (-0.15)).abs() < 1e-12);
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(f[3], f[4], f[5], f[6]));
    let (_, _, yaw) = q.euler_angles();
    assert!((yaw - std::f64::consts::FRAC_PI_8).abs() < 1e-12, "slerp a quarter of 90°: {yaw}");
    // Clamp holds the ends.
    assert_eq!(lib.frame_at(0, 5.0), lib.clips[0].frames[1]);
    assert_eq!(lib.frame_at(0, -1.0), lib.clips[0].frames[0]);
    let wrong = MotionLibrary::new(vec![two_frame_clip()], &["k".into()], &["f".into()]).unwrap_err();
    assert!(wrong.contains("Joints"), "{wrong}");
}

#[test]
fn retargeting_recovers_known_joint_angles() {
    let robot = husky();
    let cfg = RetargetConfig::default();
    let stand = robot.keyframe("stand").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut d = Dynamics::new(&robot);
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    for k in 0..5 {
        // Known angles near the stand pose (passive joints at 0), a base pose, and the soles
        // they put where: forward kinematics.
        let mut q = stand.clone();
        for j in robot.joints.iter().filter(|j| j.actuated) {
            q[j.qpos_adr] += rng.gen_range(-0.25..0.25);
        }
        let base = UnitQuaternion::from_euler_angles(0.05 * k as f64, -0.1, 0.3 * k as f64);
        q[0] = 0.1 * k as f64;
        q[3..7].copy_from_slice(&[base.w, base.i, base.j, base.k]);
        d.set_qpos(&q).unwrap();
        let soles: Vec<Vector3<f64>> =
            robot.feet.iter().map(|f| Vector3::from(d.point_position(f.point))).collect();
        frames.push(keypoints_for(Vector3::new(q[0], q[1], q[2]), base, &soles.try_into().unwrap(), &cfg));
        truth.push(q);
    }
    let clip = retarget(&robot, &frames, &cfg, "fk test").unwrap();
    for (f, q) in clip.frames.iter().zip(&truth) {
        for (k, j) in robot.joints.iter().enumerate() {
            let got = f[FrameLayout::JOINT_POS + k];
            assert!((got - q[j.qpos_adr]).abs() < 1e-5, "{}: {got} vs {}", j.name, q[j.qpos_adr]);
        }
        for i in 0..7 {
            assert!((f[i] - q[i]).abs() < 1e-9 || (i >= 3 && (f[i] + q[i]).abs() < 1e-9));
        }
    }
}

#[test]
fn synthetic_trot_retargets_to_a_valid_walking_clip() {
    let robot = husky();
    let rcfg = RetargetConfig::default();
    let scfg = SynthConfig { gait: Gait::Trot, speed: 1.0, duration: 1.0, ..Default::default() };
    let kp = synth_keypoints(&robot, &scfg, &rcfg).unwrap();
    assert_eq!(kp.len(), 61);
    let clip = retarget(&robot, &kp, &rcfg, "synth trot 1.0").unwrap();
    clip.validate().unwrap();
    let l = clip.layout();
    // The base moves at the commanded speed, and diagonal feet alternate in stance.
    let mid = &clip.frames[30];
    let v_b = mid[l.base_lin_vel()];
    assert!((v_b - 1.0).abs() < 1e-6, "base speed {v_b}");
    let lowest = |f: &Vec<f64>, k: usize| f[l.foot_pos() + 3 * k + 2];
    let stance: Vec<bool> = (0..4).map(|k| lowest(mid, k) < lowest(&clip.frames[0], k) + 1e-3).collect();
    assert_eq!(stance[0], stance[3], "trot: FL and RR together");
    assert_eq!(stance[1], stance[2], "trot: FR and RL together");
    // Through the library, states have the discriminator's 51 numbers.
    let names: Vec<String> = robot.joints.iter().map(|j| j.name.clone()).collect();
    let feet: Vec<String> = robot.feet.iter().map(|f| f.name.clone()).collect();
    let lib = MotionLibrary::new(vec![clip.clone()], &names, &feet).unwrap();
    let mut pairs = Vec::new();
    lib.sample_pairs(8, 0.02, &mut rng(), &mut pairs);
    assert_eq!(pairs.len(), 8 * 2 * 51);
    // Round trip through the file.
    let path = std::env::temp_dir().join(format!("imfloco-motion-{}.json", std::process::id()));
    clip.save(&path).unwrap();
    assert_eq!(MotionClip::load(&path).unwrap(), clip);
}

fn rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(2)
}

#[test]
fn bad_inputs_name_the_line_or_frame() {
    let err = parse_keypoints("1, 2, 3\n").unwrap_err();
    assert!(err.contains("line 1") && err.contains("81"), "{err}");
    let row = vec!["0.5"; 81].join(", ");
    let err = parse_keypoints(&format!("{row}\n{row}, x\n")).unwrap_err();
    assert!(err.contains("line 2") && err.contains("'x'"), "{err}");
    assert_eq!(parse_keypoints(&format!("[{row}],\n[{row}]\n")).unwrap().len(), 2);
    let mut clip = two_frame_clip();
    clip.frames[1].pop();
    assert!(clip.validate().unwrap_err().contains("Frames[1]"));
}
