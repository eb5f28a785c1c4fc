//! The locomotion environment on hand-set states.

use nalgebra::{UnitQuaternion, Vector3};
use task::LocomotionEnv;
use task::config::{ConfigError, PolicyObservation, RewardConfig, TaskConfig};
use task::metrics::{MetricsAccumulator, Power, StepMetrics, cost_of_transport};
use task::rewards::{self, RewardInputs, RewardTable};

/// The last step's results of an environment.
struct Step<'a> {
    obs: &'a [f32],
    rewards: &'a [f32],
    dones: &'a [bool],
    timeouts: &'a [bool],
}

impl<'a> Step<'a> {
    fn of(env: &'a LocomotionEnv) -> Self {
        Self { obs: env.observations(), rewards: env.rewards(), dones: env.dones(), timeouts: env.timeouts() }
    }
}

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn config(n: usize) -> TaskConfig {
    let mut cfg = TaskConfig::default();
    cfg.robot.model = format!("{ROOT}/models/husky/husky.xml").into();
    cfg.env.num_worlds = n;
    cfg.sim.threads = 2;
    cfg
}

/// A hand-set reward input: standing upright, still, on a zero command.
fn still<'a>(
    zeros: &'a [f64],
    limits: &'a [[f64; 2]],
    contact: &'a [bool],
    air: &'a [f64],
) -> RewardInputs<'a> {
    RewardInputs {
        lin_vel_b: Vector3::zeros(),
        ang_vel_b: Vector3::zeros(),
        gravity_b: Vector3::new(0.0, 0.0, -1.0),
        command: [0.0; 3],
        base_height: 0.33,
        torques: zeros,
        dof_pos: zeros,
        default_dof_pos: zeros,
        dof_acc: zeros,
        soft_limits: limits,
        actions: zeros,
        last_actions: zeros,
        undesired_contacts: 0,
        first_contact: contact,
        air_time: air,
        imf: 0.0,
    }
}

#[test]
fn reward_terms_on_hand_set_states() {
    let c = RewardConfig::default();
    let zeros = [0.0; 16];
    let limits = [[-1.0, 1.0]; 16];
    let (no_contact, air) = ([false; 4], [0.0; 4]);
    let s = still(&zeros, &limits, &no_contact, &air);
    // Standing still on a zero command: no tracking error, nothing to penalise.
    assert_eq!(rewards::tracking_lin_vel(&s, &c), 1.0);
    assert_eq!(rewards::tracking_ang_vel(&s, &c), 1.0);
    assert_eq!(rewards::task_lin_vel(&s, &c), 1.0);
    for f in [
        rewards::lin_vel_z,
        rewards::ang_vel_xy,
        rewards::orientation,
        rewards::dof_pos_limits,
        rewards::stand_still,
    ] {
        assert_eq!(f(&s, &c), 0.0);
    }
    // A known tilt θ about x: gravity in the base frame is (0, −sin θ, −cos θ) rotated, so
    // IsaacLab's flat_orientation_l2 is sin² θ.
    let theta: f64 = 0.3;
    let tilted = RewardInputs {
        gravity_b: UnitQuaternion::from_euler_angles(theta, 0.0, 0.0).inverse()
            * Vector3::new(0.0, 0.0, -1.0),
        ..s.clone()
    };
    assert!((rewards::orientation(&tilted, &c) - theta.sin().powi(2)).abs() < 1e-12);
    // First contact of two feet after 0.8 s and 0.3 s in the air while commanded to walk:
    // (0.8 − 0.5) + (0.3 − 0.5); IsaacLab zeroes it at a planar command ≤ 0.1 m/s.
    let (first, t_air) = ([true, false, true, false], [0.8, 0.6, 0.3, 0.0]);
    let landing =
        RewardInputs { first_contact: &first, air_time: &t_air, command: [0.6, 0.8, 0.0], ..s.clone() };
    assert!((rewards::feet_air_time(&landing, &c) - (0.3 - 0.2)).abs() < 1e-12);
    let standing = RewardInputs { command: [0.06, 0.08, 0.5], ..landing.clone() };
    assert_eq!(rewards::feet_air_time(&standing, &c), 0.0);
    // Tracking error 0.5 m/s in x: Table I's exp(−e²/σ²) and eq. 15's exp(−|e|).
    let moving =
        RewardInputs { lin_vel_b: Vector3::new(1.5, 0.0, 0.0), command: [1.0, 0.0, 0.0], ..s.clone() };
    assert!((rewards::tracking_lin_vel(&moving, &c) - (-0.25f64 / 0.25).exp()).abs() < 1e-12);
    assert!((rewards::task_lin_vel(&moving, &c) - (-0.5f64).exp()).abs() < 1e-12);
    // legged_gym's kernel for the AMP task reward: exp(−0.5² / 0.25) = e⁻¹.
    let squared = task::config::RewardConfig { task_tracking_sigma: Some(0.25), ..c.clone() };
    assert!((rewards::task_lin_vel(&moving, &squared) - (-1.0f64).exp()).abs() < 1e-12);
    let turning =
        RewardInputs { ang_vel_b: Vector3::new(0.0, 0.0, 0.7), command: [0.0, 0.0, 0.2], ..s.clone() };
    assert!((rewards::task_ang_vel(&turning, &squared) - (-1.0f64).exp()).abs() < 1e-12);
    assert!((rewards::task_ang_vel(&turning, &c) - (-0.5f64).exp()).abs() < 1e-12);
    // A joint 0.2 rad past its soft upper limit.
    let mut q = [0.0; 16];
    q[3] = 1.2;
    let over = RewardInputs { dof_pos: &q, ..s.clone() };
    assert!((rewards::dof_pos_limits(&over, &c) - 0.2).abs() < 1e-12);
}

/// IsaacLab's `_l2` terms are sums of squares (isaaclab/envs/mdp/rewards.py:
/// `joint_torques_l2`, `joint_acc_l2`, `action_rate_l2`, `lin_vel_z_l2`, `ang_vel_xy_l2`) and
/// `undesired_contacts` counts bodies; hand-computed values.
#[test]
fn reward_terms_follow_isaaclab_definitions() {
    let c = RewardConfig::default();
    let zeros = [0.0; 16];
    let limits = [[-1.0, 1.0]; 16];
    let (no_contact, air) = ([false; 4], [0.0; 4]);
    let s = still(&zeros, &limits, &no_contact, &air);
    let tau = [1.0, -2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5];
    let mut acc = [0.0; 16];
    acc[0] = 10.0;
    acc[15] = -20.0;
    let (a, a_prev) = ([0.5; 12], [0.25; 12]);
    let r = RewardInputs {
        torques: &tau,
        dof_acc: &acc,
        actions: &a,
        last_actions: &a_prev,
        lin_vel_b: Vector3::new(0.0, 0.0, -0.3),
        ang_vel_b: Vector3::new(0.4, -0.3, 2.0),
        undesired_contacts: 3,
        ..s.clone()
    };
    assert!((rewards::torques(&r, &c) - (1.0 + 4.0 + 9.0 + 0.25)).abs() < 1e-12);
    assert!((rewards::dof_acc(&r, &c) - (100.0 + 400.0)).abs() < 1e-9);
    assert!((rewards::action_rate(&r, &c) - 12.0 * 0.0625).abs() < 1e-12);
    assert!((rewards::lin_vel_z(&r, &c) - 0.09).abs() < 1e-12);
    assert!((rewards::ang_vel_xy(&r, &c) - 0.25).abs() < 1e-12);
    assert_eq!(rewards::collision(&r, &c), 3.0);
}

#[test]
fn reward_table_drops_zero_weights_and_scales_by_dt() {
    let mut c = RewardConfig::default();
    c.weights.insert("torques".into(), 0.0);
    c.weights.insert("imf".into(), 0.15);
    let t = RewardTable::new(&c, 0.02);
    assert!(!t.names().contains(&"torques"));
    assert!(t.uses_imf());
    let zeros = [0.0; 16];
    let limits = [[-1.0, 1.0]; 16];
    let (contact, air) = ([false; 4], [0.0; 4]);
    let s = RewardInputs { imf: 0.5, ..still(&zeros, &limits, &contact, &air) };
    let mut per = vec![0.0; t.names().len()];
    let total = t.evaluate(&s, &c, &mut per);
    // Standing still: the two tracking terms (1.5 + 0.75) and the IMF term (0.15 × 0.5), × dt.
    assert!((total - 0.02 * (1.5 + 0.75 + 0.15 * 0.5)).abs() < 1e-12, "{total}");
    let unknown = TaskConfig::from_toml("[rewards.weights]\nfeet_slip = 1.0\n").unwrap_err();
    assert!(matches!(unknown, ConfigError::Invalid(_)), "{unknown:?}");
    let unknown = unknown.to_string();
    assert!(
        unknown.contains("rewards.weights.feet_slip") && unknown.contains("tracking_lin_vel"),
        "{unknown}"
    );
}

#[test]
fn observation_dimensions_and_layout() {
    let env = LocomotionEnv::new(config(2)).unwrap();
    assert_eq!(env.num_obs(), 56);
    assert_eq!(env.num_actions(), 12);
    assert_eq!(env.amp_dim(), 51);
    let mut amp = config(2);
    amp.observations.policy = PolicyObservation::Amp;
    assert_eq!(LocomotionEnv::new(amp).unwrap().num_obs(), 50);
    // Layout: [v_b ×2, ω_b ×0.25, g_b, command (×2, ×2, ×0.25), θ − θ₀, θ̇ ×0.05, a_prev].
    let base = task::observations::BaseState::from_free_joint(
        &[0.0, 0.0, 0.3, std::f64::consts::FRAC_1_SQRT_2, 0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2],
        &[1.0, 0.0, 0.0, 0.0, 0.0, 0.4],
    );
    let cfg = task::config::ObservationConfig::default();
    let (q, q0, qd, a) = ([0.5; 16], [0.25; 16], [2.0; 16], [0.1; 12]);
    let mut obs = vec![0.0f32; 56];
    task::observations::policy_observation(
        &cfg,
        cfg.policy,
        &base,
        &[1.0, 0.0, 0.5],
        &q,
        &q0,
        &qd,
        &a,
        None,
        &mut obs,
    );
    let close =
        |i: usize, v: f64| assert!((f64::from(obs[i]) - v).abs() < 1e-6, "obs[{i}] = {} not {v}", obs[i]);
    // Yawed by +90°, a world-x velocity is −y in the base frame.
    close(0, 0.0);
    close(1, -2.0);
    close(5, 0.4 * 0.25);
    close(8, -1.0);
    close(9, 2.0);
    close(11, 0.125);
    close(12, 0.25);
    close(28, 0.1);
    close(44, 0.1);
}

/// The critic's own observation (`observations.critic = "full"` beside the AMP policy's):
/// the base velocities of the state, then the policy's 50 numbers, noise-free where the
/// policy's are noisy; a critic of the policy's kind has none of its own.
#[test]
fn a_critic_observation_of_its_own_holds_the_base_velocities() {
    let mut cfg = config(3);
    cfg.observations.policy = PolicyObservation::Amp;
    cfg.observations.critic = Some(PolicyObservation::Full);
    let mut env = LocomotionEnv::new(cfg.clone()).unwrap();
    assert_eq!((env.num_obs(), env.num_critic_obs()), (50, 56));
    let actions: Vec<f32> = (0..3 * 12).map(|k| ((k as f32) * 0.61).sin() * 0.4).collect();
    for _ in 0..20 {
        env.step(&actions);
    }
    let critic = env.critic_observations().unwrap().to_vec();
    for (i, w) in env.worlds.worlds.iter().enumerate() {
        let d = w.dynamics.data();
        let base = task::observations::BaseState::from_free_joint(d.qpos(), d.qvel());
        let row = &critic[i * 56..(i + 1) * 56];
        for k in 0..3 {
            assert!((f64::from(row[k]) - 2.0 * base.lin_vel_b[k]).abs() < 1e-5, "world {i} v[{k}]");
            assert!((f64::from(row[3 + k]) - 0.25 * base.ang_vel_b[k]).abs() < 1e-5, "world {i} ω[{k}]");
        }
        assert_eq!(&row[6..], &env.observations()[i * 50..(i + 1) * 50], "world {i}");
    }
    // With noise, the policy's observation is noisy and the critic's is not.
    let mut noisy = cfg.clone();
    noisy.observations.noise = true;
    let mut env = LocomotionEnv::new(noisy).unwrap();
    env.step(&actions);
    let (obs, critic) = (env.observations().to_vec(), env.critic_observations().unwrap().to_vec());
    let gravity_gap = (0..3).map(|k| (obs[k] - critic[6 + k]).abs()).fold(0.0f32, f32::max);
    assert!(gravity_gap > 1e-4, "the policy's g_b has no noise: {gravity_gap}");
    cfg.observations.critic = Some(PolicyObservation::Amp);
    let env = LocomotionEnv::new(cfg).unwrap();
    assert!(env.critic_observations().is_none());
    assert_eq!(env.num_critic_obs(), 50);
}

#[test]
fn same_seed_same_observations() {
    let run = |seed: u64| {
        let mut cfg = config(8);
        cfg.env.seed = seed;
        let mut env = LocomotionEnv::new(cfg).unwrap();
        let actions: Vec<f32> = (0..8 * 12).map(|k| ((k as f32) * 0.37).sin() * 0.5).collect();
        for _ in 0..30 {
            env.step(&actions);
        }
        env.observations().to_vec()
    };
    let (a, b, c) = (run(3), run(3), run(4));
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn standing_still_on_a_zero_command_tracks_it() {
    let mut cfg = config(4);
    cfg.env.reset_base_velocity = 0.0;
    cfg.env.reset_joint_scale = [1.0, 1.0];
    let mut env = LocomotionEnv::new(cfg).unwrap();
    env.set_commands([0.0; 3]);
    let zeros = vec![0.0f32; 4 * 12];
    for _ in 0..100 {
        env.step(&zeros);
        let s = Step::of(&env);
        assert!(s.dones.iter().all(|d| !d), "a standing robot fell");
    }
    let k = env.reward_names().iter().position(|n| *n == "tracking_lin_vel").unwrap();
    for t in &env.tasks {
        // 100 steps of weight 1.5 × dt 0.02 = 3.0 when the error is zero throughout.
        assert!(t.episode_sums[k] > 0.97 * 3.0, "tracking sum {}", t.episode_sums[k]);
    }
    assert_eq!(env.worlds.blowups(), 0);
}

#[test]
fn spawned_worlds_stand_on_the_generated_terrain() {
    let mut cfg = config(10);
    cfg.terrain.kind = sim::TerrainKind::Rough;
    cfg.terrain.levels = 3;
    cfg.terrain.columns = 5;
    cfg.env.max_initial_level = 2;
    cfg.env.reset_joint_scale = [1.0, 1.0];
    let env = LocomotionEnv::new(cfg).unwrap();
    let t = env.terrain.as_ref().unwrap();
    let mut on_platform = 0;
    for (w, task) in env.worlds.worlds.iter().zip(&env.tasks) {
        // Every world spawns on its own tile, its lowest sole 1 cm above the generator's height.
        let [cx, cy, _] = t.tile_center(task.level, task.column);
        let base = w.dynamics.data().qpos();
        assert!((base[0] - cx).abs() <= 0.3 + 1e-9 && (base[1] - cy).abs() <= 0.3 + 1e-9);
        let clearance: Vec<f64> =
            w.dynamics.foot_positions().iter().map(|p| p[2] - t.height_at(p[0], p[1])).collect();
        let lowest = clearance.iter().copied().fold(f64::INFINITY, f64::min);
        assert!((lowest - 0.01).abs() < 1e-9, "lowest sole {lowest}");
        // On the flat platform, with the default pose, all four soles are at that height.
        if clearance.iter().all(|c| (c - 0.01).abs() < 1e-6) {
            on_platform += 1;
        }
    }
    assert!(on_platform >= 5, "only {on_platform} of 10 worlds had all feet on the platform");
}

#[test]
fn a_world_with_a_nan_state_is_reset_and_counted() {
    let mut env = LocomotionEnv::new(config(3)).unwrap();
    env.worlds.worlds[1].dynamics.data_mut().qvel_mut()[8] = f64::NAN;
    let zeros = vec![0.0f32; 3 * 12];
    env.step(&zeros);
    let s = Step::of(&env);
    assert!(s.dones[1] && !s.timeouts[1]);
    assert!(!s.dones[0] && !s.dones[2]);
    assert!(s.obs.iter().all(|v| v.is_finite()) && s.rewards.iter().all(|v| v.is_finite()));
    assert_eq!(env.worlds.blowups(), 1);
    assert_eq!(env.worlds.worlds[1].blowups, 1);
    env.step(&zeros);
    let s = Step::of(&env);
    assert!(!s.dones[1], "the reset world runs on");
}

#[test]
fn energy_metrics_of_a_known_power_history() {
    // qfrc_actuator · qvel over the joint coordinates (the base's six are skipped).
    let f = [9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 2.0, -3.0, 0.5];
    let v = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.5, 2.0, -4.0];
    let p = Power::of(&f, &v);
    assert_eq!(p, Power { abs: 3.0 + 6.0 + 2.0, positive: 3.0, signed: 3.0 - 6.0 - 2.0 });
    // CoT with the measured speed: mean power 20 W over speeds 1 and 2 m/s, 6.7 kg.
    let mut acc = MetricsAccumulator::default();
    for (w, s) in [(10.0, 1.0), (30.0, 2.0)] {
        let m = StepMetrics {
            power: Power { abs: w, positive: w, signed: w },
            speed_xy: s,
            velocity_error: [0.1, -0.2, 0.0, 0.3, 0.0],
            speed_error: s - 1.5,
            ..Default::default()
        };
        acc.add(&m);
    }
    assert!((acc.cost_of_transport(6.7) - 20.0 / (6.7 * 9.81 * 1.5)).abs() < 1e-12);
    assert_eq!(acc.velocity_rmse(), [0.1, 0.2, 0.0, 0.3, 0.0].map(|x: f64| (x * x).sqrt()));
    assert!((acc.speed_rmse() - 0.5).abs() < 1e-12);
    assert!(cost_of_transport(10.0, 6.7, 0.0).is_nan());
}

/// Table I of the paper, transcribed from the paper (not from `task::config`).
const TABLE_I: [(&str, f64); 13] = [
    ("tracking_lin_vel", 1.5),
    ("tracking_ang_vel", 0.75),
    ("lin_vel_z", -2.0),
    ("ang_vel_xy", -0.05),
    ("orientation", -0.5),
    ("base_height", -2.0),
    ("torques", -1e-5),
    ("dof_acc", -1e-7),
    ("dof_pos_limits", -2.0),
    ("action_rate", -0.01),
    ("collision", -1.0),
    ("feet_air_time", 0.01),
    ("stand_still", -0.5),
];

#[test]
fn listed_weights_merge_over_the_structures_own() {
    let w = |text: &str| TaskConfig::from_toml(text).unwrap().rewards.weights;
    // Hand-crafted: Table I, with one term changed, one removed (weight 0) and the IMF added.
    let hand = w("[rewards.weights]\ntorques = 0.0\norientation = -1.0\nimf = 0.15\n");
    assert_eq!(hand.len(), TABLE_I.len() + 1);
    for (k, v) in TABLE_I {
        let expected = match k {
            "torques" => 0.0,
            "orientation" => -1.0,
            _ => v,
        };
        assert_eq!(hand[k], expected, "{k}");
    }
    assert_eq!(hand["imf"], 0.15);
    // AMP: eq. 15's two task terms, not Table I's, whether or not the file lists weights.
    let amp = w("[amp]\nenabled = true\n[rewards.weights]\nimf = 10.0\n");
    let expected = [("imf", 10.0), ("task_ang_vel", 1.5), ("task_lin_vel", 2.5)];
    assert_eq!(amp.into_iter().collect::<Vec<_>>(), expected.map(|(k, v)| (k.to_string(), v)));
    assert_eq!(w("[amp]\nenabled = true\n").len(), 2);
    let bad = TaskConfig::from_toml("[rewards.weights]\nimf = \"high\"\n").unwrap_err().to_string();
    assert!(bad.contains("rewards.weights.imf: expected a number"), "{bad}");
}

#[test]
fn the_papers_configs_parse_with_the_papers_weights() {
    let dir = std::path::Path::new(ROOT).join("configs");
    let load = |name: &str| TaskConfig::from_file(&dir.join(format!("{name}.toml"))).unwrap();
    let w = |c: &TaskConfig, k: &str| c.rewards.weights.get(k).copied().unwrap_or(0.0);
    for terrain in ["flat", "rough"] {
        let hand = load(&format!("hand_crafted_{terrain}"));
        let hand_imf = load(&format!("hand_crafted_imf_{terrain}"));
        let amp = load(&format!("amp_{terrain}"));
        let amp_imf = load(&format!("amp_imf_{terrain}"));
        for (k, v) in TABLE_I {
            assert_eq!(w(&hand, k), v, "{k}");
            assert_eq!(w(&hand_imf, k), v, "{k}");
        }
        assert_eq!(hand.rewards.weights.len(), TABLE_I.len());
        assert_eq!(w(&hand, "imf"), 0.0);
        let expected = if terrain == "flat" { 0.15 } else { 1.5 };
        assert_eq!(w(&hand_imf, "imf"), expected);
        // The AMP structure is eq. 16: task (eq. 15) + style + IMF, none of Table I's terms.
        assert_eq!(amp.rewards.weights.len(), 2);
        assert_eq!((w(&amp, "task_lin_vel"), w(&amp, "task_ang_vel"), w(&amp, "imf")), (2.5, 1.5, 0.0));
        assert_eq!(amp_imf.rewards.weights.len(), 3);
        assert_eq!(w(&amp_imf, "imf"), 10.0);
        assert_eq!(amp.observations.policy, PolicyObservation::Amp);
        assert_eq!(hand.terrain.kind == sim::TerrainKind::Rough, terrain == "rough");
    }
    let err = TaskConfig::from_toml("[sim]\ntimestep = -1.0\n").unwrap_err();
    assert!(matches!(&err, ConfigError::Invalid(m) if m.contains("sim.timestep")), "{err:?}");
    let err = TaskConfig::from_toml("[sim]\ntimstep = 0.01\n").unwrap_err();
    assert!(matches!(&err, ConfigError::Parse(m) if m.contains("timstep")), "{err:?}");
    // Numbers the step would clamp or scale with: refused, the field named (issue 27's cases).
    for (text, field) in [
        ("clip_actions = -1.0", "observations.clip_actions"),
        ("clip_actions = 0.0", "observations.clip_actions"),
        ("action_scale = nan", "observations.action_scale"),
        ("noise_dof_vel = -0.5", "observations.noise_dof_vel"),
    ] {
        let err = TaskConfig::from_toml(&format!("[observations]\n{text}\n")).unwrap_err().to_string();
        assert!(err.contains(field), "{text}: {err}");
    }
    let err = TaskConfig::from_toml("[sim.servo]\nstall_current = 0.0\n").unwrap_err().to_string();
    assert!(err.contains("sim.servo.stall_current"), "{err}");
    // A supply voltage changed alone would keep the 12 V datasheet's figures.
    let err = TaskConfig::from_toml("[sim.servo]\nsupply_voltage = 14.8\n").unwrap_err().to_string();
    assert!(err.contains("sim.servo.supply_voltage") && err.contains("11.7"), "{err}");
    let full = "[sim.servo]\nsupply_voltage = 14.8\nstall_torque = 11.7\nstall_current = 5.9\nno_load_speed = 4.817\n";
    assert!(TaskConfig::from_toml(full).is_ok());
    let err = TaskConfig::from_toml("[sim]\nactuator = \"dc\"\n").unwrap_err().to_string();
    assert!(err.contains("dc_motor"), "{err}");
}

#[test]
fn episodes_time_out_apart_from_terminations() {
    let mut cfg = config(2);
    cfg.env.episode_length_s = 0.1; // 5 control steps
    let mut env = LocomotionEnv::new(cfg).unwrap();
    let zeros = vec![0.0f32; 2 * 12];
    for k in 1..=5 {
        env.step(&zeros);
        let s = Step::of(&env);
        assert_eq!(s.timeouts.to_vec(), vec![k == 5; 2]);
        assert_eq!(s.dones, s.timeouts);
    }
    let finished = env.tasks[0].finished.as_ref().unwrap();
    assert_eq!(finished.1, 5);
    assert_eq!(env.tasks[0].episode_steps, 0, "the world was reset");
}

#[test]
fn curriculum_moves_worlds_up_and_down_the_levels() {
    let mut cfg = config(2);
    cfg.terrain.kind = sim::TerrainKind::Rough;
    cfg.terrain.levels = 4;
    cfg.terrain.columns = 2;
    cfg.env.max_initial_level = 0;
    cfg.env.episode_length_s = 0.5; // 25 control steps
    cfg.env.reset_base_velocity = 0.0;
    cfg.commands.lin_vel_x = [1.0, 1.0];
    cfg.commands.lin_vel_y = [0.0, 0.0];
    cfg.commands.ang_vel_yaw = [0.0, 0.0];
    let mut env = LocomotionEnv::new(cfg).unwrap();
    assert_eq!((env.tasks[0].level, env.tasks[1].level), (0, 0));
    for _ in 0..24 {
        env.step(&[0.0; 24]);
    }
    // World 0 "walked" 3 m (more than half a 4 m tile) by the time-out: up a level. World 1
    // stood: it stays at level 0, the lowest.
    env.worlds.worlds[0].dynamics.data_mut().qpos_mut()[0] += 3.0;
    env.step(&[0.0; 24]);
    assert_eq!((env.tasks[0].level, env.tasks[1].level), (1, 0));
    // Standing still under a 1 m/s command for a whole episode (walked < half of 0.5 m): down.
    for _ in 0..25 {
        env.step(&[0.0; 24]);
    }
    assert_eq!(env.tasks[0].level, 0);
}

#[test]
fn domain_randomisation_draws_model_variants_deterministically() {
    let mut cfg = config(16);
    cfg.domain_rand.enabled = true;
    let env = LocomotionEnv::new(cfg.clone()).unwrap();
    let friction = |e: &LocomotionEnv| -> Vec<f64> {
        e.worlds.worlds.iter().map(|w| w.dynamics.data().model().geom_friction()[0][0]).collect()
    };
    let masses = |e: &LocomotionEnv| -> Vec<f64> {
        e.worlds
            .worlds
            .iter()
            .map(|w| w.dynamics.data().model().body_mass()[e.worlds.robot.base_body])
            .collect()
    };
    let f = friction(&env);
    assert!(f.iter().any(|v| (v - f[0]).abs() > 1e-6), "all worlds got the same friction");
    assert!(f.iter().all(|v| (0.5..=1.25).contains(v) || (v - 1.0).abs() < 1e-12));
    assert!(masses(&env).iter().all(|m| (3.1..=4.6).contains(m)));
    let again = LocomotionEnv::new(cfg.clone()).unwrap();
    assert_eq!(friction(&again), f);
    cfg.domain_rand.enabled = false;
    let nominal = LocomotionEnv::new(cfg).unwrap();
    assert!(friction(&nominal).iter().all(|v| *v == friction(&nominal)[0]));
}

#[test]
fn imf_term_uses_each_worlds_feet() {
    let mut cfg = config(3);
    cfg.rewards.weights.insert("imf".into(), 1.0);
    cfg.env.reset_base_velocity = 0.0;
    let mut env = LocomotionEnv::new(cfg.clone()).unwrap();
    env.step(&[0.0; 36]);
    let k = env.reward_names().iter().position(|n| *n == "imf").unwrap();
    for t in &env.tasks {
        assert!(t.metrics.xi.iter().all(|x| (0.0..1.0).contains(x) && *x > 0.0), "{:?}", t.metrics.xi);
        let mean: f64 = t.metrics.xi.iter().map(|x| -(1.0 - x).ln()).sum::<f64>() / 4.0;
        assert!((t.episode_sums[k] - 0.02 * mean).abs() < 1e-12);
    }
    // Counting swing feet only: a robot standing on all four feet earns nothing.
    cfg.rewards.imf_feet = task::config::ImfFeet::Swing;
    let mut env = LocomotionEnv::new(cfg.clone()).unwrap();
    for _ in 0..30 {
        env.step(&[0.0; 36]);
    }
    for t in &env.tasks {
        if t.metrics.contact.iter().all(|c| *c) {
            assert_eq!(t.per_term_value("imf"), Some(0.0));
        }
    }
    // Counting touchdowns: the sum of r_IMF over the feet whose contact began this step, and
    // nothing on a step without one.
    cfg.rewards.imf_feet = task::config::ImfFeet::Touchdown;
    let mut env = LocomotionEnv::new(cfg).unwrap();
    env.step(&[0.0; 36]);
    let mut last: Vec<Vec<bool>> = env.tasks.iter().map(|t| t.metrics.contact.clone()).collect();
    let (mut touchdowns, mut quiet) = (0, 0);
    for step in 0..60 {
        let a = 0.6 * (step as f32 * 0.7).sin();
        env.step(&[a; 36]);
        for (t, before) in env.tasks.iter().zip(last.iter_mut()) {
            if t.finished.is_some() {
                *before = t.metrics.contact.clone();
                continue;
            }
            let down: Vec<usize> = (0..4).filter(|&k| t.metrics.contact[k] && !before[k]).collect();
            let expected: f64 = down.iter().map(|&k| -(1.0 - t.metrics.xi[k]).ln()).sum::<f64>() * 0.02;
            let got = t.per_term_value("imf").unwrap();
            assert!((got - expected).abs() < 1e-9, "step {step}: {got} vs {expected} ({down:?})");
            if down.is_empty() {
                quiet += 1
            } else {
                touchdowns += 1
            }
            *before = t.metrics.contact.clone();
        }
    }
    assert!(touchdowns > 0 && quiet > 0, "{touchdowns} steps with touchdowns, {quiet} without");
}

/// Every (s_t, s_{t+1}) the discriminator sees is two consecutive states of one episode: at
/// the start (and so at a resume, which starts from `reset_all` too) s_t is the state the
/// worlds stand in, not zeros; within an episode s_t is the previous step's s_{t+1}; after a
/// reset it is the new episode's first state, not the terminal one.
#[test]
fn amp_transitions_are_consecutive_states_of_one_episode() {
    let mut cfg = config(3);
    cfg.env.episode_length_s = 0.1; // time-outs every 5 control steps
    let mut env = LocomotionEnv::new(cfg).unwrap();
    let dim = env.amp_dim();
    let now = env.amp_states_now();
    assert!(now.iter().any(|v| *v != 0.0), "s_t at the start is zeros");
    assert_eq!(now, env.amp_states().to_vec(), "at the start s_t is the current state");
    let actions = vec![0.3f32; 3 * env.num_actions()];
    let mut prev_after = env.amp_states().to_vec();
    let mut prev_done = vec![false; 3];
    let mut resets = 0;
    for _ in 0..12 {
        let before = env.amp_states_now();
        env.step(&actions);
        let step = Step::of(&env);
        let done = step.dones.to_vec();
        let after = env.amp_states().to_vec();
        for w in 0..3 {
            let (b, p, a) =
                (&before[w * dim..][..dim], &prev_after[w * dim..][..dim], &after[w * dim..][..dim]);
            if prev_done[w] {
                resets += 1;
                assert_ne!(b, p, "world {w}: s_t after a reset is the terminal state");
            } else {
                assert_eq!(b, p, "world {w}: s_t is not the previous s_t+1");
            }
            assert_ne!(a, b, "world {w}: s_t+1 equals s_t");
        }
        assert!(env.amp_transition_valid().iter().all(|v| *v));
        prev_after = after;
        prev_done = done;
    }
    assert!(resets >= 3, "the test should cross episode ends ({resets})");
}

/// `rewards.imf_armature = 0` gives the ξ of a model whose joints have no armature at all
/// (MuJoCo's own H of that model), at the worlds' state; "model" gives a different (smaller) ξ.
#[test]
fn imf_armature_zero_is_the_armature_free_model() {
    let run = |armature: &str| {
        let mut cfg = config(2);
        cfg.domain_rand.enabled = false;
        cfg.rewards =
            TaskConfig::from_toml(&format!("[rewards]\nimf_metrics = true\nimf_armature = {armature}\n"))
                .unwrap()
                .rewards;
        let mut env = LocomotionEnv::new(cfg).unwrap();
        let actions = vec![0.2f32; 2 * env.num_actions()];
        env.step(&actions);
        let qpos = env.worlds.worlds[0].dynamics.data().qpos().to_vec();
        (env.tasks[0].metrics.xi.clone(), qpos)
    };
    let (xi_zero, qpos) = run("0.0");
    let (xi_model, _) = run("\"model\"");
    let mut robot =
        sim::Robot::load(format!("{ROOT}/models/husky/husky.xml"), &sim::RobotOptions::default()).unwrap();
    robot.model.dof_armature_mut().iter_mut().for_each(|a| *a = 0.0);
    let mut dynamics = sim::Dynamics::new(&robot);
    dynamics.set_qpos(&qpos).unwrap();
    let mut feet = Vec::new();
    dynamics.feet_imf(None, &mut feet).unwrap();
    for (k, f) in feet.iter().enumerate() {
        assert!((f.xi - xi_zero[k]).abs() < 1e-9, "foot {k}: {} vs {}", f.xi, xi_zero[k]);
        assert!(
            xi_model[k] < xi_zero[k] - 0.05,
            "foot {k}: armature should lower ξ ({} vs {})",
            xi_model[k],
            xi_zero[k]
        );
    }
    let bad = TaskConfig::from_toml("[rewards]\nimf_armature = \"pinocchio\"\n").unwrap_err().to_string();
    assert!(bad.contains("imf_armature") || bad.contains("pinocchio"), "{bad}");
}

/// A contact-body pattern that matches no body is a typo that would switch termination or the
/// collision penalty off: refused, naming the field and the bodies there are.
#[test]
fn contact_body_patterns_must_match_a_body() {
    let mut cfg = config(1);
    cfg.robot.termination_contact_bodies = vec!["basee".into()];
    let Err(err) = LocomotionEnv::new(cfg) else { panic!("a pattern matching no body was accepted") };
    assert!(matches!(err, task::env::EnvError::Robot(_)), "{err:?}");
    let err = err.to_string();
    assert!(
        err.contains("robot.termination_contact_bodies") && err.contains("basee") && err.contains("base"),
        "{err}"
    );
}

#[test]
fn an_evaluation_measures_xi_with_the_robots_own_h() {
    // A structure whose IMF reward uses an armature-free H is still evaluated on the model's.
    let mut cfg = task::TaskConfig::default();
    cfg.rewards.imf_armature = task::config::ImfArmature::Value(0.0);
    let eval = cfg.for_evaluation(1.5, 4, 10.0);
    assert_eq!(eval.rewards.imf_armature, task::config::ImfArmature::Model);
    assert!(eval.rewards.imf_metrics && !eval.domain_rand.enabled && !eval.observations.noise);
}
