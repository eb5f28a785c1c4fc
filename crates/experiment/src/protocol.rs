//! The evaluation protocol (docs/study.md): a policy walks straight ahead at fixed commanded
//! speeds in many worlds with domain randomisation and noise off; after a settling period a
//! fixed window is measured — Cost of Transport with the measured speed, velocity RMSE per
//! axis, the three power variants, per-joint mean |τ|, traces of power and ξ.

use learn::ppo::ActorCritic;
use serde::{Deserialize, Serialize};
use task::metrics::{MetricsAccumulator, Power};
use task::{LocomotionEnv, TaskConfig};

/// Protocol settings; `Default` is the paper's: 100 worlds at 1.0, 1.5 and 2.0 m/s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    pub worlds: usize,
    pub speeds: Vec<f64>,
    /// Seconds walked before measuring, and seconds measured.
    pub settle_s: f64,
    pub measure_s: f64,
    pub seed: u64,
    /// A run's figures are the mean over its last this many checkpoints, so one unlucky
    /// checkpoint does not decide a run (`imfloco reproduce`).
    pub last_checkpoints: usize,
    /// The impact window after each touchdown over which MuJoCo's impulse and kinetic-energy
    /// drop are measured, s (`sim::impacts`; MuJoCo's default contact time constant).
    pub impact_window_s: f64,
    /// The time a foot must have been out of contact for its next contact to count as a
    /// touchdown, s: a swing, not a contact flickering while the foot slides or settles.
    pub impact_min_air_s: f64,
    /// Rough ground only: the seed of the evaluation terrain (training's default is 1), so
    /// no policy is measured on the tiles it trained on (`TaskConfig::rough_evaluation_terrain`).
    pub rough_terrain_seed: u64,
    /// The share of worlds that may fall in a cell before the report flags it (and leaves it
    /// out of the IMF-vs-baseline change): 0, the paper's flat protocol, flags any fall; the
    /// rough configs allow 0.05, the rough issue's walking criterion (a blind policy's stairs).
    pub max_fallen_share: f64,
}

/// The largest commanded speed the protocol accepts, m/s (the husky runs up to about 2.5).
pub const MAX_EVAL_SPEED: f64 = 10.0;

/// Whether commanded speeds are usable: at least one, each finite and within
/// ±[`MAX_EVAL_SPEED`]; the reason where not (the caller names the option or field).
pub fn check_speeds(speeds: &[f64]) -> std::result::Result<(), String> {
    if speeds.is_empty() {
        return Err("give at least one commanded speed".into());
    }
    match speeds.iter().find(|v| !(v.is_finite() && v.abs() <= MAX_EVAL_SPEED)) {
        Some(v) => Err(format!("{v} m/s is outside ±{MAX_EVAL_SPEED} m/s")),
        None => Ok(()),
    }
}

impl EvalConfig {
    /// Checks ranges; the message names the field (`eval.<field>`, as in a config's `[eval]`).
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |why: String| Err(crate::Error::Config(format!("eval.{why}")));
        if self.worlds == 0 {
            return bad("worlds must be >= 1".into());
        }
        if let Err(why) = check_speeds(&self.speeds) {
            return bad(format!("speeds: {why}"));
        }
        if !(self.settle_s.is_finite() && self.settle_s >= 0.0) {
            return bad(format!("settle_s = {}: must be >= 0 s", self.settle_s));
        }
        if !(self.measure_s.is_finite() && self.measure_s > 0.0) {
            return bad(format!("measure_s = {}: must be > 0 s", self.measure_s));
        }
        if self.last_checkpoints == 0 {
            return bad("last_checkpoints must be >= 1".into());
        }
        if !(0.0..=1.0).contains(&self.max_fallen_share) {
            return bad(format!("max_fallen_share = {}: must be in [0, 1]", self.max_fallen_share));
        }
        for (name, v) in
            [("impact_window_s", self.impact_window_s), ("impact_min_air_s", self.impact_min_air_s)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} = {v}: must be >= 0 s"));
            }
        }
        Ok(())
    }
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            worlds: 100,
            speeds: vec![1.0, 1.5, 2.0],
            settle_s: 2.0,
            measure_s: 5.0,
            seed: 1,
            last_checkpoints: 3,
            impact_window_s: 0.02,
            impact_min_air_s: 0.05,
            rough_terrain_seed: 2,
            max_fallen_share: 0.0,
        }
    }
}

/// What one commanded speed measured.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SpeedResult {
    pub speed: f64,
    /// NaN (JSON `null`) where the measured speed is not positive (`task::metrics::cost_of_transport`).
    #[serde(deserialize_with = "f64_or_nan")]
    pub cost_of_transport: f64,
    /// CoT with the positive-only and the signed power (the paper's `τ·q̇`).
    #[serde(deserialize_with = "f64_or_nan")]
    pub cost_of_transport_positive: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub cost_of_transport_signed: f64,
    pub power_abs: f64,
    pub power_positive: f64,
    pub power_signed: f64,
    pub mean_speed: f64,
    /// RMSE of v_x, v_y, roll rate, pitch rate, yaw rate, and of the planar speed.
    pub rmse: [f64; 5],
    pub speed_rmse: f64,
    /// Mean |τ| per actuator over worlds and steps, N·m, in actuator order.
    pub joint_torque_abs: Vec<f64>,
    /// Mean over worlds of Σ|τ q̇| at each measured step, W.
    pub power_trace: Vec<f64>,
    /// Peak mechanical power: the mean over the measured worlds of each one's largest Σ|τ q̇|
    /// over the measured control steps (each the mean over its physics steps), W — the paper's "peak
    /// mechanical power" (Results, its power figure: traces of one robot; here 100 worlds).
    /// `None` in records written before it was measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_power: Option<f64>,
    /// ξ of each foot of world 0 at each measured step.
    pub xi_trace: Vec<Vec<f64>>,
    /// Mean ξ per foot over worlds and steps.
    #[serde(deserialize_with = "nan_from_null")]
    pub mean_xi: Vec<f64>,
    /// Mean ξ per foot by gait phase: in stance (foot in contact), in swing, and at
    /// touchdown (the first step of a contact: the impact the IMF is about).
    #[serde(default, deserialize_with = "nan_from_null")]
    pub mean_xi_stance: Vec<f64>,
    #[serde(default, deserialize_with = "nan_from_null")]
    pub mean_xi_swing: Vec<f64>,
    #[serde(default, deserialize_with = "nan_from_null")]
    pub mean_xi_touchdown: Vec<f64>,
    /// Fraction of measured steps each foot is in contact.
    #[serde(default)]
    pub duty_factor: Vec<f64>,
    /// What the servos drew from the supply (`sim::servo`); `None` in records written
    /// before the model existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub electrical: Option<Electrical>,
    /// Impacts at touchdown (`sim::impacts`); `None` in records written before they were
    /// measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub impacts: Option<Impacts>,
    /// Rough ground: the same figures per tile type and level (each step counted on the tile
    /// its world stood on when the step began; a fall on the tile it happened on).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tiles: Vec<TileResult>,
    /// Episodes that ended early (falls) during the measurement.
    pub falls: usize,
    /// Worlds that fell at least once during the measurement (absent from records written
    /// before it was counted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worlds_fallen: Option<usize>,
    /// The fallen worlds the protocol tolerates before flagging the cell
    /// (`eval.max_fallen_share` × worlds, summed over averaged checkpoints like the falls);
    /// absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fall_tolerance: Option<usize>,
    pub steps: usize,
}

/// The touchdowns of one commanded speed (`sim::impacts`): the kinetic energy a perfectly
/// plastic impact of the foot point removes with the joints free (½ v⁻ᵀ Λ v⁻) and locked
/// (½ v⁻ᵀ Λ_L v⁻), per touchdown, per metre travelled and as a share of the mechanical energy
/// Σ|τ q̇| dt; what MuJoCo's contact did over the impact window; the same per foot.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Impacts {
    /// Touchdowns measured (all worlds), per foot, and their rate per foot and world-second.
    pub touchdowns: Vec<u64>,
    #[serde(deserialize_with = "f64_or_nan")]
    pub rate_per_foot: f64,
    /// Means per touchdown over all feet, J (losses), m/s (speed), N·s (impulse).
    #[serde(deserialize_with = "f64_or_nan")]
    pub loss_plastic: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub loss_locked: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub touchdown_speed: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub impulse: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub kinetic_drop: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub xi: f64,
    /// Σ loss_plastic over the distance walked, J/m, and over Σ|τ q̇| dt.
    #[serde(deserialize_with = "f64_or_nan")]
    pub loss_per_metre: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub share_of_mechanical: f64,
    /// Per foot: the mean loss_plastic and touchdown speed per touchdown.
    #[serde(deserialize_with = "nan_from_null")]
    pub foot_loss_plastic: Vec<f64>,
    #[serde(deserialize_with = "nan_from_null")]
    pub foot_touchdown_speed: Vec<f64>,
}

impl Impacts {
    /// The mean of several evaluations' figures (touchdowns summed).
    fn mean(all: &[&Impacts]) -> Option<Self> {
        if all.is_empty() {
            return None;
        }
        let n = all.len() as f64;
        let mean = |f: &dyn Fn(&Impacts) -> f64| all.iter().map(|e| f(e)).sum::<f64>() / n;
        let per_foot = |f: &dyn Fn(&Impacts) -> &Vec<f64>| {
            let len = all.iter().map(|e| f(e).len()).min().unwrap_or(0);
            (0..len).map(|k| all.iter().map(|e| f(e)[k]).sum::<f64>() / n).collect()
        };
        let feet = all.iter().map(|e| e.touchdowns.len()).min().unwrap_or(0);
        Some(Self {
            touchdowns: (0..feet).map(|k| all.iter().map(|e| e.touchdowns[k]).sum()).collect(),
            rate_per_foot: mean(&|e| e.rate_per_foot),
            loss_plastic: mean(&|e| e.loss_plastic),
            loss_locked: mean(&|e| e.loss_locked),
            touchdown_speed: mean(&|e| e.touchdown_speed),
            impulse: mean(&|e| e.impulse),
            kinetic_drop: mean(&|e| e.kinetic_drop),
            xi: mean(&|e| e.xi),
            loss_per_metre: mean(&|e| e.loss_per_metre),
            share_of_mechanical: mean(&|e| e.share_of_mechanical),
            foot_loss_plastic: per_foot(&|e| &e.foot_loss_plastic),
            foot_touchdown_speed: per_foot(&|e| &e.foot_touchdown_speed),
        })
    }
}

/// Sums over the touchdowns of a measurement.
#[derive(Debug, Clone, Default)]
struct ImpactSums {
    n: Vec<u64>,
    plastic: Vec<f64>,
    speed: Vec<f64>,
    locked: f64,
    impulse: f64,
    kinetic: f64,
    xi: f64,
}

impl ImpactSums {
    fn add(&mut self, t: &sim::impacts::Touchdown) {
        let k = t.foot;
        if self.n.len() <= k {
            self.n.resize(k + 1, 0);
            self.plastic.resize(k + 1, 0.0);
            self.speed.resize(k + 1, 0.0);
        }
        self.n[k] += 1;
        self.plastic[k] += t.loss_plastic;
        self.speed[k] += t.speed;
        self.locked += t.loss_locked;
        self.impulse += t.impulse;
        self.kinetic += t.kinetic_drop;
        self.xi += t.xi;
    }

    /// With the world-seconds, the distance walked (m) and the mechanical energy (J) of the
    /// same world-steps.
    fn finish(&self, feet: usize, world_seconds: f64, distance: f64, mechanical: f64) -> Impacts {
        let mut s = self.clone();
        s.n.resize(feet, 0);
        s.plastic.resize(feet, 0.0);
        s.speed.resize(feet, 0.0);
        let total = s.n.iter().sum::<u64>();
        let per = |v: f64| if total > 0 { v / total as f64 } else { f64::NAN };
        let plastic: f64 = s.plastic.iter().sum();
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
        Impacts {
            touchdowns: s.n.clone(),
            rate_per_foot: ratio(total as f64, world_seconds * feet as f64),
            loss_plastic: per(plastic),
            loss_locked: per(s.locked),
            touchdown_speed: per(s.speed.iter().sum()),
            impulse: per(s.impulse),
            kinetic_drop: per(s.kinetic),
            xi: per(s.xi),
            loss_per_metre: ratio(plastic, distance),
            share_of_mechanical: ratio(plastic, mechanical),
            foot_loss_plastic: (0..feet).map(|k| ratio(s.plastic[k], s.n[k] as f64)).collect(),
            foot_touchdown_speed: (0..feet).map(|k| ratio(s.speed[k], s.n[k] as f64)).collect(),
        }
    }
}

/// One tile type and level of a rough-ground evaluation.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct TileResult {
    pub tile_type: String,
    pub level: usize,
    /// World-steps measured on such tiles.
    pub steps: u64,
    pub power_abs: f64,
    pub mean_speed: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub cost_of_transport: f64,
    /// RMSE of v_x against the command, m/s.
    pub rmse_vx: f64,
    pub falls: usize,
}

/// Sums per (tile type, level), turned into [`TileResult`]s at the end.
#[derive(Debug, Clone, Default)]
struct TileSums {
    /// By (type index, level).
    cells: std::collections::BTreeMap<(usize, usize), TileCell>,
}

/// One (type, level)'s world-steps, Σ power, Σ speed, Σ e_vx² and falls.
#[derive(Debug, Clone, Copy, Default)]
struct TileCell(u64, f64, f64, f64, usize);

impl TileSums {
    fn add(&mut self, type_index: usize, level: usize, m: &task::metrics::StepMetrics, fell: bool) {
        let c = self.cells.entry((type_index, level)).or_default();
        c.0 += 1;
        c.1 += m.power.abs;
        c.2 += m.speed_xy;
        c.3 += m.velocity_error[0].powi(2);
        c.4 += usize::from(fell);
    }

    /// A fall with no step to measure (a blow-up).
    fn add_fall(&mut self, type_index: usize, level: usize) {
        self.cells.entry((type_index, level)).or_default().4 += 1;
    }

    fn finish(&self, mass: f64) -> Vec<TileResult> {
        self.cells
            .iter()
            .map(|(&(k, level), &TileCell(n, p, v, e, falls))| {
                let n_f = n.max(1) as f64;
                TileResult {
                    tile_type: sim::terrain::TILE_TYPE_NAMES[k].to_string(),
                    level,
                    steps: n,
                    power_abs: p / n_f,
                    mean_speed: v / n_f,
                    cost_of_transport: task::metrics::cost_of_transport(p / n_f, mass, v / n_f),
                    rmse_vx: (e / n_f).sqrt(),
                    falls,
                }
            })
            .collect()
    }
}

/// The servos' side of one commanded speed, from their datasheet model (`sim::servo`): the
/// power the supply delivers, its Cost of Transport, and how often the joints asked for more
/// than the servo can give.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Electrical {
    /// Mean power the supply delivers to all actuators, W, and the CoT with it (measured speed).
    pub power: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub cost_of_transport: f64,
    /// The share of `power` that heats the windings (I² R).
    #[serde(deserialize_with = "f64_or_nan")]
    pub copper_share: f64,
    /// Per actuator: the share of physics steps whose torque lay outside the torque–speed
    /// envelope, and the largest |q̇| seen, rad/s.
    pub outside_envelope: Vec<f64>,
    pub peak_joint_speed: Vec<f64>,
    /// The model's no-load speed, rad/s, and supply voltage, V.
    pub no_load_speed: f64,
    pub supply_voltage: f64,
}

impl Electrical {
    /// The mean of several evaluations' figures (peak speeds: the largest).
    fn mean(all: &[&Electrical]) -> Option<Self> {
        let first = *all.first()?;
        let n = all.len() as f64;
        let mean = |f: &dyn Fn(&Electrical) -> f64| all.iter().map(|e| f(e)).sum::<f64>() / n;
        let per_joint = |f: &dyn Fn(&Electrical) -> &Vec<f64>, combine: fn(f64, f64) -> f64, scale: f64| {
            let len = all.iter().map(|e| f(e).len()).min().unwrap_or(0);
            (0..len).map(|j| all.iter().map(|e| f(e)[j]).fold(0.0, combine) * scale).collect()
        };
        Some(Self {
            power: mean(&|e| e.power),
            cost_of_transport: mean(&|e| e.cost_of_transport),
            copper_share: mean(&|e| e.copper_share),
            outside_envelope: per_joint(&|e| &e.outside_envelope, |a, b| a + b, 1.0 / n),
            peak_joint_speed: per_joint(&|e| &e.peak_joint_speed, f64::max, 1.0),
            ..first.clone()
        })
    }
}

/// Sums of the servos' figures over a measurement, turned into [`Electrical`] at its end.
#[derive(Debug, Clone, Default)]
struct ElectricalSums {
    electrical: f64,
    copper: f64,
    world_steps: u64,
    outside: Vec<u64>,
    physics_steps: u64,
    peak: Vec<f64>,
}

impl ElectricalSums {
    fn add(&mut self, s: &sim::ServoStep) {
        self.outside.resize(s.outside_envelope.len(), 0);
        self.peak.resize(s.peak_speed.len(), 0.0);
        self.electrical += s.power.electrical;
        self.copper += s.power.copper;
        self.world_steps += 1;
        self.physics_steps += u64::from(s.samples);
        self.outside.iter_mut().zip(&s.outside_envelope).for_each(|(a, b)| *a += u64::from(*b));
        self.peak.iter_mut().zip(&s.peak_speed).for_each(|(a, b)| *a = a.max(*b));
    }

    fn finish(&self, servo: &sim::ServoConfig, mass: f64, speed: f64) -> Electrical {
        let power = self.electrical / self.world_steps.max(1) as f64;
        let physics = self.physics_steps.max(1) as f64;
        Electrical {
            power,
            cost_of_transport: task::metrics::cost_of_transport(power, mass, speed),
            copper_share: if self.electrical > 0.0 { self.copper / self.electrical } else { f64::NAN },
            outside_envelope: self.outside.iter().map(|&c| c as f64 / physics).collect(),
            peak_joint_speed: self.peak.clone(),
            no_load_speed: servo.no_load_speed,
            supply_voltage: servo.supply_voltage,
        }
    }
}

/// A number JSON holds as `null` when it was NaN (serde_json writes NaN so).
pub(crate) fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The mean of several evaluations of one run (each a result per speed, same speeds): every
/// scalar and per-joint / per-foot figure averaged, falls, fallen worlds and steps summed, the traces of the
/// last evaluation kept (a trace is one gait, not a statistic).
pub fn average_results(evals: &[Vec<SpeedResult>]) -> Vec<SpeedResult> {
    let Some(last) = evals.last() else {
        return Vec::new();
    };
    let n = evals.len() as f64;
    let mean = |f: &dyn Fn(&Vec<SpeedResult>) -> f64| evals.iter().map(f).sum::<f64>() / n;
    let mean_vec = |k: usize, f: &dyn Fn(&SpeedResult) -> &Vec<f64>| -> Vec<f64> {
        // Records written before a field existed hold it empty: the common length.
        let len = evals.iter().map(|e| f(&e[k]).len()).min().unwrap_or(0);
        (0..len).map(|i| evals.iter().map(|e| f(&e[k])[i]).sum::<f64>() / n).collect()
    };
    (0..last.len())
        .map(|k| SpeedResult {
            speed: last[k].speed,
            cost_of_transport: mean(&|e| e[k].cost_of_transport),
            cost_of_transport_positive: mean(&|e| e[k].cost_of_transport_positive),
            cost_of_transport_signed: mean(&|e| e[k].cost_of_transport_signed),
            power_abs: mean(&|e| e[k].power_abs),
            power_positive: mean(&|e| e[k].power_positive),
            power_signed: mean(&|e| e[k].power_signed),
            mean_speed: mean(&|e| e[k].mean_speed),
            rmse: std::array::from_fn(|i| mean(&|e| e[k].rmse[i])),
            speed_rmse: mean(&|e| e[k].speed_rmse),
            joint_torque_abs: mean_vec(k, &|r| &r.joint_torque_abs),
            power_trace: last[k].power_trace.clone(),
            peak_power: evals.iter().map(|e| e[k].peak_power).sum::<Option<f64>>().map(|p| p / n),
            xi_trace: last[k].xi_trace.clone(),
            mean_xi: mean_vec(k, &|r| &r.mean_xi),
            mean_xi_stance: mean_vec(k, &|r| &r.mean_xi_stance),
            mean_xi_swing: mean_vec(k, &|r| &r.mean_xi_swing),
            mean_xi_touchdown: mean_vec(k, &|r| &r.mean_xi_touchdown),
            duty_factor: mean_vec(k, &|r| &r.duty_factor),
            impacts: evals
                .iter()
                .map(|e| e[k].impacts.as_ref())
                .collect::<Option<Vec<_>>>()
                .and_then(|all| Impacts::mean(&all)),
            tiles: average_tiles(&evals.iter().map(|e| e[k].tiles.as_slice()).collect::<Vec<_>>()),
            electrical: evals
                .iter()
                .map(|e| e[k].electrical.as_ref())
                .collect::<Option<Vec<_>>>()
                .and_then(|all| Electrical::mean(&all)),
            falls: evals.iter().map(|e| e[k].falls).sum(),
            worlds_fallen: evals.iter().map(|e| e[k].worlds_fallen).sum(),
            fall_tolerance: evals.iter().map(|e| e[k].fall_tolerance).sum(),
            steps: evals.iter().map(|e| e[k].steps).sum(),
        })
        .collect()
}

/// The mean of several evaluations' per-tile figures (steps and falls summed), tile by tile.
fn average_tiles(all: &[&[TileResult]]) -> Vec<TileResult> {
    // By (type, level), in the tables' order; a tile some evaluations never reached (few worlds)
    // is the mean of those that did.
    let order = |t: &TileResult| {
        (sim::terrain::TILE_TYPE_NAMES.iter().position(|n| *n == t.tile_type).unwrap_or(usize::MAX), t.level)
    };
    let mut by_tile: std::collections::BTreeMap<(usize, usize), Vec<&TileResult>> = Default::default();
    for t in all.iter().flat_map(|t| t.iter()) {
        by_tile.entry(order(t)).or_default().push(t);
    }
    by_tile
        .into_values()
        .map(|ts| {
            let n = ts.len() as f64;
            let mean = |f: &dyn Fn(&TileResult) -> f64| ts.iter().map(|t| f(t)).sum::<f64>() / n;
            TileResult {
                steps: ts.iter().map(|t| t.steps).sum(),
                power_abs: mean(&|t| t.power_abs),
                mean_speed: mean(&|t| t.mean_speed),
                cost_of_transport: mean(&|t| t.cost_of_transport),
                rmse_vx: mean(&|t| t.rmse_vx),
                falls: ts.iter().map(|t| t.falls).sum(),
                ..ts[0].clone()
            }
        })
        .collect()
}

/// A measured speed more than this fraction off the command makes a cell unreliable: CoT at
/// another speed is not the Cost of Transport of the commanded task.
pub const SPEED_FLAG_FRACTION: f64 = 0.2;

impl SpeedResult {
    /// Why this cell is not a fair Cost of Transport of the commanded speed, if it is not:
    /// the measured speed off by more than 20 %, or falls during the measurement — any fall,
    /// or where the protocol tolerates some (`fall_tolerance`), more fallen worlds than that.
    pub fn flag(&self) -> Option<String> {
        let mut why = Vec::new();
        if (self.mean_speed - self.speed).abs() > SPEED_FLAG_FRACTION * self.speed.abs() {
            why.push(format!("measured {:.2} m/s at {} m/s commanded", self.mean_speed, self.speed));
        }
        match (self.fall_tolerance, self.worlds_fallen) {
            (Some(allowed), Some(fallen)) if fallen > allowed => {
                why.push(format!("{} falls, {fallen} worlds fell (tolerated: {allowed})", self.falls))
            }
            (Some(_), Some(_)) => {}
            _ if self.falls > 0 => why.push(format!("{} falls", self.falls)),
            _ => {}
        }
        (!why.is_empty()).then(|| why.join(", "))
    }
}

/// A vector whose NaN entries JSON holds as `null` (serde_json writes NaN so).
fn nan_from_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let v: Vec<Option<f64>> = Vec::deserialize(d)?;
    Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}

/// Each world's foot contacts at the step before, for [`PhaseXi`]'s touchdowns (contact now,
/// none before). After a world's reset a foot that is in the air lands once before its
/// touchdowns count: that landing is the spawn drop (`task::env`'s spawn clearance), not a step
/// of the gait, as `sim::impacts` treats it.
struct FootContacts {
    last: Vec<Vec<bool>>,
    /// Per world and foot: whether it has touched the ground since the world's last reset.
    armed: Vec<Vec<bool>>,
}

impl FootContacts {
    fn new(contacts: Vec<Vec<bool>>) -> Self {
        let armed = contacts.iter().map(|c| vec![true; c.len()]).collect();
        Self { last: contacts, armed }
    }

    /// World `i`'s contacts before this step as touchdowns read them: a foot not yet landed since
    /// a reset reads as in contact, so its spawn landing is no touchdown.
    fn before(&self, i: usize) -> Vec<bool> {
        self.last[i].iter().zip(&self.armed[i]).map(|(l, a)| *l || !*a).collect()
    }

    /// World `i`'s contacts after this step.
    fn after(&mut self, i: usize, contact: &[bool]) {
        self.last[i].copy_from_slice(contact);
        self.armed[i].iter_mut().zip(contact).for_each(|(a, c)| *a |= *c);
    }

    /// World `i` was reset at this step (a fall or a timeout): its feet start a new episode.
    fn reset(&mut self, i: usize) {
        self.armed[i].fill(false);
    }
}

/// Sums of ξ per foot by gait phase over worlds and steps.
struct PhaseXi {
    /// Per foot: (sum, count) in stance, in swing, at touchdown; steps in contact, steps.
    stance: Vec<(f64, usize)>,
    swing: Vec<(f64, usize)>,
    touchdown: Vec<(f64, usize)>,
    contact: Vec<(usize, usize)>,
}

impl PhaseXi {
    fn new(feet: usize) -> Self {
        Self {
            stance: vec![(0.0, 0); feet],
            swing: vec![(0.0, 0); feet],
            touchdown: vec![(0.0, 0); feet],
            contact: vec![(0, 0); feet],
        }
    }

    /// One world's step: ξ and contact per foot, and contact at the step before.
    fn add(&mut self, xi: &[f64], contact: &[bool], last: &[bool]) {
        for k in 0..xi.len() {
            self.contact[k].0 += usize::from(contact[k]);
            self.contact[k].1 += 1;
            if !xi[k].is_finite() {
                continue;
            }
            let phase = if contact[k] { &mut self.stance[k] } else { &mut self.swing[k] };
            *phase = (phase.0 + xi[k], phase.1 + 1);
            if contact[k] && !last[k] {
                self.touchdown[k] = (self.touchdown[k].0 + xi[k], self.touchdown[k].1 + 1);
            }
        }
    }

    /// Means (NaN where a phase never occurred): stance, swing, touchdown, duty factor.
    fn means(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
        let mean = |v: &[(f64, usize)]| {
            v.iter().map(|(s, c)| if *c > 0 { s / *c as f64 } else { f64::NAN }).collect()
        };
        let duty = self.contact.iter().map(|(c, n)| *c as f64 / (*n).max(1) as f64).collect();
        (mean(&self.stance), mean(&self.swing), mean(&self.touchdown), duty)
    }
}

/// The worlds of one commanded speed: the task's evaluation variant (`cfg.worlds` worlds,
/// episodes longer than the windows, the evaluation terrain on rough ground), every world
/// commanded `speed` straight ahead, its servos' electrical side and its touchdowns measured.
fn evaluation_env(
    task: &TaskConfig,
    cfg: &EvalConfig,
    speed: f64,
    farthest: f64,
) -> Result<LocomotionEnv, task::env::EnvError> {
    let mut t = task.for_evaluation(speed, cfg.worlds, (cfg.settle_s + cfg.measure_s) * 2.0 + 1.0);
    t.env.seed = cfg.seed;
    if t.terrain.kind == sim::TerrainKind::Rough {
        t.rough_evaluation_terrain(cfg.rough_terrain_seed, farthest);
    }
    let mut env = LocomotionEnv::new(t)?;
    env.set_commands([speed, 0.0, 0.0]);
    let steps = |s: f64| (s / env.cfg.sim.timestep).round().max(0.0) as usize;
    let (window, min_air) = (steps(cfg.impact_window_s).max(1), steps(cfg.impact_min_air_s));
    let sim::Worlds { robot, worlds, .. } = &mut env.worlds;
    for w in worlds.iter_mut() {
        w.measure_servos();
        w.track_impacts(robot, window, min_air);
    }
    Ok(env)
}

/// On rough ground, what the protocol needs of its settings (docs/rough.md): an evaluation
/// terrain other than the training one, and speeds straight ahead (+x, through rising levels;
/// behind level 0 there is only the border).
fn check_rough_protocol(task: &TaskConfig, cfg: &EvalConfig) -> Result<(), task::env::EnvError> {
    if task.terrain.kind != sim::TerrainKind::Rough {
        return Ok(());
    }
    let bad = |why: String| Err(task::env::EnvError::Input(why));
    if cfg.rough_terrain_seed == task.terrain.seed {
        return bad(format!(
            "eval.rough_terrain_seed = {} is the training terrain's seed (terrain.seed): the policy \
             would be measured on the tiles it trained on; choose another",
            cfg.rough_terrain_seed
        ));
    }
    if let Some(v) = cfg.speeds.iter().find(|v| **v < 0.0) {
        return bad(format!(
            "eval.speeds: {v} m/s on rough ground: the protocol walks +x through rising levels, and a \
             world walking backwards leaves the terrain behind level 0"
        ));
    }
    Ok(())
}

/// Runs the protocol for `policy` (trained with `task`), on `task`'s terrain.
pub fn evaluate(
    policy: &mut ActorCritic,
    task: &TaskConfig,
    cfg: &EvalConfig,
) -> Result<Vec<SpeedResult>, task::env::EnvError> {
    let mut out = Vec::new();
    let farthest = cfg.speeds.iter().fold(0.0_f64, |m, v| m.max(v.abs())) * (cfg.settle_s + cfg.measure_s);
    check_rough_protocol(task, cfg)?;
    for &speed in &cfg.speeds {
        let mut env = evaluation_env(task, cfg, speed, farthest)?;
        let dt = env.cfg.sim.control_dt();
        let (settle, measure) = ((cfg.settle_s / dt).round() as usize, (cfg.measure_s / dt).round() as usize);
        if measure == 0 {
            return Err(task::env::EnvError::Input(format!(
                "eval.measure_s = {} s is under half a control step ({dt} s): nothing would be measured",
                cfg.measure_s
            )));
        }
        let n = env.num_envs();
        for _ in 0..settle {
            let actions = policy.act_inference(env.observations(), n);
            env.step(&actions);
        }
        env.take_metrics();
        env.worlds.worlds.iter_mut().for_each(|w| drop(w.take_touchdowns()));
        let mut impacts = ImpactSums::default();
        let na = env.num_actions();
        let nf = env.tasks[0].metrics.xi.len();
        let mut r = SpeedResult {
            speed,
            joint_torque_abs: vec![0.0; na],
            mean_xi: vec![0.0; nf],
            ..Default::default()
        };
        let mut xi_count = vec![0usize; nf];
        let mut phases = PhaseXi::new(nf);
        let mut servos = ElectricalSums::default();
        let mut tiles = TileSums::default();
        let tile_of = |env: &LocomotionEnv, i: usize| -> Option<(usize, usize)> {
            let t = env.terrain.as_ref()?;
            let q = env.worlds.worlds[i].dynamics.data().qpos();
            let (level, column) = t.tile_at(q[0], q[1])?;
            Some((t.tile_types[column].index(), level))
        };
        let mut on_tile: Vec<Option<(usize, usize)>> = (0..n).map(|i| tile_of(&env, i)).collect();
        let mut contacts = FootContacts::new((0..n).map(|i| env.tasks[i].metrics.contact.clone()).collect());
        let mut live_steps = 0usize;
        let mut fallen = vec![false; n];
        // Each world's largest step; −∞ for one that never had a live step (blown up at once).
        let mut peak = vec![f64::NEG_INFINITY; n];
        for _ in 0..measure {
            let actions = policy.act_inference(env.observations(), n);
            env.step(&actions);
            let fell: Vec<bool> = env.dones().iter().zip(env.timeouts()).map(|(d, t)| *d && !*t).collect();
            r.falls += fell.iter().filter(|f| **f).count();
            fallen.iter_mut().zip(&fell).for_each(|(a, f)| *a |= *f);
            let (mut p, mut live) = (0.0, 0usize);
            for i in 0..n {
                if env.tasks[i].blew_up {
                    // No state to measure: its metrics are the step before (a fall all the same).
                    if let Some((k, level)) = on_tile[i] {
                        tiles.add_fall(k, level);
                    }
                    continue;
                }
                live += 1;
                let m = &env.tasks[i].metrics;
                p += m.power.abs;
                peak[i] = peak[i].max(m.power.abs);
                r.joint_torque_abs.iter_mut().zip(&m.torque_abs).for_each(|(a, b)| *a += b);
                for (k, x) in m.xi.iter().enumerate().filter(|(_, x)| x.is_finite()) {
                    r.mean_xi[k] += x;
                    xi_count[k] += 1;
                }
                phases.add(&m.xi, &m.contact, &contacts.before(i));
                servos.add(&m.servo);
                if let Some((k, level)) = on_tile[i] {
                    tiles.add(k, level, m, fell[i]);
                }
                contacts.after(i, &m.contact);
            }
            env.dones().iter().enumerate().filter(|(_, d)| **d).for_each(|(i, _)| contacts.reset(i));
            r.power_trace.push(p / live.max(1) as f64);
            live_steps += live;
            on_tile.iter_mut().enumerate().for_each(|(i, t)| *t = tile_of(&env, i));
            for w in env.worlds.worlds.iter_mut() {
                w.take_touchdowns().iter().for_each(|t| impacts.add(t));
            }
            r.xi_trace.push(env.tasks[0].metrics.xi.clone());
        }
        let m: MetricsAccumulator = env.take_metrics();
        let mass = env.mass();
        let Power { abs, positive, signed } = m.mean_power();
        r.power_abs = abs;
        r.power_positive = positive;
        r.power_signed = signed;
        r.mean_speed = m.mean_speed();
        r.cost_of_transport = m.cost_of_transport(mass);
        r.cost_of_transport_positive = task::metrics::cost_of_transport(positive, mass, r.mean_speed);
        r.cost_of_transport_signed = task::metrics::cost_of_transport(signed, mass, r.mean_speed);
        r.rmse = m.velocity_rmse();
        r.speed_rmse = m.speed_rmse();
        r.electrical = Some(servos.finish(&task.sim.servo, mass, r.mean_speed));
        r.tiles = tiles.finish(mass);
        // Over the measured world-steps: their time, the distance walked, Σ|τ q̇| dt.
        let world_seconds = m.steps as f64 * dt;
        r.impacts = Some(impacts.finish(
            nf,
            world_seconds,
            r.mean_speed * world_seconds,
            r.power_abs * world_seconds,
        ));
        r.steps = m.steps as usize;
        r.worlds_fallen = Some(fallen.iter().filter(|f| **f).count());
        let measured: Vec<f64> = peak.into_iter().filter(|p| p.is_finite()).collect();
        r.peak_power = (!measured.is_empty()).then(|| measured.iter().sum::<f64>() / measured.len() as f64);
        let tolerated = (cfg.max_fallen_share * n as f64 + 1e-9).floor() as usize;
        r.fall_tolerance = (tolerated > 0).then_some(tolerated);
        r.joint_torque_abs.iter_mut().for_each(|v| *v /= live_steps.max(1) as f64);
        r.mean_xi.iter_mut().zip(&xi_count).for_each(|(v, c)| *v /= (*c).max(1) as f64);
        (r.mean_xi_stance, r.mean_xi_swing, r.mean_xi_touchdown, r.duty_factor) = phases.means();
        out.push(r);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::{FootContacts, PhaseXi};

    #[test]
    fn the_spawn_landing_after_a_reset_is_no_touchdown() {
        // One world, one foot, ξ = 1 at every step: in stance, the world falls and is reset
        // (spawned in the air), lands (the spawn drop), swings, touches down (a step).
        let (mut p, mut c) = (PhaseXi::new(1), FootContacts::new(vec![vec![true]]));
        let steps =
            [(true, false), (true, true), (false, false), (true, false), (false, false), (true, false)];
        for (contact, reset) in steps {
            p.add(&[1.0], &[contact], &c.before(0));
            c.after(0, &[contact]);
            if reset {
                c.reset(0);
            }
        }
        let touchdowns = p.touchdown[0].1;
        assert_eq!(touchdowns, 1, "the landing at step 4 is the spawn drop; step 6 is a touchdown");
    }

    #[test]
    fn xi_is_split_by_stance_swing_and_touchdown() {
        // One foot over five steps: swing, touchdown, stance, stance (ξ not computed), swing.
        let mut p = PhaseXi::new(1);
        let steps = [(0.5, false), (0.4, true), (0.2, true), (f64::NAN, true), (0.6, false)];
        let mut last = [false];
        for (xi, c) in steps {
            p.add(&[xi], &[c], &last);
            last = [c];
        }
        let (stance, swing, touchdown, duty) = p.means();
        assert!((stance[0] - 0.3).abs() < 1e-12, "{stance:?}");
        assert!((swing[0] - 0.55).abs() < 1e-12, "{swing:?}");
        assert!((touchdown[0] - 0.4).abs() < 1e-12, "{touchdown:?}");
        assert!((duty[0] - 0.6).abs() < 1e-12, "{duty:?}");
        assert!(PhaseXi::new(1).means().2[0].is_nan(), "no touchdown: NaN, not 0");
    }

    #[test]
    fn a_phase_that_never_occurred_survives_the_json_round_trip() {
        let r = super::SpeedResult { mean_xi_touchdown: vec![0.2, f64::NAN], ..Default::default() };
        let back: super::SpeedResult = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back.mean_xi_touchdown[0], 0.2);
        assert!(back.mean_xi_touchdown[1].is_nan());
    }
}
