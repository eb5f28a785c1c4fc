//! Every number of the task, one `serde` struct per section; `Default` is the paper's value
//! (or, where the paper is silent, the legged_gym value a user of the field expects). A TOML
//! file overrides only what differs.

use serde::{Deserialize, Serialize};
use sim::{DomainRandConfig, SimConfig, TerrainConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Sections of an experiment file that are not the task's: the learner's and the evaluation
/// protocol's (`experiment::config::ExperimentConfig` reads them).
pub const NON_TASK_SECTIONS: [&str; 4] = ["ppo", "amp", "train", "eval"];

/// The whole task configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct TaskConfig {
    pub robot: RobotConfig,
    pub env: EnvConfig,
    pub sim: SimConfig,
    pub terrain: TerrainConfig,
    pub domain_rand: DomainRandConfig,
    pub commands: CommandConfig,
    pub observations: ObservationConfig,
    pub rewards: RewardConfig,
    pub termination: TerminationConfig,
}

impl TaskConfig {
    /// Reads a TOML file; errors name the file and the offending key.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let at = || path.to_path_buf();
        let text = std::fs::read_to_string(path).map_err(|cause| ConfigError::Read { path: at(), cause })?;
        Self::from_toml(&text).map_err(|e| ConfigError::InFile { path: at(), cause: Box::new(e) })
    }

    /// Parses TOML text and checks every section. An experiment file's sections that are not
    /// the task's (`[ppo]`, `[amp]`, `[train]`, `[eval]`) are skipped here.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let mut table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string()))?;
        let amp =
            table.get("amp").and_then(|a| a.get("enabled")).and_then(toml::Value::as_bool).unwrap_or(false);
        for key in NON_TASK_SECTIONS {
            table.remove(key);
        }
        Self::from_table(table, amp)
    }

    /// Parses the task's sections of a config table (the learner's removed). `[rewards.weights]`
    /// is merged over the structure's own weights ([`RewardConfig::base_weights`]: eq. 15's for
    /// an AMP experiment, Table I's otherwise), so a file lists only the weights it changes and a
    /// weight of 0 removes a term — legged_gym's `rewards.scales` inheritance.
    pub fn from_table(mut table: toml::Table, amp: bool) -> Result<Self, ConfigError> {
        let parse = |e: toml::de::Error| ConfigError::Parse(e.to_string());
        let listed = match table.get_mut("rewards").and_then(toml::Value::as_table_mut) {
            Some(rewards) => rewards.remove("weights"),
            None => None,
        };
        let mut cfg: Self = toml::Value::Table(table).try_into().map_err(parse)?;
        cfg.rewards.weights = RewardConfig::base_weights(amp);
        if let Some(listed) = listed {
            let toml::Value::Table(listed) = listed else {
                return Err(invalid("rewards.weights: expected a table of term = weight".into()));
            };
            for (name, w) in listed {
                let w = w.as_float().or_else(|| w.as_integer().map(|i| i as f64));
                let w = w.ok_or_else(|| invalid(format!("rewards.weights.{name}: expected a number")))?;
                cfg.rewards.weights.insert(name, w);
            }
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks ranges and names; the message names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.sim.validate().map_err(|e| invalid(e.to_string()))?;
        self.terrain.validate().map_err(|e| invalid(e.to_string()))?;
        self.commands.validate()?;
        self.rewards.validate()?;
        self.observations.validate()?;
        if self.env.num_worlds == 0 {
            return Err(invalid("env.num_worlds must be >= 1".into()));
        }
        let e = &self.env;
        for (name, v) in [
            ("env.curriculum_up_fraction", e.curriculum_up_fraction),
            ("env.curriculum_down_fraction", e.curriculum_down_fraction),
            ("env.reset_yaw_range", e.reset_yaw_range),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(format!("{name} = {v} must be a finite number >= 0")));
            }
        }
        positive("env.episode_length_s", self.env.episode_length_s)
    }

    /// The evaluation variant (the protocol of docs/study.md): `worlds` worlds walking straight ahead at
    /// a fixed `speed` for episodes of `episode_s` seconds, with domain randomisation,
    /// observation noise and the curriculum off, and ξ measured at every step.
    pub fn for_evaluation(&self, speed: f64, worlds: usize, episode_s: f64) -> Self {
        let mut t = self.clone();
        t.env.num_worlds = worlds;
        t.env.episode_length_s = episode_s;
        t.env.curriculum = false;
        t.domain_rand.enabled = false;
        t.observations.noise = false;
        t.commands = CommandConfig {
            lin_vel_x: [speed, speed],
            lin_vel_y: [0.0, 0.0],
            ang_vel_yaw: [0.0, 0.0],
            resampling_time: 1e9,
            zero_below: 0.0,
        };
        t.rewards.imf_metrics = true;
        // ξ in an evaluation is the robot's own (the model's H, armature included), whatever
        // H the IMF reward used in training, so every structure's ξ is on one scale.
        t.rewards.imf_armature = ImfArmature::Model;
        t
    }

    /// The rough-ground evaluation terrain (docs/rough.md, the protocol): the training grid
    /// generated anew with `seed` (training's is another), with enough rows at the hardest
    /// difficulty beyond the last level that a world walking `walk_m` straight ahead from any
    /// level stays on rough ground; the worlds spread evenly over every level and column
    /// (world i on level ⌊i / columns⌋ mod levels, column i mod columns), each starting at its
    /// tile's centre facing +x, through rising levels of its column's type.
    pub fn rough_evaluation_terrain(&mut self, seed: u64, walk_m: f64) {
        let t = &mut self.terrain;
        t.seed = seed;
        let half_tile = 0.5 * t.tile_size;
        t.extra_levels = ((walk_m - half_tile).max(0.0) / t.tile_size).ceil() as usize + 1;
        self.env.max_initial_level = t.levels - 1;
        self.env.reset_yaw_range = 0.0;
        self.env.reset_xy_offset = 0.0;
    }

    /// The task's sections as TOML, every weight written out. `ExperimentConfig::to_toml` adds
    /// the learner's sections: read back without its `[amp]`, an AMP config's weights would merge
    /// over Table I instead of eq. 15's.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("the config serialises")
    }
}

/// What is wrong with a task config; messages name the file and the field.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{}: cannot read: {cause}", path.display())]
    Read { path: std::path::PathBuf, cause: std::io::Error },
    /// Not TOML, an unknown key or a value of the wrong type (toml's message names the key).
    #[error("{0}")]
    Parse(String),
    /// A value out of range, or fields that contradict each other.
    #[error("{0}")]
    Invalid(String),
    #[error("{}: {cause}", path.display())]
    InFile { path: std::path::PathBuf, cause: Box<ConfigError> },
}

fn invalid(msg: String) -> ConfigError {
    ConfigError::Invalid(msg)
}

fn positive(name: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(invalid(format!("{name} = {v} must be a number > 0"))) }
}

/// The robot and its nominal pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// MJCF or URDF file, relative to the working directory.
    pub model: PathBuf,
    /// Keyframe of the default pose: action 0 holds it, resets start near it.
    pub default_pose: String,
    /// Foot frames; empty: the model's frames named *foot.
    pub feet: Vec<String>,
    /// Bodies whose ground contact is penalised (name substrings), Table I's "limb contact".
    pub undesired_contact_bodies: Vec<String>,
    /// Bodies whose ground contact ends the episode (name substrings).
    pub termination_contact_bodies: Vec<String>,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            model: "models/husky/husky.xml".into(),
            default_pose: "stand".into(),
            feet: Vec::new(),
            undesired_contact_bodies: vec!["thigh".into(), "calf".into()],
            termination_contact_bodies: vec!["base".into()],
        }
    }
}

impl RobotConfig {
    /// How the model is loaded: the feet named here, or the model's `*foot` frames.
    pub fn options(&self) -> sim::RobotOptions {
        sim::RobotOptions { feet: (!self.feet.is_empty()).then(|| self.feet.clone()), passive: Vec::new() }
    }
}

/// Worlds, episodes and seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    pub num_worlds: usize,
    pub episode_length_s: f64,
    pub seed: u64,
    /// Scale of the default joint angles at a reset, uniform in this range.
    pub reset_joint_scale: [f64; 2],
    /// Largest base linear and angular speed at a reset, m/s and rad/s.
    pub reset_base_velocity: f64,
    /// Largest random offset of the spawn point in x and y, m.
    pub reset_xy_offset: f64,
    /// Terrain curriculum: worlds start on levels up to this one.
    pub max_initial_level: usize,
    pub curriculum: bool,
    /// Curriculum (legged_gym's `_update_terrain_curriculum`): a world that walked farther
    /// than this fraction of a tile moves a level up…
    pub curriculum_up_fraction: f64,
    /// …and one that walked less than this fraction of its commanded distance moves down.
    pub curriculum_down_fraction: f64,
    /// Reset yaw is drawn uniformly from ± this, rad (π: any heading).
    pub reset_yaw_range: f64,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            num_worlds: 64,
            episode_length_s: 20.0,
            seed: 1,
            reset_joint_scale: [0.9, 1.1],
            reset_base_velocity: 0.2,
            reset_xy_offset: 0.3,
            max_initial_level: 1,
            curriculum: true,
            curriculum_up_fraction: 0.5,
            curriculum_down_fraction: 0.5,
            reset_yaw_range: std::f64::consts::PI,
        }
    }
}

/// Velocity commands `(v_x, v_y, ω_z)` in the base frame, uniform in the ranges, resampled
/// every `resampling_time` s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommandConfig {
    pub lin_vel_x: [f64; 2],
    pub lin_vel_y: [f64; 2],
    pub ang_vel_yaw: [f64; 2],
    pub resampling_time: f64,
    /// Planar commands slower than this are set to zero (the robot learns to stand).
    pub zero_below: f64,
}

impl Default for CommandConfig {
    fn default() -> Self {
        Self {
            lin_vel_x: [0.0, 2.0],
            lin_vel_y: [-0.5, 0.5],
            ang_vel_yaw: [-1.0, 1.0],
            resampling_time: 10.0,
            zero_below: 0.2,
        }
    }
}

impl CommandConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        for (name, r) in
            [("lin_vel_x", self.lin_vel_x), ("lin_vel_y", self.lin_vel_y), ("ang_vel_yaw", self.ang_vel_yaw)]
        {
            if r[0].is_nan() || r[1].is_nan() || r[0] > r[1] {
                return Err(invalid(format!("commands.{name} = {r:?}: the lower bound exceeds the upper")));
            }
        }
        positive("commands.resampling_time", self.resampling_time)
    }
}

/// Which observation the policy gets (the paper's Section VI).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyObservation {
    /// 56: v_b, ω_b, g_b, command, 16 θ, 16 θ̇, 12 previous actions (hand-crafted reward).
    Full,
    /// 50: the same without v_b and ω_b (the AMP policy).
    Amp,
}

/// Observation scales and noise (legged_gym's values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObservationConfig {
    pub policy: PolicyObservation,
    /// The critic's observation where it differs from the policy's (an asymmetric actor-critic):
    /// AMP_for_hardware's `num_privileged_obs = 48` (the base velocities and the 42 of the AMP
    /// policy, `a1_amp_config.py`), rsl_rl's and IsaacLab's `critic` observation group.
    /// Written without noise (a training-time quantity only; no deployed policy reads it).
    /// None (the default): the critic reads the policy's observation.
    pub critic: Option<PolicyObservation>,
    pub lin_vel_scale: f64,
    pub ang_vel_scale: f64,
    pub dof_pos_scale: f64,
    pub dof_vel_scale: f64,
    /// Joint targets are default + `action_scale` · action.
    pub action_scale: f64,
    /// Actions are clipped to ± this.
    pub clip_actions: f64,
    pub noise: bool,
    /// Uniform noise amplitudes before scaling: lin vel, ang vel, gravity, dof pos, dof vel.
    pub noise_lin_vel: f64,
    pub noise_ang_vel: f64,
    pub noise_gravity: f64,
    pub noise_dof_pos: f64,
    pub noise_dof_vel: f64,
}

impl Default for ObservationConfig {
    fn default() -> Self {
        Self {
            policy: PolicyObservation::Full,
            critic: None,
            lin_vel_scale: 2.0,
            ang_vel_scale: 0.25,
            dof_pos_scale: 1.0,
            dof_vel_scale: 0.05,
            action_scale: 0.25,
            clip_actions: 100.0,
            noise: false,
            noise_lin_vel: 0.1,
            noise_ang_vel: 0.2,
            noise_gravity: 0.05,
            noise_dof_pos: 0.01,
            noise_dof_vel: 1.5,
        }
    }
}

impl ObservationConfig {
    /// The critic's own observation, where it differs from the policy's.
    pub fn separate_critic(&self) -> Option<PolicyObservation> {
        self.critic.filter(|c| *c != self.policy)
    }

    /// Scales and the action clip are finite and > 0, noise amplitudes finite and >= 0.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (name, v) in [
            ("lin_vel_scale", self.lin_vel_scale),
            ("ang_vel_scale", self.ang_vel_scale),
            ("dof_pos_scale", self.dof_pos_scale),
            ("dof_vel_scale", self.dof_vel_scale),
            ("action_scale", self.action_scale),
            ("clip_actions", self.clip_actions),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(format!("observations.{name} = {v} must be a finite number > 0")));
            }
        }
        for (name, v) in [
            ("noise_lin_vel", self.noise_lin_vel),
            ("noise_ang_vel", self.noise_ang_vel),
            ("noise_gravity", self.noise_gravity),
            ("noise_dof_pos", self.noise_dof_pos),
            ("noise_dof_vel", self.noise_dof_vel),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(format!("observations.{name} = {v} must be a finite number >= 0")));
            }
        }
        Ok(())
    }
}

/// Which feet the IMF reward averages over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImfFeet {
    All,
    /// Feet not in contact: the ones about to strike the ground.
    Swing,
    /// The feet that touch down this step (first contact), summed, not averaged: the term pays
    /// at the impacts the IMF is about (the paper's Fig. 1), nothing while a foot stands or
    /// swings.
    Touchdown,
}

/// The inertia matrix the IMF term uses: the model's (servo armature included), or every
/// joint's armature replaced by one value in kg m² — `0` gives the armature-free H that a
/// Pinocchio model built from a URDF (what the paper fed its state into) has. Physics is
/// unchanged either way. In TOML: `imf_armature = "model"` or `imf_armature = 0.0`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "ArmatureRepr", into = "ArmatureRepr")]
pub enum ImfArmature {
    #[default]
    Model,
    Value(f64),
}

impl ImfArmature {
    /// The replacement armature, if any (what `sim::Dynamics::feet_imf` takes).
    pub fn value(self) -> Option<f64> {
        match self {
            ImfArmature::Model => None,
            ImfArmature::Value(v) => Some(v),
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum ArmatureRepr {
    Name(String),
    Value(f64),
}

/// A `rewards.imf_armature` that is neither "model" nor an armature (serde's message for the
/// field).
#[derive(Debug, thiserror::Error)]
pub enum ArmatureError {
    #[error("\"{0}\": expected \"model\" or an armature in kg m² (>= 0)")]
    UnknownName(String),
    #[error("{0}: an armature must be a finite number >= 0 (kg m²)")]
    OutOfRange(f64),
}

impl TryFrom<ArmatureRepr> for ImfArmature {
    type Error = ArmatureError;
    fn try_from(r: ArmatureRepr) -> Result<Self, ArmatureError> {
        match r {
            ArmatureRepr::Name(n) if n == "model" => Ok(ImfArmature::Model),
            ArmatureRepr::Name(n) => Err(ArmatureError::UnknownName(n)),
            ArmatureRepr::Value(v) if v.is_finite() && v >= 0.0 => Ok(ImfArmature::Value(v)),
            ArmatureRepr::Value(v) => Err(ArmatureError::OutOfRange(v)),
        }
    }
}

impl From<ImfArmature> for ArmatureRepr {
    fn from(a: ImfArmature) -> Self {
        match a {
            ImfArmature::Model => ArmatureRepr::Name("model".into()),
            ImfArmature::Value(v) => ArmatureRepr::Value(v),
        }
    }
}

/// The reward table: a weight per named term (terms with weight 0 are dropped at start-up)
/// and the terms' parameters. `Default` is the paper's hand-crafted structure (Table I)
/// without the IMF term.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    pub weights: BTreeMap<String, f64>,
    /// Multiply every weight by the control period (legged_gym's convention).
    pub scale_by_dt: bool,
    /// σ² of the exponential tracking terms of Table I.
    pub tracking_sigma: f64,
    /// The AMP task reward's kernel (eq. 15): left out, the paper's exp(−‖e‖); a σ² here,
    /// legged_gym's `_reward_tracking_lin_vel` / `_ang_vel` exp(−‖e‖² / σ²), which
    /// AMP_for_hardware inherits (its default 0.25).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub task_tracking_sigma: Option<f64>,
    /// H_desired of the height penalty, m above the ground under the base.
    pub base_height_target: f64,
    /// `thr` of the air-time reward, s.
    pub air_time_threshold: f64,
    /// Planar command at or below which the air-time reward is zero, m/s (IsaacLab: 0.1).
    pub air_time_min_command: f64,
    /// Joint limits for the penalty are this fraction of the model's ranges.
    pub soft_dof_pos_limit: f64,
    /// Planar command below which the stand-still term applies, m/s.
    pub stand_still_below: f64,
    pub imf_feet: ImfFeet,
    /// Floor of 1 − ξ in −log(1 − ξ).
    pub imf_epsilon: f64,
    /// The H of the IMF term: `"model"` or an armature (kg m²) replacing every joint's.
    pub imf_armature: ImfArmature,
    /// Compute ξ of every foot at every step even when the IMF term's weight is 0 (evaluation).
    pub imf_metrics: bool,
}

/// Table I of the paper: the hand-crafted terms and their weights.
pub const HAND_CRAFTED_WEIGHTS: [(&str, f64); 13] = [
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

/// The AMP task reward's weights (eq. 15; the paper's Results: w_v = 2.5, w_ω = 1.5).
pub const AMP_TASK_WEIGHTS: [(&str, f64); 2] = [("task_lin_vel", 2.5), ("task_ang_vel", 1.5)];

/// The hand-crafted IMF weight on flat ground (the paper's Results; `tests/env.rs` checks the
/// shipped configs' effective weights against the paper).
pub const IMF_WEIGHT_HAND_CRAFTED_FLAT: f64 = 0.15;

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            weights: Self::base_weights(false),
            scale_by_dt: true,
            tracking_sigma: 0.25,
            task_tracking_sigma: None,
            base_height_target: 0.33,
            air_time_threshold: 0.5,
            air_time_min_command: 0.1,
            soft_dof_pos_limit: 0.9,
            stand_still_below: 0.1,
            imf_feet: ImfFeet::All,
            imf_epsilon: imf::DEFAULT_EPSILON,
            imf_armature: ImfArmature::Model,
            imf_metrics: false,
        }
    }
}

impl RewardConfig {
    /// The weights a structure starts from before a config's `[rewards.weights]`: the AMP task
    /// reward's (eq. 15) for an AMP experiment, whose style reward the learner adds; Table I's
    /// for a hand-crafted one. Neither holds the IMF term.
    pub fn base_weights(amp: bool) -> BTreeMap<String, f64> {
        let table: &[(&str, f64)] = if amp { &AMP_TASK_WEIGHTS } else { &HAND_CRAFTED_WEIGHTS };
        table.iter().map(|(k, v)| (k.to_string(), *v)).collect()
    }

    fn validate(&self) -> Result<(), ConfigError> {
        for (name, w) in &self.weights {
            if !crate::rewards::TERMS.iter().any(|t| t.0 == name) {
                let known: Vec<&str> = crate::rewards::TERMS.iter().map(|t| t.0).collect();
                return Err(invalid(format!(
                    "rewards.weights.{name}: no such reward term (known: {})",
                    known.join(", ")
                )));
            }
            if !w.is_finite() {
                return Err(invalid(format!("rewards.weights.{name} = {w} is not finite")));
            }
        }
        imf::check_epsilon(self.imf_epsilon).map_err(|e| invalid(format!("rewards.imf_epsilon: {e}")))?;
        if let Some(s) = self.task_tracking_sigma {
            positive("rewards.task_tracking_sigma", s)?;
        }
        positive("rewards.tracking_sigma", self.tracking_sigma)
    }
}

/// When an episode ends early.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerminationConfig {
    /// End the episode when the base tilts beyond this angle from upright, rad.
    pub max_tilt: f64,
    /// End the episode when a termination body touches the ground.
    pub on_contact: bool,
}

impl Default for TerminationConfig {
    fn default() -> Self {
        Self { max_tilt: 1.0, on_contact: true }
    }
}
