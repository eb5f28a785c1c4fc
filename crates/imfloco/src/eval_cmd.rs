//! `imfloco eval`, `imfloco reproduce` and `imfloco job`: the command line over
//! `experiment::evaluation` and `experiment::study`.

use anyhow::{Result, bail};
use experiment::evaluation::eval_checkpoint_with;
use experiment::protocol::{EvalConfig, check_speeds};
use experiment::study::{self, Job, StudySpec};
use sim::TerrainKind;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct EvalArgs {
    /// A checkpoint, or a run's weights-only `policy.safetensors`.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Terrain to evaluate on (default: the one the policy trained on).
    #[arg(long)]
    pub terrain: Option<TerrainKind>,
    /// Commanded speeds, m/s (default: the policy's config's `[eval]`, the paper's 1, 1.5 and
    /// 2 unless it says otherwise; so for `--worlds` and `--seed`).
    #[arg(long, value_delimiter = ',')]
    pub speeds: Option<Vec<f64>>,
    #[arg(long)]
    pub worlds: Option<usize>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output folder; default: next to the checkpoint, eval_<terrain>.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run_eval(args: &EvalArgs) -> Result<()> {
    if let Some(Err(why)) = args.speeds.as_deref().map(check_speeds) {
        bail!("--speeds: {why}");
    }
    if args.worlds == Some(0) {
        bail!("--worlds must be >= 1");
    }
    let protocol = |own: &EvalConfig| EvalConfig {
        worlds: args.worlds.unwrap_or(own.worlds),
        speeds: args.speeds.clone().unwrap_or(own.speeds.clone()),
        seed: args.seed.unwrap_or(own.seed),
        ..own.clone()
    };
    let out = match &args.out {
        Some(o) => o.clone(),
        None => {
            let t = args.terrain.map_or("trained".to_string(), |t| format!("{t:?}").to_lowercase());
            args.checkpoint
                .parent()
                .and_then(Path::parent)
                .unwrap_or(Path::new("."))
                .join(format!("eval_{t}"))
        }
    };
    eval_checkpoint_with(&args.checkpoint, args.terrain, protocol, &out)?;
    print!("{}", std::fs::read_to_string(out.join("eval.md"))?);
    eprintln!("wrote {}", out.display());
    Ok(())
}

#[derive(clap::Args)]
pub struct ReproduceArgs {
    /// The settings to study, comma-separated: `flat`, `rough` (`both`: the two), or any name
    /// with configs `<configs>/<structure>_<name>.toml` (e.g. `flat_dc`: flat ground with the
    /// servos' torque–speed limit); each one's runs go to `<out>/<name>/`.
    #[arg(long, default_value = "flat", value_delimiter = ',')]
    pub terrain: Vec<String>,
    /// Training budget per run, environment control steps.
    #[arg(long, default_value_t = 10_000_000)]
    pub budget: u64,
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    #[arg(long, default_value = "runs/reproduce")]
    pub out: PathBuf,
    /// Reward structures to run (config names without terrain).
    #[arg(long, value_delimiter = ',', default_values_t = ["amp".to_string(), "amp_imf".into(), "hand_crafted".into(), "hand_crafted_imf".into()])]
    pub structures: Vec<String>,
    /// Worlds in training (default: the configs').
    #[arg(long)]
    pub worlds: Option<usize>,
    /// Worlds of each run's evaluation (default: its config's `[eval]`, the paper's 100).
    #[arg(long)]
    pub eval_worlds: Option<usize>,
    /// Keep cells whose measured speed is more than 20 % off the command (or with falls) in the
    /// IMF-vs-baseline change (left out by default).
    #[arg(long)]
    pub include_flagged: bool,
    /// Each run's figures are the mean over its last this many checkpoints (default: its
    /// config's `[eval]`, 3).
    #[arg(long)]
    pub last_checkpoints: Option<usize>,
    #[arg(long, default_value = "configs")]
    pub configs: PathBuf,
    /// Cores each job uses.
    #[arg(long, default_value_t = default_cores())]
    pub cores_per_job: usize,
    /// Jobs run at once on this machine, each on its plan line's cores (e.g. `--parallel 2
    /// --cores-per-job 1` on 2 cores: one run per core). A failed job does not stop the
    /// others; the exit status says that some failed, naming them.
    #[arg(long, default_value_t = 1)]
    pub parallel: usize,
    /// Write the study as a plan (one job per JSON line) to this file and stop.
    #[arg(long, conflicts_with_all = ["jobs", "report"])]
    pub plan: Option<PathBuf>,
    /// Run the jobs of this plan (in place of the matrix the other options give).
    #[arg(long)]
    pub jobs: Option<PathBuf>,
    /// Train nothing: join the report from the finished runs under --results (with --jobs:
    /// that plan's runs, and list the missing ones).
    #[arg(long, requires = "results")]
    pub report: bool,
    /// The results folder the report is joined from (with --report).
    #[arg(long)]
    pub results: Option<PathBuf>,
    /// With --report: evaluate each finished run's shipped policy again and compare with its
    /// recorded evaluation.
    #[arg(long, requires = "report")]
    pub verify: bool,
    /// With --verify: only the runs of seeds 1..=N (the main job uses 1, so its time grows with
    /// the structures, not the seeds); every run without it.
    #[arg(long, requires = "verify", value_name = "N")]
    pub verify_seeds: Option<u64>,
    /// With --report: first evaluate again every finished run whose checkpoints are here
    /// (its record gains what the evaluation measures now; the figures it had stay the same).
    #[arg(long, requires = "report")]
    pub reevaluate: bool,
    /// With --report: give every finished run whose record lacks figures measured now (the
    /// servos' electrical side, the impacts at touchdown) its final policy's evaluation
    /// (`policy.safetensors` with the run's protocol; the recorded figures stay as they are).
    #[arg(long, requires = "report", alias = "electrical")]
    pub final_policy: bool,
}

fn default_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn spec(args: &ReproduceArgs) -> StudySpec {
    let terrains = args
        .terrain
        .iter()
        .flat_map(
            |t| if t == "both" { vec!["flat".to_string(), "rough".to_string()] } else { vec![t.clone()] },
        )
        .collect();
    StudySpec {
        terrains,
        structures: args.structures.clone(),
        seeds: args.seeds,
        budget: args.budget,
        worlds: args.worlds,
        eval_worlds: args.eval_worlds,
        last_checkpoints: args.last_checkpoints,
        configs: args.configs.clone(),
        out: args.out.clone(),
        cores: args.cores_per_job,
    }
}

/// `imfloco reproduce`: plan, run or join the study; returns what to print.
pub fn run_reproduce(args: &ReproduceArgs) -> Result<String> {
    if args.eval_worlds == Some(0) || args.last_checkpoints == Some(0) {
        bail!("--eval-worlds and --last-checkpoints must be >= 1");
    }
    let jobs = match &args.jobs {
        Some(p) => study::read_plan(p)?,
        None if args.report => Vec::new(),
        None => study::plan(&spec(args))?,
    };
    if let Some(path) = &args.plan {
        sim::write_atomic(path, study::plan_jsonl(&jobs)?).map_err(anyhow::Error::msg)?;
        return Ok(format!("{}: {} jobs\n", path.display(), jobs.len()));
    }
    if args.report {
        let results = args.results.as_deref().unwrap_or(&args.out);
        if !results.is_dir() {
            bail!("--results {}: no such folder (a report joins the runs already in one)", results.display());
        }
        let plan = args.jobs.as_ref().map(|_| jobs.as_slice());
        if args.reevaluate {
            for line in study::reevaluate(results)? {
                eprintln!("{line}");
            }
        }
        if args.final_policy {
            for line in study::add_final_policy(results)? {
                eprintln!("{line}");
            }
        }
        let mut out = study::write_report(results, plan, args.include_flagged)?.markdown;
        if args.verify {
            out += &verify(results, args.verify_seeds)?;
        }
        return Ok(out);
    }
    if args.parallel == 0 {
        bail!("--parallel 0: run at least one job at a time");
    }
    Ok(study::reproduce(&jobs, &args.out, args.include_flagged, true, args.parallel)?.markdown)
}

/// Every finished run's shipped policy (of seeds 1..=`max_seed`, if given) evaluated again,
/// against its recorded evaluation. A run folder without `policy.safetensors` (the runs trained
/// on the CC BY-NC dog clips ship none) gets a row saying so.
fn verify(results: &Path, max_seed: Option<u64>) -> Result<String> {
    let mut out = String::from(
        "\n## Re-evaluated now\n\nEach run's shipped `policy.safetensors` evaluated again with its recorded protocol, against the evaluation recorded for its final checkpoint:\n\n| run | CoT recorded | CoT now | largest relative difference |\n|---|---|---|---|\n",
    );
    for run in study::finished_runs(results)?.into_iter().filter(|r| max_seed.is_none_or(|m| r.seed <= m)) {
        let show = |c: &[f64]| c.iter().map(|x| format!("{x:.4}")).collect::<Vec<_>>().join(" / ");
        let Some(v) = study::verify_run(&run)? else {
            let recorded: Vec<f64> = run.record.results.iter().map(|r| r.cost_of_transport).collect();
            out += &format!("| {} | {} | no policy shipped | — |\n", run.dir.display(), show(&recorded));
            continue;
        };
        out += &format!(
            "| {} | {} | {} | {:.1e} |\n",
            run.dir.display(),
            show(&v.recorded_cot),
            show(&v.live_cot),
            v.max_relative_difference
        );
    }
    Ok(out)
}

#[derive(clap::Args)]
pub struct JobArgs {
    #[arg(long)]
    pub structure: String,
    #[arg(long)]
    pub terrain: String,
    #[arg(long)]
    pub seed: u64,
    /// Training budget, environment control steps.
    #[arg(long)]
    pub budget: u64,
    #[arg(long)]
    pub config: PathBuf,
    /// The hash of the effective config the job was planned with.
    #[arg(long)]
    pub config_hash: String,
    #[arg(long)]
    pub worlds: Option<usize>,
    /// Worlds of the evaluation and the last checkpoints it averages (default: the config's
    /// `[eval]`).
    #[arg(long)]
    pub eval_worlds: Option<usize>,
    #[arg(long)]
    pub last_checkpoints: Option<usize>,
    /// Threads of the job: its learner's thread pool and its worlds' `sim.threads`.
    #[arg(long, default_value_t = default_cores())]
    pub threads: usize,
    #[arg(long)]
    pub run_dir: PathBuf,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// `imfloco job`: one line of a plan.
pub fn run_job(args: &JobArgs) -> Result<()> {
    if args.threads == 0 || args.eval_worlds == Some(0) || args.last_checkpoints == Some(0) {
        bail!("--threads, --eval-worlds and --last-checkpoints must be >= 1");
    }
    let mut job = Job {
        structure: args.structure.clone(),
        terrain: args.terrain.clone(),
        seed: args.seed,
        budget: args.budget,
        config: args.config.clone(),
        config_hash: args.config_hash.clone(),
        worlds: args.worlds,
        eval_worlds: 1,
        last_checkpoints: 1,
        run_dir: args.run_dir.clone(),
        cores: args.threads,
        command: String::new(),
    };
    let own = study::job_config(&job)?.eval;
    job.eval_worlds = args.eval_worlds.unwrap_or(own.worlds);
    job.last_checkpoints = args.last_checkpoints.unwrap_or(own.last_checkpoints);
    job.command = study::job_command(&job);
    let record = study::run_job(&job, !args.quiet)?;
    let cot: Vec<String> = record.results.iter().map(|r| format!("{:.3}", r.cost_of_transport)).collect();
    println!("{}: CoT {} at {:?} m/s", job.run_dir.display(), cot.join(" / "), record.protocol.speeds);
    Ok(())
}
