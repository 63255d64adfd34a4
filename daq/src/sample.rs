//! The one sample type every source yields and the recorder writes.
//!
//! A [`Sample`] is one value of one [`Topic`] at one tick: a measured current, a simulated
//! current, a command sent. It is `Copy` and 72 bytes, so sources can hand it around by value at
//! thousands per second without allocating.
//!
//! ```
//! use std::time::Duration;
//! use rig_daq::sample::{Quantity, Sample, Topic, Unit};
//!
//! let s = Sample {
//!     topic: Topic::new(2, Quantity::Current),
//!     tick: 400,
//!     host_time: Duration::from_millis(2000),
//!     device_time_us: Some(1_999_870),
//!     sequence: Some(400),
//!     raw: 13_412,
//!     value: 0.731,
//!     unit: Unit::Ampere,
//! };
//! assert_eq!(s.topic.name(), "/wheel/2/current");
//! assert_eq!(Topic::parse("/wheel/2/current"), Some(s.topic));
//! ```

use std::fmt;
use std::time::Duration;

/// What a sample measures or commands. Each quantity is one MCAP topic per wheel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Quantity {
    /// Measured motor current (`/wheel/<n>/current`).
    Current = 0,
    /// Simulated motor current from the model (`/wheel/<n>/simulated`).
    Simulated = 1,
    /// The command sent to the drive module (`/wheel/<n>/command`).
    Command = 2,
    /// Measured wheel speed (`/wheel/<n>/speed`).
    Speed = 3,
    /// Bus (supply) voltage seen by the sensor (`/wheel/<n>/bus_voltage`).
    BusVoltage = 4,
    /// The tick of the command a drive module reports it had applied when it took a current
    /// sample (`/wheel/<n>/applied`; the `SAMPLE`'s `command_tick`), one per current sample,
    /// with that sample's tick, device time and sequence number.
    Applied = 5,
}

impl Quantity {
    /// Every quantity, in `repr` order.
    pub const ALL: [Quantity; 6] = [
        Quantity::Current,
        Quantity::Simulated,
        Quantity::Command,
        Quantity::Speed,
        Quantity::BusVoltage,
        Quantity::Applied,
    ];

    /// The last element of the topic name.
    pub fn topic_suffix(self) -> &'static str {
        match self {
            Quantity::Current => "current",
            Quantity::Simulated => "simulated",
            Quantity::Command => "command",
            Quantity::Speed => "speed",
            Quantity::BusVoltage => "bus_voltage",
            Quantity::Applied => "applied",
        }
    }

    /// The quantity whose topic suffix is `s`.
    pub fn from_suffix(s: &str) -> Option<Quantity> {
        Quantity::ALL.into_iter().find(|q| q.topic_suffix() == s)
    }
}

/// The identity of a sample's series: which wheel, which quantity. One MCAP channel each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Topic {
    /// Wheel number as in `rig.toml` (`[[wheel]] n`, from 1: `M1` is wheel 1), as in the topic name.
    pub wheel: u8,
    /// What is measured or commanded.
    pub quantity: Quantity,
}

impl Topic {
    /// The topic of `quantity` on wheel `wheel`.
    pub const fn new(wheel: u8, quantity: Quantity) -> Self {
        Topic { wheel, quantity }
    }

    /// The MCAP topic name, `/wheel/<n>/<quantity>`.
    pub fn name(self) -> String {
        format!("/wheel/{}/{}", self.wheel, self.quantity.topic_suffix())
    }

    /// Parse a name made by [`Topic::name`].
    pub fn parse(name: &str) -> Option<Topic> {
        let rest = name.strip_prefix("/wheel/")?;
        let (wheel, suffix) = rest.split_once('/')?;
        Some(Topic {
            wheel: wheel.parse().ok()?,
            quantity: Quantity::from_suffix(suffix)?,
        })
    }
}

impl fmt::Display for Topic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "/wheel/{}/{}", self.wheel, self.quantity.topic_suffix())
    }
}

/// The unit of a sample's calibrated value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Unit {
    /// Amperes.
    Ampere,
    /// Volts.
    Volt,
    /// Radians per second (wheel speed, speed commands).
    RadianPerSecond,
    /// A fraction of full scale, −1…1 (duty commands).
    Duty,
    /// No unit: the value is the raw number.
    Raw,
}

impl Unit {
    /// Every unit.
    pub const ALL: [Unit; 5] = [
        Unit::Ampere,
        Unit::Volt,
        Unit::RadianPerSecond,
        Unit::Duty,
        Unit::Raw,
    ];

    /// The symbol written to recordings: `A`, `V`, `rad/s`, `duty`, `raw`.
    pub fn symbol(self) -> &'static str {
        match self {
            Unit::Ampere => "A",
            Unit::Volt => "V",
            Unit::RadianPerSecond => "rad/s",
            Unit::Duty => "duty",
            Unit::Raw => "raw",
        }
    }

    /// The unit whose symbol is `s`.
    pub fn from_symbol(s: &str) -> Option<Unit> {
        Unit::ALL.into_iter().find(|u| u.symbol() == s)
    }
}

/// One value of one topic at one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Which wheel and quantity.
    pub topic: Topic,
    /// The scheduler tick the sample belongs to.
    pub tick: u64,
    /// Host time on the rig's clock when the sample was taken (since the clock's epoch).
    pub host_time: Duration,
    /// The device's own clock in µs (unwrapped), where the device gives one.
    pub device_time_us: Option<u64>,
    /// The device's sample sequence number (unwrapped), where it gives one.
    pub sequence: Option<u64>,
    /// The raw reading: ADC code, register value or wire value, before calibration.
    pub raw: i32,
    /// The calibrated value, in `unit`.
    pub value: f64,
    /// The unit of `value`.
    pub unit: Unit,
}

/// The model's body at one tick, as a HIL replay simulates it: the pose in the world frame
/// (`/model/pose`) and the twist in the body frame (`/model/twist`).
///
/// The world frame is the path's: the robot starts at the origin heading along +x, angles
/// counter-clockwise. The body frame has x forward and y to the left.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// The tick it belongs to.
    pub tick: u64,
    /// Host time on the rig's clock of the tick.
    pub host_time: Duration,
    /// Position along the world x axis, m.
    pub x_m: f64,
    /// Position along the world y axis, m.
    pub y_m: f64,
    /// Heading, rad (counter-clockwise from +x).
    pub heading_rad: f64,
    /// Forward speed (body x), m/s.
    pub vx_m_s: f64,
    /// Sideways speed (body y, to the left), m/s.
    pub vy_m_s: f64,
    /// Turn rate, rad/s (counter-clockwise).
    pub omega_rad_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_topic_name_parses_back() {
        for wheel in [0u8, 3, 255] {
            for q in Quantity::ALL {
                let t = Topic::new(wheel, q);
                assert_eq!(Topic::parse(&t.name()), Some(t));
                assert_eq!(t.to_string(), t.name());
            }
        }
        assert_eq!(
            Topic::new(1, Quantity::Simulated).name(),
            "/wheel/1/simulated"
        );
        assert_eq!(Topic::parse("/wheel/256/current"), None);
        assert_eq!(Topic::parse("/wheel/1/torque"), None);
        assert_eq!(Topic::parse("/daq/timing"), None);
    }

    #[test]
    fn units_round_trip_through_symbols() {
        for u in Unit::ALL {
            assert_eq!(Unit::from_symbol(u.symbol()), Some(u));
        }
        assert_eq!(Unit::from_symbol("mA"), None);
    }

    #[test]
    fn sample_stays_small() {
        assert!(std::mem::size_of::<Sample>() <= 72);
    }
}
