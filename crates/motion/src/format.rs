//! The motion file: JSON, close to AMP-for-hardware's layout.
//!
//! ```json
//! { "LoopMode": "Wrap", "FrameDuration": 0.016667, "MotionWeight": 1.0,
//!   "Joints": ["FL_hip_abduction", ...], "Feet": ["FL_foot", ...],
//!   "Source": "how the clip was made",
//!   "Frames": [[...], ...] }
//! ```
//!
//! Each frame, for `J` joints and `F` feet (69 numbers for the husky):
//!
//! | range | content |
//! |---|---|
//! | 3 | base position, world, m |
//! | 4 | base orientation, quaternion `w x y z` |
//! | J | joint positions, rad, in `Joints` order |
//! | 3F | foot positions in the base frame, m, in `Feet` order |
//! | 3 | base linear velocity, base frame, m/s |
//! | 3 | base angular velocity, base frame, rad/s |
//! | J | joint velocities, rad/s |
//! | 3F | foot velocities in the base frame, m/s |

use serde::{Deserialize, Serialize};
use std::path::Path;

/// What happens past the last frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LoopMode {
    Wrap,
    Clamp,
}

/// One reference clip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionClip {
    #[serde(rename = "LoopMode")]
    pub loop_mode: LoopMode,
    #[serde(rename = "FrameDuration")]
    pub frame_duration: f64,
    #[serde(rename = "MotionWeight")]
    pub motion_weight: f64,
    #[serde(rename = "Joints")]
    pub joints: Vec<String>,
    #[serde(rename = "Feet")]
    pub feet: Vec<String>,
    #[serde(rename = "Source", default)]
    pub source: String,
    #[serde(rename = "Frames")]
    pub frames: Vec<Vec<f64>>,
}

/// Offsets of each block of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameLayout {
    pub joints: usize,
    pub feet: usize,
}

impl FrameLayout {
    pub const BASE_POS: usize = 0;
    pub const BASE_QUAT: usize = 3;
    pub const JOINT_POS: usize = 7;
    pub fn foot_pos(&self) -> usize {
        Self::JOINT_POS + self.joints
    }
    pub fn base_lin_vel(&self) -> usize {
        self.foot_pos() + 3 * self.feet
    }
    pub fn base_ang_vel(&self) -> usize {
        self.base_lin_vel() + 3
    }
    pub fn joint_vel(&self) -> usize {
        self.base_ang_vel() + 3
    }
    pub fn foot_vel(&self) -> usize {
        self.joint_vel() + self.joints
    }
    pub fn len(&self) -> usize {
        self.foot_vel() + 3 * self.feet
    }
    pub fn is_empty(&self) -> bool {
        false
    }
}

/// What is wrong with a reference motion: its file, a field of a clip, or a clip against the
/// robot it is to drive. Messages name the file, clip, field, frame and entry.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    #[error("{}: cannot read: {cause}", path.display())]
    Read { path: std::path::PathBuf, cause: std::io::Error },
    /// Not the motion format (JSON).
    #[error("{}: {msg}", path.display())]
    Parse { path: std::path::PathBuf, msg: String },
    /// A field out of range or a frame of the wrong size.
    #[error("{0}")]
    Invalid(String),
    #[error("{}: {cause}", path.display())]
    InFile { path: std::path::PathBuf, cause: Box<MotionError> },
    #[error("clip {index}: {cause}")]
    InClip { index: usize, cause: Box<MotionError> },
    /// A clip's joint or foot columns are not the robot's, in its order.
    #[error("clip {index} ({clip}): its {what} {found:?} are not the robot's {expected:?}")]
    Columns { index: usize, clip: String, what: &'static str, found: Vec<String>, expected: Vec<String> },
    #[error("no reference motion given")]
    Empty,
    #[error("every clip has MotionWeight 0")]
    AllWeightsZero,
    #[error(transparent)]
    Write(#[from] util::WriteError),
    #[error("cannot write the clip as JSON: {0}")]
    Encode(String),
}

impl MotionClip {
    pub fn layout(&self) -> FrameLayout {
        FrameLayout { joints: self.joints.len(), feet: self.feet.len() }
    }

    /// Duration covered by the frames, s.
    pub fn duration(&self) -> f64 {
        self.frame_duration * (self.frames.len().saturating_sub(1)) as f64
    }

    /// Checks sizes and values; the error names the field, frame and entry.
    pub fn validate(&self) -> Result<(), MotionError> {
        let invalid = |msg: String| Err(MotionError::Invalid(msg));
        if !(self.frame_duration.is_finite() && self.frame_duration > 0.0) {
            return invalid(format!("FrameDuration = {} must be > 0", self.frame_duration));
        }
        if !(self.motion_weight.is_finite() && self.motion_weight >= 0.0) {
            return invalid(format!("MotionWeight = {} must be >= 0", self.motion_weight));
        }
        if self.frames.len() < 2 {
            return invalid(format!("Frames has {} frames; a clip needs at least 2", self.frames.len()));
        }
        let n = self.layout().len();
        for (k, f) in self.frames.iter().enumerate() {
            if f.len() != n {
                let (j, ft) = (self.joints.len(), self.feet.len());
                return invalid(format!(
                    "Frames[{k}] has {} numbers, expected {n} for {j} joints and {ft} feet",
                    f.len()
                ));
            }
            if let Some(i) = f.iter().position(|v| !v.is_finite()) {
                return invalid(format!("Frames[{k}][{i}] is not finite"));
            }
            let q = &f[FrameLayout::BASE_QUAT..FrameLayout::BASE_QUAT + 4];
            if q.iter().map(|v| v * v).sum::<f64>() < 1e-12 {
                return invalid(format!("Frames[{k}]: the base quaternion is zero"));
            }
        }
        Ok(())
    }

    /// Reads and checks a motion file; errors name the file.
    pub fn load(path: &Path) -> Result<Self, MotionError> {
        let path_buf = path.to_path_buf();
        let text = std::fs::read_to_string(path)
            .map_err(|cause| MotionError::Read { path: path_buf.clone(), cause })?;
        let clip: Self = serde_json::from_str(&text)
            .map_err(|e| MotionError::Parse { path: path_buf.clone(), msg: e.to_string() })?;
        clip.validate().map_err(|e| MotionError::InFile { path: path_buf, cause: Box::new(e) })?;
        Ok(clip)
    }

    /// Writes the clip (write, then rename, so a reader never sees half a file).
    pub fn save(&self, path: &Path) -> Result<(), MotionError> {
        let text = serde_json::to_string(self).map_err(|e| MotionError::Encode(e.to_string()))?;
        Ok(sim::write_atomic(path, text)?)
    }
}
