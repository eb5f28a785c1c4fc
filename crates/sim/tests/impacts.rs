//! Touchdowns: the model's impact losses against cases with an analytic answer, and what
//! MuJoCo's contact did.

use sim::{DomainRandConfig, Robot, RobotOptions, SimConfig, Worlds};

fn data(name: &str) -> String {
    format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// One world of the model at 1 ms physics steps, 10 a control step.
fn one_world(model: &str) -> Worlds {
    let robot = Robot::load(data(model), &RobotOptions::default()).unwrap();
    let sim = SimConfig { timestep: 0.001, decimation: 10, threads: 1, ..Default::default() };
    Worlds::new(robot, 1, sim, DomainRandConfig::default(), 0).unwrap()
}

/// Drops the model from rest and returns its first touchdown (window: 20 physics steps).
fn first_touchdown(model: &str) -> sim::impacts::Touchdown {
    let mut worlds = one_world(model);
    let Worlds { robot, worlds, .. } = &mut worlds;
    let w = &mut worlds[0];
    let (qpos, qvel) = (w.dynamics.data().qpos().to_vec(), vec![0.0; robot.nv()]);
    w.reset(&qpos, &qvel);
    w.track_impacts(robot, 20, 10);
    for _ in 0..100 {
        w.step_control(&[], 10).unwrap();
        if let Some(t) = w.take_touchdowns().first() {
            return *t;
        }
    }
    panic!("{model}: no touchdown in 1 s");
}

#[test]
fn a_ball_loses_half_m_v_squared() {
    // Falling 0.25 m from rest: v⁻ = √(2 g 0.25) (to the step), Λ = m I at the centre of mass.
    let t = first_touchdown("ball.xml");
    let m = 2.0;
    assert!((t.speed - (2.0 * 9.81 * 0.25_f64).sqrt()).abs() < 0.02, "{t:?}");
    assert!((t.normal_speed - t.speed).abs() < 1e-9, "a vertical drop");
    assert!((t.loss_plastic - 0.5 * m * t.speed * t.speed).abs() < 1e-9, "{t:?}");
    assert!((t.loss_locked - t.loss_plastic).abs() < 1e-9, "no joints to lock");
    assert!(t.xi.abs() < 1e-9, "ξ = 0 without joints");
    // MuJoCo's soft contact stops the ball within the 20 ms window: the impulse is about m v⁻
    // (plus m g over the window) and the kinetic energy lost about ½ m v⁻².
    let expected_impulse = m * t.speed + m * 9.81 * 0.02;
    assert!((t.impulse - expected_impulse).abs() < 0.15 * expected_impulse, "{t:?} vs {expected_impulse}");
    assert!((t.kinetic_drop - t.loss_plastic).abs() < 0.15 * t.loss_plastic, "{t:?}");
}

#[test]
fn locking_the_leg_is_the_rigid_leg_and_free_joints_lose_less() {
    // Dropped from rest, the leg does not fold in free fall: both reach the ground in the same
    // posture at the same speed, and the jointed leg's locked-joint loss is the rigid leg's loss.
    let (free, rigid) = (first_touchdown("leg.xml"), first_touchdown("leg_rigid.xml"));
    assert!((free.speed - rigid.speed).abs() < 1e-9, "{free:?} {rigid:?}");
    assert!((free.loss_locked - rigid.loss_plastic).abs() < 1e-9 * rigid.loss_plastic, "{free:?} {rigid:?}");
    assert!((rigid.loss_locked - rigid.loss_plastic).abs() < 1e-9 * rigid.loss_plastic);
    // With its joints free the foot's inertia is smaller (Λ ≤ Λ_L), so the impact removes less.
    // Both hinges turn about y: sideways the foot is as stiff as locked, so one eigenvalue of
    // I − Λ Λ_L⁻¹ is 0 and ξ = det(…) = 0 although the vertical impact is mitigated.
    assert!(free.loss_plastic < 0.9 * free.loss_locked && free.xi.abs() < 1e-9, "{free:?}");
    // What MuJoCo's contact removed lies between the two bounds' orders of magnitude: more than
    // nothing, not more than the body had.
    assert!(free.kinetic_drop > 0.0 && free.kinetic_drop < 0.5 * 3.95 * free.speed * free.speed + 1.0);
}

#[test]
fn measuring_impacts_leaves_the_trajectory_as_it_was() {
    let run = |track: bool| {
        let mut worlds = one_world("leg.xml");
        let Worlds { robot, worlds, .. } = &mut worlds;
        let w = &mut worlds[0];
        if track {
            w.track_impacts(robot, 5, 10);
        }
        let mut touchdowns = 0;
        for _ in 0..60 {
            w.step_control(&[], 10).unwrap();
            touchdowns += w.take_touchdowns().len();
        }
        (w.dynamics.data().qpos().to_vec(), w.dynamics.data().qvel().to_vec(), touchdowns)
    };
    let (a, b) = (run(false), run(true));
    assert_eq!((&a.0, &a.1), (&b.0, &b.1), "bit for bit");
    assert!(a.2 == 0 && b.2 >= 1, "touchdowns: {} untracked, {} tracked", a.2, b.2);
}

#[test]
fn a_short_hop_is_a_touchdown_only_after_the_minimum_air_time() {
    // Resting on the ground, kicked up at 0.3 m/s: 2 v / g = 61 ms in the air.
    let hop = |min_air: usize| {
        let mut worlds = one_world("ball.xml");
        let Worlds { robot, worlds, .. } = &mut worlds;
        let w = &mut worlds[0];
        let mut qpos = w.dynamics.data().qpos().to_vec();
        qpos[2] = 0.0499;
        w.reset(&qpos, &[0.0, 0.0, 0.3, 0.0, 0.0, 0.0]);
        w.track_impacts(robot, 5, min_air);
        (0..30)
            .map(|_| {
                w.step_control(&[], 10).unwrap();
                w.take_touchdowns().len()
            })
            .sum::<usize>()
    };
    assert_eq!(hop(10), 1, "a 61 ms hop is a touchdown at a 10 ms minimum");
    assert_eq!(hop(100), 0, "and not at 100 ms");
}

#[test]
fn the_landing_after_a_reset_into_the_air_is_no_touchdown() {
    // A world reset to a state in the air (a new episode's spawn) falls onto the ground: that
    // landing is no step of a gait. A reset that leaves the body on the ground, then a hop, is
    // one touchdown as before.
    let mut worlds = one_world("ball.xml");
    let Worlds { robot, worlds, .. } = &mut worlds;
    let w = &mut worlds[0];
    let mut qpos = w.dynamics.data().qpos().to_vec();
    let count = |w: &mut sim::World, steps: usize| -> usize {
        (0..steps)
            .map(|_| {
                w.step_control(&[], 10).unwrap();
                w.take_touchdowns().len()
            })
            .sum()
    };
    qpos[2] = 0.0499;
    w.reset(&qpos, &[0.0; 6]);
    w.track_impacts(robot, 5, 10);
    qpos[2] = 0.0999;
    w.reset(&qpos, &[0.0; 6]);
    assert_eq!(count(w, 30), 0, "a 5 cm spawn drop");
    qpos[2] = 0.0499;
    w.reset(&qpos, &[0.0, 0.0, 0.3, 0.0, 0.0, 0.0]);
    assert_eq!(count(w, 30), 1, "a hop from the ground after a reset");
    // Measuring from a state in the air (not a reset) counts the first landing, as the drop
    // tests above do.
    qpos[2] = 0.0999;
    w.reset(&qpos, &[0.0; 6]);
    w.track_impacts(robot, 5, 10);
    assert_eq!(count(w, 30), 1, "measuring starts in the air");
}
