//! The servos' electrical side: a DC-motor model of a geared servo from its datasheet's two
//! points (stall and no load), seen at the output shaft. It turns each physics step's joint
//! torque and speed into the power the supply delivers, and says whether the servo can give
//! that torque at that speed at all (its torque–speed envelope).
//!
//! The model (`../shared/notes/servo-and-actuators.md`; ROBOTIS e-manual, XH540-W270):
//! - current from torque through the output-side torque constant k_t = τ_s / I_s;
//! - winding resistance R = V / I_s (at stall the whole supply drops across it);
//! - back-EMF constant k_e = V / ω₀ from the no-load speed (no current at no load).
//!
//! So the terminal voltage a torque τ at speed ω needs is U = R τ / k_t + k_e ω, the supply
//! delivers P = U I = I² R + (k_e / k_t) τ ω, and the envelope |U| ≤ V is the linear
//! torque–speed line τ_s (−1 − ω/ω₀) ≤ τ ≤ τ_s (1 − ω/ω₀) (IsaacLab's `DCMotor` with its
//! effort limit at the stall torque). The datasheet's k_t is measured at the output, after
//! the gearbox: k_t / k_e (0.69 at 12 V) is the gear train's efficiency as the datasheet
//! measures it, applied symmetrically (braking returns power through the same line, which is
//! optimistic for a geared servo); the no-load current (friction at speed) is not modelled,
//! as the line through the two points has none. Regenerated power is not credited by default
//! (`regeneration = false`): a step whose U I is negative costs the supply nothing, as a
//! servo's driver does not return energy to the battery.

use serde::{Deserialize, Serialize};

/// A servo's datasheet: supply voltage, stall torque and current, no-load speed. The default
/// is the husky's Dynamixel XH540-W270 at 12 V, its recommended supply (9.9 N·m, 4.9 A,
/// 39 rpm); at 14.8 V it is 11.7 N·m, 5.9 A, 46 rpm; at 11.1 V 9.2 N·m, 4.5 A, 36 rpm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServoConfig {
    /// Supply voltage V, volts.
    pub supply_voltage: f64,
    /// Stall torque τ_s at the output, N·m, and stall current I_s, A.
    pub stall_torque: f64,
    pub stall_current: f64,
    /// No-load speed ω₀ at the output, rad/s.
    pub no_load_speed: f64,
    /// Credit negative electrical power (energy returned to the supply).
    pub regeneration: bool,
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self {
            supply_voltage: 12.0,
            stall_torque: 9.9,
            stall_current: 4.9,
            no_load_speed: rpm(39.0),
            regeneration: false,
        }
    }
}

/// Revolutions per minute in rad/s.
pub fn rpm(r: f64) -> f64 {
    r * std::f64::consts::TAU / 60.0
}

/// How the servo torque is limited: at a constant ±`sim.torque_limit` (the paper's and
/// legged_gym's ideal joint), or also by the servo's torque–speed line (IsaacLab `DCMotor`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Actuator {
    #[default]
    Ideal,
    DcMotor,
}

impl Actuator {
    pub fn is_ideal(&self) -> bool {
        *self == Actuator::Ideal
    }
}

/// What the supply delivers to one servo over one physics step, W.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ServoPower {
    /// U I, or max(U I, 0) without regeneration.
    pub electrical: f64,
    /// The part of `electrical` that heats the winding: I² R, less where the braking joint
    /// itself supplies it (never more than `electrical`).
    pub copper: f64,
}

impl ServoConfig {
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    pub fn validate(&self) -> Result<(), crate::SimError> {
        for (name, v) in [
            ("supply_voltage", self.supply_voltage),
            ("stall_torque", self.stall_torque),
            ("stall_current", self.stall_current),
            ("no_load_speed", self.no_load_speed),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::SimError::Config(format!("sim.servo.{name} = {v} must be > 0")));
            }
        }
        let d = Self::default();
        let datasheet = (self.stall_torque, self.stall_current, self.no_load_speed);
        if self.supply_voltage != d.supply_voltage
            && datasheet == (d.stall_torque, d.stall_current, d.no_load_speed)
        {
            // The other figures are the default's 12 V ones: the model would be a 12 V servo
            // driven at another voltage (its winding resistance V / I_s wrong), silently.
            return Err(crate::SimError::Config(format!(
                "sim.servo.supply_voltage = {} with the 12 V datasheet figures (stall_torque, stall_current, no_load_speed): give the servo's figures at that voltage too (XH540-W270 at 14.8 V: 11.7 N·m, 5.9 A, 46 rpm = {:.4} rad/s; at 11.1 V: 9.2 N·m, 4.5 A, 36 rpm = {:.4} rad/s)",
                self.supply_voltage,
                rpm(46.0),
                rpm(36.0)
            )));
        }
        Ok(())
    }

    /// k_t = τ_s / I_s, N·m/A at the output.
    pub fn torque_constant(&self) -> f64 {
        self.stall_torque / self.stall_current
    }

    /// R = V / I_s, ohms.
    pub fn resistance(&self) -> f64 {
        self.supply_voltage / self.stall_current
    }

    /// k_e = V / ω₀, V·s/rad at the output.
    pub fn back_emf_constant(&self) -> f64 {
        self.supply_voltage / self.no_load_speed
    }

    /// The supply's power for torque `tau` (N·m) at joint speed `omega` (rad/s).
    pub fn power(&self, tau: f64, omega: f64) -> ServoPower {
        let current = tau / self.torque_constant();
        let copper = current * current * self.resistance();
        let ui = copper + self.back_emf_constant() * omega * current;
        let electrical = if self.regeneration { ui } else { ui.max(0.0) };
        ServoPower { electrical, copper: copper.min(electrical.max(0.0)) }
    }

    /// The torques the servo can give at speed `omega`: τ_s (−1 − ω/ω₀) to τ_s (1 − ω/ω₀)
    /// (IsaacLab `DCMotor`, saturation effort τ_s, velocity limit ω₀).
    pub fn torque_range(&self, omega: f64) -> (f64, f64) {
        let s = omega / self.no_load_speed;
        (self.stall_torque * (-1.0 - s), self.stall_torque * (1.0 - s))
    }

    /// IsaacLab's `DCMotor` clipping range at joint speed `omega`: the torque–speed line
    /// capped at ±`effort_limit`, the speed first clipped to ±ω₀ (1 + effort_limit / τ_s)
    /// (`isaaclab/actuators/actuator_pd.py`, saturation effort τ_s, velocity limit ω₀).
    pub fn dc_motor_limits(&self, omega: f64, effort_limit: f64) -> (f64, f64) {
        let w_max = self.no_load_speed * (1.0 + effort_limit / self.stall_torque);
        let (lo, hi) = self.torque_range(omega.clamp(-w_max, w_max));
        (lo.max(-effort_limit), hi.min(effort_limit))
    }

    /// Whether `tau` at `omega` lies inside the torque–speed envelope (|U| ≤ V).
    pub fn within_envelope(&self, tau: f64, omega: f64) -> bool {
        let (lo, hi) = self.torque_range(omega);
        (lo..=hi).contains(&tau)
    }
}

/// One world's servos over one control step: the supply's mean power over its physics steps,
/// and per actuator how many of those steps lay outside the envelope and the largest |q̇|.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ServoStep {
    pub power: ServoPower,
    pub outside_envelope: Vec<u32>,
    pub peak_speed: Vec<f64>,
    /// Physics steps in this control step.
    pub samples: u32,
}

impl ServoStep {
    pub fn new(actuators: usize) -> Self {
        Self { outside_envelope: vec![0; actuators], peak_speed: vec![0.0; actuators], ..Default::default() }
    }

    pub fn clear(&mut self) {
        self.power = ServoPower::default();
        self.outside_envelope.fill(0);
        self.peak_speed.fill(0.0);
        self.samples = 0;
    }

    /// Adds one physics step: `torques` per actuator, `speeds` their joints' velocities.
    pub fn add(&mut self, servo: &ServoConfig, torques: &[f64], speeds: impl Iterator<Item = f64>) {
        self.samples += 1;
        for (a, (&tau, omega)) in torques.iter().zip(speeds).enumerate() {
            let p = servo.power(tau, omega);
            self.power.electrical += p.electrical;
            self.power.copper += p.copper;
            self.outside_envelope[a] += u32::from(!servo.within_envelope(tau, omega));
            self.peak_speed[a] = self.peak_speed[a].max(omega.abs());
        }
    }

    /// Turns the sums of `add` into means over the physics steps.
    pub fn finish(&mut self) {
        let n = f64::from(self.samples.max(1));
        self.power.electrical /= n;
        self.power.copper /= n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_datasheet_points_come_back() {
        let s = ServoConfig::default();
        // Stall: the whole supply across the winding, V I_s, all of it copper loss.
        let stall = s.power(s.stall_torque, 0.0);
        assert!((stall.electrical - 12.0 * 4.9).abs() < 1e-12);
        assert!((stall.copper - stall.electrical).abs() < 1e-12);
        assert!(s.within_envelope(s.stall_torque, 0.0) && !s.within_envelope(s.stall_torque * 1.001, 0.0));
        // No load: no current, no copper loss, no power at ω₀; the envelope's corner.
        let free = s.power(0.0, s.no_load_speed);
        assert_eq!(free, ServoPower::default());
        assert!(s.within_envelope(0.0, s.no_load_speed) && !s.within_envelope(0.0, s.no_load_speed * 1.01));
        assert!(
            s.within_envelope(0.0, -s.no_load_speed) && !s.within_envelope(0.01, -s.no_load_speed * 1.01)
        );
    }

    #[test]
    fn a_hand_computed_point() {
        // 12 V, 9.9 N·m, 4.9 A, ω₀ = 39 rpm = 4.0841 rad/s; 3 N·m at 2 rad/s:
        // I = 3 / 2.020408 = 1.484848 A, I²R = 2.204775 · 2.448980 = 5.399449 W,
        // k_e ω I = (12 / 4.084070) · 2 · 1.484848 = 2.938243 · 2.969697 = 8.725698 W,
        // so U I = 14.125147 W.
        let s = ServoConfig::default();
        let p = s.power(3.0, 2.0);
        assert!((p.electrical - 14.125147).abs() < 1e-5, "{p:?}");
        assert!((p.copper - 5.399449).abs() < 1e-5, "{p:?}");
        // Braking (τ ω < 0) strongly enough: U I < 0, which costs nothing without regeneration.
        let b = s.power(1.0, -3.0);
        let ui = (1.0 / s.torque_constant()).powi(2) * s.resistance()
            - s.back_emf_constant() * 3.0 / s.torque_constant();
        assert!(ui < 0.0 && b == ServoPower::default());
        let regen = ServoConfig { regeneration: true, ..s }.power(1.0, -3.0);
        assert!((regen.electrical - ui).abs() < 1e-12 && regen.copper == 0.0);
        // The envelope is |U| ≤ V: the torque–speed line at 2 rad/s ends at τ_s (1 − 2/ω₀).
        let hi = s.torque_range(2.0).1;
        let u = |tau: f64| s.resistance() * tau / s.torque_constant() + s.back_emf_constant() * 2.0;
        assert!((u(hi) - s.supply_voltage).abs() < 1e-12);
    }

    #[test]
    fn the_dc_motor_range_is_isaaclabs() {
        let s = ServoConfig::default();
        let w0 = s.no_load_speed;
        // At rest: ±τ_s, under the effort limit; the limit caps where the line exceeds it.
        assert_eq!(s.dc_motor_limits(0.0, 10.6), (-9.9, 9.9));
        assert_eq!(s.dc_motor_limits(0.0, 5.0), (-5.0, 5.0));
        // Half the no-load speed forward: τ_s / 2 forward, the full effort backward.
        let (lo, hi) = s.dc_motor_limits(0.5 * w0, 10.6);
        assert!((hi - 4.95).abs() < 1e-12 && lo == -10.6);
        // Far past the no-load speed the speed is clipped at ω₀ (1 + 10.6 / 9.9) first.
        let (lo, hi) = s.dc_motor_limits(100.0 * w0, 10.6);
        assert!((hi - 9.9 * (1.0 - (1.0 + 10.6 / 9.9))).abs() < 1e-12 && lo == -10.6, "{lo} {hi}");
    }

    #[test]
    fn a_step_averages_its_physics_steps() {
        let s = ServoConfig::default();
        let mut step = ServoStep::new(2);
        step.add(&s, &[3.0, 0.0], [2.0, 5.0].into_iter());
        step.add(&s, &[3.0, 0.0], [2.0, -1.0].into_iter());
        step.finish();
        assert!((step.power.electrical - s.power(3.0, 2.0).electrical).abs() < 1e-12);
        assert_eq!(step.outside_envelope, vec![0, 1]);
        assert_eq!(step.peak_speed, vec![2.0, 5.0]);
        assert_eq!(step.samples, 2);
    }
}
