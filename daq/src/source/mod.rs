//! Sample sources: ADS1115 scans, INA219s, drive-module streams, Dynamixel present current.
//!
//! A [`Source`] is anything that yields [`Sample`]s on a tick. The daemon's tick loop sends each
//! drive module its command, then polls every source once and hands the samples on. Sources
//! apply the wheel's linear calibration ([`crate::calibration::Calibration`]) to produce `value` and keep
//! the reading before calibration in `raw`.
//!
//! Losses are counted where they happen: a source that cannot read (a bus error, a link error)
//! returns an error and the daemon counts [`Source::samples_per_tick`] samples as lost; a drive
//! module counts the gaps in its sample sequence in its [`LinkHealth`].

mod adc;
mod dynamixel;
mod ina;
mod module;

use std::time::Duration;

pub use adc::{Ads1115Source, ScanWheel};
pub use dynamixel::{
    open_dynamixel_chains, ChainOptions, ChainServo, ChainStats, DynamixelSource, FULL_DUTY_RAD_S,
    START_RETURN_DELAY,
};
pub use ina::Ina219Source;
pub use module::{
    ModuleChannel, ModuleSource, IDENTIFY_TIMEOUT, IDENTIFY_TRIES, SERIAL_IDENTIFY_WINDOW,
};

use crate::command::WheelCommand;
use crate::recorder::schema::LinkHealth;
use crate::sample::Sample;
use crate::scheduler::Tick;

/// Why a source could not deliver this tick.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// A sensor on the I²C bus did not answer or answered nonsense.
    #[error("{sensor}: I2C error: {detail}")]
    Bus {
        /// The sensor (e.g. `ads1115 adc0 at 0x48`).
        sensor: String,
        /// The driver's error.
        detail: String,
    },
    /// A drive module's link failed.
    #[error("module {module}: {detail}")]
    Link {
        /// The module's name.
        module: String,
        /// The link's error.
        detail: String,
    },
    /// A sensor answered, but with a reading that is no measurement (an INA219 whose shunt
    /// voltage saturated or whose current register overflowed): refused, not recorded.
    #[error("{sensor}: reading refused: {detail}")]
    Refused {
        /// The sensor.
        sensor: String,
        /// Why.
        detail: String,
    },
    /// A sensor had no new conversion for this tick.
    #[error("{sensor}: no new conversion this tick")]
    NotReady {
        /// The sensor.
        sensor: String,
    },
    /// A device did not answer within its time.
    #[error("{device}: no answer within {waited:?}")]
    Timeout {
        /// The device.
        device: String,
        /// How long rig waited.
        waited: Duration,
    },
    /// A device could not be opened or set up.
    #[error("{device}: cannot open: {detail}")]
    Open {
        /// The device.
        device: String,
        /// Why.
        detail: String,
    },
}

/// Anything that yields samples on a tick.
pub trait Source: Send {
    /// A short name for logs and health topics (a module name, `adc0`, ...).
    fn name(&self) -> &str;

    /// Command the wheel this source drives (drive modules only; others ignore it).
    fn command(&mut self, _tick: &Tick, _command: WheelCommand) -> Result<(), SourceError> {
        Ok(())
    }

    /// Append this tick's samples to `out`. Must not block longer than a small fraction of the
    /// tick period.
    fn poll(&mut self, tick: &Tick, out: &mut Vec<Sample>) -> Result<(), SourceError>;

    /// Link counters, for sources behind a link.
    fn health(&self) -> Option<LinkHealth> {
        None
    }

    /// The device clock against the host clock, for sources that run `TIME_SYNC` (drive
    /// modules).
    fn clock(&self) -> Option<crate::timesync::ClockEstimate> {
        None
    }

    /// Samples a successful poll yields when the host paces the source (ADC scans, INA219s):
    /// what a failed poll or a missed tick loses. 0 for sources that stream on their own clock
    /// and count their own gaps (drive modules).
    fn samples_per_tick(&self) -> u32;

    /// Samples the device itself reported it could not read (a module's "sensor read failed"
    /// flag), so far.
    fn failed_reads(&self) -> u64 {
        0
    }

    /// Whether the source's link is up (`false` while a vanished serial port is reopened in the
    /// background); sources without a link are always up.
    fn connected(&self) -> bool {
        true
    }

    /// Stop whatever the source drives (motor off), at the end of a recording.
    fn stop(&mut self) -> Result<(), SourceError> {
        Ok(())
    }

    /// A fault the device reported since the last call, in words (a drive module's `FAULT
    /// OVERCURRENT`, a servo's hardware error), if any: the tick loop records each as an event
    /// and, with `stop_on_fault`, stops the run on it. Link failures are not faults here; they
    /// come back from [`Source::poll`] and [`Source::command`].
    fn take_fault(&mut self) -> Option<String> {
        None
    }
}
