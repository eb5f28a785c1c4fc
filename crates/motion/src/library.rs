//! Sampling reference states: clips weighted by `MotionWeight`, frames interpolated linearly,
//! base orientations slerped.

use crate::format::{FrameLayout, LoopMode, MotionClip, MotionError};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::Rng;
use std::path::Path;

/// The reference clips of one robot.
#[derive(Debug, Clone)]
pub struct MotionLibrary {
    pub clips: Vec<MotionClip>,
    layout: FrameLayout,
}

impl MotionLibrary {
    /// Clips whose joints and feet are exactly `joints` and `feet`, in that order.
    pub fn new(clips: Vec<MotionClip>, joints: &[String], feet: &[String]) -> Result<Self, MotionError> {
        if clips.is_empty() {
            return Err(MotionError::Empty);
        }
        for (index, c) in clips.iter().enumerate() {
            c.validate().map_err(|e| MotionError::InClip { index, cause: Box::new(e) })?;
            for (what, found, expected) in [("Joints", &c.joints, joints), ("Feet", &c.feet, feet)] {
                if found != expected {
                    let (clip, found, expected) = (c.source.clone(), found.clone(), expected.to_vec());
                    return Err(MotionError::Columns { index, clip, what, found, expected });
                }
            }
        }
        if clips.iter().all(|c| c.motion_weight == 0.0) {
            return Err(MotionError::AllWeightsZero);
        }
        let layout = clips[0].layout();
        Ok(Self { clips, layout })
    }

    pub fn load(paths: &[impl AsRef<Path>], joints: &[String], feet: &[String]) -> Result<Self, MotionError> {
        let clips = paths.iter().map(|p| MotionClip::load(p.as_ref())).collect::<Result<Vec<_>, _>>()?;
        Self::new(clips, joints, feet)
    }

    pub fn layout(&self) -> FrameLayout {
        self.layout
    }

    /// The frame of `clip` at time `t` (s): linear interpolation between neighbouring frames,
    /// spherical for the base quaternion. `Wrap` clips repeat, `Clamp` clips hold the ends.
    pub fn frame_at(&self, clip: usize, t: f64) -> Vec<f64> {
        let c = &self.clips[clip];
        let n = c.frames.len();
        let d = c.duration();
        let t = match c.loop_mode {
            LoopMode::Wrap => t.rem_euclid(d),
            LoopMode::Clamp => t.clamp(0.0, d),
        };
        let x = t / c.frame_duration;
        let i = (x.floor() as usize).min(n - 2);
        let a = x - i as f64;
        let (f0, f1) = (&c.frames[i], &c.frames[i + 1]);
        let mut out: Vec<f64> = f0.iter().zip(f1).map(|(u, v)| u + a * (v - u)).collect();
        let q = |f: &[f64]| {
            let s = &f[FrameLayout::BASE_QUAT..FrameLayout::BASE_QUAT + 4];
            UnitQuaternion::from_quaternion(Quaternion::new(s[0], s[1], s[2], s[3]))
        };
        let qa = q(f0).slerp(&q(f1), a);
        out[FrameLayout::BASE_QUAT..FrameLayout::BASE_QUAT + 4].copy_from_slice(&[qa.w, qa.i, qa.j, qa.k]);
        out
    }

    /// The discriminator state of a frame (the same layout as the environment's).
    pub fn amp_state(&self, frame: &[f64], out: &mut [f32]) {
        let l = self.layout;
        let feet: Vec<Vector3<f64>> = (0..l.feet)
            .map(|k| Vector3::from_column_slice(&frame[l.foot_pos() + 3 * k..l.foot_pos() + 3 * k + 3]))
            .collect();
        crate::write_amp_state(
            &frame[FrameLayout::JOINT_POS..FrameLayout::JOINT_POS + l.joints],
            &frame[l.joint_vel()..l.joint_vel() + l.joints],
            &feet,
            &Vector3::from_column_slice(&frame[l.base_lin_vel()..l.base_lin_vel() + 3]),
            &Vector3::from_column_slice(&frame[l.base_ang_vel()..l.base_ang_vel() + 3]),
            frame[FrameLayout::BASE_POS + 2],
            out,
        );
    }

    /// Draws `n` expert transitions `(s_t, s_{t+dt})`, each row `2 × state_dim` numbers:
    /// a clip with probability proportional to its weight, a time uniformly in it.
    pub fn sample_pairs(&self, n: usize, dt: f64, rng: &mut impl Rng, out: &mut Vec<f32>) {
        let dim = crate::amp_state_dim(self.layout.joints, self.layout.feet);
        let total: f64 = self.clips.iter().map(|c| c.motion_weight).sum();
        out.clear();
        out.resize(n * 2 * dim, 0.0);
        for row in out.chunks_exact_mut(2 * dim) {
            let mut pick = rng.gen_range(0.0..total);
            let mut clip = 0;
            while clip + 1 < self.clips.len() && pick >= self.clips[clip].motion_weight {
                pick -= self.clips[clip].motion_weight;
                clip += 1;
            }
            let d = self.clips[clip].duration();
            let t = rng.gen_range(0.0..(d - dt).max(1e-9));
            let (a, b) = row.split_at_mut(dim);
            self.amp_state(&self.frame_at(clip, t), a);
            self.amp_state(&self.frame_at(clip, t + dt), b);
        }
    }
}
