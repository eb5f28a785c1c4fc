//! The study as a plan of jobs, and the report joined from finished runs.

use experiment::config::ExperimentConfig;
use experiment::evaluation::EvalRecord;
use experiment::protocol::{EvalConfig, SpeedResult};
use experiment::study::{self, Job, StudySpec};
use std::path::{Path, PathBuf};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imfloco-study-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A result at each commanded speed that walks at that speed, with CoT `cot[k]`.
fn results(cot: &[f64]) -> Vec<SpeedResult> {
    let speeds = [1.0, 1.5, 2.0];
    cot.iter()
        .zip(speeds)
        .map(|(&c, v)| SpeedResult {
            speed: v,
            mean_speed: v,
            cost_of_transport: c,
            joint_torque_abs: vec![1.0; 12],
            mean_xi: vec![0.2, 0.2, 0.1, 0.1],
            ..Default::default()
        })
        .collect()
}

/// Writes a finished run's `eval/eval.json` as `evaluation::eval_run` does.
fn finished_run(results_dir: &Path, structure: &str, seed: u64, cot: &[f64]) {
    finished_run_in(results_dir, "flat", structure, seed, cot)
}

/// [`finished_run`] in the results' folder `setting` (e.g. `flat_dose`).
fn finished_run_in(results_dir: &Path, setting: &str, structure: &str, seed: u64, cot: &[f64]) {
    let dir = results_dir.join(setting).join(structure).join(format!("seed_{seed}")).join("eval");
    std::fs::create_dir_all(&dir).unwrap();
    let record = EvalRecord {
        checkpoint: dir.join("iter_000010.safetensors"),
        terrain: sim::TerrainKind::Flat,
        protocol: EvalConfig::default(),
        joints: (0..12).map(|j| format!("joint_{j}")).collect(),
        feet: Vec::new(),
        results: results(cot),
        train_env_steps: 1000,
        train_wall_s: 10.0,
        averaged_checkpoints: Vec::new(),
        machine: String::new(),
        final_policy: None,
    };
    std::fs::write(dir.join("eval.json"), serde_json::to_string(&record).unwrap()).unwrap();
}

/// Two seeds of the baseline at CoT 1 and of the IMF structure at 0.9, in a fresh folder.
fn two_seed_pair(name: &str) -> PathBuf {
    let dir = temp_dir(name);
    for seed in 1..=2 {
        finished_run(&dir, "hand_crafted", seed, &[1.0, 1.0, 1.0]);
        finished_run(&dir, "hand_crafted_imf", seed, &[0.9, 0.9, 0.9]);
    }
    dir
}

/// Rewrites the record of the run `run` (e.g. `flat/hand_crafted/seed_1`) through `edit`.
fn edit_record(dir: &Path, run: &str, edit: impl FnOnce(&mut EvalRecord)) {
    let path = dir.join(run).join("eval/eval.json");
    let mut record: EvalRecord = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut record);
    std::fs::write(&path, serde_json::to_string(&record).unwrap()).unwrap();
}

fn change_row(report: &str) -> &str {
    report.lines().find(|l| l.starts_with("| change,")).expect("a change row")
}

#[test]
fn the_change_pairs_runs_by_seed_not_by_position() {
    let dir = temp_dir("pairs");
    // The baseline has seeds 1, 2, 3; the IMF structure only 2 and 3, each exactly 10 % lower
    // than the baseline of the same seed. Paired by position it would read +80 %.
    for (seed, c) in [(1, 1.0), (2, 2.0), (3, 4.0)] {
        finished_run(&dir, "hand_crafted", seed, &[c, c, c]);
    }
    for (seed, c) in [(2, 1.8), (3, 3.6)] {
        finished_run(&dir, "hand_crafted_imf", seed, &[c, c, c]);
    }
    let report = study::report(&dir, None, false).unwrap();
    let row = change_row(&report.markdown);
    assert!(row.contains("2 seed(s)"), "{row}");
    // Every pair is −10 % (both intervals collapse to it); of the four (IMF, baseline) pairs over
    // seeds 2 and 3, three have the IMF policy lower: P = 0.75.
    assert!(row.contains("-10.0 % [-10.0, -10.0] t [-10.0, -10.0], P = 0.75"), "{row}");
    assert!(report.markdown.contains("Hand-crafted w/o IMF 1, 2, 3; Hand-crafted w/ IMF 2, 3"));
    assert!(report.missing.is_empty());
}

#[test]
fn a_flagged_cell_leaves_the_change_unless_included() {
    let dir = two_seed_pair("flagged");
    // Seed 2 of the IMF policy walks at half the commanded 1 m/s and at a CoT far above.
    edit_record(&dir, "flat/hand_crafted_imf/seed_2", |record| {
        record.results[0].mean_speed = 0.5;
        record.results[0].cost_of_transport = 3.0;
    });
    let kept = study::report(&dir, None, false).unwrap();
    let row = change_row(&kept.markdown);
    assert!(row.contains("-10.0 % (1 seed) (1 of 2 seeds; others flagged)"), "{row}");
    let all = study::report(&dir, None, true).unwrap();
    // (−10 % + 200 %) / 2 = +95 %.
    assert!(change_row(&all.markdown).contains("+95.0 %"), "{}", change_row(&all.markdown));
}

/// A configs folder with `tiny_flat.toml`: the shipped hand-crafted config, a few worlds.
fn tiny_configs(dir: &Path) -> PathBuf {
    let configs = dir.join("configs");
    std::fs::create_dir_all(&configs).unwrap();
    let text = std::fs::read_to_string(Path::new(ROOT).join("configs/hand_crafted_flat.toml")).unwrap();
    let text =
        text.replace("num_worlds = 512", "num_worlds = 4").replace("mini_batches = 2", "mini_batches = 1")
            + &format!("\n[robot]\nmodel = \"{ROOT}/models/husky/husky.xml\"\n");
    std::fs::write(configs.join("tiny_flat.toml"), text).unwrap();
    configs
}

fn spec(dir: &Path) -> StudySpec {
    StudySpec {
        terrains: vec!["flat".into()],
        structures: vec!["tiny".into()],
        seeds: 2,
        budget: 1000,
        worlds: None,
        eval_worlds: Some(4),
        last_checkpoints: Some(1),
        configs: tiny_configs(dir),
        out: dir.join("results"),
        cores: 2,
    }
}

#[test]
fn a_plan_lists_every_job_with_its_folder_and_round_trips_through_jsonl() {
    let dir = temp_dir("plan");
    let mut s = spec(&dir);
    s.structures = vec!["tiny".into(), "tiny_imf".into()];
    // `[rewards.weights]` merges over Table I: the IMF structure lists its one extra term.
    let imf = std::fs::read_to_string(s.configs.join("tiny_flat.toml")).unwrap()
        + "\n[rewards.weights]\nimf = 0.15\n";
    std::fs::write(s.configs.join("tiny_imf_flat.toml"), imf).unwrap();
    let jobs = study::plan(&s).unwrap();
    let order: Vec<(&str, u64)> = jobs.iter().map(|j| (j.structure.as_str(), j.seed)).collect();
    assert_eq!(order, [("tiny", 1), ("tiny_imf", 1), ("tiny", 2), ("tiny_imf", 2)]);
    assert_eq!(jobs[3].run_dir, dir.join("results/flat/tiny_imf/seed_2"));
    // The hash is of the effective config: another seed is another config.
    assert_ne!(jobs[0].config_hash, jobs[2].config_hash);
    assert_ne!(jobs[0].config_hash, jobs[1].config_hash);
    let path = dir.join("plan.jsonl");
    std::fs::write(&path, study::plan_jsonl(&jobs).unwrap()).unwrap();
    assert_eq!(study::read_plan(&path).unwrap(), jobs);
    // A damaged line is an error that names the file and the line.
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, text.replacen("\"seed\":2", "\"seed\":\"two\"", 1)).unwrap();
    let err = format!("{:#}", study::read_plan(&path).unwrap_err());
    assert!(err.contains("plan.jsonl line 3"), "{err}");
    // A plan is input: names that leave the results folder, run folders that are not the
    // job's, and counts of 0 are refused with the field named.
    let bad = |edit: &dyn Fn(&mut Job), field: &str| {
        let mut job = jobs[0].clone();
        edit(&mut job);
        std::fs::write(&path, study::plan_jsonl(&[job]).unwrap()).unwrap();
        let err = format!("{:#}", study::read_plan(&path).unwrap_err());
        assert!(err.contains("line 1") && err.contains(&format!("`{field}`")), "{field}: {err}");
    };
    bad(&|j| j.terrain = "../victims".into(), "terrain");
    bad(&|j| j.structure = "/tmp".into(), "structure");
    bad(&|j| j.run_dir = PathBuf::from("/tmp/elsewhere"), "run_dir");
    bad(&|j| j.last_checkpoints = 0, "last_checkpoints");
    bad(&|j| j.budget = 0, "budget");
    for (edit, flag) in [
        (&(|s: &mut StudySpec| s.seeds = 0) as &dyn Fn(&mut StudySpec), "--seeds"),
        (&|s: &mut StudySpec| s.budget = 0, "--budget"),
        (&|s: &mut StudySpec| s.cores = 0, "--cores-per-job"),
    ] {
        let mut s = spec(&dir);
        edit(&mut s);
        let err = format!("{:#}", study::plan(&s).unwrap_err());
        assert!(err.contains(flag), "{flag}: {err}");
    }
}

#[test]
fn a_job_refuses_a_config_that_changed_since_it_was_planned() {
    let dir = temp_dir("stale");
    let s = spec(&dir);
    let jobs = study::plan(&s).unwrap();
    let cfg = s.configs.join("tiny_flat.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, text.replace("num_worlds = 4", "num_worlds = 5")).unwrap();
    let err = format!("{:#}", study::run_job(&jobs[0], false).unwrap_err());
    assert!(err.contains("plan again"), "{err}");
    assert!(!jobs[0].run_dir.exists(), "nothing was trained");
}

#[test]
fn the_report_lists_the_jobs_of_its_plan_that_did_not_finish() {
    let dir = temp_dir("missing");
    let s = spec(&dir);
    let jobs = study::plan(&s).unwrap();
    // Seed 2 finished; seed 1 stopped at a checkpoint; a run outside the plan is left out.
    finished_run(&s.out, "tiny", 2, &[1.0, 1.1, 1.2]);
    finished_run(&s.out, "other", 1, &[5.0, 5.0, 5.0]);
    let ckpts = jobs[0].run_dir.join("checkpoints");
    std::fs::create_dir_all(&ckpts).unwrap();
    std::fs::write(ckpts.join("iter_000007.safetensors"), b"").unwrap();
    let r = study::report(&s.out, Some(&jobs), false).unwrap();
    assert_eq!(r.missing, ["tiny, flat, seed 1 (stopped at iter_000007)"]);
    assert!(!r.markdown.contains("other"), "{}", r.markdown);
    assert!(r.markdown.contains("| tiny | 1.000 | 1.100 | 1.200 |"), "{}", r.markdown);
}

#[test]
fn a_job_command_is_one_shell_word_per_field_whatever_the_path() {
    let dir = temp_dir("quote");
    let mut job: Job = study::plan(&spec(&dir)).unwrap().remove(0);
    job.run_dir = PathBuf::from("results/it's a run");
    let cmd = study::job_command(&job);
    let out =
        std::process::Command::new("sh").arg("-c").arg(format!("printf '%s\\n' {cmd}")).output().unwrap();
    let words: Vec<String> = String::from_utf8(out.stdout).unwrap().lines().map(str::to_string).collect();
    let i = words.iter().position(|w| w == "--run-dir").unwrap();
    assert_eq!(words[i + 1], "results/it's a run");
    assert_eq!(words[..2], ["imfloco", "job"]);
    assert!(words.contains(&job.config_hash));
}

#[test]
fn one_override_path_for_the_cli_the_study_and_python() {
    use experiment::run::Overrides;
    let dir = temp_dir("overrides");
    let cfg =
        experiment::config::ExperimentConfig::from_file(&tiny_configs(&dir).join("tiny_flat.toml")).unwrap();
    let over = Overrides { seed: Some(7), worlds: Some(3), iterations: None, steps: Some(100) };
    let c = over.apply(cfg.clone()).unwrap();
    assert_eq!((c.train.seed, c.task.env.seed, c.task.env.num_worlds), (7, 7, 3));
    // 100 steps of 3 worlds × steps_per_env, whole iterations; a checkpoint at the end at least.
    let per = (3 * c.ppo.steps_per_env) as u64;
    assert_eq!(c.train.iterations as u64, 100u64.div_ceil(per));
    assert!(c.train.save_interval <= c.train.iterations);
    for (bad, says) in [
        (Overrides { iterations: Some(2), steps: Some(10), ..Default::default() }, "not both"),
        (Overrides { iterations: Some(0), ..Default::default() }, "--iterations 0"),
        (Overrides { steps: Some(0), ..Default::default() }, "--steps 0"),
        (Overrides { worlds: Some(0), ..Default::default() }, "--worlds 0"),
    ] {
        let err = format!("{:#}", bad.apply(cfg.clone()).unwrap_err());
        assert!(err.contains(says), "{says}: {err}");
    }
}

/// A run's `config.toml`: the shipped `config` with the IMF weight `imf` where given and the
/// seed `seed`, as a run writes its effective config — a job's with its cores as `sim.threads`
/// (here 1 in every setting but `flat`, whose committed runs have 0).
fn run_config(results_dir: &Path, setting: &str, structure: &str, seed: u64, config: &str, imf: Option<f64>) {
    let mut cfg = ExperimentConfig::from_file(&Path::new(ROOT).join("configs").join(config)).unwrap();
    if let Some(w) = imf {
        cfg.task.rewards.weights.insert("imf".into(), w);
    }
    cfg.train.seed = seed;
    cfg.task.env.seed = seed;
    cfg.task.sim.threads = usize::from(setting != "flat");
    let dir = results_dir.join(setting).join(structure).join(format!("seed_{seed}"));
    std::fs::write(dir.join("config.toml"), cfg.to_toml()).unwrap();
}

#[test]
fn the_dose_response_pairs_every_weight_with_the_baseline_by_seed() {
    let dir = temp_dir("dose");
    let base = [1.0, 2.0, 4.0];
    for (seed, c) in (1..=3).zip(base) {
        finished_run(&dir, "hand_crafted", seed, &[c, c, c]);
        run_config(&dir, "flat", "hand_crafted", seed, "hand_crafted_flat.toml", None);
        // Weight 0.15 with the model's armature: the dose's structure is not this one.
        finished_run(&dir, "hand_crafted_imf", seed, &[c, c, c]);
        run_config(&dir, "flat", "hand_crafted_imf", seed, "hand_crafted_imf_flat.toml", None);
        finished_run(&dir, "hand_crafted_imf_arm0", seed, &[c, c, c]);
        run_config(&dir, "flat", "hand_crafted_imf_arm0", seed, "hand_crafted_imf_arm0_flat.toml", None);
    }
    // Weight 0.5: −10, −12 and −8 % by seed at 1 m/s: mean −10 %, sd 2 %, so the 95 % t interval
    // is −10 ± t(0.975, 2) · 2 / √3 = −10 ± 4.303 · 1.155 = [−15.0, −5.0].
    for (seed, (c, d)) in (1..=3).zip(base.iter().zip([-0.10, -0.12, -0.08])) {
        let v = c * (1.0 + d);
        finished_run_in(&dir, "flat_dose", "w0.5", seed, &[v, *c, *c]);
        run_config(&dir, "flat_dose", "w0.5", seed, "hand_crafted_imf_arm0_flat.toml", Some(0.5));
    }
    // Weight 5: seeds 1 and 3 only, where seed 3's ξ is higher.
    for (seed, c) in [(1, 1.0), (3, 4.0)] {
        finished_run_in(&dir, "flat_dose", "w5", seed, &[c, c, c]);
        run_config(&dir, "flat_dose", "w5", seed, "hand_crafted_imf_arm0_flat.toml", Some(5.0));
    }
    edit_record(&dir, "flat_dose/w5/seed_3", |record| record.results[0].mean_xi = vec![0.4, 0.4, 0.3, 0.3]);

    let md = study::report(&dir, None, false).unwrap().markdown;
    let section =
        &md[md.find("## flat ground, the IMF weight's dose–response (flat_dose)").expect("a dose section")..];
    let row = |w: &str, speed: &str| -> &str {
        section
            .lines()
            .find(|l| l.starts_with(&format!("| {w} | {speed} |")))
            .unwrap_or_else(|| panic!("no row {w} {speed}:\n{section}"))
    };
    assert!(row("0.5", "1").contains("| 3 |"), "{}", row("0.5", "1"));
    assert!(row("0.5", "1").contains("-10.0 % [-15.0, -5.0], p = "), "{}", row("0.5", "1"));
    assert!(row("0.5", "1.5").contains("+0.0 %"), "{}", row("0.5", "1.5"));
    // The base setting's own IMF structure is weight 0.15, and weight 0 is the baseline.
    assert!(row("0.15", "1").contains("| 3 |"), "{}", row("0.15", "1"));
    assert!(section.contains("weight 0.15 is `flat/hand_crafted_imf_arm0`"), "{section}");
    assert!(row("0 (Hand-crafted w/o IMF)", "2").contains("| 3 |"));
    // Weight 5 pairs seeds 1 and 3; its ξ at 1 m/s is (0.15 + 0.35) / 2 = 0.25 on average, with
    // sd 0.2 / √2, so a standard error of 0.1 and a 95 % t interval of 0.25 ± 12.706 · 0.1.
    let w5 = row("5", "1");
    assert!(w5.contains("| 2 | 0.250 [-1.021, 1.521] |"), "{w5}");
    assert!(dir.join("flat_dose/dose_response.png").is_file());
    // The flat section is untouched by the dose runs.
    assert!(
        md.contains("Seeds: Hand-crafted w/o IMF 1, 2, 3; Hand-crafted w/ IMF 1, 2, 3; Hand-crafted w/ IMF (armature-free H) 1, 2, 3."),
        "{md}"
    );

    // A dose run trained with more changed than the weight has no place on the curve.
    let odd = dir.join("flat_dose/w0.5/seed_2/config.toml");
    let text = std::fs::read_to_string(&odd).unwrap().replace("gamma = 0.99", "gamma = 0.98");
    std::fs::write(&odd, text).unwrap();
    let err = study::report(&dir, None, false).unwrap_err().to_string();
    assert!(err.contains("flat_dose/w0.5/seed_2") && err.contains("more than the IMF weight"), "{err}");
}

#[test]
fn a_job_evaluates_with_its_configs_protocol_unless_the_plan_says_otherwise() {
    let dir = temp_dir("eval-section");
    let mut s = spec(&dir);
    let path = s.configs.join("tiny_flat.toml");
    let text = std::fs::read_to_string(&path).unwrap()
        + "\n[eval]\nworlds = 7\nlast_checkpoints = 2\nspeeds = [0.5]\n";
    std::fs::write(&path, text).unwrap();
    // The plan's own worlds and checkpoints win; the config gives the rest.
    let jobs = study::plan(&s).unwrap();
    let cfg = study::job_config(&jobs[0]).unwrap();
    let p = jobs[0].protocol(&cfg);
    assert_eq!((p.worlds, p.last_checkpoints, p.speeds.clone()), (4, 1, vec![0.5]));
    // Left to the config, its `[eval]` decides, and the job's command line carries it.
    (s.eval_worlds, s.last_checkpoints) = (None, None);
    let jobs = study::plan(&s).unwrap();
    assert_eq!((jobs[0].eval_worlds, jobs[0].last_checkpoints), (7, 2));
    assert!(jobs[0].command.contains("--eval-worlds 7 --last-checkpoints 2"), "{}", jobs[0].command);
    let p = jobs[0].protocol(&study::job_config(&jobs[0]).unwrap());
    assert_eq!((p.worlds, p.speeds.clone(), p.settle_s), (7, vec![0.5], 2.0));
}

#[test]
fn settings_one_field_apart_are_compared_unpaired() {
    let dir = temp_dir("variant");
    for (seed, c) in [(1, 1.0), (2, 2.0), (3, 3.0)] {
        finished_run(&dir, "hand_crafted", seed, &[c, c, c]);
        run_config(&dir, "flat", "hand_crafted", seed, "hand_crafted_flat.toml", None);
        finished_run_in(&dir, "flat_dc", "hand_crafted", seed, &[c + 1.0, c + 1.0, c + 1.0]);
        run_config(&dir, "flat_dc", "hand_crafted", seed, "hand_crafted_flat_dc.toml", None);
        // Two fields apart from flat: not a one-factor comparison.
        finished_run_in(&dir, "flat_other", "hand_crafted", seed, &[c, c, c]);
        run_config(&dir, "flat_other", "hand_crafted", seed, "hand_crafted_imf_arm0_flat.toml", None);
    }
    let md = study::report(&dir, None, false).unwrap().markdown;
    let section = &md[md.find("## One-factor comparisons between settings").expect("a comparison section")..];
    assert!(section.contains("`flat_dc` (seeds 1, 2, 3) against `flat` (seeds 1, 2, 3), which differ in `sim.actuator` alone: (the default) → \"dc_motor\""), "{section}");
    assert!(!section.contains("flat_other"), "{section}");
    // CoT 1, 2, 3 against 2, 3, 4: Welch is the pooled t at equal spread, +50 % of the
    // reference's mean 2 with the interval (1 ± 2.7764 · 0.8165) / 2 = [−63.3, +163.3] %,
    // p = 0.288, and Holm over the three equal cells 3 × 0.288 = 0.864.
    let row = section.lines().find(|l| l.starts_with("| 3 / 3 runs |")).expect("a row");
    assert!(row.contains("+50.0 % [-63.3, +163.3], p = 0.288 (Holm 0.864)"), "{row}");
    assert!(row.contains("| 1.000 → 1.000 |"), "{row}");
}

#[test]
fn a_record_short_of_a_speed_is_an_error_not_a_panic() {
    let dir = two_seed_pair("short-record");
    // A hand-edited record that lost its 2 m/s result but still names the three speeds.
    edit_record(&dir, "flat/hand_crafted_imf/seed_2", |record| {
        record.results.pop();
    });
    let err = study::report(&dir, None, false).unwrap_err().to_string();
    assert!(err.contains("hand_crafted_imf/seed_2") && err.contains("lacks a speed's result"), "{err}");
}

#[test]
fn a_record_with_nan_figures_is_read_back_as_written() {
    let dir = two_seed_pair("nan-record");
    // What `imfloco eval` writes for a policy file (no training log: wall time NaN) that stood
    // still at 2 m/s (measured speed 0: CoT NaN); serde_json writes each NaN as `null`.
    edit_record(&dir, "flat/hand_crafted_imf/seed_2", |record| {
        record.train_wall_s = f64::NAN;
        let r = &mut record.results[2];
        r.mean_speed = 0.0;
        (r.cost_of_transport, r.cost_of_transport_positive, r.cost_of_transport_signed) =
            (f64::NAN, f64::NAN, f64::NAN);
        r.mean_xi[0] = f64::NAN;
    });
    let path = dir.join("flat/hand_crafted_imf/seed_2/eval/eval.json");
    assert!(std::fs::read_to_string(&path).unwrap().contains("\"train_wall_s\":null"));
    let report = study::report(&dir, None, false).unwrap();
    let runs = study::finished_runs(&dir).unwrap();
    let run = runs.iter().find(|r| r.structure == "hand_crafted_imf" && r.seed == 2).unwrap();
    assert!(run.record.train_wall_s.is_nan());
    assert!(run.record.results[2].cost_of_transport.is_nan() && run.record.results[2].mean_xi[0].is_nan());
    assert_eq!(run.record.results[1].cost_of_transport, 0.9);
    // The 2 m/s cell of that seed is flagged (it did not walk), the others still compared.
    assert!(report.markdown.contains("seed 2, 2 m/s"), "{}", report.markdown);
}

#[test]
fn an_amp_settings_report_gives_the_discriminator_at_the_end_of_training() {
    let dir = temp_dir("discriminator");
    for seed in 1..=2 {
        finished_run_in(&dir, "flat_dog", "amp", seed, &[1.0, 1.0, 1.0]);
        run_config(&dir, "flat_dog", "amp", seed, "amp_flat_dog.toml", None);
        // 60 iterations: D(expert) 0 for the first 10 and then 0.5 (seed 1) or 0.7 (seed 2), so
        // the last 50 average to 0.5 and 0.7: 0.60 ± 0.14 over the seeds.
        let late = if seed == 1 { 0.5 } else { 0.7 };
        let log: String = (1..=60)
            .map(|i| {
                let d = if i <= 10 { 0.0 } else { late };
                format!(
                    "{{\"iteration\":{i},\"mean_style_reward\":0.25,\"disc\":{{\"d_expert\":{d},\"d_policy\":-0.9}}}}\n"
                )
            })
            .collect();
        let run = dir.join(format!("flat_dog/amp/seed_{seed}"));
        std::fs::write(run.join("log.jsonl"), format!("{{\"event\":\"start\"}}\n{log}")).unwrap();
    }
    let md = study::report(&dir, None, false).unwrap().markdown;
    let table = &md[md.find("The discriminator at the end of training").unwrap_or_else(|| panic!("{md}"))..];
    let row = table.lines().find(|l| l.starts_with("| AMP w/o IMF |")).unwrap();
    assert_eq!(row, "| AMP w/o IMF | 0.60 ± 0.14 | -0.90 ± 0.00 | 0.25 ± 0.00 |");
    // A hand-crafted setting has no such table.
    finished_run(&dir, "hand_crafted", 1, &[1.0, 1.0, 1.0]);
    run_config(&dir, "flat", "hand_crafted", 1, "hand_crafted_flat.toml", None);
    let md = study::report(&dir, None, false).unwrap().markdown;
    assert_eq!(md.matches("The discriminator at the end of training").count(), 1, "{md}");
}

#[test]
fn a_plan_at_a_larger_budget_extends_a_finished_run_instead_of_counting_it() {
    let dir = temp_dir("extend");
    let mut s = spec(&dir);
    finished_run(&s.out, "tiny", 1, &[1.0, 1.1, 1.2]);
    finished_run(&s.out, "tiny", 2, &[1.0, 1.1, 1.2]);
    // The records say 1,000 steps: the plan at 1,000 has them finished.
    let jobs = study::plan(&s).unwrap();
    assert!(study::finished(&jobs[0]).unwrap().is_some());
    assert!(study::report(&s.out, Some(&jobs), false).unwrap().missing.is_empty());
    // At twice the budget seed 1 is a run to extend (its record short of the budget), seed 2
    // reached it already.
    s.budget = 2000;
    let jobs = study::plan(&s).unwrap();
    assert!(study::finished(&jobs[0]).unwrap().is_none());
    edit_record(&s.out, "flat/tiny/seed_2", |r| r.train_env_steps = 2016);
    assert!(study::finished(&jobs[1]).unwrap().is_some());
    let r = study::report(&s.out, Some(&jobs), false).unwrap();
    assert_eq!(r.missing, ["tiny, flat, seed 1 (its record at 1000 of 2000 steps, to extend)"]);
    assert!(r.markdown.contains("Seeds: tiny 2."), "{}", r.markdown);
}

#[test]
fn the_report_states_each_structures_budget_where_a_pair_mixes_budgets() {
    let dir = two_seed_pair("budgets");
    let r = study::report(&dir, None, false).unwrap();
    assert!(r.markdown.contains("Training: 1000 environment steps a run."), "{}", r.markdown);
    for seed in 1..=2 {
        edit_record(&dir, &format!("flat/hand_crafted_imf/seed_{seed}"), |r| r.train_env_steps = 40_009_728);
        edit_record(&dir, &format!("flat/hand_crafted/seed_{seed}"), |r| r.train_env_steps = 20_004_864);
    }
    let r = study::report(&dir, None, false).unwrap();
    assert!(
        r.markdown.contains("Hand-crafted w/o IMF 20.0 M; Hand-crafted w/ IMF 40.0 M. The budgets differ"),
        "{}",
        r.markdown
    );
}
