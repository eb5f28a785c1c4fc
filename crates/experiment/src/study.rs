//! The paper's study — reward structures × terrains × seeds — as a plan of independent jobs
//! (one JSON line each, runnable on any machine with `imfloco job`), and its report joined from
//! whatever finished runs a results folder holds.
//!
//! A job's run folder is `<out>/<terrain>/<structure>/seed_<k>/`; a finished job leaves
//! `eval/eval.json` there (the mean over its last checkpoints, `evaluation::eval_run`) and
//! `policy.safetensors` (its final actor, weights only). Local `reproduce`, a Ray driver, a
//! SLURM array or GNU parallel all run the same plan lines, so they cannot drift.

use crate::config::ExperimentConfig;
use crate::evaluation::{EvalRecord, FinalPolicyEval, eval_run, evaluate_policy, plots, write_record};
use crate::plot::{Series, panels};
use crate::protocol::{EvalConfig, SpeedResult};
use crate::report::{
    Column, PolicyResults, change, change_on, electrical_columns, electrical_table, impact_columns,
    impact_cot_correlation, impact_table, peak_columns, peak_table, power_table, table, tile_table,
};
use crate::run::{Overrides, Resume, latest_checkpoint, train};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One training-and-evaluation run of the study: everything another machine needs to run it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Job {
    /// Reward structure id: the config's name without terrain, e.g. `hand_crafted_imf`.
    pub structure: String,
    /// `flat` or `rough`.
    pub terrain: String,
    pub seed: u64,
    /// Training budget, environment control steps (converted to whole PPO iterations).
    pub budget: u64,
    /// The experiment config, `configs/<structure>_<terrain>.toml`.
    pub config: PathBuf,
    /// FNV-1a 64 of the effective config (seed, worlds and iterations applied) as TOML: a job
    /// refuses to run where the config file no longer gives this config.
    pub config_hash: String,
    /// Worlds in training, where the plan overrides the config's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worlds: Option<usize>,
    /// Worlds of the evaluation protocol, and how many last checkpoints it averages.
    pub eval_worlds: usize,
    pub last_checkpoints: usize,
    /// The run folder: `<out>/<terrain>/<structure>/seed_<k>`.
    pub run_dir: PathBuf,
    /// Cores the job uses (its rayon threads).
    pub cores: usize,
    /// The exact command that runs the job (`imfloco job …`), resuming where it stopped.
    pub command: String,
}

/// What a study is: its matrix and the settings every job shares.
#[derive(Debug, Clone)]
pub struct StudySpec {
    pub terrains: Vec<String>,
    pub structures: Vec<String>,
    /// Seeds 1..=seeds.
    pub seeds: u64,
    pub budget: u64,
    pub worlds: Option<usize>,
    /// Worlds of the evaluation and the last checkpoints it averages; None: each config's
    /// `[eval]` (the paper's 100 and 3 by default).
    pub eval_worlds: Option<usize>,
    pub last_checkpoints: Option<usize>,
    /// Folder of the configs (`<structure>_<terrain>.toml`) and of the results.
    pub configs: PathBuf,
    pub out: PathBuf,
    pub cores: usize,
}

/// The heading of a setting's section of the report: its ground, and what else its configs
/// change (the setting's name in brackets where it is not the ground's).
pub fn setting_title(setting: &str) -> String {
    match setting {
        "flat" | "rough" => format!("{setting} ground"),
        "flat_dc" => "flat ground, the servos' torque–speed limit (flat_dc)".into(),
        "flat_dog" => "flat ground, AMP on the retargeted real dog clips (flat_dog)".into(),
        "rough_dog" => "rough ground, AMP on the retargeted real dog clips (rough_dog)".into(),
        "flat_synthetic" => {
            "flat ground, AMP on the shipped synthetic gaits, otherwise as flat_dog (flat_synthetic)".into()
        }
        other => other.into(),
    }
}

/// The display name of a structure id, as the paper's Table II writes it.
pub fn pretty(structure: &str) -> String {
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

/// The baseline an IMF structure is compared with: `X_imf…` against `X`.
pub fn baseline_of(structure: &str) -> Option<&str> {
    structure.split_once("_imf").map(|(base, _)| base)
}

/// The effective config of a job: its config file with seed, worlds and budget applied.
pub fn job_config(job: &Job) -> Result<ExperimentConfig> {
    let cfg = ExperimentConfig::from_file(&job.config)?;
    let over =
        Overrides { seed: Some(job.seed), worlds: job.worlds, iterations: None, steps: Some(job.budget) };
    over.apply(cfg).map_err(|e| e.in_file(&job.config))
}

/// The hash a job carries of its effective config.
pub fn config_hash(cfg: &ExperimentConfig) -> String {
    task::deployment::fnv1a64_hex(cfg.to_toml().as_bytes())
}

/// A word for a shell: left bare where it is safe, else single-quoted.
fn shell_word(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "/._-,=:+".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// The `imfloco job` command line that runs `job`.
pub fn job_command(job: &Job) -> String {
    let mut words: Vec<String> = vec![
        "imfloco".into(),
        "job".into(),
        "--structure".into(),
        job.structure.clone(),
        "--terrain".into(),
        job.terrain.clone(),
        "--seed".into(),
        job.seed.to_string(),
        "--budget".into(),
        job.budget.to_string(),
        "--config".into(),
        job.config.display().to_string(),
        "--config-hash".into(),
        job.config_hash.clone(),
    ];
    if let Some(w) = job.worlds {
        words.extend(["--worlds".into(), w.to_string()]);
    }
    words.extend([
        "--eval-worlds".into(),
        job.eval_worlds.to_string(),
        "--last-checkpoints".into(),
        job.last_checkpoints.to_string(),
        "--threads".into(),
        job.cores.to_string(),
        "--run-dir".into(),
        job.run_dir.display().to_string(),
    ]);
    words.iter().map(|w| shell_word(w)).collect::<Vec<_>>().join(" ")
}

impl Job {
    /// The evaluation protocol of the job: its config's (`[eval]`, the paper's by default) with
    /// the job's worlds and checkpoints.
    pub fn protocol(&self, cfg: &ExperimentConfig) -> EvalConfig {
        EvalConfig { worlds: self.eval_worlds, last_checkpoints: self.last_checkpoints, ..cfg.eval.clone() }
    }

    fn eval_path(&self) -> PathBuf {
        self.run_dir.join("eval").join("eval.json")
    }
}

/// The study's jobs, seed-major (seed 1 of every structure, then seed 2, …) per terrain, so a
/// study cut off early has complete pairs.
pub fn plan(spec: &StudySpec) -> Result<Vec<Job>> {
    if spec.structures.is_empty() {
        return Err(Error::Config("no structures given".to_string()));
    }
    if spec.seeds == 0 {
        return Err(Error::Config("--seeds must be >= 1".to_string()));
    }
    let mut jobs = Vec::new();
    for terrain in &spec.terrains {
        for seed in 1..=spec.seeds {
            for structure in &spec.structures {
                let mut job = Job {
                    structure: structure.clone(),
                    terrain: terrain.clone(),
                    seed,
                    budget: spec.budget,
                    config: spec.configs.join(format!("{structure}_{terrain}.toml")),
                    config_hash: String::new(),
                    worlds: spec.worlds,
                    eval_worlds: spec.eval_worlds.unwrap_or(1),
                    last_checkpoints: spec.last_checkpoints.unwrap_or(1),
                    run_dir: spec.out.join(terrain).join(structure).join(format!("seed_{seed}")),
                    cores: spec.cores,
                    command: String::new(),
                };
                // The same rules as a plan line read back (`--budget 0`, `--cores-per-job 0`).
                job.validate().map_err(|why| {
                    Error::Config(
                        why.to_string().replace("`budget`", "--budget").replace("`cores`", "--cores-per-job"),
                    )
                })?;
                let cfg = job_config(&job)?;
                job.eval_worlds = spec.eval_worlds.unwrap_or(cfg.eval.worlds);
                job.last_checkpoints = spec.last_checkpoints.unwrap_or(cfg.eval.last_checkpoints);
                job.config_hash = config_hash(&cfg);
                job.command = job_command(&job);
                jobs.push(job);
            }
        }
    }
    Ok(jobs)
}

/// The plan as JSON lines, one job each.
pub fn plan_jsonl(jobs: &[Job]) -> Result<String> {
    jobs.iter().map(|j| Ok(serde_json::to_string(j).map_err(Error::json)? + "\n")).collect()
}

/// Reads a plan written by `plan_jsonl`; an error names the file and line.
pub fn read_plan(path: &Path) -> Result<Vec<Job>> {
    let text = std::fs::read_to_string(path).map_err(Error::io("read", path))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let job: Job = serde_json::from_str(l)
                .map_err(|e| Error::Study(format!("{} line {}: not a job: {e}", path.display(), i + 1)))?;
            job.validate()
                .map_err(|why| Error::Study(format!("{} line {}: {why}", path.display(), i + 1)))?;
            Ok(job)
        })
        .collect::<Result<Vec<Job>>>()
        .and_then(|jobs| refuse_shared_run_dirs(path, jobs))
}

/// Two jobs of one plan in one run folder would train into each other (side by side with
/// `--parallel`), so a plan that repeats a run folder is refused.
fn refuse_shared_run_dirs(path: &Path, jobs: Vec<Job>) -> Result<Vec<Job>> {
    for (k, job) in jobs.iter().enumerate() {
        if let Some(j) = jobs[..k].iter().position(|other| other.run_dir == job.run_dir) {
            return Err(Error::Study(format!(
                "{}: jobs {} and {} both run in {}",
                path.display(),
                j + 1,
                k + 1,
                job.run_dir.display()
            )));
        }
    }
    Ok(jobs)
}

impl Job {
    /// "terrain structure seed k", as messages name a job.
    pub fn name(&self) -> String {
        format!("{} {} seed {}", self.terrain, self.structure, self.seed)
    }

    /// A plan line is input: its names are plain folder names, its run folder is
    /// `<results>/<terrain>/<structure>/seed_<seed>`, its counts are at least 1.
    pub fn validate(&self) -> Result<()> {
        let plain = |s: &str| {
            !s.is_empty()
                && s != "."
                && s != ".."
                && s.chars().all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
        };
        for (field, v) in [("structure", &self.structure), ("terrain", &self.terrain)] {
            if !plain(v) {
                return Err(Error::Study(format!(
                    "`{field}` = {v:?} is not a plain name (letters, digits, `_`, `.`, `-`)"
                )));
            }
        }
        for (field, v) in [
            ("budget", self.budget),
            ("eval_worlds", self.eval_worlds as u64),
            ("last_checkpoints", self.last_checkpoints as u64),
            ("cores", self.cores as u64),
        ] {
            if v == 0 {
                return Err(Error::Study(format!("`{field}` must be >= 1")));
            }
        }
        let tail: Vec<String> = self
            .run_dir
            .components()
            .rev()
            .take(3)
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        let expected = [format!("seed_{}", self.seed), self.structure.clone(), self.terrain.clone()];
        if tail != expected {
            return Err(Error::Study(format!(
                "`run_dir` = {} is not <results>/{}/{}/seed_{}",
                self.run_dir.display(),
                self.terrain,
                self.structure,
                self.seed
            )));
        }
        Ok(())
    }
}

/// Runs one job: nothing where its evaluation is there; else trains (resuming from the run's
/// newest checkpoint), writes its final actor as `policy.safetensors` and evaluates its last
/// checkpoints, all on the job's `cores` threads. Refuses where the config file no longer gives
/// the job's config.
pub fn run_job(job: &Job, progress: bool) -> Result<EvalRecord> {
    if let Some(record) = finished(job)? {
        return Ok(record);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(job.cores)
        .build()
        .map_err(|e| Error::Study(format!("cannot start {} threads: {e}", job.cores)))?;
    pool.install(|| train_and_evaluate(job, progress))
}

/// [`run_job`]'s work, on the job's thread pool: its learner's parallel loops there, its
/// worlds on as many threads (`sim.threads`; an execution setting: it changes no figure, and a
/// resume does not count it as a config change).
fn train_and_evaluate(job: &Job, progress: bool) -> Result<EvalRecord> {
    let mut cfg = job_config(job)?;
    let hash = config_hash(&cfg);
    if hash != job.config_hash {
        return Err(Error::Study(format!(
            "{}: the config is not the one the job was planned with (config hash {hash}, the job's {}); plan again",
            job.config.display(),
            job.config_hash
        )));
    }
    eprintln!(
        "training {} on {} ground, seed {}: {} iterations",
        job.structure, job.terrain, job.seed, cfg.train.iterations
    );
    cfg.task.sim.threads = job.cores;
    let resume = if latest_checkpoint(&job.run_dir).is_some() {
        Resume::Yes { allow_config_change: false, from_last_good: false }
    } else {
        Resume::No
    };
    let protocol = job.protocol(&cfg);
    let ckpt = train(cfg, &job.run_dir, resume, progress)?;
    learn::runner::save_policy(&ckpt, &job.run_dir.join("policy.safetensors"))?;
    eval_run(&job.run_dir, &protocol)
}

/// The job's evaluation, if it finished: a record of a run trained to the job's budget. A
/// record short of it is a run the job extends (rsl_rl's `--resume` with more iterations): the
/// job resumes from the run's newest checkpoint and evaluates the longer run.
pub fn finished(job: &Job) -> Result<Option<EvalRecord>> {
    Ok(read_record(&job.eval_path())?.filter(|r| reaches_budget(r, job.budget)))
}

/// Whether a finished run is the one a job trains (its setting, structure and seed).
fn is_run_of(run: &FinishedRun, job: &Job) -> bool {
    run.terrain == job.terrain && run.structure == job.structure && run.seed == job.seed
}

/// Whether a record's training reached `budget` environment steps (a run's steps are whole
/// iterations, so at least the budget it was planned with).
fn reaches_budget(record: &EvalRecord, budget: u64) -> bool {
    record.train_env_steps >= budget
}

fn read_record(path: &Path) -> Result<Option<EvalRecord>> {
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(Error::io("read", path))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| Error::Study(format!("{}: not an evaluation record: {e}", path.display())))
}

/// One finished run found in a results folder.
#[derive(Debug, Clone)]
pub struct FinishedRun {
    pub terrain: String,
    pub structure: String,
    pub seed: u64,
    pub dir: PathBuf,
    pub record: EvalRecord,
    /// The run's `config.toml`, read once; None where it cannot be read.
    pub config: Option<ExperimentConfig>,
}

/// Every finished run under `results` (`<terrain>/<structure>/seed_<k>/eval/eval.json`),
/// sorted by terrain, structure and seed.
pub fn finished_runs(results: &Path) -> Result<Vec<FinishedRun>> {
    let mut runs = Vec::new();
    let dirs = |p: &Path| -> Vec<(String, PathBuf)> {
        let Ok(rd) = std::fs::read_dir(p) else { return Vec::new() };
        let mut v: Vec<(String, PathBuf)> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_dir())
            .filter_map(|e| Some((e.file_name().to_str()?.to_string(), e.path())))
            .collect();
        v.sort();
        v
    };
    for (terrain, t) in dirs(results) {
        for (structure, s) in dirs(&t) {
            for (name, dir) in dirs(&s) {
                let Some(seed) = name.strip_prefix("seed_").and_then(|k| k.parse().ok()) else { continue };
                if let Some(mut record) = read_record(&dir.join("eval").join("eval.json"))? {
                    let config = ExperimentConfig::from_file(&dir.join("config.toml")).ok();
                    if record.feet.is_empty() {
                        record.feet = config.as_ref().map_or(Vec::new(), feet_of);
                    }
                    runs.push(FinishedRun {
                        terrain: terrain.clone(),
                        structure: structure.clone(),
                        seed,
                        dir,
                        record,
                        config,
                    });
                }
            }
        }
    }
    runs.sort_by(|a, b| (&a.terrain, &a.structure, a.seed).cmp(&(&b.terrain, &b.structure, b.seed)));
    Ok(runs)
}

/// The feet of a run's robot as its config names them (for records written before the feet
/// were recorded); empty where the model cannot be read.
fn feet_of(config: &ExperimentConfig) -> Vec<String> {
    crate::evaluation::robot_of(&config.task)
        .map_or(Vec::new(), |r| r.feet.iter().map(|f| f.name.clone()).collect())
}

/// Structure ids in the order reports list them: the paper's first, others after, by name.
fn structure_order(ids: &mut Vec<String>) {
    const KNOWN: [&str; 6] =
        ["hand_crafted", "hand_crafted_imf", "hand_crafted_imf_arm0", "amp", "amp_imf", "amp_imf_arm0"];
    let rank = |s: &str| KNOWN.iter().position(|k| *k == s).unwrap_or(KNOWN.len());
    ids.sort_by(|a, b| (rank(a), a).cmp(&(rank(b), b)));
    ids.dedup();
}

/// The study's report, joined from finished runs.
#[derive(Debug, Clone)]
pub struct StudyReport {
    /// `report.md`: per terrain, the Table II-shaped table (mean ± sd over seeds), every
    /// IMF-vs-baseline change with its bootstrap CI and probability of improvement, power and
    /// per-joint torques, mean ξ per foot. Depends only on the runs' evaluations.
    pub markdown: String,
    /// `runs.md`: every finished run with its steps, wall time and machine.
    pub runs: String,
    /// Jobs of the plan that have not finished, as "structure, terrain, seed k (state)".
    pub missing: Vec<String>,
}

/// Builds the report from the finished runs under `results`; with a plan, only its jobs count
/// and the missing ones are listed. Plots go to `results/<terrain>/`.
pub fn report(results: &Path, plan: Option<&[Job]>, include_flagged: bool) -> Result<StudyReport> {
    // Every finished run: the dose–response's and the one-factor comparisons' references
    // count even where a plan leaves their settings out.
    let every = finished_runs(results)?;
    let mut runs = every.clone();
    let mut missing = Vec::new();
    if let Some(jobs) = plan {
        // A run counts where the plan has it, trained to the plan's budget.
        runs.retain(|r| {
            let mut its = jobs.iter().filter(|j| is_run_of(r, j)).peekable();
            its.peek().is_some() && its.all(|j| reaches_budget(&r.record, j.budget))
        });
        for j in jobs {
            if !runs.iter().any(|r| is_run_of(r, j)) {
                let checkpoint =
                    latest_checkpoint(&j.run_dir).and_then(|c| c.file_stem()?.to_str().map(str::to_string));
                let short = every.iter().find(|r| is_run_of(r, j)).map(|r| r.record.train_env_steps);
                let state = match (checkpoint, short) {
                    (Some(c), _) => format!("stopped at {c}"),
                    (None, Some(steps)) => format!("its record at {steps} of {} steps, to extend", j.budget),
                    (None, None) => "not started".to_string(),
                };
                missing.push(format!("{}, {}, seed {} ({state})", j.structure, j.terrain, j.seed));
            }
        }
    }
    let mut terrains: Vec<String> = runs.iter().map(|r| r.terrain.clone()).collect();
    terrains.dedup();
    let mut md = String::from("# The study\n");
    let mut runs_md = String::from(
        "# The study's runs\n\n| terrain | structure | seed | env steps | wall [s] | resumed at iteration | machine |\n|---|---|---|---|---|---|---|\n",
    );
    for terrain in &terrains {
        let here: Vec<&FinishedRun> = runs.iter().filter(|r| &r.terrain == terrain).collect();
        let mut ids: Vec<String> = match plan {
            Some(jobs) => {
                jobs.iter().filter(|j| &j.terrain == terrain).map(|j| j.structure.clone()).collect()
            }
            None => here.iter().map(|r| r.structure.clone()).collect(),
        };
        if plan.is_none() {
            structure_order(&mut ids);
        } else {
            let mut seen = std::collections::HashSet::new();
            ids.retain(|s| seen.insert(s.clone()));
        }
        let by_structure: BTreeMap<&str, Vec<&FinishedRun>> = ids
            .iter()
            .map(|s| (s.as_str(), here.iter().copied().filter(|r| &r.structure == s).collect()))
            .collect();
        md += &match crate::dose::dose_base(terrain) {
            Some(_) => crate::dose::section(terrain, &every, include_flagged, &results.join(terrain))?,
            None => terrain_section(terrain, &ids, &by_structure, include_flagged, &results.join(terrain))?,
        };
        for s in &ids {
            for r in &by_structure[s.as_str()] {
                let resumed = resumes(&r.dir);
                runs_md += &format!(
                    "| {terrain} | {} | {} | {} | {:.0} | {} | {} |\n",
                    pretty(s),
                    r.seed,
                    r.record.train_env_steps,
                    r.record.train_wall_s,
                    if resumed.is_empty() {
                        "–".to_string()
                    } else {
                        resumed.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
                    },
                    if r.record.machine.is_empty() { "–" } else { &r.record.machine }
                );
            }
        }
    }
    md +=
        &crate::variant::section(&every, &terrains, |s| crate::dose::dose_base(s).is_some(), include_flagged);
    if runs.is_empty() {
        md += "\nNo finished run yet.\n";
    }
    if !missing.is_empty() {
        md += &format!("\nNot finished ({} of the plan's jobs):\n\n", missing.len());
        md += &missing.iter().map(|m| format!("- {m}\n")).collect::<String>();
    }
    Ok(StudyReport { markdown: md, runs: runs_md, missing })
}

/// The iterations a run resumed at (its log's `resume` events).
pub fn resumes(run_dir: &Path) -> Vec<u64> {
    let text = std::fs::read_to_string(run_dir.join("log.jsonl")).unwrap_or_default();
    text.lines()
        .filter(|l| l.contains("\"event\""))
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == "resume")
        .filter_map(|v| v["at_iteration"].as_u64())
        .collect()
}

fn results_of(name: String, runs: &[&FinishedRun]) -> PolicyResults {
    PolicyResults {
        name,
        seeds: runs.iter().map(|r| r.record.results.clone()).collect(),
        seed_ids: runs.iter().map(|r| r.seed).collect(),
    }
}

/// How many checkpoints the runs' figures average, from their records (an evaluation of one
/// checkpoint records none): "3 checkpoints", or the range where the runs differ.
fn averaged_over<'a>(runs: impl Iterator<Item = &'a FinishedRun>) -> String {
    let counts: Vec<usize> = runs.map(|r| r.record.averaged_checkpoints.len().max(1)).collect();
    let (lo, hi) = (counts.iter().min().copied().unwrap_or(1), counts.iter().max().copied().unwrap_or(1));
    match (lo, hi) {
        (1, 1) => "checkpoint".into(),
        (lo, hi) if lo == hi => format!("{lo} checkpoints"),
        (lo, hi) => format!("{lo}–{hi} checkpoints (the runs differ; each record's `averaged_checkpoints`)"),
    }
}

/// The training budgets of a setting's structures, in million environment steps: one figure
/// where every run has it, else each structure's (its runs' range), with the warning that the
/// pairs then compare runs of different budgets.
fn budgets(present: &[&String], by_structure: &BTreeMap<&str, Vec<&FinishedRun>>) -> String {
    let millions = |runs: &[&FinishedRun]| {
        let steps: Vec<u64> = runs.iter().map(|r| r.record.train_env_steps).collect();
        let (lo, hi) = (steps.iter().min().copied().unwrap_or(0), steps.iter().max().copied().unwrap_or(0));
        let m = |s: u64| if s >= 1_000_000 { format!("{:.1} M", s as f64 / 1e6) } else { s.to_string() };
        if lo == hi { m(lo) } else { format!("{}–{}", m(lo), m(hi)) }
    };
    let each: Vec<(String, String)> =
        present.iter().map(|s| (pretty(s), millions(&by_structure[s.as_str()]))).collect();
    if each.iter().all(|(_, b)| *b == each[0].1) {
        return format!("Training: {} environment steps a run.", each[0].1);
    }
    let list: Vec<String> = each.iter().map(|(s, b)| format!("{s} {b}")).collect();
    format!(
        "Training (environment steps a run): {}. The budgets differ: a pair below compares runs trained for different budgets.",
        list.join("; ")
    )
}

/// One terrain's part of the report.
fn terrain_section(
    terrain: &str,
    ids: &[String],
    by_structure: &BTreeMap<&str, Vec<&FinishedRun>>,
    include_flagged: bool,
    plot_dir: &Path,
) -> Result<String> {
    let present: Vec<&String> = ids.iter().filter(|s| !by_structure[s.as_str()].is_empty()).collect();
    let Some(first) = present.first().map(|s| &by_structure[s.as_str()][0].record) else {
        return Ok(String::new());
    };
    let protocol = &first.protocol;
    let speeds = &protocol.speeds;
    let first_run = by_structure[present[0].as_str()][0];
    for s in &present {
        for r in &by_structure[s.as_str()] {
            if !crate::variant::evaluated_alike(first_run, r) {
                return Err(Error::Study(format!(
                    "{}: evaluated with another protocol than {} (or its record lacks a speed's result)",
                    r.dir.display(),
                    first_run.dir.display()
                )));
            }
        }
    }
    let all: Vec<PolicyResults> =
        present.iter().map(|s| results_of(pretty(s), &by_structure[s.as_str()])).collect();
    let seeds_of =
        |s: &str| by_structure[s].iter().map(|r| r.seed.to_string()).collect::<Vec<_>>().join(", ");
    let title = setting_title(terrain);
    let mut md = format!(
        "\n## {title}\n\n{}\nEvaluation: {} worlds at {:?} m/s, settle {} s, measure {} s, domain randomisation off; each run's figures are the mean over its last {}. Seeds: {}.\n\nCost of Transport (Σ|τ q̇| over m g v with the measured speed) and velocity RMSE (rad/s; v_x in m/s), mean ± sd over seeds:\n\n",
        budgets(&present, by_structure),
        protocol.worlds,
        speeds,
        protocol.settle_s,
        protocol.measure_s,
        averaged_over(present.iter().flat_map(|s| by_structure[s.as_str()].iter().copied())),
        present.iter().map(|s| format!("{} {}", pretty(s), seeds_of(s))).collect::<Vec<_>>().join("; ")
    );
    md += &table(speeds, &all);
    md += &format!(
        "\nThe reward per control step as each structure's runs applied it (their `config.toml`):\n\n{}",
        reward_table(&present, by_structure)
    );
    let tiles = tile_table(speeds, &all);
    if !tiles.is_empty() {
        md += &format!(
            "\nThe same per tile type and level (evaluation terrain seed {}; each step counted on the tile its world stood on, a fall where it happened), so that an average over easy tiles cannot hide a failure on stairs:\n\n{tiles}",
            protocol.rough_terrain_seed
        );
    }
    for with in &present {
        let Some(base) = baseline_of(with) else { continue };
        let Some(b) = by_structure.get(base).filter(|b| !b.is_empty()) else { continue };
        // Paired by seed: only seeds both runs have.
        let w = &by_structure[with.as_str()];
        let common: Vec<u64> = w.iter().map(|r| r.seed).filter(|k| b.iter().any(|r| r.seed == *k)).collect();
        if common.is_empty() {
            continue;
        }
        let pick = |runs: &[&FinishedRun], name: String| {
            let kept: Vec<&FinishedRun> =
                common.iter().filter_map(|k| runs.iter().find(|r| r.seed == *k).copied()).collect();
            results_of(name, &kept)
        };
        md += "\n";
        md += &change(speeds, &pick(b, pretty(base)), &pick(w, pretty(with)), include_flagged);
    }
    md += "\nPower and mean |τ| per joint, means over seeds:\n\n";
    md += &power_table(speeds, &all, &first.joints);
    md += &extra_sections(speeds, &present, by_structure, include_flagged, &first.joints);
    md += &xi_table(speeds, &all, &first.feet);
    md += &phase_table(speeds, &all, &first.feet);
    md += &crate::variant::discriminator_table(&present, by_structure);
    std::fs::create_dir_all(plot_dir).map_err(Error::io("create", plot_dir))?;
    let named: Vec<(String, Vec<SpeedResult>)> =
        all.iter().map(|p| (p.name.clone(), p.seeds[0].clone())).collect();
    plots(plot_dir, protocol.measure_s, &first.feet, &named)?;
    seed_points(&plot_dir.join("seeds_cot.png"), speeds, &all)?;
    md += &format!(
        "\nPlots, next to this report: `{terrain}/seeds_cot.png` (every seed's CoT per speed), `{terrain}/power_over_time.png`, `{terrain}/cot_per_speed.png`, `{terrain}/xi_gait.png` (first seed of each).\n"
    );
    Ok(md)
}

/// Each structure's reward as its runs' configs apply it ([`ExperimentConfig::reward_formula`]);
/// a structure whose seeds differ in it gets a row per formula, with its seeds.
fn reward_table(present: &[&String], by_structure: &BTreeMap<&str, Vec<&FinishedRun>>) -> String {
    let mut md = String::from("| policy | reward per control step |\n|---|---|\n");
    for s in present {
        let mut formulas: Vec<(String, Vec<String>)> = Vec::new();
        for r in &by_structure[s.as_str()] {
            let f =
                r.config.as_ref().map_or("(its config.toml cannot be read)".into(), |c| c.reward_formula());
            match formulas.iter_mut().find(|(g, _)| *g == f) {
                Some((_, seeds)) => seeds.push(r.seed.to_string()),
                None => formulas.push((f, vec![r.seed.to_string()])),
            }
        }
        let several = formulas.len() > 1;
        for (f, seeds) in &formulas {
            let who = if several { format!("{}, seeds {}", pretty(s), seeds.join(", ")) } else { pretty(s) };
            md += &format!("| {who} | {f} |\n");
        }
    }
    md
}

/// A table of several policies' results, and a line on one pair (base, with IMF).
type TableOf<'a> = Box<dyn Fn(&[PolicyResults]) -> String + 'a>;
type PairLine<'a> = Box<dyn Fn(&PolicyResults, &PolicyResults) -> String + 'a>;

/// Figures the evaluation measures beyond the recorded ones: per structure whose runs all have
/// them (`EvalRecord::results_with`: new runs' own results, older runs' final policies), a table and each pair's
/// change with the same statistics as the mechanical CoT.
struct ExtraFigures<'a> {
    /// Whether a result carries the figures.
    has: fn(&SpeedResult) -> bool,
    heading: String,
    table: TableOf<'a>,
    columns: Vec<(String, Column)>,
    /// A line per pair after its change (base, with IMF).
    per_pair: Option<PairLine<'a>>,
}

fn extra_section(
    present: &[&String],
    by_structure: &BTreeMap<&str, Vec<&FinishedRun>>,
    include_flagged: bool,
    extra: &ExtraFigures,
) -> String {
    let of = |s: &str, seeds: Option<&[u64]>| -> Option<PolicyResults> {
        let runs: Vec<&FinishedRun> = by_structure
            .get(s)?
            .iter()
            .filter(|r| seeds.is_none_or(|k| k.contains(&r.seed)))
            .copied()
            .collect();
        let results: Option<Vec<Vec<SpeedResult>>> =
            runs.iter().map(|r| r.record.results_with(extra.has).map(<[SpeedResult]>::to_vec)).collect();
        Some(PolicyResults {
            name: pretty(s),
            seeds: results?,
            seed_ids: runs.iter().map(|r| r.seed).collect(),
        })
    };
    let all: Vec<PolicyResults> = present.iter().filter_map(|s| of(s, None)).collect();
    if all.is_empty() {
        return String::new();
    }
    let later: Vec<(&str, f64)> = present
        .iter()
        .flat_map(|s| by_structure[s.as_str()].iter())
        .filter(|r| !r.record.results.iter().all(extra.has))
        .filter_map(|r| {
            r.record.final_policy.as_ref().map(|f| (f.machine.as_str(), f.max_relative_difference))
        })
        .collect();
    let mut md = format!("\n{}\n\n", extra.heading);
    if !later.is_empty() {
        let mut machines: Vec<&str> = later.iter().map(|(m, _)| *m).collect();
        machines.dedup();
        let (lo, hi) =
            later.iter().fold((f64::INFINITY, 0.0_f64), |(lo, hi), (_, d)| (lo.min(*d), hi.max(*d)));
        md += &format!(
            "{} recorded before these figures were measured: those of its final policy (`policy.safetensors`), evaluated later with the same protocol on {}; its mechanical figures differ from the final checkpoint's record by at most {lo:.1e} to {hi:.1e} (relative, per run).\n\n",
            if later.len() == 1 { "1 run".to_string() } else { format!("{} runs", later.len()) },
            machines.join(", ")
        );
    }
    md += &(extra.table)(&all);
    for with in present {
        let Some(base) = baseline_of(with) else { continue };
        let (Some(w), Some(b)) = (by_structure.get(with.as_str()), by_structure.get(base)) else { continue };
        let common: Vec<u64> = w.iter().map(|r| r.seed).filter(|k| b.iter().any(|r| r.seed == *k)).collect();
        if let (false, Some(bp), Some(wp)) =
            (common.is_empty(), of(base, Some(&common)), of(with, Some(&common)))
        {
            md += "\n";
            md += &change_on(&extra.columns, &bp, &wp, include_flagged);
            if let Some(f) = &extra.per_pair {
                md += &f(&bp, &wp);
            }
        }
    }
    md
}

/// The servos' supply and the touchdowns, where the runs have them.
fn extra_sections(
    speeds: &[f64],
    present: &[&String],
    by_structure: &BTreeMap<&str, Vec<&FinishedRun>>,
    include_flagged: bool,
    joints: &[String],
) -> String {
    let electrical = ExtraFigures {
        has: |r| r.electrical.is_some(),
        heading: "The servos' supply (`sim::servo`: each joint a DC motor from its datasheet, 12 V by default; regeneration not credited), means over seeds:".into(),
        table: Box::new(|all| electrical_table(speeds, all, joints)),
        columns: electrical_columns(speeds),
        per_pair: None,
    };
    let impacts = ExtraFigures {
        has: |r| r.impacts.is_some(),
        heading: "Impacts at touchdown (`sim::impacts`: the kinetic energy a perfectly plastic impact of the foot removes, ½ v⁻ᵀ Λ v⁻ with the joints free and ½ v⁻ᵀ Λ_L v⁻ locked, at the physics step MuJoCo first reports the contact; MuJoCo's normal impulse and kinetic-energy drop over the impact window), means over seeds:".into(),
        table: Box::new(|all| impact_table(speeds, all)),
        columns: impact_columns(speeds),
        per_pair: Some(Box::new(|b, w| impact_cot_correlation(speeds, b, w))),
    };
    let peak = ExtraFigures {
        has: |r| r.peak_power.is_some(),
        heading: "Peak mechanical power (the mean over worlds of each world's largest Σ|τ q̇| over the measured control steps) and the knees' mean |τ|, the paper's power and joint-torque figures; means over seeds:".into(),
        table: Box::new(|all| peak_table(speeds, all, joints)),
        columns: peak_columns(speeds),
        per_pair: None,
    };
    [electrical, impacts, peak]
        .iter()
        .map(|e| extra_section(present, by_structure, include_flagged, e))
        .collect()
}

/// Mean ξ per foot (in the order of `feet`) at each speed, mean over seeds.
fn xi_table(speeds: &[f64], all: &[PolicyResults], feet: &[String]) -> String {
    let nf = all.iter().flat_map(|p| p.seeds.iter().flat_map(|sd| sd.iter().map(|r| r.mean_xi.len()))).max();
    let names: Vec<String> = (0..nf.unwrap_or(0)).map(|k| crate::evaluation::foot_label(feet, k)).collect();
    let mut s = format!(
        "\nMean ξ per foot over worlds and measured steps ({}), mean over seeds:\n\n| policy | ",
        names.join(" / ")
    );
    s += &speeds.iter().map(|v| format!("{v} m/s")).collect::<Vec<_>>().join(" | ");
    s += &format!(" |\n|---|{}\n", "---|".repeat(speeds.len()));
    for p in all {
        let cells: Vec<String> = (0..speeds.len())
            .map(|k| {
                let feet = p.seeds.iter().map(|sd| sd[k].mean_xi.len()).min().unwrap_or(0);
                (0..feet)
                    .map(|f| {
                        let v: Vec<f64> = p.seeds.iter().map(|sd| sd[k].mean_xi[f]).collect();
                        format!("{:.3}", crate::stats::mean(&v))
                    })
                    .collect::<Vec<_>>()
                    .join(" / ")
            })
            .collect();
        s += &format!("| {} | {} |\n", p.name, cells.join(" | "));
    }
    s
}

/// ξ per foot by gait phase — stance, swing, touchdown — and the duty factor, per policy and
/// speed, means over seeds (left out when no run recorded them).
fn phase_table(speeds: &[f64], all: &[PolicyResults], feet: &[String]) -> String {
    let recorded =
        |p: &PolicyResults| p.seeds.iter().all(|sd| sd.iter().all(|r| !r.mean_xi_touchdown.is_empty()));
    if !all.iter().all(recorded) {
        return String::new();
    }
    let nf = all[0].seeds[0][0].mean_xi_touchdown.len();
    let mut s = String::from(
        "\nξ by gait phase, per foot: stance / swing / touchdown (the first step of a contact), and the duty factor; means over worlds, steps and seeds:\n\n| policy | speed |",
    );
    for f in 0..nf {
        s += &format!(" {} |", crate::evaluation::foot_label(feet, f));
    }
    s += &format!("\n|---|---|{}\n", "---|".repeat(nf));
    for p in all {
        for (k, v) in speeds.iter().enumerate() {
            let v = crate::report::speed_cell(p, k, *v);
            let m = |f: &dyn Fn(&SpeedResult) -> f64| p.seed_mean(k, f);
            let cells: Vec<String> = (0..nf)
                .map(|f| {
                    format!(
                        "{:.3} / {:.3} / {:.3}, duty {:.2}",
                        m(&|r| r.mean_xi_stance[f]),
                        m(&|r| r.mean_xi_swing[f]),
                        m(&|r| r.mean_xi_touchdown[f]),
                        m(&|r| r.duty_factor[f])
                    )
                })
                .collect();
            s += &format!("| {} | {v} | {} |\n", p.name, cells.join(" | "));
        }
    }
    s.push_str(crate::report::flagged_rows_note(&s));
    s
}

/// Evaluates again, with its own recorded protocol, every finished run under `results` whose
/// checkpoints are still there (they are not committed), so that its record gains what the
/// evaluation measures now; returns one line per run saying what was done.
pub fn reevaluate(results: &Path) -> Result<Vec<String>> {
    let mut done = Vec::new();
    for run in finished_runs(results)? {
        let protocol = run.record.protocol.clone();
        let have = crate::run::checkpoints(&run.dir).len();
        if have < protocol.last_checkpoints.max(1) {
            done.push(format!("{}: kept as recorded ({have} checkpoints here)", run.dir.display()));
            continue;
        }
        eval_run(&run.dir, &protocol)?;
        done.push(format!("{}: evaluated again", run.dir.display()));
    }
    Ok(done)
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
                .flat_map(|k| p.values(Column::Cot(k)).into_iter().map(move |c| (speeds[k] + dx, c)))
                .collect();
            Series {
                name: format!("{} ({} seeds)", p.name, p.seeds.len()),
                points,
                markers: true,
                ..Default::default()
            }
        })
        .collect();
    panels(path, "Cost of Transport of every seed", "commanded speed [m/s]", &[("CoT", series)])
}

/// Runs every job of `jobs` that has not finished, in order, then writes `report.md` and
/// `runs.md` into `out` and returns the report.
pub fn reproduce(
    jobs: &[Job],
    out: &Path,
    include_flagged: bool,
    progress: bool,
    parallel: usize,
) -> Result<StudyReport> {
    run_jobs(jobs, parallel, progress)?;
    write_report(out, Some(jobs), include_flagged)
}

/// Runs the jobs on this machine, `parallel` at a time in plan order, each on as many threads as
/// its plan line gives (`cores`: its learner's and its worlds'). A failed job (another process
/// training its run, a bad config) is named on stderr when it fails, the others go on, and the
/// error names every job that failed. Progress bars are drawn one at a time only. A job's
/// figures do not depend on what runs beside it or on its thread count: the same config and
/// seed give the same numbers.
pub fn run_jobs(jobs: &[Job], parallel: usize, progress: bool) -> Result<()> {
    let progress = progress && parallel <= 1;
    let parallel = parallel.max(1);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failed = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..parallel.min(jobs.len()) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(job) = jobs.get(k) else { break };
                    if let Err(e) = run_named(job, progress) {
                        eprintln!("{e}");
                        failed.lock().unwrap_or_else(|p| p.into_inner()).push(k);
                    }
                }
            });
        }
    });
    let mut failed = failed.into_inner().unwrap_or_else(|p| p.into_inner());
    if failed.is_empty() {
        return Ok(());
    }
    failed.sort_unstable();
    let names: Vec<String> = failed.iter().map(|&k| jobs[k].name()).collect();
    Err(Error::Study(format!(
        "{} of {} jobs failed (each said why above): {}",
        failed.len(),
        jobs.len(),
        names.join(", ")
    )))
}

/// [`run_job`], its error naming the job.
fn run_named(job: &Job, progress: bool) -> Result<EvalRecord> {
    run_job(job, progress).map_err(|e| Error::Job { job: job.name(), cause: Box::new(e) })
}

/// Joins the report from `results` (with a plan: its jobs, the missing ones listed) and writes
/// `report.md` and `runs.md` there.
pub fn write_report(results: &Path, plan: Option<&[Job]>, include_flagged: bool) -> Result<StudyReport> {
    let r = report(results, plan, include_flagged)?;
    std::fs::create_dir_all(results).map_err(Error::io("create", results))?;
    sim::write_atomic(&results.join("report.md"), &r.markdown)?;
    sim::write_atomic(&results.join("runs.md"), &r.runs)?;
    Ok(r)
}

/// A finished run's shipped policy evaluated again, against the evaluation recorded for its
/// final checkpoint.
#[derive(Debug, Clone)]
pub struct Verification {
    pub recorded_cot: Vec<f64>,
    pub live_cot: Vec<f64>,
    /// The largest relative difference over speeds of CoT, measured speed, power and RMSEs.
    pub max_relative_difference: f64,
}

/// Evaluates `run`'s `policy.safetensors` with the protocol its final checkpoint was
/// evaluated with and compares the two. Same machine, same build: the same numbers. None where
/// the run folder ships no policy (the runs trained on the CC BY-NC dog clips).
pub fn verify_run(run: &FinishedRun) -> Result<Option<Verification>> {
    if !run.dir.join("policy.safetensors").is_file() {
        return Ok(None);
    }
    let (recorded, live, max_relative_difference) = evaluate_final(run)?;
    let cot = |r: &[SpeedResult]| r.iter().map(|s| s.cost_of_transport).collect();
    Ok(Some(Verification {
        recorded_cot: cot(&recorded.results),
        live_cot: cot(&live.results),
        max_relative_difference,
    }))
}

/// `run`'s final policy evaluated now, with the evaluation recorded for its final checkpoint
/// and the largest relative difference between them (CoT, measured speed, Σ|τ q̇|, RMSEs).
fn evaluate_final(run: &FinishedRun) -> Result<(EvalRecord, EvalRecord, f64)> {
    let policy = run.dir.join("policy.safetensors");
    if !policy.is_file() {
        return Err(Error::Study(format!(
            "{}: missing (the run's final actor; `imfloco export --checkpoint C --out {}` writes it)",
            policy.display(),
            policy.display()
        )));
    }
    let recorded = match run.record.averaged_checkpoints.last().and_then(|c| c.file_stem()) {
        Some(stem) => {
            let path = run.dir.join("eval").join(stem).join("eval.json");
            read_record(&path)?.ok_or_else(|| Error::Study(format!("{}: missing", path.display())))?
        }
        None => run.record.clone(),
    };
    let live = evaluate_policy(&policy, Some(recorded.terrain), &recorded.protocol)?;
    let max_relative_difference = recorded
        .results
        .iter()
        .zip(&live.results)
        .flat_map(|(a, b)| {
            [
                relative_difference(a.cost_of_transport, b.cost_of_transport),
                relative_difference(a.mean_speed, b.mean_speed),
                relative_difference(a.power_abs, b.power_abs),
            ]
            .into_iter()
            .chain(a.rmse.iter().zip(&b.rmse).map(|(x, y)| relative_difference(*x, *y)))
        })
        .fold(if recorded.results.len() == live.results.len() { 0.0 } else { f64::INFINITY }, f64::max);
    Ok((recorded, live, max_relative_difference))
}

/// |a − b| over the larger magnitude; 0 where they are equal or both NaN (a figure with no
/// value, e.g. the CoT of a policy that stood still), infinite where only one is NaN, so that
/// `f64::max` over a record's figures cannot pass over a figure that appeared or vanished.
fn relative_difference(a: f64, b: f64) -> f64 {
    match (a.is_nan(), b.is_nan()) {
        (true, true) => 0.0,
        (true, false) | (false, true) => f64::INFINITY,
        _ if a == b => 0.0,
        _ => (a - b).abs() / a.abs().max(b.abs()),
    }
}

/// Gives every finished run under `results` whose record lacks figures the evaluation
/// measures now (the servos', `sim::servo`; the touchdowns', `sim::impacts`; the peak power;
/// its checkpoints not committed) its final policy's evaluation (none for a run that ships no
/// policy): the record gains `final_policy`, its
/// recorded figures unchanged; `eval.json` and `eval.md` are written again. Returns one line
/// per run.
pub fn add_final_policy(results: &Path) -> Result<Vec<String>> {
    let mut done = Vec::new();
    for run in finished_runs(results)? {
        if run.record.electrical_results().is_some()
            && run.record.impact_results().is_some()
            && run.record.results_with(|s| s.peak_power.is_some()).is_some()
        {
            done.push(format!("{}: has every figure", run.dir.display()));
            continue;
        }
        if !run.dir.join("policy.safetensors").is_file() {
            // The runs trained on the CC BY-NC dog clips ship no policy: what their record
            // lacks stays unmeasured.
            done.push(format!(
                "{}: no policy.safetensors, figures measured later left out",
                run.dir.display()
            ));
            continue;
        }
        let (_, live, max_relative_difference) = evaluate_final(&run)?;
        let mut record = run.record.clone();
        // The figures, not the traces: the record's own traces already show the gait.
        let results = live
            .results
            .into_iter()
            .map(|r| SpeedResult { power_trace: Vec::new(), xi_trace: Vec::new(), ..r })
            .collect();
        record.final_policy = Some(FinalPolicyEval {
            policy: run.dir.join("policy.safetensors"),
            machine: live.machine,
            results,
            max_relative_difference,
        });
        write_record(&record, &run.dir.join("eval"), false)?;
        done.push(format!(
            "{}: final policy evaluated (mechanical figures within {max_relative_difference:.1e} of the record)",
            run.dir.display()
        ));
    }
    Ok(done)
}

#[cfg(test)]
mod tests {
    use super::relative_difference;

    #[test]
    fn a_figure_that_turned_nan_is_a_difference_not_none() {
        assert_eq!(relative_difference(2.0, 2.0), 0.0);
        assert!((relative_difference(2.0, 1.5) - 0.25).abs() < 1e-15);
        assert_eq!(relative_difference(f64::NAN, f64::NAN), 0.0);
        assert_eq!(relative_difference(f64::NAN, 1.0), f64::INFINITY);
        assert_eq!(relative_difference(1.0, f64::NAN), f64::INFINITY);
        // Folded as the final-policy check folds its figures: the NaN one is not passed over.
        let largest = [0.0, relative_difference(1.0, f64::NAN), 0.1].into_iter().fold(0.0, f64::max);
        assert_eq!(largest, f64::INFINITY);
    }
}
