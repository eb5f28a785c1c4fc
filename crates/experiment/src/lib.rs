//! imfloco's experiment API and its composition root — what the command line and the Python
//! package both call, and the one place where the task meets the learner:
//! - [`config`]: an experiment's configuration (the task's sections and the learner's);
//! - [`env`]: the locomotion environment as the learner's environment, the reference motion as
//!   its expert source;
//! - [`trainer`]: the trainer of a config, resume, a checkpoint's policy and config;
//! - [`run`]: a training run's folder, checkpoints and resume;
//! - [`protocol`]: the paper's evaluation protocol (worlds, speeds, windows, falls) on a policy;
//! - [`evaluation`]: that protocol on checkpoints and shipped policies, written as records;
//! - [`stats`] and [`report`]: the paired statistics and the report's tables;
//! - [`dose`]: the IMF weight's dose–response, a section of the study's report;
//! - [`variant`]: one-factor comparisons between settings (the reference clips, the actuator);
//! - [`study`]: the paper's study (structures × terrains × seeds) as a plan of independent
//!   jobs, each runnable on any machine, and the report joined from whatever runs finished.

pub mod config;
pub mod dose;
pub mod env;
pub mod error;
pub mod evaluation;
pub mod plot;
pub mod protocol;
pub mod report;
pub mod run;
pub mod stats;
pub mod study;
pub mod trainer;
pub mod variant;

pub use error::{Error, Result};

/// The CPU's model name from `/proc/cpuinfo`.
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// This machine in a few words: cores, CPU and the learner's GEMM backend (a run's numbers
/// repeat bit for bit on the same three).
pub fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cores} cores, {}, {}", cpu_name(), learn::blas::backend().short())
}
