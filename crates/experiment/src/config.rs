//! One experiment's configuration: the task's sections (the environment's, `task::TaskConfig`)
//! and the learner's `[ppo]`, `[amp]` and `[train]` (`learn::runner::LearnConfig`), read from
//! one TOML file.

use crate::{Error, Result};
use learn::amp::AmpConfig;
use learn::ppo::PpoConfig;
use learn::runner::{LearnConfig, TrainConfig};
use std::path::Path;
use task::TaskConfig;

/// One experiment: the task sections plus `[ppo]`, `[amp]` and `[train]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExperimentConfig {
    pub task: TaskConfig,
    pub ppo: PpoConfig,
    pub amp: AmpConfig,
    pub train: TrainConfig,
}

impl ExperimentConfig {
    /// Parses TOML: `[ppo]`, `[amp]`, `[train]` the learner's, every other section the task's.
    pub fn from_toml(text: &str) -> Result<Self> {
        let parse = |e: toml::de::Error| Error::Config(e.to_string());
        let mut table: toml::Table = text.parse().map_err(parse)?;
        let LearnConfig { ppo, amp, train } = LearnConfig::take_from(&mut table)?;
        let task = TaskConfig::from_table(table, amp.enabled)?;
        let cfg = Self { task, ppo, amp, train };
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|cause| Error::Config(format!("cannot read: {cause}")).in_file(path))?;
        Self::from_toml(&text).map_err(|e| e.in_file(path))
    }

    pub fn validate(&self) -> Result<()> {
        self.task.validate()?;
        Ok(self.learn().validate(self.task.env.num_worlds)?)
    }

    /// The learner's sections.
    pub fn learn(&self) -> LearnConfig {
        LearnConfig { ppo: self.ppo.clone(), amp: self.amp.clone(), train: self.train.clone() }
    }

    /// The full effective configuration as TOML.
    pub fn to_toml(&self) -> String {
        let mut table: toml::Table =
            toml::from_str(&self.task.to_toml()).expect("the task config round-trips");
        self.learn().put_into(&mut table);
        toml::to_string_pretty(&table).expect("serialisable")
    }
}
