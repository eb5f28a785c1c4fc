//! The URDF loader keeps the dynamics as written. Checked against an independent forward
//! kinematics of the URDF written here: link positions, total mass, and the kinetic energy
//! ½ q̇ᵀ H q̇ against Σ ½ m |v_com|² + ½ ωᵀ I ω by finite differences of that kinematics.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::mujoco_rs::prelude::*;
use sim::{Dynamics, FramePoint, Robot, RobotOptions};
use std::collections::HashMap;

const QUIRKY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/quirky_leg.urdf");

/// A link's parent: parent link, joint origin, axis, movable, joint name.
type RefParent = (usize, Isometry3<f64>, Vector3<f64>, bool, String);

/// An independent reading of the URDF: per link its parent joint and inertial.
struct RefLink {
    parent: Option<RefParent>,
    inertial: Option<(Isometry3<f64>, f64, Matrix3<f64>)>,
}

fn parse(text: &str) -> (Vec<String>, Vec<RefLink>) {
    let doc = roxmltree::Document::parse(text).unwrap();
    let nums = |s: Option<&str>, d: [f64; 3]| -> Vector3<f64> {
        s.map(|s| {
            let v: Vec<f64> = s.split_whitespace().map(|t| t.parse().unwrap()).collect();
            Vector3::new(v[0], v[1], v[2])
        })
        .unwrap_or(Vector3::from(d))
    };
    let origin = |n: roxmltree::Node| -> Isometry3<f64> {
        match n.children().find(|c| c.has_tag_name("origin")) {
            None => Isometry3::identity(),
            Some(o) => {
                let (xyz, rpy) = (nums(o.attribute("xyz"), [0.0; 3]), nums(o.attribute("rpy"), [0.0; 3]));
                let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rpy.z)
                    * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rpy.y)
                    * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rpy.x);
                Isometry3::from_parts(Translation3::from(xyz), r)
            }
        }
    };
    let names: Vec<String> = doc
        .descendants()
        .filter(|n| n.has_tag_name("link"))
        .map(|n| n.attribute("name").unwrap().to_string())
        .collect();
    let idx: HashMap<&str, usize> = names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
    let mut links: Vec<RefLink> = doc
        .descendants()
        .filter(|n| n.has_tag_name("link"))
        .map(|l| RefLink {
            parent: None,
            inertial: l.children().find(|c| c.has_tag_name("inertial")).map(|i| {
                let m: f64 = i
                    .children()
                    .find(|c| c.has_tag_name("mass"))
                    .unwrap()
                    .attribute("value")
                    .unwrap()
                    .parse()
                    .unwrap();
                let t = i.children().find(|c| c.has_tag_name("inertia")).unwrap();
                let g = |k: &str| t.attribute(k).unwrap().parse::<f64>().unwrap();
                let inertia = Matrix3::new(
                    g("ixx"),
                    g("ixy"),
                    g("ixz"),
                    g("ixy"),
                    g("iyy"),
                    g("iyz"),
                    g("ixz"),
                    g("iyz"),
                    g("izz"),
                );
                (origin(i), m, inertia)
            }),
        })
        .collect();
    for j in doc.descendants().filter(|n| n.has_tag_name("joint")) {
        let link_of =
            |tag: &str| idx[j.children().find(|c| c.has_tag_name(tag)).unwrap().attribute("link").unwrap()];
        let axis = nums(
            j.children().find(|c| c.has_tag_name("axis")).and_then(|a| a.attribute("xyz")),
            [1.0, 0.0, 0.0],
        );
        let movable = j.attribute("type") != Some("fixed");
        links[link_of("child")].parent = Some((
            link_of("parent"),
            origin(j),
            axis.normalize(),
            movable,
            j.attribute("name").unwrap().into(),
        ));
    }
    (names, links)
}

/// World pose of every link for a base pose and joint angles (by joint name).
fn fk(links: &[RefLink], base: Isometry3<f64>, q: &HashMap<String, f64>) -> Vec<Isometry3<f64>> {
    fn pose(k: usize, links: &[RefLink], base: &Isometry3<f64>, q: &HashMap<String, f64>) -> Isometry3<f64> {
        match &links[k].parent {
            None => *base,
            Some((p, o, axis, movable, name)) => {
                let joint = if *movable {
                    UnitQuaternion::from_scaled_axis(axis * q[name])
                } else {
                    UnitQuaternion::identity()
                };
                pose(*p, links, base, q) * o * Isometry3::from_parts(Translation3::identity(), joint)
            }
        }
    }
    (0..links.len()).map(|k| pose(k, links, &base, q)).collect()
}

fn load() -> Robot {
    Robot::load(QUIRKY, &RobotOptions::default()).unwrap()
}

#[test]
fn plain_mujoco_rejects_this_urdf_but_our_loader_keeps_it() {
    assert!(
        MjModel::from_xml(QUIRKY).is_err(),
        "MuJoCo's own importer accepted it: the test robot is not quirky enough"
    );
    let robot = load();
    assert_eq!(robot.joint_names(), vec!["hip_roll", "hip_pitch", "knee"]);
    assert_eq!(robot.feet.len(), 1);
    assert_eq!(robot.feet[0].name, "foot");
    assert!(robot.warnings.iter().any(|w| w.contains("thigh.stl")), "{:?}", robot.warnings);
    assert!(robot.frame("imu").is_some(), "fixed-joint links stay as frames");
}

#[test]
fn total_mass_and_link_frames_match_the_urdf() {
    let robot = load();
    let (names, links) = parse(&std::fs::read_to_string(QUIRKY).unwrap());
    let mass: f64 = links.iter().filter_map(|l| l.inertial.as_ref().map(|i| i.1)).sum();
    assert!((robot.mass() - mass).abs() < 1e-12, "{} vs {mass}", robot.mass());
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut dynamics = Dynamics::new(&robot);
    for _ in 0..20 {
        let q: HashMap<String, f64> =
            robot.joint_names().iter().map(|n| (n.to_string(), rng.gen_range(-1.5..1.5))).collect();
        let pos = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(0.0..1.0)];
        let quat = UnitQuaternion::from_scaled_axis(Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ));
        let joints: Vec<(String, f64)> = q.iter().map(|(k, v)| (k.clone(), *v)).collect();
        dynamics
            .set_qpos(&robot.configuration(pos, [quat.w, quat.i, quat.j, quat.k], &joints).unwrap())
            .unwrap();
        let base = Isometry3::from_parts(Translation3::new(pos[0], pos[1], pos[2]), quat);
        let poses = fk(&links, base, &q);
        for (k, name) in names.iter().enumerate() {
            // Folded massless links have no body of their own; every other link is a frame.
            let Some(f) = robot.frame(name) else { continue };
            let FramePoint::Body(b) = f.point else { panic!("{name} is a site") };
            let got = Vector3::from(dynamics.data().xpos()[b]);
            assert!(
                (got - poses[k].translation.vector).norm() < 1e-12,
                "{name}: {got} vs {}",
                poses[k].translation.vector
            );
        }
    }
}

#[test]
fn kinetic_energy_from_h_matches_the_urdf_links() {
    let robot = load();
    let (_, links) = parse(&std::fs::read_to_string(QUIRKY).unwrap());
    let names = robot.joint_names().iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut dynamics = Dynamics::new(&robot);
    let nv = robot.nv();
    for _ in 0..10 {
        let q0: Vec<f64> = names.iter().map(|_| rng.gen_range(-1.2..1.2)).collect();
        let qd: Vec<f64> = (0..nv).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let pos = Vector3::new(0.1, -0.2, 0.5);
        let quat = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 0.7));
        // MuJoCo's free joint: world-frame linear velocity, body-frame angular velocity.
        let state_at = |t: f64| {
            let base = Isometry3::from_parts(
                Translation3::from(pos + Vector3::new(qd[0], qd[1], qd[2]) * t),
                quat * UnitQuaternion::from_scaled_axis(Vector3::new(qd[3], qd[4], qd[5]) * t),
            );
            let q: HashMap<String, f64> =
                names.iter().enumerate().map(|(i, n)| (n.clone(), q0[i] + qd[6 + i] * t)).collect();
            fk(&links, base, &q)
        };
        let eps = 1e-5;
        let (before, now, after) = (state_at(-eps), state_at(0.0), state_at(eps));
        let mut energy = 0.0;
        for (k, l) in links.iter().enumerate() {
            let Some((o, m, inertia)) = &l.inertial else { continue };
            let com = |p: &Isometry3<f64>| (p * o).translation.vector;
            let v = (com(&after[k]) - com(&before[k])) / (2.0 * eps);
            let dr = (after[k] * o).rotation * (before[k] * o).rotation.inverse();
            let w = dr.scaled_axis() / (2.0 * eps);
            let r = (now[k] * o).rotation.to_rotation_matrix();
            let iw = r * inertia * r.transpose();
            energy += 0.5 * m * v.norm_squared() + 0.5 * w.dot(&(iw * w));
        }
        let joints: Vec<(String, f64)> = names.iter().cloned().zip(q0.iter().copied()).collect();
        dynamics
            .set_qpos(&robot.configuration(pos.into(), [quat.w, quat.i, quat.j, quat.k], &joints).unwrap())
            .unwrap();
        let h = dynamics.mass_matrix().to_vec();
        let from_h: f64 =
            0.5 * (0..nv).map(|i| (0..nv).map(|j| qd[i] * h[i * nv + j] * qd[j]).sum::<f64>()).sum::<f64>();
        assert!((from_h - energy).abs() < 1e-8 * energy, "½q̇ᵀHq̇ = {from_h}, links: {energy}");
    }
}

#[test]
fn urdf_errors_name_the_file_and_the_element() {
    let dir = std::env::temp_dir().join(format!("imfloco-urdf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("bad_xml.urdf", "<robot><link name=\"a\">", "not well-formed"),
        (
            "two_roots.urdf",
            "<robot name=\"r\"><link name=\"a\"/><link name=\"b\"/></robot>",
            "several root links",
        ),
        (
            "bad_mass.urdf",
            "<robot name=\"r\"><link name=\"a\"><inertial><mass value=\"heavy\"/></inertial></link></robot>",
            "link 'a'",
        ),
        (
            "unknown_link.urdf",
            "<robot name=\"r\"><link name=\"a\"><inertial><mass value=\"1\"/><inertia ixx=\"1\" iyy=\"1\" izz=\"1\"/></inertial></link><joint name=\"j\" type=\"revolute\"><parent link=\"a\"/><child link=\"zz\"/></joint></robot>",
            "joint 'j': <child> names unknown link 'zz'",
        ),
        ("massless.urdf", "<robot name=\"r\"><link name=\"a\"/></robot>", "no mass"),
    ];
    for (file, text, needle) in cases {
        let path = dir.join(file);
        std::fs::write(&path, text).unwrap();
        let err = Robot::load(&path, &RobotOptions::default()).unwrap_err();
        assert!(matches!(err, sim::SimError::Urdf { .. }), "{file}: {err:?}");
        let err = err.to_string();
        assert!(err.contains(file) && err.contains(needle), "{file}: {err}");
    }
}
