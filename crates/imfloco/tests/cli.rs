//! The `imfloco imf` command as a user runs it.

use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn imfloco(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_imfloco")).args(args).current_dir(ROOT).output().unwrap()
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imfloco-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// ξ per foot as `imfloco imf --model` prints it.
fn printed_xi(out: &str) -> Vec<(String, f64)> {
    out.lines()
        .filter(|l| l.contains("_foot "))
        .map(|l| {
            let mut w = l.split_whitespace();
            (w.next().unwrap().to_string(), w.next().unwrap().parse().unwrap())
        })
        .collect()
}

#[test]
fn single_configuration_prints_every_foot() {
    let out = imfloco(&["imf", "--model", "models/husky/husky.xml", "--pose", "stand"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let xi = printed_xi(&text);
    assert_eq!(
        xi.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(),
        ["FL_foot", "FR_foot", "RL_foot", "RR_foot"]
    );
    assert!(xi.iter().all(|(_, x)| (0.0..1.0).contains(x) && *x > 0.0));
    // Left and right legs mirror each other in the stand pose.
    assert!((xi[0].1 - xi[1].1).abs() < 1e-12 && (xi[2].1 - xi[3].1).abs() < 1e-12);
}

#[test]
fn unknown_pose_is_a_clear_error() {
    let out = imfloco(&["imf", "--model", "models/husky/husky.xml", "--pose", "crouch"]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("husky.xml") && err.contains("crouch"), "{err}");
}

#[test]
fn batch_answers_good_lines_and_reports_bad_ones_by_number() {
    let dir = temp_dir("batch");
    std::fs::copy(Path::new(ROOT).join("models/husky/husky.xml"), dir.join("husky.xml")).unwrap();
    std::fs::copy(Path::new(ROOT).join("crates/sim/tests/data/quirky_leg.urdf"), dir.join("leg.urdf"))
        .unwrap();
    let stand = r#""base_pos":[0,0,0.3219],"base_quat_wxyz":[1,0,0,0],"joints":{"FL_hip_pitch":0.6,"FL_knee":-1.2,"FR_hip_pitch":0.6,"FR_knee":-1.2,"RL_hip_pitch":0.6,"RL_knee":-1.2,"RR_hip_pitch":0.6,"RR_knee":-1.2}"#;
    let lines = [
        format!(r#"{{"id":"a","model":"husky.xml",{stand},"foot":"FL_foot"}}"#),
        r#"{"id":"b","model":"husky.xml","base_pos":[0,0,0.3],"base_quat_wxyz":[1,0,0,0],"joints":{"FL_elbow":1},"foot":"FL_foot"}"#.into(),
        "this is not json".into(),
        r#"{"id":"d","model":"leg.urdf","base_pos":[0,0,0.5],"base_quat_wxyz":[0.9,0.1,0,0.2],"joints":{"knee":-1.0},"foot":"foot","armature":0.01}"#.into(),
        r#"{"id":"e","model":"husky.xml","base_pos":[0,0,0.3],"base_quat_wxyz":[1,0,0,0],"foot":"FL_hand"}"#.into(),
        r#"{"id":"f","model":"nothere.xml","base_pos":[0,0,0.3],"base_quat_wxyz":[1,0,0,0],"foot":"x"}"#.into(),
        format!(r#"{{"id":7,"model":"husky.xml",{stand},"foot":"RL_foot"}}"#),
    ];
    let cases = dir.join("cases.jsonl");
    std::fs::write(&cases, lines.join("\n") + "\n").unwrap();
    let out_path = dir.join("out.jsonl");
    let out = imfloco(&[
        "imf",
        "--cases",
        cases.to_str().unwrap(),
        "--models",
        dir.to_str().unwrap(),
        "--out",
        out_path.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "bad lines give a non-zero exit");
    let err = String::from_utf8(out.stderr).unwrap();
    for (n, needle) in
        [(2, "unknown joint 'FL_elbow'"), (3, "not a valid case"), (5, "FL_hand"), (6, "nothere.xml")]
    {
        assert!(err.contains(&format!("cases.jsonl:{n}: ")) && err.contains(needle), "line {n}: {err}");
    }
    assert!(!dir.join("out.jsonl.partial").exists());
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(&out_path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 7, "one output line per input line");
    let ids: Vec<String> = rows.iter().map(|r| r["id"].to_string()).collect();
    assert_eq!(ids, [r#""a""#, r#""b""#, "null", r#""d""#, r#""e""#, r#""f""#, "7"]);
    for k in [0, 3, 6] {
        let xi = rows[k]["xi"].as_f64().unwrap();
        assert!((0.0..1.0).contains(&xi));
        assert!((rows[k]["reward"].as_f64().unwrap() + (1.0 - xi).ln()).abs() < 1e-12);
        assert_eq!(rows[k]["Lambda"].as_array().unwrap().len(), 3);
    }
    assert_eq!(rows[1]["line"], 2);
    // The batch agrees with the single-configuration mode at the stand pose.
    let single = imfloco(&["imf", "--model", "models/husky/husky.xml", "--pose", "stand"]);
    let xi = printed_xi(&String::from_utf8(single.stdout).unwrap());
    assert!((rows[0]["xi"].as_f64().unwrap() - xi[0].1).abs() < 1e-6 * xi[0].1);
    assert!((rows[6]["xi"].as_f64().unwrap() - xi[2].1).abs() < 1e-6 * xi[2].1);
}

/// A config with the repo's absolute paths and a tiny budget.
fn tiny_config(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(Path::new(ROOT).join("configs/hand_crafted_imf_flat.toml")).unwrap();
    let text =
        text.replace("num_worlds = 512", "num_worlds = 4").replace("mini_batches = 2", "mini_batches = 1");
    let extra = format!(
        "\n[robot]\nmodel = \"{ROOT}/models/husky/husky.xml\"\n\n[sim]\nthreads = 2\n\n[train]\niterations = 2\nsave_interval = 1\n"
    );
    let extra_ppo = "steps_per_env = 4\nlearning_epochs = 1\nactor_hidden = [16]\ncritic_hidden = [16]\n";
    let text = text.replace("[ppo]\n", &format!("[ppo]\n{extra_ppo}")) + &extra;
    let path = dir.join("tiny.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn train_resume_eval_render_and_export_end_to_end() {
    let dir = temp_dir("pipeline");
    let _ = std::fs::remove_dir_all(dir.join("run"));
    let cfg = tiny_config(&dir);
    let run = dir.join("run");
    let (c, r) = (cfg.to_str().unwrap(), run.to_str().unwrap());
    let out = imfloco(&["train", "--config", c, "--out", r, "--quiet"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 2);
    assert!(run.join("training.png").is_file() && run.join("checkpoints/iter_000002.safetensors").is_file());
    // A second run into the same folder must not overwrite it silently.
    let again = imfloco(&["train", "--config", c, "--out", r, "--quiet"]);
    assert!(!again.status.success() && String::from_utf8_lossy(&again.stderr).contains("--resume"));
    // Resume to a larger budget continues the log.
    let more = imfloco(&["train", "--config", c, "--out", r, "--quiet", "--resume", "--iterations", "3"]);
    assert!(more.status.success(), "{}", String::from_utf8_lossy(&more.stderr));
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(log.lines().last().unwrap()).unwrap();
    assert_eq!(last["iteration"], 3);
    // A run killed after logging an iteration past its last checkpoint: the resumed run
    // logs every iteration exactly once.
    let mut with_stray = log.clone();
    with_stray.push_str("{\"iteration\":4,\"env_steps\":0}\n");
    std::fs::write(run.join("log.jsonl"), with_stray).unwrap();
    let ckpt3 = std::fs::read(run.join("checkpoints/iter_000003.safetensors")).unwrap();
    let fourth = imfloco(&["train", "--config", c, "--out", r, "--quiet", "--resume", "--iterations", "4"]);
    assert!(fourth.status.success(), "{}", String::from_utf8_lossy(&fourth.stderr));
    let iterations = |run: &Path| -> Vec<u64> {
        std::fs::read_to_string(run.join("log.jsonl"))
            .unwrap()
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()?["iteration"].as_u64())
            .collect()
    };
    assert_eq!(iterations(&run), [1, 2, 3, 4]);
    // Resuming with another config is refused, naming the key, unless allowed (then logged).
    std::fs::remove_file(run.join("checkpoints/iter_000004.safetensors")).unwrap();
    let to_4_at_5_worlds =
        ["train", "--config", c, "--out", r, "--quiet", "--resume", "--iterations", "4", "--worlds", "5"];
    let other = imfloco(&to_4_at_5_worlds);
    let err = String::from_utf8_lossy(&other.stderr);
    assert!(!other.status.success() && err.contains("env.num_worlds"), "{err}");
    let allowed = imfloco(&[&to_4_at_5_worlds[..], &["--allow-config-change"]].concat());
    assert!(allowed.status.success(), "{}", String::from_utf8_lossy(&allowed.stderr));
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    assert!(log.contains("\"event\":\"config_change\"") && log.contains("env.num_worlds"), "{log}");
    // Every resume is in the log, at the iteration it continued from.
    let resumes: Vec<u64> = log
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == "resume")
        .filter_map(|v| v["at_iteration"].as_u64())
        .collect();
    assert_eq!(resumes, [2, 3, 3], "{log}");
    assert_eq!(iterations(&run), [1, 2, 3, 4]);
    // A finished run called again trains nothing and leaves its log as it was.
    let finished = imfloco(&to_4_at_5_worlds);
    assert!(finished.status.success(), "{}", String::from_utf8_lossy(&finished.stderr));
    assert_eq!(std::fs::read_to_string(run.join("log.jsonl")).unwrap(), log);
    // A damaged newest checkpoint is refused, naming the newest sound one, and
    // --resume-from-last-good continues from that.
    let newest = run.join("checkpoints/iter_000004.safetensors");
    let mut bytes = std::fs::read(&newest).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x01;
    std::fs::write(&newest, bytes).unwrap();
    let args =
        ["train", "--config", c, "--out", r, "--quiet", "--resume", "--iterations", "5", "--worlds", "5"];
    let refused = imfloco(&args);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success()
            && err.contains("iter_000004")
            && err.contains("damaged")
            && err.contains("iter_000003")
            && err.contains("--resume-from-last-good"),
        "{err}"
    );
    let fallback = imfloco(&[&args[..], &["--resume-from-last-good"]].concat());
    assert!(fallback.status.success(), "{}", String::from_utf8_lossy(&fallback.stderr));
    assert_eq!(iterations(&run), [1, 2, 3, 4, 5]);
    std::fs::write(run.join("checkpoints/iter_000003.safetensors"), ckpt3).unwrap();
    let ckpt = run.join("checkpoints/iter_000003.safetensors");
    let ck = ckpt.to_str().unwrap();
    let eval_dir = dir.join("eval");
    let e = imfloco(&[
        "eval",
        "--checkpoint",
        ck,
        "--worlds",
        "3",
        "--speeds",
        "1.0",
        "--out",
        eval_dir.to_str().unwrap(),
    ]);
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let table = String::from_utf8(e.stdout).unwrap();
    assert!(table.contains("| policy | CoT 1 m/s |"), "{table}");
    for f in ["eval.json", "eval.md", "power_over_time.png", "cot_per_speed.png", "xi_gait.png"] {
        assert!(eval_dir.join(f).is_file(), "{f} missing");
    }
    let render_dir = dir.join("render");
    let rd = render_dir.to_str().unwrap();
    let rr = imfloco(&[
        "render",
        "--checkpoint",
        ck,
        "--duration",
        "1.2",
        "--snapshots",
        "2",
        "--width",
        "64",
        "--height",
        "48",
        "--out",
        rd,
    ]);
    assert!(rr.status.success(), "{}", String::from_utf8_lossy(&rr.stderr));
    let png = std::fs::read(render_dir.join("strip.png")).unwrap();
    // PNG header: width and height of the strip (two 64 × 48 frames side by side).
    assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 128);
    assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 48);
    let gif = std::fs::read(render_dir.join("rollout.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    let onnx = dir.join("policy.onnx");
    let x = imfloco(&["export", "--checkpoint", ck, "--out", onnx.to_str().unwrap()]);
    assert!(x.status.success() && std::fs::metadata(&onnx).unwrap().len() > 1000);
    // Export never writes onto its input, nor a format its extension does not name.
    let before = std::fs::read(ck).unwrap();
    let onto = imfloco(&["export", "--checkpoint", ck, "--out", ck]);
    assert!(!onto.status.success() && String::from_utf8_lossy(&onto.stderr).contains("is the checkpoint"));
    assert_eq!(std::fs::read(ck).unwrap(), before, "the checkpoint was replaced");
    let pt = dir.join("policy.pt");
    let wrong = imfloco(&["export", "--checkpoint", ck, "--out", pt.to_str().unwrap()]);
    assert!(!wrong.status.success() && String::from_utf8_lossy(&wrong.stderr).contains("not '.pt'"));
    assert!(!pt.exists());
}

#[test]
fn bad_config_is_a_clear_error() {
    let dir = temp_dir("badcfg");
    let path = dir.join("bad.toml");
    std::fs::write(&path, "[rewards.weights]\ntracking_lin_vell = 1.0\n").unwrap();
    let out = imfloco(&["train", "--config", path.to_str().unwrap(), "--print-config"]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("bad.toml") && err.contains("tracking_lin_vell"), "{err}");
}

/// Bad configs and arguments: a clear error naming the field or argument, a non-zero exit, no
/// panic (exit 101) and no abort.
#[test]
fn bad_inputs_get_clear_errors() {
    let dir = temp_dir("badinputs");
    let cases: [(&str, &str); 7] = [
        ("[ppo]\nactor_hidden = [0]\n", "ppo.actor_hidden[0] = 0"),
        ("[ppo]\nactor_hidden = []\n", "ppo.actor_hidden = []"),
        ("[ppo]\ncritic_hidden = [256, 0]\n", "ppo.critic_hidden[1] = 0"),
        ("[amp]\ndisc_hidden = [0]\n", "amp.disc_hidden[0] = 0"),
        ("[ppo]\nmini_batches = 100000\n", "ppo.mini_batches = 100000 exceeds"),
        ("[rewards]\nimf_armature = \"pinocchio\"\n", "pinocchio"),
        ("[ppo]\nmin_learning_rate = 0.1\nmax_learning_rate = 0.01\n", "ppo.min_learning_rate"),
    ];
    for (k, (toml, want)) in cases.iter().enumerate() {
        let path = dir.join(format!("bad_{k}.toml"));
        std::fs::write(&path, toml).unwrap();
        let out = imfloco(&["train", "--config", path.to_str().unwrap(), "--print-config"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.code() == Some(1) && err.contains(want), "{toml:?}: {:?} {err}", out.status);
    }
    let cfg = "configs/hand_crafted_flat.toml";
    for (args, want) in [
        (vec!["train", "--config", cfg, "--steps", "0", "--print-config"], "--steps 0"),
        (vec!["train", "--config", cfg, "--iterations", "0", "--print-config"], "--iterations 0"),
        (vec!["eval", "--checkpoint", "none.safetensors", "--speeds", "1e9"], "--speeds"),
        (vec!["render", "--checkpoint", "none.safetensors", "--width", "100000"], "--width"),
    ] {
        let out = imfloco(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && out.status.code() != Some(101) && err.contains(want),
            "{args:?}: {err}"
        );
    }
}

/// `kill -9` in the middle of training, then `--resume`: at most one save interval is lost,
/// the log holds every iteration once, and every row up to the checkpoint resumed from is the
/// row an uninterrupted run with the same config and seed writes.
#[test]
fn a_report_from_a_missing_folder_is_an_error_and_creates_nothing() {
    let missing = temp_dir("report").join("no_such_results");
    let _ = std::fs::remove_dir_all(&missing);
    let out = imfloco(&["reproduce", "--report", "--results", missing.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no such folder"), "{err}");
    assert!(!missing.exists(), "the mistyped folder was created");
}

#[test]
fn a_fresh_run_does_not_overwrite_a_finished_one() {
    let dir = temp_dir("finished");
    let cfg = tiny_config(&dir);
    let c = cfg.to_str().unwrap();
    // A finished run as committed: log, config, policy and evaluation, no checkpoints.
    let run = dir.join("finished_run");
    let _ = std::fs::remove_dir_all(&run);
    std::fs::create_dir_all(run.join("eval")).unwrap();
    let log: String = (1..=40).map(|i| format!("{{\"iteration\":{i}}}\n")).collect();
    std::fs::write(run.join("log.jsonl"), &log).unwrap();
    std::fs::write(run.join("config.toml"), "[train]\n").unwrap();
    let out = imfloco(&["train", "--config", c, "--out", run.to_str().unwrap(), "--quiet"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("holds a finished run (eval)"), "{err}");
    assert_eq!(std::fs::read_to_string(run.join("log.jsonl")).unwrap(), log, "the log was touched");
    assert_eq!(std::fs::read_to_string(run.join("config.toml")).unwrap(), "[train]\n");
    // Its evaluation gone too, the log alone reached past a checkpoint (save_interval 1): kept.
    std::fs::remove_dir_all(run.join("eval")).unwrap();
    let out = imfloco(&["train", "--config", c, "--out", run.to_str().unwrap(), "--quiet"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no checkpoint is left"), "{err}");
    assert_eq!(std::fs::read_to_string(run.join("log.jsonl")).unwrap(), log);
}

#[test]
fn a_killed_run_resumes_without_losing_or_repeating_iterations() {
    let dir = temp_dir("kill9");
    let cfg = tiny_config(&dir);
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("iterations = 2\nsave_interval = 1", "iterations = 150\nsave_interval = 5");
    std::fs::write(&cfg, text).unwrap();
    let c = cfg.to_str().unwrap();
    let (whole, killed) = (dir.join("whole"), dir.join("killed"));
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&killed);
    let out = imfloco(&["train", "--config", c, "--out", whole.to_str().unwrap(), "--quiet"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows = |run: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(run.join("log.jsonl"))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    };
    let mut child = Command::new(env!("CARGO_BIN_EXE_imfloco"))
        .args(["train", "--config", c, "--out", killed.to_str().unwrap(), "--quiet"])
        .current_dir(ROOT)
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while rows(&killed).len() < 23 && start.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let at_kill = rows(&killed).len();
    assert!((23..150).contains(&at_kill), "the run was not caught mid-way ({at_kill} rows)");
    let out = imfloco(&["train", "--config", c, "--out", killed.to_str().unwrap(), "--quiet", "--resume"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let resumed_from: usize = err
        .split("iter_")
        .nth(1)
        .and_then(|s| s.get(..6))
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no 'resuming from' line: {err}"));
    assert!(at_kill - resumed_from <= 5, "lost {} iterations (save interval 5)", at_kill - resumed_from);
    let (a, b) = (rows(&whole), rows(&killed));
    let iterations: Vec<u64> = b.iter().filter_map(|r| r["iteration"].as_u64()).collect();
    assert_eq!(iterations, (1..=150).collect::<Vec<u64>>());
    let deterministic = |r: &serde_json::Value| {
        (r["env_steps"].clone(), r["mean_reward"].clone(), r["ppo"].clone(), r["episode_terms"].clone())
    };
    for i in 0..resumed_from {
        assert_eq!(
            deterministic(&a[i]),
            deterministic(&b[i]),
            "row {} differs from the uninterrupted run",
            i + 1
        );
    }
}

#[test]
fn an_unknown_gemm_backend_is_an_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_imfloco"))
        .args(["imf", "--model", "models/husky/husky.xml", "--pose", "stand"])
        .env("IMFLOCO_GEMM", "blis")
        .current_dir(ROOT)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.code() == Some(1) && err.contains("IMFLOCO_GEMM=\"blis\""), "{err}");
}

/// A plan of the tiny config (`tiny_flat.toml` in `dir/configs`) into `dir/results`, written to
/// `plan`: its jobs.
fn tiny_plan(
    dir: &Path,
    plan: &Path,
    seeds: &str,
    budget: &str,
    eval_worlds: &str,
    last: &str,
) -> Vec<serde_json::Value> {
    let configs = dir.join("configs");
    std::fs::create_dir_all(&configs).unwrap();
    std::fs::copy(tiny_config(dir), configs.join("tiny_flat.toml")).unwrap();
    let out = imfloco(&[
        "reproduce",
        "--structures",
        "tiny",
        "--seeds",
        seeds,
        "--budget",
        budget,
        "--eval-worlds",
        eval_worlds,
        "--last-checkpoints",
        last,
        "--configs",
        configs.to_str().unwrap(),
        "--out",
        dir.join("results").to_str().unwrap(),
        "--plan",
        plan.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::read_to_string(plan).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// Runs a plan's job from its own command line, as another machine would (with this build's
/// binary).
fn run_job_command(job: &serde_json::Value) {
    let command = job["command"].as_str().unwrap().replacen("imfloco", env!("CARGO_BIN_EXE_imfloco"), 1);
    let run =
        Command::new("sh").arg("-c").arg(format!("{command} --quiet")).current_dir(ROOT).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

#[test]
fn a_planned_job_runs_from_its_own_command_line_and_its_policy_evaluates_the_same_again() {
    let dir = temp_dir("plan");
    let _ = std::fs::remove_dir_all(dir.join("results"));
    let (plan, results) = (dir.join("plan.jsonl"), dir.join("results"));
    let jobs = tiny_plan(&dir, &plan, "2", "32", "4", "2");
    assert_eq!(jobs.len(), 2);
    run_job_command(&jobs[0]);
    let seed_1 = results.join("flat/tiny/seed_1");
    assert!(seed_1.join("policy.safetensors").is_file() && seed_1.join("eval/eval.json").is_file());
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(seed_1.join("eval/eval.json")).unwrap()).unwrap();
    assert_eq!(record["averaged_checkpoints"].as_array().unwrap().len(), 2);
    // The per-foot figures are labelled with the model's foot frames, in their order.
    assert_eq!(record["feet"], serde_json::json!(["FL_foot", "FR_foot", "RL_foot", "RR_foot"]));
    // The join lists the job that did not run, and the shipped policy evaluates as recorded.
    let report = imfloco(&[
        "reproduce",
        "--report",
        "--results",
        results.to_str().unwrap(),
        "--jobs",
        plan.to_str().unwrap(),
        "--verify",
    ]);
    let text = String::from_utf8_lossy(&report.stdout);
    assert!(report.status.success(), "{}", String::from_utf8_lossy(&report.stderr));
    assert!(text.contains("- tiny, flat, seed 2 (not started)"), "{text}");
    let row = text.lines().find(|l| l.contains("flat/tiny/seed_1 |")).expect("a verification row");
    assert!(row.ends_with("| 0.0e0 |"), "{row}");
    assert!(results.join("report.md").is_file() && results.join("runs.md").is_file());
    // With the second job run too, --verify-seeds 1 re-evaluates seed 1 only.
    run_job_command(&jobs[1]);
    let verified = |extra: &[&str]| {
        let mut a = vec!["reproduce", "--report", "--results", results.to_str().unwrap(), "--verify"];
        a.extend_from_slice(extra);
        let out = imfloco(&a);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        ["seed_1 |", "seed_2 |"].map(|s| text.lines().any(|l| l.contains(&format!("flat/tiny/{s}"))))
    };
    assert_eq!(verified(&[]), [true, true]);
    assert_eq!(verified(&["--verify-seeds", "1"]), [true, false]);
    // A record written before the servos' model, its checkpoints gone (as committed): its final
    // policy gains the electrical figures; what it recorded stays as it was, byte for byte.
    let seed_2 = results.join("flat/tiny/seed_2");
    let json = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let mut old = json(&seed_2.join("eval/eval.json"));
    for r in old["results"].as_array_mut().unwrap() {
        assert!(r["electrical"]["power"].as_f64().unwrap() > 0.0, "{r}");
        r.as_object_mut().unwrap().remove("electrical");
    }
    std::fs::write(seed_2.join("eval/eval.json"), serde_json::to_string_pretty(&old).unwrap()).unwrap();
    std::fs::remove_dir_all(seed_2.join("checkpoints")).unwrap();
    let seed_1_bytes = std::fs::read(seed_1.join("eval/eval.json")).unwrap();
    let out = imfloco(&["reproduce", "--report", "--results", results.to_str().unwrap(), "--final-policy"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(seed_1.join("eval/eval.json")).unwrap(), seed_1_bytes);
    let new = json(&seed_2.join("eval/eval.json"));
    assert_eq!(new["results"], old["results"]);
    let fin = &new["final_policy"];
    assert_eq!(fin["max_relative_difference"].as_f64(), Some(0.0), "{fin}");
    for (r, recorded) in fin["results"].as_array().unwrap().iter().zip(old["results"].as_array().unwrap()) {
        assert!(r["electrical"]["power"].as_f64().unwrap() > 0.0);
        assert_eq!(r["electrical"]["outside_envelope"].as_array().unwrap().len(), 12);
        assert_eq!(r["impacts"]["touchdowns"].as_array().unwrap().len(), 4);
        assert!(r["peak_power"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["speed"] == recorded["speed"]);
    }
    let report = std::fs::read_to_string(results.join("report.md")).unwrap();
    assert!(
        report.contains("The servos' supply")
            && report.contains("1 run recorded before these figures were measured"),
        "{report}"
    );
    // The weights-only policy exports to ONNX like a checkpoint.
    let onnx = dir.join("policy.onnx");
    let export = imfloco(&[
        "export",
        "--checkpoint",
        seed_1.join("policy.safetensors").to_str().unwrap(),
        "--out",
        onnx.to_str().unwrap(),
    ]);
    assert!(export.status.success() && onnx.is_file(), "{}", String::from_utf8_lossy(&export.stderr));
    // A run that ships no policy (those trained on the CC BY-NC dog clips) is listed as such by
    // --verify, which re-evaluates the others.
    std::fs::remove_file(seed_2.join("policy.safetensors")).unwrap();
    let out = imfloco(&["reproduce", "--report", "--results", results.to_str().unwrap(), "--verify"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let row =
        |s: &str| text.lines().find(|l| l.contains(&format!("flat/tiny/{s} |"))).unwrap_or("").to_string();
    assert!(row("seed_2").ends_with("| no policy shipped | — |"), "{text}");
    assert!(row("seed_1").ends_with("| 0.0e0 |"), "{text}");
    // Nor can --final-policy measure what such a run's record lacks: it says so, changes
    // nothing, and goes on to the others.
    let mut lacking = json(&seed_2.join("eval/eval.json"));
    lacking.as_object_mut().unwrap().remove("final_policy");
    std::fs::write(seed_2.join("eval/eval.json"), serde_json::to_string_pretty(&lacking).unwrap()).unwrap();
    let before = std::fs::read(seed_2.join("eval/eval.json")).unwrap();
    let out = imfloco(&["reproduce", "--report", "--results", results.to_str().unwrap(), "--final-policy"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(text.contains("seed_2: no policy.safetensors"), "{text}");
    assert_eq!(std::fs::read(seed_2.join("eval/eval.json")).unwrap(), before);
}

#[test]
fn a_motion_clip_renders_on_the_robot_and_a_foreign_clip_is_refused() {
    let dir = temp_dir("render-motion");
    let out = dir.join("render");
    let r = imfloco(&[
        "render",
        "--motion",
        "models/husky/motions/trot_1.0.json",
        "--snapshots",
        "3",
        "--width",
        "64",
        "--height",
        "48",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let png = std::fs::read(out.join("strip.png")).unwrap();
    assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 3 * 64);
    assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 48);
    let gif = std::fs::read(out.join("motion.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    // A clip of another robot's joints is an error naming the joint, and writes nothing.
    let clip = std::fs::read_to_string(Path::new(ROOT).join("models/husky/motions/trot_1.0.json")).unwrap();
    let foreign = dir.join("foreign.json");
    std::fs::write(&foreign, clip.replace("\"FL_knee\"", "\"front_left_knee\"")).unwrap();
    let other = dir.join("other");
    let bad = imfloco(&["render", "--motion", foreign.to_str().unwrap(), "--out", other.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        !bad.status.success() && err.contains("'front_left_knee'") && err.contains("foreign.json"),
        "{err}"
    );
    assert!(!other.exists());
    let preset =
        imfloco(&["motion", "retarget", "--source", "cat", "--keypoints", "k.txt", "--out", "m.json"]);
    let err = String::from_utf8_lossy(&preset.stderr);
    assert!(!preset.status.success() && err.contains("synthetic, dog"), "{err}");
}

#[test]
fn a_study_of_any_named_setting_plans_from_its_configs() {
    let dir = temp_dir("named-setting");
    let configs = dir.join("configs");
    std::fs::create_dir_all(&configs).unwrap();
    let text = std::fs::read_to_string(tiny_config(&dir)).unwrap() + "\n[sim.servo]\nregeneration = true\n";
    std::fs::write(configs.join("tiny_flat_dc.toml"), text).unwrap();
    let plan = dir.join("plan.jsonl");
    let out = imfloco(&[
        "reproduce",
        "--terrain",
        "flat_dc",
        "--structures",
        "tiny",
        "--seeds",
        "1",
        "--budget",
        "32",
        "--configs",
        configs.to_str().unwrap(),
        "--out",
        dir.join("results").to_str().unwrap(),
        "--plan",
        plan.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let job: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&plan).unwrap().lines().next().unwrap()).unwrap();
    assert_eq!(job["terrain"], "flat_dc");
    assert!(job["run_dir"].as_str().unwrap().ends_with("results/flat_dc/tiny/seed_1"), "{job}");
    // A setting without configs is an error naming the file it looked for.
    let out = imfloco(&[
        "reproduce",
        "--terrain",
        "moon",
        "--structures",
        "tiny",
        "--configs",
        configs.to_str().unwrap(),
        "--plan",
        plan.to_str().unwrap(),
    ]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("tiny_moon.toml"));
}

#[test]
fn jobs_run_side_by_side_give_the_numbers_they_give_one_at_a_time() {
    let dir = temp_dir("parallel");
    let configs = dir.join("configs");
    std::fs::create_dir_all(&configs).unwrap();
    std::fs::copy(tiny_config(&dir), configs.join("tiny_flat.toml")).unwrap();
    let run = |name: &str, parallel: &str, cores: &str| -> PathBuf {
        let (plan, results) = (dir.join(format!("{name}.jsonl")), dir.join(name));
        let _ = std::fs::remove_dir_all(&results);
        let (c, r, p) = (configs.to_str().unwrap(), results.to_str().unwrap(), plan.to_str().unwrap());
        let common =
            ["--structures", "tiny", "--seeds", "2", "--budget", "32", "--eval-worlds", "4", "--configs", c];
        let mut args = vec!["reproduce", "--out", r, "--cores-per-job", cores, "--plan", p];
        args.extend_from_slice(&common);
        let out = imfloco(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let out = imfloco(&["reproduce", "--jobs", p, "--out", r, "--parallel", parallel]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        results
    };
    // One at a time on 2 threads each, against side by side on one thread each.
    let (alone, beside) = (run("alone", "1", "2"), run("beside", "2", "1"));
    // Everything but the clocks: the training logs row for row, the evaluations' figures.
    let without_time = |p: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                for key in ["wall_s", "steps_per_s", "time_sim_s", "time_inference_s", "time_update_s"] {
                    v.as_object_mut().unwrap().remove(key);
                }
                v
            })
            .collect()
    };
    let figures = |p: &Path| -> serde_json::Value {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        v["results"].clone()
    };
    for seed in ["seed_1", "seed_2"] {
        let (a, b) = (alone.join("flat/tiny").join(seed), beside.join("flat/tiny").join(seed));
        assert_eq!(without_time(&a.join("log.jsonl")), without_time(&b.join("log.jsonl")), "{seed}");
        assert_eq!(figures(&a.join("eval/eval.json")), figures(&b.join("eval/eval.json")), "{seed}");
    }
    // The two seeds differ: the comparison above could fail.
    let (s1, s2) = (alone.join("flat/tiny/seed_1/log.jsonl"), alone.join("flat/tiny/seed_2/log.jsonl"));
    assert_ne!(without_time(&s1), without_time(&s2));
    assert!(beside.join("report.md").is_file());
    let config = |dir: &Path| std::fs::read_to_string(dir.join("flat/tiny/seed_1/config.toml")).unwrap();
    assert!(config(&alone).contains("threads = 2") && config(&beside).contains("threads = 1"));
    // A plan that puts two jobs in one run folder is refused before anything runs.
    let twice = dir.join("twice.jsonl");
    let line = std::fs::read_to_string(dir.join("beside.jsonl")).unwrap().lines().next().unwrap().to_string();
    std::fs::write(&twice, format!("{line}\n{line}\n")).unwrap();
    let out = imfloco(&["reproduce", "--jobs", twice.to_str().unwrap(), "--parallel", "2"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("jobs 1 and 2 both run in"), "{err}");
    let out =
        imfloco(&["reproduce", "--jobs", dir.join("beside.jsonl").to_str().unwrap(), "--parallel", "0"]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--parallel 0"));
}

#[test]
fn eval_follows_the_policys_config_protocol_and_its_flags_win() {
    let dir = temp_dir("eval-protocol");
    let cfg = tiny_config(&dir);
    let text = std::fs::read_to_string(&cfg).unwrap()
        + "\n[eval]\nworlds = 2\nspeeds = [0.5]\nsettle_s = 0.1\nmeasure_s = 0.2\n";
    std::fs::write(&cfg, text).unwrap();
    let run = dir.join("run");
    let _ = std::fs::remove_dir_all(&run);
    let out =
        imfloco(&["train", "--config", cfg.to_str().unwrap(), "--out", run.to_str().unwrap(), "--quiet"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ckpt = run.join("checkpoints/iter_000002.safetensors");
    let protocol = |flags: &[&str], name: &str| -> serde_json::Value {
        let out_dir = dir.join(name);
        let mut args =
            vec!["eval", "--checkpoint", ckpt.to_str().unwrap(), "--out", out_dir.to_str().unwrap()];
        args.extend_from_slice(flags);
        let e = imfloco(&args);
        assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
        let record: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out_dir.join("eval.json")).unwrap()).unwrap();
        record["protocol"].clone()
    };
    let own = protocol(&[], "own");
    assert_eq!((own["worlds"].as_u64(), own["speeds"].clone()), (Some(2), serde_json::json!([0.5])));
    assert_eq!(own["measure_s"].as_f64(), Some(0.2));
    let flagged = protocol(&["--speeds", "1.0"], "flagged");
    assert_eq!((flagged["worlds"].as_u64(), flagged["speeds"].clone()), (Some(2), serde_json::json!([1.0])));
    // The protocol is no part of training: a resume may change it without --allow-config-change.
    let text = std::fs::read_to_string(&cfg).unwrap().replace("speeds = [0.5]", "speeds = [0.25]");
    std::fs::write(&cfg, text).unwrap();
    let (c, r) = (cfg.to_str().unwrap(), run.to_str().unwrap());
    let more = imfloco(&["train", "--config", c, "--out", r, "--quiet", "--resume", "--iterations", "3"]);
    assert!(more.status.success(), "{}", String::from_utf8_lossy(&more.stderr));
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    assert!(!log.contains("config_change"), "{log}");
}

#[test]
fn a_plan_at_twice_the_budget_extends_the_finished_run_from_its_last_checkpoint() {
    let dir = temp_dir("extend");
    let _ = std::fs::remove_dir_all(dir.join("results"));
    let results = dir.join("results");
    // 4 worlds x 4 steps an iteration: 32 steps are 2 iterations, 64 are 4.
    let run_seed_1 = |budget: &str| {
        let jobs = tiny_plan(&dir, &dir.join(format!("plan_{budget}.jsonl")), "1", budget, "2", "1");
        run_job_command(&jobs[0]);
    };
    let seed_1 = results.join("flat/tiny/seed_1");
    let record = || -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(seed_1.join("eval/eval.json")).unwrap()).unwrap()
    };
    run_seed_1("32");
    assert_eq!(record()["train_env_steps"], 32);
    let first: Vec<String> =
        std::fs::read_to_string(seed_1.join("log.jsonl")).unwrap().lines().map(str::to_string).collect();
    run_seed_1("64");
    let r = record();
    assert_eq!(r["train_env_steps"], 64);
    assert!(r["checkpoint"].as_str().unwrap().ends_with("iter_000004.safetensors"), "{r}");
    // The extension continued the log from iteration 2 (its rows kept as they were), saying so.
    let log: Vec<String> =
        std::fs::read_to_string(seed_1.join("log.jsonl")).unwrap().lines().map(str::to_string).collect();
    assert_eq!(log[..first.len()], first[..]);
    assert_eq!(log[first.len()], r#"{"at_iteration":2,"event":"resume"}"#);
    assert_eq!(log.iter().filter(|l| l.contains("\"iteration\"")).count(), 4);
}
