//! `imfloco motion synth` and `imfloco motion retarget`.

use anyhow::{Context, Result};
use motion::retarget::{RetargetConfig, parse_keypoints, retarget};
use motion::synth::{Gait, SynthConfig, synth_keypoints};
use sim::{Robot, RobotOptions};
use std::path::{Path, PathBuf};

#[derive(clap::Subcommand)]
pub enum MotionCmd {
    /// A synthetic gait, as keypoints, retargeted to the robot like motion capture.
    Synth {
        #[arg(long, default_value = "trot")]
        gait: Gait,
        /// Forward speed, m/s.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Clip length, s.
        #[arg(long, default_value_t = 4.0)]
        duration: f64,
        #[arg(long, default_value = "models/husky/husky.xml")]
        model: PathBuf,
        /// Retargeting settings (TOML); default: the built-in mapping.
        #[arg(long)]
        retarget: Option<PathBuf>,
        /// Motion file to write (JSON).
        #[arg(long)]
        out: PathBuf,
        /// Also write the keypoints (motion_imitation text format).
        #[arg(long)]
        keypoints_out: Option<PathBuf>,
    },
    /// Keypoint trajectories (27 × 3 per row, motion_imitation text format) to a motion file.
    Retarget {
        #[arg(long)]
        keypoints: PathBuf,
        #[arg(long, default_value = "models/husky/husky.xml")]
        model: PathBuf,
        #[arg(long)]
        retarget: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
    },
}

fn retarget_config(path: Option<&Path>) -> Result<RetargetConfig> {
    match path {
        None => Ok(RetargetConfig::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
        }
    }
}

pub fn run(cmd: &MotionCmd) -> Result<()> {
    match cmd {
        MotionCmd::Synth { gait, speed, duration, model, retarget: rpath, out, keypoints_out } => {
            let robot = Robot::load(model, &RobotOptions::default())?;
            let rcfg = retarget_config(rpath.as_deref())?;
            let scfg = SynthConfig { gait: *gait, speed: *speed, duration: *duration, ..Default::default() };
            let kp = synth_keypoints(&robot, &scfg, &rcfg).map_err(anyhow::Error::msg)?;
            if let Some(k) = keypoints_out {
                let text: String = kp
                    .iter()
                    .map(|f| {
                        f.iter().flat_map(|p| p.iter().map(|v| v.to_string())).collect::<Vec<_>>().join(", ")
                            + "\n"
                    })
                    .collect();
                std::fs::write(k, text).with_context(|| format!("cannot write {}", k.display()))?;
            }
            let source =
                format!("imfloco motion synth --gait {gait:?} --speed {speed} --duration {duration}")
                    .to_lowercase();
            let clip = retarget(&robot, &kp, &rcfg, &source).map_err(anyhow::Error::msg)?;
            clip.save(out).map_err(anyhow::Error::msg)?;
            eprintln!("{}: {} frames, {:.2} s", out.display(), clip.frames.len(), clip.duration());
        }
        MotionCmd::Retarget { keypoints, model, retarget: rpath, out } => {
            let robot = Robot::load(model, &RobotOptions::default())?;
            let rcfg = retarget_config(rpath.as_deref())?;
            let text = std::fs::read_to_string(keypoints)
                .with_context(|| format!("cannot read {}", keypoints.display()))?;
            let frames =
                parse_keypoints(&text).map_err(|e| anyhow::anyhow!("{}: {e}", keypoints.display()))?;
            let clip = retarget(&robot, &frames, &rcfg, &format!("retargeted from {}", keypoints.display()))
                .map_err(|e| anyhow::anyhow!("{}: {e}", keypoints.display()))?;
            clip.save(out).map_err(anyhow::Error::msg)?;
            eprintln!("{}: {} frames, {:.2} s", out.display(), clip.frames.len(), clip.duration());
        }
    }
    Ok(())
}
