//! `imfloco bench`: timings reported as ratios measured in one run (the machines are shared
//! and noisy; compare nothing across runs).

use anyhow::{Context, Result};
use learn::blas::Precision;
use sim::{Dynamics, Robot, RobotOptions};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Median over `samples` of the mean µs per call of `f`, each sample `iters` calls.
fn time_us(samples: usize, iters: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..iters / 10 + 1 {
        f();
    }
    let mut t: Vec<f64> = (0..samples)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..iters {
                f();
            }
            start.elapsed().as_secs_f64() * 1e6 / iters as f64
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[samples / 2]
}

/// µs per 4-foot IMF at a fresh state, against one `mj_step` of the same model.
pub fn imf(scene: &Path, iters: usize) -> Result<()> {
    let robot = Robot::load(scene, &RobotOptions::default())?;
    let stand =
        robot.keyframe("stand").with_context(|| format!("{}: no `stand` keyframe", scene.display()))?;
    let mut dynamics = Dynamics::new(&robot);
    let mut feet = Vec::with_capacity(robot.feet.len());
    dynamics.set_qpos(&stand)?;
    // Validate once with a clear error; inside the timed loops the same call cannot fail.
    dynamics.feet_imf(None, &mut feet)?;
    let samples = 7;
    // The IMF of all feet, once the position stage has run (as after mj_forward).
    let imf_only = time_us(samples, iters, || {
        dynamics.feet_imf(None, &mut feet).expect("the stand pose is valid");
    });
    // Its parts: MuJoCo's dense H, the foot Jacobians, H's factorisation (fullM included).
    let full_m = time_us(samples, iters, || {
        dynamics.mass_matrix();
    });
    let points: Vec<_> = robot.feet.iter().map(|f| f.point).collect();
    let jacobians = time_us(samples, iters, || {
        for &p in &points {
            dynamics.point_jacobian(p);
        }
    });
    let factor = time_us(samples, iters, || dynamics.factor(None).expect("the stand pose is valid"));
    // The same plus the position stage a fresh qpos needs (kinematics, COM, M).
    let imf_fresh = time_us(samples, iters, || {
        dynamics.position_stage();
        dynamics.feet_imf(None, &mut feet).expect("the stand pose is valid");
    });
    // One physics step of the same model, standing on the ground with servos holding the pose.
    let mut data = robot.model.make_data();
    data.qpos_mut().copy_from_slice(&stand);
    let targets: Vec<f64> = robot.joints.iter().filter(|j| j.actuated).map(|j| stand[j.qpos_adr]).collect();
    data.ctrl_mut().copy_from_slice(&targets);
    for _ in 0..400 {
        data.step();
    }
    let step = time_us(samples, iters, || data.step());
    let n = robot.feet.len();
    println!(
        "bench imf: {} ({} feet, nv = {}), median of {samples} samples x {iters} calls, one thread",
        scene.display(),
        n,
        robot.nv()
    );
    println!(
        "  IMF of {n} feet (H, Jacobians, ξ), position stage done   {imf_only:8.3} µs   {:6.1} % of a step",
        100.0 * imf_only / step
    );
    println!(
        "  IMF of {n} feet including the position stage           {imf_fresh:8.3} µs   {:6.1} % of a step",
        100.0 * imf_fresh / step
    );
    println!("  per foot, including the position stage                 {:8.3} µs", imf_fresh / n as f64);
    println!("    of which: mj_fullM (dense H)                           {full_m:8.3} µs");
    println!("              {n} foot Jacobians (mj_jac)                    {jacobians:8.3} µs");
    println!("              H's Cholesky factor (mj_fullM included)      {factor:8.3} µs");
    println!("  one physics step (mj_step, standing, {} contacts)       {step:8.3} µs", data.ffi().ncon);
    Ok(())
}

/// Control steps per second of `n` worlds: the full environment (with and without the IMF
/// term) against a raw `mj_step` loop over the same model and substeps. The three run in
/// alternation for `rounds` rounds of `steps` steps; medians are reported.
pub fn env(config: Option<&Path>, sizes: &[usize], steps: usize) -> Result<()> {
    let base = match config {
        Some(p) => task::TaskConfig::from_file(p).map_err(anyhow::Error::msg)?,
        None => task::TaskConfig::default(),
    };
    let rounds = 5;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "bench env: {} worlds' control steps per second, median of {rounds} alternating rounds of {steps} steps, {cores} cores, decimation {}",
        base.robot.model.display(),
        base.sim.decimation
    );
    println!(
        "{:>6} {:>7} {:>13} {:>13} {:>13} {:>8} {:>8} {:>9}",
        "worlds", "threads", "raw mj_step", "env, no IMF", "env + IMF", "no IMF", "+ IMF", "IMF cost"
    );
    let mut one_thread = std::collections::HashMap::new();
    for &n in sizes {
        for threads in [1, cores].into_iter().collect::<std::collections::BTreeSet<_>>() {
            let mut cfg = base.clone();
            cfg.env.num_worlds = n;
            cfg.sim.threads = threads;
            let mut without = cfg.clone();
            without.rewards.weights.insert("imf".into(), 0.0);
            let mut with = cfg.clone();
            let w = with.rewards.weights.get("imf").copied().unwrap_or(0.0);
            let w = if w == 0.0 { task::config::IMF_WEIGHT_HAND_CRAFTED_FLAT } else { w };
            with.rewards.weights.insert("imf".into(), w);
            let mut raw = RawWorlds::new(&without)?;
            let mut plain = EnvRun::new(without)?;
            let mut imf = EnvRun::new(with)?;
            let (mut r, mut p, mut i) = (Vec::new(), Vec::new(), Vec::new());
            for _ in 0..rounds {
                r.push(raw.rate(steps));
                p.push(plain.rate(steps));
                i.push(imf.rate(steps));
            }
            let (r, p, i) = (median(r), median(p), median(i));
            if threads == 1 {
                one_thread.insert(n, p);
            }
            let scaling =
                one_thread.get(&n).filter(|_| threads > 1).map(|s| format!("   {:.2}x over 1 thread", p / s));
            println!(
                "{n:>6} {threads:>7} {r:>11.0}/s {p:>11.0}/s {i:>11.0}/s {:>7.2}x {:>7.2}x {:>8.1}%{}",
                p / r,
                i / r,
                100.0 * (p / i - 1.0),
                scaling.unwrap_or_default()
            );
        }
    }
    println!(
        "ratios: to the raw loop in the same run; IMF cost: extra time of an env step with the IMF term"
    );
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

struct EnvRun {
    env: task::LocomotionEnv,
    actions: Vec<f32>,
}

impl EnvRun {
    fn new(cfg: task::TaskConfig) -> Result<Self> {
        let mut env = task::LocomotionEnv::new(cfg).map_err(anyhow::Error::msg)?;
        let actions = vec![0.0f32; env.num_envs() * env.num_actions()];
        for _ in 0..10 {
            env.step(&actions);
        }
        Ok(Self { env, actions })
    }

    fn rate(&mut self, steps: usize) -> f64 {
        let start = Instant::now();
        for _ in 0..steps {
            self.env.step(&self.actions);
        }
        (self.env.num_envs() * steps) as f64 / start.elapsed().as_secs_f64()
    }
}

/// The same worlds stepped by `mj_step` alone, holding the default pose.
struct RawWorlds {
    worlds: sim::Worlds,
    targets: Vec<f64>,
    decimation: usize,
}

impl RawWorlds {
    fn new(cfg: &task::TaskConfig) -> Result<Self> {
        let env = task::LocomotionEnv::new(cfg.clone()).map_err(anyhow::Error::msg)?;
        let worlds = env.worlds;
        let robot = &worlds.robot;
        let stand = robot.keyframe(&cfg.robot.default_pose).context("no default pose")?;
        let targets = robot.actuators.iter().map(|&j| stand[robot.joints[j].qpos_adr]).collect();
        let mut raw = Self { worlds, targets, decimation: cfg.sim.decimation };
        raw.rate(10);
        Ok(raw)
    }

    /// Lockstep like the environment: every control step, each world takes `decimation`
    /// physics steps.
    fn rate(&mut self, steps: usize) -> f64 {
        let (targets, decimation) = (&self.targets, self.decimation);
        let mut unit = vec![(); self.worlds.len()];
        let start = Instant::now();
        for _ in 0..steps {
            self.worlds.par_for_each(&mut unit, |_, w, _| {
                let d = w.dynamics.data_mut();
                d.ctrl_mut().copy_from_slice(targets);
                for _ in 0..decimation {
                    d.step();
                }
            });
        }
        (self.worlds.len() * steps) as f64 / start.elapsed().as_secs_f64()
    }
}

/// The learner's rates (samples/s) at the paper's sizes: the actor's update step at
/// minibatch 4096, the discriminator's step with gradient penalty on 4096 + 4096 pairs, and the
/// actor's rollout forward pass at `worlds` rows.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
struct LearnRates {
    actor_step: f64,
    disc_step: f64,
    inference: f64,
}

/// What the PyTorch peer printed (`scripts/bench_torch.py`).
#[derive(Debug, serde::Deserialize)]
struct PeerRates {
    peer: String,
    threads: usize,
    cpu_capability: String,
    blas: String,
    actor_step: f64,
    disc_step: f64,
    inference: f64,
}

const SAMPLES: usize = 5;
/// Rounds of (imfloco, peer) with a peer.
const ROUNDS: usize = 3;
const BATCH: usize = 4096;

fn learn_rates(worlds: usize, precision: Precision) -> LearnRates {
    use learn::nn::{Activation, Adam, Mlp};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut actor =
        Mlp::<f32>::new(&[56, 512, 256, 128, 12], Activation::Elu, Activation::Identity, &mut rng);
    actor.precision = precision;
    let x: Vec<f32> = (0..BATCH * 56).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let mut adam = Adam::new(1e-5);
    // The peer's loss: mean squared output (target 0), so ∂L/∂y = 2y / (B · 12).
    let scale = 2.0 / (BATCH * 12) as f32;
    let mut dy = vec![0.0f32; BATCH * 12];
    let actor_step = time_us(SAMPLES, 20, || {
        let y = actor.forward(&x, BATCH);
        dy.iter_mut().zip(y).for_each(|(d, y)| *d = scale * y);
        actor.zero_grad();
        actor.backward_params(&dy);
        adam.step(actor.params_and_grads());
    });
    let xi: Vec<f32> = (0..worlds * 56).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let inference = time_us(SAMPLES, 200, || {
        actor.forward(&xi, worlds);
    });
    let amp = learn::amp::AmpConfig { precision, ..Default::default() };
    let mut disc = learn::amp::Discriminator::new(amp, 51, &mut rng);
    let expert: Vec<f32> = (0..BATCH * 102).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let policy: Vec<f32> = (0..BATCH * 102).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let disc_step = time_us(SAMPLES, 10, || {
        disc.update(&expert, &policy);
    });
    LearnRates {
        actor_step: BATCH as f64 / (actor_step * 1e-6),
        disc_step: 2.0 * BATCH as f64 / (disc_step * 1e-6),
        inference: worlds as f64 / (inference * 1e-6),
    }
}

/// Runs `scripts/bench_torch.py` under `python` with the same thread count and batch sizes.
fn peer_rates(python: &Path, threads: usize, worlds: usize, precision: Precision) -> Result<PeerRates> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/bench_torch.py");
    let out = std::process::Command::new(python)
        .arg(&script)
        .args(["--threads", &threads.to_string(), "--samples", &SAMPLES.to_string()])
        .args(["--batch", &BATCH.to_string(), "--inference-batch", &worlds.to_string()])
        .args(if precision == Precision::Bf16 { &["--bf16"][..] } else { &[] })
        .output()
        .with_context(|| format!("--peer {}: cannot run it", python.display()))?;
    if !out.status.success() {
        anyhow::bail!(
            "--peer {}: {} exited with {}: {}",
            python.display(),
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().rev().find(|l| l.starts_with('{')).unwrap_or_default();
    serde_json::from_str(line).with_context(|| {
        format!("--peer {}: unreadable output of {}: {text}", python.display(), script.display())
    })
}

/// The CPU's model name, from /proc/cpuinfo.
fn rate_line(what: &str, ours: f64, peer: Option<f64>) {
    match peer {
        Some(p) => println!("  {what}: imfloco {ours:9.0}  PyTorch {p:9.0}  samples/s  = {:.2}x", ours / p),
        None => println!("  {what}: imfloco {ours:9.0} samples/s"),
    }
}

/// The median over rounds of each rate.
fn median_rates(rounds: &[LearnRates]) -> LearnRates {
    LearnRates {
        actor_step: median(rounds.iter().map(|r| r.actor_step).collect()),
        disc_step: median(rounds.iter().map(|r| r.disc_step).collect()),
        inference: median(rounds.iter().map(|r| r.inference).collect()),
    }
}

/// `bench learn --rates-only`: the learner's rates as one JSON line, for [`learn_backends`].
pub fn learn_rates_json(worlds: usize, precision: Precision) -> Result<()> {
    learn::blas::check().map_err(anyhow::Error::msg)?;
    println!("{}", serde_json::to_string(&learn_rates(worlds, precision))?);
    Ok(())
}

/// `bench learn --backends`: the learner's rates on oneMKL and on the `gemm` crate, rounds
/// alternating, each in a child process of this binary under `IMFLOCO_GEMM` (a process picks
/// its backend once), as ratios gemm / oneMKL: the measurement behind `IMFLOCO_GEMM=auto`'s
/// choice by CPU vendor (`learn::blas::choose`).
pub fn learn_backends(worlds: usize) -> Result<()> {
    anyhow::ensure!(
        learn::blas::mkl_available(),
        "--backends: oneMKL did not load here (scripts/setup_mkl.sh)"
    );
    let exe = std::env::current_exe().context("--backends: this binary's path")?;
    let child = |backend: &str| -> Result<LearnRates> {
        let out = std::process::Command::new(&exe)
            .args(["bench", "learn", "--rates-only", "--worlds", &worlds.to_string()])
            .env("IMFLOCO_GEMM", backend)
            .output()
            .context("--backends: cannot run this binary again")?;
        let text = String::from_utf8_lossy(&out.stdout);
        anyhow::ensure!(
            out.status.success(),
            "--backends: IMFLOCO_GEMM={backend} exited with {}: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
        let line = text.lines().rev().find(|l| l.starts_with('{')).unwrap_or_default();
        serde_json::from_str(line).with_context(|| format!("--backends: unreadable rates: {text}"))
    };
    let (mut mkl, mut crate_) = (Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        mkl.push(child("mkl")?);
        crate_.push(child("gemm")?);
    }
    let (m, g) = (median_rates(&mkl), median_rates(&crate_));
    println!(
        "bench learn --backends: {}, {} threads, median of {SAMPLES} samples × {ROUNDS} rounds alternating, f32",
        experiment::cpu_name(),
        rayon::current_num_threads()
    );
    let line = |what: &str, m: f64, g: f64| {
        println!("  {what}: oneMKL {m:9.0}  gemm crate {g:9.0}  samples/s  = {:.2}x", g / m);
    };
    line("actor update step, minibatch 4096", m.actor_step, g.actor_step);
    line("discriminator step, 4096 + 4096", m.disc_step, g.disc_step);
    line(&format!("actor inference, batch {worlds}"), m.inference, g.inference);
    println!("  IMFLOCO_GEMM unset here: {}", learn::blas::describe());
    Ok(())
}

/// Samples per second of the learner at the paper's sizes against a PyTorch peer run right
/// after it on the same machine (`peer`: a Python with torch), and one training iteration of
/// `config` split into simulation, inference and update.
pub fn learn(configs: &[PathBuf], worlds: usize, peer: Option<&Path>, precision: Precision) -> Result<()> {
    learn::blas::precision_available(precision).map_err(anyhow::Error::msg)?;
    let threads = rayon::current_num_threads();
    // Rounds alternate imfloco and the peer so that both see the same machine (these machines
    // drift by tens of percent over minutes); each side's figure is its median over rounds.
    let rounds = if peer.is_some() { ROUNDS } else { 1 };
    let mut ours = Vec::new();
    let mut theirs = Vec::new();
    for _ in 0..rounds {
        ours.push(learn_rates(worlds, precision));
        if let Some(p) = peer {
            theirs.push(peer_rates(p, threads, worlds, precision)?);
        }
    }
    let ours = median_rates(&ours);
    let theirs = (!theirs.is_empty()).then(|| PeerRates {
        actor_step: median(theirs.iter().map(|r| r.actor_step).collect()),
        disc_step: median(theirs.iter().map(|r| r.disc_step).collect()),
        inference: median(theirs.iter().map(|r| r.inference).collect()),
        ..theirs.swap_remove(0)
    });
    println!(
        "bench learn: {}, {threads} threads, median of {SAMPLES} samples × {rounds} round(s), products in {}",
        experiment::cpu_name(),
        if precision == Precision::Bf16 { "bf16 (f32 accumulation)" } else { "f32" }
    );
    println!("  imfloco GEMM: {}", learn::blas::describe());
    match &theirs {
        Some(p) => println!(
            "  peer: {}, {} threads, CPU capability {}, BLAS {} (scripts/bench_torch.py, rounds alternating with imfloco)",
            p.peer, p.threads, p.cpu_capability, p.blas
        ),
        None => println!("  no peer ran (--peer PYTHON, a Python with torch, runs scripts/bench_torch.py)"),
    }
    rate_line(
        "actor update step (56-512-256-128-12 ELU, fwd + bwd + Adam), minibatch 4096",
        ours.actor_step,
        theirs.as_ref().map(|p| p.actor_step),
    );
    rate_line(
        "discriminator step (102-1024-512-1 LeakyReLU, LSGAN + gradient penalty), 4096 + 4096",
        ours.disc_step,
        theirs.as_ref().map(|p| p.disc_step),
    );
    rate_line(
        &format!("actor inference (forward), batch {worlds}"),
        ours.inference,
        theirs.as_ref().map(|p| p.inference),
    );
    let mut totals = Vec::new();
    for c in configs {
        totals.push(iteration_split(c, worlds, precision)?);
    }
    if let ([.., last], [.., t_last]) = (configs, totals.as_slice()) {
        for (c, t) in configs.iter().zip(&totals).take(configs.len() - 1) {
            println!(
                "  iteration of {} / iteration of {} (same run, {worlds} worlds): {:.2}×",
                c.display(),
                last.display(),
                t / t_last
            );
        }
    }
    Ok(())
}

/// One training iteration of `config` at `worlds` worlds (every network's products at
/// `precision`): the mean of 3 after a warm-up; returns the mean iteration's seconds.
fn iteration_split(config: &Path, worlds: usize, precision: Precision) -> Result<f64> {
    let mut cfg = experiment::config::ExperimentConfig::from_file(config).map_err(anyhow::Error::msg)?;
    cfg.task.env.num_worlds = worlds;
    cfg.ppo.precision = precision;
    cfg.amp.precision = precision;
    let mut trainer = experiment::trainer::new(cfg).map_err(anyhow::Error::msg)?;
    trainer.iteration();
    let mut rows = Vec::new();
    for _ in 0..3 {
        rows.push(trainer.iteration());
    }
    let mean =
        |f: fn(&learn::runner::IterationLog) -> f64| rows.iter().map(f).sum::<f64>() / rows.len() as f64;
    let (sim, inf, upd) = (mean(|r| r.time_sim_s), mean(|r| r.time_inference_s), mean(|r| r.time_update_s));
    let total = sim + inf + upd;
    println!(
        "  one iteration of {} ({worlds} worlds × {} steps): {total:.2} s = simulation {sim:.2} s ({:.0} %) + inference {inf:.2} s ({:.0} %) + update {upd:.2} s ({:.0} %)",
        config.display(),
        trainer.cfg.ppo.steps_per_env,
        100.0 * sim / total,
        100.0 * inf / total,
        100.0 * upd / total
    );
    Ok(total)
}
