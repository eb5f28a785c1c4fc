//! What the trainer needs of an environment, owned by the learner as rsl_rl owns its `VecEnv`:
//! [`VecEnv`] (observations, actions, rewards, dones, time-outs) and [`TrainEnv`], the extras
//! of a step as plain numbers — rsl_rl's `extras` (episode sums, time-outs), AMP-for-hardware's
//! `get_amp_observations` (the discriminator's state pairs), ξ and the energy of the log — and
//! [`ExpertSource`], where AMP's reference transitions come from. No environment is imported
//! here: `experiment::env` adapts the locomotion environment to these traits.

use rand_chacha::ChaCha8Rng;

/// What one step of a vectorised environment returns (rsl_rl's `VecEnv.step`).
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

/// A vectorised environment: `num_envs` worlds stepped together.
pub trait VecEnv {
    fn num_envs(&self) -> usize;
    fn num_obs(&self) -> usize;
    fn num_actions(&self) -> usize;
    fn observations(&self) -> &[f32];
    fn step(&mut self, actions: &[f32]) -> Step<'_>;
}

/// One world's extras after a step.
#[derive(Debug, Clone, Copy)]
pub struct WorldExtras<'a> {
    /// The weighted value of each active reward term at this step (`TrainEnv::reward_names`).
    pub per_term: &'a [f64],
    /// Where this step ended an episode: each term's sum over it, and its length in steps.
    pub finished: Option<(&'a [f64], usize)>,
    /// ξ per foot at this step (NaN where not computed).
    pub xi: &'a [f64],
}

/// The energy of the steps since the last [`TrainEnv::take_energy`], for the log.
#[derive(Debug, Clone, Copy, Default)]
pub struct EnergyLog {
    /// Σ|τ q̇| / (m g v) over those steps (NaN at zero speed).
    pub cost_of_transport: f64,
    /// Mean planar base speed, m/s.
    pub mean_speed: f64,
}

/// An environment a [`crate::runner::Trainer`] can train on.
pub trait TrainEnv: VecEnv {
    /// Names of the active reward terms, in the order of `WorldExtras::per_term`.
    fn reward_names(&self) -> Vec<String>;
    /// The critic's own observations of every world, where it has them (an asymmetric
    /// actor-critic: rsl_rl's `critic` observation group, legged_gym's
    /// `get_privileged_observations`); `None`: the critic reads the policy's.
    fn critic_observations(&self) -> Option<&[f32]> {
        None
    }
    /// Length of one world's `critic_observations`.
    fn num_critic_obs(&self) -> Option<usize> {
        self.critic_observations().map(|o| o.len() / self.num_envs().max(1))
    }
    /// Extras of world `i` after the last step.
    fn world_extras(&self, i: usize) -> WorldExtras<'_>;
    /// Control period, s.
    fn control_dt(&self) -> f64;
    /// Whether the environment's reward weights are multiplied by the control period
    /// (legged_gym's convention; AMP's style reward is put on the same scale or not,
    /// `AmpConfig::style_scale`).
    fn rewards_scaled_by_dt(&self) -> bool;
    /// Length of one discriminator state.
    fn amp_dim(&self) -> usize;
    /// The discriminator state of every world now: the next transition's s_t.
    fn amp_states_now(&self) -> Vec<f32>;
    /// The state the last step reached in every world (before any reset): its s_{t+1}.
    fn amp_states(&self) -> &[f32];
    /// Per world: whether the last step was a transition of one episode (not a blow-up).
    fn amp_transition_valid(&self) -> Vec<bool>;
    /// The energy since the last call.
    fn take_energy(&mut self) -> EnergyLog;
    /// Physics blow-ups so far.
    fn blowups(&self) -> u64;
    /// Number of joints in the discriminator's state (its θ and θ̇ blocks).
    fn num_joints(&self) -> usize;
    /// Indices (of those joints) no actuator drives.
    fn passive_joints(&self) -> Vec<usize>;
    /// On rough ground: the worlds' mean curriculum level and the share of worlds on the top
    /// level (legged_gym's `terrain_levels`); `None` on flat ground.
    fn terrain_levels(&self) -> Option<(f64, f64)> {
        None
    }
    /// Each world's terrain-curriculum level, which a checkpoint keeps so that a resumed run
    /// continues its curriculum (legged_gym restarts it); empty without a curriculum.
    fn curriculum_levels(&self) -> Vec<usize> {
        Vec::new()
    }
    /// Puts each world back on a checkpoint's level and starts fresh episodes there; false
    /// (nothing changed) where the levels do not fit: not one per world, or no terrain.
    fn restore_curriculum_levels(&mut self, _levels: &[usize]) -> bool {
        false
    }
}

/// Where AMP's reference transitions come from (the reference motion's sampler).
pub trait ExpertSource {
    /// Writes `n` expert state pairs `[s_t, s_{t+dt}]` (each `2 × amp_dim` numbers) into `out`,
    /// replacing what it held.
    fn sample_pairs(&mut self, n: usize, dt: f64, rng: &mut ChaCha8Rng, out: &mut Vec<f32>);
}
