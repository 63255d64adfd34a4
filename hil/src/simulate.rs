//! The fixed-step simulation: trajectory → rate limiter → inverse kinematics → drives and
//! motors → body dynamics, integrated at the internal step and sampled at the output tick.

use std::io::Write;

use crate::dynamics::Body;
use crate::kinematics::{Kinematics, Mobility, Twist};
use crate::params::Params;
use crate::robot::{Robot, WheelDrive};
use crate::trajectory::{Motion, RateLimiter, Trajectory};
use crate::{HilError, Result, Scalar};

/// One wheel's outputs, one value per tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WheelSeries {
    /// Wheel name, e.g. `M1`.
    pub name: String,
    /// Commanded wheel speed, rad/s.
    pub speed_command_rad_s: Vec<Scalar>,
    /// Actual wheel speed, rad/s.
    pub speed_rad_s: Vec<Scalar>,
    /// Torque delivered to the wheel by the gearbox, N·m.
    pub torque_nm: Vec<Scalar>,
    /// Module current (winding current drawn + idle), A.
    pub current_a: Vec<Scalar>,
    /// Winding current, A (sign of the torque).
    pub motor_current_a: Vec<Scalar>,
    /// Electrical power drawn from the supply, `U·I`, W.
    pub power_w: Vec<Scalar>,
    /// Voltage the drive applies to the winding, V.
    pub motor_voltage_v: Vec<Scalar>,
}

/// Everything a simulation produced, sampled at the tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Configuration name.
    pub configuration: String,
    /// Path name.
    pub path: String,
    /// Supply voltage, V (constant).
    pub supply_voltage_v: Scalar,
    /// Tick time, s.
    pub time_s: Vec<Scalar>,
    /// Rate-limited body twist commanded at each tick.
    pub twist_command_body: Vec<Twist>,
    /// Actual body twist.
    pub twist_body: Vec<Twist>,
    /// World pose `(x m, y m, yaw rad)`.
    pub pose_world: Vec<Twist>,
    /// Kind of motion of the commanded twist (a ramp-down still counts as its move).
    pub motion: Vec<Motion>,
    /// Whether the command had reached its set-point (not ramping) and was moving.
    pub cruising: Vec<bool>,
    /// Per wheel outputs.
    pub wheels: Vec<WheelSeries>,
}

impl Series {
    /// Number of ticks.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// Whether there are no ticks.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    /// Per wheel, the fraction (0…1) of the ticks with a moving command on which the wheel was
    /// off its commanded speed by more than 10 % + 0.1 rad/s: a wheel whose drive ran out of
    /// voltage or torque. The margin leaves room for the servo's short lag on ramps. Near 0 for
    /// a path the robot can follow; a large figure means the run does not show the path that
    /// was asked for.
    pub fn off_command_fraction(&self) -> Vec<Scalar> {
        self.wheels
            .iter()
            .map(|w| {
                let moving = (0..self.len()).filter(|&k| w.speed_command_rad_s[k] != 0.0);
                let (mut n, mut off) = (0usize, 0usize);
                for k in moving {
                    n += 1;
                    let cmd = w.speed_command_rad_s[k];
                    if (w.speed_rad_s[k] - cmd).abs() > 0.1 * cmd.abs() + 0.1 {
                        off += 1;
                    }
                }
                if n == 0 {
                    0.0
                } else {
                    off as Scalar / n as Scalar
                }
            })
            .collect()
    }

    /// Write the series as CSV, one row per tick.
    pub fn write_csv(&self, out: &mut impl Write) -> std::io::Result<()> {
        write!(
            out,
            "t_s,x_m,y_m,yaw_rad,vx_cmd_m_s,vy_cmd_m_s,wz_cmd_rad_s,vx_m_s,vy_m_s,wz_rad_s,motion"
        )?;
        for w in &self.wheels {
            let n = &w.name;
            write!(out, ",{n}_speed_cmd_rad_s,{n}_speed_rad_s,{n}_torque_nm,{n}_current_a,{n}_motor_current_a,{n}_power_w,{n}_motor_voltage_v")?;
        }
        writeln!(out)?;
        for k in 0..self.len() {
            let (p, c, t) = (
                self.pose_world[k],
                self.twist_command_body[k],
                self.twist_body[k],
            );
            let motion = match self.motion[k] {
                Motion::Stop => "stop",
                Motion::Straight => "straight",
                Motion::Turn => "turn",
                Motion::Arc => "arc",
            };
            write!(
                out,
                "{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{motion}",
                self.time_s[k], p.x, p.y, p.z, c.x, c.y, c.z, t.x, t.y, t.z
            )?;
            for w in &self.wheels {
                write!(
                    out,
                    ",{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4}",
                    w.speed_command_rad_s[k],
                    w.speed_rad_s[k],
                    w.torque_nm[k],
                    w.current_a[k],
                    w.motor_current_a[k],
                    w.power_w[k],
                    w.motor_voltage_v[k]
                )?;
            }
            writeln!(out)?;
        }
        Ok(())
    }
}

/// Longest path simulated, s: one hour at the 5 ms tick is 720 000 samples per series.
pub const MAX_DURATION_S: Scalar = 3600.0;

/// A configuration set up to drive one trajectory.
#[derive(Debug, Clone)]
pub struct Simulator {
    params: Params,
    kinematics: Kinematics,
    trajectory: Trajectory,
}

impl Simulator {
    /// Check that the configuration can follow the trajectory and set both up.
    pub fn new(params: &Params, trajectory: &Trajectory) -> Result<Self> {
        let kinematics = Kinematics::new(params)?;
        trajectory.check_order()?;
        if trajectory.duration_s.is_nan() || trajectory.duration_s > MAX_DURATION_S {
            return Err(HilError::PathTooLong {
                path: trajectory.name.clone(),
                duration_s: trajectory.duration_s,
                max_s: MAX_DURATION_S,
            });
        }
        if kinematics.mobility() == Mobility::Differential {
            if let Some(m) = trajectory
                .moves
                .iter()
                .find(|m| m.twist_body.y.abs() > 1e-9)
            {
                return Err(HilError::PathNotFeasible {
                    configuration: params.name.clone(),
                    time_s: m.start_s,
                    vy_m_s: m.twist_body.y,
                });
            }
        }
        // Built once here so that a body the parameters cannot make is refused before a run.
        Body::new(params, &kinematics)?;
        Ok(Self {
            params: params.clone(),
            kinematics,
            trajectory: trajectory.clone(),
        })
    }

    /// The configuration's kinematics.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kinematics
    }

    /// Run the whole trajectory from rest at the origin.
    pub fn run(&self) -> Result<Series> {
        let p = &self.params;
        let step_s = p.simulation.step_s;
        let steps_per_tick = p.steps_per_tick();
        let total_steps = (self.trajectory.duration_s / step_s).ceil() as usize;
        let ticks = total_steps / steps_per_tick + 1;
        let n = self.kinematics.wheel_count();
        let mut series = Series {
            configuration: p.name.clone(),
            path: self.trajectory.name.clone(),
            supply_voltage_v: p.motor.supply_voltage_v,
            time_s: Vec::with_capacity(ticks),
            twist_command_body: Vec::with_capacity(ticks),
            twist_body: Vec::with_capacity(ticks),
            pose_world: Vec::with_capacity(ticks),
            motion: Vec::with_capacity(ticks),
            cruising: Vec::with_capacity(ticks),
            wheels: p
                .wheels
                .iter()
                .map(|m| WheelSeries {
                    name: m.name.clone(),
                    speed_command_rad_s: Vec::with_capacity(ticks),
                    speed_rad_s: Vec::with_capacity(ticks),
                    torque_nm: Vec::with_capacity(ticks),
                    current_a: Vec::with_capacity(ticks),
                    motor_current_a: Vec::with_capacity(ticks),
                    power_w: Vec::with_capacity(ticks),
                    motor_voltage_v: Vec::with_capacity(ticks),
                })
                .collect(),
        };
        let mut robot = Robot::new(p)?;
        let mut limiter = RateLimiter::new(
            self.trajectory.acceleration_m_s2,
            self.trajectory.yaw_acceleration_rad_s2,
        );
        let mut commands = vec![0.0; n];
        let mut drives = vec![WheelDrive::Off; n];
        let supply = p.motor.supply_voltage_v;
        let mut started = 0;
        for step in 0..=total_steps {
            let t_s = step as Scalar * step_s;
            let setpoint = self.trajectory.setpoint_walking(t_s, &mut started);
            let command = limiter.step(&setpoint, step_s);
            self.kinematics.inverse_into(&command, &mut commands);
            for (d, c) in drives.iter_mut().zip(&commands) {
                *d = WheelDrive::Speed(*c);
            }
            robot.step(&drives)?;
            if step % steps_per_tick == 0 {
                series.time_s.push(t_s);
                series.twist_command_body.push(command);
                series.twist_body.push(robot.sampled_twist_body());
                series.pose_world.push(robot.sampled_pose_world());
                series.motion.push(Motion::of(&command));
                series
                    .cruising
                    .push(command == setpoint && setpoint != Twist::zeros());
                for (w, (o, (c, s))) in series.wheels.iter_mut().zip(
                    robot
                        .outputs()
                        .iter()
                        .zip(commands.iter().zip(robot.wheel_speeds_rad_s())),
                ) {
                    w.speed_command_rad_s.push(*c);
                    w.speed_rad_s.push(*s);
                    w.torque_nm.push(o.torque_nm);
                    w.current_a.push(o.current_a);
                    w.motor_current_a.push(o.motor_current_a);
                    w.power_w.push(supply * o.current_a);
                    w.motor_voltage_v.push(o.motor_voltage_v);
                }
            }
        }
        Ok(series)
    }
}
