//! One experiment's configuration: the task's sections (the environment's, `task::TaskConfig`),
//! the learner's `[ppo]`, `[amp]` and `[train]` (`learn::runner::LearnConfig`) and the
//! evaluation protocol's `[eval]` (`protocol::EvalConfig`), read from one TOML file.

use crate::protocol::EvalConfig;
use crate::{Error, Result};
use learn::amp::AmpConfig;
use learn::ppo::PpoConfig;
use learn::runner::{LearnConfig, TrainConfig};
use std::path::Path;
use task::TaskConfig;

/// One experiment: the task sections plus `[ppo]`, `[amp]`, `[train]` and `[eval]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExperimentConfig {
    pub task: TaskConfig,
    pub ppo: PpoConfig,
    pub amp: AmpConfig,
    pub train: TrainConfig,
    /// How its policies are evaluated (`imfloco eval`, the study's jobs): the paper's protocol
    /// unless the config says otherwise.
    pub eval: EvalConfig,
}

impl ExperimentConfig {
    /// Parses TOML: `[ppo]`, `[amp]`, `[train]` the learner's, `[eval]` the protocol's, every
    /// other section the task's.
    pub fn from_toml(text: &str) -> Result<Self> {
        let parse = |e: toml::de::Error| Error::Config(e.to_string());
        let mut table: toml::Table = text.parse().map_err(parse)?;
        let eval: EvalConfig = match table.remove("eval") {
            Some(v) => v.try_into().map_err(|e: toml::de::Error| Error::Config(format!("[eval]: {e}")))?,
            None => EvalConfig::default(),
        };
        let LearnConfig { ppo, amp, train } = LearnConfig::take_from(&mut table)?;
        let task = TaskConfig::from_table(table, amp.enabled)?;
        let cfg = Self { task, ppo, amp, train, eval };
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
        self.eval.validate()?;
        Ok(self.learn().validate(self.task.env.num_worlds)?)
    }

    /// The learner's sections.
    pub fn learn(&self) -> LearnConfig {
        LearnConfig { ppo: self.ppo.clone(), amp: self.amp.clone(), train: self.train.clone() }
    }

    /// The full effective configuration as TOML; `[eval]` only where it is not the paper's
    /// protocol (`EvalConfig::default`), so a config's text, and its hash in a study's plan,
    /// are the ones written before the protocol was configurable.
    pub fn to_toml(&self) -> String {
        let mut table: toml::Table =
            toml::from_str(&self.task.to_toml()).expect("the task config round-trips");
        self.learn().put_into(&mut table);
        if self.eval != EvalConfig::default() {
            table.insert("eval".into(), toml::Value::try_from(&self.eval).expect("serialisable"));
        }
        toml::to_string_pretty(&table).expect("serialisable")
    }
}

/// A weight or factor as a reader writes it: up to 4 decimals without trailing zeros, or 3
/// significant digits in powers of ten below 10⁻³ (Table I's 1e-5 and 1e-7), a minus sign.
fn number(v: f64) -> String {
    let s = if v != 0.0 && v.abs() < 1e-3 {
        let e = format!("{v:.2e}");
        let (m, exp) = e.split_once('e').unwrap_or((&e, "0"));
        format!("{}e{exp}", m.trim_end_matches('0').trim_end_matches('.'))
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    };
    s.replacen('-', "−", 1)
}

impl ExperimentConfig {
    /// The reward this config applies per control step, in the paper's terms: the environment's
    /// weights against the structure's own (Table I, or eq. 15's task reward under AMP; only the
    /// differences are named), × dt where `rewards.scale_by_dt`, the style reward's factor and
    /// the task mix (`AmpConfig::style_factor`, `env_factor`), and the H and feet of the IMF
    /// term — e.g. `1.4 r_style + 0.3 × (eq. 15 + 0.2 imf); ξ from H with armature 0 kg m², mean over all feet`.
    pub fn reward_formula(&self) -> String {
        let r = &self.task.rewards;
        let dt = self.task.sim.control_dt();
        let env = match r.scale_by_dt {
            true => format!("{} × ({})", number(dt), self.env_terms()),
            false => format!("({})", self.env_terms()),
        };
        let style = number(self.amp.style_factor(r.scale_by_dt, dt));
        let formula = match (self.amp.enabled, self.amp.env_factor()) {
            (false, _) => env,
            (true, 1.0) => format!("{style} r_style + {env}"),
            (true, mix) => format!("{style} r_style + {} × {env}", number(mix)),
        };
        match self.imf_source() {
            Some(imf) => format!("{formula}; {imf}"),
            None => formula,
        }
    }

    /// The environment's weighted terms: the structure's own (Table I, eq. 15) with what this
    /// config removes or changes in brackets, then the terms it adds.
    fn env_terms(&self) -> String {
        let r = &self.task.rewards;
        let amp = self.amp.enabled;
        let weight = |k: &str| r.weights.get(k).copied().unwrap_or(0.0);
        let base = task::config::RewardConfig::base_weights(amp);
        let (removed, changed): (Vec<&String>, Vec<&String>) =
            base.iter().filter(|(k, v)| weight(k) != **v).map(|(k, _)| k).partition(|k| weight(k) == 0.0);
        let mut own = match (amp, r.task_tracking_sigma) {
            (false, _) => "Table I".to_string(),
            (true, None) => "eq. 15".to_string(),
            (true, Some(s)) => format!("eq. 15 with exp(−‖e‖² / {})", number(s)),
        };
        let mut notes: Vec<String> = Vec::new();
        if !removed.is_empty() {
            notes.push(format!(
                "without {}",
                removed.iter().map(|k| k.as_str()).collect::<Vec<_>>().join(", ")
            ));
        }
        notes.extend(changed.iter().map(|k| format!("{k} {}", number(weight(k)))));
        if !notes.is_empty() {
            own += &format!(" ({})", notes.join("; "));
        }
        let added = r.weights.iter().filter(|(k, w)| **w != 0.0 && !base.contains_key(*k));
        std::iter::once(own)
            .chain(added.map(|(k, w)| format!("{} {k}", number(*w))))
            .collect::<Vec<_>>()
            .join(" + ")
    }

    /// Where the IMF term's ξ comes from (its H) and over which feet; None without the term.
    fn imf_source(&self) -> Option<String> {
        let r = &self.task.rewards;
        if r.weights.get("imf").copied().unwrap_or(0.0) == 0.0 {
            return None;
        }
        let h = match r.imf_armature {
            task::config::ImfArmature::Model => "the model's H".to_string(),
            task::config::ImfArmature::Value(a) => format!("H with armature {} kg m²", number(a)),
        };
        let feet = match r.imf_feet {
            task::config::ImfFeet::All => "mean over all feet",
            task::config::ImfFeet::Swing => "mean over the swing feet",
            task::config::ImfFeet::Touchdown => "summed over the feet touching down",
        };
        Some(format!("ξ from {h}, {feet}"))
    }
}
