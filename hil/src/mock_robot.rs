//! The mock robot: one [`Robot`] behind every mock drive module of a rig, so the wheels are
//! coupled through the body as on the real robot.
//!
//! Each mock module drives a [`MockWheel`], a handle on the shared robot that implements the
//! drivers' [`Plant`]. It must differ from the model a HIL run replays the way a real robot
//! does, so [`MockRobotOptions`] holds its knobs: parameters off by a factor (friction, inertia),
//! a centre of mass off-centre, a motor + sensor lag, and a short current spike at each reversal
//! of a wheel (the source research saw millisecond spikes there). Clock drift, sensor noise and
//! frame loss are the mock modules' own knobs.
//!
//! **Why the lag lives here, not in the modules.** Each module steps its plant at its own event
//! times, one module after the other. The robot can only be advanced over an interval once
//! every wheel's drive over it is known; with every drive delayed by `lag_s`, the drives the
//! robot needs up to time T are those the modules were given up to T − lag, which are known as
//! long as the modules are less than `lag_s` apart (they are within one poll of each other). So
//! the robot advances exactly, in one piece, to the time the module asks about. With a lag
//! shorter than that spread it falls back to each wheel's latest drive (documented, not hidden:
//! [`MockRobot::stale_steps`] counts those steps).
//!
//! **Why each wheel reads its current from a history.** The tick polls the modules one after
//! the other, and the first one's poll advances the robot to the tick's time; the other
//! modules' samples from inside that tick are taken at earlier times. So the robot keeps each
//! wheel's current at the end of every step, and a wheel reads it at its own time, linear
//! between two steps (the robot is stepped once past that time where the drives allow). Read
//! from the robot's latest step instead, a module's current came quantised to the tick. And a
//! drive change inside a step is weighted by the part of the step it holds, rather than
//! waiting for the next step (up to a step of extra lag, half of one on average).

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use rig_drivers::mock::module::{Drive, Plant};

use crate::params::Params;
use crate::robot::{Robot, WheelDrive};
use crate::{HilError, Result, Scalar};

/// How the mock robot differs from the model it is built from. `Default` is a plausible real
/// robot: friction 20 % higher, yaw inertia 15 % higher, centre of mass 1 cm forward and 5 mm
/// left, a 7.5 ms motor + sensor lag, a 0.6 A spike of 4 ms at each reversal.
#[derive(Clone, Debug, PartialEq)]
pub struct MockRobotOptions {
    /// The robot's own parameter file, when it is not the replayed model: then these are its
    /// parameters as they are, and the factors and the offset below do not apply (the lag and
    /// the spike still do). A recording of such a robot has parameters known exactly, to fit
    /// back from.
    pub own_params: Option<OwnParams>,
    /// Factor on every friction of the model (gearbox Coulomb and viscous, rolling, scrub,
    /// roller).
    pub friction_scale: Scalar,
    /// Factor on the body's yaw inertia and mass.
    pub inertia_scale: Scalar,
    /// Centre of mass offset from the model's, body frame (x forward, y left), m.
    pub com_offset_m: (Scalar, Scalar),
    /// Command-to-current lag of motor, driver and sensor, s.
    pub lag_s: Scalar,
    /// Peak of the current spike when a wheel's drive reverses, A (0: none).
    pub reversal_spike_a: Scalar,
    /// Time constant of the spike's decay, s.
    pub reversal_spike_s: Scalar,
}

impl Default for MockRobotOptions {
    fn default() -> Self {
        MockRobotOptions {
            own_params: None,
            friction_scale: 1.2,
            inertia_scale: 1.15,
            com_offset_m: (0.01, 0.005),
            lag_s: 0.0075,
            reversal_spike_a: 0.6,
            reversal_spike_s: 0.004,
        }
    }
}

impl MockRobotOptions {
    /// The "true" parameters of the mock robot: its own file's, or `model` changed by these
    /// options.
    pub fn true_params(&self, model: &Params) -> Params {
        if let Some(own) = &self.own_params {
            let mut p = own.params.clone();
            p.name = format!("{} (mock robot)", own.params.name);
            return p;
        }
        let mut p = model.clone();
        let f = self.friction_scale;
        p.motor.coulomb_friction_nm *= f;
        p.motor.viscous_friction_nm_s_per_rad *= f;
        for w in &mut p.wheels {
            w.coulomb_friction_nm = w.coulomb_friction_nm.map(|c| c * f);
            w.viscous_friction_nm_s_per_rad = w.viscous_friction_nm_s_per_rad.map(|v| v * f);
        }
        p.ground.rolling_resistance_coefficient *= f;
        p.ground.caster_rolling_resistance_coefficient *= f;
        p.ground.lateral_friction_coefficient *= f;
        p.ground.roller_friction_coefficient *= f;
        p.body.yaw_inertia_kg_m2 *= self.inertia_scale;
        p.body.mass_kg *= self.inertia_scale;
        p.body.com_x_m += self.com_offset_m.0;
        p.body.com_y_m += self.com_offset_m.1;
        p.name = format!("{} (mock robot)", model.name);
        p
    }
}

/// A mock robot's own parameter file: where it came from, its text and its parameters.
#[derive(Clone, PartialEq)]
pub struct OwnParams {
    /// The file (or `builtin:NAME`), as given.
    pub origin: String,
    /// The file's text (attached to a HIL recording as `mock-robot.toml`).
    pub text: String,
    /// The parameters it holds.
    pub params: Params,
}

impl OwnParams {
    /// Load a parameter file or a built-in configuration by name.
    pub fn load(file_or_name: &str) -> Result<Self> {
        let params = Params::load(file_or_name)?;
        let (origin, text) = match Params::builtin_toml(file_or_name) {
            Some(t) => (format!("builtin:{file_or_name}"), t.to_owned()),
            None => (
                file_or_name.to_owned(),
                std::fs::read_to_string(file_or_name).map_err(|source| HilError::Io {
                    path: file_or_name.into(),
                    source,
                })?,
            ),
        };
        Ok(OwnParams {
            origin,
            text,
            params,
        })
    }
}

impl std::fmt::Debug for OwnParams {
    // The origin only: the options are written into a recording's metadata with `{:?}`, and
    // the parameters go in as an attachment.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.origin)
    }
}

/// One wheel's drives, as its module applied them: (from time s, drive).
#[derive(Debug)]
struct History {
    drives: VecDeque<(Scalar, Drive)>,
    /// Time up to which this wheel's drive is known, s.
    known_s: Scalar,
    /// Sign of the last speed or duty, for the reversal spike.
    last_sign: Scalar,
    /// Time of the last reversal, s.
    reversal_s: Option<Scalar>,
    /// This wheel's current at the end of each robot step: (robot time s, A). The robot runs
    /// ahead of a wheel whenever another module advanced it further, so a wheel reads its
    /// current at its own time from here, not the robot's latest.
    currents: VecDeque<(Scalar, Scalar)>,
}

impl Default for History {
    fn default() -> Self {
        History {
            drives: VecDeque::new(),
            // A wheel whose module has not started is stopped for as long as anyone asks.
            known_s: Scalar::INFINITY,
            last_sign: 0.0,
            reversal_s: None,
            currents: VecDeque::new(),
        }
    }
}

impl History {
    /// The drive in force at `t_s`.
    fn at(&self, t_s: Scalar) -> Drive {
        self.drives
            .iter()
            .rev()
            .find(|(from, _)| *from <= t_s)
            .map_or(Drive::Stopped, |(_, d)| *d)
    }

    /// The drive over `[from_s, to_s)`: the duties (or speeds) there weighted by how long each
    /// holds, so a drive change inside a robot step takes effect at its own time rather than
    /// at the next step (which would add up to a step to the lag, half of one on average);
    /// the drive at the middle when the kinds differ.
    fn over(&self, from_s: Scalar, to_s: Scalar) -> Drive {
        let mut parts: Vec<(Scalar, Drive)> = Vec::new();
        let mut t = from_s;
        let mut drive = self.at(from_s);
        for &(at, d) in self
            .drives
            .iter()
            .filter(|(at, _)| *at > from_s && *at < to_s)
        {
            parts.push((at - t, drive));
            t = at;
            drive = d;
        }
        parts.push((to_s - t, drive));
        if parts.len() == 1 {
            return drive;
        }
        let span = to_s - from_s;
        let weighted = |f: fn(Drive) -> Option<Scalar>| -> Option<Scalar> {
            parts
                .iter()
                .map(|&(dt, d)| f(d).map(|v| v * dt / span))
                .sum::<Option<Scalar>>()
        };
        let duty = |d| match d {
            Drive::Duty { duty } => Some(duty),
            _ => None,
        };
        let speed = |d| match d {
            Drive::Speed { wheel_rad_s } => Some(wheel_rad_s),
            _ => None,
        };
        if let Some(duty) = weighted(duty) {
            Drive::Duty { duty }
        } else if let Some(wheel_rad_s) = weighted(speed) {
            Drive::Speed { wheel_rad_s }
        } else {
            self.at(0.5 * (from_s + to_s))
        }
    }

    /// The current at `t_s`, linear between the robot's steps; the last one known past them,
    /// `None` before any step. Forgets steps before `t_s` but the one just before it, since a
    /// wheel reads at increasing times.
    fn current_at(&mut self, t_s: Scalar) -> Option<Scalar> {
        while self.currents.len() > 2 && self.currents[1].0 <= t_s {
            self.currents.pop_front();
        }
        let c = &self.currents;
        match (c.front(), c.get(1)) {
            (Some(&(t0, i0)), Some(&(t1, i1))) if t_s > t0 && t_s < t1 => {
                Some(i0 + (i1 - i0) * (t_s - t0) / (t1 - t0))
            }
            (Some(&(t0, i0)), _) if t_s <= t0 => Some(i0),
            _ => c.back().map(|&(_, i)| i),
        }
    }
}

/// Robot steps kept per wheel at most (10 s at 1 ms): a wheel whose module never reads would
/// otherwise keep every step.
const MAX_CURRENTS: usize = 10_000;

#[derive(Debug)]
struct Shared {
    robot: Robot,
    options: MockRobotOptions,
    supply_v: Scalar,
    wheels: Vec<History>,
    /// Module current per wheel at the robot's time, A (spike included).
    current_a: Vec<Scalar>,
    drives: Vec<WheelDrive>,
    stale_steps: u64,
    /// Host time of the robot's time 0: the first module's start, s.
    origin_s: Option<Scalar>,
}

impl Shared {
    /// The robot time up to which every wheel's delayed drive is known, s.
    fn horizon_s(&self) -> Scalar {
        self.wheels
            .iter()
            .map(|w| w.known_s)
            .fold(Scalar::INFINITY, Scalar::min)
            + self.options.lag_s
    }

    fn advance_to(&mut self, t_s: Scalar) -> Result<()> {
        let step = self.robot.step_s();
        let horizon = self.horizon_s();
        while self.robot.time_s() + step <= t_s + 1e-12 {
            let now = self.robot.time_s();
            let delayed = now - self.options.lag_s;
            let stale = now > horizon;
            self.stale_steps += u64::from(stale);
            for (i, w) in self.wheels.iter().enumerate() {
                let drive = if stale {
                    w.drives.back().map_or(Drive::Stopped, |d| d.1)
                } else {
                    w.over(delayed, delayed + step)
                };
                self.drives[i] = match drive {
                    Drive::Stopped => WheelDrive::Off,
                    Drive::Speed { wheel_rad_s } => WheelDrive::Speed(wheel_rad_s),
                    Drive::Duty { duty } => WheelDrive::Voltage(duty * self.supply_v),
                };
            }
            self.robot.step(&self.drives)?;
            for (i, o) in self.robot.outputs().iter().enumerate() {
                let w = &self.wheels[i];
                let spike = match w.reversal_s {
                    Some(r) if self.options.reversal_spike_a > 0.0 => {
                        let age = now - (r + self.options.lag_s);
                        if age >= 0.0 {
                            self.options.reversal_spike_a
                                * (-age / self.options.reversal_spike_s.max(1e-6)).exp()
                        } else {
                            0.0
                        }
                    }
                    _ => 0.0,
                };
                self.current_a[i] = o.current_a + spike;
            }
            let end_s = self.robot.time_s();
            for (w, &i) in self.wheels.iter_mut().zip(&self.current_a) {
                if w.currents.len() >= MAX_CURRENTS {
                    w.currents.pop_front();
                }
                w.currents.push_back((end_s, i));
            }
            // Forget drives no step can need again.
            for w in &mut self.wheels {
                while w.drives.len() > 1 && w.drives[1].0 <= delayed {
                    w.drives.pop_front();
                }
            }
        }
        Ok(())
    }
}

/// The shared robot. See the module docs.
#[derive(Clone, Debug)]
pub struct MockRobot {
    shared: Arc<Mutex<Shared>>,
}

fn lock(m: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    // A wheel that panicked mid-step leaves a state as good as any other for a mock.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl MockRobot {
    /// A mock robot built from the replayed `model` and `options` (see
    /// [`MockRobotOptions::true_params`]).
    pub fn new(model: &Params, options: MockRobotOptions) -> Result<Self> {
        if !(options.lag_s.is_finite() && (0.0..=1.0).contains(&options.lag_s)) {
            return Err(HilError::Invalid(format!(
                "mock robot lag_s must be within 0…1 s, got {}",
                options.lag_s
            )));
        }
        let truth = options.true_params(model);
        let robot = Robot::new(&truth)?;
        let n = robot.wheel_count();
        Ok(MockRobot {
            shared: Arc::new(Mutex::new(Shared {
                supply_v: truth.motor.supply_voltage_v,
                robot,
                options,
                wheels: (0..n).map(|_| History::default()).collect(),
                current_a: (0..n).map(|i| truth.motor_of(i).idle_current_a).collect(),
                drives: vec![WheelDrive::Off; n],
                stale_steps: 0,
                origin_s: None,
            })),
        })
    }

    /// Number of wheels.
    pub fn wheel_count(&self) -> usize {
        lock(&self.shared).wheels.len()
    }

    /// The handle for wheel `index` (0-based, the model's wheel order), to give to that wheel's
    /// mock module; `None` past the last wheel.
    pub fn wheel(&self, index: usize) -> Option<MockWheel> {
        (index < self.wheel_count()).then(|| MockWheel {
            shared: self.shared.clone(),
            index,
            t_s: 0.0,
            speed_rad_s: 0.0,
        })
    }

    /// The robot's pose `(x m, y m, yaw rad)` now.
    pub fn pose_world(&self) -> crate::Twist {
        lock(&self.shared).robot.pose_world()
    }

    /// The robot's time, s.
    pub fn time_s(&self) -> Scalar {
        lock(&self.shared).robot.time_s()
    }

    /// Steps taken with some wheel's drive not yet known for the delayed time (see the module
    /// docs); 0 when the lag covers the spread between the modules.
    pub fn stale_steps(&self) -> u64 {
        lock(&self.shared).stale_steps
    }
}

/// One wheel of a [`MockRobot`], as its mock module's [`Plant`].
#[derive(Debug)]
pub struct MockWheel {
    shared: Arc<Mutex<Shared>>,
    index: usize,
    /// This wheel's own time, s (the sum of the steps its module asked for).
    t_s: Scalar,
    speed_rad_s: Scalar,
}

fn sign_of(d: Drive) -> Scalar {
    match d {
        Drive::Stopped => 0.0,
        Drive::Speed { wheel_rad_s } => wheel_rad_s.signum() * f64::from(wheel_rad_s != 0.0),
        Drive::Duty { duty } => duty.signum() * f64::from(duty != 0.0),
    }
}

impl Plant for MockWheel {
    fn step(&mut self, drive: Drive, dt_s: f64) -> f64 {
        let mut s = lock(&self.shared);
        let i = self.index;
        let from = self.t_s;
        {
            let w = &mut s.wheels[i];
            if w.drives.back().is_none_or(|(_, d)| *d != drive) {
                let sign = sign_of(drive);
                if sign != 0.0 && w.last_sign != 0.0 && sign != w.last_sign {
                    w.reversal_s = Some(from);
                }
                if sign != 0.0 {
                    w.last_sign = sign;
                }
                w.drives.push_back((from, drive));
            }
        }
        if dt_s.is_finite() && dt_s > 0.0 {
            self.t_s += dt_s;
        }
        s.wheels[i].known_s = self.t_s;
        // One step past this wheel's time where every drive for it is known, so the current
        // at `t_s` is interpolated between two steps rather than held from the one before
        // (which would read up to a step late).
        let step = s.robot.step_s();
        let past = (self.t_s + step).min(s.horizon_s());
        if let Err(e) = s.advance_to(past.max(self.t_s)) {
            // A diverged mock is a broken test set-up, not an input: say so once and hold.
            tracing_once(&e);
        }
        self.speed_rad_s = s.robot.wheel_speeds_rad_s()[i];
        let t_s = self.t_s;
        s.wheels[i].current_at(t_s).unwrap_or(s.current_a[i])
    }

    fn wheel_rad_s(&self) -> f64 {
        self.speed_rad_s
    }

    fn start_at(&mut self, host: std::time::Duration) {
        // Every wheel's steps on the robot's one time line, from the first module's start.
        let mut s = lock(&self.shared);
        let host_s = host.as_secs_f64();
        let origin = *s.origin_s.get_or_insert(host_s);
        self.t_s = (host_s - origin).max(0.0);
        let i = self.index;
        s.wheels[i].known_s = self.t_s;
    }
}

fn tracing_once(e: &HilError) {
    static SAID: std::sync::Once = std::sync::Once::new();
    SAID.call_once(|| tracing::error!("mock robot: {e}"));
}
