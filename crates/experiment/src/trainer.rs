//! The trainer of an experiment's config on the locomotion environment — what `imfloco train`,
//! the study's jobs and `imfloco.train` build — and a checkpoint's policy with the experiment
//! config it was trained with.

use crate::config::ExperimentConfig;
use crate::env::{Experts, TaskEnv};
use crate::{Error, Result};
use learn::env::ExpertSource;
use learn::ppo::ActorCritic;
use std::path::Path;
use task::LocomotionEnv;

/// The learner's trainer on the locomotion environment.
pub type Trainer = learn::runner::Trainer<TaskEnv>;

/// A trainer on the config's own environment (and, with AMP, its reference motions).
pub fn new(cfg: ExperimentConfig) -> Result<Trainer> {
    cfg.validate()?;
    let env = LocomotionEnv::new(cfg.task.clone())?;
    let experts = if cfg.amp.enabled {
        Some(Box::new(Experts::load(&cfg.amp.motions, &env)?) as Box<dyn ExpertSource>)
    } else {
        None
    };
    Ok(learn::runner::Trainer::with_env(cfg.learn(), cfg.to_toml(), TaskEnv(env), experts)?)
}

/// A trainer for `cfg` continuing from a checkpoint: the worlds start fresh episodes.
pub fn resume(cfg: ExperimentConfig, path: &Path) -> Result<Trainer> {
    let mut t = new(cfg)?;
    t.load_checkpoint(path)?;
    Ok(t)
}

/// The policy of a checkpoint or weights-only policy file and the experiment config it was
/// trained with.
pub fn load_policy(path: &Path) -> Result<(ActorCritic, ExperimentConfig)> {
    // `IMFLOCO_GEMM` asking for a backend that cannot be had: refused before any policy runs.
    learn::blas::check()?;
    let (policy, text) = learn::runner::load_policy(path)?;
    let cfg = ExperimentConfig::from_toml(&text)
        .map_err(|e| Error::Config(format!("its config: {e}")).in_file(path))?;
    Ok((policy, cfg))
}
