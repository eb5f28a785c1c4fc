//! The locomotion environment: N worlds, commands, observations, the reward table, termination
//! and time-outs kept apart, randomised resets and the terrain curriculum.

use crate::config::{ImfFeet, TaskConfig};
use crate::metrics::{MetricsAccumulator, StepMetrics};
use crate::observations::{self, BaseState};
use crate::rewards::{RewardInputs, RewardTable};
use imf::FootImf;
use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use sim::mujoco_rs::prelude::*;
use sim::{Ground, Robot, Terrain, TerrainKind, World, Worlds};

/// Fixed facts about the robot the task needs, gathered once.
struct Layout {
    /// qpos / dof address of every joint below the base.
    qpos_adr: Vec<usize>,
    dof_adr: Vec<usize>,
    /// For each action (actuator), the index of its joint in the joint list.
    actuated: Vec<usize>,
    default_qpos: Vec<f64>,
    default_dof_pos: Vec<f64>,
    soft_limits: Vec<[f64; 2]>,
    /// Body of each foot frame and the geoms' bodies classes.
    foot_bodies: Vec<usize>,
    undesired_bodies: Vec<bool>,
    termination_bodies: Vec<bool>,
    ground_geom: usize,
    mass: f64,
    /// Default base height above the ground (from the default pose's soles).
    stand_height: f64,
}

/// Per-world buffers of the hot path, allocated once.
#[derive(Debug, Clone, Default)]
struct Scratch {
    targets: Vec<f64>,
    dof_pos: Vec<f64>,
    dof_vel: Vec<f64>,
    dof_acc: Vec<f64>,
    torques: Vec<f64>,
    contact: Vec<bool>,
    first_contact: Vec<bool>,
    /// Per body of the model: an undesired-contact body touching the ground this step.
    undesired_touching: Vec<bool>,
    air: Vec<f64>,
    feet_b: Vec<Vector3<f64>>,
}

impl Scratch {
    fn new(nj: usize, na: usize, nf: usize, nbody: usize) -> Self {
        Self {
            targets: vec![0.0; na],
            dof_pos: vec![0.0; nj],
            dof_vel: vec![0.0; nj],
            dof_acc: vec![0.0; nj],
            torques: vec![0.0; na],
            contact: vec![false; nf],
            first_contact: vec![false; nf],
            undesired_touching: vec![false; nbody],
            air: vec![0.0; nf],
            feet_b: vec![Vector3::zeros(); nf],
        }
    }

    /// Joint angles and velocities of the current state.
    fn read_joints(&mut self, layout: &Layout, qpos: &[f64], qvel: &[f64]) {
        for (k, (&a, &v)) in layout.qpos_adr.iter().zip(&layout.dof_adr).enumerate() {
            self.dof_pos[k] = qpos[a];
            self.dof_vel[k] = qvel[v];
        }
    }
}

/// Per-world task state.
#[derive(Debug, Clone)]
pub struct WorldTask {
    pub command: [f64; 3],
    command_clock: f64,
    pub actions: Vec<f64>,
    pub last_actions: Vec<f64>,
    last_dof_vel: Vec<f64>,
    /// Per foot: time in the air so far, contact at the last step.
    air_time: Vec<f64>,
    last_contact: Vec<bool>,
    pub episode_steps: usize,
    /// Sum of each active term over the current episode.
    pub episode_sums: Vec<f64>,
    /// Weighted value of each active term at the last step.
    pub per_term: Vec<f64>,
    term_names: Vec<&'static str>,
    pub level: usize,
    pub column: usize,
    spawn: Vector3<f64>,
    pub obs: Vec<f32>,
    /// The observation of the state an episode ended in, before its reset (written only
    /// where `record_final_obs` is on: a Gymnasium `final_obs`).
    pub final_obs: Vec<f32>,
    record_final_obs: bool,
    /// The critic's observation (`observations.critic`; empty where the critic reads `obs`).
    pub critic_obs: Vec<f32>,
    /// Discriminator state the last step reached (before any reset): its transition's s_{t+1}.
    pub amp_state: Vec<f32>,
    /// Discriminator state now (after a reset): the next transition's s_t.
    pub amp_now: Vec<f32>,
    pub reward: f64,
    pub terminated: bool,
    pub timeout: bool,
    pub blew_up: bool,
    pub metrics: StepMetrics,
    imf: Vec<FootImf>,
    /// The finished episode's term sums and length, when this step ended one.
    pub finished: Option<(Vec<f64>, usize)>,
    scratch: Scratch,
}

impl WorldTask {
    /// The weighted value of a reward term at the last step (None if the term is inactive).
    pub fn per_term_value(&self, name: &str) -> Option<f64> {
        self.term_names.iter().position(|n| *n == name).map(|k| self.per_term[k])
    }
}

/// What keeps an environment from being built, or an input from reaching it.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The robot model: unreadable, or without what the config names (keyframe, bodies).
    #[error("{0}")]
    Robot(String),
    #[error("{0}")]
    Terrain(sim::SimError),
    /// The worlds: too many for the memory, or a model MuJoCo cannot step.
    #[error("{0}")]
    Worlds(sim::SimError),
    /// Commands or episode progress of the wrong size or out of range.
    #[error("{0}")]
    Input(String),
}

/// The environment.
pub struct LocomotionEnv {
    pub cfg: TaskConfig,
    pub worlds: Worlds,
    pub terrain: Option<Terrain>,
    layout: Layout,
    table: RewardTable,
    pub tasks: Vec<WorldTask>,
    obs_dim: usize,
    critic_dim: usize,
    amp_dim: usize,
    obs: Vec<f32>,
    critic_obs: Vec<f32>,
    amp: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
    timeouts: Vec<bool>,
    /// Metrics of every world and step since the last [`Self::take_metrics`].
    metrics: MetricsAccumulator,
}

/// The sizes of a world's observation buffers.
#[derive(Clone, Copy)]
struct BufferDims {
    obs: usize,
    critic: usize,
    amp: usize,
}

impl WorldTask {
    /// World `i`'s task state before its first reset: buffers sized for the layout and its
    /// terrain cell — column `i mod columns`, levels 0..=`max_initial_level` in turn per row of
    /// columns (legged_gym's `_get_env_origins` draws the initial level at random).
    fn new(i: usize, cfg: &TaskConfig, table: &RewardTable, layout: &Layout, dims: BufferDims) -> Self {
        let (nj, na, nf) = (layout.qpos_adr.len(), layout.actuated.len(), layout.foot_bodies.len());
        let (levels, columns) = (cfg.terrain.levels, cfg.terrain.columns);
        WorldTask {
            command: [0.0; 3],
            command_clock: 0.0,
            actions: vec![0.0; na],
            last_actions: vec![0.0; na],
            last_dof_vel: vec![0.0; nj],
            air_time: vec![0.0; nf],
            last_contact: vec![false; nf],
            episode_steps: 0,
            episode_sums: vec![0.0; table.names().len()],
            per_term: vec![0.0; table.names().len()],
            term_names: table.names().to_vec(),
            level: (i / columns) % (cfg.env.max_initial_level.min(levels - 1) + 1),
            column: i % columns,
            spawn: Vector3::zeros(),
            obs: vec![0.0; dims.obs],
            final_obs: vec![0.0; dims.obs],
            record_final_obs: false,
            critic_obs: vec![0.0; dims.critic],
            amp_state: vec![0.0; dims.amp],
            amp_now: vec![0.0; dims.amp],
            reward: 0.0,
            terminated: false,
            timeout: false,
            blew_up: false,
            metrics: StepMetrics {
                contact: vec![false; nf],
                xi: vec![f64::NAN; nf],
                torque_abs: vec![0.0; na],
                servo: sim::ServoStep::new(na),
                ..Default::default()
            },
            imf: Vec::with_capacity(nf),
            finished: None,
            scratch: Scratch::new(nj, na, nf, layout.undesired_bodies.len()),
        }
    }
}

impl LocomotionEnv {
    /// Builds the worlds from the config (the robot file is read relative to the working
    /// directory) and resets every world.
    pub fn new(cfg: TaskConfig) -> Result<Self, EnvError> {
        cfg.validate()?;
        let terrain = match cfg.terrain.kind {
            TerrainKind::Flat => None,
            TerrainKind::Rough => Some(Terrain::generate(&cfg.terrain).map_err(EnvError::Terrain)?),
        };
        let ground = terrain.as_ref().map_or(Ground::Flat, Ground::Terrain);
        let robot = Robot::load_on(&cfg.robot.model, &cfg.robot.options(), ground)
            .map_err(|e| EnvError::Robot(e.to_string()))?;
        let layout = Layout::new(&robot, &cfg)?;
        let table = RewardTable::new(&cfg.rewards, cfg.sim.control_dt());
        let n = cfg.env.num_worlds;
        let worlds = Worlds::new(robot, n, cfg.sim.clone(), cfg.domain_rand.clone(), cfg.env.seed)
            .map_err(EnvError::Worlds)?;
        let (nj, na, nf) = (layout.qpos_adr.len(), layout.actuated.len(), layout.foot_bodies.len());
        let obs_dim = observations::policy_dim(cfg.observations.policy, nj, na);
        let critic_dim =
            cfg.observations.separate_critic().map_or(0, |kind| observations::policy_dim(kind, nj, na));
        let amp_dim = observations::amp_state_dim(nj, nf);
        let dims = BufferDims { obs: obs_dim, critic: critic_dim, amp: amp_dim };
        let tasks = (0..n).map(|i| WorldTask::new(i, &cfg, &table, &layout, dims)).collect();
        let mut env = Self {
            cfg,
            worlds,
            terrain,
            layout,
            table,
            tasks,
            obs_dim,
            critic_dim,
            amp_dim,
            obs: vec![0.0; n * obs_dim],
            critic_obs: vec![0.0; n * critic_dim],
            amp: vec![0.0; n * amp_dim],
            rewards: vec![0.0; n],
            dones: vec![false; n],
            timeouts: vec![false; n],
            metrics: MetricsAccumulator::default(),
        };
        env.reset_all();
        Ok(env)
    }

    /// Whether each world keeps the observation its episode ended in (`WorldTask::final_obs`,
    /// before the reset), for interfaces that bootstrap time-outs from it (Gymnasium's
    /// `final_obs`). Off by default: it draws observation noise once more per ended episode.
    pub fn record_final_observations(&mut self, on: bool) {
        self.tasks.iter_mut().for_each(|t| t.record_final_obs = on);
    }

    /// Names of the active reward terms (the order of `WorldTask::episode_sums`).
    pub fn reward_names(&self) -> &[&'static str] {
        self.table.names()
    }

    pub fn amp_dim(&self) -> usize {
        self.amp_dim
    }

    /// Discriminator states the last step reached (before any reset: the true s_{t+1}).
    pub fn amp_states(&self) -> &[f32] {
        &self.amp
    }

    /// Discriminator states now (after resets): the s_t of the next step's transitions.
    pub fn amp_states_now(&self) -> Vec<f32> {
        self.tasks.iter().flat_map(|t| t.amp_now.iter().copied()).collect()
    }

    /// Per world: whether the last step was a real transition (false after a blow-up, whose
    /// (s_t, s_{t+1}) would pair a state with the reset that replaced it).
    pub fn amp_transition_valid(&self) -> Vec<bool> {
        self.tasks.iter().map(|t| !t.blew_up).collect()
    }

    /// Robot mass, kg (for CoT).
    pub fn mass(&self) -> f64 {
        self.layout.mass
    }

    /// Metrics gathered since the last call.
    pub fn take_metrics(&mut self) -> MetricsAccumulator {
        std::mem::take(&mut self.metrics)
    }

    /// Sets every world's command (evaluation: a fixed command, no resampling until
    /// `resampling_time`).
    pub fn set_commands(&mut self, command: [f64; 3]) {
        for t in &mut self.tasks {
            t.command = command;
            t.command_clock = 0.0;
        }
    }

    /// Sets each world's command (one per world, v_x, v_y, yaw rate; held until
    /// `commands.resampling_time` or the world's next reset draws another) and observes again,
    /// so the observations carry it at once.
    pub fn set_world_commands(&mut self, commands: &[[f64; 3]]) -> Result<(), EnvError> {
        if commands.len() != self.tasks.len() {
            return Err(EnvError::Input(format!(
                "{} commands for {} worlds",
                commands.len(),
                self.tasks.len()
            )));
        }
        if let Some(i) = commands.iter().position(|c| c.iter().any(|v| !v.is_finite())) {
            return Err(EnvError::Input(format!("command of world {i} is not finite: {:?}", commands[i])));
        }
        for (t, c) in self.tasks.iter_mut().zip(commands) {
            t.command = *c;
            t.command_clock = 0.0;
        }
        let (cfg, layout, terrain, table) = (&self.cfg, &self.layout, self.terrain.as_ref(), &self.table);
        self.worlds.par_for_each(&mut self.tasks, |_, world, task| {
            observe(cfg, layout, terrain, table, world, task)
        });
        self.gather();
        Ok(())
    }

    /// Control steps per episode: a world times out at this many steps (`env.episode_length_s`).
    pub fn max_episode_length(&self) -> usize {
        (self.cfg.env.episode_length_s / self.cfg.sim.control_dt() - 1e-9).ceil() as usize
    }

    /// Sets each world's progress into its episode, in control steps (rsl_rl's
    /// `init_at_random_ep_len`: episodes then time out at different steps).
    pub fn set_episode_steps(&mut self, steps: &[usize]) -> Result<(), EnvError> {
        if steps.len() != self.tasks.len() {
            return Err(EnvError::Input(format!(
                "{} episode lengths for {} worlds",
                steps.len(),
                self.tasks.len()
            )));
        }
        let max = self.max_episode_length();
        if let Some(i) = steps.iter().position(|s| *s >= max) {
            return Err(EnvError::Input(format!(
                "world {i}: episode step {} must be < the episode length {max}",
                steps[i]
            )));
        }
        for (t, s) in self.tasks.iter_mut().zip(steps) {
            t.episode_steps = *s;
        }
        Ok(())
    }

    /// Length of the critic's observation: `observations.critic`'s, or the policy's where the
    /// critic reads that.
    pub fn num_critic_obs(&self) -> usize {
        if self.critic_dim == 0 { self.obs_dim } else { self.critic_dim }
    }

    /// The critic's observations of every world, row-major (the privileged observation of
    /// legged_gym's `get_privileged_observations`); `None` where the critic reads the
    /// policy's.
    pub fn critic_observations(&self) -> Option<&[f32]> {
        (self.critic_dim > 0).then_some(self.critic_obs.as_slice())
    }

    /// Each world's terrain-curriculum level (legged_gym's `terrain_levels`); empty on flat
    /// ground.
    pub fn curriculum_levels(&self) -> Vec<usize> {
        match self.terrain {
            Some(_) => self.tasks.iter().map(|t| t.level).collect(),
            None => Vec::new(),
        }
    }

    /// Puts world `i` on level `levels[i]` (at most the top level) and resets every world
    /// there, as a resumed run continues its curriculum; false, changing nothing, on flat
    /// ground or where `levels` is not one level per world.
    pub fn restore_curriculum_levels(&mut self, levels: &[usize]) -> bool {
        let Some(top) = self.terrain.as_ref().map(|t| t.config.levels - 1) else { return false };
        if levels.len() != self.tasks.len() {
            return false;
        }
        for (task, &level) in self.tasks.iter_mut().zip(levels) {
            task.level = level.min(top);
        }
        self.reset_all();
        true
    }

    /// Resets every world and writes the first observations.
    pub fn reset_all(&mut self) {
        let (cfg, layout, terrain, table) = (&self.cfg, &self.layout, self.terrain.as_ref(), &self.table);
        self.worlds.par_for_each(&mut self.tasks, |_, world, task| {
            reset_world(cfg, layout, terrain, world, task, false);
            observe(cfg, layout, terrain, table, world, task);
        });
        self.gather();
    }

    fn gather(&mut self) {
        for (i, t) in self.tasks.iter().enumerate() {
            self.obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(&t.obs);
            self.critic_obs[i * self.critic_dim..(i + 1) * self.critic_dim].copy_from_slice(&t.critic_obs);
            self.amp[i * self.amp_dim..(i + 1) * self.amp_dim].copy_from_slice(&t.amp_state);
            self.rewards[i] = t.reward as f32;
            self.dones[i] = t.terminated || t.timeout;
            self.timeouts[i] = t.timeout && !t.terminated;
        }
    }

    pub fn num_envs(&self) -> usize {
        self.tasks.len()
    }

    /// Length of one world's policy observation.
    pub fn num_obs(&self) -> usize {
        self.obs_dim
    }

    pub fn num_actions(&self) -> usize {
        self.layout.actuated.len()
    }

    /// Every world's policy observation, row-major (after the last step's resets).
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// Every world's reward of the last step.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Where the last step ended an episode (terminated or timed out).
    pub fn dones(&self) -> &[bool] {
        &self.dones
    }

    /// Where the last step ended an episode by its time limit only.
    pub fn timeouts(&self) -> &[bool] {
        &self.timeouts
    }

    /// One control step of every world with `actions` (`num_envs × num_actions`, clipped to
    /// `observations.clip_actions`).
    pub fn step(&mut self, actions: &[f32]) {
        let na = self.layout.actuated.len();
        assert_eq!(actions.len(), self.tasks.len() * na, "actions: expected {} × {na}", self.tasks.len());
        for (t, a) in self.tasks.iter_mut().zip(actions.chunks_exact(na)) {
            let clip = self.cfg.observations.clip_actions;
            for (dst, src) in t.actions.iter_mut().zip(a) {
                *dst = f64::from(*src).clamp(-clip, clip);
            }
        }
        let (cfg, layout, terrain, table) = (&self.cfg, &self.layout, self.terrain.as_ref(), &self.table);
        self.worlds.par_for_each(&mut self.tasks, |_, world, task| {
            step_world(cfg, layout, terrain, table, world, task);
        });
        for t in &self.tasks {
            if !t.blew_up {
                self.metrics.add(&t.metrics);
            }
        }
        // Redraw the randomised model of every world that reset (a no-op without DR).
        for i in 0..self.tasks.len() {
            if self.tasks[i].terminated || self.tasks[i].timeout {
                self.worlds.redraw_variant(i);
            }
        }
        self.gather();
    }
}

impl Layout {
    fn new(robot: &Robot, cfg: &TaskConfig) -> Result<Self, EnvError> {
        let m = &robot.model;
        let default_qpos = robot.keyframe(&cfg.robot.default_pose).ok_or_else(|| {
            EnvError::Robot(format!(
                "{}: no keyframe named '{}' (robot.default_pose)",
                robot.path.display(),
                cfg.robot.default_pose
            ))
        })?;
        let qpos_adr: Vec<usize> = robot.joints.iter().map(|j| j.qpos_adr).collect();
        let dof_adr: Vec<usize> = robot.joints.iter().map(|j| j.dof_adr).collect();
        let default_dof_pos: Vec<f64> = qpos_adr.iter().map(|&a| default_qpos[a]).collect();
        let soft_limits = soft_limits(robot, cfg.rewards.soft_dof_pos_limit);
        let body_names: Vec<&str> = (0..m.ffi().nbody as usize)
            .map(|b| m.id_to_name(MjtObjBase::mjOBJ_BODY, b).unwrap_or(""))
            .collect();
        // A pattern matches every body whose name contains it; one that matches none is a typo
        // that would silently switch a penalty or a termination off.
        let names = |field: &str, patterns: &[String]| -> Result<Vec<bool>, EnvError> {
            if let Some(p) = patterns.iter().find(|p| !body_names.iter().any(|n| n.contains(p.as_str()))) {
                return Err(EnvError::Robot(format!(
                    "robot.{field}: \"{p}\" matches no body of {} (bodies: {})",
                    cfg.robot.model.display(),
                    body_names.iter().filter(|n| !n.is_empty()).copied().collect::<Vec<_>>().join(", ")
                )));
            }
            Ok(body_names.iter().map(|name| patterns.iter().any(|p| name.contains(p.as_str()))).collect())
        };
        let ground_geom = m
            .name_to_id(MjtObjBase::mjOBJ_GEOM, sim::scene::GROUND)
            .ok_or_else(|| EnvError::Robot("the scene has no ground geom".into()))?;
        // Stand height: base z minus the lowest foot in the default pose.
        let mut d = m.make_data();
        d.qpos_mut().copy_from_slice(&default_qpos);
        d.forward();
        let lowest = robot
            .feet
            .iter()
            .map(|f| match f.point {
                sim::FramePoint::Site(s) => d.site_xpos()[s][2],
                sim::FramePoint::Body(b) => d.xpos()[b][2],
            })
            .fold(f64::INFINITY, f64::min);
        Ok(Self {
            actuated: robot.actuators.clone(),
            qpos_adr,
            dof_adr,
            default_dof_pos,
            soft_limits,
            foot_bodies: robot.feet.iter().map(|f| f.body).collect(),
            undesired_bodies: names("undesired_contact_bodies", &cfg.robot.undesired_contact_bodies)?,
            termination_bodies: names("termination_contact_bodies", &cfg.robot.termination_contact_bodies)?,
            ground_geom,
            mass: robot.mass(),
            stand_height: default_qpos[2] - lowest,
            default_qpos,
        })
    }
}

/// Each joint's range shrunk about its middle to `soft` of its width (legged_gym's
/// `soft_dof_pos_limit`); unbounded where the joint has no range.
fn soft_limits(robot: &Robot, soft: f64) -> Vec<[f64; 2]> {
    let m = &robot.model;
    robot
        .joints
        .iter()
        .map(|j| {
            let jid = m.name_to_id(MjtObjBase::mjOBJ_JOINT, &j.name).expect("the joint is in the model");
            let [lo, hi] = m.jnt_range()[jid];
            if m.jnt_limited()[jid] {
                let (mid, half) = ((lo + hi) / 2.0, (hi - lo) / 2.0 * soft);
                [mid - half, mid + half]
            } else {
                [f64::NEG_INFINITY, f64::INFINITY]
            }
        })
        .collect()
}

/// Height of the lowest sole above the ground at a reset, m.
const SPAWN_CLEARANCE: f64 = 0.01;

fn ground_height(terrain: Option<&Terrain>, x: f64, y: f64) -> f64 {
    terrain.map_or(0.0, |t| t.height_at(x, y))
}

fn sample_command(cfg: &TaskConfig, world: &mut World) -> [f64; 3] {
    let c = &cfg.commands;
    let mut draw = |r: [f64; 2]| if r[0] < r[1] { world.rng.gen_range(r[0]..r[1]) } else { r[0] };
    let mut cmd = [draw(c.lin_vel_x), draw(c.lin_vel_y), draw(c.ang_vel_yaw)];
    if cmd[0].hypot(cmd[1]) < c.zero_below {
        cmd[0] = 0.0;
        cmd[1] = 0.0;
    }
    cmd
}

/// How far a world got in the episode that just ended, for the terrain curriculum.
#[derive(Debug, Clone, Copy)]
pub struct CurriculumWalk {
    /// Distance from the spawn point in the ground plane, m.
    pub walked: f64,
    /// The commanded planar speed × the episode length, m.
    pub commanded: f64,
    /// A tile's side, m.
    pub tile_size: f64,
}

/// legged_gym's `_update_terrain_curriculum` for one world at its reset: a level up after
/// walking farther than `curriculum_up_fraction` of a tile, a level down after walking less
/// than `curriculum_down_fraction` of the commanded distance, and a world that solved the top
/// level sent to a level drawn uniformly from all of them. That last rule bounds what the
/// curriculum can show: a world that solves every level spends 2 / (levels + 1) of its
/// episodes on the top one (a third at 5 levels), never "most" (docs/rough.md).
pub fn next_curriculum_level<R: Rng>(
    level: usize,
    walk: CurriculumWalk,
    levels: usize,
    env: &crate::config::EnvConfig,
    rng: &mut R,
) -> usize {
    if walk.walked > env.curriculum_up_fraction * walk.tile_size {
        if level + 1 >= levels { rng.gen_range(0..levels) } else { level + 1 }
    } else if walk.walked < env.curriculum_down_fraction * walk.commanded && level > 0 {
        level - 1
    } else {
        level
    }
}

/// A randomised reset near the default pose, on the world's terrain tile.
fn reset_world(
    cfg: &TaskConfig,
    layout: &Layout,
    terrain: Option<&Terrain>,
    world: &mut World,
    task: &mut WorldTask,
    curriculum: bool,
) {
    let env = &cfg.env;
    if let Some(t) = terrain {
        if curriculum && env.curriculum {
            let qpos = world.dynamics.data().qpos();
            let walked =
                (Vector3::new(qpos[0], qpos[1], 0.0) - Vector3::new(task.spawn.x, task.spawn.y, 0.0)).norm();
            let commanded = task.command[0].hypot(task.command[1]) * env.episode_length_s;
            let walk = CurriculumWalk { walked, commanded, tile_size: t.config.tile_size };
            task.level = next_curriculum_level(task.level, walk, t.config.levels, env, &mut world.rng);
        }
        let [x, y, _] = t.tile_center(task.level, task.column);
        task.spawn = Vector3::new(x, y, 0.0);
    } else {
        task.spawn = Vector3::zeros();
    }
    let rng = &mut world.rng;
    let off = env.reset_xy_offset;
    let (dx, dy) = if off > 0.0 { (rng.gen_range(-off..off), rng.gen_range(-off..off)) } else { (0.0, 0.0) };
    let (x, y) = (task.spawn.x + dx, task.spawn.y + dy);
    // The curriculum measures the distance walked from where the world actually started.
    task.spawn = Vector3::new(x, y, 0.0);
    let mut qpos = layout.default_qpos.clone();
    qpos[0] = x;
    qpos[1] = y;
    qpos[2] = ground_height(terrain, x, y) + layout.stand_height + SPAWN_CLEARANCE;
    let yaw = if env.reset_yaw_range > 0.0 {
        rng.gen_range(-env.reset_yaw_range..env.reset_yaw_range)
    } else {
        0.0
    };
    let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
    let [lo, hi] = env.reset_joint_scale;
    for (&a, d) in layout.qpos_adr.iter().zip(&layout.default_dof_pos) {
        qpos[a] = d * if lo < hi { rng.gen_range(lo..hi) } else { lo };
    }
    let mut qvel = vec![0.0; world.dynamics.data().qvel().len()];
    let v = env.reset_base_velocity;
    if v > 0.0 {
        for q in &mut qvel[..6] {
            *q = rng.gen_range(-v..v);
        }
    }
    world.reset(&qpos, &qvel);
    // Lift (or lower) the robot so that its lowest sole is 1 cm above the ground under it.
    let clearance = world
        .dynamics
        .foot_positions()
        .iter()
        .map(|p| p[2] - ground_height(terrain, p[0], p[1]))
        .fold(f64::INFINITY, f64::min);
    if clearance.is_finite() {
        qpos[2] += SPAWN_CLEARANCE - clearance;
        world.reset(&qpos, &qvel);
    }
    task.command = sample_command(cfg, world);
    task.command_clock = 0.0;
    task.actions.fill(0.0);
    task.last_actions.fill(0.0);
    task.last_dof_vel.iter_mut().zip(&layout.dof_adr).for_each(|(l, &a)| *l = qvel[a]);
    task.air_time.fill(0.0);
    task.last_contact.fill(false);
    task.episode_steps = 0;
    task.episode_sums.fill(0.0);
}

/// Ground contacts of the feet, of penalised bodies and of termination bodies.
fn contacts<M: sim::mujoco_rs::wrappers::mj_model::traits::ModelType>(
    layout: &Layout,
    data: &MjData<M>,
    feet: &mut [bool],
    undesired_touching: &mut [bool],
) -> (usize, bool) {
    feet.fill(false);
    undesired_touching.fill(false);
    let mut terminal = false;
    let geom_body = data.model().geom_bodyid();
    for c in data.contact() {
        let [g1, g2] = [c.geom[0] as usize, c.geom[1] as usize];
        let other = if g1 == layout.ground_geom {
            g2
        } else if g2 == layout.ground_geom {
            g1
        } else {
            continue;
        };
        let body = geom_body[other] as usize;
        for (k, &fb) in layout.foot_bodies.iter().enumerate() {
            if fb == body {
                feet[k] = true;
            }
        }
        undesired_touching[body] |= layout.undesired_bodies[body];
        terminal |= layout.termination_bodies[body];
    }
    (undesired_touching.iter().filter(|t| **t).count(), terminal)
}

/// What every stage of a step reads: the config, the robot's layout, the terrain, the reward
/// table.
#[derive(Clone, Copy)]
struct StepContext<'a> {
    cfg: &'a TaskConfig,
    layout: &'a Layout,
    terrain: Option<&'a Terrain>,
    table: &'a RewardTable,
}

/// What the state after the physics says, for the reward and the end of the episode.
struct StepState {
    base: BaseState,
    base_height: f64,
    undesired_contacts: usize,
    terminal_contact: bool,
}

/// One control step of one world (Playground's `step`, IsaacLab's manager order): actions to
/// servo targets, physics, the state read back, the IMF term and the reward, the metrics, and
/// the end of the episode.
fn step_world(
    cfg: &TaskConfig,
    layout: &Layout,
    terrain: Option<&Terrain>,
    table: &RewardTable,
    world: &mut World,
    task: &mut WorldTask,
) {
    let ctx = StepContext { cfg, layout, terrain, table };
    let dt = cfg.sim.control_dt();
    task.finished = None;
    task.blew_up = false;
    set_targets(&ctx, task);
    world.maybe_push(&cfg.domain_rand, dt);
    let power = match world.step_control(&task.scratch.targets, cfg.sim.decimation) {
        Ok(p) => p,
        Err(_) => return end_blown_up(&ctx, world, task),
    };
    position_stage(cfg, table, world);
    task.episode_steps += 1;
    task.command_clock += dt;
    let state = read_state(&ctx, world, task);
    let imf = imf_term(&ctx, world, task);
    reward(&ctx, &state, imf, task);
    record_metrics(&state, power, world, task);
    task.last_actions.copy_from_slice(&task.actions);
    task.last_dof_vel.copy_from_slice(&task.scratch.dof_vel);
    end_step(&ctx, &state, world, task);
}

/// Joint-position targets: the default pose plus `action_scale` times the actions.
fn set_targets(ctx: &StepContext, task: &mut WorldTask) {
    let (layout, scale) = (ctx.layout, ctx.cfg.observations.action_scale);
    for ((t, &j), a) in task.scratch.targets.iter_mut().zip(&layout.actuated).zip(&task.actions) {
        *t = layout.default_dof_pos[j] + scale * a;
    }
}

/// A blow-up: counted (by `World`), the episode ended, and never let into the batch.
fn end_blown_up(ctx: &StepContext, world: &mut World, task: &mut WorldTask) {
    task.blew_up = true;
    task.terminated = true;
    task.timeout = false;
    task.reward = 0.0;
    task.finished = Some((task.episode_sums.clone(), task.episode_steps));
    reset_world(ctx.cfg, ctx.layout, ctx.terrain, world, task, false);
    observe(ctx.cfg, ctx.layout, ctx.terrain, ctx.table, world, task);
    if task.record_final_obs {
        // No state to end in: the blow-up's episode "ends" in its reset.
        task.final_obs.copy_from_slice(&task.obs);
    }
}

/// The joints, their accelerations, torques, contacts and air times, and the base, after the
/// physics.
fn read_state(ctx: &StepContext, world: &World, task: &mut WorldTask) -> StepState {
    let dt = ctx.cfg.sim.control_dt();
    let data = world.dynamics.data();
    let (qpos, qvel) = (data.qpos(), data.qvel());
    let base = BaseState::from_free_joint(qpos, qvel);
    let sc = &mut task.scratch;
    sc.read_joints(ctx.layout, qpos, qvel);
    for ((acc, v), l) in sc.dof_acc.iter_mut().zip(&sc.dof_vel).zip(&task.last_dof_vel) {
        *acc = (v - l) / dt;
    }
    sc.torques.copy_from_slice(data.actuator_force());
    let (undesired_contacts, terminal_contact) =
        contacts(ctx.layout, data, &mut sc.contact, &mut sc.undesired_touching);
    for k in 0..sc.contact.len() {
        task.air_time[k] += dt;
        sc.first_contact[k] = sc.contact[k] && !task.last_contact[k];
        sc.air[k] = task.air_time[k];
        if sc.contact[k] {
            task.air_time[k] = 0.0;
        }
    }
    task.last_contact.copy_from_slice(&sc.contact);
    let base_height = base.pos.z - ground_height(ctx.terrain, base.pos.x, base.pos.y);
    StepState { base, base_height, undesired_contacts, terminal_contact }
}

/// ξ of each foot from this world's H and Jacobians (the paper's Section IV), into the
/// metrics, and the IMF term's value: r_IMF averaged over the feet `rewards.imf_feet` counts
/// (summed at touchdowns); 0 where the term and the metric are both off.
fn imf_term(ctx: &StepContext, world: &mut World, task: &mut WorldTask) -> f64 {
    task.metrics.xi.fill(f64::NAN);
    let r = &ctx.cfg.rewards;
    if !(ctx.table.uses_imf() || r.imf_metrics)
        || world.dynamics.feet_imf(r.imf_armature.value(), &mut task.imf).is_err()
    {
        return 0.0;
    }
    let sc = &task.scratch;
    let (mut sum, mut count) = (0.0, 0usize);
    for (k, f) in task.imf.iter().enumerate() {
        task.metrics.xi[k] = f.xi;
        let counts = match r.imf_feet {
            ImfFeet::All => true,
            ImfFeet::Swing => !sc.contact[k],
            ImfFeet::Touchdown => sc.first_contact[k],
        };
        if counts {
            sum += f.reward(r.imf_epsilon);
            count += 1;
        }
    }
    match r.imf_feet {
        ImfFeet::Touchdown => sum,
        _ if count > 0 => sum / count as f64,
        _ => 0.0,
    }
}

/// The step's reward from the table's terms, and the episode's sums.
fn reward(ctx: &StepContext, state: &StepState, imf: f64, task: &mut WorldTask) {
    let (sc, base, layout) = (&task.scratch, &state.base, ctx.layout);
    let inputs = RewardInputs {
        lin_vel_b: base.lin_vel_b,
        ang_vel_b: base.ang_vel_b,
        gravity_b: base.gravity_b,
        command: task.command,
        base_height: state.base_height,
        torques: &sc.torques,
        dof_pos: &sc.dof_pos,
        default_dof_pos: &layout.default_dof_pos,
        dof_acc: &sc.dof_acc,
        soft_limits: &layout.soft_limits,
        actions: &task.actions,
        last_actions: &task.last_actions,
        undesired_contacts: state.undesired_contacts,
        first_contact: &sc.first_contact,
        air_time: &sc.air,
        imf,
    };
    task.reward = ctx.table.evaluate(&inputs, &ctx.cfg.rewards, &mut task.per_term);
    for (s, v) in task.episode_sums.iter_mut().zip(&task.per_term) {
        *s += v;
    }
}

/// The step's energy and tracking metrics.
fn record_metrics(state: &StepState, power: sim::Power, world: &World, task: &mut WorldTask) {
    let (base, command, sc) = (&state.base, task.command, &task.scratch);
    let m = &mut task.metrics;
    m.power = power;
    m.speed_xy = base.lin_vel_w.x.hypot(base.lin_vel_w.y);
    m.velocity_error = [
        base.lin_vel_b.x - command[0],
        base.lin_vel_b.y - command[1],
        base.ang_vel_b.x,
        base.ang_vel_b.y,
        base.ang_vel_b.z - command[2],
    ];
    m.speed_error = m.speed_xy - command[0].hypot(command[1]);
    m.command = command;
    m.base_lin_vel = base.lin_vel_b.into();
    m.base_ang_vel = base.ang_vel_b.into();
    m.contact.copy_from_slice(&sc.contact);
    m.torque_abs.iter_mut().zip(&sc.torques).for_each(|(a, t)| *a = t.abs());
    m.servo.clone_from(&world.servo);
}

/// Termination and time-out, the command's resampling, the discriminator's states, the reset
/// of an ended episode (its final observation kept), and the next observation.
fn end_step(ctx: &StepContext, state: &StepState, world: &mut World, task: &mut WorldTask) {
    let (cfg, layout, terrain) = (ctx.cfg, ctx.layout, ctx.terrain);
    let dt = cfg.sim.control_dt();
    task.terminated = (cfg.termination.on_contact && state.terminal_contact)
        || state.base.tilt() > cfg.termination.max_tilt;
    task.timeout = task.episode_steps as f64 * dt >= cfg.env.episode_length_s - 1e-9;
    if task.command_clock >= cfg.commands.resampling_time {
        task.command = sample_command(cfg, world);
        task.command_clock = 0.0;
    }
    // The discriminator's s_{t+1} is the state the step reached, before any reset.
    write_amp_state(layout, terrain, world, task);
    if task.terminated || task.timeout {
        if task.record_final_obs {
            write_policy_obs(cfg, layout, world, task);
            task.final_obs.copy_from_slice(&task.obs);
        }
        task.finished = Some((task.episode_sums.clone(), task.episode_steps));
        reset_world(cfg, layout, terrain, world, task, true);
        position_stage(cfg, ctx.table, world);
        // amp_state keeps the state reached; amp_now gets the state after the reset.
        std::mem::swap(&mut task.amp_state, &mut task.amp_now);
        write_amp_state(layout, terrain, world, task);
        std::mem::swap(&mut task.amp_state, &mut task.amp_now);
    } else {
        task.amp_now.copy_from_slice(&task.amp_state);
    }
    write_policy_obs(cfg, layout, world, task);
}

/// What the step needs of MuJoCo's position stage: kinematics for the foot positions, and
/// the mass matrix and its factor only when the IMF term is active.
fn position_stage(cfg: &TaskConfig, table: &RewardTable, world: &mut World) {
    if table.uses_imf() || cfg.rewards.imf_metrics {
        world.dynamics.position_stage();
    } else {
        world.dynamics.kinematics();
    }
}

/// Observations at the current state (after a reset).
fn observe(
    cfg: &TaskConfig,
    layout: &Layout,
    terrain: Option<&Terrain>,
    table: &RewardTable,
    world: &mut World,
    task: &mut WorldTask,
) {
    position_stage(cfg, table, world);
    write_amp_state(layout, terrain, world, task);
    // After a start, resume or blow-up reset the state just written is also the s_t of the
    // next transition handed to the discriminator.
    task.amp_now.copy_from_slice(&task.amp_state);
    write_policy_obs(cfg, layout, world, task);
}

fn write_amp_state(layout: &Layout, terrain: Option<&Terrain>, world: &World, task: &mut WorldTask) {
    let data = world.dynamics.data();
    let (qpos, qvel) = (data.qpos(), data.qvel());
    let base = BaseState::from_free_joint(qpos, qvel);
    let sc = &mut task.scratch;
    sc.read_joints(layout, qpos, qvel);
    let inv = base.orientation.inverse();
    for (k, p) in sc.feet_b.iter_mut().enumerate() {
        *p = inv * (Vector3::from(world.dynamics.foot_position(k)) - base.pos);
    }
    let height = base.pos.z - ground_height(terrain, base.pos.x, base.pos.y);
    observations::amp_state(&sc.dof_pos, &sc.dof_vel, &sc.feet_b, &base, height, &mut task.amp_state);
}

fn write_policy_obs(cfg: &TaskConfig, layout: &Layout, world: &mut World, task: &mut WorldTask) {
    let data = world.dynamics.data();
    let (qpos, qvel) = (data.qpos(), data.qvel());
    let base = BaseState::from_free_joint(qpos, qvel);
    let sc = &mut task.scratch;
    sc.read_joints(layout, qpos, qvel);
    let rng = &mut world.rng;
    let mut draw = || rng.gen_range(-1.0..=1.0);
    let noise: observations::Noise = if cfg.observations.noise { Some(&mut draw) } else { None };
    let o = &cfg.observations;
    let (q0, last, command) = (&layout.default_dof_pos, &task.last_actions, &task.command);
    let write = |kind, noise, out: &mut [f32]| {
        observations::policy_observation(
            o,
            kind,
            &base,
            command,
            &sc.dof_pos,
            q0,
            &sc.dof_vel,
            last,
            noise,
            out,
        )
    };
    write(o.policy, noise, &mut task.obs);
    if let Some(kind) = o.separate_critic() {
        write(kind, None, &mut task.critic_obs);
    }
}
