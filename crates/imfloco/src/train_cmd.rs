//! `imfloco train`: the command line over `experiment::run::train`.

use anyhow::Result;
use experiment::config::ExperimentConfig;
use experiment::run::{Overrides, Resume, train};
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
    let cfg = ExperimentConfig::from_file(&args.config).map_err(anyhow::Error::msg)?;
    let over =
        Overrides { seed: args.seed, worlds: args.worlds, iterations: args.iterations, steps: args.steps };
    over.apply(cfg).map_err(|e| anyhow::anyhow!("{}: {e:#}", args.config.display()))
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
    train(cfg, &out, resume, !args.quiet)?;
    Ok(())
}
