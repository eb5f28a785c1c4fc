//! The bundled husky model and the dynamics extracted from MuJoCo.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::{Dynamics, JointKind, Robot, RobotOptions};

const HUSKY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/husky/husky.xml");

fn husky() -> Robot {
    Robot::load(HUSKY, &RobotOptions::default()).unwrap()
}

/// A random configuration: stand pose plus noise, a random base orientation.
fn random_qpos(robot: &Robot, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut q = robot.keyframe("stand").unwrap();
    for v in q[3..7].iter_mut() {
        *v = rng.gen_range(-1.0..1.0);
    }
    for j in &robot.joints {
        q[j.qpos_adr] += rng.gen_range(-0.4..0.4);
    }
    q
}

#[test]
fn husky_is_described_as_the_paper_states() {
    let r = husky();
    assert!((r.mass() - 6.7).abs() < 0.05, "mass {}", r.mass());
    assert_eq!(r.joints.len(), 16);
    assert!(r.joints.iter().all(|j| j.kind == JointKind::Hinge));
    let (actuated, passive): (Vec<_>, Vec<_>) = r.joints.iter().partition(|j| j.actuated);
    assert_eq!(actuated.len(), 12);
    assert!(passive.iter().all(|j| j.name.ends_with("_passive")));
    let arm = r.armature();
    assert!(passive.iter().all(|j| arm[j.dof_adr] == 0.0), "passive joints carry no rotor inertia");
    assert!(actuated.iter().all(|j| arm[j.dof_adr] > 0.0));
    let feet: Vec<&str> = r.feet.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(feet, ["FL_foot", "FR_foot", "RL_foot", "RR_foot"]);
}

#[test]
fn standing_pose_puts_the_soles_on_the_ground() {
    let r = husky();
    let mut d = Dynamics::new(&r);
    d.set_qpos(&r.keyframe("stand").unwrap()).unwrap();
    for f in &r.feet {
        let z = d.point_position(f.point)[2];
        assert!(z.abs() < 1e-3, "{}: z = {z}", f.name);
    }
}

#[test]
fn foot_jacobian_matches_finite_differences() {
    let r = husky();
    let mut d = Dynamics::new(&r);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let nv = r.nv();
    for _ in 0..5 {
        let q = random_qpos(&r, &mut rng);
        let qd: Vec<f64> = (0..nv).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let eps = 1e-6;
        let shifted = |s: f64| {
            let mut qs = q.clone();
            r.model.integrate_pos(&mut qs, &qd, s);
            qs
        };
        for f in &r.feet {
            d.set_qpos(&q).unwrap();
            let jac = d.point_jacobian(f.point).to_vec();
            let v: Vec<f64> = (0..3).map(|row| (0..nv).map(|k| jac[row * nv + k] * qd[k]).sum()).collect();
            d.set_qpos(&shifted(eps)).unwrap();
            let plus = d.point_position(f.point);
            d.set_qpos(&shifted(-eps)).unwrap();
            let minus = d.point_position(f.point);
            for a in 0..3 {
                let fd = (plus[a] - minus[a]) / (2.0 * eps);
                assert!(
                    (fd - v[a]).abs() < 1e-7,
                    "{} axis {a}: J q̇ = {}, finite difference {fd}",
                    f.name,
                    v[a]
                );
            }
        }
    }
}

#[test]
fn lambda_agrees_with_mujocos_own_factorisation() {
    let r = husky();
    let mut d = Dynamics::new(&r);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20 {
        d.set_qpos(&random_qpos(&r, &mut rng)).unwrap();
        d.factor(None).unwrap();
        for f in &r.feet {
            let ours = d.point_imf(f.point).unwrap().lambda();
            let theirs = d.lambda_via_solve_m(f.point);
            let scale = ours.norm();
            for i in 0..3 {
                for j in 0..3 {
                    assert!(
                        (ours[(i, j)] - theirs[i][j]).abs() < 1e-10 * scale,
                        "{}: {ours} vs {theirs:?}",
                        f.name
                    );
                }
            }
        }
    }
}

#[test]
fn armature_override_equals_a_model_with_that_armature() {
    let r = husky();
    let mut changed = husky();
    let a = 0.013;
    for (i, v) in changed.model.dof_armature_mut().iter_mut().enumerate() {
        if i >= 6 {
            *v = a;
        }
    }
    let q = r.keyframe("stand").unwrap();
    let (mut d1, mut d2) = (Dynamics::new(&r), Dynamics::new(&changed));
    let (mut f1, mut f2) = (Vec::new(), Vec::new());
    d1.set_qpos(&q).unwrap();
    d2.set_qpos(&q).unwrap();
    d1.feet_imf(Some(a), &mut f1).unwrap();
    d2.feet_imf(None, &mut f2).unwrap();
    for (x, y) in f1.iter().zip(&f2) {
        assert!((x.xi - y.xi).abs() < 1e-12 * y.xi, "{} vs {}", x.xi, y.xi);
    }
}

#[test]
fn stand_pose_xi_is_in_range_and_falls_with_armature() {
    let r = husky();
    let mut d = Dynamics::new(&r);
    d.set_qpos(&r.keyframe("stand").unwrap()).unwrap();
    let mut feet = Vec::new();
    let mut last = [1.0; 4];
    for a in [0.0, 0.001, 0.0297, 0.3, 30.0] {
        d.feet_imf(Some(a), &mut feet).unwrap();
        for (k, f) in feet.iter().enumerate() {
            assert!((0.0..1.0).contains(&f.xi));
            assert!(f.xi < last[k], "armature {a}: xi {} not below {}", f.xi, last[k]);
            last[k] = f.xi;
        }
    }
    // With every joint's armature at 1e9, the passive ones included, nothing is mitigated.
    d.feet_imf(Some(1e9), &mut feet).unwrap();
    assert!(feet.iter().all(|f| f.xi < 1e-12));
}

#[test]
fn bad_states_are_errors() {
    let r = husky();
    let mut d = Dynamics::new(&r);
    let mut q = r.keyframe("stand").unwrap();
    assert!(d.set_qpos(&q[..10]).unwrap_err().to_string().contains("nq = 23"));
    q[9] = f64::NAN;
    assert!(d.set_qpos(&q).unwrap_err().to_string().contains("qpos[9]"));
    q[9] = 0.0;
    q[3..7].fill(0.0);
    assert!(d.set_qpos(&q).unwrap_err().to_string().contains("quaternion"));
    assert!(
        r.configuration([0.0; 3], [1.0, 0.0, 0.0, 0.0], &[("FL_elbow".into(), 0.1)])
            .unwrap_err()
            .to_string()
            .contains("unknown joint 'FL_elbow'")
    );
    let missing = Robot::load("no/such/model.xml", &RobotOptions::default()).unwrap_err().to_string();
    assert!(missing.contains("no/such/model.xml"), "{missing}");
    let no_foot = Robot::load(HUSKY, &RobotOptions { feet: Some(vec!["FL_hand".into()]), passive: vec![] })
        .unwrap_err()
        .to_string();
    assert!(no_foot.contains("FL_hand"), "{no_foot}");
}
