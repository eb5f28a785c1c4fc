//! A training run's folder: `config.toml`, `log.jsonl` (one row per PPO iteration),
//! `training.png`, and `checkpoints/iter_NNNNNN.safetensors` written atomically every
//! `train.save_interval` iterations; resume from the newest (or newest sound) checkpoint.

use crate::config::ExperimentConfig;
use crate::plot::{Series, panels};
use crate::trainer;
use crate::{Error, Result};
use indicatif::{ProgressBar, ProgressStyle};
use learn::runner::IterationLog;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `steps` environment control steps (worlds × steps per env) as whole PPO iterations of `cfg`,
/// at least one.
pub fn iterations_for_steps(cfg: &ExperimentConfig, steps: u64) -> usize {
    let per_iteration = (cfg.task.env.num_worlds * cfg.ppo.steps_per_env) as u64;
    steps.div_ceil(per_iteration.max(1)).max(1) as usize
}

/// What a caller may change of a config for one run: the CLI's `train` flags, a study job's
/// fields and the Python `train()` arguments all go through [`Overrides::apply`], so they
/// behave the same.
#[derive(Debug, Clone, Copy, Default)]
pub struct Overrides {
    /// train.seed and env.seed.
    pub seed: Option<u64>,
    /// env.num_worlds.
    pub worlds: Option<usize>,
    /// The budget in PPO iterations, or in environment control steps (whole iterations).
    pub iterations: Option<usize>,
    pub steps: Option<u64>,
}

impl Overrides {
    /// `cfg` with the overrides applied, the checkpoint interval capped at the budget (so a
    /// short run still leaves a checkpoint), validated. Messages name the option.
    pub fn apply(&self, mut cfg: ExperimentConfig) -> Result<ExperimentConfig> {
        if self.iterations.is_some() && self.steps.is_some() {
            return Err(Error::Config("give the budget as iterations or as steps, not both".to_string()));
        }
        if self.iterations == Some(0) {
            return Err(Error::Config(
                "iterations = 0 (--iterations 0): train at least one iteration".to_string(),
            ));
        }
        if self.steps == Some(0) {
            return Err(Error::Config("steps = 0 (--steps 0): the budget must be at least one iteration's worth of environment steps".to_string()));
        }
        if self.worlds == Some(0) {
            return Err(Error::Config("worlds = 0 (--worlds 0): at least one world".to_string()));
        }
        if let Some(s) = self.seed {
            cfg.train.seed = s;
            cfg.task.env.seed = s;
        }
        if let Some(n) = self.worlds {
            cfg.task.env.num_worlds = n;
        }
        if let Some(i) = self.iterations {
            cfg.train.iterations = i;
        }
        if let Some(steps) = self.steps {
            cfg.train.iterations = iterations_for_steps(&cfg, steps);
        }
        cfg.train.save_interval = cfg.train.save_interval.min(cfg.train.iterations.max(1));
        cfg.validate()?;
        Ok(cfg)
    }
}

/// The checkpoints in `dir/checkpoints`, oldest first (by iteration number).
pub fn checkpoints(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir.join("checkpoints")) else {
        return Vec::new();
    };
    let mut found: Vec<(usize, PathBuf)> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .filter_map(|p| {
            let n: usize = p.file_stem()?.to_str()?.strip_prefix("iter_")?.parse().ok()?;
            Some((n, p))
        })
        .collect();
    found.sort();
    found.into_iter().map(|(_, p)| p).collect()
}

/// The newest checkpoint in `dir/checkpoints`, by iteration number.
pub fn latest_checkpoint(dir: &Path) -> Option<PathBuf> {
    checkpoints(dir).pop()
}

/// Whether `train` continues a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resume {
    No,
    Yes { allow_config_change: bool, from_last_good: bool },
}

/// The checkpoint to resume from: the newest if it is sound, else (when allowed) the newest
/// sound one; an error names the damaged file and the newest good one.
fn resume_point(out: &Path, newest: PathBuf, from_last_good: bool) -> Result<PathBuf> {
    let Err(e) = learn::runner::check_checkpoint(&newest) else { return Ok(newest) };
    let all = checkpoints(out);
    let good =
        all.iter().rev().filter(|c| **c != newest).find(|c| learn::runner::check_checkpoint(c).is_ok());
    match (good, from_last_good) {
        (Some(g), true) => {
            eprintln!("{e}\nresuming from the newest sound checkpoint, {}", g.display());
            Ok(g.clone())
        }
        (Some(g), false) => Err(Error::Run(format!(
            "{e}\nthe newest sound checkpoint is {}: --resume --resume-from-last-good continues from it",
            g.display()
        ))),
        (None, _) => {
            Err(Error::Run(format!("{e}\nno sound checkpoint in {}", out.join("checkpoints").display())))
        }
    }
}

/// Every leaf of a TOML document as `section.key = value`, sorted.
pub(crate) fn flat_toml(text: &str) -> std::collections::BTreeMap<String, String> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut std::collections::BTreeMap<String, String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                    walk(&key, v, out);
                }
            }
            other => {
                out.insert(prefix.to_string(), other.to_string());
            }
        }
    }
    let mut out = std::collections::BTreeMap::new();
    if let Ok(v) = text.parse::<toml::Value>() {
        walk("", &v, &mut out);
    }
    out
}

/// Keys a resume may change: the budget, which it may extend, and the worlds' thread count,
/// which changes no figure; and every key of `[eval]` (a run's evaluation, not its training:
/// a setting's speeds may be chosen once a policy shows what the robot can reach).
const RESUME_MAY_CHANGE: [&str; 2] = ["train.iterations", EXECUTION_KEYS[0]];
const RESUME_MAY_CHANGE_SECTION: &str = "eval.";

/// Config keys that change no figure: the worlds' thread count (a job sets it to its cores).
pub(crate) const EXECUTION_KEYS: [&str; 1] = ["sim.threads"];

/// The keys whose values differ between two configs, except [`RESUME_MAY_CHANGE`] and `[eval]`'s.
fn config_changes(old: &str, new: &str) -> Vec<String> {
    let (a, b) = (flat_toml(old), flat_toml(new));
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    keys.into_iter()
        .filter(|k| !RESUME_MAY_CHANGE.contains(&k.as_str()) && !k.starts_with(RESUME_MAY_CHANGE_SECTION))
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| {
            let show = |v: Option<&String>| v.cloned().unwrap_or_else(|| "(unset)".into());
            format!("{k}: {} → {}", show(a.get(k)), show(b.get(k)))
        })
        .collect()
}

/// Keeps the log rows up to `iteration` — iterations, and events (`at_iteration`) — since a
/// resumed run continues from its checkpoint and rows written after it would otherwise repeat;
/// atomic.
fn truncate_log(path: &Path, iteration: usize) -> Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(()) };
    let kept: String = text
        .lines()
        .filter(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .and_then(|v| v["iteration"].as_u64().or(v["at_iteration"].as_u64()))
                .is_some_and(|i| i as usize <= iteration)
        })
        .map(|l| format!("{l}\n"))
        .collect();
    Ok(sim::write_atomic(path, kept)?)
}

/// A fresh run may not start over a finished one (its policy or evaluation), nor over a log
/// that reached a checkpoint (its checkpoints gone, e.g. a committed run, whose checkpoints are
/// not committed): that log, config and plot would be overwritten. An attempt that died before
/// its first checkpoint leaves fewer rows than `save_interval`, and those are dropped.
fn refuse_finished(out: &Path, log_path: &Path, save_interval: usize) -> Result<()> {
    for product in ["policy.safetensors", "eval"] {
        if out.join(product).exists() {
            return Err(Error::Run(format!(
                "{}: holds a finished run ({product}); training there would overwrite its log and config: choose another --out",
                out.display()
            )));
        }
    }
    let rows = std::fs::read_to_string(log_path)
        .map(|t| t.lines().filter(|l| l.contains("\"iteration\"")).count())
        .unwrap_or(0);
    if rows >= save_interval {
        return Err(Error::Run(format!(
            "{}: its log.jsonl has {rows} iterations but no checkpoint is left; training there would cut the log: choose another --out",
            log_path.display()
        )));
    }
    Ok(())
}

/// An exclusive lock on a run folder while it lives: `<out>/.lock`, taken with `flock(2)`
/// (std's `File::try_lock`), released when the process ends however it ends. Two processes
/// training one run would cut each other's log back at their resumes and write over each
/// other's checkpoints.
#[derive(Debug)]
pub struct RunLock {
    _file: std::fs::File,
}

/// Locks `out` for training, or says that another process holds it.
pub fn lock_run(out: &Path) -> Result<RunLock> {
    std::fs::create_dir_all(out).map_err(Error::io("create", out))?;
    let path = out.join(".lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(Error::io("open", &path))?;
    match file.try_lock() {
        Ok(()) => Ok(RunLock { _file: file }),
        Err(std::fs::TryLockError::WouldBlock) => Err(Error::Run(format!(
            "{}: another process is training this run (it holds {}); two would cut each other's log and overwrite each other's checkpoints",
            out.display(),
            path.display()
        ))),
        Err(std::fs::TryLockError::Error(e)) => Err(Error::io("lock", &path)(e)),
    }
}

/// Trains into `out`; returns the final checkpoint's path.
pub fn train(cfg: ExperimentConfig, out: &Path, resume: Resume, progress: bool) -> Result<PathBuf> {
    let _lock = lock_run(out)?;
    std::fs::create_dir_all(out.join("checkpoints")).map_err(Error::io("create", out))?;
    let total = cfg.train.iterations;
    let config_path = out.join("config.toml");
    let log_path = out.join("log.jsonl");
    let mut changes = Vec::new();
    let mut trainer = match (resume, latest_checkpoint(out)) {
        (Resume::Yes { allow_config_change, from_last_good }, Some(newest)) => {
            let ckpt = resume_point(out, newest, from_last_good)?;
            if let Ok(old) = std::fs::read_to_string(&config_path) {
                changes = config_changes(&old, &cfg.to_toml());
                if !changes.is_empty() && !allow_config_change {
                    return Err(Error::Run(format!(
                        "{}: the config differs from the run's {}:\n  {}\n(--resume --allow-config-change continues anyway and logs the change)",
                        out.display(),
                        config_path.display(),
                        changes.join("\n  ")
                    )));
                }
            }
            eprintln!("resuming from {}", ckpt.display());
            let t = trainer::resume(cfg.clone(), &ckpt)?;
            truncate_log(&log_path, t.iteration)?;
            t
        }
        (Resume::Yes { .. }, None) => {
            return Err(Error::Run(format!(
                "--resume: no checkpoint in {}",
                out.join("checkpoints").display()
            )));
        }
        (Resume::No, Some(_)) => {
            return Err(Error::Run(format!(
                "{} already holds checkpoints: pass --resume, or choose another --out",
                out.display()
            )));
        }
        (Resume::No, None) => {
            refuse_finished(out, &log_path, cfg.train.save_interval)?;
            // Rows of an attempt that died before its first checkpoint are not this run's.
            truncate_log(&log_path, 0)?;
            trainer::new(cfg.clone())?
        }
    };
    std::fs::write(&config_path, cfg.to_toml()).map_err(Error::io("write", &config_path))?;
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(Error::io("open", &log_path))?;
    if trainer.iteration > 0 && trainer.iteration < total {
        // A resumed run restarts its worlds' episodes: it is not bit-identical to one that ran
        // through, so the log says where it resumed. A finished run called again (a plan's
        // job evaluated anew) trains nothing, and its log stays as it was.
        let event = serde_json::json!({"event": "resume", "at_iteration": trainer.iteration});
        writeln!(log, "{event}").map_err(Error::io("write", &log_path))?;
    }
    if !changes.is_empty() {
        let event = serde_json::json!({"event": "config_change", "at_iteration": trainer.iteration, "changes": changes});
        writeln!(log, "{event}").map_err(Error::io("write", &log_path))?;
    }
    let bar = if progress { ProgressBar::new(total as u64) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} it  {per_sec}  ETA {eta}  {msg}")
            .expect("a valid template"),
    );
    bar.set_position(trainer.iteration as u64);
    let mut last_ckpt = latest_checkpoint(out).unwrap_or_default();
    while trainer.iteration < total {
        let row = trainer.iteration();
        writeln!(log, "{}", serde_json::to_string(&row).map_err(Error::json)?)
            .map_err(Error::io("write", &log_path))?;
        bar.set_message(summary(&row));
        bar.inc(1);
        if trainer.iteration % cfg.train.save_interval == 0 || trainer.iteration == total {
            last_ckpt = out.join("checkpoints").join(format!("iter_{:06}.safetensors", trainer.iteration));
            trainer.save_checkpoint(&last_ckpt)?;
            log.flush().map_err(Error::io("write", &log_path))?;
            plot_curves(&log_path, &out.join("training.png"))?;
        }
    }
    bar.finish();
    Ok(last_ckpt)
}

fn summary(r: &IterationLog) -> String {
    let track = r
        .episode_terms
        .get("tracking_lin_vel")
        .or(r.episode_terms.get("task_lin_vel"))
        .copied()
        .unwrap_or(f64::NAN);
    format!(
        "reward/step {:.4}  tracking/ep {:.3}  len {:.0}  kl {:.4}  {:.0} steps/s",
        r.mean_reward, track, r.mean_episode_length, r.ppo.kl, r.steps_per_s
    )
}

/// The training curves from the log: rewards, episode length, CoT and ξ against env steps.
pub fn plot_curves(log: &Path, png: &Path) -> Result<()> {
    let text = std::fs::read_to_string(log).map_err(Error::io("read", log))?;
    let rows: Vec<serde_json::Value> = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    let get = |r: &serde_json::Value, path: &[&str]| -> f64 {
        let mut v = r;
        for p in path {
            v = &v[*p];
        }
        v.as_f64().unwrap_or(f64::NAN)
    };
    let series = |name: &str, path: &[&str]| Series {
        name: name.into(),
        points: rows.iter().map(|r| (get(r, &["env_steps"]), get(r, path))).collect(),
        ..Default::default()
    };
    let mut terms: Vec<String> = rows
        .last()
        .and_then(|r| r["step_terms"].as_object().map(|o| o.keys().cloned().collect()))
        .unwrap_or_default();
    terms.retain(|t| t.contains("vel") && (t.starts_with("tracking") || t.starts_with("task")) || t == "imf");
    let term_series: Vec<Series> = terms.iter().map(|t| series(t, &["step_terms", t])).collect();
    panels(
        png,
        "training",
        "environment steps",
        &[
            (
                "reward per step",
                vec![series("total", &["mean_reward"]), series("style", &["mean_style_reward"])],
            ),
            ("reward term per step", term_series),
            ("episode length [steps]", vec![series("length", &["mean_episode_length"])]),
            ("CoT / ξ", vec![series("CoT", &["cost_of_transport"]), series("mean ξ", &["mean_xi"])]),
        ],
    )
}
