//! MuJoCo runtime for imfloco: robots from MJCF or URDF, their joint-space inertia matrix and
//! foot Jacobians, and the IMF of each foot.

pub mod dynamics;
pub mod impacts;
pub mod robot;
pub mod scene;
pub mod servo;
pub mod terrain;
pub mod urdf;
pub mod worlds;

pub use dynamics::Dynamics;
pub use mujoco_rs;
pub use robot::{Foot, FramePoint, Joint, JointKind, Robot, RobotOptions};
pub use scene::Ground;
pub use servo::{Actuator, ServoConfig, ServoPower, ServoStep};
pub use terrain::{Terrain, TerrainConfig, TerrainKind};
pub use worlds::{Blowup, DomainRandConfig, Power, SimConfig, World, Worlds};

use std::path::PathBuf;

pub use util::write_atomic;

/// Errors of the simulation layer; each names what it is about.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The robot model: unreadable, rejected by MuJoCo, or without what the IMF needs.
    #[error("{}: {msg}", path.display())]
    Model { path: PathBuf, msg: String },
    /// A URDF that does not convert; the error names the element.
    #[error("{}: {cause}", path.display())]
    Urdf { path: PathBuf, cause: urdf::UrdfError },
    /// A setting out of range (`sim.*`, `sim.servo.*`, `terrain.*`); the message names the field.
    #[error("{0}")]
    Config(String),
    /// Worlds that cannot be built: none asked for, or more than the memory holds.
    #[error("{0}")]
    Worlds(String),
    #[error("bad state: {0}")]
    State(String),
    #[error("IMF: {0}")]
    Imf(String),
}

pub mod runtime {
    //! Process-wide MuJoCo set-up, done once before any model is loaded.
    use mujoco_rs::prelude::*;
    use std::sync::Once;

    static INIT: Once = Once::new();

    /// Keeps MuJoCo's warnings on stderr and stops it from writing `MUJOCO_LOG.TXT` into
    /// the working directory.
    pub fn init() {
        INIT.call_once(|| {
            // SAFETY: runs once, before any model or data exists in this process's use of MuJoCo.
            unsafe { set_log_config(log_config().with_logto_file(false)) };
        });
    }
}
