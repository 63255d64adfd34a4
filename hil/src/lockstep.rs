//! The HIL replay on rig's one tick loop: the model's (or a CSV's) per-tick wheel commands sent
//! to the drive modules, with the simulated current of the same tick recorded beside the
//! measured one; and the open-loop profile of `rig record`, made from the same kinematics.
//!
//! - [`Replay`] is a [`Commander`]: at tick k it hands out u\[k\] for every wheel and adds the
//!   simulated currents s\[k\] as `/wheel/<n>/simulated` samples stamped k. Measured and
//!   simulated therefore share the tick by construction.
//! - [`OpenLoop`] is the config's `profile = "square"`: the path's moves through the
//!   configuration's inverse kinematics, scaled to the profile's duty, so `rig record` and
//!   `rig hil run` drive the same motion (same turn direction, strafes that strafe).
//! - [`mock_plants`] puts one [`MockRobot`] behind the mock modules of a rig.

use std::path::Path;
use std::time::Duration;

use rig_daq::command::{Commander, TickContext, WheelCommand};
use rig_daq::config::{CommandProfile, RigConfig};
use rig_daq::daemon::mock::MockPlants;
use rig_daq::sample::{BodyState, Quantity, Sample, Topic, Unit};

use crate::kinematics::{Kinematics, Mobility, Twist};
use crate::mock_robot::{MockRobot, MockRobotOptions};
use crate::params::Params;
use crate::simulate::Series;
pub use crate::trajectory::MoveKind;
use crate::trajectory::Trajectory;
use crate::{HilError, Result, Scalar};

/// One move of a replayed path, in ticks.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayMove {
    /// First tick of the move.
    pub first_tick: u64,
    /// Ticks it lasts.
    pub ticks: u64,
    /// What it does.
    pub kind: MoveKind,
}

/// Per-tick commands and simulated currents to replay (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// Wheel number (as in the rig config) of each column.
    pub wheels: Vec<u8>,
    /// Row k: the commands of tick k, one per column.
    pub commands: Vec<Vec<WheelCommand>>,
    /// Row k: the simulated module current of tick k per column, A; empty when the source
    /// gave none.
    pub simulated_a: Vec<Vec<Scalar>>,
    /// Row k: the model's body at tick k, `[x m, y m, heading rad, vx m/s, vy m/s, ω rad/s]`
    /// (world pose, body twist); empty when the source has no model (a CSV).
    pub body: Vec<[Scalar; 6]>,
    /// The path's moves (for progress and the report's segments); may be empty.
    pub moves: Vec<ReplayMove>,
    /// Where it came from (`model hil/params/diff4.toml on square`, `csv run.csv`).
    pub origin: String,
}

impl Replay {
    /// The model's run: its wheel speed commands (speed mode) and module currents per tick.
    /// `wheels` gives the rig's wheel number for each of the model's wheels, in order.
    pub fn from_series(
        series: &Series,
        trajectory: &Trajectory,
        period: Duration,
        wheels: &[u32],
    ) -> Result<Replay> {
        if wheels.len() != series.wheels.len() {
            return Err(HilError::Invalid(format!(
                "the rig has {} wheels and the model of {} has {}: they must match one to one",
                wheels.len(),
                series.configuration,
                series.wheels.len()
            )));
        }
        let period_s = period.as_secs_f64();
        // The series is sampled at the model's own output tick; replay onto the rig's.
        let end_s = series.time_s.last().copied().unwrap_or(0.0);
        let ticks = (end_s / period_s).floor() as usize + 1;
        let mut commands = Vec::with_capacity(ticks);
        let mut simulated_a = Vec::with_capacity(ticks);
        let mut body = Vec::with_capacity(ticks);
        for k in 0..ticks {
            let t = k as Scalar * period_s;
            let (i, f) = locate(&series.time_s, t);
            // A module holds u[k] for the whole tick, so u[k] is the model's mean command over
            // [t, t + period) (trapezoid of its ends): held, it then lags the model's
            // continuous command by nothing on a ramp, not by half a tick.
            let (j, g) = locate(&series.time_s, t + period_s);
            commands.push(
                series
                    .wheels
                    .iter()
                    .map(|w| {
                        let c = &w.speed_command_rad_s;
                        WheelCommand::Speed(0.5 * (lerp(c, i, f) + lerp(c, j, g)))
                    })
                    .collect(),
            );
            simulated_a.push(
                series
                    .wheels
                    .iter()
                    .map(|w| lerp(&w.current_a, i, f))
                    .collect(),
            );
            body.push(body_at(series, i, f));
        }
        let moves = trajectory
            .moves
            .iter()
            .map(|m| ReplayMove {
                first_tick: (m.start_s / period_s).round() as u64,
                ticks: (m.duration_s / period_s).round() as u64,
                kind: MoveKind::of(&m.twist_body),
            })
            .collect();
        Ok(Replay {
            wheels: wheel_bytes(wheels)?,
            commands,
            simulated_a,
            body,
            moves,
            origin: format!("model {} on {}", series.configuration, series.path),
        })
    }

    /// Ticks to replay.
    pub fn len(&self) -> usize {
        self.commands.len()
    }

    /// True when there is nothing to replay.
    pub fn is_empty(&self) -> bool {
        self.commands.is_empty()
    }

    /// The replay's length on a tick of `period`.
    pub fn duration(&self, period: Duration) -> Duration {
        period * u32::try_from(self.len()).unwrap_or(u32::MAX)
    }

    /// The move a tick falls in, with its number (1-based).
    pub fn move_at(&self, tick: u64) -> Option<(usize, &ReplayMove)> {
        self.moves
            .iter()
            .enumerate()
            .find(|(_, m)| (m.first_tick..m.first_tick + m.ticks).contains(&tick))
            .map(|(i, m)| (i + 1, m))
    }
}

/// The model's pose and twist between samples `i` and `i + 1` of `series`, at fraction `f`.
fn body_at(series: &Series, i: usize, f: Scalar) -> [Scalar; 6] {
    let at = |v: &[Twist], c: usize| match (v.get(i), v.get(i + 1)) {
        (Some(a), Some(b)) => a[c] + (b[c] - a[c]) * f,
        (Some(a), None) => a[c],
        _ => 0.0,
    };
    // The heading is continuous in the series (it is integrated, not wrapped), so it
    // interpolates as the others do.
    [
        at(&series.pose_world, 0),
        at(&series.pose_world, 1),
        at(&series.pose_world, 2),
        at(&series.twist_body, 0),
        at(&series.twist_body, 1),
        at(&series.twist_body, 2),
    ]
}

/// Index and fraction of `t` in increasing `times` (clamped to the ends).
fn locate(times: &[Scalar], t: Scalar) -> (usize, Scalar) {
    if times.len() < 2 {
        return (0, 0.0);
    }
    let i = times.partition_point(|&x| x <= t).saturating_sub(1);
    let i = i.min(times.len() - 2);
    let span = times[i + 1] - times[i];
    let f = if span > 0.0 {
        ((t - times[i]) / span).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (i, f)
}

fn lerp(v: &[Scalar], i: usize, f: Scalar) -> Scalar {
    match (v.get(i), v.get(i + 1)) {
        (Some(a), Some(b)) => a + (b - a) * f,
        (Some(a), None) => *a,
        _ => 0.0,
    }
}

fn wheel_bytes(wheels: &[u32]) -> Result<Vec<u8>> {
    wheels
        .iter()
        .map(|&n| {
            u8::try_from(n).map_err(|_| HilError::Invalid(format!("wheel number {n} is above 255")))
        })
        .collect()
}

impl Commander for Replay {
    fn command(&mut self, tick: &TickContext, out: &mut [WheelCommand], extra: &mut Vec<Sample>) {
        let k = usize::try_from(tick.index).unwrap_or(usize::MAX);
        match self.commands.get(k) {
            Some(row) => {
                for (o, c) in out.iter_mut().zip(row) {
                    *o = *c;
                }
            }
            None => out.fill(WheelCommand::Stop),
        }
        if let Some(row) = self.simulated_a.get(k) {
            for (&wheel, &a) in self.wheels.iter().zip(row) {
                extra.push(Sample {
                    topic: Topic::new(wheel, Quantity::Simulated),
                    tick: tick.index,
                    host_time: tick.host_time,
                    device_time_us: None,
                    sequence: None,
                    raw: (a * 1000.0).round() as i32,
                    value: a,
                    unit: Unit::Ampere,
                });
            }
        }
    }

    fn finished(&self, tick: &TickContext) -> bool {
        tick.index + 1 >= self.len() as u64
    }

    fn body(&self, tick: &TickContext) -> Option<BodyState> {
        let b = self.body.get(usize::try_from(tick.index).ok()?)?;
        Some(BodyState {
            tick: tick.index,
            host_time: tick.host_time,
            x_m: b[0],
            y_m: b[1],
            heading_rad: b[2],
            vx_m_s: b[3],
            vy_m_s: b[4],
            omega_rad_s: b[5],
        })
    }

    fn describe(&self, tick: &TickContext) -> Option<String> {
        let total = self.moves.len();
        Some(match self.move_at(tick.index) {
            Some((i, m)) => format!("move {i} of {total}: {}", m.kind.name()),
            None => "stopped between moves".to_string(),
        })
    }
}

/// The config's open-loop `square` profile made from a configuration's kinematics, the path of
/// `rig simulate`'s `square`, repeated: for differential configurations four straights with
/// three 90° counter-clockwise turns on the spot between them; for holonomic ones forward,
/// sideways left, backwards and sideways back, each for the straight's time, no turn; each wheel's duty is `duty` × its speed in the move
/// over the largest wheel speed of the path, so signs and ratios are the kinematics' own.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenLoop {
    /// Per leg: duration and the duty of each wheel.
    legs: Vec<(Duration, Vec<Scalar>)>,
    cycle: Duration,
}

impl OpenLoop {
    /// The profile for `config` (its `configuration` names the model whose kinematics it
    /// uses); `none` and `constant` profiles come out as the same duty on every wheel.
    pub fn for_config(config: &RigConfig) -> Result<OpenLoop> {
        let n = config.wheels.len();
        match config.command {
            CommandProfile::None => Ok(OpenLoop::constant(0.0, n)),
            CommandProfile::Constant { duty } => Ok(OpenLoop::constant(duty, n)),
            CommandProfile::Square {
                duty,
                straight,
                turn,
            } => {
                let Some(configuration) = config.configuration else {
                    return Err(HilError::Invalid(
                        "profile = \"square\" needs [rig] configuration (diff2, diff4, omni3, \
                         omni4 or mecanum4): its wheel commands come from that configuration's \
                         kinematics"
                            .into(),
                    ));
                };
                let params = Params::builtin(configuration.name())?;
                Self::square(&params, duty, straight, turn, n)
            }
        }
    }

    fn constant(duty: Scalar, n: usize) -> OpenLoop {
        let leg = Duration::from_secs(3600);
        OpenLoop {
            legs: vec![(leg, vec![duty; n])],
            cycle: leg,
        }
    }

    /// The square of `params`' configuration at `duty`, straights and turns of the given
    /// lengths; `wheels` must be the configuration's wheel count.
    pub fn square(
        params: &Params,
        duty: Scalar,
        straight: Duration,
        turn: Duration,
        wheels: usize,
    ) -> Result<OpenLoop> {
        let k = Kinematics::new(params)?;
        if k.wheel_count() != wheels {
            return Err(HilError::Invalid(format!(
                "the rig has {wheels} wheels and configuration {} has {}",
                params.name,
                k.wheel_count()
            )));
        }
        let scale = |v: &[Scalar]| {
            let max = v.iter().fold(0.0, |m: Scalar, x| m.max(x.abs()));
            v.iter()
                .map(|x| if max > 0.0 { duty * x / max } else { 0.0 })
                .collect::<Vec<_>>()
        };
        let along = |vx, vy, wz| scale(&k.inverse(&Twist::new(vx, vy, wz)));
        let (legs, cycle) = match k.mobility() {
            // As `rig simulate`'s `square`: the holonomic configurations do not turn.
            Mobility::Holonomic => (
                vec![
                    (straight, along(1.0, 0.0, 0.0)),
                    (straight, along(0.0, 1.0, 0.0)),
                    (straight, along(-1.0, 0.0, 0.0)),
                    (straight, along(0.0, -1.0, 0.0)),
                ],
                straight * 4,
            ),
            Mobility::Differential => {
                let (straight_duty, turn_duty) = (along(1.0, 0.0, 0.0), along(0.0, 0.0, 1.0));
                let legs = (0..7)
                    .map(|leg| {
                        if leg % 2 == 0 {
                            (straight, straight_duty.clone())
                        } else {
                            (turn, turn_duty.clone())
                        }
                    })
                    .collect();
                (legs, straight * 4 + turn * 3)
            }
        };
        Ok(OpenLoop { legs, cycle })
    }

    /// The duty of every wheel at `t` since the start.
    pub fn duties_at(&self, t: Duration) -> &[Scalar] {
        if self.cycle.is_zero() {
            return &[];
        }
        let mut phase = Duration::from_nanos((t.as_nanos() % self.cycle.as_nanos()) as u64);
        for (len, duties) in &self.legs {
            if phase < *len {
                return duties;
            }
            phase -= *len;
        }
        self.legs.last().map_or(&[], |l| l.1.as_slice())
    }
}

impl Commander for OpenLoop {
    fn command(&mut self, tick: &TickContext, out: &mut [WheelCommand], _extra: &mut Vec<Sample>) {
        let duties = self.duties_at(tick.t);
        for (i, o) in out.iter_mut().enumerate() {
            *o = WheelCommand::Duty(duties.get(i).copied().unwrap_or(0.0));
        }
    }
}

/// One mock robot of `model`'s configuration behind every mock module of `config`: the wheel
/// at position i (config order) is the model's wheel i. Returns the robot (to look at) and the
/// plants for `rig_daq::daemon::open_rig_with`.
pub fn mock_plants(
    config: &RigConfig,
    model: &Params,
    options: MockRobotOptions,
) -> Result<(MockRobot, MockPlants)> {
    let robot = MockRobot::new(model, options)?;
    if robot.wheel_count() != config.wheels.len() {
        return Err(HilError::Invalid(format!(
            "{} has {} wheels and the model {} has {}",
            config.file.display(),
            config.wheels.len(),
            model.name,
            robot.wheel_count()
        )));
    }
    let plants = (0..config.wheels.len())
        .map(|i| {
            robot
                .wheel(i)
                .map(|w| Box::new(w) as Box<dyn rig_drivers::mock::module::Plant>)
        })
        .collect();
    Ok((
        robot,
        MockPlants {
            plants,
            module_lag_ms: 0.0,
        },
    ))
}

/// A replay from a CSV file (see [`replay_from_csv_str`]).
pub fn replay_from_csv(path: &Path, period: Duration, wheels: &[u32]) -> Result<Replay> {
    let text = std::fs::read_to_string(path).map_err(|source| HilError::Io {
        path: path.to_owned(),
        source,
    })?;
    replay_from_csv_str(&text, path, period, wheels)
}

/// A replay from CSV text (a Simulink export, a script's output): a header, then one row per
/// time. Columns: `time_s` (or `time`, seconds; or `time_ms`), and per wheel N (1-based, as the
/// rig's wheel numbers) either `wheelN_rad_s` (speed set-point) or `wheelN_duty` (−1…1), and
/// optionally `wheelN_a` (simulated current, A). Other columns are ignored. Commands hold from
/// their row to the next (zero-order hold); simulated currents are interpolated. Every wheel of
/// the rig needs a command column. Errors name the line and column.
pub fn replay_from_csv_str(
    text: &str,
    path: &Path,
    period: Duration,
    wheels: &[u32],
) -> Result<Replay> {
    let err = |line: usize, column: usize, message: String| HilError::Csv {
        path: path.to_owned(),
        line,
        column,
        message,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((header_line, header)) = lines.next() else {
        return Err(err(1, 1, "empty file: a header row is needed".into()));
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column_of = |name: &str| names.iter().position(|n| n.eq_ignore_ascii_case(name));
    let (time_col, time_scale) =
        match (column_of("time_s"), column_of("time"), column_of("time_ms")) {
            (Some(c), _, _) | (None, Some(c), _) => (c, 1.0),
            (None, None, Some(c)) => (c, 1e-3),
            _ => {
                return Err(err(
                    header_line + 1,
                    1,
                    format!("no time column (time_s, time or time_ms) in the header: {header}"),
                ))
            }
        };
    enum Cmd {
        Speed(usize),
        Duty(usize),
    }
    let mut cmd_cols = Vec::new();
    let mut sim_cols = Vec::new();
    for &n in wheels {
        let cmd = match (
            column_of(&format!("wheel{n}_rad_s")),
            column_of(&format!("wheel{n}_duty")),
        ) {
            (Some(c), _) => Cmd::Speed(c),
            (None, Some(c)) => Cmd::Duty(c),
            (None, None) => {
                return Err(err(
                    header_line + 1,
                    1,
                    format!(
                        "no command column for wheel {n}: add wheel{n}_rad_s (speed, rad/s) or \
                         wheel{n}_duty (−1…1)"
                    ),
                ))
            }
        };
        cmd_cols.push(cmd);
        sim_cols.push(column_of(&format!("wheel{n}_a")));
    }
    let has_sim = sim_cols.iter().all(Option::is_some);
    let mut times = Vec::new();
    let mut rows_cmd: Vec<Vec<WheelCommand>> = Vec::new();
    let mut rows_sim: Vec<Vec<Scalar>> = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let cell = |c: usize| -> Result<Scalar> {
            let Some(s) = cells.get(c) else {
                return Err(err(
                    i + 1,
                    line.len() + 1,
                    format!(
                        "short row: {} cells, column {} ({}) is missing",
                        cells.len(),
                        c + 1,
                        names[c]
                    ),
                ));
            };
            let column = cells[..c].iter().map(|x| x.len() + 1).sum::<usize>() + 1;
            s.parse::<Scalar>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(
                        i + 1,
                        column,
                        format!("`{s}` in column {} is not a number", names[c]),
                    )
                })
        };
        let t = cell(time_col)? * time_scale;
        if let Some(&prev) = times.last() {
            if t <= prev {
                return Err(err(
                    i + 1,
                    1,
                    format!("time goes from {prev} s to {t} s: it must increase"),
                ));
            }
        }
        times.push(t);
        let mut row = Vec::with_capacity(cmd_cols.len());
        for c in &cmd_cols {
            row.push(match *c {
                Cmd::Speed(c) => WheelCommand::Speed(cell(c)?),
                Cmd::Duty(c) => {
                    let d = cell(c)?;
                    if !(-1.0..=1.0).contains(&d) {
                        return Err(err(
                            i + 1,
                            1,
                            format!("duty {d} in {} is outside −1…1", names[c]),
                        ));
                    }
                    WheelCommand::Duty(d)
                }
            });
        }
        rows_cmd.push(row);
        if has_sim {
            let mut row = Vec::with_capacity(sim_cols.len());
            for c in sim_cols.iter().flatten() {
                row.push(cell(*c)?);
            }
            rows_sim.push(row);
        }
    }
    if times.len() < 2 {
        return Err(err(
            header_line + 2,
            1,
            format!("{} data rows: at least 2 are needed to replay", times.len()),
        ));
    }
    let period_s = period.as_secs_f64();
    let (t0, t1) = (times[0], times[times.len() - 1]);
    if t1 - t0 > crate::simulate::MAX_DURATION_S {
        return Err(err(
            header_line + 2,
            1,
            format!(
                "the file spans {:.0} s; at most {} s are replayed",
                t1 - t0,
                crate::simulate::MAX_DURATION_S
            ),
        ));
    }
    let ticks = ((t1 - t0) / period_s).floor() as usize + 1;
    let mut commands = Vec::with_capacity(ticks);
    let mut simulated_a = Vec::with_capacity(if has_sim { ticks } else { 0 });
    for k in 0..ticks {
        let t = t0 + k as Scalar * period_s;
        let (i, f) = locate(&times, t);
        // Zero-order hold: the row at or before t (the next row once t reaches it).
        let held = if f >= 1.0 { i + 1 } else { i };
        commands.push(rows_cmd[held].clone());
        if has_sim {
            let (a, b) = (&rows_sim[i], rows_sim.get(i + 1).unwrap_or(&rows_sim[i]));
            simulated_a.push(a.iter().zip(b).map(|(x, y)| x + (y - x) * f).collect());
        }
    }
    Ok(Replay {
        wheels: wheel_bytes(wheels)?,
        commands,
        simulated_a,
        body: Vec::new(),
        moves: Vec::new(),
        origin: format!("csv {}", path.display()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_loop_square_turns_counter_clockwise_on_diff2() {
        let p = Params::builtin("diff2").unwrap();
        let ol =
            OpenLoop::square(&p, 0.4, Duration::from_secs(2), Duration::from_secs(1), 2).unwrap();
        // Straight: both wheels forward at the full duty.
        assert_eq!(ol.duties_at(Duration::from_millis(500)), &[0.4, 0.4]);
        // Turn (2…3 s), counter-clockwise: M1 (left) backwards, M2 (right) forwards.
        let turn = ol.duties_at(Duration::from_millis(2500));
        assert!(
            (turn[0] + 0.4).abs() < 1e-12 && (turn[1] - 0.4).abs() < 1e-12,
            "{turn:?}"
        );
        // The cycle is 11 s and repeats.
        assert_eq!(ol.duties_at(Duration::from_millis(11_500)), &[0.4, 0.4]);
    }

    #[test]
    fn open_loop_square_on_omni3_moves_forward_without_spinning() {
        let p = Params::builtin("omni3").unwrap();
        let k = Kinematics::new(&p).unwrap();
        let ol =
            OpenLoop::square(&p, 0.5, Duration::from_secs(1), Duration::from_secs(1), 3).unwrap();
        let duties = ol.duties_at(Duration::from_millis(100));
        // The twist those wheel speeds give: forward only, no rotation.
        let twist = k.forward(duties);
        assert!(
            twist.x > 0.0 && twist.y.abs() < 1e-9 && twist.z.abs() < 1e-9,
            "{twist:?}"
        );
        assert!(duties.iter().all(|d| d.abs() <= 0.5 + 1e-12));
    }

    #[test]
    fn open_loop_square_on_omni4_strafes_and_reverses_without_turning() {
        let p = Params::builtin("omni4").unwrap();
        let k = Kinematics::new(&p).unwrap();
        let ol =
            OpenLoop::square(&p, 0.5, Duration::from_secs(1), Duration::from_secs(3), 4).unwrap();
        // Legs of 1 s each: forward, left, back, right; the turn time is not used.
        let twist_at = |ms| k.forward(ol.duties_at(Duration::from_millis(ms)));
        let (fwd, left, back, right) = (
            twist_at(500),
            twist_at(1500),
            twist_at(2500),
            twist_at(3500),
        );
        assert!(
            fwd.x > 0.0 && fwd.y.abs() < 1e-9 && fwd.z.abs() < 1e-9,
            "{fwd:?}"
        );
        assert!(
            left.y > 0.0 && left.x.abs() < 1e-9 && left.z.abs() < 1e-9,
            "{left:?}"
        );
        assert!(
            back.x < 0.0 && back.y.abs() < 1e-9 && back.z.abs() < 1e-9,
            "{back:?}"
        );
        assert!(
            right.y < 0.0 && right.x.abs() < 1e-9 && right.z.abs() < 1e-9,
            "{right:?}"
        );
        // The cycle is 4 s.
        assert_eq!(
            ol.duties_at(Duration::from_millis(4500)),
            ol.duties_at(Duration::from_millis(500))
        );
    }

    #[test]
    fn csv_replay_holds_commands_and_interpolates_currents() {
        let csv = "time_s,wheel1_rad_s,wheel2_duty,wheel1_a,wheel2_a\n0,1,0.1,0.2,0.3\n0.01,2,0.2,0.4,0.5\n0.02,3,0.3,0.6,0.7\n";
        let r = replay_from_csv_str(csv, Path::new("t.csv"), Duration::from_millis(5), &[1, 2])
            .unwrap();
        assert_eq!(r.len(), 5);
        assert_eq!(
            r.commands[1],
            vec![WheelCommand::Speed(1.0), WheelCommand::Duty(0.1)]
        );
        assert_eq!(
            r.commands[2],
            vec![WheelCommand::Speed(2.0), WheelCommand::Duty(0.2)]
        );
        assert!((r.simulated_a[1][0] - 0.3).abs() < 1e-12);
        assert!((r.simulated_a[4][1] - 0.7).abs() < 1e-12);
    }

    #[test]
    fn csv_replay_errors_name_line_and_column() {
        let p = Path::new("bad.csv");
        let period = Duration::from_millis(5);
        let e = replay_from_csv_str("time_s,wheel1_rad_s\n0,1\n0.1,x\n", p, period, &[1])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("bad.csv:3:5:") && e.contains("`x`"), "{e}");
        let e = replay_from_csv_str("time_s,wheel2_rad_s\n0,1\n", p, period, &[1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no command column for wheel 1"), "{e}");
        let e = replay_from_csv_str("t,wheel1_rad_s\n0,1\n", p, period, &[1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no time column"), "{e}");
        let e = replay_from_csv_str("time_ms,wheel1_rad_s\n0,1\n10,1\n5,1\n", p, period, &[1])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("bad.csv:4:1:") && e.contains("must increase"),
            "{e}"
        );
    }
}
