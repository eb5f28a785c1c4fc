//! `imfloco motion synth` and `imfloco motion retarget`.

use anyhow::{Context, Result};
use motion::retarget::{PRESETS, RetargetConfig, frame_range, parse_keypoints, retarget};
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
        /// Named retargeting preset: `dog` for motion_imitation's AI4Animation dog clips,
        /// `synthetic` for imfloco's own keypoint files.
        #[arg(long, default_value = "synthetic")]
        source: String,
        /// TOML whose fields replace the preset's (any field of the retargeting config).
        #[arg(long, visible_alias = "retarget")]
        config: Option<PathBuf>,
        /// Frames A..B of the keypoint file (A included, B not), e.g. 162..201.
        #[arg(long)]
        frames: Option<String>,
        #[arg(long)]
        out: PathBuf,
    },
}

/// The preset named `source` with the fields of the TOML file `path` replacing its own.
fn retarget_config_for(source: &str, path: Option<&Path>) -> Result<RetargetConfig> {
    let preset = RetargetConfig::preset(source)
        .with_context(|| format!("--source {source}: no such preset (presets: {})", PRESETS.join(", ")))?;
    match path {
        None => Ok(preset),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            preset.with_overrides(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
        }
    }
}

fn retarget_config(path: Option<&Path>) -> Result<RetargetConfig> {
    retarget_config_for("synthetic", path)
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
            let (clip, _) = retarget(&robot, &kp, &rcfg, &source).map_err(anyhow::Error::msg)?;
            clip.save(out).map_err(anyhow::Error::msg)?;
            eprintln!("{}: {} frames, {:.2} s", out.display(), clip.frames.len(), clip.duration());
        }
        MotionCmd::Retarget { keypoints, model, source, config, frames, out } => {
            let robot = Robot::load(model, &RobotOptions::default())?;
            let rcfg = retarget_config_for(source, config.as_deref())?;
            let text = std::fs::read_to_string(keypoints)
                .with_context(|| format!("cannot read {}", keypoints.display()))?;
            let all = parse_keypoints(&text).map_err(|e| anyhow::anyhow!("{}: {e}", keypoints.display()))?;
            let range = match frames {
                Some(spec) => frame_range(spec, all.len())
                    .map_err(|e| anyhow::anyhow!("{}: {e}", keypoints.display()))?,
                None => 0..all.len(),
            };
            let what = format!(
                "retargeted from {} frames {}..{} (preset {source})",
                keypoints.display(),
                range.start,
                range.end
            );
            let (clip, report) = retarget(&robot, &all[range.clone()], &rcfg, &what)
                .map_err(|e| anyhow::anyhow!("{}: {e}", keypoints.display()))?;
            clip.save(out).map_err(anyhow::Error::msg)?;
            eprintln!(
                "{}: {} frames, {:.2} s; {}",
                out.display(),
                clip.frames.len(),
                clip.duration(),
                report.summary()
            );
            let mut worst: Vec<(usize, f64)> = report.foot_error.iter().copied().enumerate().collect();
            worst.sort_by(|a, b| b.1.total_cmp(&a.1));
            let shown: Vec<String> = worst
                .iter()
                .take(5)
                .filter(|(_, e)| *e > report.threshold)
                .map(|(f, e)| format!("frame {} {:.1} mm", f + range.start, 1e3 * e))
                .collect();
            if !shown.is_empty() {
                eprintln!("  worst frames: {}", shown.join(", "));
            }
        }
    }
    Ok(())
}
