//! `imfloco bench`: timings reported as ratios measured in one run (the machines are shared
//! and noisy; compare nothing across runs).

use anyhow::{Context, Result};
use sim::{Dynamics, Robot, RobotOptions};
use std::path::Path;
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
    let samples = 7;
    // The IMF of all feet, once the position stage has run (as after mj_forward).
    let imf_only = time_us(samples, iters, || {
        dynamics.feet_imf(None, &mut feet).expect("the stand pose is valid");
    });
    // The same plus the position stage a fresh qpos needs (kinematics, COM, M, factor).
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
    println!("  one physics step (mj_step, standing, {} contacts)       {step:8.3} µs", data.ffi().ncon);
    Ok(())
}
