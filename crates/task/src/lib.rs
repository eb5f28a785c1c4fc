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

/// What one step of a vectorised environment returns (rsl_rl's `VecEnv`).
#[derive(Debug, Clone, Copy)]
pub struct Step<'a> {
    /// Observations after the step (after resets), `num_envs × num_obs`.
    pub obs: &'a [f32],
    pub rewards: &'a [f32],
    /// The episode ended: terminated or timed out.
    pub dones: &'a [bool],
    /// The episode ended by its time limit only: bootstrap the value there.
    pub timeouts: &'a [bool],
}

/// The one interface the learner sees.
pub trait VecEnv {
    fn num_envs(&self) -> usize;
    fn num_obs(&self) -> usize;
    fn num_actions(&self) -> usize;
    fn observations(&self) -> &[f32];
    fn step(&mut self, actions: &[f32]) -> Step<'_>;
}
