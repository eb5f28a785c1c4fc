//! Tables of evaluation results, shaped like the paper's Table II, and the IMF-vs-baseline
//! comparison with its spread over seeds.

use crate::protocol::{SpeedResult, TileResult};
use std::fmt::Write as _;

/// One policy's results: a name (e.g. "Hand-crafted w/ IMF") and, per seed, one result per speed.
#[derive(Debug, Clone)]
pub struct PolicyResults {
    pub name: String,
    pub seeds: Vec<Vec<SpeedResult>>,
    /// The training seed of each entry of `seeds` (a study's seeds need not be 1..=n: a seed
    /// cut off or still running leaves a gap); empty for one evaluation outside a study, whose
    /// flags then name no seed.
    pub seed_ids: Vec<u64>,
}

use crate::stats::{PairedChange, mean, paired_change, std};

/// A cell's value for each seed: CoT at speed `k`, or an RMSE averaged over speeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Column {
    Cot(usize),
    /// Index into `SpeedResult::rmse` (0 v_x, 1 v_y, 2 roll, 3 pitch, 4 yaw), mean over speeds.
    Rmse(usize),
    /// The electrical CoT at speed `k` (`SpeedResult::electrical`; NaN where not recorded).
    ElectricalCot(usize),
    /// The plastic impact loss per metre at speed `k` (`SpeedResult::impacts`).
    ImpactPerMetre(usize),
    /// The peak mechanical power at speed `k` (`SpeedResult::peak_power`).
    PeakPower(usize),
}

impl Column {
    /// A cell of one speed (a CoT, electrical CoT or impact loss): one of a pair's Holm family,
    /// with a detectable-effect line; the RMSE cells (means over speeds) are neither.
    pub fn is_per_speed(&self) -> bool {
        matches!(
            self,
            Column::Cot(_) | Column::ElectricalCot(_) | Column::ImpactPerMetre(_) | Column::PeakPower(_)
        )
    }
}

impl PolicyResults {
    pub fn values(&self, c: Column) -> Vec<f64> {
        self.seeds
            .iter()
            .map(|speeds| match c {
                Column::Cot(k) => speeds[k].cost_of_transport,
                Column::Rmse(i) => mean(&speeds.iter().map(|s| s.rmse[i]).collect::<Vec<_>>()),
                Column::ElectricalCot(k) => {
                    speeds[k].electrical.as_ref().map_or(f64::NAN, |e| e.cost_of_transport)
                }
                Column::ImpactPerMetre(k) => {
                    speeds[k].impacts.as_ref().map_or(f64::NAN, |i| i.loss_per_metre)
                }
                Column::PeakPower(k) => speeds[k].peak_power.unwrap_or(f64::NAN),
            })
            .collect()
    }

    /// Per seed: whether column `c` is flagged (`SpeedResult::flag`; an RMSE column is
    /// flagged where any speed is).
    pub fn flagged(&self, c: Column) -> Vec<bool> {
        self.seeds
            .iter()
            .map(|speeds| match c {
                Column::Cot(k)
                | Column::ElectricalCot(k)
                | Column::ImpactPerMetre(k)
                | Column::PeakPower(k) => speeds[k].flag().is_some(),
                Column::Rmse(_) => speeds.iter().any(|s| s.flag().is_some()),
            })
            .collect()
    }

    /// The mean over seeds of `f` of the result at speed `k`.
    pub fn seed_mean(&self, k: usize, f: &dyn Fn(&SpeedResult) -> f64) -> f64 {
        mean(&self.seeds.iter().map(|sd| f(&sd[k])).collect::<Vec<_>>())
    }

    /// Every flag, as "seed k, v m/s: why" (k from `seed_ids`; "v m/s: why" without them).
    pub fn flags(&self) -> Vec<String> {
        self.seeds
            .iter()
            .enumerate()
            .flat_map(|(i, speeds)| {
                let seed = self.seed_ids.get(i).map(|k| format!("seed {k}, ")).unwrap_or_default();
                speeds.iter().filter_map(move |r| r.flag().map(|f| format!("{seed}{} m/s: {f}", r.speed)))
            })
            .collect()
    }
}

fn columns(speeds: &[f64]) -> Vec<(String, Column)> {
    let mut c: Vec<(String, Column)> =
        speeds.iter().enumerate().map(|(k, s)| (format!("CoT {s} m/s"), Column::Cot(k))).collect();
    for (name, i) in [("RMSE pitch", 3), ("RMSE roll", 2), ("RMSE yaw", 4), ("RMSE v_x", 0)] {
        c.push((name.into(), Column::Rmse(i)));
    }
    c
}

/// The electrical CoT per speed, for [`change_on`].
pub fn electrical_columns(speeds: &[f64]) -> Vec<(String, Column)> {
    speeds
        .iter()
        .enumerate()
        .map(|(k, s)| (format!("electrical CoT {s} m/s"), Column::ElectricalCot(k)))
        .collect()
}

/// The plastic impact loss per metre per speed, for [`change_on`].
pub fn impact_columns(speeds: &[f64]) -> Vec<(String, Column)> {
    speeds
        .iter()
        .enumerate()
        .map(|(k, s)| (format!("impact loss per metre {s} m/s"), Column::ImpactPerMetre(k)))
        .collect()
}

/// The peak mechanical power per speed, for [`change_on`].
pub fn peak_columns(speeds: &[f64]) -> Vec<(String, Column)> {
    speeds.iter().enumerate().map(|(k, s)| (format!("peak power {s} m/s"), Column::PeakPower(k))).collect()
}

/// Peak against mean mechanical power, and the knees' mean |τ| (the joints whose name holds
/// "knee"), per policy and speed, means over seeds: the paper's power and joint-torque
/// figures (Results).
pub fn peak_table(speeds: &[f64], policies: &[PolicyResults], joints: &[String]) -> String {
    let knees: Vec<usize> = (0..joints.len()).filter(|&j| joints[j].contains("knee")).collect();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| policy | speed | measured speed | Σ\\|τ q̇\\| [W] | peak Σ\\|τ q̇\\| [W] | {} |",
        knees.iter().map(|&j| format!("{} \\|τ\\| [N m]", joints[j])).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(s, "|---|---|---|---|---|{}", "---|".repeat(knees.len()));
    for p in policies {
        for (k, v) in speeds.iter().enumerate() {
            let v = speed_cell(p, k, *v);
            let pick = |f: &dyn Fn(&SpeedResult) -> f64| p.seed_mean(k, f);
            let knee: Vec<String> =
                knees.iter().map(|&j| format!("{:.2}", pick(&|r| r.joint_torque_abs[j]))).collect();
            let _ = writeln!(
                s,
                "| {} | {v} | {:.2} | {:.1} | {:.1} | {} |",
                p.name,
                pick(&|r| r.mean_speed),
                pick(&|r| r.power_abs),
                pick(&|r| r.peak_power.unwrap_or(f64::NAN)),
                knee.join(" | ")
            );
        }
    }
    s.push_str(flagged_rows_note(&s));
    s
}

/// The speed cell of a per-speed table's row: `v`, marked ⚠ where the row's means over seeds
/// include a seed whose cell at that speed is flagged (`SpeedResult::flag`; the CoT table lists
/// why), as the CoT table marks its cells: the pairs' changes leave those seeds out, the means
/// beside them do not.
pub fn speed_cell(p: &PolicyResults, k: usize, v: f64) -> String {
    if p.flagged(Column::Cot(k)).iter().any(|f| *f) { format!("{v} ⚠") } else { v.to_string() }
}

/// The line under a per-speed table that has a ⚠ row (none otherwise).
pub fn flagged_rows_note(table: &str) -> &'static str {
    if table.contains(" ⚠ |") {
        "\n⚠ after a speed: the row's means over seeds include a seed flagged at that speed (the CoT table lists why); the pairs' changes leave such seeds out.\n"
    } else {
        ""
    }
}

/// Whether there are policies and every result of every seed satisfies `has`.
fn every_result(policies: &[PolicyResults], has: impl Fn(&SpeedResult) -> bool) -> bool {
    !policies.is_empty() && policies.iter().all(|p| p.seeds.iter().all(|sd| sd.iter().all(&has)))
}

fn fmt(v: f64) -> String {
    if v.is_finite() { format!("{v:.3}") } else { "–".into() }
}

/// The Table II-shaped Markdown table: CoT per speed and velocity RMSE (rad/s for rates, m/s
/// for v_x, means over speeds), each the mean over seeds (± the standard deviation with
/// several seeds).
pub fn table(speeds: &[f64], policies: &[PolicyResults]) -> String {
    let cols = columns(speeds);
    let mut s = String::new();
    let _ =
        writeln!(s, "| policy | {} |", cols.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(cols.len()));
    for p in policies {
        let cells: Vec<String> = cols
            .iter()
            .map(|(_, c)| {
                let v = p.values(*c);
                let sd = std(&v);
                let mark = if p.flagged(*c).iter().any(|f| *f) { " ⚠" } else { "" };
                if sd.is_finite() {
                    format!("{} ± {}{mark}", fmt(mean(&v)), fmt(sd))
                } else {
                    format!("{}{mark}", fmt(mean(&v)))
                }
            })
            .collect();
        let _ = writeln!(s, "| {} | {} |", p.name, cells.join(" | "));
    }
    let flags: Vec<String> = policies
        .iter()
        .flat_map(|p| p.flags().into_iter().map(move |f| format!("- ⚠ {}, {f}", p.name)))
        .collect();
    if !flags.is_empty() {
        let _ = writeln!(
            s,
            "\n⚠: a cell whose measured speed is more than 20 % off the command, or with falls — not the Cost of Transport of the commanded task:\n\n{}",
            flags.join("\n")
        );
    }
    s
}

/// Change of the IMF policy against its baseline in percent, per cell: the mean over seeds
/// of (IMF − baseline) / baseline, paired by seed, with its 95 % bootstrap interval over seeds,
/// its 95 % Student-t interval (the one to trust at 3–5 seeds), the probability of
/// improvement P(IMF < baseline) and the paired t-test's p-value (`crate::stats`). The CoT
/// cells' p-values are also given Holm-adjusted over the pair's CoT cells (one family per
/// pair); the RMSE cells' are uncorrected. A line under the table gives the smallest CoT change
/// the pair's seeds detect at 80 % power (two-sided α = 0.05) at their spread, and the seeds a
/// 3 % change would need.
/// Seeds whose cell is flagged in either policy (`SpeedResult::flag`) are left out of that
/// cell's comparison unless `include_flagged`; the cell then says how many seeds it kept.
pub fn change(
    speeds: &[f64],
    baseline: &PolicyResults,
    with_imf: &PolicyResults,
    include_flagged: bool,
) -> String {
    change_on(&columns(speeds), baseline, with_imf, include_flagged)
}

/// The seeds of a pair (`baseline` and `with_imf` paired by index) that column `c` keeps: those
/// flagged in neither, or every one with `include_flagged`.
pub fn kept_pairs(
    baseline: &PolicyResults,
    with_imf: &PolicyResults,
    c: Column,
    include_flagged: bool,
) -> Vec<usize> {
    let n = baseline.seeds.len().min(with_imf.seeds.len());
    let (bf, wf) = (baseline.flagged(c), with_imf.flagged(c));
    (0..n).filter(|&i| include_flagged || !(bf[i] || wf[i])).collect()
}

fn seeds_kept(kept: usize, n: usize) -> String {
    format!("{kept} of {n} seeds; others flagged")
}

/// [`change`] on the columns `cols` (e.g. [`electrical_columns`]).
pub fn change_on(
    cols: &[(String, Column)],
    baseline: &PolicyResults,
    with_imf: &PolicyResults,
    include_flagged: bool,
) -> String {
    // The Table II columns: Holm over their CoT cells; a table of one kind: over all of them.
    let one_kind = cols.iter().all(|(_, c)| c.is_per_speed());
    let (family, what) = if one_kind { ("row's cells", "change") } else { ("CoT cells", "CoT change") };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| {} vs {} | {} |",
        with_imf.name,
        baseline.name,
        cols.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(s, "|---|{}", "---|".repeat(cols.len()));
    let n = baseline.seeds.len().min(with_imf.seeds.len());
    // Per column: the change over the kept seeds, and how many were kept.
    let changes: Vec<Option<(PairedChange, usize)>> = cols
        .iter()
        .map(|(_, c)| {
            let keep = kept_pairs(baseline, with_imf, *c, include_flagged);
            let pick = |v: Vec<f64>| keep.iter().map(|&i| v[i]).collect::<Vec<_>>();
            (!keep.is_empty())
                .then(|| (paired_change(&pick(baseline.values(*c)), &pick(with_imf.values(*c))), keep.len()))
        })
        .collect();
    let per_speed = Column::is_per_speed;
    let cot_p: Vec<f64> = cols
        .iter()
        .zip(&changes)
        .filter(|((_, c), _)| per_speed(c))
        .map(|(_, ch)| ch.as_ref().map_or(f64::NAN, |(ch, _)| ch.p_value))
        .collect();
    let mut holm = crate::stats::holm(&cot_p).into_iter();
    let cells: Vec<String> = cols
        .iter()
        .zip(&changes)
        .map(|((_, c), ch)| {
            let adjusted = if per_speed(c) { holm.next() } else { None };
            match ch {
                None => "– (every seed flagged)".into(),
                Some((ch, kept)) => {
                    let cell = ch.cell(adjusted);
                    if *kept < n { format!("{cell} ({})", seeds_kept(*kept, n)) } else { cell }
                }
            }
        })
        .collect();
    let _ = writeln!(
        s,
        "| change, {n} seed(s) [95 % bootstrap CI] t [95 % Student-t CI], P(improvement), paired t-test p (Holm over the {family}) | {} |",
        cells.join(" | ")
    );
    let power: Vec<String> = cols
        .iter()
        .zip(&changes)
        .filter(|((_, c), _)| per_speed(c))
        .filter_map(|((name, _), ch)| {
            let (ch, kept) = ch.as_ref()?;
            let mde = crate::stats::min_detectable_effect(ch.std_percent, *kept, 0.05, 0.8);
            // Without spread there is no test, so no power to speak of.
            (mde.is_finite() && ch.std_percent > 0.0).then(|| {
                let need = crate::stats::seeds_needed(ch.std_percent, 3.0, 0.05, 0.8, 10_000)
                    .map_or("over 10,000".into(), |k| k.to_string());
                format!("{name}: ±{mde:.1} % (sd {:.1} %; a 3 % change needs {need} seeds)", ch.std_percent)
            })
        })
        .collect();
    if !power.is_empty() {
        let _ = writeln!(
            s,
            "\nSmallest {what} these seeds detect with 80 % power (two-sided paired t-test, α = 0.05, at the seeds' spread): {}.",
            power.join("; ")
        );
    }
    s
}

/// Power variants and per-joint mean |τ| of each policy at each speed (means over seeds).
pub fn power_table(speeds: &[f64], policies: &[PolicyResults], joints: &[String]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| policy | speed | measured speed | Σ\\|τ q̇\\| [W] | Σ max(τ q̇, 0) [W] | Σ τ q̇ [W] | falls | {} |",
        joints.join(" | ")
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|{}", "---|".repeat(joints.len()));
    for p in policies {
        for (k, v) in speeds.iter().enumerate() {
            let v = speed_cell(p, k, *v);
            let pick = |f: &dyn Fn(&SpeedResult) -> f64| p.seed_mean(k, f);
            let torques: Vec<String> =
                (0..joints.len()).map(|j| format!("{:.2}", pick(&|r| r.joint_torque_abs[j]))).collect();
            let mut falls = p.seeds.iter().map(|sd| sd[k].falls).sum::<usize>().to_string();
            if let Some(w) = p.seeds.iter().map(|sd| sd[k].worlds_fallen).sum::<Option<usize>>() {
                falls += &format!(" ({w} worlds)");
            }
            let _ = writeln!(
                s,
                "| {} | {v} | {:.2} | {:.1} | {:.1} | {:.1} | {falls} | {} |",
                p.name,
                pick(&|r| r.mean_speed),
                pick(&|r| r.power_abs),
                pick(&|r| r.power_positive),
                pick(&|r| r.power_signed),
                torques.join(" | ")
            );
        }
    }
    s.push_str(flagged_rows_note(&s));
    s
}

/// The servos' side per policy and speed (`SpeedResult::electrical`), means over seeds: the
/// supply's power and CoT next to Σ|τ q̇| of the same evaluations, the copper-loss share, the
/// joint most often outside the torque–speed envelope with that share, and the largest joint
/// speed of any seed against the no-load speed (a maximum, not a mean: the envelope's worst
/// case). Empty when a seed has no electrical figures.
pub fn electrical_table(speeds: &[f64], policies: &[PolicyResults], joints: &[String]) -> String {
    if !every_result(policies, |r| r.electrical.is_some()) {
        return String::new();
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| policy | speed | supply power [W] | electrical CoT | Σ\\|τ q̇\\| [W] | copper share | most outside the envelope | largest \\|q̇\\| / no-load speed, any seed |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for p in policies {
        for (k, v) in speeds.iter().enumerate() {
            let v = speed_cell(p, k, *v);
            let all: Vec<&crate::protocol::Electrical> =
                p.seeds.iter().filter_map(|sd| sd[k].electrical.as_ref()).collect();
            let m = |f: &dyn Fn(&crate::protocol::Electrical) -> f64| {
                mean(&all.iter().map(|e| f(e)).collect::<Vec<_>>())
            };
            let nj = all.iter().map(|e| e.outside_envelope.len()).min().unwrap_or(0);
            let outside: Vec<f64> = (0..nj).map(|j| m(&|e| e.outside_envelope[j])).collect();
            let worst = (0..nj).max_by(|&a, &b| outside[a].total_cmp(&outside[b]));
            let worst = worst.map_or("–".into(), |j| {
                format!("{} {:.1} %", joints.get(j).map_or("?", |n| n.as_str()), 100.0 * outside[j])
            });
            let peak = all
                .iter()
                .flat_map(|e| e.peak_joint_speed.iter().map(move |w| w / e.no_load_speed))
                .fold(0.0, f64::max);
            let mech = mean(&p.seeds.iter().map(|sd| sd[k].power_abs).collect::<Vec<_>>());
            let _ = writeln!(
                s,
                "| {} | {v} | {:.1} | {} | {mech:.1} | {:.0} % | {worst} | {peak:.2} |",
                p.name,
                m(&|e| e.power),
                fmt(m(&|e| e.cost_of_transport)),
                100.0 * m(&|e| e.copper_share),
            );
        }
    }
    s.push_str(flagged_rows_note(&s));
    s
}

/// Rough ground, per tile type and level (`SpeedResult::tiles`): CoT, measured speed and the
/// falls on that kind of tile, per policy and commanded speed; means over seeds, falls summed.
/// The first group pools a type's levels: CoT and speed weighted by the world-steps measured on
/// each level ([`pooled_levels`]). Empty unless every seed has per-tile figures.
pub fn tile_table(speeds: &[f64], policies: &[PolicyResults]) -> String {
    if !every_result(policies, |r| !r.tiles.is_empty()) {
        return String::new();
    }
    let levels = policies
        .iter()
        .flat_map(|p| p.seeds.iter().flatten().flat_map(|r| r.tiles.iter().map(|t| t.level + 1)))
        .max()
        .unwrap_or(0);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| policy | speed | tile type | all levels: CoT, m/s, falls | {} |",
        (0..levels).map(|l| format!("level {l}: CoT, m/s, falls")).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(s, "|---|---|---|---|{}", "---|".repeat(levels));
    for p in policies {
        for (k, v) in speeds.iter().enumerate() {
            let v = speed_cell(p, k, *v);
            for kind in sim::terrain::TILE_TYPE_NAMES {
                let cells: Vec<String> = (0..levels)
                    .map(|level| {
                        let of: Vec<&TileResult> = p
                            .seeds
                            .iter()
                            .filter_map(|sd| {
                                sd[k].tiles.iter().find(|t| t.tile_type == kind && t.level == level)
                            })
                            .collect();
                        if of.is_empty() {
                            return "–".into();
                        }
                        let m = |f: &dyn Fn(&TileResult) -> f64| {
                            mean(&of.iter().map(|t| f(t)).collect::<Vec<_>>())
                        };
                        let falls: usize = of.iter().map(|t| t.falls).sum();
                        format!("{}, {:.2}, {falls}", fmt(m(&|t| t.cost_of_transport)), m(&|t| t.mean_speed))
                    })
                    .collect();
                if cells.iter().any(|c| c != "–") {
                    let pooled: Vec<(f64, f64, usize)> =
                        p.seeds.iter().filter_map(|sd| pooled_levels(&sd[k].tiles, kind)).collect();
                    let all = format!(
                        "{}, {:.2}, {}",
                        fmt(mean(&pooled.iter().map(|t| t.0).collect::<Vec<_>>())),
                        mean(&pooled.iter().map(|t| t.1).collect::<Vec<_>>()),
                        pooled.iter().map(|t| t.2).sum::<usize>()
                    );
                    let _ = writeln!(s, "| {} | {v} | {kind} | {all} | {} |", p.name, cells.join(" | "));
                }
            }
        }
    }
    s.push_str(flagged_rows_note(&s));
    s
}

/// One seed's tiles of type `kind` over every level: CoT and measured speed weighted by the
/// world-steps on each level (a level whose CoT is undefined, its world standing still, counts
/// for the speed only), falls summed; `None` where the type was not walked on.
pub fn pooled_levels(tiles: &[TileResult], kind: &str) -> Option<(f64, f64, usize)> {
    let of: Vec<&TileResult> = tiles.iter().filter(|t| t.tile_type == kind).collect();
    let steps: u64 = of.iter().map(|t| t.steps).sum();
    if steps == 0 {
        return None;
    }
    let finite: Vec<&&TileResult> = of.iter().filter(|t| t.cost_of_transport.is_finite()).collect();
    let cot_steps: u64 = finite.iter().map(|t| t.steps).sum();
    let cot = finite.iter().map(|t| t.steps as f64 * t.cost_of_transport).sum::<f64>() / cot_steps as f64;
    let speed = of.iter().map(|t| t.steps as f64 * t.mean_speed).sum::<f64>() / steps as f64;
    Some((cot, speed, of.iter().map(|t| t.falls).sum()))
}

/// The touchdowns per policy and speed (`SpeedResult::impacts`), means over seeds: how fast
/// the feet land, the kinetic energy a plastic impact removes per touchdown with the joints
/// free and locked, per metre and as a share of Σ|τ q̇| dt, ξ at touchdown, and MuJoCo's
/// impulse and kinetic-energy drop over the impact window. Empty unless every seed has them.
pub fn impact_table(speeds: &[f64], policies: &[PolicyResults]) -> String {
    if !every_result(policies, |r| r.impacts.is_some()) {
        return String::new();
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| policy | speed | touchdowns per foot and second | touchdown speed [m/s] | loss per touchdown, joints free / locked [J] | loss per metre [J/m] | share of Σ\\|τ q̇\\| | ξ at touchdown | MuJoCo: impulse [N s] / kinetic-energy drop [J] |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for p in policies {
        for (k, v) in speeds.iter().enumerate() {
            let v = speed_cell(p, k, *v);
            let all: Vec<&crate::protocol::Impacts> =
                p.seeds.iter().filter_map(|sd| sd[k].impacts.as_ref()).collect();
            let m = |f: &dyn Fn(&crate::protocol::Impacts) -> f64| {
                mean(&all.iter().map(|e| f(e)).collect::<Vec<_>>())
            };
            let _ = writeln!(
                s,
                "| {} | {v} | {:.2} | {:.2} | {} / {} | {} | {:.1} % | {} | {} / {} |",
                p.name,
                m(&|e| e.rate_per_foot),
                m(&|e| e.touchdown_speed),
                fmt(m(&|e| e.loss_plastic)),
                fmt(m(&|e| e.loss_locked)),
                fmt(m(&|e| e.loss_per_metre)),
                100.0 * m(&|e| e.share_of_mechanical),
                fmt(m(&|e| e.xi)),
                fmt(m(&|e| e.impulse)),
                fmt(m(&|e| e.kinetic_drop)),
            );
        }
    }
    s.push_str(flagged_rows_note(&s));
    s
}

/// Per speed, seed by seed: does the change in impact loss per metre explain the change in
/// CoT? Pearson's r between the two relative changes (IMF against its baseline, paired by
/// seed), over the seeds whose CoT cell is flagged in neither, as the CoT changes beside it.
pub fn impact_cot_correlation(speeds: &[f64], baseline: &PolicyResults, with_imf: &PolicyResults) -> String {
    let n = baseline.seeds.len().min(with_imf.seeds.len());
    let cells: Vec<String> = (0..speeds.len())
        .map(|k| {
            let kept = kept_pairs(baseline, with_imf, Column::Cot(k), false);
            let rel = |c: Column| -> Vec<f64> {
                let (b, w) = (baseline.values(c), with_imf.values(c));
                kept.iter().map(|&i| (w[i] - b[i]) / b[i]).collect()
            };
            let (impact, cot) = (rel(Column::ImpactPerMetre(k)), rel(Column::Cot(k)));
            let seeds = if kept.len() < n { seeds_kept(kept.len(), n) } else { format!("{n} seeds") };
            format!("{} m/s: r = {} ({seeds})", speeds[k], fmt(crate::stats::pearson(&impact, &cot)))
        })
        .collect();
    format!(
        "\nSeed by seed, the change in impact loss per metre against the change in CoT (Pearson r): {}.\n",
        cells.join("; ")
    )
}
