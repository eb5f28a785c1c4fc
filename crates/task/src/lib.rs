//! The locomotion MDP of the paper (Sections V–VI): velocity commands, the policy and
//! discriminator observations, the reward table (Table I, eq. 15, and the IMF term of eq. 12),
//! termination and time-outs, randomised resets, the terrain curriculum, and the energy
//! metrics of the evaluation.

pub mod config;
pub mod deployment;
pub mod env;
pub mod metrics;
pub mod observations;
pub mod rewards;

pub use config::TaskConfig;
pub use env::LocomotionEnv;
