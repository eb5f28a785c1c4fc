//! `imfloco render`: a strip of snapshots of a policy's rollout (the paper's Fig. 3), or of a
//! reference motion clip played on the robot, as PNG and a GIF, through MuJoCo's offscreen
//! renderer (EGL; on a machine without a GPU, Mesa's software OpenGL from Debian's libegl1,
//! libegl-mesa0 and libgl1-mesa-dri).

use anyhow::{Context, Result, anyhow, bail};
use experiment::trainer::load_policy;
use sim::TerrainKind;
use sim::mujoco_rs::prelude::*;
use sim::mujoco_rs::renderer::{MjRenderer, png};
use std::path::{Path, PathBuf};
use task::LocomotionEnv;

#[derive(clap::Args)]
#[group(id = "what", required = true, args = ["checkpoint", "motion"])]
pub struct RenderArgs {
    /// A policy (checkpoint or policy.safetensors) to roll out.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// A motion clip (JSON, `imfloco motion retarget` / `synth`) to play on the robot: every
    /// frame's base pose and joint angles, no physics.
    #[arg(long, conflicts_with = "checkpoint")]
    pub motion: Option<PathBuf>,
    /// The robot a motion clip is played on.
    #[arg(long, default_value = "models/husky/husky.xml")]
    pub model: PathBuf,
    #[arg(long)]
    pub terrain: Option<TerrainKind>,
    /// Commanded forward speed, m/s.
    #[arg(long, default_value_t = 1.5)]
    pub speed: f64,
    /// Seconds of rollout; the video shows all of it, the strip its last second (a motion
    /// clip: the whole clip, snapshots spread over it).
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

/// The offscreen renderer with a camera that follows `body`, looking at its left side when
/// the body heads along `heading` (rad about z).
fn renderer_for<M: sim::mujoco_rs::wrappers::mj_model::traits::ModelType>(
    data: &MjData<M>,
    body: usize,
    heading: f64,
    args: &RenderArgs,
) -> Result<MjRenderer> {
    let mut camera = MjvCamera::new_tracking(body);
    camera.distance = 1.6;
    camera.azimuth = 90.0 + heading.to_degrees();
    camera.elevation = -12.0;
    MjRenderer::builder()
        .width(args.width)
        .height(args.height)
        .camera(camera)
        .build(data.model())
        .map_err(|e| anyhow!("cannot start MuJoCo's offscreen renderer (needs EGL: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri): {e:?}"))
}

/// The images of one rendering: GIF frames, and the snapshots of the strip.
#[derive(Default)]
struct Film {
    frames: Vec<Vec<u8>>,
    strip: Vec<Vec<u8>>,
}

impl Film {
    /// Renders `data`'s current state into the GIF and/or the strip.
    fn shoot<M: sim::mujoco_rs::wrappers::mj_model::traits::ModelType>(
        &mut self,
        renderer: &mut MjRenderer,
        data: &mut MjData<M>,
        gif: bool,
        strip: bool,
    ) -> Result<()> {
        if !(gif || strip) {
            return Ok(());
        }
        renderer.sync_data(data).map_err(|e| anyhow!("render: {e:?}"))?;
        renderer.render().map_err(|e| anyhow!("render: {e:?}"))?;
        let rgb = renderer.rgb_flat().context("no RGB image")?.to_vec();
        if strip {
            self.strip.push(rgb.clone());
        }
        if gif {
            self.frames.push(rgb);
        }
        Ok(())
    }

    /// `strip.png` (the snapshots side by side) and `<gif_name>` (`frame_dt` s apart) in `out`.
    fn write(&self, args: &RenderArgs, gif_name: &str, frame_dt: f64) -> Result<()> {
        let (w, h) = (args.width as usize, args.height as usize);
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("cannot create {}", args.out.display()))?;
        let n = self.strip.len();
        let mut joined = vec![0u8; n * w * h * 3];
        for (i, img) in self.strip.iter().enumerate() {
            for row in 0..h {
                let dst = (row * n * w + i * w) * 3;
                joined[dst..dst + 3 * w].copy_from_slice(&img[row * w * 3..(row + 1) * w * 3]);
            }
        }
        let strip_path = args.out.join("strip.png");
        save_png(&strip_path, (n * w) as u32, h as u32, &joined)?;
        let gif_path = args.out.join(gif_name);
        let mut gif_bytes = Vec::new();
        {
            let gif_err = || format!("{}: GIF encoding", gif_path.display());
            let mut enc = gif::Encoder::new(&mut gif_bytes, w as u16, h as u16, &[]).with_context(gif_err)?;
            enc.set_repeat(gif::Repeat::Infinite).with_context(gif_err)?;
            for rgb in &self.frames {
                let mut f = gif::Frame::from_rgb_speed(w as u16, h as u16, rgb, 10);
                f.delay = (frame_dt * 100.0).round().max(1.0) as u16;
                enc.write_frame(&f).with_context(gif_err)?;
            }
        }
        sim::write_atomic(&gif_path, gif_bytes).map_err(anyhow::Error::msg)?;
        eprintln!(
            "wrote {} ({n} snapshots) and {} ({} frames)",
            strip_path.display(),
            gif_path.display(),
            self.frames.len()
        );
        Ok(())
    }
}

pub fn run(args: &RenderArgs) -> Result<()> {
    match (&args.checkpoint, &args.motion) {
        (Some(c), _) => render_policy(c, args),
        (None, Some(m)) => render_motion(m, args),
        (None, None) => bail!("render: give --checkpoint or --motion"),
    }
}

fn render_policy(checkpoint: &Path, args: &RenderArgs) -> Result<()> {
    let (mut policy, cfg) = load_policy(checkpoint).map_err(anyhow::Error::msg)?;
    let mut t = cfg.task.for_evaluation(args.speed, 1, args.duration + 1.0);
    if let Some(k) = args.terrain {
        t.terrain.kind = k;
    }
    let dt = t.sim.control_dt();
    let mut env = LocomotionEnv::new(t).map_err(anyhow::Error::msg)?;
    env.set_commands([args.speed, 0.0, 0.0]);
    let base = env.worlds.robot.base_body;
    let mut renderer = renderer_for(env.worlds.worlds[0].dynamics.data(), base, 0.0, args)?;
    let steps = (args.duration / dt).round() as usize;
    let strip_from = steps.saturating_sub((1.0 / dt) as usize);
    let stride = ((steps - strip_from) / args.snapshots.max(1)).max(1);
    let mut film = Film::default();
    for k in 0..steps {
        let actions = policy.act_inference(env.observations(), 1);
        env.step(&actions);
        let strip =
            k >= strip_from && (k - strip_from).is_multiple_of(stride) && film.strip.len() < args.snapshots;
        let data = env.worlds.worlds[0].dynamics.data_mut();
        film.shoot(&mut renderer, data, k.is_multiple_of(2), strip)?;
    }
    film.write(args, "rollout.gif", 2.0 * dt)
}

/// Plays a motion clip on the robot: each frame's base pose and joint angles, kinematics
/// only, on a flat floor.
fn render_motion(path: &Path, args: &RenderArgs) -> Result<()> {
    let clip = motion::MotionClip::load(path).map_err(anyhow::Error::msg)?;
    let robot = sim::Robot::load_on(&args.model, &sim::RobotOptions::default(), sim::Ground::Flat)?;
    let adr: Vec<usize> = clip
        .joints
        .iter()
        .map(|name| {
            robot.joint(name).map(|j| j.qpos_adr).with_context(|| {
                format!("{}: joint '{name}' of the clip is not in {}", path.display(), args.model.display())
            })
        })
        .collect::<Result<_>>()?;
    let mut dynamics = sim::Dynamics::new(&robot);
    let (first, last) = (&clip.frames[0], &clip.frames[clip.frames.len() - 1]);
    let heading = (last[1] - first[1]).atan2(last[0] - first[0]);
    let mut renderer = renderer_for(dynamics.data(), robot.base_body, heading, args)?;
    let n = clip.frames.len();
    let stride = (n / args.snapshots.max(1)).max(1);
    let mut qpos = robot.keyframe("stand").unwrap_or_else(|| robot.qpos0());
    let mut film = Film::default();
    for (k, f) in clip.frames.iter().enumerate() {
        qpos[..7].copy_from_slice(&f[..7]);
        for (i, a) in adr.iter().enumerate() {
            qpos[*a] = f[motion::FrameLayout::JOINT_POS + i];
        }
        dynamics.set_qpos(&qpos).map_err(|e| anyhow!("{}: frame {k}: {e}", path.display()))?;
        let strip = k.is_multiple_of(stride) && film.strip.len() < args.snapshots;
        film.shoot(&mut renderer, dynamics.data_mut(), k.is_multiple_of(2), strip)?;
    }
    film.write(args, "motion.gif", 2.0 * clip.frame_duration)
}
