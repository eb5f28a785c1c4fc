//! The evaluation protocol and the report tables.

use experiment::config::ExperimentConfig;
use experiment::protocol::{EvalConfig, Impacts, SpeedResult, average_results, evaluate};
use experiment::report::{
    PolicyResults, change, change_on, impact_cot_correlation, peak_columns, peak_table, pooled_levels,
    power_table, table, tile_table,
};
use experiment::trainer;
use std::path::PathBuf;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn tiny_trainer() -> trainer::Trainer {
    let text = std::fs::read_to_string(format!("{ROOT}/configs/hand_crafted_imf_flat.toml")).unwrap();
    let mut cfg = ExperimentConfig::from_toml(&text).unwrap();
    cfg.task.robot.model = PathBuf::from(format!("{ROOT}/models/husky/husky.xml"));
    cfg.task.env.num_worlds = 4;
    cfg.task.sim.threads = 2;
    cfg.ppo.steps_per_env = 4;
    cfg.ppo.actor_hidden = vec![32, 32];
    cfg.ppo.critic_hidden = vec![32, 32];
    trainer::new(cfg).unwrap()
}

#[test]
fn evaluation_is_deterministic_and_measures_what_it_reports() {
    let mut t = tiny_trainer();
    t.iteration();
    let protocol = EvalConfig {
        worlds: 6,
        speeds: vec![1.0, 2.0],
        settle_s: 0.2,
        measure_s: 0.4,
        seed: 3,
        ..Default::default()
    };
    let task = t.env.cfg.clone();
    let a = evaluate(&mut t.ppo.policy, &task, &protocol).unwrap();
    let b = evaluate(&mut t.ppo.policy, &task, &protocol).unwrap();
    // Compared as JSON: a gait phase that never occurred in the short window is NaN in both.
    let json = |r: &Vec<experiment::protocol::SpeedResult>| serde_json::to_string(r).unwrap();
    assert_eq!(json(&a), json(&b), "same checkpoint and seed, same results");
    for r in &a {
        assert_eq!(r.steps, 6 * 20);
        let fallen = r.worlds_fallen.expect("counted");
        assert!(fallen <= r.falls.min(6) && (fallen > 0) == (r.falls > 0), "{fallen} of {} falls", r.falls);
        assert_eq!(r.power_trace.len(), 20);
        assert_eq!(r.joint_torque_abs.len(), 12);
        // The servos hold the robot up: every actuated joint carries torque.
        assert!(r.joint_torque_abs.iter().all(|t| *t > 0.0 && *t <= 10.6), "{:?}", r.joint_torque_abs);
        assert!(r.mean_xi.iter().all(|x| (0.0..1.0).contains(x) && *x > 0.0), "ξ measured: {:?}", r.mean_xi);
        // CoT from the reported mean power and speed.
        let cot = r.power_abs / (6.7 * 9.81 * r.mean_speed);
        assert!((r.cost_of_transport - cot).abs() < 1e-9 * cot.abs(), "{} vs {cot}", r.cost_of_transport);
        assert!(r.power_positive <= r.power_abs + 1e-12 && r.power_signed.abs() <= r.power_abs + 1e-12);
        // Peak power, the mean of each world's largest step: above the mean power and above
        // the largest step of the worlds' mean trace (the worlds' peaks fall on other steps).
        let peak = r.peak_power.expect("peak power");
        let trace_max = r.power_trace.iter().copied().fold(0.0, f64::max);
        assert!(peak > trace_max && trace_max > r.power_abs, "{peak} {trace_max} {}", r.power_abs);
        // The servos' supply pays at least the winding's heat; the shares are shares.
        let e = r.electrical.as_ref().expect("electrical figures");
        assert!(e.power > 0.0 && (0.0..=1.0).contains(&e.copper_share), "{e:?}");
        assert_eq!(e.outside_envelope.len(), 12);
        assert!(e.outside_envelope.iter().all(|s| (0.0..=1.0).contains(s)));
        assert!(e.peak_joint_speed.iter().all(|w| *w >= 0.0) && e.no_load_speed > 4.0);
        assert!(r.tiles.is_empty(), "flat ground has no tiles");
        // Touchdowns: per foot; a plastic impact with the joints free removes at most what it
        // would with them locked (Λ ≤ Λ_L).
        let i = r.impacts.as_ref().expect("impact figures");
        assert_eq!(i.touchdowns.len(), 4);
        // The rate is per foot and world-second of the measured steps (6 worlds × 0.4 s).
        let total = i.touchdowns.iter().sum::<u64>() as f64;
        assert!((i.rate_per_foot - total / (6.0 * 0.4 * 4.0)).abs() < 1e-9, "{i:?}");
        if total > 0.0 {
            assert!(i.loss_plastic <= i.loss_locked + 1e-12 && i.loss_plastic >= 0.0, "{i:?}");
            // Per metre: the losses' sum over the distance walked (mean speed × world-seconds),
            // and over Σ|τ q̇| dt.
            let sum = i.loss_plastic * total;
            assert!(
                (i.loss_per_metre - sum / (r.mean_speed * 6.0 * 0.4)).abs() < 1e-9 * i.loss_per_metre,
                "{i:?}"
            );
            assert!((i.share_of_mechanical - sum / (r.power_abs * 6.0 * 0.4)).abs() < 1e-9, "{i:?}");
        }
    }
    let other = EvalConfig { seed: 4, ..protocol.clone() };
    assert_ne!(evaluate(&mut t.ppo.policy, &task, &other).unwrap(), a, "another seed, other worlds");
    // One world: its peak is the largest step of its trace, exactly.
    let one = EvalConfig { worlds: 1, ..protocol };
    for r in evaluate(&mut t.ppo.policy, &task, &one).unwrap() {
        let trace_max = r.power_trace.iter().copied().fold(0.0, f64::max);
        assert_eq!(r.peak_power, Some(trace_max), "{} m/s", r.speed);
    }
}

fn result(speed: f64, cot: f64, pitch: f64) -> SpeedResult {
    SpeedResult {
        speed,
        mean_speed: speed,
        cost_of_transport: cot,
        rmse: [0.1, 0.0, 0.2, pitch, 0.05],
        joint_torque_abs: vec![1.0, 2.0],
        ..Default::default()
    }
}

#[test]
fn report_tables_from_a_synthetic_result() {
    let speeds = [1.0, 2.0];
    let base = PolicyResults {
        name: "Hand-crafted w/o IMF".into(),
        seeds: vec![
            vec![result(1.0, 1.0, 0.4), result(2.0, 0.8, 0.6)],
            vec![result(1.0, 1.2, 0.4), result(2.0, 0.8, 0.6)],
        ],
        seed_ids: vec![1, 2],
    };
    let imf = PolicyResults {
        name: "Hand-crafted w/ IMF".into(),
        seeds: vec![
            vec![result(1.0, 0.9, 0.3), result(2.0, 0.6, 0.5)],
            vec![result(1.0, 0.9, 0.3), result(2.0, 0.6, 0.5)],
        ],
        seed_ids: vec![1, 2],
    };
    let t = table(&speeds, &[base.clone(), imf.clone()]);
    assert!(
        t.contains("| policy | CoT 1 m/s | CoT 2 m/s | RMSE pitch | RMSE roll | RMSE yaw | RMSE v_x |"),
        "{t}"
    );
    // Means over seeds with their spread: CoT at 1 m/s is 1.1 ± 0.141 for the baseline.
    assert!(t.contains("| Hand-crafted w/o IMF | 1.100 ± 0.141 | 0.800 ± 0.000 | 0.500 ± 0.000 |"), "{t}");
    let c = change(&speeds, &base, &imf, false);
    // Paired by seed: (0.9 − 1.0)/1.0 = −10 % and (0.9 − 1.2)/1.2 = −25 % → −17.5 %; the
    // bootstrap's means of two seeds are −25, −17.5, −10 (¼, ½, ¼), so the 95 % interval is
    // [−25, −10]; Student's t interval with one degree of freedom is −17.5 ± 12.706 · 7.5 =
    // [−112.8, +77.8]; the IMF policy is better in every seed pair, P = 1. The paired t-test:
    // t = −17.5 / 7.5 with one degree of freedom, p = 1 − 2 atan(7/3) / π = 0.258; the other
    // CoT cell has no spread and no test, so Holm's family is this one cell.
    assert!(
        c.contains("| change, 2 seed(s) [95 % bootstrap CI] t [95 % Student-t CI], P(improvement), paired t-test p (Holm over the CoT cells) | -17.5 % [-25.0, -10.0] t [-112.8, +77.8], P = 1.00, p = 0.258 (Holm 0.258) | -25.0 % [-25.0, -25.0] t [-25.0, -25.0], P = 1.00, p = – |"),
        "{c}"
    );
    // 2 seeds at sd 10.6 %: the 80 %-power line is there for the spread cell, and not for the
    // cell without spread (no test there, so no power).
    assert!(
        c.contains("Smallest CoT change these seeds detect with 80 % power") && c.contains("CoT 1 m/s: ±"),
        "{c}"
    );
    assert!(!c.contains("CoT 2 m/s: ±"), "{c}");
    let p = power_table(&speeds, std::slice::from_ref(&imf), &["FL_knee".into(), "FR_knee".into()]);
    assert!(p.contains("| Hand-crafted w/ IMF | 1 |") && p.contains("| 1.00 | 2.00 |"), "{p}");
    // Peak power and the knees' |τ|; the pair's change on the peak, paired by seed.
    let with_peak = |p: &PolicyResults, w: [f64; 2]| {
        let mut p = p.clone();
        p.seeds.iter_mut().for_each(|sd| (sd[0].peak_power, sd[1].peak_power) = (Some(w[0]), Some(w[1])));
        p
    };
    let (pb, pi) = (with_peak(&base, [15.0, 30.0]), with_peak(&imf, [12.0, 27.0]));
    let p = peak_table(&speeds, std::slice::from_ref(&pi), &["FL_hip".into(), "FL_knee".into()]);
    assert!(p.contains("| FL_knee \\|τ\\| [N m] |") && !p.contains("FL_hip"), "{p}");
    assert!(p.contains("| Hand-crafted w/ IMF | 1 | 1.00 | 0.0 | 12.0 | 2.00 |"), "{p}");
    let c = change_on(&peak_columns(&speeds), &pb, &pi, false);
    assert!(c.contains("| -20.0 % [-20.0, -20.0]") && c.contains("| -10.0 % [-10.0, -10.0]"), "{c}");
    // Falls summed over seeds; the worlds that fell where every seed's record counts them.
    let mut counted = imf;
    for (sd, (falls, worlds)) in counted.seeds.iter_mut().zip([(3, 2), (1, 1)]) {
        (sd[0].falls, sd[0].worlds_fallen) = (falls, Some(worlds));
    }
    let p = power_table(&speeds, &[counted.clone()], &["FL_knee".into(), "FR_knee".into()]);
    assert!(p.contains("| 4 (3 worlds) |"), "{p}");
    // The flat protocol tolerates no fall: the 1 m/s row's means hold flagged seeds and say so,
    // the 2 m/s row's do not; the line under the table says what the mark means.
    assert!(p.contains("| Hand-crafted w/ IMF | 1 ⚠ |") && p.contains("| Hand-crafted w/ IMF | 2 |"), "{p}");
    assert!(p.contains("include a seed flagged at that speed"), "{p}");
    let clean = power_table(&speeds, std::slice::from_ref(&pi), &["FL_knee".into(), "FR_knee".into()]);
    assert!(!clean.contains('⚠') && !clean.contains("flagged"), "{clean}");
    counted.seeds[1][0].worlds_fallen = None;
    let p = power_table(&speeds, &[counted], &["FL_knee".into(), "FR_knee".into()]);
    assert!(p.contains("| 4 |") && !p.contains("worlds)"), "{p}");
}

#[test]
fn the_tile_table_pools_a_types_levels_by_world_steps() {
    use experiment::protocol::TileResult;
    let tile = |kind: &str, level: usize, steps: u64, cot: f64, speed: f64, falls: usize| TileResult {
        tile_type: kind.into(),
        level,
        steps,
        power_abs: 50.0,
        mean_speed: speed,
        cost_of_transport: cot,
        rmse_vx: 0.1,
        falls,
    };
    let mut r = result(1.5, 2.0, 0.4);
    r.tiles = vec![
        tile("slope", 0, 10, 1.0, 1.0, 0),
        tile("slope", 1, 30, 2.0, 0.6, 2),
        tile("stairs up", 1, 5, f64::NAN, 0.0, 1),
    ];
    // 10 steps at CoT 1 and 30 at CoT 2: (10 + 60) / 40 = 1.75; speed (10 + 18) / 40 = 0.7.
    let (cot, speed, falls) = pooled_levels(&r.tiles, "slope").unwrap();
    assert!((cot - 1.75).abs() < 1e-12 && (speed - 0.7).abs() < 1e-12 && falls == 2);
    assert!(pooled_levels(&r.tiles, "obstacles").is_none(), "not walked on");
    // Standing still: no CoT, the speed and the falls still count.
    let (cot, speed, falls) = pooled_levels(&r.tiles, "stairs up").unwrap();
    assert!(cot.is_nan() && speed == 0.0 && falls == 1);
    let p = PolicyResults { name: "P".into(), seeds: vec![vec![r.clone()], vec![r]], seed_ids: vec![1, 2] };
    let t = tile_table(&[1.5], &[p]);
    assert!(t.contains("| P | 1.5 | slope | 1.750, 0.70, 4 | 1.000, 1.00, 0 | 2.000, 0.60, 4 |"), "{t}");
    assert!(t.contains("| P | 1.5 | stairs up | –, 0.00, 2 | – | –, 0.00, 2 |"), "{t}");
}

#[test]
fn averaging_checkpoints_means_every_figure_and_sums_falls() {
    let mut a = result(1.0, 2.0, 0.4);
    a.falls = 1;
    a.mean_xi = vec![0.2, 0.4];
    a.power_trace = vec![1.0];
    let mut b = result(1.0, 3.0, 0.6);
    b.falls = 2;
    b.joint_torque_abs = vec![3.0, 4.0];
    b.mean_xi = vec![0.4, 0.0];
    b.power_trace = vec![9.0, 9.0];
    let m = average_results(&[vec![a.clone()], vec![b.clone()]]);
    assert_eq!(m.len(), 1);
    assert_eq!(m[0].peak_power, None, "a record from before the peak has none");
    (a.peak_power, b.peak_power) = (Some(10.0), Some(20.0));
    assert_eq!(average_results(&[vec![a.clone()], vec![b.clone()]])[0].peak_power, Some(15.0));
    assert_eq!(m[0].worlds_fallen, None, "a record from before the count has none");
    (a.worlds_fallen, b.worlds_fallen) = (Some(1), Some(2));
    assert_eq!(average_results(&[vec![a], vec![b]])[0].worlds_fallen, Some(3));
    assert_eq!(m[0].cost_of_transport, 2.5);
    assert!((m[0].rmse[3] - 0.5).abs() < 1e-15);
    assert_eq!(m[0].joint_torque_abs, vec![2.0, 3.0]);
    assert!((m[0].mean_xi[0] - 0.3).abs() < 1e-15 && (m[0].mean_xi[1] - 0.2).abs() < 1e-15);
    assert_eq!(m[0].falls, 3);
    // A trace is one gait: the last evaluation's.
    assert_eq!(m[0].power_trace, vec![9.0, 9.0]);
}

#[test]
fn flagged_cells_are_marked_and_left_out_of_the_change() {
    let speeds = [1.0];
    let base = PolicyResults {
        name: "base".into(),
        seeds: vec![vec![result(1.0, 1.0, 0.4)], vec![result(1.0, 1.2, 0.4)], vec![result(1.0, 1.0, 0.4)]],
        seed_ids: vec![1, 3, 4],
    };
    let mut slow = result(1.0, 0.2, 0.4);
    slow.mean_speed = 0.5; // a standing policy's CoT looks good and means nothing
    let imf = PolicyResults {
        name: "imf".into(),
        seeds: vec![vec![result(1.0, 0.9, 0.3)], vec![slow.clone()], vec![result(1.0, 0.8, 0.3)]],
        seed_ids: vec![1, 3, 4],
    };
    // The flag names the run's seed (3), not its place among the seeds (2).
    let t = table(&speeds, &[base.clone(), imf.clone()]);
    assert!(t.contains("⚠ imf, seed 3, 1 m/s: measured 0.50 m/s at 1 m/s commanded"), "{t}");
    // One evaluation outside a study names no seed.
    let one = PolicyResults { name: "ckpt".into(), seeds: vec![vec![slow]], seed_ids: vec![] };
    let t1 = table(&speeds, &[one]);
    assert!(t1.contains("⚠ ckpt, 1 m/s: measured 0.50 m/s") && !t1.contains("seed"), "{t1}");
    // Seeds 1 and 4: −10 % and −20 %.
    let c = change(&speeds, &base, &imf, false);
    assert!(c.contains("-15.0 %") && c.contains("2 of 3 seeds"), "{c}");
    let all = change(&speeds, &base, &imf, true);
    assert!(!all.contains("of 3 seeds") && all.contains("-37.8 %"), "{all}");
}

#[test]
fn rough_evaluation_covers_every_level_and_type_and_is_deterministic() {
    let mut t = tiny_trainer();
    t.iteration();
    let mut task = t.env.cfg.clone();
    task.terrain.kind = sim::TerrainKind::Rough;
    let protocol =
        EvalConfig { worlds: 50, speeds: vec![1.0], settle_s: 0.1, measure_s: 0.3, ..Default::default() };
    let a = evaluate(&mut t.ppo.policy, &task, &protocol).unwrap();
    let b = evaluate(&mut t.ppo.policy, &task, &protocol).unwrap();
    let json = |r: &Vec<SpeedResult>| serde_json::to_string(r).unwrap();
    assert_eq!(json(&a), json(&b), "same checkpoint and seed, same tables");
    let tolerant = EvalConfig { max_fallen_share: 0.05, ..protocol.clone() };
    let c = evaluate(&mut t.ppo.policy, &task, &tolerant).unwrap();
    assert_eq!(c[0].fall_tolerance, Some(2), "5 % of 50 worlds, rounded down");
    let r = &a[0];
    // 50 worlds on 5 levels × 10 columns, from their tiles' centres: every (type, level)
    // is measured, and every measured world-step and fall is counted on one tile.
    for kind in sim::terrain::TILE_TYPE_NAMES {
        for level in 0..5 {
            assert!(r.tiles.iter().any(|x| x.tile_type == kind && x.level == level), "{kind} {level}");
        }
    }
    assert_eq!(r.tiles.iter().map(|x| x.steps).sum::<u64>(), r.steps as u64);
    assert_eq!(r.tiles.iter().map(|x| x.falls).sum::<usize>(), r.falls);
    assert_eq!(r.fall_tolerance, None, "the default protocol tolerates no fall");
    let fallen = r.worlds_fallen.expect("counted");
    assert!(fallen <= r.falls.min(50) && (fallen > 0) == (r.falls > 0), "{fallen} of {} falls", r.falls);
    // The evaluation terrain: its own seed, and room to walk straight ahead from the top level.
    let farthest = 1.0 * (protocol.settle_s + protocol.measure_s);
    let mut eval_task = task.for_evaluation(1.0, 50, 1.0);
    eval_task.rough_evaluation_terrain(protocol.rough_terrain_seed, 14.0);
    assert!(farthest < 14.0 && eval_task.terrain.seed == 2 && eval_task.env.reset_yaw_range == 0.0);
    let grid = sim::Terrain::generate(&eval_task.terrain).unwrap();
    let [x, y, _] = grid.tile_center(4, 3);
    assert_eq!(grid.tile_at(x + 14.0, y), Some((4, 3)), "14 m from the top level's centre: still rough");
    let train_grid = sim::Terrain::generate(&task.terrain).unwrap();
    // The same tile (roughness, level 0) drawn from another seed.
    let ([a, b, _], [c, d, _]) = (grid.tile_center(0, 0), train_grid.tile_center(0, 0));
    let differ = (0..50).filter(|k| {
        let dy = -1.5 + 0.06 * *k as f64;
        grid.height_at(a + 1.2, b + dy) != train_grid.height_at(c + 1.2, d + dy)
    });
    assert!(differ.count() > 40, "the evaluation terrain is not the training terrain");
}

#[test]
fn rough_evaluation_refuses_the_training_tiles_and_walking_backwards() {
    let mut t = tiny_trainer();
    let mut task = t.env.cfg.clone();
    task.terrain.kind = sim::TerrainKind::Rough;
    let protocol = |seed: u64, speeds: Vec<f64>| EvalConfig {
        worlds: 10,
        speeds,
        settle_s: 0.1,
        measure_s: 0.1,
        rough_terrain_seed: seed,
        ..Default::default()
    };
    let same = protocol(task.terrain.seed, vec![1.0]);
    let e = evaluate(&mut t.ppo.policy, &task, &same).unwrap_err().to_string();
    assert!(e.contains("eval.rough_terrain_seed"), "{e}");
    let backwards = protocol(task.terrain.seed + 1, vec![1.0, -0.5]);
    let e = evaluate(&mut t.ppo.policy, &task, &backwards).unwrap_err().to_string();
    assert!(e.contains("-0.5 m/s on rough ground"), "{e}");
    // Flat ground has no tiles: both are fine there.
    task.terrain.kind = sim::TerrainKind::Flat;
    assert!(evaluate(&mut t.ppo.policy, &task, &same).is_ok());
    assert!(evaluate(&mut t.ppo.policy, &task, &backwards).is_ok());
}

#[test]
fn averaging_checkpoints_keeps_a_tile_only_some_of_them_reached() {
    use experiment::protocol::TileResult;
    let tile = |kind: &str, level: usize, cot: f64, falls: usize| TileResult {
        tile_type: kind.into(),
        level,
        steps: 10,
        power_abs: 50.0,
        mean_speed: 1.0,
        cost_of_transport: cot,
        rmse_vx: 0.1,
        falls,
    };
    let mut a = result(1.0, 2.0, 0.4);
    a.tiles = vec![tile("roughness", 0, 1.0, 0), tile("stairs up", 3, 3.0, 2)];
    let mut b = result(1.0, 3.0, 0.6);
    b.tiles = vec![tile("roughness", 0, 2.0, 1)];
    let m = &average_results(&[vec![a], vec![b]])[0];
    assert_eq!(m.tiles.len(), 2, "{:?}", m.tiles);
    let (r, s) = (&m.tiles[0], &m.tiles[1]);
    assert_eq!(
        (r.tile_type.as_str(), r.level, r.cost_of_transport, r.steps, r.falls),
        ("roughness", 0, 1.5, 20, 1)
    );
    assert_eq!(
        (s.tile_type.as_str(), s.level, s.cost_of_transport, s.steps, s.falls),
        ("stairs up", 3, 3.0, 10, 2)
    );
}

#[test]
fn a_cell_is_flagged_for_falls_beyond_what_its_protocol_tolerates() {
    let mut r = result(1.5, 2.0, 0.4);
    assert!(r.flag().is_none());
    r.falls = 1;
    assert!(r.flag().unwrap().contains("1 falls"), "the flat protocol tolerates no fall");
    // Rough: 5 % of 100 worlds over 3 averaged checkpoints, 15 fallen worlds tolerated.
    (r.falls, r.worlds_fallen, r.fall_tolerance) = (20, Some(15), Some(15));
    assert!(r.flag().is_none(), "{:?}", r.flag());
    r.worlds_fallen = Some(16);
    assert!(r.flag().unwrap().contains("16 worlds fell (tolerated: 15)"), "{:?}", r.flag());
    // A record from before the worlds were counted: any fall flags.
    r.worlds_fallen = None;
    assert!(r.flag().unwrap().contains("20 falls"));
    let bad = EvalConfig { max_fallen_share: 1.5, ..Default::default() };
    assert!(bad.validate().unwrap_err().to_string().contains("eval.max_fallen_share"));
}

#[test]
fn the_impact_cot_correlation_leaves_out_the_seeds_its_cot_cells_leave_out() {
    let run = |cot: f64, loss: f64, measured: f64| {
        let impacts = Impacts { loss_per_metre: loss, ..Default::default() };
        vec![SpeedResult { mean_speed: measured, impacts: Some(impacts), ..result(1.0, cot, 0.1) }]
    };
    let policy = |seeds: Vec<Vec<SpeedResult>>| PolicyResults {
        name: String::new(),
        seed_ids: (1..=seeds.len() as u64).collect(),
        seeds,
    };
    let base =
        policy(vec![run(1.0, 10.0, 1.0), run(1.0, 10.0, 1.0), run(1.0, 10.0, 1.0), run(1.0, 10.0, 1.0)]);
    // Seeds 1–3: impact loss −10 / −20 / −30 %, CoT −5 / −10 / −15 %: r = 1. Seed 4 walks at
    // half the command (flagged) with impact −30 %, CoT +30 %: taken in, r would be −0.34.
    let imf = policy(vec![run(0.95, 9.0, 1.0), run(0.90, 8.0, 1.0), run(0.85, 7.0, 1.0), run(1.3, 7.0, 0.5)]);
    let line = impact_cot_correlation(&[1.0], &base, &imf);
    assert!(line.contains("1 m/s: r = 1.000 (3 of 4 seeds; others flagged)"), "{line}");
    let unflagged = policy(imf.seeds[..3].to_vec());
    let line = impact_cot_correlation(&[1.0], &policy(base.seeds[..3].to_vec()), &unflagged);
    assert!(line.contains("1 m/s: r = 1.000 (3 seeds)"), "{line}");
}
