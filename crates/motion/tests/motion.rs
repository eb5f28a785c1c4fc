//! Reference motion: interpolation, retargeting, synthetic gaits, the file format.

use motion::retarget::{RetargetConfig, RetargetError, keypoints_for, parse_keypoints, retarget};
use motion::synth::{Gait, SynthConfig, synth_keypoints};
use motion::{FrameLayout, LoopMode, MotionClip, MotionError, MotionLibrary};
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
    assert!(matches!(&wrong, MotionError::Columns { what: "Joints", index: 0, .. }), "{wrong:?}");
    assert!(wrong.to_string().contains("Joints"), "{wrong}");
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
    let (clip, report) = retarget(&robot, &frames, &cfg, "fk test").unwrap();
    assert!(report.max_error() < 1e-6 && report.frames_over == 0, "{}", report.summary());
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
    let (clip, _) = retarget(&robot, &kp, &rcfg, "synth trot 1.0").unwrap();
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
    assert!(matches!(err, RetargetError::Keypoints(_)), "{err:?}");
    let err = err.to_string();
    assert!(err.contains("line 1") && err.contains("81"), "{err}");
    let row = vec!["0.5"; 81].join(", ");
    let err = parse_keypoints(&format!("{row}\n{row}, x\n")).unwrap_err().to_string();
    assert!(err.contains("line 2") && err.contains("'x'"), "{err}");
    assert_eq!(parse_keypoints(&format!("[{row}],\n[{row}]\n")).unwrap().len(), 2);
    let mut clip = two_frame_clip();
    clip.frames[1].pop();
    let err = clip.validate().unwrap_err();
    assert!(matches!(&err, MotionError::Invalid(msg) if msg.contains("Frames[1]")), "{err:?}");
}

/// Keypoints of a trotting dog that is not the husky — longer legs (two 0.24 m segments, hips
/// 0.40 m high), a longer and wider body (hips ±0.25 m fore and aft, ±0.10 m to the sides) —
/// from its own forward kinematics, in the layout of motion_imitation's dog files (27
/// keypoints, y up, 60 fps; pelvis 0, neck 3, hips FL 6, FR 11, RL 16, RR 20, knees, toes FL
/// 10, FR 15, RL 19, RR 23), walking at `speed` m/s along the world heading `yaw` after the
/// files' rotation (`REF_COORD_ROT` about x, then `REF_ROOT_ROT` 0.47π about z). Also returns,
/// per frame, the height of each toe above the ground (0 in stance).
fn trotting_dog(speed: f64, yaw: f64, frames: usize) -> (String, Vec<[f64; 4]>) {
    let (thigh, shank, hip_height, period, duty, lift) = (0.24, 0.24, 0.40, 0.5, 0.6, 0.08);
    let hips = [(0.25, 0.10), (0.25, -0.10), (-0.25, 0.10), (-0.25, -0.10)];
    let phase_offset = [0.0, 0.5, 0.5, 0.0]; // trot: FL with RR, FR with RL
    let (hip_ids, knee_ids, toe_ids) = ([6, 11, 16, 20], [8, 13, 18, 22], [10, 15, 19, 23]);
    let stride = speed * period * duty;
    let to_file =
        nalgebra::Rotation3::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.47 * std::f64::consts::PI)
            .inverse();
    let heading = nalgebra::Rotation3::from_euler_angles(0.0, 0.0, yaw);
    let mut text = String::new();
    let mut contacts = Vec::new();
    for i in 0..frames {
        let t = i as f64 / 60.0;
        let body = Vector3::new(speed * t, 0.0, 0.0);
        let mut kp = vec![body + Vector3::new(-0.3, 0.0, hip_height + 0.06); 27];
        kp[3] = body + Vector3::new(0.3, 0.0, hip_height + 0.04);
        let mut heights = [0.0; 4];
        for k in 0..4 {
            let phase = (t / period + phase_offset[k]).rem_euclid(1.0);
            // Toe relative to its hip, in the body's sagittal plane: stance sweeps it back
            // on the ground, swing brings it forward along a raised arc.
            let (dx, z) = if phase < duty {
                (stride / 2.0 - phase / duty * stride, 0.0)
            } else {
                let s = (phase - duty) / (1.0 - duty);
                (
                    -stride / 2.0 + stride * (1.0 - (std::f64::consts::PI * s).cos()) / 2.0,
                    lift * (std::f64::consts::PI * s).sin(),
                )
            };
            heights[k] = z;
            let hip = body + Vector3::new(hips[k].0, hips[k].1, hip_height);
            let toe = hip + Vector3::new(dx, 0.0, z - hip_height);
            // The knee by the leg's own two-link geometry, bent backwards.
            let reach = (toe - hip).norm();
            assert!(reach < thigh + shank, "the source leg reaches its toe");
            let along = (toe - hip) / reach;
            let a = (thigh * thigh - shank * shank + reach * reach) / (2.0 * reach);
            let h = (thigh * thigh - a * a).sqrt();
            let knee = hip + along * a + Vector3::new(along.z, 0.0, -along.x) * h;
            kp[hip_ids[k]] = hip;
            kp[knee_ids[k]] = knee;
            kp[toe_ids[k]] = toe;
        }
        contacts.push(heights);
        for p in kp {
            let q = to_file * (heading * p);
            text += &format!("{:.5},\t{:.5},\t{:.5},\t", q.x, q.y, q.z);
        }
        text += "\n";
    }
    (text, contacts)
}

#[test]
fn a_dog_of_other_proportions_retargets_with_its_legs_and_its_contact_pattern() {
    let robot = husky();
    let yaw = 0.6;
    let (text, contacts) = trotting_dog(0.8, yaw, 120);
    let frames = parse_keypoints(&text).unwrap();
    let cfg = RetargetConfig::preset("dog").unwrap();
    let (clip, report) = retarget(&robot, &frames, &cfg, "a longer-legged dog").unwrap();
    clip.validate().unwrap();
    assert!(report.max_error() < 2e-3 && report.frames_over == 0, "{}", report.summary());
    let l = clip.layout();
    let m = &robot.model;
    let mut touchdowns = vec![Vec::new(); 4];
    let mut lifted = [false; 4];
    for (i, f) in clip.frames.iter().enumerate() {
        // Every joint inside its range.
        for (k, j) in robot.joints.iter().enumerate() {
            let id = m.name_to_id(sim::mujoco_rs::prelude::MjtObjBase::mjOBJ_JOINT, &j.name).unwrap();
            let [lo, hi] = m.jnt_range()[id];
            assert!(
                !m.jnt_limited()[id] || (lo..=hi).contains(&f[FrameLayout::JOINT_POS + k]),
                "{} at frame {i}",
                j.name
            );
        }
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(f[3], f[4], f[5], f[6]));
        let (roll, pitch, heading) = q.euler_angles();
        assert!(roll.abs() < 1e-9 && pitch.abs() < 0.1, "upright: roll {roll}, pitch {pitch}");
        assert!((heading - yaw).abs() < 0.02, "heading {heading} vs the source's {yaw}");
        // Left feet to the left, front feet to the front (base frame).
        let foot = |k: usize| {
            Vector3::new(f[l.foot_pos() + 3 * k], f[l.foot_pos() + 3 * k + 1], f[l.foot_pos() + 3 * k + 2])
        };
        for (k, (sx, sy)) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)].iter().enumerate() {
            assert!(foot(k).x * sx > 0.05 && foot(k).y * sy > 0.03, "foot {k} at {:?}, frame {i}", foot(k));
        }
        // The source's contact pattern: each foot as high above the ground as the source's
        // toe (scaled), so down exactly when it is down.
        let base = Vector3::new(f[0], f[1], f[2]);
        for k in 0..4 {
            let z = (base + q * foot(k)).z;
            assert!((z - cfg.scale * contacts[i][k]).abs() < 2e-3, "foot {k}, frame {i}: {z} m");
            if z < 1e-3 && lifted[k] {
                touchdowns[k].push(i);
            }
            lifted[k] = z >= 1e-3;
        }
    }
    // A trot: diagonal pairs land together, the two pairs half a period apart.
    assert!(!touchdowns[0].is_empty() && !touchdowns[1].is_empty());
    assert_eq!(touchdowns[0], touchdowns[3], "FL and RR land together");
    assert_eq!(touchdowns[1], touchdowns[2], "FR and RL land together");
    assert_ne!(touchdowns[0], touchdowns[1]);
    // The base travels as the source's body does: 0.8 m/s along its heading.
    let (a, b) = (&clip.frames[0], &clip.frames[119]);
    let travel = Vector3::new(b[0] - a[0], b[1] - a[1], 0.0);
    assert!((travel.norm() / (119.0 / 60.0) - 0.8 * cfg.scale).abs() < 0.01, "{travel:?}");
    assert!((travel.y.atan2(travel.x) - yaw).abs() < 0.01);
}

#[test]
fn a_preset_is_overridden_field_by_field_and_frames_are_cut() {
    let dog = RetargetConfig::preset("dog").unwrap();
    let c = dog.with_overrides("scale = 0.7\nroot_offset = [0.0, 0.0, -0.1]\n").unwrap();
    assert_eq!((c.scale, c.root_offset), (0.7, [0.0, 0.0, -0.1]));
    assert_eq!(RetargetConfig { scale: dog.scale, root_offset: dog.root_offset, ..c }, dog);
    let err = dog.with_overrides("scael = 0.7\n").unwrap_err();
    assert!(matches!(err, RetargetError::Config(_)), "{err:?}");
    let err = err.to_string();
    assert!(err.contains("scael"), "{err}");
    assert_eq!(motion::retarget::frame_range("162..201", 593).unwrap(), 162..201);
    assert_eq!(motion::retarget::frame_range("..10", 593).unwrap(), 0..10);
    assert_eq!(motion::retarget::frame_range("500..", 593).unwrap(), 500..593);
    for bad in ["5..5", "0..600", "a..b", "12"] {
        assert!(motion::retarget::frame_range(bad, 593).is_err(), "{bad}");
    }
}

#[test]
fn keypoints_no_dog_made_fail_unless_asked_to_keep_the_clip() {
    // 40 frames of 27 keypoints drawn uniformly in a 2 m cube: no skeleton the robot can follow.
    let mut r = rng();
    let frames: Vec<Vec<[f64; 3]>> =
        (0..40).map(|_| (0..27).map(|_| [0; 3].map(|_| r.gen_range(-1.0..1.0))).collect()).collect();
    let robot = husky();
    let cfg = RetargetConfig::preset("dog").unwrap();
    let err = retarget(&robot, &frames, &cfg, "noise").unwrap_err();
    assert!(matches!(err, RetargetError::DoesNotFit(_)), "{err:?}");
    let err = err.to_string();
    assert!(err.contains("% of the frames") && err.contains("max_share_over"), "{err}");
    let keep = RetargetConfig { max_share_over: 1.0, ..cfg.clone() };
    let (_, report) = retarget(&robot, &frames, &keep, "noise").unwrap();
    assert!(report.frames_over > 30, "{}", report.summary());
    // A cut's numbers near the integer limit are refused, not wrapped.
    let err = motion::retarget::frame_range("18446744073709551615..", 40).unwrap_err().to_string();
    assert!(err.contains("the clip has frames 0..40"), "{err}");
    // Settings the IK cannot run with are refused, the field named.
    for (bad, field) in [
        (RetargetConfig { ik_iterations: 0, ..cfg.clone() }, "ik_iterations"),
        (RetargetConfig { motion_weight: -1.0, ..cfg.clone() }, "motion_weight"),
        (RetargetConfig { ik_tolerance: f64::NAN, ..cfg.clone() }, "ik_tolerance"),
    ] {
        let err = retarget(&robot, &frames, &bad, "noise").unwrap_err();
        assert!(matches!(err, RetargetError::Config(_)), "{field}: {err:?}");
        assert!(err.to_string().contains(field), "{field}: {err}");
    }
}
