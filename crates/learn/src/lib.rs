//! Learning for imfloco: the MLP engine, PPO (rsl_rl's), and AMP's discriminator — the trainer
//! sees its environment through `env::TrainEnv` (`task::VecEnv` plus a step's extras) only;
//! nothing here touches MuJoCo.

pub mod amp;
pub mod blas;
pub mod env;
pub mod nn;
pub mod normalizer;
pub mod onnx;
pub mod ppo;
pub mod runner;
