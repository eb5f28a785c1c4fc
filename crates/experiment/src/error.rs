//! What the experiment's steps fail on. Every message names its file, field or job, and holds
//! its cause: no error here hands out a `source()` whose text it already printed, so a caller's
//! `{e:#}` (anyhow's chain) prints each cause once.

use std::path::PathBuf;

/// An experiment step's error: a typed error of the crate below it, or one of its own.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    TaskConfig(#[from] task::config::ConfigError),
    #[error(transparent)]
    LearnConfig(#[from] learn::ConfigError),
    #[error(transparent)]
    Env(#[from] task::env::EnvError),
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    #[error(transparent)]
    Motion(#[from] motion::MotionError),
    #[error(transparent)]
    Trainer(#[from] learn::runner::TrainerError),
    #[error(transparent)]
    Checkpoint(#[from] learn::runner::CheckpointError),
    #[error(transparent)]
    Backend(#[from] learn::blas::BackendError),
    #[error(transparent)]
    Write(#[from] util::WriteError),
    /// A file or folder the operating system refused: what was asked, the path, its reason.
    #[error("cannot {action} {}: {cause}", path.display())]
    Io { action: &'static str, path: PathBuf, cause: std::io::Error },
    /// A config that cannot be read or does not parse, or settings and overrides that
    /// contradict each other.
    #[error("{0}")]
    Config(String),
    /// A run folder in a state the request cannot go on from: finished, without a sound
    /// checkpoint, or holding another run's checkpoints.
    #[error("{0}")]
    Run(String),
    /// A plan, record or results folder that is not what the study writes.
    #[error("{0}")]
    Study(String),
    /// Arguments that refuse each other (an export onto its own input, an unknown format).
    #[error("{0}")]
    Usage(String),
    /// A plot that could not be drawn (no font, the image not written).
    #[error("{0}")]
    Plot(String),
    /// A study job's error, the job named ("terrain structure seed k").
    #[error("{job}: {cause}")]
    Job { job: String, cause: Box<Error> },
    /// An error inside the file `path`.
    #[error("{}: {cause}", path.display())]
    InFile { path: PathBuf, cause: Box<Error> },
}

/// The experiment's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// The operating system's error at `path`, as an [`Error::Io`] (`action`: "read", "create",
    /// "open", "write").
    pub fn io(action: &'static str, path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Error {
        let path = path.into();
        move |cause| Error::Io { action, path, cause }
    }

    /// A record or plan that serde_json could not write.
    pub fn json(e: serde_json::Error) -> Error {
        Error::Study(format!("cannot write as JSON: {e}"))
    }

    /// This error as one inside the file `path`.
    pub fn in_file(self, path: impl Into<PathBuf>) -> Error {
        Error::InFile { path: path.into(), cause: Box::new(self) }
    }
}
