//! Energy and tracking metrics (docs/study.md): mechanical power in three variants,
//! Cost of Transport with the measured speed, velocity errors per axis, contacts, ξ.

use sim::ServoStep;
pub use sim::worlds::Power;

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.81;

/// What one world measured over one control step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepMetrics {
    /// Mean mechanical power over the step's physics steps, W.
    pub power: Power,
    /// Measured planar speed of the base, ‖v_xy‖ (world frame), m/s.
    pub speed_xy: f64,
    /// Measured minus commanded: v_x, v_y (base frame), roll rate, pitch rate (against 0),
    /// yaw rate (against the command).
    pub velocity_error: [f64; 5],
    /// Planar speed error against the commanded planar speed, m/s.
    pub speed_error: f64,
    /// The command the step was rewarded against (v_x, v_y, yaw rate), and the base's
    /// measured linear and angular velocity in its own frame at the step's end.
    pub command: [f64; 3],
    pub base_lin_vel: [f64; 3],
    pub base_ang_vel: [f64; 3],
    /// Per foot: in contact with the ground; ξ (NaN when the IMF was not computed).
    pub contact: Vec<bool>,
    pub xi: Vec<f64>,
    /// |τ| of each actuator at the step's end, N·m.
    pub torque_abs: Vec<f64>,
    /// The servos' electrical power and torque–speed envelope over the step (`sim::servo`).
    pub servo: ServoStep,
}

/// Running means over steps (and worlds) for CoT and RMSE.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MetricsAccumulator {
    pub steps: u64,
    sum_power: Power,
    sum_speed: f64,
    sum_sq_error: [f64; 5],
    sum_sq_speed_error: f64,
}

impl MetricsAccumulator {
    pub fn add(&mut self, m: &StepMetrics) {
        self.steps += 1;
        self.sum_power.abs += m.power.abs;
        self.sum_power.positive += m.power.positive;
        self.sum_power.signed += m.power.signed;
        self.sum_speed += m.speed_xy;
        for (s, e) in self.sum_sq_error.iter_mut().zip(m.velocity_error) {
            *s += e * e;
        }
        self.sum_sq_speed_error += m.speed_error * m.speed_error;
    }

    /// Mean power of each variant, W.
    pub fn mean_power(&self) -> Power {
        let n = self.steps.max(1) as f64;
        Power {
            abs: self.sum_power.abs / n,
            positive: self.sum_power.positive / n,
            signed: self.sum_power.signed / n,
        }
    }

    /// Mean measured planar speed, m/s.
    pub fn mean_speed(&self) -> f64 {
        self.sum_speed / self.steps.max(1) as f64
    }

    /// `CoT = mean(P) / (m g mean(‖v_xy‖))` with the primary power Σ|τ q̇| (NaN at zero speed).
    pub fn cost_of_transport(&self, mass: f64) -> f64 {
        cost_of_transport(self.mean_power().abs, mass, self.mean_speed())
    }

    /// RMSE of v_x, v_y, roll rate, pitch rate, yaw rate.
    pub fn velocity_rmse(&self) -> [f64; 5] {
        let n = self.steps.max(1) as f64;
        self.sum_sq_error.map(|s| (s / n).sqrt())
    }

    /// RMSE of the planar speed.
    pub fn speed_rmse(&self) -> f64 {
        (self.sum_sq_speed_error / self.steps.max(1) as f64).sqrt()
    }
}

/// `CoT = P / (m g v)`; NaN when the speed is not positive.
pub fn cost_of_transport(power: f64, mass: f64, speed: f64) -> f64 {
    if speed > 0.0 { power / (mass * GRAVITY * speed) } else { f64::NAN }
}
