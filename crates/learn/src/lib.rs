//! Learning for imfloco: the MLP engine, PPO (rsl_rl's), and AMP's discriminator — all behind
//! the one environment interface `task::VecEnv`; nothing here touches MuJoCo.

pub mod amp;
pub mod blas;
pub mod eval;
pub mod nn;
pub mod normalizer;
pub mod onnx;
pub mod ppo;
pub mod report;
pub mod runner;
pub mod stats;
