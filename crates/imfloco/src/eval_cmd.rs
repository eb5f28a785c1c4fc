//! `imfloco eval` and `imfloco reproduce`.

use crate::plot::{Series, panels};
use crate::train_cmd::{Resume, checkpoints, latest_checkpoint, train};
use anyhow::{Context, Result, bail};
use learn::eval::{EvalConfig, SpeedResult, average_results, evaluate};
use learn::report::{PolicyResults, change, power_table, table};
use learn::runner::{ExperimentConfig, load_policy};
use serde::{Deserialize, Serialize};
use sim::TerrainKind;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct EvalArgs {
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Terrain to evaluate on (default: the one the policy trained on).
    #[arg(long)]
    pub terrain: Option<TerrainKind>,
    #[arg(long, value_delimiter = ',', default_values_t = [1.0, 1.5, 2.0])]
    pub speeds: Vec<f64>,
    #[arg(long, default_value_t = 100)]
    pub worlds: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder; default: next to the checkpoint, eval_<terrain>.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What `eval` writes as JSON.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalRecord {
    pub checkpoint: PathBuf,
    pub terrain: TerrainKind,
    pub protocol: EvalConfig,
    pub joints: Vec<String>,
    pub results: Vec<SpeedResult>,
    /// Training budget of the checkpoint: environment steps and wall seconds.
    pub train_env_steps: u64,
    pub train_wall_s: f64,
    /// The checkpoints whose evaluations `results` averages (empty: `checkpoint` alone).
    #[serde(default)]
    pub averaged_checkpoints: Vec<PathBuf>,
}

/// Writes the actor of `checkpoint` with its observation normaliser as ONNX (atomically);
/// returns the actor's layer sizes.
pub fn export_onnx(checkpoint: &Path, out: &Path) -> Result<Vec<usize>> {
    let (policy, cfg) = load_policy(checkpoint).map_err(anyhow::Error::msg)?;
    let metadata = task::deployment::deployment_metadata(&cfg.task).map_err(anyhow::Error::msg)?;
    let bytes = learn::onnx::export_actor(&policy, &metadata);
    sim::write_atomic(out, bytes).map_err(anyhow::Error::msg)?;
    Ok(policy.actor.sizes.clone())
}

fn checkpoint_meta(path: &Path) -> (u64, f64) {
    let read = || -> Option<(u64, f64)> {
        let bytes = std::fs::read(path).ok()?;
        let (_, h) = safetensors::SafeTensors::read_metadata(&bytes).ok()?;
        let m = h.metadata().clone()?;
        Some((m.get("env_steps")?.parse().ok()?, m.get("wall_s")?.parse().ok()?))
    };
    read().unwrap_or((0, f64::NAN))
}

/// Evaluates one checkpoint and writes `eval.json`, `eval.md` and plots into `out`.
pub fn eval_checkpoint(
    checkpoint: &Path,
    terrain: Option<TerrainKind>,
    protocol: &EvalConfig,
    out: &Path,
) -> Result<EvalRecord> {
    let (mut policy, cfg) = load_policy(checkpoint).map_err(anyhow::Error::msg)?;
    let mut task = cfg.task.clone();
    if let Some(t) = terrain {
        task.terrain.kind = t;
    }
    let results = evaluate(&mut policy, &task, protocol).map_err(anyhow::Error::msg)?;
    let robot = sim::Robot::load(&task.robot.model, &sim::RobotOptions::default())?;
    let joints = robot.actuators.iter().map(|&j| robot.joints[j].name.clone()).collect();
    let (train_env_steps, train_wall_s) = checkpoint_meta(checkpoint);
    let record = EvalRecord {
        checkpoint: checkpoint.to_path_buf(),
        terrain: task.terrain.kind,
        protocol: protocol.clone(),
        joints,
        results,
        train_env_steps,
        train_wall_s,
        averaged_checkpoints: Vec::new(),
    };
    write_record(&record, out)?;
    Ok(record)
}

/// Evaluates the last `protocol.last_checkpoints` checkpoints of the run in `dir` (each into
/// `dir/eval/<checkpoint>/`) and writes their mean into `dir/eval/eval.json` and `eval.md`.
pub fn eval_run(dir: &Path, protocol: &EvalConfig) -> Result<EvalRecord> {
    let all = checkpoints(dir);
    let k = protocol.last_checkpoints.max(1).min(all.len());
    if k == 0 {
        bail!("{}: no checkpoint to evaluate", dir.join("checkpoints").display());
    }
    let mut records = Vec::new();
    for ckpt in &all[all.len() - k..] {
        let stem = ckpt.file_stem().and_then(|s| s.to_str()).unwrap_or("checkpoint");
        records.push(eval_checkpoint(ckpt, None, protocol, &dir.join("eval").join(stem))?);
    }
    let evals: Vec<Vec<SpeedResult>> = records.iter().map(|r| r.results.clone()).collect();
    let last = records.pop().with_context(|| format!("{}: no checkpoint evaluated", dir.display()))?;
    let record = EvalRecord {
        results: average_results(&evals),
        averaged_checkpoints: all[all.len() - k..].to_vec(),
        ..last
    };
    write_record(&record, &dir.join("eval"))?;
    Ok(record)
}

/// `eval.json`, `eval.md` and the plots of one record into `out`.
fn write_record(record: &EvalRecord, out: &Path) -> Result<()> {
    let protocol = &record.protocol;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    write_atomic(&out.join("eval.json"), &serde_json::to_string_pretty(record)?)?;
    let name = record.checkpoint.display().to_string();
    let policies = [PolicyResults { name: name.clone(), seeds: vec![record.results.clone()] }];
    let averaged = if record.averaged_checkpoints.is_empty() {
        String::new()
    } else {
        format!(
            " Figures are the mean over the run's last {} checkpoints: {}.",
            record.averaged_checkpoints.len(),
            record
                .averaged_checkpoints
                .iter()
                .map(|p| format!("`{}`", p.display()))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let md = format!(
        "# Evaluation of {name}\n\n{:?} ground, {} worlds, settle {} s, measure {} s, seed {}.{averaged}\n\n{}\n{}",
        record.terrain,
        protocol.worlds,
        protocol.settle_s,
        protocol.measure_s,
        protocol.seed,
        table(&protocol.speeds, &policies),
        power_table(&protocol.speeds, &policies, &record.joints)
    );
    write_atomic(&out.join("eval.md"), &md)?;
    plots(out, &[("policy".to_string(), record.results.clone())])
}

fn write_atomic(path: &Path, text: &str) -> Result<()> {
    sim::write_atomic(path, text).map_err(anyhow::Error::msg)
}

/// Power over time (the paper's Fig. 4), CoT per speed, and ξ per foot over a gait cycle.
fn plots(out: &Path, policies: &[(String, Vec<SpeedResult>)]) -> Result<()> {
    let dt = 0.02;
    let pick = |rs: &[SpeedResult]| rs.iter().position(|r| (r.speed - 1.5).abs() < 1e-9).unwrap_or(0);
    let power: Vec<Series> = policies
        .iter()
        .map(|(n, rs)| Series {
            name: format!("{n} @ {} m/s", rs[pick(rs)].speed),
            points: rs[pick(rs)].power_trace.iter().enumerate().map(|(k, p)| (k as f64 * dt, *p)).collect(),
            ..Default::default()
        })
        .collect();
    panels(
        &out.join("power_over_time.png"),
        "mechanical power Σ|τ q̇|, mean over worlds",
        "time [s]",
        &[("power [W]", power)],
    )?;
    let cot: Vec<Series> = policies
        .iter()
        .map(|(n, rs)| Series {
            name: n.clone(),
            points: rs.iter().map(|r| (r.speed, r.cost_of_transport)).collect(),
            ..Default::default()
        })
        .collect();
    panels(&out.join("cot_per_speed.png"), "Cost of Transport", "commanded speed [m/s]", &[("CoT", cot)])?;
    let window = (1.0 / dt) as usize;
    let labels = ["FL", "FR", "RL", "RR"];
    let titles: Vec<String> = policies.iter().map(|(name, _)| format!("ξ, {name}")).collect();
    let xi_panels: Vec<(&str, Vec<Series>)> = policies
        .iter()
        .zip(&titles)
        .map(|((_, rs), title)| {
            let r = &rs[pick(rs)];
            let feet = r.xi_trace.first().map_or(0, |x| x.len());
            let series = (0..feet)
                .map(|k| Series {
                    name: labels.get(k).map_or(format!("foot {k}"), |s| s.to_string()),
                    points: r
                        .xi_trace
                        .iter()
                        .take(window)
                        .enumerate()
                        .map(|(t, x)| (t as f64 * dt, x[k]))
                        .collect(),
                    ..Default::default()
                })
                .collect();
            (title.as_str(), series)
        })
        .collect();
    panels(
        &out.join("xi_gait.png"),
        "ξ per foot over one second, world 0, 1.5 m/s command",
        "time [s]",
        &xi_panels,
    )
}

/// The largest commanded speed `eval` accepts, m/s (the husky runs up to about 2.5).
const MAX_EVAL_SPEED: f64 = 10.0;

pub fn run_eval(args: &EvalArgs) -> Result<()> {
    if let Some(v) = args.speeds.iter().find(|v| !(v.is_finite() && v.abs() <= MAX_EVAL_SPEED)) {
        bail!("--speeds: {v} m/s is outside ±{MAX_EVAL_SPEED} m/s");
    }
    if args.worlds == 0 {
        bail!("--worlds must be >= 1");
    }
    let protocol = EvalConfig {
        worlds: args.worlds,
        speeds: args.speeds.clone(),
        seed: args.seed,
        ..Default::default()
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
    eval_checkpoint(&args.checkpoint, args.terrain, &protocol, &out)?;
    print!("{}", std::fs::read_to_string(out.join("eval.md"))?);
    eprintln!("wrote {}", out.display());
    Ok(())
}

#[derive(clap::Args)]
pub struct ReproduceArgs {
    #[arg(long, default_value = "flat")]
    pub terrain: TerrainChoice,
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
    #[arg(long, default_value_t = 100)]
    pub eval_worlds: usize,
    /// Keep cells whose measured speed is more than 20 % off the command (or with falls) in the
    /// IMF-vs-baseline change (left out by default).
    #[arg(long)]
    pub include_flagged: bool,
    /// Each run's figures are the mean over its last this many checkpoints.
    #[arg(long, default_value_t = EvalConfig::default().last_checkpoints)]
    pub last_checkpoints: usize,
    #[arg(long, default_value = "configs")]
    pub configs: PathBuf,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TerrainChoice {
    Flat,
    Rough,
    Both,
}

fn pretty(structure: &str) -> String {
    match structure {
        "amp" => "AMP w/o IMF".into(),
        "amp_imf" => "AMP w/ IMF".into(),
        "hand_crafted" => "Hand-crafted w/o IMF".into(),
        "hand_crafted_imf" => "Hand-crafted w/ IMF".into(),
        "amp_imf_arm0" => "AMP w/ IMF (armature-free H)".into(),
        "hand_crafted_imf_arm0" => "Hand-crafted w/ IMF (armature-free H)".into(),
        other => other.into(),
    }
}

fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cores} cores, {}", crate::bench::cpu_name())
}

/// Every seed's CoT per commanded speed, one colour per structure (offset along x so the
/// structures do not overlap).
fn seed_points(path: &Path, speeds: &[f64], all: &[PolicyResults]) -> Result<()> {
    let width = 0.06;
    let series: Vec<Series> = all
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let dx = (i as f64 - (all.len() as f64 - 1.0) / 2.0) * width;
            let points = (0..speeds.len())
                .flat_map(|k| {
                    p.values(learn::report::Column::Cot(k)).into_iter().map(move |c| (speeds[k] + dx, c))
                })
                .collect();
            Series { name: format!("{} ({} seeds)", p.name, p.seeds.len()), points, markers: true }
        })
        .collect();
    panels(path, "Cost of Transport of every seed", "commanded speed [m/s]", &[("CoT", series)])
}

/// One run of the study: its evaluation if `eval.json` is there, else trains (resuming from
/// the run's newest checkpoint), exports the actor and evaluates the last checkpoints.
fn run_one(
    args: &ReproduceArgs,
    protocol: &EvalConfig,
    terrain: &str,
    structure: &str,
    seed: u64,
) -> Result<EvalRecord> {
    let config = args.configs.join(format!("{structure}_{terrain}.toml"));
    let dir = args.out.join(terrain).join(structure).join(format!("seed_{seed}"));
    let eval_path = dir.join("eval").join("eval.json");
    if eval_path.is_file() {
        return serde_json::from_str(&std::fs::read_to_string(&eval_path)?)
            .with_context(|| format!("{}", eval_path.display()));
    }
    let mut cfg = ExperimentConfig::from_file(&config).map_err(anyhow::Error::msg)?;
    cfg.train.seed = seed;
    cfg.task.env.seed = seed;
    if let Some(w) = args.worlds {
        cfg.task.env.num_worlds = w;
    }
    let per_iteration = (cfg.task.env.num_worlds * cfg.ppo.steps_per_env) as u64;
    cfg.train.iterations = args.budget.div_ceil(per_iteration).max(1) as usize;
    cfg.train.save_interval = cfg.train.save_interval.min(cfg.train.iterations);
    eprintln!("training {structure} on {terrain} ground, seed {seed}: {} iterations", cfg.train.iterations);
    let resume = if latest_checkpoint(&dir).is_some() {
        Resume::Yes { allow_config_change: false, from_last_good: false }
    } else {
        Resume::No
    };
    let ckpt = train(cfg, &dir, resume, true)?;
    export_onnx(&ckpt, &dir.join("policy.onnx"))?;
    eval_run(&dir, protocol)
}

/// Trains every structure on the chosen terrains, evaluates each run, writes `report.md`.
/// Finished runs (an `eval.json`) are kept; a run that stopped resumes from its checkpoint.
pub fn run_reproduce(args: &ReproduceArgs) -> Result<String> {
    let terrains: Vec<&str> = match args.terrain {
        TerrainChoice::Flat => vec!["flat"],
        TerrainChoice::Rough => vec!["rough"],
        TerrainChoice::Both => vec!["flat", "rough"],
    };
    let protocol = EvalConfig {
        worlds: args.eval_worlds,
        last_checkpoints: args.last_checkpoints,
        ..Default::default()
    };
    let mut report = format!(
        "# imfloco reproduce\n\nMachine: {}. Budget: {} environment steps per run. Seeds: 1..={}. Evaluation: {} worlds at {:?} m/s, settle {} s, measure {} s, domain randomisation off.\n",
        machine(),
        args.budget,
        args.seeds,
        protocol.worlds,
        protocol.speeds,
        protocol.settle_s,
        protocol.measure_s
    );
    for terrain in terrains {
        // Seed-major order: seed 1 of every structure, then seed 2, …, so that a study cut
        // off early has complete pairs.
        let mut records: Vec<Vec<EvalRecord>> = vec![Vec::new(); args.structures.len()];
        for seed in 1..=args.seeds {
            for (structure, recs) in args.structures.iter().zip(records.iter_mut()) {
                recs.push(run_one(args, &protocol, terrain, structure, seed)?);
            }
        }
        let mut all: Vec<PolicyResults> = Vec::new();
        let mut walls = Vec::new();
        let mut joints = Vec::new();
        for (structure, recs) in args.structures.iter().zip(records) {
            let mut seeds = Vec::new();
            for (seed, record) in (1..).zip(recs) {
                walls.push((structure.clone(), seed, record.train_env_steps, record.train_wall_s));
                joints = record.joints.clone();
                seeds.push(record.results);
            }
            all.push(PolicyResults { name: pretty(structure), seeds });
        }
        if all.is_empty() {
            bail!("no structures given");
        }
        report += &format!(
            "\n## {terrain} ground\n\nCost of Transport (Σ|τ q̇| over m g v with the measured speed) and velocity RMSE (rad/s; v_x in m/s), mean over seeds:\n\n"
        );
        report += &table(&protocol.speeds, &all);
        // Each IMF structure against its baseline, by structure id: `X_imf…` against `X`.
        for (with, w) in args.structures.iter().zip(&all) {
            let Some((base, _)) = with.split_once("_imf") else { continue };
            if let Some(b) = args.structures.iter().position(|s| s == base).map(|i| &all[i]) {
                report += "\n";
                report += &change(&protocol.speeds, b, w, args.include_flagged);
            }
        }
        report += "\nPower and mean |τ| per joint:\n\n";
        report += &power_table(&protocol.speeds, &all, &joints);
        report += "\nTraining runs (environment steps, wall time):\n\n";
        for (s, seed, steps, wall) in &walls {
            report += &format!("- {} seed {seed}: {steps} steps, {:.0} s\n", pretty(s), wall);
        }
        let plot_dir = args.out.join(terrain);
        let named: Vec<(String, Vec<SpeedResult>)> =
            all.iter().map(|p| (p.name.clone(), p.seeds[0].clone())).collect();
        plots(&plot_dir, &named)?;
        seed_points(&plot_dir.join("seeds_cot.png"), &protocol.speeds, &all)?;
        report += &format!(
            "\nPlots: `{0}/seeds_cot.png` (every seed's CoT per speed), `{0}/power_over_time.png`, `{0}/cot_per_speed.png`, `{0}/xi_gait.png` (seed 1).\n",
            plot_dir.display()
        );
    }
    std::fs::create_dir_all(&args.out)?;
    write_atomic(&args.out.join("report.md"), &report)?;
    Ok(report)
}
