//! Evaluation runs: the paper's protocol (`experiment::protocol`) on a checkpoint or a shipped policy,
//! written as `eval.json`, `eval.md` and plots; a run's figures averaged over its last
//! checkpoints; the actor exported as ONNX or as a weights-only policy file.

use crate::plot::{Series, panels};
use crate::protocol::{EvalConfig, SpeedResult, average_results, evaluate};
use crate::report::{PolicyResults, electrical_table, impact_table, power_table, table, tile_table};
use crate::run::checkpoints;
use crate::trainer::load_policy;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use sim::TerrainKind;
use std::path::{Path, PathBuf};

/// What `eval` writes as JSON.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalRecord {
    pub checkpoint: PathBuf,
    pub terrain: TerrainKind,
    pub protocol: EvalConfig,
    pub joints: Vec<String>,
    /// The robot's feet, in the order of the per-foot figures (ξ, touchdowns); empty in
    /// records written before it was recorded (`study::finished_runs` reads them from the
    /// run's config).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub feet: Vec<String>,
    pub results: Vec<SpeedResult>,
    /// Training budget of the checkpoint: environment steps and wall seconds (NaN, JSON
    /// `null`, for a policy file, which carries no training log).
    pub train_env_steps: u64,
    #[serde(deserialize_with = "crate::protocol::f64_or_nan")]
    pub train_wall_s: f64,
    /// The checkpoints whose evaluations `results` averages (empty: `checkpoint` alone).
    #[serde(default)]
    pub averaged_checkpoints: Vec<PathBuf>,
    /// The machine that evaluated it (`crate::machine`), where recorded.
    #[serde(default)]
    pub machine: String,
    /// A record written before the servos' model existed, whose checkpoints are gone: its
    /// shipped final policy evaluated later with the same protocol (`study::add_final_policy`), for
    /// the figures `results` lacks. `results` stays as recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_policy: Option<FinalPolicyEval>,
}

/// A run's `policy.safetensors` evaluated after the run, on `machine`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FinalPolicyEval {
    pub policy: PathBuf,
    pub machine: String,
    pub results: Vec<SpeedResult>,
    /// The largest relative difference of its CoT, measured speed, Σ|τ q̇| and RMSEs from the
    /// evaluation recorded for the run's final checkpoint (0 on the machine that recorded it).
    pub max_relative_difference: f64,
}

impl EvalRecord {
    /// The results that carry the servos' figures: `results`, or the final policy's.
    pub fn electrical_results(&self) -> Option<&[SpeedResult]> {
        self.results_with(|s| s.electrical.is_some())
    }

    /// The results that carry the touchdowns' figures: `results`, or the final policy's.
    pub fn impact_results(&self) -> Option<&[SpeedResult]> {
        self.results_with(|s| s.impacts.is_some())
    }

    /// The results whose every speed satisfies `has`: `results`, or the final policy's.
    pub fn results_with(&self, has: impl Fn(&SpeedResult) -> bool) -> Option<&[SpeedResult]> {
        let all =
            |r: &[SpeedResult]| r.len() == self.protocol.speeds.len() && !r.is_empty() && r.iter().all(&has);
        if all(&self.results) {
            return Some(&self.results);
        }
        self.final_policy.as_ref().map(|f| f.results.as_slice()).filter(|r| all(r))
    }
}

/// A record as the JSON `eval.json` holds.
pub fn record_json(record: &EvalRecord) -> Result<String> {
    serde_json::to_string_pretty(record).map_err(Error::json)
}

/// `imfloco export` and `imfloco.export_onnx`: the actor of `checkpoint` by `out`'s extension —
/// `.onnx` (with its observation normaliser and deployment metadata) or `.safetensors` (a
/// weights-only policy file) — refusing to write onto its input or another extension. Returns
/// a line saying what was written.
pub fn export(checkpoint: &Path, out: &Path) -> Result<String> {
    let same =
        |a: &Path, b: &Path| a.canonicalize().ok().zip(b.canonicalize().ok()).is_some_and(|(a, b)| a == b);
    if same(checkpoint, out) {
        return Err(Error::Usage(format!(
            "--out {}: is the checkpoint being exported; choose another file",
            out.display()
        )));
    }
    match out.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "safetensors" => {
            learn::runner::save_policy(checkpoint, out)?;
            Ok(format!("{}: actor, log σ and observation normaliser, weights only", out.display()))
        }
        "onnx" => {
            let sizes = export_onnx(checkpoint, out)?;
            Ok(format!("{}: actor {sizes:?} with its observation normaliser", out.display()))
        }
        ext => Err(Error::Usage(format!(
            "--out {}: export writes ONNX (.onnx) or a weights-only policy (.safetensors), not '.{ext}'",
            out.display()
        ))),
    }
}

/// Writes the actor of `checkpoint` with its observation normaliser as ONNX (atomically);
/// returns the actor's layer sizes.
pub fn export_onnx(checkpoint: &Path, out: &Path) -> Result<Vec<usize>> {
    let (policy, cfg) = load_policy(checkpoint)?;
    let metadata = task::deployment::deployment_metadata(&cfg.task)?;
    let bytes = learn::onnx::export_actor(&policy, &metadata);
    sim::write_atomic(out, bytes)?;
    Ok(policy.actor.sizes.clone())
}

fn checkpoint_meta(path: &Path) -> (u64, f64) {
    let read = || -> Option<(u64, f64)> {
        let m = learn::runner::TensorFile::open(path).ok()?.meta;
        Some((m.get("env_steps")?.parse().ok()?, m.get("wall_s")?.parse().ok()?))
    };
    read().unwrap_or((0, f64::NAN))
}

/// Evaluates one checkpoint or policy file with `protocol` (on `terrain`, default the one it
/// trained on); writes nothing.
pub fn evaluate_policy(
    checkpoint: &Path,
    terrain: Option<TerrainKind>,
    protocol: &EvalConfig,
) -> Result<EvalRecord> {
    evaluate_policy_with(checkpoint, terrain, |_| protocol.clone())
}

/// [`evaluate_policy`] with the protocol `protocol` makes of the policy's own config's
/// (`[eval]`; the paper's where the config has none): what `imfloco eval` and
/// `imfloco.evaluate` run, their options over the policy's protocol.
pub fn evaluate_policy_with(
    checkpoint: &Path,
    terrain: Option<TerrainKind>,
    protocol: impl FnOnce(&EvalConfig) -> EvalConfig,
) -> Result<EvalRecord> {
    let (mut policy, cfg) = load_policy(checkpoint)?;
    let protocol = &protocol(&cfg.eval);
    protocol.validate()?;
    let mut task = cfg.task.clone();
    if let Some(t) = terrain {
        task.terrain.kind = t;
    }
    let results = evaluate(&mut policy, &task, protocol)?;
    let robot = robot_of(&task)?;
    let joints = robot.actuators.iter().map(|&j| robot.joints[j].name.clone()).collect();
    let feet = robot.feet.iter().map(|f| f.name.clone()).collect();
    let (train_env_steps, train_wall_s) = checkpoint_meta(checkpoint);
    Ok(EvalRecord {
        checkpoint: checkpoint.to_path_buf(),
        terrain: task.terrain.kind,
        protocol: protocol.clone(),
        joints,
        feet,
        results,
        train_env_steps,
        train_wall_s,
        averaged_checkpoints: Vec::new(),
        machine: crate::machine(),
        final_policy: None,
    })
}

/// The task's robot with the feet its config names (the environment's), as evaluated.
pub(crate) fn robot_of(task: &task::TaskConfig) -> Result<sim::Robot> {
    Ok(sim::Robot::load(&task.robot.model, &task.robot.options())?)
}

/// Evaluates one checkpoint and writes `eval.json`, `eval.md` and plots into `out`.
pub fn eval_checkpoint(
    checkpoint: &Path,
    terrain: Option<TerrainKind>,
    protocol: &EvalConfig,
    out: &Path,
) -> Result<EvalRecord> {
    eval_checkpoint_with(checkpoint, terrain, |_| protocol.clone(), out)
}

/// [`eval_checkpoint`] with the protocol made of the policy's own ([`evaluate_policy_with`]).
pub fn eval_checkpoint_with(
    checkpoint: &Path,
    terrain: Option<TerrainKind>,
    protocol: impl FnOnce(&EvalConfig) -> EvalConfig,
    out: &Path,
) -> Result<EvalRecord> {
    let record = evaluate_policy_with(checkpoint, terrain, protocol)?;
    write_record(&record, out, true)?;
    Ok(record)
}

/// Evaluates the last `protocol.last_checkpoints` checkpoints of the run in `dir` (each into
/// `dir/eval/<checkpoint>/`) and writes their mean into `dir/eval/eval.json` and `eval.md`.
pub fn eval_run(dir: &Path, protocol: &EvalConfig) -> Result<EvalRecord> {
    let all = checkpoints(dir);
    let k = protocol.last_checkpoints.max(1).min(all.len());
    if k == 0 {
        return Err(Error::Run(format!("{}: no checkpoint to evaluate", dir.join("checkpoints").display())));
    }
    let mut records = Vec::new();
    for ckpt in &all[all.len() - k..] {
        let stem = ckpt.file_stem().and_then(|s| s.to_str()).unwrap_or("checkpoint");
        // Each checkpoint's own figures (eval.json, eval.md); the plots only for their mean.
        let record = evaluate_policy(ckpt, None, protocol)?;
        write_record(&record, &dir.join("eval").join(stem), false)?;
        records.push(record);
    }
    let evals: Vec<Vec<SpeedResult>> = records.iter().map(|r| r.results.clone()).collect();
    let last =
        records.pop().ok_or_else(|| Error::Run(format!("{}: no checkpoint evaluated", dir.display())))?;
    let record = EvalRecord {
        results: average_results(&evals),
        averaged_checkpoints: all[all.len() - k..].to_vec(),
        ..last
    };
    write_record(&record, &dir.join("eval"), true)?;
    Ok(record)
}

/// `eval.json`, `eval.md` and (with `with_plots`) the plots of one record into `out`.
pub(crate) fn write_record(record: &EvalRecord, out: &Path, with_plots: bool) -> Result<()> {
    let protocol = &record.protocol;
    std::fs::create_dir_all(out).map_err(Error::io("create", out))?;
    sim::write_atomic(&out.join("eval.json"), &serde_json::to_string_pretty(record).map_err(Error::json)?)?;
    let name = record.checkpoint.display().to_string();
    let policies =
        [PolicyResults { name: name.clone(), seeds: vec![record.results.clone()], seed_ids: vec![] }];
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
    let mut md = format!(
        "# Evaluation of {name}\n\n{:?} ground, {} worlds, settle {} s, measure {} s, seed {}.{averaged}\n\n{}\n{}",
        record.terrain,
        protocol.worlds,
        protocol.settle_s,
        protocol.measure_s,
        protocol.seed,
        table(&protocol.speeds, &policies),
        power_table(&protocol.speeds, &policies, &record.joints)
    );
    let tiles = tile_table(&protocol.speeds, &policies);
    if !tiles.is_empty() {
        md += &format!(
            "\nPer tile type and level (evaluation terrain seed {}; worlds start on every level and column, facing +x):\n\n{tiles}",
            protocol.rough_terrain_seed
        );
    }
    let later = |results: &[SpeedResult]| match &record.final_policy {
        Some(f) if !std::ptr::eq(results, record.results.as_slice()) => format!(
            " of `{}`, evaluated later on {} (its mechanical figures within {:.1e} of the final checkpoint's)",
            f.policy.display(),
            f.machine,
            f.max_relative_difference
        ),
        _ => String::new(),
    };
    let named = |results: &[SpeedResult]| {
        [PolicyResults { name: name.clone(), seeds: vec![results.to_vec()], seed_ids: vec![] }]
    };
    if let Some(results) = record.electrical_results() {
        md += &format!(
            "\nThe servos' supply{} (`sim::servo`, {} V datasheet model):\n\n{}",
            later(results),
            results[0].electrical.as_ref().map_or(f64::NAN, |e| e.supply_voltage),
            electrical_table(&protocol.speeds, &named(results), &record.joints)
        );
    }
    if let Some(results) = record.impact_results() {
        md += &format!(
            "\nImpacts at touchdown{} (`sim::impacts`):\n\n{}",
            later(results),
            impact_table(&protocol.speeds, &named(results))
        );
    }
    sim::write_atomic(&out.join("eval.md"), &md)?;
    if with_plots {
        plots(
            out,
            record.protocol.measure_s,
            &record.feet,
            &[("policy".to_string(), record.results.clone())],
        )?;
    }
    Ok(())
}

/// Power over time (the paper's Fig. 4), CoT per speed, and ξ per foot over a gait cycle, at
/// the median commanded speed (1.5 m/s of the paper's three); `measure_s` is the protocol's
/// measured span, which the traces' control steps cover.
pub(crate) fn plots(
    out: &Path,
    measure_s: f64,
    feet: &[String],
    policies: &[(String, Vec<SpeedResult>)],
) -> Result<()> {
    // The median commanded speed, by value.
    let pick = |rs: &[SpeedResult]| {
        let mut by_speed: Vec<usize> = (0..rs.len()).collect();
        by_speed.sort_by(|&a, &b| rs[a].speed.total_cmp(&rs[b].speed));
        by_speed[rs.len() / 2]
    };
    let dt = |r: &SpeedResult| measure_s / r.power_trace.len().max(1) as f64;
    let power: Vec<Series> = policies
        .iter()
        .map(|(n, rs)| Series {
            name: format!("{n} @ {} m/s", rs[pick(rs)].speed),
            points: {
                let r = &rs[pick(rs)];
                r.power_trace.iter().enumerate().map(|(k, p)| (k as f64 * dt(r), *p)).collect()
            },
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
    let titles: Vec<String> = policies.iter().map(|(name, _)| format!("ξ, {name}")).collect();
    let xi_panels: Vec<(&str, Vec<Series>)> = policies
        .iter()
        .zip(&titles)
        .map(|((_, rs), title)| {
            let r = &rs[pick(rs)];
            let (dt, nfeet) = (dt(r), r.xi_trace.first().map_or(0, |x| x.len()));
            let window = (1.0 / dt).round() as usize;
            let series = (0..nfeet)
                .map(|k| Series {
                    name: foot_label(feet, k),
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
    let speed = policies.first().map_or(f64::NAN, |(_, rs)| rs[pick(rs)].speed);
    panels(
        &out.join("xi_gait.png"),
        &format!("ξ per foot over one second, world 0, {speed} m/s command"),
        "time [s]",
        &xi_panels,
    )
}

/// Foot `k`'s name for a plot or table: the robot's, or "foot k" where the record has none.
pub(crate) fn foot_label(feet: &[String], k: usize) -> String {
    feet.get(k).cloned().unwrap_or_else(|| format!("foot {k}"))
}
