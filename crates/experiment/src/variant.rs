//! One-factor comparisons between settings: a structure's runs in one setting against the same
//! structure's runs in another whose configs differ in exactly one field — the reference clips
//! (`amp.motions`: `flat_dog`'s real dog clips against `flat_synthetic`'s synthetic gaits, the
//! AMP issue's item 4), the actuator (`sim.actuator`: `flat` against `flat_dc`). Runs of two
//! settings share no trajectory, so nothing pairs them by seed: Welch's t
//! ([`crate::stats::welch_change`]). The setting first by name is the reference.

use crate::protocol::SpeedResult;
use crate::stats::{WelchChange, holm, mean, short_cell, welch_change};
use crate::study::{FinishedRun, pretty};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Config keys that name a run, not its experiment: its seeds.
const NOT_A_FACTOR: [&str; 2] = ["train.seed", "env.seed"];

/// A config's every value by its dotted key (`sim.actuator`), as its TOML writes it.
fn flat_keys(cfg: &crate::config::ExperimentConfig) -> BTreeMap<String, String> {
    fn walk(prefix: &str, table: &toml::Table, out: &mut BTreeMap<String, String>) {
        for (k, v) in table {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match v {
                toml::Value::Table(t) => walk(&key, t, out),
                other => {
                    out.insert(key, other.to_string());
                }
            }
        }
    }
    let table: toml::Table = cfg.to_toml().parse().expect("a config's own TOML parses");
    let mut out = BTreeMap::new();
    walk("", &table, &mut out);
    for k in NOT_A_FACTOR {
        out.remove(k);
    }
    out
}

/// The one key two configs differ in, with both values; None where they differ in none or
/// in more than one.
fn one_factor(
    a: &BTreeMap<String, String>,
    b: &BTreeMap<String, String>,
) -> Option<(String, String, String)> {
    let missing = "(the default)".to_string();
    let mut differ = a
        .keys()
        .chain(b.keys())
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| (k.clone(), a.get(k).unwrap_or(&missing).clone(), b.get(k).unwrap_or(&missing).clone()));
    let first = differ.next()?;
    let more = differ.any(|(k, _, _)| k != first.0);
    (!more).then_some(first)
}

/// One setting's runs of one structure.
struct Group<'a> {
    setting: &'a str,
    structure: &'a str,
    runs: Vec<&'a FinishedRun>,
    keys: BTreeMap<String, String>,
}

/// The report's section of every one-factor comparison among `runs` (settings for which
/// `skip` holds left out); empty where there is none.
pub fn section(runs: &[FinishedRun], skip: impl Fn(&str) -> bool) -> String {
    let mut groups: Vec<Group> = Vec::new();
    for r in runs.iter().filter(|r| !skip(&r.terrain)) {
        let Some(cfg) = &r.config else { continue };
        match groups.iter_mut().find(|g| g.setting == r.terrain && g.structure == r.structure) {
            Some(g) => g.runs.push(r),
            None => groups.push(Group {
                setting: &r.terrain,
                structure: &r.structure,
                runs: vec![r],
                keys: flat_keys(cfg),
            }),
        }
    }
    let mut md = String::new();
    for (i, reference) in groups.iter().enumerate() {
        for other in groups[i + 1..].iter().filter(|g| g.structure == reference.structure) {
            let (Some((key, from, to)), true) =
                (one_factor(&reference.keys, &other.keys), same_protocol(reference, other))
            else {
                continue;
            };
            md += &comparison(reference, other, &key, &from, &to);
        }
    }
    if md.is_empty() {
        return md;
    }
    format!(
        "\n## One-factor comparisons between settings\n\nA structure's runs in one setting against its runs in another whose configs differ in one field alone (the seeds aside). The runs of two settings share no trajectory, so the change is unpaired: the difference of the means over the reference's mean, with its 95 % Welch t interval and Welch's t-test (p Holm-adjusted over the row's CoT cells). The measured-speed and D columns are levels: reference → other, means over runs; D and the style reward are the mean over each run's last {LAST_LOGGED} logged iterations.\n{md}"
    )
}

/// The training log's figures a comparison shows: each run's mean over its last this many rows.
const LAST_LOGGED: usize = 50;

fn same_protocol(a: &Group, b: &Group) -> bool {
    let (p, q) = (&a.runs[0].record.protocol, &b.runs[0].record.protocol);
    p.speeds == q.speeds && p.worlds == q.worlds && p.measure_s == q.measure_s && p.settle_s == q.settle_s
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

fn cell(w: &WelchChange, holm_p: Option<f64>) -> String {
    short_cell(w.mean_percent, w.t_ci95, w.p_value, holm_p).unwrap_or_else(|| {
        format!("{:+.1} % (no interval at {} / {} runs)", w.mean_percent, w.runs.0, w.runs.1)
    })
}

fn comparison(reference: &Group, other: &Group, key: &str, from: &str, to: &str) -> String {
    let speeds = &reference.runs[0].record.protocol.speeds;
    let (a, b) = (&reference.runs, &other.runs);
    let changes: Vec<WelchChange> = (0..speeds.len()).map(|k| welch_change(&cot(a, k), &cot(b, k))).collect();
    let adjusted = holm(&changes.iter().map(|c| c.p_value).collect::<Vec<_>>());
    let rmse = welch_change(&of_speeds(a, |s| s.rmse[0]), &of_speeds(b, |s| s.rmse[0]));
    let mut cols: Vec<String> = speeds.iter().map(|s| format!("CoT {s} m/s")).collect();
    let mut cells: Vec<String> = changes.iter().zip(&adjusted).map(|(c, h)| cell(c, Some(*h))).collect();
    cols.push("v_x RMSE (mean over speeds)".into());
    cells.push(cell(&rmse, None));
    let levels = |x: &[f64], y: &[f64]| format!("{:.3} → {:.3}", mean(x), mean(y));
    for (k, s) in speeds.iter().enumerate() {
        let speed =
            |runs: &[&FinishedRun]| runs.iter().map(|r| r.record.results[k].mean_speed).collect::<Vec<_>>();
        cols.push(format!("speed at {s} m/s"));
        cells.push(levels(&speed(a), &speed(b)));
    }
    for (name, pointer) in [
        ("D(expert)", "/disc/d_expert"),
        ("D(policy)", "/disc/d_policy"),
        ("style reward / step", "/mean_style_reward"),
    ] {
        if let (Some(x), Some(y)) = (logged(a, pointer), logged(b, pointer)) {
            cols.push(name.into());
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
