//! `imfloco imf`: one configuration, readable; or a JSONL batch of cases.

use crate::ImfArgs;
use anyhow::{Context, Result, bail};
use imf::FootImf;
use serde::Deserialize;
use serde_json::{Value, json};
use sim::{Dynamics, Robot, RobotOptions};
use std::collections::{BTreeMap, HashMap};
use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn run(args: &ImfArgs) -> Result<ExitCode> {
    imf::check_epsilon(args.epsilon)?;
    match (&args.model, &args.cases, &args.models) {
        (Some(model), None, None) => single(args, model).map(|_| ExitCode::SUCCESS),
        (None, Some(cases), Some(models)) => batch(args, cases, models),
        _ => bail!("give either --model M [--pose NAME | --qpos ...], or --cases FILE.jsonl --models DIR"),
    }
}

fn single(args: &ImfArgs, model: &Path) -> Result<()> {
    let opts = RobotOptions { feet: args.feet.clone(), passive: Vec::new() };
    let robot = Robot::load(model, &opts)?;
    for w in &robot.warnings {
        eprintln!("warning: {}: {w}", model.display());
    }
    let (qpos, pose) = match (&args.qpos, &args.pose) {
        (Some(q), _) => (q.clone(), "--qpos".to_string()),
        (None, Some(p)) => (
            robot.keyframe(p).with_context(|| format!("{}: no keyframe named '{p}'", model.display()))?,
            p.clone(),
        ),
        (None, None) => match robot.keyframe("stand") {
            Some(q) => (q, "stand".into()),
            None => (robot.qpos0(), "qpos0".into()),
        },
    };
    let mut dynamics = Dynamics::new(&robot);
    dynamics.set_qpos(&qpos)?;
    let mut feet = Vec::new();
    dynamics.feet_imf(args.armature, &mut feet)?;
    let armature = match args.armature {
        Some(a) => format!("{a} kg m² (override)"),
        None => "as in the model".into(),
    };
    println!(
        "{}: {:.3} kg, nv = {}, pose {pose}, armature {armature}, ε = {:e}",
        model.display(),
        robot.mass(),
        robot.nv(),
        args.epsilon
    );
    println!("{:<14} {:>12} {:>12}   {:<28} {:<28}", "foot", "ξ", "r_IMF", "eig Λ [kg]", "eig Λ_L [kg]");
    for (foot, f) in robot.feet.iter().zip(&feet) {
        let eig = |v: nalgebra::Vector3<f64>| format!("{:.4} {:.4} {:.4}", v[0], v[1], v[2]);
        println!(
            "{:<14} {:>12.6e} {:>12.6e}   {:<28} {:<28}",
            foot.name,
            f.xi,
            f.reward(args.epsilon),
            eig(f.lambda_eigenvalues()),
            eig(f.lambda_locked_eigenvalues())
        );
    }
    let mean = feet.iter().map(|f| f.reward(args.epsilon)).sum::<f64>() / feet.len() as f64;
    println!("mean r_IMF over {} feet: {mean:.6e}", feet.len());
    Ok(())
}

/// One input line of the batch mode.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Case {
    #[serde(rename = "id")]
    _id: Value,
    model: String,
    base_pos: [f64; 3],
    base_quat_wxyz: [f64; 4],
    #[serde(default)]
    joints: BTreeMap<String, f64>,
    foot: String,
    armature: Option<f64>,
}

/// Models compiled once per file; a file that fails to load keeps its error for every line.
struct Models {
    dir: PathBuf,
    loaded: HashMap<String, Result<Loaded, String>>,
}

type Loaded = (Robot, Dynamics<std::sync::Arc<sim::mujoco_rs::prelude::MjModel>>);

impl Models {
    fn get(&mut self, name: &str) -> Result<&mut Loaded, String> {
        let dir = &self.dir;
        let entry = self.loaded.entry(name.to_string()).or_insert_with(|| {
            let path = dir.join(name);
            if Path::new(name).components().any(|c| matches!(c, std::path::Component::ParentDir))
                || Path::new(name).is_absolute()
            {
                return Err(format!("model '{name}' must be a file inside {}", dir.display()));
            }
            // The data shares a copy of the model, so the cache owns both (no borrow to outlive).
            let robot = Robot::load(&path, &RobotOptions { feet: Some(Vec::new()), passive: Vec::new() })
                .map_err(|e| e.to_string())?;
            let model = std::sync::Arc::new(robot.model.clone());
            let dynamics = Dynamics::with_data(sim::mujoco_rs::prelude::MjData::new(model), &robot);
            Ok((robot, dynamics))
        });
        entry.as_mut().map_err(|e| e.clone())
    }
}

fn answer(models: &mut Models, case: &Case) -> Result<FootImf, String> {
    let (robot, dynamics) = models.get(&case.model)?;
    let joints: Vec<(String, f64)> = case.joints.iter().map(|(k, v)| (k.clone(), *v)).collect();
    let qpos = robot.configuration(case.base_pos, case.base_quat_wxyz, &joints).map_err(|e| e.to_string())?;
    let foot = robot
        .frame(&case.foot)
        .ok_or_else(|| format!("foot '{}' is no site, body or link of {}", case.foot, case.model))?;
    dynamics.set_qpos(&qpos).map_err(|e| e.to_string())?;
    dynamics.factor(case.armature).map_err(|e| e.to_string())?;
    dynamics.point_imf(foot.point).map_err(|e| e.to_string())
}

fn matrix_json(m: &nalgebra::Matrix3<f64>) -> Value {
    json!([
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]]
    ])
}

/// Removes a file when dropped, unless disarmed (`.0 = None`).
struct RemoveOnDrop(Option<PathBuf>);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        if let Some(p) = &self.0 {
            let _ = std::fs::remove_file(p);
        }
    }
}

fn batch(args: &ImfArgs, cases: &Path, dir: &Path) -> Result<ExitCode> {
    let input = std::fs::File::open(cases).with_context(|| format!("cannot open {}", cases.display()))?;
    if !dir.is_dir() {
        bail!("--models {}: not a folder", dir.display());
    }
    let (mut out, partial): (Box<dyn Write>, Option<(PathBuf, PathBuf)>) = match &args.out {
        None => (Box::new(BufWriter::new(std::io::stdout().lock())), None),
        Some(p) => {
            let tmp = p.with_extension("jsonl.partial");
            let f =
                std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
            (Box::new(BufWriter::new(f)), Some((tmp, p.clone())))
        }
    };
    // Whatever error ends the batch early, the partial output does not survive it.
    let mut guard = RemoveOnDrop(partial.as_ref().map(|(tmp, _)| tmp.clone()));
    let mut models = Models { dir: dir.to_path_buf(), loaded: HashMap::new() };
    let (mut ok, mut bad) = (0usize, 0usize);
    for (k, line) in std::io::BufReader::new(input).lines().enumerate() {
        let n = k + 1;
        let line = line.with_context(|| format!("{}:{n}: cannot read", cases.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let parsed: Result<Case, String> =
            serde_json::from_str(&line).map_err(|e| format!("not a valid case: {e}"));
        let id = serde_json::from_str::<Value>(&line)
            .ok()
            .and_then(|v| v.get("id").cloned())
            .unwrap_or(Value::Null);
        let result = parsed.and_then(|c| answer(&mut models, &c));
        let row = match result {
            Ok(f) => {
                ok += 1;
                json!({"id": id, "xi": f.xi, "Lambda": matrix_json(&f.lambda()), "Lambda_L": matrix_json(&f.lambda_locked()), "reward": f.reward(args.epsilon)})
            }
            Err(e) => {
                bad += 1;
                eprintln!("{}:{n}: {e}", cases.display());
                json!({"id": id, "line": n, "error": e})
            }
        };
        writeln!(out, "{row}")?;
    }
    out.flush()?;
    drop(out);
    if let Some((tmp, path)) = partial {
        std::fs::rename(&tmp, &path)
            .with_context(|| format!("cannot move {} to {}", tmp.display(), path.display()))?;
    }
    guard.0 = None;
    eprintln!("{ok} cases answered, {bad} rejected");
    Ok(if bad == 0 { ExitCode::SUCCESS } else { ExitCode::from(2) })
}
