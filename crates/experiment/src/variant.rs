//! One-factor comparisons between settings: a structure's runs in one setting against the same
//! structure's runs in another whose configs differ in exactly one field — the reference clips
//! (`amp.motions`: `flat_dog`'s real dog clips against `flat_synthetic`'s synthetic gaits, the
//! AMP issue's item 4), the actuator (`sim.actuator`: `flat` against `flat_dc`). Runs of two
//! settings share no trajectory, so nothing pairs them by seed: Welch's t
//! ([`crate::stats::welch_change`]). The setting first by name is the reference.

use crate::config::ExperimentConfig;
use crate::protocol::SpeedResult;
use crate::run::{EXECUTION_KEYS, flat_toml};
use crate::stats::{WelchChange, holm, mean, short_cell, welch_change};
use crate::study::{FinishedRun, pretty};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

/// Config keys that name a run or how it ran, not its experiment: its seeds and its threads.
const NOT_A_FACTOR: [&str; 3] = ["train.seed", "env.seed", EXECUTION_KEYS[0]];

/// A config's every value by its dotted key (`sim.actuator`), as its TOML writes it, without
/// the keys of [`NOT_A_FACTOR`].
pub(crate) fn flat_keys(cfg: &ExperimentConfig) -> BTreeMap<String, String> {
    let mut out = flat_toml(&cfg.to_toml());
    for k in NOT_A_FACTOR {
        out.remove(k);
    }
    out
}

/// Where two configs' keys differ: (key, value in `a`, value in `b`) by key, "(the default)"
/// for a key one of them does not write.
pub(crate) fn factors(
    a: &BTreeMap<String, String>,
    b: &BTreeMap<String, String>,
) -> Vec<(String, String, String)> {
    let missing = "(the default)".to_string();
    let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| (k.clone(), a.get(k).unwrap_or(&missing).clone(), b.get(k).unwrap_or(&missing).clone()))
        .collect()
}

/// One setting's runs of one structure, all with the same config (seeds aside) and protocol.
struct Group<'a> {
    setting: &'a str,
    structure: &'a str,
    runs: Vec<&'a FinishedRun>,
    keys: BTreeMap<String, String>,
    /// False where its runs differ in config or protocol among themselves: not compared.
    uniform: bool,
}

/// Whether two runs were evaluated alike: the same ground, speeds, worlds and windows, a
/// result per speed.
pub(crate) fn evaluated_alike(a: &FinishedRun, b: &FinishedRun) -> bool {
    let (p, q) = (&a.record.protocol, &b.record.protocol);
    a.record.terrain == b.record.terrain
        && p.speeds == q.speeds
        && (p.worlds, p.measure_s, p.settle_s) == (q.worlds, q.measure_s, q.settle_s)
        && a.record.results.len() == p.speeds.len()
        && b.record.results.len() == q.speeds.len()
}

/// The report's section of every one-factor comparison among `runs` that involves one of the
/// settings `shown` (settings for which `skip` holds left out); empty where there is none.
/// Cells whose run is flagged (`SpeedResult::flag`) are left out unless `include_flagged`.
pub fn section(
    runs: &[FinishedRun],
    shown: &[String],
    skip: impl Fn(&str) -> bool,
    include_flagged: bool,
) -> String {
    let mut groups: Vec<Group> = Vec::new();
    for r in runs.iter().filter(|r| !skip(&r.terrain)) {
        let Some(cfg) = &r.config else { continue };
        let keys = flat_keys(cfg);
        match groups.iter_mut().find(|g| g.setting == r.terrain && g.structure == r.structure) {
            Some(g) => {
                g.uniform &= g.keys == keys && evaluated_alike(g.runs[0], r);
                g.runs.push(r);
            }
            None => groups.push(Group {
                setting: &r.terrain,
                structure: &r.structure,
                uniform: evaluated_alike(r, r),
                runs: vec![r],
                keys,
            }),
        }
    }
    groups.retain(|g| g.uniform);
    let mut md = String::new();
    for (i, reference) in groups.iter().enumerate() {
        for other in groups[i + 1..].iter().filter(|g| g.structure == reference.structure) {
            let involved = shown.iter().any(|s| s == reference.setting || s == other.setting);
            let differ = factors(&reference.keys, &other.keys);
            if let ([(key, from, to)], true, true) =
                (differ.as_slice(), involved, evaluated_alike(reference.runs[0], other.runs[0]))
            {
                md += &comparison(reference, other, key, from, to, include_flagged);
            }
        }
    }
    if md.is_empty() {
        return md;
    }
    format!(
        "\n## One-factor comparisons between settings\n\nA structure's runs in one setting against its runs in another whose configs differ in one field alone (the seeds and thread counts aside), evaluated alike. The runs of two settings share no trajectory, so the change is unpaired: the difference of the means over the reference's mean, with its 95 % Welch t interval and Welch's t-test (p Holm-adjusted over the row's CoT cells); a run's flagged cell is left out of it{}. The measured-speed and D columns are levels: reference → other, means over runs; D and the style reward (AMP only) are the mean over each run's last {LAST_LOGGED} logged iterations.\n{md}",
        if include_flagged { " only without `--include-flagged` (given here)" } else { "" }
    )
}

/// The training log's figures a comparison shows: each run's mean over its last this many rows.
const LAST_LOGGED: usize = 50;

/// The AMP discriminator's figures a training log holds (JSON pointers into its rows).
const DISCRIMINATOR: [(&str, &str); 3] = [
    ("D(expert)", "/disc/d_expert"),
    ("D(policy)", "/disc/d_policy"),
    ("style reward / step", "/mean_style_reward"),
];

/// The AMP structures' discriminator at the end of training — D on expert and on policy pairs
/// (LSGAN targets +1 and −1) and the style reward per step, each run's mean over its last
/// [`LAST_LOGGED`] iterations, mean ± sd over seeds — for a setting's report; empty without
/// AMP runs.
pub(crate) fn discriminator_table(
    present: &[&String],
    by_structure: &BTreeMap<&str, Vec<&FinishedRun>>,
) -> String {
    let mut rows = String::new();
    for s in present {
        let runs = &by_structure[s.as_str()];
        if !runs.iter().all(|r| r.config.as_ref().is_some_and(|c| c.amp.enabled)) {
            continue;
        }
        let cells: Option<Vec<String>> = DISCRIMINATOR
            .iter()
            .map(|(_, pointer)| {
                let v = logged(runs, pointer)?;
                Some(if v.len() > 1 {
                    format!("{:.2} ± {:.2}", mean(&v), crate::stats::std(&v))
                } else {
                    format!("{:.2}", mean(&v))
                })
            })
            .collect();
        if let Some(cells) = cells {
            let _ = writeln!(rows, "| {} | {} |", pretty(s), cells.join(" | "));
        }
    }
    if rows.is_empty() {
        return rows;
    }
    format!(
        "\nThe discriminator at the end of training (each run's mean over its last {LAST_LOGGED} logged iterations; mean ± sd over seeds; LSGAN targets +1 on expert and −1 on policy pairs):\n\n| policy | {} |\n|---|{}\n{rows}",
        DISCRIMINATOR.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(" | "),
        "---|".repeat(DISCRIMINATOR.len())
    )
}

/// The runs whose cell at speed `k` (every speed, for `None`) is not flagged, unless
/// `include_flagged`.
fn kept<'a>(runs: &[&'a FinishedRun], k: Option<usize>, include_flagged: bool) -> Vec<&'a FinishedRun> {
    let flagged = |r: &FinishedRun| match k {
        Some(k) => r.record.results[k].flag().is_some(),
        None => r.record.results.iter().any(|s| s.flag().is_some()),
    };
    runs.iter().filter(|r| include_flagged || !flagged(r)).copied().collect()
}

fn cot(runs: &[&FinishedRun], k: usize) -> Vec<f64> {
    runs.iter().map(|r| r.record.results[k].cost_of_transport).collect()
}

fn of_speeds(runs: &[&FinishedRun], f: fn(&SpeedResult) -> f64) -> Vec<f64> {
    runs.iter().map(|r| mean(&r.record.results.iter().map(f).collect::<Vec<_>>())).collect()
}

/// Each run's mean of a training-log figure (a JSON pointer, e.g. `/disc/d_expert`) over its
/// last [`LAST_LOGGED`] iterations; None where a run's log lacks it.
fn logged(runs: &[&FinishedRun], pointer: &str) -> Option<Vec<f64>> {
    runs.iter()
        .map(|r| {
            let text = std::fs::read_to_string(r.dir.join("log.jsonl")).ok()?;
            let rows: Vec<f64> = text
                .lines()
                .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
                .filter(|v| v.get("iteration").is_some())
                .filter_map(|v| v.pointer(pointer)?.as_f64())
                .collect();
            let tail = &rows[rows.len().saturating_sub(LAST_LOGGED)..];
            (!tail.is_empty()).then(|| mean(tail))
        })
        .collect()
}

/// A Welch change's cell; where flagged runs were left out of it, the runs it kept (the row's
/// label counts them all, `all`).
fn cell(w: &WelchChange, holm_p: Option<f64>, all: (usize, usize)) -> String {
    if w.mean_percent.is_nan() {
        return format!("– (no run left at {} / {} runs; the others flagged)", w.runs.0, w.runs.1);
    }
    match short_cell(w.mean_percent, w.t_ci95, w.p_value, holm_p) {
        Some(c) if w.runs != all => format!("{c} ({} / {} runs; others flagged)", w.runs.0, w.runs.1),
        Some(c) => c,
        None => format!("{:+.1} % (no interval at {} / {} runs)", w.mean_percent, w.runs.0, w.runs.1),
    }
}

fn comparison(
    reference: &Group,
    other: &Group,
    key: &str,
    from: &str,
    to: &str,
    include_flagged: bool,
) -> String {
    let speeds = &reference.runs[0].record.protocol.speeds;
    let (a, b) = (&reference.runs, &other.runs);
    let changes: Vec<WelchChange> = (0..speeds.len())
        .map(|k| {
            let (x, y) = (kept(a, Some(k), include_flagged), kept(b, Some(k), include_flagged));
            welch_change(&cot(&x, k), &cot(&y, k))
        })
        .collect();
    let adjusted = holm(&changes.iter().map(|c| c.p_value).collect::<Vec<_>>());
    let (x, y) = (kept(a, None, include_flagged), kept(b, None, include_flagged));
    let rmse = welch_change(&of_speeds(&x, |s| s.rmse[0]), &of_speeds(&y, |s| s.rmse[0]));
    let mut cols: Vec<String> = speeds.iter().map(|s| format!("CoT {s} m/s")).collect();
    let all = (a.len(), b.len());
    let mut cells: Vec<String> = changes.iter().zip(&adjusted).map(|(c, h)| cell(c, Some(*h), all)).collect();
    cols.push("v_x RMSE (mean over speeds)".into());
    cells.push(cell(&rmse, None, all));
    let levels = |x: &[f64], y: &[f64]| format!("{:.3} → {:.3}", mean(x), mean(y));
    for (k, s) in speeds.iter().enumerate() {
        let speed =
            |runs: &[&FinishedRun]| runs.iter().map(|r| r.record.results[k].mean_speed).collect::<Vec<_>>();
        cols.push(format!("speed at {s} m/s"));
        cells.push(levels(&speed(a), &speed(b)));
    }
    let amp = reference.runs[0].config.as_ref().is_some_and(|c| c.amp.enabled);
    let logged_figures: &[(&str, &str)] = if amp { &DISCRIMINATOR } else { &[] };
    for (name, pointer) in logged_figures {
        if let (Some(x), Some(y)) = (logged(a, pointer), logged(b, pointer)) {
            cols.push((*name).into());
            cells.push(levels(&x, &y));
        }
    }
    let seeds = |g: &Group| g.runs.iter().map(|r| r.seed.to_string()).collect::<Vec<_>>().join(", ");
    let mut md = format!(
        "\n{}: `{}` (seeds {}) against `{}` (seeds {}), which differ in `{key}` alone: {from} → {to}.\n\n",
        pretty(reference.structure),
        other.setting,
        seeds(other),
        reference.setting,
        seeds(reference),
    );
    let _ = writeln!(md, "| | {} |\n|---|{}", cols.join(" | "), "---|".repeat(cols.len()));
    let _ = writeln!(md, "| {} / {} runs | {} |", a.len(), b.len(), cells.join(" | "));
    md
}
