//! `imfloco train`: the command line over `experiment::run::train`.

use anyhow::{Result, bail};
use experiment::run::{Resume, iterations_for_steps, train};
use learn::runner::ExperimentConfig;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Experiment config (TOML), e.g. configs/hand_crafted_imf_flat.toml.
    #[arg(long)]
    pub config: PathBuf,
    /// Budget in environment control steps (worlds × steps); converted to whole iterations.
    #[arg(long, conflicts_with = "iterations")]
    pub steps: Option<u64>,
    /// Budget in PPO iterations (default: the config's train.iterations).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Override train.seed and env.seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override env.num_worlds.
    #[arg(long)]
    pub worlds: Option<usize>,
    /// Output folder (log, plots, checkpoints); default runs/<config name>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue from the newest checkpoint in --out.
    #[arg(long)]
    pub resume: bool,
    /// With --resume: accept a config that differs from the run's (the change is logged).
    #[arg(long, requires = "resume")]
    pub allow_config_change: bool,
    /// With --resume: where the newest checkpoint is damaged or non-finite, resume from the
    /// newest sound one.
    #[arg(long, requires = "resume")]
    pub resume_from_last_good: bool,
    /// Print the full effective configuration and exit.
    #[arg(long)]
    pub print_config: bool,
    /// No progress bar (logs only).
    #[arg(long)]
    pub quiet: bool,
}

/// The experiment config with the command line's overrides applied.
pub fn effective_config(args: &TrainArgs) -> Result<ExperimentConfig> {
    let mut cfg = ExperimentConfig::from_file(&args.config).map_err(anyhow::Error::msg)?;
    if let Some(s) = args.seed {
        cfg.train.seed = s;
        cfg.task.env.seed = s;
    }
    if let Some(n) = args.worlds {
        cfg.task.env.num_worlds = n;
    }
    if let Some(i) = args.iterations {
        cfg.train.iterations = i;
    }
    if args.iterations == Some(0) {
        bail!("--iterations 0: train at least one iteration");
    }
    if args.steps == Some(0) {
        bail!("--steps 0: the budget must be at least one iteration's worth of environment steps");
    }
    if let Some(steps) = args.steps {
        cfg.train.iterations = iterations_for_steps(&cfg, steps);
    }
    cfg.validate().map_err(anyhow::Error::msg)?;
    Ok(cfg)
}

pub fn run(args: &TrainArgs) -> Result<()> {
    let cfg = effective_config(args)?;
    if args.print_config {
        print!("{}", cfg.to_toml());
        return Ok(());
    }
    let name = args.config.file_stem().and_then(|s| s.to_str()).unwrap_or("run");
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(name));
    let resume = if args.resume {
        Resume::Yes {
            allow_config_change: args.allow_config_change,
            from_last_good: args.resume_from_last_good,
        }
    } else {
        Resume::No
    };
    train(cfg, &out, resume, !args.quiet).map(|_| ())
}
