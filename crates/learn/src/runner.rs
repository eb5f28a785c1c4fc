//! The training loop (rsl_rl's `OnPolicyRunner`, with AMP): rollouts of `steps_per_env`
//! steps in every world, the style reward of the discriminator added to the environment's
//! reward (eq. 16), a PPO update with a discriminator step after every minibatch, and
//! checkpoints that hold everything needed to resume.

use crate::amp::{AmpConfig, DiscStats, Discriminator, ReplayBuffer};
use crate::blas::BackendError;
use crate::env::{ExpertSource, TrainEnv};
use crate::nn::{Tensor, write_tensors};
use crate::ppo::{Ppo, PpoConfig, UpdateStats};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::time::Instant;

/// How long to train and how often to save.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// PPO iterations (each: `steps_per_env` control steps in every world).
    pub iterations: usize,
    /// Save a checkpoint every this many iterations (and at the end).
    pub save_interval: usize,
    /// Seed of the learner (sampling, minibatches); the worlds use `env.seed`.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self { iterations: 1500, save_interval: 50, seed: 1 }
    }
}

/// The learner's sections of an experiment's config: `[ppo]`, `[amp]` and `[train]` (the
/// task's sections are the environment's, `experiment::config::ExperimentConfig`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LearnConfig {
    pub ppo: PpoConfig,
    pub amp: AmpConfig,
    pub train: TrainConfig,
}

impl LearnConfig {
    /// Takes `[ppo]`, `[amp]` and `[train]` out of a parsed config (absent: the defaults),
    /// leaving the other sections; each error names its section.
    pub fn take_from(table: &mut toml::Table) -> Result<Self, crate::ConfigError> {
        let mut take =
            |key: &str| table.remove(key).unwrap_or_else(|| toml::Value::Table(Default::default()));
        let parse = |section: &'static str| {
            move |e: toml::de::Error| crate::ConfigError::Parse(format!("[{section}]: {e}"))
        };
        let ppo: PpoConfig = take("ppo").try_into().map_err(parse("ppo"))?;
        let amp: AmpConfig = take("amp").try_into().map_err(parse("amp"))?;
        let train: TrainConfig = take("train").try_into().map_err(parse("train"))?;
        Ok(Self { ppo, amp, train })
    }

    /// The learner's sections of a whole config's TOML (the others ignored).
    pub fn from_toml(text: &str) -> Result<Self, crate::ConfigError> {
        let mut table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| crate::ConfigError::Parse(e.to_string()))?;
        Self::take_from(&mut table)
    }

    /// Adds `[ppo]`, `[amp]` and `[train]` to a config's table.
    pub fn put_into(&self, table: &mut toml::Table) {
        for (key, value) in [
            ("ppo", toml::Value::try_from(&self.ppo)),
            ("amp", toml::Value::try_from(&self.amp)),
            ("train", toml::Value::try_from(&self.train)),
        ] {
            table.insert(key.into(), value.expect("serialisable"));
        }
    }

    /// Each section's own rules, and `ppo.mini_batches` against the samples of an iteration
    /// of `num_worlds` worlds.
    pub fn validate(&self, num_worlds: usize) -> Result<(), crate::ConfigError> {
        self.ppo.validate()?;
        if self.train.save_interval == 0 {
            return Err(crate::ConfigError::Invalid("train.save_interval must be >= 1".into()));
        }
        if self.amp.enabled && self.amp.motions.is_empty() {
            return Err(crate::ConfigError::Invalid(
                "amp.motions: AMP needs at least one reference motion".into(),
            ));
        }
        crate::nn::check_hidden("amp.disc_hidden", &self.amp.disc_hidden)?;
        self.amp.validate(self.ppo.learning_epochs)?;
        if self.train.iterations == 0 {
            return Err(crate::ConfigError::Invalid("train.iterations must be >= 1".into()));
        }
        let samples = num_worlds * self.ppo.steps_per_env;
        if self.ppo.mini_batches > samples {
            return Err(crate::ConfigError::Invalid(format!(
                "ppo.mini_batches = {} exceeds the {samples} samples of an iteration (env.num_worlds {num_worlds} × ppo.steps_per_env {})",
                self.ppo.mini_batches, self.ppo.steps_per_env
            )));
        }
        Ok(())
    }
}

/// What one iteration did; one line of the training log.
#[derive(Debug, Clone, Default, Serialize)]
pub struct IterationLog {
    pub iteration: usize,
    pub env_steps: u64,
    pub wall_s: f64,
    /// Control steps per wall second in this iteration.
    pub steps_per_s: f64,
    /// Seconds of this iteration in the simulation, the policy's inference, and the update.
    pub time_sim_s: f64,
    pub time_inference_s: f64,
    pub time_update_s: f64,
    /// Mean reward per step (environment plus style reward).
    pub mean_reward: f64,
    pub mean_style_reward: f64,
    /// Episodes that ended, their mean length (steps) and the mean episode sum of each term.
    pub episodes: usize,
    pub mean_episode_length: f64,
    pub episode_terms: BTreeMap<String, f64>,
    /// Mean weighted value of each reward term per step, over every world and step.
    pub step_terms: BTreeMap<String, f64>,
    pub ppo: UpdateStats,
    pub disc: Option<DiscStats>,
    /// Mean ξ over feet and steps (NaN without the IMF term), running CoT, blow-ups so far.
    pub mean_xi: f64,
    pub cost_of_transport: f64,
    pub mean_speed: f64,
    pub blowups: u64,
    /// Rough ground: the worlds' mean curriculum level and the share on the top level.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub terrain_level: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub top_level_share: Option<f64>,
}

/// What a rollout sums for the log: seconds in the simulation and the inference, rewards,
/// finished episodes, each term's per-step and per-episode sums, ξ.
struct RolloutSums {
    t_sim: f64,
    t_inf: f64,
    reward: f64,
    style: f64,
    episodes: usize,
    length: usize,
    term_sums: Vec<f64>,
    step_terms: Vec<f64>,
    xi: (f64, usize),
}

impl RolloutSums {
    fn new(terms: usize) -> Self {
        Self {
            t_sim: 0.0,
            t_inf: 0.0,
            reward: 0.0,
            style: 0.0,
            episodes: 0,
            length: 0,
            term_sums: vec![0.0; terms],
            step_terms: vec![0.0; terms],
            xi: (0.0, 0),
        }
    }

    /// Every world's per-term values, finished episodes and ξ after a step.
    fn add_extras(&mut self, env: &impl TrainEnv) {
        for w in (0..env.num_envs()).map(|i| env.world_extras(i)) {
            self.step_terms.iter_mut().zip(w.per_term).for_each(|(a, b)| *a += b);
            if let Some((sums, len)) = w.finished {
                self.episodes += 1;
                self.length += len;
                self.term_sums.iter_mut().zip(sums).for_each(|(a, b)| *a += b);
            }
            for x in w.xi.iter().filter(|x| x.is_finite()) {
                self.xi.0 += x;
                self.xi.1 += 1;
            }
        }
    }
}

/// Policy, optimiser, discriminator and environment. The environment is read only through
/// [`TrainEnv`], the reference motion through [`ExpertSource`]; `experiment::trainer` builds
/// the trainer of a config on the locomotion environment.
pub struct Trainer<E> {
    pub cfg: LearnConfig,
    /// The whole experiment's config as TOML, written into every checkpoint (the caller's:
    /// the learner reads only its own sections back).
    pub config_toml: String,
    pub env: E,
    pub ppo: Ppo,
    pub disc: Option<(Discriminator, ReplayBuffer, Box<dyn ExpertSource>)>,
    pub rng: ChaCha8Rng,
    pub iteration: usize,
    pub env_steps: u64,
    start: Instant,
    elapsed_before: f64,
}

impl<E: TrainEnv> Trainer<E> {
    /// A trainer for `cfg` on `env`; `experts` is AMP's reference motion (needed where
    /// `cfg.amp.enabled`); `config_toml` the experiment's config for the checkpoints.
    pub fn with_env(
        cfg: LearnConfig,
        config_toml: String,
        env: E,
        experts: Option<Box<dyn ExpertSource>>,
    ) -> Result<Self, TrainerError> {
        cfg.validate(env.num_envs())?;
        // `IMFLOCO_GEMM` asking for a backend that cannot be had: refused here, where every
        // training (command line, study, Python) starts, not only in the command line.
        crate::blas::check()?;
        let precision = |section: &str, e: BackendError| BackendError::Precision(format!("{section}.{e}"));
        crate::blas::precision_available(cfg.ppo.precision).map_err(|e| precision("ppo", e))?;
        if cfg.amp.enabled {
            crate::blas::precision_available(cfg.amp.precision).map_err(|e| precision("amp", e))?;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.train.seed);
        let ppo = Ppo::with_critic_obs(
            cfg.ppo.clone(),
            env.num_obs(),
            env.num_critic_obs(),
            env.num_actions(),
            &mut rng,
        );
        let disc = match (cfg.amp.enabled, experts) {
            (false, _) => None,
            (true, None) => {
                return Err(TrainerError::Config(crate::ConfigError::Invalid(
                    "amp.enabled: AMP needs a source of reference transitions".into(),
                )));
            }
            (true, Some(experts)) => {
                let d = Discriminator::with_kept(
                    cfg.amp.clone(),
                    env.amp_dim(),
                    disc_entries(&cfg.amp, &env),
                    &mut rng,
                );
                let replay = ReplayBuffer::new(2 * env.amp_dim(), cfg.amp.replay_capacity);
                Some((d, replay, experts))
            }
        };
        Ok(Self {
            cfg,
            config_toml,
            env,
            ppo,
            disc,
            rng,
            iteration: 0,
            env_steps: 0,
            start: Instant::now(),
            elapsed_before: 0.0,
        })
    }

    /// One iteration: a rollout and an update (rsl_rl's `OnPolicyRunner.learn` loop body).
    pub fn iteration(&mut self) -> IterationLog {
        let t0 = Instant::now();
        let sums = self.rollout();
        let tu = Instant::now();
        let last = self.env.observations().to_vec();
        self.ppo.compute_returns(&last, self.env.critic_observations());
        let (stats, disc_stats) = self.update();
        let t_update = tu.elapsed().as_secs_f64();
        let steps = (self.env.num_envs() * self.cfg.ppo.steps_per_env) as u64;
        self.env_steps += steps;
        self.iteration += 1;
        self.log(sums, steps, (t0.elapsed().as_secs_f64(), t_update), stats, disc_stats)
    }

    /// `steps_per_env` steps of every world: actions, the environment's rewards, the style
    /// reward where AMP is on, and what the log sums.
    fn rollout(&mut self) -> RolloutSums {
        let envs = self.env.num_envs();
        let mut sums = RolloutSums::new(self.env.reward_names().len());
        for _ in 0..self.cfg.ppo.steps_per_env {
            let ti = Instant::now();
            let obs = self.env.observations().to_vec();
            let actions = self.ppo.act(&obs, self.env.critic_observations(), envs, &mut self.rng);
            let before = self.disc.as_ref().map(|_| self.env.amp_states_now());
            sums.t_inf += ti.elapsed().as_secs_f64();
            let ts = Instant::now();
            let step = self.env.step(&actions);
            let (mut rewards, dones, timeouts) =
                (step.rewards.to_vec(), step.dones.to_vec(), step.timeouts.to_vec());
            sums.t_sim += ts.elapsed().as_secs_f64();
            let ti = Instant::now();
            if let Some(before) = before {
                self.add_style_reward(&before, &mut rewards, &mut sums.style);
            }
            sums.t_inf += ti.elapsed().as_secs_f64();
            sums.reward += rewards.iter().map(|r| f64::from(*r)).sum::<f64>();
            self.ppo.record(&rewards, &dones, &timeouts);
            sums.add_extras(&self.env);
        }
        sums
    }

    /// Eq. 16 (or AMP_for_hardware's lerp, `AmpConfig::task_reward_lerp`): each world's
    /// environment reward scaled and its style reward for the transition `before` → now
    /// added (and summed into `style_sum`); the transitions go to the replay buffer.
    fn add_style_reward(&mut self, before: &[f32], rewards: &mut [f32], style_sum: &mut f64) {
        let Some((d, replay, _)) = self.disc.as_mut() else { return };
        let (envs, dim) = (self.env.num_envs(), self.env.amp_dim());
        let dt = self.env.control_dt();
        let style_scale = self.cfg.amp.style_factor(self.env.rewards_scaled_by_dt(), dt);
        let env_scale = self.cfg.amp.env_factor() as f32;
        let after = self.env.amp_states();
        // A blown-up world's step is no transition: no style reward, not replayed.
        let valid = self.env.amp_transition_valid();
        let pairs: Vec<f32> = (0..envs)
            .flat_map(|e| {
                before[e * dim..(e + 1) * dim].iter().chain(&after[e * dim..(e + 1) * dim]).copied()
            })
            .collect();
        let style = d.style_reward(&pairs);
        for ((r, s), ok) in rewards.iter_mut().zip(&style).zip(&valid) {
            *r *= env_scale;
            if *ok {
                let s = f64::from(*s) * style_scale;
                *r += s as f32;
                *style_sum += s;
            }
        }
        for (pair, ok) in pairs.chunks_exact(2 * dim).zip(&valid) {
            if *ok {
                replay.insert(pair);
            }
        }
    }

    /// PPO's update, with the discriminator's steps after the minibatches `[amp]` says.
    fn update(&mut self) -> (UpdateStats, Option<DiscStats>) {
        let dt = self.env.control_dt();
        let mut disc_stats: Option<DiscStats> = None;
        let minibatch = self.env.num_envs() * self.cfg.ppo.steps_per_env / self.cfg.ppo.mini_batches;
        let batch = self.cfg.amp.disc_batch_size.unwrap_or(minibatch);
        let (amp_cfg, mini_batches) = (&self.cfg.amp, self.cfg.ppo.mini_batches);
        let mut count = 0.0;
        let disc = &mut self.disc;
        let stats = self.ppo.update(&mut self.rng, |k, rng| {
            if let Some((d, replay, lib)) = disc.as_mut()
                && amp_cfg.steps_after(k, mini_batches)
            {
                let mut expert = Vec::new();
                lib.sample_pairs(batch, dt, rng, &mut expert);
                let mut policy = Vec::new();
                replay.sample(batch, rng, &mut policy);
                let s = d.update(&expert, &policy);
                let acc = disc_stats.get_or_insert_with(Default::default);
                acc.loss += s.loss;
                acc.grad_penalty += s.grad_penalty;
                acc.d_expert += s.d_expert;
                acc.d_policy += s.d_policy;
                count += 1.0;
            }
        });
        if let Some(s) = disc_stats.as_mut() {
            for v in [&mut s.loss, &mut s.grad_penalty, &mut s.d_expert, &mut s.d_policy] {
                *v /= count;
            }
        }
        (stats, disc_stats)
    }

    /// The iteration's line of the log.
    fn log(
        &mut self,
        sums: RolloutSums,
        steps: u64,
        (wall, t_update): (f64, f64),
        stats: UpdateStats,
        disc: Option<DiscStats>,
    ) -> IterationLog {
        let energy = self.env.take_energy();
        let names = self.env.reward_names();
        let episodes = sums.episodes;
        let per_episode = |s: f64| if episodes > 0 { s / episodes as f64 } else { f64::NAN };
        IterationLog {
            iteration: self.iteration,
            env_steps: self.env_steps,
            wall_s: self.elapsed_before + self.start.elapsed().as_secs_f64(),
            steps_per_s: steps as f64 / wall,
            time_sim_s: sums.t_sim,
            time_inference_s: sums.t_inf,
            time_update_s: t_update,
            mean_reward: sums.reward / steps as f64,
            mean_style_reward: sums.style / steps as f64,
            episodes,
            mean_episode_length: per_episode(sums.length as f64),
            episode_terms: names
                .iter()
                .zip(&sums.term_sums)
                .map(|(n, s)| (n.to_string(), per_episode(*s)))
                .collect(),
            step_terms: names
                .iter()
                .zip(&sums.step_terms)
                .map(|(n, s)| (n.to_string(), s / steps as f64))
                .collect(),
            ppo: stats,
            disc,
            mean_xi: if sums.xi.1 > 0 { sums.xi.0 / sums.xi.1 as f64 } else { f64::NAN },
            cost_of_transport: energy.cost_of_transport,
            mean_speed: energy.mean_speed,
            blowups: self.env.blowups(),
            terrain_level: self.env.terrain_levels().map(|l| l.0),
            top_level_share: self.env.terrain_levels().map(|l| l.1),
        }
    }

    /// Everything needed to resume: networks, normalisers, optimiser moments, learning
    /// rate, counters and the learner's random stream. Written atomically.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), CheckpointError> {
        let mut tensors: Vec<Tensor> = self.ppo.policy.named_tensors("policy.");
        tensors.extend(self.ppo.adam.named_tensors("adam."));
        let mut meta = HashMap::new();
        if let Some((d, _, _)) = &self.disc {
            tensors.extend(d.named_tensors("disc."));
            tensors.extend(d.adam.named_tensors("disc_adam."));
            meta.insert("disc_adam_t".into(), d.adam.t.to_string());
        }
        meta.insert("format".into(), "imfloco checkpoint 1".into());
        meta.insert("iteration".into(), self.iteration.to_string());
        meta.insert("env_steps".into(), self.env_steps.to_string());
        meta.insert("wall_s".into(), (self.elapsed_before + self.start.elapsed().as_secs_f64()).to_string());
        meta.insert("learning_rate".into(), self.ppo.learning_rate.to_string());
        meta.insert("adam_t".into(), self.ppo.adam.t.to_string());
        meta.insert("rng".into(), rng_state(&self.rng));
        meta.insert("config".into(), self.config_toml.clone());
        let levels = self.env.curriculum_levels();
        if !levels.is_empty() {
            let levels: Vec<String> = levels.iter().map(usize::to_string).collect();
            meta.insert(CURRICULUM_KEY.into(), levels.join(","));
        }
        write_file(&tensors, meta, path)
    }

    /// Loads a checkpoint's networks, normalisers, optimiser state, counters and random
    /// stream into this trainer (whose config must have the checkpoint's sizes).
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<(), CheckpointError> {
        let t = self;
        let file = TensorFile::open(path)?;
        file.warn_if_partial();
        let st = file.tensors()?;
        let tensor =
            |e: crate::nn::TensorError| CheckpointError::Tensor { path: path.to_path_buf(), cause: e };
        t.ppo.policy.load_tensors("policy.", &st).map_err(tensor)?;
        let sizes = t.ppo.policy.param_sizes();
        t.ppo.adam.load_tensors("adam.", &st, &sizes, file.parse("adam_t")?).map_err(tensor)?;
        t.ppo.learning_rate = file.parse("learning_rate")?;
        t.ppo.adam.lr = t.ppo.learning_rate;
        if let Some((d, _, _)) = t.disc.as_mut() {
            d.load_tensors("disc.", &st).map_err(tensor)?;
            let sizes = d.param_sizes();
            d.adam.load_tensors("disc_adam.", &st, &sizes, file.parse("disc_adam_t")?).map_err(tensor)?;
        }
        t.iteration = file.parse("iteration")?;
        t.env_steps = file.parse("env_steps")?;
        t.elapsed_before = file.parse("wall_s").unwrap_or(0.0);
        t.rng = rng_from_state(file.get("rng")?).ok_or_else(|| {
            file.format(
                "metadata 'rng': not a generator state (64 hex digits of seed, stream, position)".into(),
            )
        })?;
        // Checkpoints written before the curriculum was kept have none: their worlds start over.
        if let Some(levels) = file.meta.get(CURRICULUM_KEY) {
            let levels: Option<Vec<usize>> = levels.split(',').map(|l| l.parse().ok()).collect();
            let fits = levels.is_some_and(|l| t.env.restore_curriculum_levels(&l));
            if !fits {
                return Err(file.format(format!(
                    "metadata '{CURRICULUM_KEY}': not one terrain level per world of this environment ({} worlds)",
                    t.env.num_envs()
                )));
            }
        }
        Ok(())
    }
}

/// The entries of the discriminator state (`motion::write_amp_state`: θ, θ̇, feet, v_b, ω_b,
/// z_b) that D sees: all, or all but the passive joints' θ and θ̇ (`amp.exclude_passive_joints`).
fn disc_entries(amp: &AmpConfig, env: &impl TrainEnv) -> Vec<usize> {
    let (dim, joints) = (env.amp_dim(), env.num_joints());
    let passive = if amp.exclude_passive_joints { env.passive_joints() } else { Vec::new() };
    (0..dim).filter(|&i| !(i < 2 * joints && passive.contains(&(i % joints)))).collect()
}

/// The checkpoint's metadata entry of each world's terrain-curriculum level, comma-separated.
const CURRICULUM_KEY: &str = "curriculum_levels";

fn rng_state(rng: &ChaCha8Rng) -> String {
    let seed: String = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
    format!("{seed} {} {}", rng.get_stream(), rng.get_word_pos())
}

/// The generator [`rng_state`] wrote: None where `s` is not its 64 hex digits of seed, the
/// stream and the word position.
fn rng_from_state(s: &str) -> Option<ChaCha8Rng> {
    let parts: Vec<&str> = s.split_whitespace().collect();
    let [seed, stream, pos] = parts.as_slice() else { return None };
    if seed.len() != 64 {
        return None;
    }
    let mut bytes = [0u8; 32];
    for (k, b) in bytes.iter_mut().enumerate() {
        *b = u8::from_str_radix(seed.get(2 * k..2 * k + 2)?, 16).ok()?;
    }
    let mut rng = ChaCha8Rng::from_seed(bytes);
    rng.set_stream(stream.parse().ok()?);
    rng.set_word_pos(pos.parse().ok()?);
    Some(rng)
}

/// What keeps a trainer from being built: its config, or the GEMM backend it asks for.
#[derive(Debug, thiserror::Error)]
pub enum TrainerError {
    #[error(transparent)]
    Config(#[from] crate::ConfigError),
    #[error(transparent)]
    Backend(#[from] BackendError),
}

/// What is wrong with a checkpoint or policy file; each names the file (messages as
/// `imfloco` prints them).
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{}: {cause}", path.display())]
    Io { path: std::path::PathBuf, cause: std::io::Error },
    /// Not a safetensors file, or a header entry that does not parse.
    #[error("{}: {msg}", path.display())]
    Format { path: std::path::PathBuf, msg: String },
    #[error("{}: metadata '{key}' is missing", path.display())]
    MissingKey { path: std::path::PathBuf, key: String },
    /// The content or header checksum does not match: damaged, or its config edited.
    #[error("{}: {cause}", path.display())]
    Checksum { path: std::path::PathBuf, cause: crate::nn::ChecksumError },
    /// A tensor missing, of the wrong shape or dtype, or not finite.
    #[error("{}: {cause}", path.display())]
    Tensor { path: std::path::PathBuf, cause: crate::nn::TensorError },
    /// The config it was written with does not parse or validate.
    #[error("{}: its config: {msg}", path.display())]
    Config { path: std::path::PathBuf, msg: String },
    /// Not written: a non-finite tensor (a diverged training) or the file system refused.
    #[error("{}: {msg}", path.display())]
    Write { path: std::path::PathBuf, msg: String },
}

/// A checkpoint or policy file, read and its integrity checked: the one place files of
/// tensors are opened (resume, evaluation, export, the last sound checkpoint).
pub struct TensorFile {
    path: std::path::PathBuf,
    bytes: Vec<u8>,
    /// The header's metadata (config, counters, checksums).
    pub meta: HashMap<String, String>,
    /// How much of the file its checksums cover.
    pub integrity: crate::nn::Integrity,
}

impl TensorFile {
    /// Reads `path` and checks its checksums (damage is an error; how much they cover is
    /// `integrity`).
    pub fn open(path: &Path) -> Result<Self, CheckpointError> {
        let path_buf = path.to_path_buf();
        let bytes =
            std::fs::read(path).map_err(|cause| CheckpointError::Io { path: path_buf.clone(), cause })?;
        let format = |e: safetensors::SafeTensorError| CheckpointError::Format {
            path: path_buf.clone(),
            msg: e.to_string(),
        };
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(format)?;
        let meta = header.metadata().clone().unwrap_or_default();
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(format)?;
        let integrity = crate::nn::verify_checksum(&st, &meta)
            .map_err(|cause| CheckpointError::Checksum { path: path_buf.clone(), cause })?;
        Ok(Self { path: path_buf, bytes, meta, integrity })
    }

    /// Says so on stderr where the checksums do not cover the header that is about to be
    /// acted on (its config, its counters).
    pub fn warn_if_partial(&self) {
        if let Some(w) = self.integrity.warning(&self.path) {
            eprintln!("{w}");
        }
    }

    /// The file's tensors.
    pub fn tensors(&self) -> Result<safetensors::SafeTensors<'_>, CheckpointError> {
        safetensors::SafeTensors::deserialize(&self.bytes).map_err(|e| self.format(e.to_string()))
    }

    /// A metadata entry; missing, an error naming it and the file.
    pub fn get(&self, key: &str) -> Result<&str, CheckpointError> {
        self.meta
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| CheckpointError::MissingKey { path: self.path.clone(), key: key.into() })
    }

    /// A metadata entry parsed as a number (a counter, the learning rate).
    pub fn parse<T: std::str::FromStr>(&self, key: &str) -> Result<T, CheckpointError> {
        self.get(key)?.parse().map_err(|_| self.format(format!("bad {key}")))
    }

    fn format(&self, msg: String) -> CheckpointError {
        CheckpointError::Format { path: self.path.clone(), msg }
    }
}

/// Whether a checkpoint file is sound: it parses, its content matches its checksum, and every
/// tensor is finite. The error names the path and what is wrong.
pub fn check_checkpoint(path: &Path) -> Result<(), CheckpointError> {
    let file = TensorFile::open(path)?;
    file.warn_if_partial();
    let st = file.tensors()?;
    let tensor = |e: crate::nn::TensorError| CheckpointError::Tensor { path: path.to_path_buf(), cause: e };
    for name in st.names() {
        let t = st.tensor(name).map_err(|e| file.format(e.to_string()))?;
        let n: usize = t.shape().iter().product();
        match t.dtype() {
            safetensors::Dtype::F32 => crate::nn::read_tensor(&st, name, t.shape(), &mut vec![0.0f32; n]),
            safetensors::Dtype::F64 => crate::nn::read_tensor(&st, name, t.shape(), &mut vec![0.0f64; n]),
            other => return Err(file.format(format!("tensor '{name}' has dtype {other:?}"))),
        }
        .map_err(tensor)?;
    }
    Ok(())
}

/// The policy of a checkpoint and the configuration it was trained with, as TOML (the
/// learner reads its `[ppo]`; `experiment::trainer::load_policy` parses the whole).
pub fn load_policy(path: &Path) -> Result<(crate::ppo::ActorCritic, String), CheckpointError> {
    policy_of(&TensorFile::open(path)?)
}

/// The policy and config TOML of an opened checkpoint or policy file.
fn policy_of(file: &TensorFile) -> Result<(crate::ppo::ActorCritic, String), CheckpointError> {
    let path = file.path.as_path();
    file.warn_if_partial();
    let config =
        file.meta.get("config").ok_or_else(|| file.format("not an imfloco checkpoint (no config)".into()))?;
    let cfg = LearnConfig::from_toml(config)
        .map_err(|e| CheckpointError::Config { path: path.to_path_buf(), msg: e.to_string() })?;
    let st = file.tensors()?;
    let tensor = |e: crate::nn::TensorError| CheckpointError::Tensor { path: path.to_path_buf(), cause: e };
    let dim = |name: &str| {
        st.tensor(name)
            .map(|t| t.shape()[0])
            .map_err(|_| tensor(crate::nn::TensorError::Missing(name.into())))
    };
    let (num_obs, num_actions) = (dim("policy.obs_normalizer.mean")?, dim("policy.log_std")?);
    let num_critic_obs = dim(&format!("policy.{}mean", crate::ppo::CRITIC_NORMALIZER)).ok();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut policy = crate::ppo::ActorCritic::new(&cfg.ppo, num_obs, num_critic_obs, num_actions, &mut rng);
    if let Err(e) = crate::blas::precision_available(cfg.ppo.precision) {
        // A bf16-trained policy on a machine without oneMKL's bf16 GEMM: its actor runs in f32.
        eprintln!("{}: ppo.{e}; the policy runs with f32 products here", path.display());
        policy.actor.precision = crate::blas::Precision::F32;
        policy.critic.precision = crate::blas::Precision::F32;
    }
    if file.meta.get("format").map(String::as_str) == Some(POLICY_FORMAT) {
        policy.load_actor_tensors("policy.", &st).map_err(tensor)?;
    } else {
        policy.load_tensors("policy.", &st).map_err(tensor)?;
    }
    Ok((policy, config.clone()))
}

/// The `format` of a weights-only policy file (`save_policy`).
pub const POLICY_FORMAT: &str = "imfloco policy 1";

/// Writes the deployable part of a checkpoint — actor, log σ, observation normaliser, the
/// training config and the checkpoint's counters (`iteration`, `env_steps`, `wall_s`) — as a
/// safetensors file (atomically), without critic, discriminator or optimiser state.
/// `load_policy` reads it like a checkpoint; `Trainer::resume` does not.
pub fn save_policy(checkpoint: &Path, out: &Path) -> Result<(), CheckpointError> {
    let file = TensorFile::open(checkpoint)?;
    let (policy, config_toml) = policy_of(&file)?;
    let old = &file.meta;
    let meta: HashMap<String, String> = ["iteration", "env_steps", "wall_s"]
        .iter()
        .filter_map(|k| Some((k.to_string(), old.get(*k)?.clone())))
        .collect();
    write_policy(&policy, &config_toml, meta, out)
}

/// Writes `policy`'s deployable part (actor, log σ, observation normaliser) with the config
/// it was trained with (TOML) and the `counters` (`iteration`, `env_steps`, `wall_s`, where
/// known) as a weights-only policy file (`POLICY_FORMAT`), atomically.
pub fn write_policy(
    policy: &crate::ppo::ActorCritic,
    config_toml: &str,
    mut counters: HashMap<String, String>,
    out: &Path,
) -> Result<(), CheckpointError> {
    counters.insert("format".into(), POLICY_FORMAT.into());
    counters.insert("config".into(), config_toml.to_string());
    write_file(&policy.actor_tensors("policy."), counters, out)
}

/// Writes tensors and metadata (with their checksums) to `path` atomically; a non-finite
/// tensor or a failed write is an error naming the file, and nothing is left half written.
fn write_file(tensors: &[Tensor], meta: HashMap<String, String>, path: &Path) -> Result<(), CheckpointError> {
    let write =
        |e: &dyn std::fmt::Display| CheckpointError::Write { path: path.to_path_buf(), msg: e.to_string() };
    let bytes = write_tensors(tensors, Some(meta)).map_err(|e| write(&e))?;
    util::write_atomic(path, bytes).map_err(|e| write(&e))
}

/// A policy of `cfg`'s actor from named tensors — `ActorCritic::actor_tensors`' names without
/// the `policy.` prefix (`actor.0.weight` [out, in], …, `log_std`, `obs_normalizer.mean` /
/// `var` / `count`) — e.g. another learner's actor converted (`imfloco.rsl_rl.save_policy`).
/// Every tensor's shape is checked against `ppo.actor_hidden`; the critic is left untrained.
pub fn policy_from_tensors(
    ppo: &PpoConfig,
    tensors: &[Tensor],
) -> Result<crate::ppo::ActorCritic, crate::nn::TensorError> {
    use crate::nn::TensorError;
    let named: Vec<Tensor> =
        tensors.iter().map(|t| Tensor { name: format!("policy.{}", t.name), ..t.clone() }).collect();
    let bytes = write_tensors(&named, None)?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| TensorError::Format(e.to_string()))?;
    let dim = |name: &str| {
        st.tensor(name).map(|t| t.shape()[0]).map_err(|_| TensorError::Missing(name[7..].to_string()))
    };
    let (num_obs, num_actions) = (dim("policy.obs_normalizer.mean")?, dim("policy.log_std")?);
    let mut policy =
        crate::ppo::ActorCritic::new(ppo, num_obs, None, num_actions, &mut ChaCha8Rng::seed_from_u64(0));
    policy.load_actor_tensors("policy.", &st)?;
    Ok(policy)
}
