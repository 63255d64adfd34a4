//! The robot as a state you step: body, wheels and motors of one configuration, advanced one
//! internal step at a time under a [`WheelDrive`] per wheel.
//!
//! [`Simulator`](crate::Simulator) drives it along a trajectory; the mock robot
//! ([`crate::mock_robot`]) drives it with whatever the mock drive modules are told. Both run
//! the same equations, so the mock rig's "real robot" differs from the replayed model only by
//! its parameters and the knobs it adds.

use crate::dynamics::{Body, Contact};
use crate::kinematics::{Kinematics, Twist};
use crate::motor::{Motor, MotorOutput};
use crate::params::{Params, MAX_WHEELS, TOO_MANY_WHEELS};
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
    wheels: WheelSet,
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
}

/// Each wheel's constants and state in arrays of a size fixed at compile time.
///
/// Why arrays and not `Vec`s: the step writes each motor's output and reads the next wheel's
/// constants; through a `Vec` the compiler cannot tell the two apart, so it reloaded every
/// pointer and value after each store (a third of the step). Held by value behind one
/// `&mut`, every field is known distinct, the loops are unrolled, and the bounds checks go.
#[derive(Debug, Clone)]
struct Wheels<const N: usize> {
    /// Wheels in use; the ones past it (when `N` is [`MAX_WHEELS`]) are padding: a zero
    /// Jacobian row, no friction, never driven, so they stay at rest and push nothing.
    count: usize,
    /// Jacobian rows: wheel speed = row · body twist.
    rows: [Twist; N],
    motors: [Motor; N],
    contacts: [Contact; N],
    /// Each wheel's rolling torque at full slip, N·m.
    rolling_full_nm: [Scalar; N],
    /// Each wheel's speed at the start of the last step, rad/s.
    speeds: [Scalar; N],
    /// Each motor's output over the last step.
    outputs: [MotorOutput; N],
}

impl<const N: usize> Wheels<N> {
    fn new(params: &Params, kinematics: &Kinematics, body: &Body) -> Self {
        let count = kinematics.wheel_count().min(N);
        let rows = kinematics.inverse_rows();
        let step_s = params.simulation.step_s;
        Wheels {
            count,
            rows: std::array::from_fn(|i| rows.get(i).copied().unwrap_or_else(Twist::zeros)),
            motors: std::array::from_fn(|i| Motor::new(&params.motor_of(i), &params.drive, step_s)),
            contacts: std::array::from_fn(|i| {
                if i < count {
                    body.contact(i)
                } else {
                    Contact::NONE
                }
            }),
            rolling_full_nm: std::array::from_fn(|i| {
                if i < count {
                    body.rolling_torque_full_nm(i)
                } else {
                    0.0
                }
            }),
            speeds: [0.0; N],
            outputs: [MotorOutput::default(); N],
        }
    }

    /// One step of every wheel at body twist `twist_body`: the wheels' speeds, the ground's
    /// loads, each motor under its drive. Returns the generalised force of the ground and the
    /// wheels on the body (the casters' and the bias wrench are the caller's).
    #[inline(always)]
    fn step(
        &mut self,
        body: &Body,
        twist_body: &Twist,
        drives: &[WheelDrive],
        supply_v: Scalar,
    ) -> Twist {
        for (speed, row) in self.speeds.iter_mut().zip(&self.rows) {
            *speed = row.dot(twist_body);
        }
        let inverse_slip = body.inverse_slip_s_m();
        let mut force = Twist::zeros();
        let ground_torques: [Scalar; N] = std::array::from_fn(|i| {
            let (on_body, on_wheel) =
                self.contacts[i].load(twist_body, self.speeds[i], inverse_slip);
            force += on_body;
            on_wheel
        });
        body.add_caster_wrench(twist_body, &mut force);
        // The rolling resistance in a loop of its own: its iterations are short and independent,
        // so the processor overlaps their `tanh`s rather than waiting for each in turn inside
        // the long iteration below.
        let rolling_torques: [Scalar; N] = std::array::from_fn(|i| {
            body.rolling_torque_of(self.rolling_full_nm[i], self.speeds[i])
        });
        for i in 0..N {
            let speed = self.speeds[i];
            let drive = if i < self.count {
                drives.get(i).copied().unwrap_or(WheelDrive::Off)
            } else {
                WheelDrive::Off
            };
            self.outputs[i] = match drive {
                WheelDrive::Speed(command) => self.motors[i].step(command, speed),
                WheelDrive::Voltage(v) => {
                    let v = v.clamp(-supply_v, supply_v);
                    self.motors[i].step_voltage(v, speed)
                }
                WheelDrive::Off => self.motors[i].step_off(speed),
            };
            let wheel_torque = self.outputs[i].torque_nm - rolling_torques[i] + ground_torques[i];
            force += self.rows[i] * wheel_torque;
        }
        force
    }
}

/// The wheels of a configuration, in the step of its size.
#[derive(Debug, Clone)]
enum WheelSet {
    Two(Box<Wheels<2>>),
    Three(Box<Wheels<3>>),
    Four(Box<Wheels<4>>),
    Padded(Box<Wheels<MAX_WHEELS>>),
}

/// Run `$body` with `$w` bound to the [`Wheels`] of whichever size `$set` holds.
macro_rules! with_wheels {
    ($set:expr, $w:ident => $body:expr) => {
        match $set {
            WheelSet::Two($w) => $body,
            WheelSet::Three($w) => $body,
            WheelSet::Four($w) => $body,
            WheelSet::Padded($w) => $body,
        }
    };
}

impl WheelSet {
    fn new(params: &Params, kinematics: &Kinematics, body: &Body) -> Result<Self> {
        let n = kinematics.wheel_count();
        Ok(match n {
            2 => WheelSet::Two(Box::new(Wheels::new(params, kinematics, body))),
            3 => WheelSet::Three(Box::new(Wheels::new(params, kinematics, body))),
            4 => WheelSet::Four(Box::new(Wheels::new(params, kinematics, body))),
            _ if n <= MAX_WHEELS => Self::padded(params, kinematics, body),
            _ => {
                return Err(HilError::ParamOutOfRange {
                    path: params.name.clone().into(),
                    line: 0,
                    field: "wheels (count)".to_owned(),
                    value: n as f64,
                    reason: TOO_MANY_WHEELS,
                })
            }
        })
    }

    /// The wheels in the padded step whatever their count (the tests compare it with the
    /// step of the wheels' own size).
    fn padded(params: &Params, kinematics: &Kinematics, body: &Body) -> Self {
        WheelSet::Padded(Box::new(Wheels::new(params, kinematics, body)))
    }
}

impl Robot {
    /// A robot of `params` at rest at the origin.
    pub fn new(params: &Params) -> Result<Self> {
        let kinematics = Kinematics::new(params)?;
        let body = Body::new(params, &kinematics)?;
        let wheels = WheelSet::new(params, &kinematics, &body)?;
        Ok(Self::with_wheels(params, kinematics, body, wheels))
    }

    fn with_wheels(params: &Params, kinematics: Kinematics, body: Body, wheels: WheelSet) -> Self {
        Robot {
            name: params.name.clone(),
            kinematics,
            body,
            wheels,
            step_s: params.simulation.step_s,
            supply_v: params.motor.supply_voltage_v,
            time_s: 0.0,
            twist_body: Twist::zeros(),
            pose_world: Twist::zeros(),
            heading_sin_cos: (0.0, 1.0),
            sampled_twist: Twist::zeros(),
            sampled_pose: Twist::zeros(),
        }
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
        with_wheels!(&self.wheels, w => w.count)
    }

    /// Each motor's output over the last step.
    pub fn outputs(&self) -> &[MotorOutput] {
        with_wheels!(&self.wheels, w => &w.outputs[..w.count])
    }

    /// Each wheel's speed at the start of the last step, rad/s.
    pub fn wheel_speeds_rad_s(&self) -> &[Scalar] {
        with_wheels!(&self.wheels, w => &w.speeds[..w.count])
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
        self.sampled_twist = self.twist_body;
        self.sampled_pose = self.pose_world;
        let (body, twist, supply) = (&self.body, &self.twist_body, self.supply_v);
        let mut force = with_wheels!(&mut self.wheels, w => w.step(body, twist, drives, supply));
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
    use crate::params::{WheelKind, WheelMount, BUILTIN_NAMES};
    use crate::simulate::WheelSeries;
    use crate::{Simulator, Trajectory};

    /// Drive a robot through speed commands, a voltage, an off spell and a lone off wheel,
    /// recording everything it reports, bit for bit.
    fn drive(robot: &mut Robot) -> Vec<u64> {
        let n = robot.wheel_count();
        let mut record = Vec::new();
        for k in 0..3000 {
            let drives: Vec<WheelDrive> = (0..n)
                .map(|i| match (k / 1000, i) {
                    (0, _) => WheelDrive::Speed(3.0 + i as Scalar),
                    (1, 0) => WheelDrive::Off,
                    (1, _) => WheelDrive::Voltage(-20.0 + 9.0 * i as Scalar),
                    _ => WheelDrive::Speed(-2.0 * (k as Scalar * 1e-3).sin()),
                })
                .collect();
            robot.step(&drives).unwrap();
            let o = robot.outputs();
            record.extend(o.iter().flat_map(|o| {
                [
                    o.torque_nm,
                    o.current_a,
                    o.motor_current_a,
                    o.motor_voltage_v,
                ]
                .map(f64::to_bits)
            }));
            record.extend(robot.wheel_speeds_rad_s().iter().map(|s| s.to_bits()));
            record.extend(
                robot
                    .twist_body()
                    .iter()
                    .chain(robot.pose_world().iter())
                    .map(|v| v.to_bits()),
            );
        }
        record
    }

    #[test]
    fn the_padded_step_is_the_step_of_the_wheels_own_size_bit_for_bit() {
        for name in BUILTIN_NAMES {
            let p = Params::builtin(name).unwrap();
            let mut own = Robot::new(&p).unwrap();
            let k = Kinematics::new(&p).unwrap();
            let b = Body::new(&p, &k).unwrap();
            let padded = WheelSet::padded(&p, &k, &b);
            assert!(matches!(padded, WheelSet::Padded(_)));
            let mut padded = Robot::with_wheels(&p, k, b, padded);
            assert_eq!(padded.wheel_count(), own.wheel_count());
            assert_eq!(padded.outputs().len(), own.outputs().len());
            assert!(drive(&mut own) == drive(&mut padded), "{name}");
        }
    }

    /// diff4 with two more wheels midway along its sides, as a six-wheel skid-steer base.
    fn six_wheels() -> Params {
        let mut p = Params::builtin("diff4").unwrap();
        for (name, y) in [("M5", 0.1), ("M6", -0.1)] {
            p.wheels.push(WheelMount {
                name: name.into(),
                kind: WheelKind::Conventional,
                x_m: 0.0,
                y_m: y,
                drive_angle_deg: 0.0,
                roller_angle_deg: None,
                idle_current_a: None,
                coulomb_friction_nm: None,
                viscous_friction_nm_s_per_rad: None,
            });
        }
        p
    }

    #[test]
    fn a_six_wheel_base_drives_its_path_in_the_padded_step() {
        let p = six_wheels();
        let text = toml::to_string(&p).unwrap();
        let p = Params::from_toml_str(&text, std::path::Path::new("six.toml")).unwrap();
        let robot = Robot::new(&p).unwrap();
        assert!(matches!(robot.wheels, WheelSet::Padded(_)));
        let series = Simulator::new(&p, &Trajectory::square(&p))
            .unwrap()
            .run()
            .unwrap();
        assert_eq!(series.wheels.len(), 6);
        // Every wheel follows its command, and the base closes the square as diff4 does.
        for (w, off) in series.wheels.iter().zip(series.off_command_fraction()) {
            assert!(off < 0.05, "{}: off its command {off}", w.name);
        }
        let end = *series.pose_world.last().unwrap();
        assert!(end.x.abs() < 0.02 && end.y.abs() < 0.02, "{end:?}");
        // The middle wheels turn on the spot without sliding sideways, so they carry less of
        // the turn than the corner wheels.
        let peak = |w: &WheelSeries| w.current_a.iter().fold(0.0f64, |m, c| m.max(c.abs()));
        assert!(peak(&series.wheels[4]) < peak(&series.wheels[0]));
    }

    #[test]
    fn nine_wheels_are_refused_by_name() {
        let mut p = six_wheels();
        for i in 0..3 {
            let mut extra = p.wheels[0].clone();
            extra.name = format!("X{i}");
            p.wheels.push(extra);
        }
        let text = toml::to_string(&p).unwrap();
        let err = Params::from_toml_str(&text, std::path::Path::new("nine.toml")).unwrap_err();
        assert!(err.to_string().contains("at most 8 wheels"), "{err}");
        let err = Robot::new(&p).unwrap_err();
        assert!(err.to_string().contains("at most 8 wheels"), "{err}");
    }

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
