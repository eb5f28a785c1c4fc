//! Worlds: servo torques, the power they report, blow-ups.

use sim::{DomainRandConfig, Power, Robot, RobotOptions, ServoConfig, SimConfig, Worlds};

const ROTOR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/rotor.xml");

#[test]
fn saturated_servo_power_matches_the_scripted_motion() {
    let robot = Robot::load(ROTOR, &RobotOptions { feet: Some(vec![]), passive: vec![] }).unwrap();
    let sim = SimConfig {
        timestep: 0.001,
        decimation: 10,
        kp: 1000.0,
        kd: 0.0,
        torque_limit: 2.0,
        threads: 1,
        ..Default::default()
    };
    let mut worlds = Worlds::new(robot, 1, sim, DomainRandConfig::default(), 0).unwrap();
    let w = &mut worlds.worlds[0];
    let qpos0 = w.dynamics.data().qpos().to_vec();
    w.reset(&qpos0, &[0.0; 7]);
    // Unmeasured (training), the servos' side costs nothing and stays empty.
    w.step_control(&[0.0], 10).unwrap();
    assert_eq!(w.servo.samples, 0);
    w.reset(&qpos0, &[0.0; 7]);
    w.measure_servos();
    // The target is far away: the servo saturates at τ = 2 N·m. With I = 0.002 + 0.01 kg m²
    // and explicit Euler, ω_k = k h τ / I, and the power of step k is τ ω_k.
    let (tau, h, inertia) = (2.0, 0.001, 0.012);
    for step in 0..3 {
        let p = w.step_control(&[100.0], 10).unwrap();
        let mean_k = (0..10).map(|k| (10 * step + k) as f64).sum::<f64>() / 10.0;
        let expected = tau * tau * h / inertia * mean_k;
        for (name, v) in [("abs", p.abs), ("positive", p.positive), ("signed", p.signed)] {
            assert!((v - expected).abs() < 1e-6 * expected, "step {step} {name}: {v} vs {expected}");
        }
        // The servo's side of the same physics steps: the datasheet model at (τ, ω_k).
        let servo = ServoConfig::default();
        let omegas = (0..10).map(|k| (10 * step + k) as f64 * tau * h / inertia);
        let electrical = omegas.clone().map(|w| servo.power(tau, w).electrical).sum::<f64>() / 10.0;
        let s = &w.servo;
        assert!((s.power.electrical - electrical).abs() < 1e-6 * electrical, "step {step}: {s:?}");
        assert_eq!(s.samples, 10);
        assert_eq!(
            s.outside_envelope[0],
            omegas.clone().filter(|&w| !servo.within_envelope(tau, w)).count() as u32
        );
        assert!((s.peak_speed[0] - (10 * step + 9) as f64 * tau * h / inertia).abs() < 1e-9);
    }
    assert!((w.dynamics.data().actuator_force()[0] - tau).abs() < 1e-12);
    // Braking: a target behind reverses the torque; the signed power turns negative.
    let p: Power = w.step_control(&[-100.0], 10).unwrap();
    assert!(p.signed < 0.0 && p.positive == 0.0 && (p.abs + p.signed).abs() < 1e-12);
}

#[test]
fn worlds_reject_bad_settings() {
    let robot = || Robot::load(ROTOR, &RobotOptions { feet: Some(vec![]), passive: vec![] }).unwrap();
    let bad = SimConfig { decimation: 0, ..Default::default() };
    let config_error = |sim: SimConfig| match Worlds::new(robot(), 1, sim, DomainRandConfig::default(), 0) {
        Err(sim::SimError::Config(msg)) => msg,
        other => panic!("expected a config error, got {:?}", other.err()),
    };
    assert!(config_error(bad).contains("sim.decimation"));
    assert!(config_error(SimConfig { kp: -1.0, ..Default::default() }).contains("sim.kp"));
    assert!(matches!(
        Worlds::new(robot(), 0, SimConfig::default(), DomainRandConfig::default(), 0),
        Err(sim::SimError::Worlds(_))
    ));
}

#[test]
fn a_dc_motor_follows_its_torque_speed_line() {
    use sim::servo::Actuator;
    let robot = Robot::load(ROTOR, &RobotOptions { feet: Some(vec![]), passive: vec![] }).unwrap();
    // τ_s = 2 N·m, ω₀ = 5 rad/s, effort limit 3 N·m: forward, τ = 2 (1 − ω/5) while the PD
    // torque (target far ahead) is larger; braking at speed, −min(2 (1 + ω/5), 3).
    let servo =
        ServoConfig { stall_torque: 2.0, stall_current: 1.0, no_load_speed: 5.0, ..Default::default() };
    let sim = SimConfig {
        timestep: 0.001,
        decimation: 1,
        kp: 1000.0,
        kd: 0.0,
        torque_limit: 3.0,
        threads: 1,
        servo,
        actuator: Actuator::DcMotor,
    };
    let mut worlds = Worlds::new(robot, 1, sim.clone(), DomainRandConfig::default(), 0).unwrap();
    let w = &mut worlds.worlds[0];
    let qpos0 = w.dynamics.data().qpos().to_vec();
    w.reset(&qpos0, &[0.0; 7]);
    let (h, inertia) = (0.001, 0.012);
    let mut omega = 0.0;
    for _ in 0..3000 {
        w.step_control(&[100.0], 1).unwrap();
        let tau = 2.0 * (1.0 - omega / 5.0);
        assert!((w.dynamics.data().actuator_force()[0] - tau).abs() < 1e-9, "at ω = {omega}");
        omega += h * tau / inertia; // explicit Euler
        assert!((w.dynamics.data().qvel()[6] - omega).abs() < 1e-9);
    }
    // Past 3000 steps the rotor runs near ω₀ (time constant I ω₀ / τ_s = 0.03 s), never beyond.
    assert!(omega < 5.0 && omega > 4.99, "{omega}");
    w.step_control(&[-100.0], 1).unwrap();
    let braking = w.dynamics.data().actuator_force()[0];
    assert!((braking + 3.0).abs() < 1e-9, "{braking}: the effort limit, not 2 (1 + ω/5) = 4");
    // The ideal servo under the same command saturates at the constant limit.
    let robot = Robot::load(ROTOR, &RobotOptions { feet: Some(vec![]), passive: vec![] }).unwrap();
    let mut ideal =
        Worlds::new(robot, 1, SimConfig { actuator: Actuator::Ideal, ..sim }, DomainRandConfig::default(), 0)
            .unwrap();
    let w = &mut ideal.worlds[0];
    w.reset(&qpos0, &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.0]);
    w.step_control(&[100.0], 1).unwrap();
    assert!((w.dynamics.data().actuator_force()[0] - 3.0).abs() < 1e-9);
}
