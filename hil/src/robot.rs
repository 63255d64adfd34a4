//! The robot as a state you step: body, wheels and motors of one configuration, advanced one
//! internal step at a time under a [`WheelDrive`] per wheel.
//!
//! [`Simulator`](crate::Simulator) drives it along a trajectory; the mock robot
//! ([`crate::mock_robot`]) drives it with whatever the mock drive modules are told. Both run
//! the same equations, so the mock rig's "real robot" differs from the replayed model only by
//! its parameters and the knobs it adds.

use crate::dynamics::Body;
use crate::kinematics::{Kinematics, Twist};
use crate::motor::{Motor, MotorOutput};
use crate::params::Params;
use crate::{HilError, Result, Scalar};

/// What one wheel's drive does for a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WheelDrive {
    /// Hold this output (wheel) speed, rad/s, with the configuration's drive (servo loop or
    /// feed-forward PWM).
    Speed(Scalar),
    /// Apply this voltage to the winding, V (a PWM duty × supply), limited to the supply.
    Voltage(Scalar),
    /// Output off: the winding is open and its current decays.
    Off,
}

/// The state of one robot. See the module docs.
#[derive(Debug, Clone)]
pub struct Robot {
    name: String,
    kinematics: Kinematics,
    body: Body,
    motors: Vec<Motor>,
    step_s: Scalar,
    supply_v: Scalar,
    time_s: Scalar,
    twist_body: Twist,
    pose_world: Twist,
    /// `(sin, cos)` of the heading, turned with each step rather than recomputed from the yaw
    /// (a `sin_cos` per step was a twentieth of it).
    heading_sin_cos: (Scalar, Scalar),
    /// Twist and pose at the start of the last step (what the step's outputs belong to).
    sampled_twist: Twist,
    sampled_pose: Twist,
    speeds: Vec<Scalar>,
    outputs: Vec<MotorOutput>,
    ground_torques: Vec<Scalar>,
    /// Each wheel's rolling-resistance torque over the step, N·m.
    rolling_torques: Vec<Scalar>,
}

impl Robot {
    /// A robot of `params` at rest at the origin.
    pub fn new(params: &Params) -> Result<Self> {
        let kinematics = Kinematics::new(params)?;
        let body = Body::new(params, &kinematics)?;
        let n = kinematics.wheel_count();
        let step_s = params.simulation.step_s;
        Ok(Robot {
            name: params.name.clone(),
            motors: (0..n)
                .map(|_| Motor::new(&params.motor, &params.drive, step_s))
                .collect(),
            kinematics,
            body,
            step_s,
            supply_v: params.motor.supply_voltage_v,
            time_s: 0.0,
            twist_body: Twist::zeros(),
            pose_world: Twist::zeros(),
            heading_sin_cos: (0.0, 1.0),
            sampled_twist: Twist::zeros(),
            sampled_pose: Twist::zeros(),
            speeds: vec![0.0; n],
            outputs: vec![MotorOutput::default(); n],
            ground_torques: vec![0.0; n],
            rolling_torques: vec![0.0; n],
        })
    }

    /// The configuration's kinematics.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kinematics
    }

    /// The internal step, s.
    pub fn step_s(&self) -> Scalar {
        self.step_s
    }

    /// Time stepped so far, s.
    pub fn time_s(&self) -> Scalar {
        self.time_s
    }

    /// Number of wheels.
    pub fn wheel_count(&self) -> usize {
        self.motors.len()
    }

    /// Each motor's output over the last step.
    pub fn outputs(&self) -> &[MotorOutput] {
        &self.outputs
    }

    /// Each wheel's speed at the start of the last step, rad/s.
    pub fn wheel_speeds_rad_s(&self) -> &[Scalar] {
        &self.speeds
    }

    /// Body twist at the start of the last step.
    pub fn sampled_twist_body(&self) -> Twist {
        self.sampled_twist
    }

    /// World pose `(x m, y m, yaw rad)` at the start of the last step.
    pub fn sampled_pose_world(&self) -> Twist {
        self.sampled_pose
    }

    /// Body twist now.
    pub fn twist_body(&self) -> Twist {
        self.twist_body
    }

    /// World pose now.
    pub fn pose_world(&self) -> Twist {
        self.pose_world
    }

    /// Advance one internal step with `drives` (one per wheel; missing ones are off).
    pub fn step(&mut self, drives: &[WheelDrive]) -> Result<()> {
        let n = self.motors.len();
        self.sampled_twist = self.twist_body;
        self.sampled_pose = self.pose_world;
        self.kinematics
            .inverse_into(&self.twist_body, &mut self.speeds);
        let mut force = self.body.ground_load_into(
            &self.kinematics,
            &self.twist_body,
            &self.speeds,
            &mut self.ground_torques,
        );
        // The rolling resistance in a loop of its own: its iterations are short and independent,
        // so the processor overlaps their `tanh`s rather than waiting for each in turn inside
        // the long iteration below.
        for (i, (torque, &speed)) in self
            .rolling_torques
            .iter_mut()
            .zip(&self.speeds)
            .enumerate()
        {
            *torque = self.body.rolling_torque_nm(i, speed);
        }
        for i in 0..n {
            let speed = self.speeds[i];
            self.outputs[i] = match drives.get(i).copied().unwrap_or(WheelDrive::Off) {
                WheelDrive::Speed(command) => self.motors[i].step(command, speed),
                WheelDrive::Voltage(v) => {
                    let v = v.clamp(-self.supply_v, self.supply_v);
                    self.motors[i].step_voltage(v, speed)
                }
                WheelDrive::Off => self.motors[i].step_off(speed),
            };
            let wheel_torque =
                self.outputs[i].torque_nm - self.rolling_torques[i] + self.ground_torques[i];
            force += self.kinematics.inverse_rows()[i] * wheel_torque;
        }
        force -= self.body.bias_wrench(&self.twist_body);
        self.twist_body += self.body.acceleration(&force) * self.step_s;
        // Semi-implicit Euler: the pose moves with the updated twist.
        let (s, c) = self.heading_sin_cos;
        self.pose_world += Twist::new(
            c * self.twist_body.x - s * self.twist_body.y,
            s * self.twist_body.x + c * self.twist_body.y,
            self.twist_body.z,
        ) * self.step_s;
        self.heading_sin_cos = turned(self.heading_sin_cos, self.twist_body.z * self.step_s);
        if !self.twist_body.iter().all(|v| v.is_finite()) {
            return Err(HilError::Diverged {
                configuration: self.name.clone(),
                time_s: self.time_s,
                step_s: self.step_s,
            });
        }
        self.time_s += self.step_s;
        Ok(())
    }
}

/// `(sin, cos)` of a heading turned by `d` rad: the sum formulas with `d`'s own sine and cosine,
/// by their series for the small turns of one step (the terms left out are below 10⁻¹⁷ of
/// them for |d| < 0.01), else from `sin_cos`. The pair is scaled back to unit length, so that
/// rounding does not grow it over millions of steps.
#[inline]
fn turned((s, c): (Scalar, Scalar), d: Scalar) -> (Scalar, Scalar) {
    let (sd, cd) = if d.abs() < 0.01 {
        let d2 = d * d;
        // Products by the reciprocals: the compiler keeps a division by a constant a division.
        (
            d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0)))),
            1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0))),
        )
    } else {
        d.sin_cos()
    };
    let (s1, c1) = (s * cd + c * sd, c * cd - s * sd);
    // One Newton step towards unit length: 1/|v| ≈ (3 − |v|²)/2 near 1.
    let k = 0.5 * (3.0 - (s1 * s1 + c1 * c1));
    (s1 * k, c1 * k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heading_turned_step_by_step_is_the_sine_and_cosine_of_the_sum() {
        let mut h = (0.0, 1.0);
        let mut yaw: Scalar = 0.0;
        // 100 000 steps of 1 ms at 1.3 rad/s, then some large turns.
        for _ in 0..100_000 {
            h = turned(h, 1.3e-3);
            yaw += 1.3e-3;
        }
        for d in [0.5, -2.0, 0.02] {
            h = turned(h, d);
            yaw += d;
        }
        let (s, c) = yaw.sin_cos();
        assert!(
            (h.0 - s).abs() < 1e-10 && (h.1 - c).abs() < 1e-10,
            "{h:?} vs {s} {c}"
        );
        assert!((h.0 * h.0 + h.1 * h.1 - 1.0).abs() < 1e-15);
    }
}
