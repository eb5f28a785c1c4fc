//! Learning for imfloco: the MLP engine, PPO (rsl_rl's), and AMP's discriminator — the trainer
//! sees its environment through its own traits (`env::VecEnv`, `env::TrainEnv`,
//! `env::ExpertSource`) only, as rsl_rl does; this crate imports no environment, simulator or
//! motion (`experiment` wires them to it).

pub mod amp;
pub mod blas;
pub mod env;
pub mod nn;
pub mod normalizer;
pub mod onnx;
pub mod ppo;
pub mod runner;
