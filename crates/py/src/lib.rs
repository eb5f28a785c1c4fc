//! `imfloco._imfloco`: the Python extension. Thin bindings over the library crates — the IMF
//! (`imf`), the robot and physics (`sim`), the environment (`task`), and the experiment API
//! (`experiment`) that the command line uses too. The Python package `imfloco` wraps these in
//! its public API (`python/imfloco/__init__.py`).

use learn::env::{TrainEnv, VecEnv, WorldExtras};
use numpy::ndarray::{Array1, Array2, Array4};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArray3, PyReadonlyArray4,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// `(feet, xi, reward)` of `imf_of_model`.
type FeetImf<'py> = (Vec<String>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// `(obs, reward, terminated, truncated, info)` of `Env.step`, as Gymnasium's `step`.
type StepResult<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyDict>,
);

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn runtime_error(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(format!("{e:#}"))
}

/// The IMF of `F` feet in each of `N` states from a simulator's matrices (the paper's eqs.
/// 5–12; crate `imf`): `h` is `[N, nv, nv]` (base coordinates first), `j` is `[N, F, 3, nv]`
/// (each foot point's linear Jacobian). Returns `xi [N, F]`, `reward [N, F]` and, with
/// `return_lambda`, `Lambda` and `Lambda_L` `[N, F, 3, 3]`. States are spread over threads,
/// without the GIL; a bad state is an error naming its index.
#[pyfunction]
#[pyo3(signature = (h, j, n_base = 6, epsilon = imf::DEFAULT_EPSILON, return_lambda = false))]
fn imf_from_matrices<'py>(
    py: Python<'py>,
    h: PyReadonlyArray3<'py, f64>,
    j: PyReadonlyArray4<'py, f64>,
    n_base: usize,
    epsilon: f64,
    return_lambda: bool,
) -> PyResult<Bound<'py, PyAny>> {
    imf::check_epsilon(epsilon).map_err(value_error)?;
    let (hs, js) = (h.shape().to_vec(), j.shape().to_vec());
    let (n, nv) = (hs[0], hs[1]);
    if hs[2] != nv {
        return Err(value_error(format!("H has shape {hs:?}: expected [N, nv, nv]")));
    }
    if js[0] != n || js[2] != 3 || js[3] != nv {
        return Err(value_error(format!(
            "J has shape {js:?}: expected [N, F, 3, nv] = [{n}, F, 3, {nv}] for H of shape {hs:?}"
        )));
    }
    let feet = js[1];
    let (h, j) = (h.as_slice().map_err(value_error)?, j.as_slice().map_err(value_error)?);
    // Fails early on a bad n_base, before any thread starts.
    imf::ImfWorkspace::with_base(nv, n_base).map_err(value_error)?;
    let per_state = py.detach(|| {
        (0..n)
            .into_par_iter()
            .map_init(
                || imf::ImfWorkspace::with_base(nv, n_base).expect("checked above"),
                |ws, i| {
                    let mut out = vec![imf::FootImf::default(); feet];
                    ws.factor(&h[i * nv * nv..(i + 1) * nv * nv])
                        .and_then(|()| ws.feet(&j[i * feet * 3 * nv..(i + 1) * feet * 3 * nv], &mut out))
                        .map(|()| out)
                        .map_err(|e| format!("state {i}: {e}"))
                },
            )
            .collect::<Result<Vec<_>, String>>()
    });
    let per_state = per_state.map_err(value_error)?;
    let xi = Array2::from_shape_fn((n, feet), |(i, f)| per_state[i][f].xi);
    let reward = xi.mapv(|x| imf::imf_reward(x, epsilon));
    let (xi, reward) = (xi.into_pyarray(py), reward.into_pyarray(py));
    if !return_lambda {
        return Ok((xi, reward).into_pyobject(py)?.into_any());
    }
    let lam = |locked: bool| {
        Array4::from_shape_fn((n, feet, 3, 3), |(i, f, r, c)| {
            let m = if locked { per_state[i][f].lambda_locked() } else { per_state[i][f].lambda() };
            m[(r, c)]
        })
        .into_pyarray(py)
    };
    Ok((xi, reward, lam(false), lam(true)).into_pyobject(py)?.into_any())
}

/// The IMF of a robot's feet in configurations `qpos [N, nq]` (MJCF or URDF; feet: frames
/// named *foot or *toe unless given; `armature` replaces every joint's armature, kg m²).
/// Returns `(feet, xi [N, F], reward [N, F])`.
#[pyfunction]
#[pyo3(signature = (model, qpos, feet = None, armature = None, epsilon = imf::DEFAULT_EPSILON))]
fn imf_of_model<'py>(
    py: Python<'py>,
    model: PathBuf,
    qpos: PyReadonlyArray2<'py, f64>,
    feet: Option<Vec<String>>,
    armature: Option<f64>,
    epsilon: f64,
) -> PyResult<FeetImf<'py>> {
    imf::check_epsilon(epsilon).map_err(value_error)?;
    let robot =
        sim::Robot::load(&model, &sim::RobotOptions { feet, passive: Vec::new() }).map_err(value_error)?;
    let (n, nq) = (qpos.shape()[0], qpos.shape()[1]);
    if nq != robot.nq() {
        return Err(value_error(format!(
            "qpos has {nq} columns; {} has nq = {}",
            model.display(),
            robot.nq()
        )));
    }
    let q = qpos.as_slice().map_err(value_error)?;
    let nf = robot.feet.len();
    let rows = py.detach(|| {
        let mut d = sim::Dynamics::new(&robot);
        let mut out = Vec::new();
        (0..n)
            .map(|i| {
                d.set_qpos(&q[i * nq..(i + 1) * nq]).map_err(|e| format!("qpos[{i}]: {e}"))?;
                d.feet_imf(armature, &mut out).map_err(|e| format!("qpos[{i}]: {e}"))?;
                Ok(out.iter().map(|f| f.xi).collect::<Vec<f64>>())
            })
            .collect::<Result<Vec<_>, String>>()
    });
    let rows = rows.map_err(value_error)?;
    let xi = Array2::from_shape_fn((n, nf), |(i, f)| rows[i][f]);
    let reward = xi.mapv(|x| imf::imf_reward(x, epsilon));
    Ok((robot.feet.iter().map(|f| f.name.clone()).collect(), xi.into_pyarray(py), reward.into_pyarray(py)))
}

/// A path of a config, where it is relative and not found from the working directory: taken
/// from the folder above the config's (the repository's layout: `configs/` beside `models/`).
fn resolve(path: &Path, config: &Path) -> PathBuf {
    if path.is_absolute() || path.exists() {
        return path.to_path_buf();
    }
    let root = config.parent().and_then(Path::parent).unwrap_or(Path::new("."));
    let candidate = root.join(path);
    if candidate.exists() { candidate } else { path.to_path_buf() }
}

fn experiment_config(config: &Path) -> PyResult<experiment::config::ExperimentConfig> {
    let mut cfg = experiment::config::ExperimentConfig::from_file(config).map_err(value_error)?;
    cfg.task.robot.model = resolve(&cfg.task.robot.model, config);
    cfg.amp.motions = cfg.amp.motions.iter().map(|m| resolve(m, config)).collect();
    Ok(cfg)
}

/// The husky locomotion environment of a config (`task::LocomotionEnv`), vectorised, with the
/// same-step autoreset of IsaacLab and rsl_rl: after a step, the observation of a world whose
/// episode ended is its reset observation, and `final_obs` holds the one it ended in.
#[pyclass(module = "imfloco._imfloco", unsendable)]
struct Env {
    /// The environment as the learner sees it (`experiment::env::TaskEnv`, the adapter
    /// imfloco's own trainer steps): the step's rewards, ends and episode sums are read from
    /// it, as they are in training.
    env: experiment::env::TaskEnv,
    /// No step or reset since the worlds were drawn: the first `reset` keeps them.
    fresh: bool,
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (config, num_envs = None, seed = None))]
    fn new(config: PathBuf, num_envs: Option<usize>, seed: Option<u64>) -> PyResult<Self> {
        // The one override path (`experiment::run::Overrides`), as `train()` and the CLI.
        let over = experiment::run::Overrides { seed, worlds: num_envs, ..Default::default() };
        let task = over.apply(experiment_config(&config)?).map_err(|e| value_error(format!("{e:#}")))?.task;
        let mut env = task::LocomotionEnv::new(task).map_err(value_error)?;
        env.record_final_observations(true);
        Ok(Self { env: experiment::env::TaskEnv(env), fresh: true })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.env.num_envs()
    }

    #[getter]
    fn num_obs(&self) -> usize {
        self.env.num_obs()
    }

    #[getter]
    fn num_actions(&self) -> usize {
        self.env.num_actions()
    }

    /// Control period, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.env.cfg.sim.control_dt()
    }

    /// Actions are clipped to ± this.
    #[getter]
    fn action_clip(&self) -> f64 {
        self.env.cfg.observations.clip_actions
    }

    #[getter]
    fn reward_terms(&self) -> Vec<String> {
        self.env.reward_names().iter().map(|s| s.to_string()).collect()
    }

    /// Control steps per second of `steps` steps with zero actions, stepped natively without
    /// any Python in between: the reference `scripts/bench_python.py` compares `step` with,
    /// in alternating rounds on the same worlds (`imfloco bench env`'s workload).
    fn native_rate(&mut self, py: Python<'_>, steps: usize) -> f64 {
        let env = &mut self.env;
        py.detach(|| {
            let zeros = vec![0.0f32; env.num_envs() * env.num_actions()];
            let start = std::time::Instant::now();
            for _ in 0..steps {
                env.step(&zeros);
            }
            (env.num_envs() * steps) as f64 / start.elapsed().as_secs_f64()
        })
    }

    /// Resets every world; returns the observations `[N, num_obs]`. The first reset after
    /// construction keeps the initial states the constructor drew (no second draw).
    fn reset<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        if !std::mem::take(&mut self.fresh) {
            self.env.reset_all();
        }
        self.observations(py)
    }

    /// Control steps after which an episode times out (`env.episode_length_s` / dt).
    #[getter]
    fn max_episode_length(&self) -> usize {
        self.env.max_episode_length()
    }

    /// Each world's control steps into its episode `[N]`.
    #[getter]
    fn episode_length_buf<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        Array1::from_iter(self.env.tasks.iter().map(|t| t.episode_steps as u64)).into_pyarray(py)
    }

    /// Sets each world's progress into its episode, in control steps `[N]`, each below
    /// `max_episode_length` (rsl_rl's `init_at_random_ep_len`).
    fn set_episode_length_buf(&mut self, steps: Vec<usize>) -> PyResult<()> {
        self.env.set_episode_steps(&steps).map_err(value_error)
    }

    /// Sets each world's command `[N, 3]` (v_x, v_y in m/s, yaw rate in rad/s, float64), held
    /// until `commands.resampling_time` or the world's next reset; the observations carry it
    /// at once.
    fn set_commands(&mut self, commands: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        let n = self.env.num_envs();
        if commands.shape() != [n, 3] {
            return Err(value_error(format!(
                "commands have shape {:?}: expected [{n}, 3]",
                commands.shape()
            )));
        }
        let c = commands.as_array();
        let rows: Vec<[f64; 3]> = (0..n).map(|i| [c[[i, 0]], c[[i, 1]], c[[i, 2]]]).collect();
        self.env.set_world_commands(&rows).map_err(value_error)
    }

    fn observations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        let (n, d) = (self.env.num_envs(), self.env.num_obs());
        Array2::from_shape_vec((n, d), self.env.observations().to_vec()).expect("n × d").into_pyarray(py)
    }

    /// The critic's own observations `[N, num_critic_obs]` where the config gives it one
    /// (`observations.critic`: rsl_rl's `critic` observation group, noise-free), else `None`.
    fn critic_observations<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f32>>> {
        let (n, d) = (self.env.num_envs(), self.env.0.num_critic_obs());
        let rows = self.env.critic_observations()?.to_vec();
        Some(Array2::from_shape_vec((n, d), rows).expect("n × d").into_pyarray(py))
    }

    /// One control step of every world with `actions [N, num_actions]` (float32). Returns
    /// `(obs, reward, terminated, truncated, info)`; `info` holds `final_obs [N, num_obs]`
    /// (valid where an episode ended), `episode_length` and `episode_<term>` sums (valid there
    /// too), `xi [N, F]` (NaN where not computed), `contact [N, F]`, `power_abs`,
    /// `power_positive`, `power_signed` [N] (W, the step's mean), `speed [N]` (m/s),
    /// `command [N, 3]` (the one the step was rewarded against), `base_lin_vel` and
    /// `base_ang_vel` `[N, 3]` (the base frame, the step's end, noise-free) and `blew_up [N]`.
    /// Time-outs are `truncated`, not `terminated`: a learner bootstraps them, as rsl_rl 5.x
    /// and imfloco's own PPO do, by adding γ·V of the step's start state to the reward.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<StepResult<'py>> {
        let (n, na) = (self.env.num_envs(), self.env.num_actions());
        if actions.shape() != [n, na] {
            return Err(value_error(format!(
                "actions have shape {:?}: expected [{n}, {na}]",
                actions.shape()
            )));
        }
        let a = actions.as_slice().map_err(value_error)?.to_vec();
        if let Some(i) = a.iter().position(|v| !v.is_finite()) {
            return Err(value_error(format!("actions[{}, {}] is not finite", i / na, i % na)));
        }
        self.fresh = false;
        let env = &mut self.env;
        let (rewards, terminated, truncated) = py.detach(|| {
            let step = VecEnv::step(env, &a);
            let ended = step.dones.iter().zip(step.timeouts);
            (
                Array1::from(step.rewards.to_vec()),
                Array1::from_iter(ended.map(|(done, timeout)| *done && !timeout)),
                Array1::from(step.timeouts.to_vec()),
            )
        });
        let extras: Vec<WorldExtras<'_>> = (0..n).map(|i| self.env.world_extras(i)).collect();
        let tasks = &self.env.tasks;
        let d = self.env.num_obs();
        let info = PyDict::new(py);
        let done: Vec<bool> = extras.iter().map(|x| x.finished.is_some()).collect();
        let mut final_obs = Array2::from_elem((n, d), f32::NAN);
        for (i, t) in tasks.iter().enumerate().filter(|(i, _)| done[*i]) {
            final_obs.row_mut(i).as_slice_mut().expect("a standard layout").copy_from_slice(&t.final_obs);
        }
        info.set_item("final_obs", final_obs.into_pyarray(py))?;
        info.set_item("_final_obs", Array1::from(done.clone()).into_pyarray(py))?;
        let length = Array1::from_iter(extras.iter().map(|x| x.finished.map_or(0, |f| f.1 as u64)));
        info.set_item("episode_length", length.into_pyarray(py))?;
        for (k, name) in self.env.reward_names().iter().enumerate() {
            let sums = Array1::from_iter(extras.iter().map(|x| x.finished.map_or(f64::NAN, |f| f.0[k])));
            info.set_item(format!("episode_{name}"), sums.into_pyarray(py))?;
        }
        let nf = extras.first().map_or(0, |x| x.xi.len());
        info.set_item("xi", Array2::from_shape_fn((n, nf), |(i, f)| extras[i].xi[f]).into_pyarray(py))?;
        info.set_item(
            "contact",
            Array2::from_shape_fn((n, nf), |(i, f)| tasks[i].metrics.contact[f]).into_pyarray(py),
        )?;
        let per_world = |f: &dyn Fn(&task::env::WorldTask) -> f64| {
            Array1::from_iter(tasks.iter().map(f)).into_pyarray(py)
        };
        info.set_item("power_abs", per_world(&|t| t.metrics.power.abs))?;
        info.set_item("power_positive", per_world(&|t| t.metrics.power.positive))?;
        info.set_item("power_signed", per_world(&|t| t.metrics.power.signed))?;
        info.set_item("speed", per_world(&|t| t.metrics.speed_xy))?;
        let per_world3 = |f: &dyn Fn(&task::env::WorldTask) -> [f64; 3]| {
            Array2::from_shape_fn((n, 3), |(i, k)| f(&tasks[i])[k]).into_pyarray(py)
        };
        info.set_item("command", per_world3(&|t| t.metrics.command))?;
        info.set_item("base_lin_vel", per_world3(&|t| t.metrics.base_lin_vel))?;
        info.set_item("base_ang_vel", per_world3(&|t| t.metrics.base_ang_vel))?;
        info.set_item("blew_up", Array1::from_iter(tasks.iter().map(|t| t.blew_up)).into_pyarray(py))?;
        Ok((
            self.observations(py),
            rewards.into_pyarray(py),
            terminated.into_pyarray(py),
            truncated.into_pyarray(py),
            info,
        ))
    }
}

/// Trains the config into `out` (`experiment::run::train`: progress, log.jsonl, atomic
/// checkpoints; `resume` continues from the newest). Returns the final checkpoint's path.
#[pyfunction]
#[pyo3(signature = (config, out, steps = None, iterations = None, seed = None, num_envs = None, resume = false, progress = true))]
#[allow(clippy::too_many_arguments)]
fn train(
    py: Python<'_>,
    config: PathBuf,
    out: PathBuf,
    steps: Option<u64>,
    iterations: Option<usize>,
    seed: Option<u64>,
    num_envs: Option<usize>,
    resume: bool,
    progress: bool,
) -> PyResult<PathBuf> {
    let over = experiment::run::Overrides { seed, worlds: num_envs, iterations, steps };
    let cfg = over.apply(experiment_config(&config)?).map_err(|e| value_error(format!("{e:#}")))?;
    let how = if resume {
        experiment::run::Resume::Yes { allow_config_change: false, from_last_good: false }
    } else {
        experiment::run::Resume::No
    };
    py.detach(|| experiment::run::train(cfg, &out, how, progress)).map_err(runtime_error)
}

/// The paper's evaluation protocol on a checkpoint or `policy.safetensors`
/// (`experiment::evaluation`): returns the record as JSON text, and with `out` writes
/// `eval.json`, `eval.md` and the plots there.
#[pyfunction]
#[pyo3(signature = (checkpoint, worlds = None, speeds = None, seed = None, out = None))]
fn evaluate(
    py: Python<'_>,
    checkpoint: PathBuf,
    worlds: Option<usize>,
    speeds: Option<Vec<f64>>,
    seed: Option<u64>,
    out: Option<PathBuf>,
) -> PyResult<String> {
    if worlds == Some(0) {
        return Err(value_error("worlds must be >= 1"));
    }
    if let Some(Err(why)) = speeds.as_deref().map(experiment::protocol::check_speeds) {
        return Err(value_error(format!("speeds: {why}")));
    }
    // Unset: the policy's config's protocol (`[eval]`, the paper's by default), as the
    // command line's.
    let protocol = |d: &experiment::protocol::EvalConfig| experiment::protocol::EvalConfig {
        worlds: worlds.unwrap_or(d.worlds),
        speeds: speeds.clone().unwrap_or(d.speeds.clone()),
        seed: seed.unwrap_or(d.seed),
        ..d.clone()
    };
    let record = py
        .detach(|| match &out {
            Some(dir) => experiment::evaluation::eval_checkpoint_with(&checkpoint, None, protocol, dir),
            None => experiment::evaluation::evaluate_policy_with(&checkpoint, None, protocol),
        })
        .map_err(runtime_error)?;
    experiment::evaluation::record_json(&record).map_err(runtime_error)
}

/// The actor of a checkpoint with its observation normaliser as ONNX (or, for a
/// `.safetensors` path, weights only).
#[pyfunction]
fn export_onnx(checkpoint: PathBuf, out: PathBuf) -> PyResult<()> {
    experiment::evaluation::export(&checkpoint, &out).map(|_| ()).map_err(runtime_error)
}

/// The effective configuration of a config file (every default filled in, paths resolved
/// against the file), as TOML: `imfloco train --print-config`.
#[pyfunction]
#[pyo3(signature = (config, num_envs = None, seed = None))]
fn effective_config(config: PathBuf, num_envs: Option<usize>, seed: Option<u64>) -> PyResult<String> {
    let over = experiment::run::Overrides { seed, worlds: num_envs, ..Default::default() };
    Ok(over.apply(experiment_config(&config)?).map_err(|e| value_error(format!("{e:#}")))?.to_toml())
}

/// Writes a weights-only policy file (`imfloco eval` and `export` read it) from another
/// learner's actor, given as arrays named as imfloco's (`actor.<2k>.weight` [out, in],
/// `actor.<2k>.bias`, `log_std`, `obs_normalizer.mean` / `var` / `count`), trained on
/// `config`'s environment; `obs_clip` replaces `ppo.obs_clip` (a learner that does not clip
/// its normalised observations: a large value). Shapes are checked against the config's
/// `ppo.actor_hidden`.
#[pyfunction]
#[pyo3(signature = (config, tensors, out, obs_clip = None, iteration = None, env_steps = None))]
fn write_policy(
    config: PathBuf,
    tensors: std::collections::HashMap<String, numpy::PyReadonlyArrayDyn<'_, f64>>,
    out: PathBuf,
    obs_clip: Option<f64>,
    iteration: Option<u64>,
    env_steps: Option<u64>,
) -> PyResult<()> {
    let mut cfg = experiment_config(&config)?;
    if let Some(clip) = obs_clip {
        cfg.ppo.obs_clip = clip;
    }
    cfg.validate().map_err(value_error)?;
    let named: Vec<learn::nn::Tensor> = tensors
        .iter()
        .map(|(name, a)| {
            let (shape, data) = (a.shape().to_vec(), a.as_array().iter().copied().collect::<Vec<f64>>());
            if name.starts_with("obs_normalizer.") {
                learn::nn::Tensor::f64(name.clone(), shape, &data)
            } else {
                learn::nn::Tensor::f32(
                    name.clone(),
                    shape,
                    &data.iter().map(|v| *v as f32).collect::<Vec<_>>(),
                )
            }
        })
        .collect();
    let policy = learn::runner::policy_from_tensors(&cfg.ppo, &named).map_err(value_error)?;
    let counters = [("iteration", iteration), ("env_steps", env_steps)]
        .into_iter()
        .filter_map(|(k, v)| Some((k.to_string(), v?.to_string())))
        .collect();
    learn::runner::write_policy(&policy, &cfg.to_toml(), counters, &out).map_err(runtime_error)
}

/// The deterministic actions (the Gaussian's mean) of a checkpoint or policy file for raw
/// observations `[N, num_obs]` (float32): what the deployed policy does.
#[pyfunction]
fn policy_actions<'py>(
    py: Python<'py>,
    policy: PathBuf,
    obs: PyReadonlyArray2<'py, f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let (mut p, _) = learn::runner::load_policy(&policy).map_err(value_error)?;
    let (n, d) = (obs.shape()[0], obs.shape()[1]);
    if d != p.obs_normalizer.dim() {
        return Err(value_error(format!(
            "{}: observations have {d} columns; the policy takes {}",
            policy.display(),
            p.obs_normalizer.dim()
        )));
    }
    let x = obs.as_array().iter().copied().collect::<Vec<f32>>();
    let a = p.act_inference(&x, n);
    Ok(Array2::from_shape_vec((n, p.num_actions()), a).expect("n × actions").into_pyarray(py))
}

/// Welch's t of `other` against `reference`, independent runs (`experiment::stats::welch_change`,
/// the report's one-factor comparisons): `(mean_percent, t_ci95, p_value, dof)`, the change and
/// its 95 % interval in percent of the reference's mean; the interval `None` and p and the
/// degrees of freedom NaN below two runs a side or without spread.
#[pyfunction]
fn welch_change(reference: Vec<f64>, other: Vec<f64>) -> (f64, Option<(f64, f64)>, f64, f64) {
    let w = experiment::stats::welch_change(&reference, &other);
    (w.mean_percent, w.t_ci95, w.p_value, w.dof)
}

/// Holm's step-down adjustment of a family's p-values (`experiment::stats::holm`), in the
/// input's order; a NaN stays NaN and does not count.
#[pyfunction]
fn holm(p: Vec<f64>) -> Vec<f64> {
    experiment::stats::holm(&p)
}

#[pymodule]
fn _imfloco(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(imf_from_matrices, m)?)?;
    m.add_function(wrap_pyfunction!(imf_of_model, m)?)?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(export_onnx, m)?)?;
    m.add_function(wrap_pyfunction!(effective_config, m)?)?;
    m.add_function(wrap_pyfunction!(write_policy, m)?)?;
    m.add_function(wrap_pyfunction!(policy_actions, m)?)?;
    m.add_function(wrap_pyfunction!(welch_change, m)?)?;
    m.add_function(wrap_pyfunction!(holm, m)?)?;
    m.add_class::<Env>()?;
    m.add("DEFAULT_EPSILON", imf::DEFAULT_EPSILON)?;
    Ok(())
}
