//! DC motor, gearbox and drive of one wheel module.
//!
//! Electrics: `L·di/dt = V − R·i − kₑ·N·ω` with ω the output (wheel) speed and N the gear
//! ratio. The current is advanced exactly over a step with V and ω held (an exponential toward
//! `(V − kₑNω)/R`), so the step may be longer than the electrical time constant L/R.
//!
//! Mechanics at the output shaft: `τ = N·kₜ·i·η` when motoring (`i·ω ≥ 0`) and `N·kₜ·i/η` when
//! the wheel drives the motor, minus Coulomb `τc·tanh(ω/ωs)` and viscous `b·ω` friction.
//!
//! Supply: the module draws `|i| + idle`, with `|i|` counted negative while the motor brakes
//! (`V·i < 0`, energy flowing back). The electronics' standby current adds to the winding
//! current; on the MX-64 class it is of the order of the running current.

use crate::math::tanh;
use crate::params::{DriveParams, MotorParams};
use crate::Scalar;

/// State and constants of one motor with its drive.
#[derive(Debug, Clone)]
pub struct Motor {
    params: MotorParams,
    drive: DriveParams,
    /// Winding current, A (sign of the torque).
    current_a: Scalar,
    /// Integral of the speed error, rad (servo drive only).
    error_integral_rad: Scalar,
    /// exp(−R·dt/L) for the current step.
    decay: Scalar,
    step_s: Scalar,
    /// `kₑ·N`, V·s/rad at the output shaft.
    back_emf_out: Scalar,
    /// `kₜ·N`, N·m/A at the output shaft (before the gearbox's efficiency).
    torque_out: Scalar,
    /// `1 / R`, S.
    conductance: Scalar,
    /// `1 / ω_s`, s/rad.
    inverse_friction_speed: Scalar,
    /// `1 / η`, the gearbox's factor while the wheel drives the motor.
    inverse_efficiency: Scalar,
}

/// What one motor did over a step, at its end.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorOutput {
    /// Torque delivered to the wheel at the output shaft after gearbox friction, N·m.
    pub torque_nm: Scalar,
    /// Winding current, A.
    pub motor_current_a: Scalar,
    /// Module current drawn: winding current magnitude (negative while braking, when the
    /// drive returns it) plus idle current, A.
    pub current_a: Scalar,
    /// Voltage the drive applied to the winding, V.
    pub motor_voltage_v: Scalar,
}

impl Motor {
    /// A motor at rest, for an internal step of `step_s` seconds.
    pub fn new(params: &MotorParams, drive: &DriveParams, step_s: Scalar) -> Self {
        Self {
            params: params.clone(),
            drive: drive.clone(),
            current_a: 0.0,
            error_integral_rad: 0.0,
            decay: (-params.resistance_ohm * step_s / params.inductance_h).exp(),
            step_s,
            back_emf_out: params.back_emf_constant_v_s_per_rad * params.gear_ratio,
            torque_out: params.torque_constant_nm_per_a * params.gear_ratio,
            conductance: 1.0 / params.resistance_ohm,
            inverse_friction_speed: 1.0 / params.friction_speed_rad_s,
            inverse_efficiency: 1.0 / params.gear_efficiency,
        }
    }

    /// Back-EMF constant referred to the output shaft, V·s/rad.
    #[inline(always)]
    pub fn output_back_emf_v_s_per_rad(&self) -> Scalar {
        self.back_emf_out
    }

    /// Gearbox friction at output speed `speed_rad_s`, N·m (positive opposes positive speed).
    #[inline(always)]
    pub fn friction_nm(&self, speed_rad_s: Scalar) -> Scalar {
        let m = &self.params;
        m.coulomb_friction_nm * tanh(speed_rad_s * self.inverse_friction_speed)
            + m.viscous_friction_nm_s_per_rad * speed_rad_s
    }

    /// The drive's voltage for a commanded and an actual output speed, V, limited to the supply.
    /// Advances the servo's integrator by one step.
    #[inline(always)]
    fn drive_voltage_v(&mut self, command_rad_s: Scalar, speed_rad_s: Scalar) -> Scalar {
        let supply = self.params.supply_voltage_v;
        let feed_forward = self.output_back_emf_v_s_per_rad() * command_rad_s;
        match self.drive {
            DriveParams::Servo {
                speed_kp_v_s_per_rad,
                speed_ki_v_per_rad,
            } => {
                let error = command_rad_s - speed_rad_s;
                let integral = self.error_integral_rad + error * self.step_s;
                let unclamped =
                    feed_forward + speed_kp_v_s_per_rad * error + speed_ki_v_per_rad * integral;
                let voltage = unclamped.clamp(-supply, supply);
                // Anti-windup: keep integrating only while the output is not pinned at the supply.
                if voltage == unclamped {
                    self.error_integral_rad = integral;
                }
                voltage
            }
            DriveParams::Pwm {
                friction_compensation,
            } => {
                let compensation = if friction_compensation {
                    let kt_out = self.params.torque_constant_nm_per_a
                        * self.params.gear_ratio
                        * self.params.gear_efficiency;
                    self.params.resistance_ohm * self.friction_nm(command_rad_s) / kt_out
                } else {
                    0.0
                };
                (feed_forward + compensation).clamp(-supply, supply)
            }
        }
    }

    /// Advance one step: the drive sets the voltage from the command and the present output
    /// speed, the current follows, and the output torque results.
    #[inline(always)]
    pub fn step(&mut self, command_rad_s: Scalar, speed_rad_s: Scalar) -> MotorOutput {
        let voltage = self.drive_voltage_v(command_rad_s, speed_rad_s);
        self.step_voltage(voltage, speed_rad_s)
    }

    /// Advance one step with `voltage` on the winding (an open-loop PWM duty × supply), V.
    #[inline(always)]
    pub fn step_voltage(&mut self, voltage: Scalar, speed_rad_s: Scalar) -> MotorOutput {
        let m = &self.params;
        let steady_a = (voltage - self.back_emf_out * speed_rad_s) * self.conductance;
        self.current_a = steady_a + (self.current_a - steady_a) * self.decay;
        // The module draws the winding current while the drive feeds the motor and returns it
        // while the motor brakes (V·i < 0); the electronics draw their idle current always.
        let drawn_a = if voltage * self.current_a >= 0.0 {
            self.current_a.abs()
        } else {
            -self.current_a.abs()
        };
        MotorOutput {
            torque_nm: self.output_torque_nm(speed_rad_s),
            motor_current_a: self.current_a,
            current_a: drawn_a + m.idle_current_a,
            motor_voltage_v: voltage,
        }
    }

    /// Advance one step with the output off: the winding current decays through the driver's
    /// freewheel path and none is drawn from the supply but the electronics' idle current.
    #[inline(always)]
    pub fn step_off(&mut self, speed_rad_s: Scalar) -> MotorOutput {
        self.current_a *= self.decay;
        self.error_integral_rad = 0.0;
        MotorOutput {
            torque_nm: self.output_torque_nm(speed_rad_s),
            motor_current_a: self.current_a,
            current_a: self.params.idle_current_a,
            motor_voltage_v: 0.0,
        }
    }

    /// Torque at the output shaft for the present current and speed, N·m.
    #[inline(always)]
    fn output_torque_nm(&self, speed_rad_s: Scalar) -> Scalar {
        let m = &self.params;
        let electromagnetic = self.torque_out * self.current_a;
        let through_gear = if self.current_a * speed_rad_s >= 0.0 {
            electromagnetic * m.gear_efficiency
        } else {
            electromagnetic * self.inverse_efficiency
        };
        through_gear - self.friction_nm(speed_rad_s)
    }

    /// Winding current, A.
    pub fn current_a(&self) -> Scalar {
        self.current_a
    }
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;

    use super::*;
    use crate::Params;

    fn mx64() -> (MotorParams, DriveParams) {
        let p = Params::builtin("diff2").unwrap();
        (p.motor, p.drive)
    }

    #[test]
    fn stalled_motor_draws_u_over_r_and_gives_rated_stall_torque() {
        let (m, _) = mx64();
        let mut motor = Motor::new(
            &m,
            &DriveParams::Pwm {
                friction_compensation: false,
            },
            0.001,
        );
        // Drive at full supply with the shaft held: command a speed whose feed-forward is 12 V.
        let command = m.supply_voltage_v / (m.back_emf_constant_v_s_per_rad * m.gear_ratio);
        let mut out = MotorOutput::default();
        for _ in 0..100 {
            out = motor.step(command, 0.0);
        }
        assert_relative_eq!(out.motor_current_a, 12.0 / 2.9, max_relative = 1e-9);
        assert_relative_eq!(
            out.current_a,
            12.0 / 2.9 + m.idle_current_a,
            max_relative = 1e-9
        );
        // ROBOTIS: stall 6.0 N·m at 4.1 A; 0.91·200·0.008·(12/2.9) = 6.025 N·m (no friction at ω = 0).
        assert_relative_eq!(
            out.torque_nm,
            0.91 * 200.0 * 0.008 * 12.0 / 2.9,
            max_relative = 1e-9
        );
    }

    #[test]
    fn current_settles_exactly_with_the_electrical_time_constant() {
        let (m, _) = mx64();
        let mut motor = Motor::new(
            &m,
            &DriveParams::Pwm {
                friction_compensation: false,
            },
            1e-5,
        );
        let command = 6.0 / (m.back_emf_constant_v_s_per_rad * m.gear_ratio);
        let tau_s = m.inductance_h / m.resistance_ohm;
        let steps = (tau_s / 1e-5).round() as usize;
        for _ in 0..steps {
            motor.step(command, 0.0);
        }
        // After one time constant: (1 − 1/e) of the final 6 V / 2.9 Ω.
        let t = steps as f64 * 1e-5;
        assert_relative_eq!(
            motor.current_a(),
            6.0 / 2.9 * (1.0 - (-t / tau_s).exp()),
            max_relative = 1e-9
        );
    }

    #[test]
    fn servo_holds_speed_against_friction_with_the_matching_current() {
        let (m, drive) = mx64();
        let mut motor = Motor::new(&m, &drive, 0.001);
        // The motor spins a free wheel of 0.02 kg·m² with no load but its own friction.
        let (speed, inertia_kg_m2) = (4.0, 0.02);
        let mut actual = 0.0;
        let mut out = MotorOutput::default();
        for _ in 0..5000 {
            out = motor.step(speed, actual);
            actual += out.torque_nm / inertia_kg_m2 * 0.001;
        }
        assert_relative_eq!(actual, speed, max_relative = 1e-6);
        // The integrator settles where torque is zero: N·kt·η·i = friction.
        let friction = 0.09 * (speed / 0.01f64).tanh() + 0.02 * speed;
        assert_relative_eq!(
            out.motor_current_a,
            friction / (200.0 * 0.008 * 0.91),
            max_relative = 1e-6
        );
        assert!(out.torque_nm.abs() < 1e-6, "torque {}", out.torque_nm);
    }

    #[test]
    fn voltage_never_exceeds_the_supply() {
        let (m, drive) = mx64();
        let mut motor = Motor::new(&m, &drive, 0.001);
        for _ in 0..100 {
            let out = motor.step(50.0, 0.0);
            assert!(out.motor_voltage_v.abs() <= 12.0);
        }
    }
}
