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
    assert!(
        Worlds::new(robot(), 1, bad, DomainRandConfig::default(), 0).unwrap_err().contains("sim.decimation")
    );
    let bad = SimConfig { kp: -1.0, ..Default::default() };
    assert!(Worlds::new(robot(), 1, bad, DomainRandConfig::default(), 0).unwrap_err().contains("sim.kp"));
    assert!(Worlds::new(robot(), 0, SimConfig::default(), DomainRandConfig::default(), 0).is_err());
}
