//! `imfloco render`: a strip of snapshots of a rollout (the paper's Fig. 3) as PNG and a GIF,
//! through MuJoCo's offscreen renderer (EGL; on a machine without a GPU, Mesa's software
//! OpenGL from Debian's libegl1, libegl-mesa0 and libgl1-mesa-dri).

use anyhow::{Context, Result, anyhow};
use learn::runner::load_policy;
use sim::TerrainKind;
use sim::mujoco_rs::prelude::*;
use sim::mujoco_rs::renderer::{MjRenderer, png};
use std::path::{Path, PathBuf};
use task::{LocomotionEnv, VecEnv};

#[derive(clap::Args)]
pub struct RenderArgs {
    #[arg(long)]
    pub checkpoint: PathBuf,
    #[arg(long)]
    pub terrain: Option<TerrainKind>,
    /// Commanded forward speed, m/s.
    #[arg(long, default_value_t = 1.5)]
    pub speed: f64,
    /// Seconds of rollout; the video shows all of it, the strip its last second.
    #[arg(long, default_value_t = 4.0)]
    pub duration: f64,
    /// Snapshots in the strip.
    #[arg(long, default_value_t = 6)]
    pub snapshots: usize,
    /// Image size of one frame, pixels (16 to 4096).
    #[arg(long, default_value_t = 480, value_parser = clap::value_parser!(u32).range(16..=4096))]
    pub width: u32,
    #[arg(long, default_value_t = 360, value_parser = clap::value_parser!(u32).range(16..=4096))]
    pub height: u32,
    /// Output folder: strip.png and rollout.gif.
    #[arg(long, default_value = "runs/render")]
    pub out: PathBuf,
}

fn save_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()?
            .write_image_data(rgb)
            .with_context(|| format!("{}: PNG encoding", path.display()))?;
    }
    sim::write_atomic(path, bytes).map_err(anyhow::Error::msg)
}

pub fn run(args: &RenderArgs) -> Result<()> {
    let (mut policy, cfg) = load_policy(&args.checkpoint).map_err(anyhow::Error::msg)?;
    let mut t = cfg.task.for_evaluation(args.speed, 1, args.duration + 1.0);
    if let Some(k) = args.terrain {
        t.terrain.kind = k;
    }
    let dt = t.sim.control_dt();
    let mut env = LocomotionEnv::new(t).map_err(anyhow::Error::msg)?;
    env.set_commands([args.speed, 0.0, 0.0]);
    let base = env.worlds.robot.base_body;
    let mut camera = MjvCamera::new_tracking(base);
    camera.distance = 1.6;
    camera.azimuth = 90.0;
    camera.elevation = -12.0;
    let (w, h) = (args.width as usize, args.height as usize);
    let mut renderer = {
        let data = env.worlds.worlds[0].dynamics.data();
        MjRenderer::builder()
            .width(args.width)
            .height(args.height)
            .camera(camera)
            .build(data.model())
            .map_err(|e| anyhow!("cannot start MuJoCo's offscreen renderer (needs EGL: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri): {e:?}"))?
    };
    std::fs::create_dir_all(&args.out)?;
    let steps = (args.duration / dt).round() as usize;
    let strip_from = steps.saturating_sub((1.0 / dt) as usize);
    let stride = ((steps - strip_from) / args.snapshots.max(1)).max(1);
    let mut frames: Vec<Vec<u8>> = Vec::new();
    let mut strip: Vec<Vec<u8>> = Vec::new();
    for k in 0..steps {
        let actions = policy.act_inference(env.observations(), 1);
        env.step(&actions);
        let record_gif = k.is_multiple_of(2);
        let record_strip =
            k >= strip_from && (k - strip_from).is_multiple_of(stride) && strip.len() < args.snapshots;
        if record_gif || record_strip {
            let data = env.worlds.worlds[0].dynamics.data_mut();
            renderer.sync_data(data).map_err(|e| anyhow!("render: {e:?}"))?;
            renderer.render().map_err(|e| anyhow!("render: {e:?}"))?;
            let rgb = renderer.rgb_flat().context("no RGB image")?.to_vec();
            if record_strip {
                strip.push(rgb.clone());
            }
            if record_gif {
                frames.push(rgb);
            }
        }
    }
    // Strip: snapshots side by side.
    let n = strip.len();
    let mut joined = vec![0u8; n * w * h * 3];
    for (i, img) in strip.iter().enumerate() {
        for row in 0..h {
            let dst = (row * n * w + i * w) * 3;
            joined[dst..dst + 3 * w].copy_from_slice(&img[row * w * 3..(row + 1) * w * 3]);
        }
    }
    let strip_path = args.out.join("strip.png");
    save_png(&strip_path, (n * w) as u32, h as u32, &joined)?;
    let gif_path = args.out.join("rollout.gif");
    let mut gif_bytes = Vec::new();
    {
        let gif_err = || format!("{}: GIF encoding", gif_path.display());
        let mut enc = gif::Encoder::new(&mut gif_bytes, w as u16, h as u16, &[]).with_context(gif_err)?;
        enc.set_repeat(gif::Repeat::Infinite).with_context(gif_err)?;
        for rgb in &frames {
            let mut f = gif::Frame::from_rgb_speed(w as u16, h as u16, rgb, 10);
            f.delay = (2.0 * dt * 100.0).round() as u16;
            enc.write_frame(&f).with_context(gif_err)?;
        }
    }
    sim::write_atomic(&gif_path, gif_bytes).map_err(anyhow::Error::msg)?;
    eprintln!(
        "wrote {} ({n} snapshots) and {} ({} frames)",
        strip_path.display(),
        gif_path.display(),
        frames.len()
    );
    Ok(())
}
