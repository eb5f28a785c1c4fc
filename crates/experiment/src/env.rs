//! Where the task meets the learner (IsaacLab's `RslRlVecEnvWrapper` in one file): the
//! locomotion environment as the learner's `VecEnv` and `TrainEnv`, its extras as plain
//! numbers, and the reference motion as the discriminator's `ExpertSource`.

use learn::env::{EnergyLog, ExpertSource, Step, TrainEnv, VecEnv, WorldExtras};
use motion::MotionLibrary;
use rand_chacha::ChaCha8Rng;
use std::ops::{Deref, DerefMut};
use task::LocomotionEnv;

/// The locomotion environment as the learner sees it; derefs to the environment itself.
pub struct TaskEnv(pub LocomotionEnv);

impl Deref for TaskEnv {
    type Target = LocomotionEnv;
    fn deref(&self) -> &LocomotionEnv {
        &self.0
    }
}

impl DerefMut for TaskEnv {
    fn deref_mut(&mut self) -> &mut LocomotionEnv {
        &mut self.0
    }
}

impl VecEnv for TaskEnv {
    fn num_envs(&self) -> usize {
        self.0.num_envs()
    }
    fn num_obs(&self) -> usize {
        self.0.num_obs()
    }
    fn num_actions(&self) -> usize {
        self.0.num_actions()
    }
    fn observations(&self) -> &[f32] {
        self.0.observations()
    }
    fn step(&mut self, actions: &[f32]) -> Step<'_> {
        self.0.step(actions);
        let e = &self.0;
        Step { obs: e.observations(), rewards: e.rewards(), dones: e.dones(), timeouts: e.timeouts() }
    }
}

impl TrainEnv for TaskEnv {
    fn reward_names(&self) -> Vec<String> {
        self.0.reward_names().iter().map(|s| s.to_string()).collect()
    }

    fn critic_observations(&self) -> Option<&[f32]> {
        self.0.critic_observations()
    }

    fn world_extras(&self, i: usize) -> WorldExtras<'_> {
        let t = &self.0.tasks[i];
        WorldExtras {
            per_term: &t.per_term,
            finished: t.finished.as_ref().map(|(sums, len)| (sums.as_slice(), *len)),
            xi: &t.metrics.xi,
        }
    }

    fn control_dt(&self) -> f64 {
        self.0.cfg.sim.control_dt()
    }

    fn rewards_scaled_by_dt(&self) -> bool {
        self.0.cfg.rewards.scale_by_dt
    }

    fn amp_dim(&self) -> usize {
        self.0.amp_dim()
    }

    fn amp_states_now(&self) -> Vec<f32> {
        self.0.amp_states_now()
    }

    fn amp_states(&self) -> &[f32] {
        self.0.amp_states()
    }

    fn amp_transition_valid(&self) -> Vec<bool> {
        self.0.amp_transition_valid()
    }

    fn take_energy(&mut self) -> EnergyLog {
        let m = self.0.take_metrics();
        EnergyLog { cost_of_transport: m.cost_of_transport(self.0.mass()), mean_speed: m.mean_speed() }
    }

    fn blowups(&self) -> u64 {
        self.0.worlds.blowups()
    }

    fn num_joints(&self) -> usize {
        self.0.worlds.robot.joints.len()
    }

    fn passive_joints(&self) -> Vec<usize> {
        let joints = &self.0.worlds.robot.joints;
        joints.iter().enumerate().filter(|(_, j)| !j.actuated).map(|(i, _)| i).collect()
    }

    fn terrain_levels(&self) -> Option<(f64, f64)> {
        let e = &self.0;
        let top = e.terrain.as_ref()?.config.levels - 1;
        let n = e.tasks.len().max(1) as f64;
        let mean = e.tasks.iter().map(|t| t.level as f64).sum::<f64>() / n;
        Some((mean, e.tasks.iter().filter(|t| t.level == top).count() as f64 / n))
    }

    fn curriculum_levels(&self) -> Vec<usize> {
        self.0.curriculum_levels()
    }

    fn restore_curriculum_levels(&mut self, levels: &[usize]) -> bool {
        self.0.restore_curriculum_levels(levels)
    }
}

/// The reference motion clips as the discriminator's source of expert transitions.
pub struct Experts(pub MotionLibrary);

impl Experts {
    /// The clips of `paths`, their columns matched to the environment's joints and feet.
    pub fn load(paths: &[std::path::PathBuf], env: &LocomotionEnv) -> Result<Self, motion::MotionError> {
        let robot = &env.worlds.robot;
        let joints: Vec<String> = robot.joints.iter().map(|j| j.name.clone()).collect();
        let feet: Vec<String> = robot.feet.iter().map(|f| f.name.clone()).collect();
        MotionLibrary::load(paths, &joints, &feet).map(Self)
    }
}

impl ExpertSource for Experts {
    fn sample_pairs(&mut self, n: usize, dt: f64, rng: &mut ChaCha8Rng, out: &mut Vec<f32>) {
        self.0.sample_pairs(n, dt, rng, out);
    }
}
