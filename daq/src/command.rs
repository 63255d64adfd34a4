//! What the tick loop commands: a [`WheelCommand`] per wheel per tick, from a [`Commander`].
//!
//! The loop does not know where commands come from. An open-loop profile made from a
//! configuration's kinematics, the HIL replay of a model's commands, a calibration sweep and a
//! person at the terminal UI are all [`Commander`]s; the loop asks one for the tick's commands,
//! sends them to every drive module, then polls every source.
//!
//! ```
//! use std::time::Duration;
//! use rig_daq::command::{Commander, ProfileCommander, TickContext, WheelCommand};
//! use rig_daq::config::CommandProfile;
//!
//! let mut c = ProfileCommander::new(CommandProfile::Constant { duty: 0.25 }).unwrap();
//! let mut out = [WheelCommand::Stop; 2];
//! let mut extra = Vec::new();
//! let cx = TickContext { index: 0, t: Duration::ZERO, host_time: Duration::ZERO };
//! c.command(&cx, &mut out, &mut extra);
//! assert_eq!(out, [WheelCommand::Duty(0.25); 2]);
//! ```

use std::time::Duration;

use crate::config::CommandProfile;
use crate::sample::{BodyState, Sample};

/// What one wheel's drive module is told to do for one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WheelCommand {
    /// Motor output off.
    Stop,
    /// PWM duty, −1…1 of full scale.
    Duty(f64),
    /// Wheel speed set-point, rad/s (positive drives the wheel's hub along its drive direction),
    /// for modules with a speed loop (rig's protocol `SPEED` mode, a Dynamixel's goal velocity).
    Speed(f64),
}

impl WheelCommand {
    /// The value recorded on `/wheel/<n>/command` and its raw integer (duty × 10 000, or
    /// mrad/s, as on the wire).
    pub fn recorded(self) -> (f64, i32, crate::sample::Unit) {
        use crate::sample::Unit;
        match self {
            WheelCommand::Stop => (0.0, 0, Unit::Duty),
            WheelCommand::Duty(d) => (d, (d * 10_000.0).round() as i32, Unit::Duty),
            WheelCommand::Speed(w) => (w, (w * 1000.0).round() as i32, Unit::RadianPerSecond),
        }
    }
}

/// The tick a [`Commander`] is asked about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TickContext {
    /// The tick number k.
    pub index: u64,
    /// The tick's deadline since the loop's first tick was due (k × period for a tick on
    /// time): the time a path or a replay is at.
    pub t: Duration,
    /// The clock's time now (for samples a commander adds).
    pub host_time: Duration,
}

/// Where the tick loop's commands come from.
pub trait Commander: Send {
    /// Fill `out` (one slot per wheel, in the config's wheel order) with this tick's commands;
    /// samples the commander itself produces for this tick (a simulated current) go to `extra`,
    /// stamped with the tick.
    fn command(&mut self, tick: &TickContext, out: &mut [WheelCommand], extra: &mut Vec<Sample>);

    /// True once there is nothing more to command (a replay that reached its end): the loop
    /// stops after the tick on which this first holds.
    fn finished(&self, _tick: &TickContext) -> bool {
        false
    }

    /// What the commander is doing at a tick, for progress lines ("straight 2 of 4"); `None`
    /// when it has nothing to say.
    fn describe(&self, _tick: &TickContext) -> Option<String> {
        None
    }

    /// The body state the commander's model has at a tick (a HIL replay's pose and twist),
    /// recorded on `/model/pose` and `/model/twist`; `None` when it has no model.
    fn body(&self, _tick: &TickContext) -> Option<BodyState> {
        None
    }
}

/// The config's `[command]` profiles that need no model: `none` and `constant`.
///
/// `square` is made from the configuration's kinematics (`rig_hil::lockstep::OpenLoop`), which
/// this crate does not hold: asking for it here is an error, so a rig never drives a square
/// whose wheel signs ignore its configuration.
#[derive(Clone, Debug)]
pub struct ProfileCommander {
    profile: CommandProfile,
}

/// The profile needs a configuration's kinematics.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "the `{0}` command profile is made from the configuration's kinematics: run it through \
     `rig record` (or rig_hil::lockstep::OpenLoop), not the daq crate alone"
)]
pub struct NeedsKinematics(pub &'static str);

impl ProfileCommander {
    /// The commander for `profile`.
    pub fn new(profile: CommandProfile) -> Result<Self, NeedsKinematics> {
        match profile {
            CommandProfile::None | CommandProfile::Constant { .. } => {
                Ok(ProfileCommander { profile })
            }
            CommandProfile::Square { .. } => Err(NeedsKinematics("square")),
        }
    }
}

impl Commander for ProfileCommander {
    fn command(&mut self, _tick: &TickContext, out: &mut [WheelCommand], _extra: &mut Vec<Sample>) {
        let c = match self.profile {
            CommandProfile::Constant { duty } => WheelCommand::Duty(duty),
            _ => WheelCommand::Stop,
        };
        out.fill(c);
    }
}

/// A commander that plays a fixed list of per-tick commands (one row per tick, one column per
/// wheel), then stops every wheel: for tests and scripted runs.
#[derive(Clone, Debug, Default)]
pub struct Playback {
    /// Row k: the commands of tick k.
    pub rows: Vec<Vec<WheelCommand>>,
}

impl Commander for Playback {
    fn command(&mut self, tick: &TickContext, out: &mut [WheelCommand], _extra: &mut Vec<Sample>) {
        match usize::try_from(tick.index)
            .ok()
            .and_then(|k| self.rows.get(k))
        {
            Some(row) => {
                for (o, c) in out.iter_mut().zip(row) {
                    *o = *c;
                }
            }
            None => out.fill(WheelCommand::Stop),
        }
    }

    fn finished(&self, tick: &TickContext) -> bool {
        tick.index + 1 >= self.rows.len() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_is_refused_without_kinematics() {
        let e = ProfileCommander::new(CommandProfile::Square {
            duty: 0.4,
            straight: Duration::from_secs(2),
            turn: Duration::from_secs(1),
        })
        .unwrap_err();
        assert!(e.to_string().contains("kinematics"), "{e}");
    }

    #[test]
    fn recorded_values_match_the_wire_units() {
        assert_eq!(WheelCommand::Duty(-0.25).recorded().1, -2500);
        assert_eq!(WheelCommand::Speed(3.2).recorded().1, 3200);
        assert_eq!(WheelCommand::Stop.recorded().0, 0.0);
    }

    #[test]
    fn playback_plays_its_rows_then_stops() {
        let mut p = Playback {
            rows: vec![
                vec![WheelCommand::Speed(1.0)],
                vec![WheelCommand::Speed(2.0)],
            ],
        };
        let mut out = [WheelCommand::Stop];
        let cx = |index| TickContext {
            index,
            t: Duration::ZERO,
            host_time: Duration::ZERO,
        };
        p.command(&cx(1), &mut out, &mut Vec::new());
        assert_eq!(out, [WheelCommand::Speed(2.0)]);
        assert!(p.finished(&cx(1)) && !p.finished(&cx(0)));
        p.command(&cx(5), &mut out, &mut Vec::new());
        assert_eq!(out, [WheelCommand::Stop]);
    }
}
