//! N worlds of one robot, stepped in parallel: joint-position targets through the model's
//! position servos (PD with torque limits, gains from config), several physics steps per
//! control step, blow-ups detected and counted, domain randomisation by model variants.

use crate::SimError;
use crate::dynamics::Dynamics;
use crate::impacts::{ImpactTracker, Touchdown};
use crate::robot::Robot;
use crate::servo::{Actuator, ServoConfig, ServoStep};
use mujoco_rs::mujoco_c as ffi;
use mujoco_rs::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Physics and actuation settings; defaults: 200 Hz physics, 50 Hz control (the paper's
/// environment), the husky servo gains and the XH540-W270's 10.6 N·m stall torque.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Physics step, s.
    pub timestep: f64,
    /// Physics steps per control step.
    pub decimation: usize,
    /// Servo stiffness, N·m/rad, and damping, N·m·s/rad.
    pub kp: f64,
    pub kd: f64,
    /// Servo torque limit, N·m.
    pub torque_limit: f64,
    /// Worker threads for stepping the worlds; 0: one per core.
    pub threads: usize,
    /// The servos' datasheet, for the electrical power and the torque–speed envelope the
    /// evaluation reports (`crate::servo`); left out of a written config at its default.
    #[serde(skip_serializing_if = "ServoConfig::is_default")]
    pub servo: ServoConfig,
    /// `"ideal"`: the torque clipped at ±`torque_limit` (the paper's setting); `"dc_motor"`:
    /// also at the servo's torque–speed line (`servo`'s stall torque and no-load speed),
    /// IsaacLab's `DCMotor` with `torque_limit` as its effort limit, each physics step.
    #[serde(skip_serializing_if = "Actuator::is_ideal")]
    pub actuator: Actuator,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            timestep: 0.005,
            decimation: 4,
            kp: 20.0,
            kd: 0.5,
            torque_limit: 10.6,
            threads: 0,
            servo: ServoConfig::default(),
            actuator: Actuator::Ideal,
        }
    }
}

impl SimConfig {
    /// Control period, s.
    pub fn control_dt(&self) -> f64 {
        self.timestep * self.decimation as f64
    }

    pub fn validate(&self) -> Result<(), SimError> {
        for (name, v) in [("timestep", self.timestep), ("kp", self.kp), ("torque_limit", self.torque_limit)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Config(format!("sim.{name} = {v} must be > 0")));
            }
        }
        if !(self.kd.is_finite() && self.kd >= 0.0) {
            return Err(SimError::Config(format!("sim.kd = {} must be >= 0", self.kd)));
        }
        if self.decimation == 0 {
            return Err(SimError::Config("sim.decimation must be >= 1".into()));
        }
        self.servo.validate()
    }
}

/// Domain randomisation as legged-robot users expect it; `enabled = false` (evaluation)
/// leaves every world nominal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DomainRandConfig {
    pub enabled: bool,
    /// Sliding friction of every geom, uniform in this range.
    pub friction: [f64; 2],
    /// Mass added to the base, kg.
    pub added_base_mass: [f64; 2],
    /// Scale of the servo gains kp and kd.
    pub gain_scale: [f64; 2],
    /// Random pushes: every `push_interval` s, a base velocity kick of up to `push_velocity`
    /// m/s in x and y. `push_interval = 0` turns pushes off.
    pub push_interval: f64,
    pub push_velocity: f64,
    /// Number of randomised model copies the worlds draw from at each reset.
    pub variants: usize,
}

impl Default for DomainRandConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            friction: [0.5, 1.25],
            added_base_mass: [-0.5, 1.0],
            gain_scale: [0.9, 1.1],
            push_interval: 15.0,
            push_velocity: 0.5,
            variants: 8,
        }
    }
}

/// Mechanical power of the actuators, W: Σ|τ q̇| (the primary figure), the positive part
/// Σ max(τ q̇, 0), and the signed Σ τ q̇ — over every joint the actuators drive.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Power {
    pub abs: f64,
    pub positive: f64,
    pub signed: f64,
}

impl Power {
    /// The power of the actuator generalised forces `qfrc_actuator` at velocities `qvel`,
    /// over the joint coordinates (the base's six are skipped: no actuator drives them).
    pub fn of(qfrc_actuator: &[f64], qvel: &[f64]) -> Self {
        let mut p = Self::default();
        for (f, v) in qfrc_actuator.iter().zip(qvel).skip(imf::BASE_DOFS) {
            let w = f * v;
            p.abs += w.abs();
            p.positive += w.max(0.0);
            p.signed += w;
        }
        p
    }
}

/// Why a world stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Blowup {
    /// MuJoCo flagged a bad acceleration or velocity, or the state went non-finite.
    Unstable,
}

/// One world: its data and scratch space, random stream and counters.
pub struct World {
    pub dynamics: Dynamics<Arc<MjModel>>,
    pub rng: ChaCha8Rng,
    /// Index of the model variant this world uses.
    pub variant: usize,
    /// Times this world blew up and was reset.
    pub blowups: u64,
    /// Time since the last push, s.
    push_clock: f64,
    /// The servos' datasheet, the actuator model, the torque limit, and the actuated joints.
    servo_model: ServoConfig,
    actuator: Actuator,
    torque_limit: f64,
    servo_joints: Arc<ServoJoints>,
    /// The servos over the last control step (`step_control`), where measured
    /// (`measure_servos`: the evaluation's; training does not pay for it).
    pub servo: ServoStep,
    measure_servos: bool,
    /// Touchdowns, where measured (`track_impacts`).
    impacts: Option<ImpactTracker>,
}

impl World {
    /// Steps `decimation` physics steps holding the servo targets `targets` (one per
    /// actuator) and returns the mean actuator power over them (each step's torques at the
    /// velocities they act on); `self.servo` gets the servos' electrical side of the same
    /// steps. Returns `Err` at the first unstable step; the caller resets
    /// the world.
    pub fn step_control(&mut self, targets: &[f64], decimation: usize) -> Result<Power, Blowup> {
        self.dynamics.data_mut().ctrl_mut().copy_from_slice(targets);
        let mut mean = Power::default();
        self.servo.clear();
        for _ in 0..decimation {
            let data = self.dynamics.data_mut();
            if self.actuator == Actuator::DcMotor {
                dc_motor_ctrl(data, targets, &self.servo_model, self.torque_limit, &self.servo_joints);
            }
            // mj_step computes the forces at the current state, then integrates: the power of
            // that step is those forces times the velocities before integration.
            let qvel_before: [f64; 64] = copy_prefix(data.qvel());
            data.step();
            if is_unstable(data) {
                self.blowups += 1;
                return Err(Blowup::Unstable);
            }
            let nv = data.qvel().len();
            let p = Power::of(data.qfrc_actuator(), &qvel_before[..nv]);
            if self.measure_servos {
                let speeds = self.servo_joints.dofs.iter().map(|&d| qvel_before[d]);
                self.servo.add(&self.servo_model, data.actuator_force(), speeds);
            }
            mean.abs += p.abs;
            mean.positive += p.positive;
            mean.signed += p.signed;
            if let Some(t) = self.impacts.as_mut() {
                let h = self.dynamics.data().model().opt().timestep;
                t.after_step(&mut self.dynamics, &qvel_before[..nv], h);
            }
        }
        self.servo.finish();
        let n = decimation as f64;
        Ok(Power { abs: mean.abs / n, positive: mean.positive / n, signed: mean.signed / n })
    }

    /// Measures the servos' electrical side (`self.servo`) at every physics step from now on.
    pub fn measure_servos(&mut self) {
        self.measure_servos = true;
    }

    /// Measures every touchdown from now on (`crate::impacts`; the evaluation's), over impact
    /// windows of `window` physics steps, of feet that were in the air for at least `min_air`
    /// physics steps; `take_touchdowns` returns them.
    pub fn track_impacts(&mut self, robot: &Robot, window: usize, min_air: usize) {
        let mut t = ImpactTracker::new(robot, window, min_air);
        t.start(&self.dynamics);
        self.impacts = Some(t);
    }

    /// The touchdowns whose impact window closed since the last call (none unless tracked).
    pub fn take_touchdowns(&mut self) -> Vec<Touchdown> {
        self.impacts.as_mut().map_or_else(Vec::new, ImpactTracker::take)
    }

    /// Puts the world in state (`qpos`, `qvel`), forgetting everything else (warnings too).
    pub fn reset(&mut self, qpos: &[f64], qvel: &[f64]) {
        let data = self.dynamics.data_mut();
        data.reset();
        data.qpos_mut().copy_from_slice(qpos);
        data.qvel_mut().copy_from_slice(qvel);
        data.forward();
        self.push_clock = 0.0;
        if let Some(t) = self.impacts.as_mut() {
            t.reset(&self.dynamics);
        }
    }

    /// Applies a random base velocity kick when the push interval has passed.
    pub fn maybe_push(&mut self, dr: &DomainRandConfig, dt: f64) {
        if !dr.enabled || dr.push_interval <= 0.0 {
            return;
        }
        self.push_clock += dt;
        if self.push_clock >= dr.push_interval {
            self.push_clock = 0.0;
            let (vx, vy) = (self.rng.gen_range(-1.0..=1.0), self.rng.gen_range(-1.0..=1.0));
            let qvel = self.dynamics.data_mut().qvel_mut();
            qvel[0] = vx * dr.push_velocity;
            qvel[1] = vy * dr.push_velocity;
        }
    }
}

/// Per actuator, in model order: its joint's position and velocity index, and its control
/// range where the model limits it (the targets' range).
#[derive(Debug)]
struct ServoJoints {
    qpos: Vec<usize>,
    dofs: Vec<usize>,
    ctrl_range: Vec<Option<[f64; 2]>>,
}

impl ServoJoints {
    fn of(robot: &Robot) -> Self {
        let m = &robot.model;
        Self {
            qpos: robot.actuators.iter().map(|&j| robot.joints[j].qpos_adr).collect(),
            dofs: robot.actuators.iter().map(|&j| robot.joints[j].dof_adr).collect(),
            ctrl_range: (0..m.nu() as usize)
                .map(|a| m.actuator_ctrllimited()[a].then(|| m.actuator_ctrlrange()[a]))
                .collect(),
        }
    }
}

/// Sets each position servo's control so that its force at the current state is the PD
/// torque to `targets` clipped at the DC-motor range (`ServoConfig::dc_motor_limits`): the
/// servo force kp·ctrl − kp·q − kd·q̇ with ctrl = target + (τ_clipped − τ_PD) / kp. The
/// target is first clipped to the actuator's control range, as the ideal servo's is (the
/// model variants leave that range unenforced in this mode: `configure`). The gains are the
/// model variant's own (domain randomisation scales them).
fn dc_motor_ctrl(
    data: &mut MjData<Arc<MjModel>>,
    targets: &[f64],
    servo: &ServoConfig,
    effort_limit: f64,
    joints: &ServoJoints,
) {
    let model = data.model().clone();
    let (gain, bias) = (model.actuator_gainprm(), model.actuator_biasprm());
    let mut ctrl = [0.0; 64];
    {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        for (a, &target) in targets.iter().enumerate() {
            let target = joints.ctrl_range[a].map_or(target, |[lo, hi]| target.clamp(lo, hi));
            let (kp, kd) = (gain[a][0], -bias[a][2]);
            let (q, qd) = (qpos[joints.qpos[a]], qvel[joints.dofs[a]]);
            let tau = kp * (target - q) - kd * qd;
            let (lo, hi) = servo.dc_motor_limits(qd, effort_limit);
            ctrl[a] = target + (tau.clamp(lo, hi) - tau) / kp;
        }
    }
    data.ctrl_mut()[..targets.len()].copy_from_slice(&ctrl[..targets.len()]);
}

/// The first up-to-64 entries of `v` (robots here have nv ≤ 64; checked at start-up).
fn copy_prefix(v: &[f64]) -> [f64; 64] {
    let mut out = [0.0; 64];
    out[..v.len()].copy_from_slice(v);
    out
}

fn is_unstable(data: &MjData<Arc<MjModel>>) -> bool {
    let w = data.warning();
    w[ffi::mjtWarning::mjWARN_BADQACC as usize].number > 0
        || w[ffi::mjtWarning::mjWARN_BADQVEL as usize].number > 0
        || w[ffi::mjtWarning::mjWARN_BADQPOS as usize].number > 0
        || data.qpos().iter().chain(data.qvel()).any(|v| !v.is_finite())
}

/// N worlds of one robot.
pub struct Worlds {
    pub robot: Robot,
    pub sim: SimConfig,
    pub domain_rand: DomainRandConfig,
    variants: Vec<Arc<MjModel>>,
    pub worlds: Vec<World>,
    pool: rayon::ThreadPool,
}

impl std::fmt::Debug for Worlds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Worlds")
            .field("n", &self.worlds.len())
            .field("variants", &self.variants.len())
            .finish()
    }
}

impl Worlds {
    /// `n` worlds of `robot`, world `i` seeded from `(seed, i)`.
    pub fn new(
        robot: Robot,
        n: usize,
        sim: SimConfig,
        domain_rand: DomainRandConfig,
        seed: u64,
    ) -> Result<Self, SimError> {
        sim.validate()?;
        check_position_servos(&robot)?;
        if robot.nv() > 64 {
            return Err(SimError::Model {
                path: robot.path.clone(),
                msg: format!("nv = {} exceeds the 64 velocities worlds support", robot.nv()),
            });
        }
        if n == 0 {
            return Err(SimError::Worlds("the number of worlds must be >= 1".into()));
        }
        check_memory(&robot, n)?;
        let threads = if sim.threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            sim.threads
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("imfloco-world-{i}"))
            .build()
            .map_err(|e| SimError::Worlds(format!("cannot start {threads} threads: {e}")))?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0005_EED0_F51D);
        let count = if domain_rand.enabled { domain_rand.variants.max(1) } else { 1 };
        let variants: Vec<Arc<MjModel>> = (0..count)
            .map(|k| {
                let mut m = robot.model.clone();
                configure(
                    &mut m,
                    &robot,
                    &sim,
                    (domain_rand.enabled && k > 0).then_some((&domain_rand, &mut rng)),
                );
                Arc::new(m)
            })
            .collect();
        let servo_joints = Arc::new(ServoJoints::of(&robot));
        let worlds = (0..n)
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(
                    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(i as u64),
                );
                let variant = rng.gen_range(0..variants.len());
                let data = MjData::new(variants[variant].clone());
                World {
                    servo_model: sim.servo,
                    actuator: sim.actuator,
                    torque_limit: sim.torque_limit,
                    servo_joints: servo_joints.clone(),
                    servo: ServoStep::new(servo_joints.dofs.len()),
                    measure_servos: false,
                    impacts: None,
                    dynamics: Dynamics::with_data(data, &robot),
                    rng,
                    variant,
                    blowups: 0,
                    push_clock: 0.0,
                }
            })
            .collect();
        Ok(Self { robot, sim, domain_rand, variants, worlds, pool })
    }

    pub fn len(&self) -> usize {
        self.worlds.len()
    }

    pub fn is_empty(&self) -> bool {
        self.worlds.is_empty()
    }

    /// Threads the worlds are stepped on.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Total blow-ups over all worlds.
    pub fn blowups(&self) -> u64 {
        self.worlds.iter().map(|w| w.blowups).sum()
    }

    /// Draws a new model variant for world `i` (at a reset; a no-op without randomisation).
    pub fn redraw_variant(&mut self, i: usize) {
        if self.variants.len() < 2 {
            return;
        }
        let w = &mut self.worlds[i];
        let k = w.rng.gen_range(0..self.variants.len());
        if k != w.variant {
            w.variant = k;
            w.dynamics.data_mut().swap_model(self.variants[k].clone());
        }
    }

    /// Runs `f` on every world together with its item of `per_world`, over the thread pool.
    /// Each world's work depends only on that world, so results do not depend on threads.
    pub fn par_for_each<T: Send>(
        &mut self,
        per_world: &mut [T],
        f: impl Fn(usize, &mut World, &mut T) + Sync,
    ) {
        assert_eq!(per_world.len(), self.worlds.len());
        let worlds = &mut self.worlds;
        self.pool.install(|| {
            worlds.par_iter_mut().zip(per_world.par_iter_mut()).enumerate().for_each(|(i, (w, t))| f(i, w, t))
        });
    }
}

/// Refuses a world count whose data would not fit in the memory this machine has available
/// (MuJoCo ends the process on a failed allocation): each world's `MjData` is the model's
/// arena and buffer (`narena`, `nbuffer`), plus its scratch; the estimate is a lower bound.
fn check_memory(robot: &Robot, n: usize) -> Result<(), SimError> {
    let m = robot.model.ffi();
    let per_world = (m.narena + m.nbuffer).max(0) as u64 + 64 * 1024;
    let need = per_world.saturating_mul(n as u64);
    let Some(available) = available_memory() else { return Ok(()) };
    if need > available {
        let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
        return Err(SimError::Worlds(format!(
            "{} worlds need at least {:.1} GiB ({} KiB each); this machine has {:.1} GiB available",
            n,
            gib(need),
            per_world / 1024,
            gib(available)
        )));
    }
    Ok(())
}

/// `MemAvailable` of /proc/meminfo, bytes (None where it cannot be read).
fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

fn check_position_servos(robot: &Robot) -> Result<(), SimError> {
    let m = &robot.model;
    for a in 0..m.nu() as usize {
        if m.actuator_gaintype()[a] != MjtGain::mjGAIN_FIXED
            || m.actuator_biastype()[a] != MjtBias::mjBIAS_AFFINE
        {
            let name = m.id_to_name(MjtObjBase::mjOBJ_ACTUATOR, a).unwrap_or("?");
            return Err(SimError::Model {
                path: robot.path.clone(),
                msg: format!("actuator '{name}' is not a position servo (<position>)"),
            });
        }
    }
    Ok(())
}

/// Sets the servo gains, torque limits and integration step of a model copy, and with
/// randomisation its friction, base mass and gain scale.
fn configure(
    m: &mut MjModel,
    robot: &Robot,
    sim: &SimConfig,
    dr: Option<(&DomainRandConfig, &mut ChaCha8Rng)>,
) {
    let (mut scale, mut friction, mut added) = (1.0, None, 0.0);
    if let Some((dr, rng)) = dr {
        scale = rng.gen_range(dr.gain_scale[0]..=dr.gain_scale[1]);
        friction = Some(rng.gen_range(dr.friction[0]..=dr.friction[1]));
        added = rng.gen_range(dr.added_base_mass[0]..=dr.added_base_mass[1]);
    }
    m.opt_mut().timestep = sim.timestep;
    // Blow-ups are handled by the caller, who resets to a valid state, not to qpos0.
    m.opt_mut().disableflags |= ffi::mjtDisableBit::mjDSBL_AUTORESET as i32;
    let (kp, kd) = (sim.kp * scale, sim.kd * scale);
    for a in 0..m.nu() as usize {
        // A MuJoCo position servo: force = kp·ctrl − kp·q − kd·q̇, clamped to the torque limit.
        // SAFETY: plain parameter writes into arrays of the model's own size; the husky's
        // actuators are position servos (affine gain and bias), for which these entries mean
        // exactly the gains.
        unsafe {
            m.actuator_gainprm_mut()[a][0] = kp;
            let bias = &mut m.actuator_biasprm_mut()[a];
            bias[0] = 0.0;
            bias[1] = -kp;
            bias[2] = -kd;
        }
        m.actuator_forcerange_mut()[a] = [-sim.torque_limit, sim.torque_limit];
        m.actuator_forcelimited_mut()[a] = true;
        if sim.actuator == Actuator::DcMotor {
            // `dc_motor_ctrl` clips the targets itself and sets controls past the range.
            m.actuator_ctrllimited_mut()[a] = false;
        }
    }
    if let Some(f) = friction {
        for g in m.geom_friction_mut() {
            g[0] = f;
        }
    }
    m.body_mass_mut()[robot.base_body] += added;
}
