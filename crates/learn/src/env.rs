//! What the trainer needs of an environment — `task::VecEnv` (observations, actions, rewards,
//! dones, time-outs) plus the extras of a step, rsl_rl's seam (`VecEnv.step` returning
//! `extras` with episode sums and time-outs, AMP-for-hardware's `get_amp_observations`): the
//! per-term rewards and finished episodes of each world, ξ, the discriminator's state pairs,
//! and the energy metrics. The trainer reads the environment through this trait only.

use task::metrics::{MetricsAccumulator, StepMetrics};
use task::{LocomotionEnv, VecEnv};

/// One world's extras after a step.
#[derive(Debug, Clone, Copy)]
pub struct WorldExtras<'a> {
    /// The weighted value of each active reward term at this step (`TrainEnv::reward_names`).
    pub per_term: &'a [f64],
    /// Where this step ended an episode: each term's sum over it, and its length in steps.
    pub finished: Option<(&'a [f64], usize)>,
    /// The step's energy and tracking metrics, contacts, torques and ξ per foot (NaN where
    /// not computed).
    pub metrics: &'a StepMetrics,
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
    /// Length of one discriminator state.
    fn amp_dim(&self) -> usize;
    /// The discriminator state of every world now: the next transition's s_t.
    fn amp_states_now(&self) -> Vec<f32>;
    /// The state the last step reached in every world (before any reset): its s_{t+1}.
    fn amp_states(&self) -> &[f32];
    /// Per world: whether the last step was a transition of one episode (not a blow-up).
    fn amp_transition_valid(&self) -> Vec<bool>;
    /// The energy and tracking metrics since the last call.
    fn take_metrics(&mut self) -> MetricsAccumulator;
    /// Total mass, kg (for the Cost of Transport).
    fn mass(&self) -> f64;
    /// Physics blow-ups so far.
    fn blowups(&self) -> u64;
    /// The robot's joint and foot names (the reference motion's columns must match them).
    fn joint_names(&self) -> Vec<String>;
    fn foot_names(&self) -> Vec<String>;
    /// Indices (into `joint_names`) of the joints no actuator drives.
    fn passive_joints(&self) -> Vec<usize>;
    /// On rough ground: the worlds' mean curriculum level and the share of worlds on the top
    /// level (legged_gym's `terrain_levels`); `None` on flat ground.
    fn terrain_levels(&self) -> Option<(f64, f64)> {
        None
    }
}

impl TrainEnv for LocomotionEnv {
    fn reward_names(&self) -> Vec<String> {
        LocomotionEnv::reward_names(self).iter().map(|s| s.to_string()).collect()
    }

    fn critic_observations(&self) -> Option<&[f32]> {
        LocomotionEnv::critic_observations(self)
    }

    fn world_extras(&self, i: usize) -> WorldExtras<'_> {
        let t = &self.tasks[i];
        WorldExtras {
            per_term: &t.per_term,
            finished: t.finished.as_ref().map(|(sums, len)| (sums.as_slice(), *len)),
            metrics: &t.metrics,
        }
    }

    fn amp_dim(&self) -> usize {
        LocomotionEnv::amp_dim(self)
    }

    fn amp_states_now(&self) -> Vec<f32> {
        LocomotionEnv::amp_states_now(self)
    }

    fn amp_states(&self) -> &[f32] {
        LocomotionEnv::amp_states(self)
    }

    fn amp_transition_valid(&self) -> Vec<bool> {
        LocomotionEnv::amp_transition_valid(self)
    }

    fn take_metrics(&mut self) -> MetricsAccumulator {
        LocomotionEnv::take_metrics(self)
    }

    fn mass(&self) -> f64 {
        LocomotionEnv::mass(self)
    }

    fn blowups(&self) -> u64 {
        self.worlds.blowups()
    }

    fn joint_names(&self) -> Vec<String> {
        self.worlds.robot.joints.iter().map(|j| j.name.clone()).collect()
    }

    fn foot_names(&self) -> Vec<String> {
        self.worlds.robot.feet.iter().map(|f| f.name.clone()).collect()
    }

    fn passive_joints(&self) -> Vec<usize> {
        self.worlds.robot.joints.iter().enumerate().filter(|(_, j)| !j.actuated).map(|(i, _)| i).collect()
    }

    fn terrain_levels(&self) -> Option<(f64, f64)> {
        let top = self.terrain.as_ref()?.config.levels - 1;
        let n = self.tasks.len().max(1) as f64;
        let mean = self.tasks.iter().map(|t| t.level as f64).sum::<f64>() / n;
        Some((mean, self.tasks.iter().filter(|t| t.level == top).count() as f64 / n))
    }
}
