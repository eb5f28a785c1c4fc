//! The IMF weight's dose–response (issue 25, item 3): one reward structure trained at several
//! IMF weights, each weight against the structure's baseline (the same reward without the IMF
//! term), paired by seed.
//!
//! A dose setting is a results folder `<base>_dose/` (e.g. `flat_dose/`) whose runs sit in
//! `w<weight>/seed_<k>/`. A run's weight is read from its `config.toml`
//! (`rewards.weights.imf`), not from its folder's name. The structure the weights vary is the
//! one of the base setting whose runs' config is the same but for the IMF weight and the seed;
//! its own runs are one more weight of the curve, and its baseline (`study::baseline_of`) is
//! weight 0.

use crate::evaluation::EvalRecord;
use crate::plot::{Series, panels};
use crate::protocol::SpeedResult;
use crate::report::{Column, PolicyResults};
use crate::stats::{PairedChange, holm, mean, paired_change, short_cell, t_mean_ci};
use crate::study::{FinishedRun, baseline_of, pretty};
use crate::variant::{evaluated_alike, factors, flat_keys};
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// The base setting of a dose setting: `flat` for `flat_dose`.
pub fn dose_base(setting: &str) -> Option<&str> {
    setting.strip_suffix("_dose").filter(|b| !b.is_empty())
}

/// The IMF weight a run's config gives (0 where the config has no IMF term); None where the
/// run's `config.toml` could not be read.
fn imf_weight(run: &FinishedRun) -> Option<f64> {
    run.config.as_ref().map(|c| c.task.rewards.weights.get("imf").copied().unwrap_or(0.0))
}

/// The key of the IMF weight in a config's flattened TOML ([`flat_keys`]).
const IMF_WEIGHT_KEY: &str = "rewards.weights.imf";

/// Whether two configs differ in nothing but the IMF weight (seeds and threads aside).
fn same_but_weight(a: &BTreeMap<String, String>, b: &BTreeMap<String, String>) -> bool {
    factors(a, b).iter().all(|(k, _, _)| k == IMF_WEIGHT_KEY)
}

/// A run's flattened config; an error naming its `config.toml` where it cannot be read (the
/// dose–response reads every run's weight from it).
fn keys_of(run: &FinishedRun) -> Result<BTreeMap<String, String>> {
    run.config.as_ref().map(flat_keys).ok_or_else(|| {
        Error::Study(format!(
            "{}: cannot be read, and the dose–response needs each run's IMF weight",
            run.dir.join("config.toml").display()
        ))
    })
}

/// One weight of the curve: its runs (seed order).
struct Dose<'a> {
    weight: f64,
    runs: Vec<&'a FinishedRun>,
}

/// A figure of the curve: its name, the column it compares, the results that carry it.
struct Figure {
    name: &'static str,
    column: fn(usize) -> Column,
    results: fn(&EvalRecord) -> Option<&[SpeedResult]>,
}

const CHANGES: [Figure; 3] = [
    Figure { name: "CoT", column: Column::Cot, results: |r| Some(&r.results) },
    Figure { name: "electrical CoT", column: Column::ElectricalCot, results: EvalRecord::electrical_results },
    Figure {
        name: "impact loss per metre",
        column: Column::ImpactPerMetre,
        results: EvalRecord::impact_results,
    },
];

/// The runs' results of one figure; None where a run lacks it.
fn policy(
    name: String,
    runs: &[&FinishedRun],
    results: fn(&EvalRecord) -> Option<&[SpeedResult]>,
) -> Option<PolicyResults> {
    let seeds: Option<Vec<Vec<SpeedResult>>> =
        runs.iter().map(|r| results(&r.record).map(<[SpeedResult]>::to_vec)).collect();
    Some(PolicyResults { name, seeds: seeds?, seed_ids: runs.iter().map(|r| r.seed).collect() })
}

/// A mean over seeds with its 95 % t interval: `0.262 [0.250, 0.274]`.
fn level(v: &[f64]) -> String {
    match t_mean_ci(v, 0.95) {
        Some((lo, hi)) => format!("{:.3} [{lo:.3}, {hi:.3}]", mean(v)),
        None if v.len() == 1 => format!("{:.3} (1 seed)", v[0]),
        None => "–".into(),
    }
}

/// The dose setting's section of the report, and its figure `<plot_dir>/dose_response.png`.
pub fn section(
    setting: &str,
    runs: &[FinishedRun],
    include_flagged: bool,
    plot_dir: &Path,
) -> Result<String> {
    let Some(base) = dose_base(setting) else { return Ok(String::new()) };
    let here: Vec<&FinishedRun> = runs.iter().filter(|r| r.terrain == setting).collect();
    let Some(first) = here.first() else { return Ok(String::new()) };
    let mut md = format!("\n## {base} ground, the IMF weight's dose–response ({setting})\n\n");
    let key = keys_of(first)?;
    for r in &here {
        if !same_but_weight(&key, &keys_of(r)?) {
            return Err(Error::Study(format!(
                "{}: its config differs from {}'s in more than the IMF weight and the seed",
                r.dir.display(),
                first.dir.display()
            )));
        }
    }
    let mut doses: Vec<Dose> = Vec::new();
    for r in &here {
        let w = imf_weight(r).unwrap_or(f64::NAN);
        match doses.iter_mut().find(|d| d.weight == w) {
            Some(d) => d.runs.push(r),
            None => doses.push(Dose { weight: w, runs: vec![r] }),
        }
    }
    // The base setting's structure with the same config but for the weight: one more weight, and
    // its baseline.
    let of_base = |s: &str| -> Vec<&FinishedRun> {
        runs.iter().filter(|r| r.terrain == base && r.structure == s).collect()
    };
    // Candidates: an IMF structure (a weight above 0, a baseline to compare with).
    let structure = runs
        .iter()
        .filter(|r| r.terrain == base && baseline_of(&r.structure).is_some())
        .filter(|r| imf_weight(r).is_some_and(|w| w > 0.0))
        .find(|r| r.config.as_ref().is_some_and(|c| same_but_weight(&key, &flat_keys(c))))
        .map(|r| r.structure.clone());
    let Some(structure) = structure else {
        return Ok(md
            + &format!(
                "No structure of `{base}/` has these runs' config but for the IMF weight and the seed: no baseline to compare with.\n"
            ));
    };
    let own = of_base(&structure);
    let own_weight = own.first().and_then(|r| imf_weight(r));
    if let Some(w) = own_weight
        && !doses.iter().any(|d| d.weight == w)
    {
        doses.push(Dose { weight: w, runs: own });
    }
    doses.sort_by(|a, b| a.weight.total_cmp(&b.weight));
    let Some(base_name) = baseline_of(&structure) else {
        return Ok(md + &format!("{}: no baseline structure.\n", pretty(&structure)));
    };
    let baseline = of_base(base_name);
    if baseline.is_empty() {
        return Ok(md + &format!("No finished run of `{base}/{base_name}` to compare with.\n"));
    }
    let speeds: Vec<f64> = first.record.protocol.speeds.clone();
    let every = || baseline.iter().chain(doses.iter().flat_map(|d| &d.runs));
    if let Some(odd) = every().find(|r| !evaluated_alike(first, r)) {
        return Err(Error::Study(format!(
            "{}: evaluated with another protocol than {}",
            odd.dir.display(),
            first.dir.display()
        )));
    }
    // Runs recorded before the servos' and impacts' figures: those are their final policy's.
    let lacks =
        |r: &FinishedRun| !r.record.results.iter().all(|s| s.electrical.is_some() && s.impacts.is_some());
    let later = every().filter(|r| lacks(r) && r.record.final_policy.is_some());
    let later: Vec<String> =
        later.map(|r| format!("`{}/{}` seed {}", r.terrain, r.structure, r.seed)).collect();
    let _ = write!(
        md,
        "{} at IMF weights {}, each against {} (weight 0, `{base}/{base_name}`), paired by seed over the seeds both have ({}); weight {} is `{base}/{structure}`. Evaluation as in the `{base}` section. A change's cell: mean [95 % Student-t CI] over seeds, and the paired t-test's p-value, Holm-adjusted over the column's cells (every weight and speed). ξ is the mean over feet and measured steps; ξ and v_x RMSE are levels: mean [95 % t CI] over seeds.\n\n",
        pretty(&structure),
        doses.iter().map(|d| d.weight.to_string()).collect::<Vec<_>>().join(", "),
        pretty(base_name),
        doses
            .iter()
            .map(|d| format!("{}: seeds {}", d.weight, seeds(&d.runs)))
            .collect::<Vec<_>>()
            .join("; "),
        own_weight.map_or("–".into(), |w| w.to_string()),
    );
    if !later.is_empty() {
        let _ = write!(
            md,
            "The electrical and impact figures of runs recorded before those figures were measured ({}) are their final policy's, evaluated later with the same protocol; every other figure is the mean over the run's last checkpoints.\n\n",
            later.join(", ")
        );
    }
    // Per figure: the paired change of each (weight, speed), Holm over the figure's cells.
    let changes: Vec<Vec<Vec<Option<PairedChange>>>> = CHANGES
        .iter()
        .map(|f| {
            doses
                .iter()
                .map(|d| {
                    (0..speeds.len()).map(|k| change_of(f, &baseline, &d.runs, k, include_flagged)).collect()
                })
                .collect()
        })
        .collect();
    let mut holms: Vec<std::vec::IntoIter<f64>> = changes
        .iter()
        .map(|fig| {
            let p: Vec<f64> =
                fig.iter().flatten().map(|ch| ch.as_ref().map_or(f64::NAN, |ch| ch.p_value)).collect();
            holm(&p).into_iter()
        })
        .collect();
    let _ = writeln!(
        md,
        "| IMF weight | speed [m/s] | seeds | ξ | v_x RMSE [m/s] | measured speed [m/s] | {} |\n|---|---|---|---|---|---|{}",
        CHANGES.iter().map(|f| format!("{} change", f.name)).collect::<Vec<_>>().join(" | "),
        "---|".repeat(CHANGES.len())
    );
    for (k, s) in speeds.iter().enumerate() {
        let _ = writeln!(
            md,
            "| 0 ({}) | {s} | {} | {} | {} | {} |{}",
            pretty(base_name),
            baseline.len(),
            level(&xi(&baseline, k)),
            level(&rmse_vx(&baseline, k)),
            level(&measured(&baseline, k)),
            " – |".repeat(CHANGES.len())
        );
    }
    for (i, d) in doses.iter().enumerate() {
        for (k, s) in speeds.iter().enumerate() {
            let change_cells: Vec<String> = (0..CHANGES.len())
                .map(|f| {
                    let adjusted = holms[f].next();
                    match &changes[f][i][k] {
                        None => "–".into(),
                        Some(ch) if ch.seeds < d.runs.len() => {
                            format!(
                                "{} ({} of {} seeds paired)",
                                compact(ch, adjusted),
                                ch.seeds,
                                d.runs.len()
                            )
                        }
                        Some(ch) => compact(ch, adjusted),
                    }
                })
                .collect();
            let _ = writeln!(
                md,
                "| {} | {s} | {} | {} | {} | {} | {} |",
                d.weight,
                d.runs.len(),
                level(&xi(&d.runs, k)),
                level(&rmse_vx(&d.runs, k)),
                level(&measured(&d.runs, k)),
                change_cells.join(" | ")
            );
        }
    }
    plot(&plot_dir.join("dose_response.png"), &speeds, &doses, &baseline, &changes)?;
    let _ = write!(
        md,
        "\nFigure: `{setting}/dose_response.png` (the changes and levels against the weight, one line per speed, 95 % t intervals as bars).\n"
    );
    Ok(md)
}

fn seeds(runs: &[&FinishedRun]) -> String {
    runs.iter().map(|r| r.seed.to_string()).collect::<Vec<_>>().join(", ")
}

/// The paired change of figure `f` at speed `k` of `runs` against `baseline`, over the seeds
/// both have (a seed flagged in either left out unless `include_flagged`); None where no seed
/// is left or a run lacks the figure.
fn change_of(
    f: &Figure,
    baseline: &[&FinishedRun],
    runs: &[&FinishedRun],
    k: usize,
    include_flagged: bool,
) -> Option<PairedChange> {
    let common: Vec<u64> =
        runs.iter().map(|r| r.seed).filter(|s| baseline.iter().any(|b| b.seed == *s)).collect();
    fn pick<'a>(of: &[&'a FinishedRun], seeds: &[u64]) -> Vec<&'a FinishedRun> {
        seeds.iter().filter_map(|s| of.iter().find(|r| r.seed == *s).copied()).collect()
    }
    let b = policy(String::new(), &pick(baseline, &common), f.results)?;
    let w = policy(String::new(), &pick(runs, &common), f.results)?;
    let c = (f.column)(k);
    let keep = crate::report::kept_pairs(&b, &w, c, include_flagged);
    let kept = |v: Vec<f64>| keep.iter().map(|&i| v[i]).collect::<Vec<f64>>();
    (!keep.is_empty()).then(|| paired_change(&kept(b.values(c)), &kept(w.values(c))))
}

/// [`short_cell`] of a paired change; without an interval its mean alone, with its seeds.
fn compact(ch: &PairedChange, holm_p: Option<f64>) -> String {
    if !ch.mean_percent.is_finite() {
        return "–".into();
    }
    short_cell(ch.mean_percent, ch.t_ci95, ch.p_value, holm_p).unwrap_or_else(|| {
        let seeds =
            if ch.seeds == 1 { "1 seed".to_string() } else { format!("{} seeds, no interval", ch.seeds) };
        format!("{:+.1} % ({seeds})", ch.mean_percent)
    })
}

/// Per run at speed `k`: ξ (mean over feet), v_x RMSE, measured speed.
fn xi(runs: &[&FinishedRun], k: usize) -> Vec<f64> {
    runs.iter().map(|r| mean(&r.record.results[k].mean_xi)).collect()
}

fn rmse_vx(runs: &[&FinishedRun], k: usize) -> Vec<f64> {
    runs.iter().map(|r| r.record.results[k].rmse[0]).collect()
}

fn measured(runs: &[&FinishedRun], k: usize) -> Vec<f64> {
    runs.iter().map(|r| r.record.results[k].mean_speed).collect()
}

/// The curve: the CoT and impact-loss changes and the ξ and v_x RMSE levels against log10 of
/// the weight, a line per speed with 95 % t intervals as bars (the baseline's levels dashed
/// across).
fn plot(
    path: &Path,
    speeds: &[f64],
    doses: &[Dose],
    baseline: &[&FinishedRun],
    changes: &[Vec<Vec<Option<PairedChange>>>],
) -> Result<()> {
    let positive: Vec<&Dose> = doses.iter().filter(|d| d.weight > 0.0).collect();
    let x = |d: &Dose| d.weight.log10();
    let index = |d: &Dose| doses.iter().position(|e| std::ptr::eq(e, d)).unwrap_or(0);
    let change_panel = |f: usize| -> Vec<Series> {
        speeds
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let pts: Vec<(f64, Option<&PairedChange>)> =
                    positive.iter().map(|d| (x(d), changes[f][index(d)][k].as_ref())).collect();
                Series {
                    name: format!("{s} m/s"),
                    points: pts.iter().map(|(x, c)| (*x, c.map_or(f64::NAN, |c| c.mean_percent))).collect(),
                    bars: pts.iter().filter_map(|(x, c)| (*c)?.t_ci95.map(|(lo, hi)| (*x, lo, hi))).collect(),
                    ..Default::default()
                }
            })
            .collect()
    };
    let level_panel = |of: fn(&[&FinishedRun], usize) -> Vec<f64>| -> Vec<Series> {
        let mut series: Vec<Series> = speeds
            .iter()
            .enumerate()
            .map(|(k, s)| Series {
                name: format!("{s} m/s"),
                points: positive.iter().map(|d| (x(d), mean(&of(&d.runs, k)))).collect(),
                bars: positive
                    .iter()
                    .filter_map(|d| t_mean_ci(&of(&d.runs, k), 0.95).map(|(lo, hi)| (x(d), lo, hi)))
                    .collect(),
                ..Default::default()
            })
            .collect();
        let (x0, x1) =
            positive.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), d| (a.min(x(d)), b.max(x(d))));
        for (k, s) in speeds.iter().enumerate() {
            let y = mean(&of(baseline, k));
            series.push(Series {
                name: format!("weight 0, {s} m/s"),
                points: vec![(x0, y), (x1, y)],
                dashed: true,
                colour: Some(k),
                ..Default::default()
            });
        }
        series
    };
    panels(
        path,
        "The IMF weight's dose–response (mean over seeds, 95 % t intervals)",
        "log10 IMF weight",
        &[
            ("CoT change [%]", change_panel(0)),
            ("impact loss per metre change [%]", change_panel(2)),
            ("ξ (mean over feet)", level_panel(xi)),
            ("v_x RMSE [m/s]", level_panel(rmse_vx)),
        ],
    )
}
