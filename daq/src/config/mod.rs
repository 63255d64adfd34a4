//! `rig.toml`: the rig configuration, parsed with errors that point at file, line and column.
//!
//! A file names the tick period, the supply voltage, file rotation, the drive modules (serial, CAN, Dynamixel or
//! mock), the ADS1115 converters, and per wheel where its current comes from (an ACS712 on an
//! ADS1115 input, an INA219, or the drive module's own report), with its calibration: inline
//! (`gain`, `offset_a`) or from a calibration file ([`crate::calibration`]).
//!
//! ```
//! let text = r#"
//! [rig]
//! period_ms = 5
//! supply_v = 12.0
//!
//! [[module]]
//! name = "m1"
//! kind = "mock"
//! id = 1
//!
//! [[wheel]]
//! n = 1
//! module = "m1"
//! current = { source = "module", channel = 0 }
//! "#;
//! let config = rig_daq::config::RigConfig::parse(text, "rig.toml".as_ref()).unwrap();
//! assert_eq!(config.period, std::time::Duration::from_millis(5));
//! assert_eq!(config.wheels[0].n, 1);
//! ```
//!
//! Parsing happens in two steps: serde reads the file into position-keeping raw types (syntax,
//! types, unknown keys), then [`build`] checks the meaning (references, ranges, clashes) and
//! reports every problem found, each at its key.

mod build;
mod dynamixel;
mod error;
mod raw;
mod recording;
mod wheels;

use std::path::{Path, PathBuf};
use std::time::Duration;

use rig_drivers::acs712::Acs712;

use crate::calibration::{Calibration, CalibrationFile};
use rig_drivers::ads1115::{Channel, DataRate, Pga};
use rig_drivers::scan::{ScanMode, ScanPlan};

pub use dynamixel::DynamixelChain;
pub use error::{line_col, ConfigError, Diagnostic};
pub use recording::{
    check_rotate_bytes, check_rotate_every, RecordingConfig, BYTES_PER_MB, ROTATE_BYTES,
    ROTATE_EVERY_S,
};

/// One of the five robot configurations rig knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotConfiguration {
    /// Differential drive, 2 conventional wheels.
    Diff2,
    /// Differential (skid-steer) drive, 4 conventional wheels.
    Diff4,
    /// 3 omni wheels at 120°.
    Omni3,
    /// 4 omni wheels.
    Omni4,
    /// 4 mecanum wheels.
    Mecanum4,
}

impl RobotConfiguration {
    /// Every configuration, in the order the docs list them.
    pub const ALL: [RobotConfiguration; 5] = [
        RobotConfiguration::Diff2,
        RobotConfiguration::Diff4,
        RobotConfiguration::Omni3,
        RobotConfiguration::Omni4,
        RobotConfiguration::Mecanum4,
    ];

    /// The name used in files and on the command line (`diff2`, ...).
    pub fn name(self) -> &'static str {
        match self {
            RobotConfiguration::Diff2 => "diff2",
            RobotConfiguration::Diff4 => "diff4",
            RobotConfiguration::Omni3 => "omni3",
            RobotConfiguration::Omni4 => "omni4",
            RobotConfiguration::Mecanum4 => "mecanum4",
        }
    }

    /// The configuration of that name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// How many driven wheels it has.
    pub fn wheel_count(self) -> usize {
        match self {
            RobotConfiguration::Diff2 => 2,
            RobotConfiguration::Omni3 => 3,
            _ => 4,
        }
    }
}

/// A checked rig configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct RigConfig {
    /// The file it was read from (as given).
    pub file: PathBuf,
    /// The file's text, kept so recordings can embed it.
    pub text: String,
    /// A free name for the rig.
    pub name: String,
    /// The robot configuration on the rig, if named.
    pub configuration: Option<RobotConfiguration>,
    /// The tick period.
    pub period: Duration,
    /// The motor supply voltage.
    pub supply_v: f64,
    /// Where recordings go (relative paths in the file are relative to the file's folder).
    pub output_dir: PathBuf,
    /// Run on the virtual clock instead of the host's.
    pub virtual_time: bool,
    /// What the daemon commands the modules to do while it records.
    pub command: CommandProfile,
    /// The live stream.
    pub stream: StreamConfig,
    /// How recordings are split into files.
    pub recording: RecordingConfig,
    /// The drive modules.
    pub modules: Vec<ModuleConfig>,
    /// The ADS1115 converters.
    pub ads1115: Vec<Ads1115Config>,
    /// The wheels, in file order.
    pub wheels: Vec<WheelConfig>,
}

/// The command the daemon sends every tick.
#[derive(Clone, Debug, PartialEq)]
pub enum CommandProfile {
    /// Send only heartbeats: modules stay idle (a sensor-only recording).
    None,
    /// The same duty on every wheel for the whole recording.
    Constant {
        /// Duty, −1…1 of full scale.
        duty: f64,
    },
    /// The 1 m square, open loop: four straights with three 90° counter-clockwise turns on the
    /// spot between them, then repeat. Each wheel's duty comes from the configuration's
    /// kinematics (`rig_hil::lockstep::OpenLoop`: `duty` × the wheel's speed over the largest),
    /// so it needs `[rig] configuration`.
    Square {
        /// Duty, −1…1 of full scale.
        duty: f64,
        /// Length of a straight.
        straight: Duration,
        /// Length of a turn.
        turn: Duration,
    },
}

/// The live stream's settings.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StreamConfig {
    /// Serve the stream at all.
    pub enabled: bool,
    /// The socket path; `None` picks `$XDG_RUNTIME_DIR/rig/record.sock` (or a private folder).
    pub socket: Option<PathBuf>,
}

/// A drive module.
#[derive(Clone, Debug, PartialEq)]
pub struct ModuleConfig {
    /// Its name, referenced by wheels and used in topics (`/link/<name>/health`).
    pub name: String,
    /// Its id on the link (0…126) or on the Dynamixel chain (0…252).
    pub id: u8,
    /// How rig reaches it.
    pub transport: Transport,
}

/// How rig reaches a drive module.
#[derive(Clone, Debug, PartialEq)]
pub enum Transport {
    /// rig's protocol over a serial port.
    Serial {
        /// The port, e.g. `/dev/ttyUSB0`.
        port: PathBuf,
        /// Baud rate.
        baud: u32,
    },
    /// rig's protocol over SocketCAN.
    Can {
        /// The interface, e.g. `can0`.
        interface: String,
    },
    /// A Dynamixel 2.0 servo on a serial chain.
    Dynamixel {
        /// The port, e.g. `/dev/ttyUSB0`.
        port: PathBuf,
        /// Baud rate.
        baud: u32,
        /// Read the chain with Fast Sync Read (0x8A) instead of Sync Read (`fast_sync_read`,
        /// off by default; the servos' firmware must have it). One value per chain.
        fast_sync_read: bool,
    },
    /// An in-process mock drive module on the rig's clock.
    Mock {
        /// Seed of its noise and its faults.
        seed: u64,
        /// Probability that a frame it sends is lost (0…1).
        drop_rate: f64,
        /// Probability that a frame it sends has a bit flipped (0…1): a CRC error on the host.
        corrupt_rate: f64,
        /// Its clock's rate error, ppm.
        drift_ppm: f64,
        /// Its sensor chain's gain against the true current (`sensor_gain`, default 1): the
        /// ACS712 sees `sensor_gain · I + sensor_offset_a`.
        sensor_gain: f64,
        /// Its sensor chain's zero error, A (`sensor_offset_a`, default 0).
        sensor_offset_a: f64,
    },
}

/// An I²C bus.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum I2cBus {
    /// A Linux i2c-dev bus, e.g. `/dev/i2c-1`.
    Linux(PathBuf),
    /// The in-process mock bus.
    Mock,
}

/// ADS1115 operating mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdsMode {
    /// Trigger a conversion per channel per tick.
    SingleShot,
    /// Convert continuously (only sensible with one channel).
    Continuous,
}

/// An ADS1115 converter.
#[derive(Clone, Debug, PartialEq)]
pub struct Ads1115Config {
    /// Its name, referenced by wheels.
    pub name: String,
    /// Its bus.
    pub bus: I2cBus,
    /// 7-bit address (0x48…0x4B).
    pub address: u8,
    /// Data rate (8, 16, 32, 64, 128, 250, 475 or 860).
    pub data_rate_sps: u16,
    /// Full-scale range (6.144, 4.096, 2.048, 1.024, 0.512 or 0.256).
    pub full_scale_v: f64,
    /// Mode.
    pub mode: AdsMode,
    /// The bus clock in kHz, 100 (standard mode, a Raspberry Pi's default) or 400 (fast mode):
    /// the scan plan's I²C transfer times follow it.
    pub i2c_khz: u16,
}

/// An ADS1115 input: the MUX setting, as the datasheet names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AdcInput {
    /// AINx against GND (x = 0…3).
    Single(u8),
    /// AINp − AINn: one of A0-A1, A0-A3, A1-A3, A2-A3.
    Differential(u8, u8),
}

impl AdcInput {
    /// Parse `A0`…`A3` or `A0-A1`, `A0-A3`, `A1-A3`, `A2-A3`.
    pub fn parse(s: &str) -> Option<AdcInput> {
        let pin = |p: &str| -> Option<u8> {
            let d = p.strip_prefix('A').or_else(|| p.strip_prefix('a'))?;
            match d {
                "0" => Some(0),
                "1" => Some(1),
                "2" => Some(2),
                "3" => Some(3),
                _ => None,
            }
        };
        match s.split_once('-') {
            None => pin(s.trim()).map(AdcInput::Single),
            Some((p, n)) => {
                let (p, n) = (pin(p.trim())?, pin(n.trim())?);
                matches!((p, n), (0, 1) | (0, 3) | (1, 3) | (2, 3))
                    .then_some(AdcInput::Differential(p, n))
            }
        }
    }

    /// The driver's name for this input.
    pub fn channel(self) -> Channel {
        Channel::from_bits(u16::from(self.mux()))
    }

    /// The ADS1115 config register's MUX field (0…7).
    pub fn mux(self) -> u8 {
        match self {
            AdcInput::Differential(0, 1) => 0,
            AdcInput::Differential(0, 3) => 1,
            AdcInput::Differential(1, 3) => 2,
            AdcInput::Differential(_, _) => 3,
            AdcInput::Single(x) => 4 + x,
        }
    }
}

impl std::fmt::Display for AdcInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AdcInput::Single(x) => write!(f, "A{x}"),
            AdcInput::Differential(p, n) => write!(f, "A{p}-A{n}"),
        }
    }
}

/// Where a wheel's current comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum CurrentSensor {
    /// An ACS712 Hall sensor on an ADS1115 input.
    Acs712 {
        /// Index into [`RigConfig::ads1115`].
        adc: usize,
        /// The input.
        input: AdcInput,
        /// The sensor: part, measured supply (ratiometric zero and sensitivity), zero trim.
        sensor: Acs712,
    },
    /// An INA219 shunt monitor.
    Ina219 {
        /// Its bus.
        bus: I2cBus,
        /// 7-bit address (0x40…0x4F).
        address: u8,
        /// Shunt resistance.
        shunt_ohm: f64,
        /// Largest current expected (sets the calibration register).
        max_current_a: f64,
    },
    /// The drive module's own report (a Dynamixel's present current for a Dynamixel module).
    Module {
        /// Channel index in the module's samples.
        channel: u8,
        /// The ACS712 behind the module's ADC codes (used when the module sends no amps).
        sensor: Acs712,
    },
}

/// A wheel: its drive module and its current sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct WheelConfig {
    /// Wheel number (1-based, as in topics `/wheel/<n>/current`).
    pub n: u32,
    /// Index into [`RigConfig::modules`] of the module that drives it; `None` for a wheel whose
    /// current is only measured (nothing is commanded).
    pub module: Option<usize>,
    /// The current sensor.
    pub current: CurrentSensor,
    /// The calibration applied to the current: from the wheel's calibration file if it names
    /// one, else its inline `gain` and `offset_a`.
    pub calibration: Calibration,
    /// The calibration file it came from, if any (attached to recordings).
    pub calibration_file: Option<CalibrationFile>,
    /// A measured current (magnitude, calibrated A) above which every motor is stopped at once
    /// (`max_current_a` in the `[[wheel]]` table); `None`: no limit.
    pub max_current_a: Option<f64>,
}

impl RigConfig {
    /// Read and check a configuration file.
    pub fn load(path: &Path) -> Result<RigConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::parse(&text, path)
    }

    /// Check a configuration's text; `file` names it in errors and anchors relative paths.
    pub fn parse(text: &str, file: &Path) -> Result<RigConfig, ConfigError> {
        build::build(text, file).map_err(|diagnostics| ConfigError::Invalid {
            file: file.to_path_buf(),
            diagnostics,
        })
    }

    /// The module driving wheel `w`, if one does.
    pub fn module_of(&self, w: &WheelConfig) -> Option<&ModuleConfig> {
        w.module.and_then(|i| self.modules.get(i))
    }

    /// The scan plan of ADS1115 `adc` (index into [`RigConfig::ads1115`]): the inputs its
    /// wheels read, in file order, at its rate, range and mode; `None` if no wheel reads it.
    /// A config that parsed has every plan checked against its period.
    pub fn scan_plan(&self, adc: usize) -> Option<ScanPlan> {
        let a = self.ads1115.get(adc)?;
        let mut channels = Vec::new();
        let mut sensors = Vec::new();
        for w in &self.wheels {
            if let CurrentSensor::Acs712 {
                adc: i,
                input,
                sensor,
            } = w.current
            {
                if i == adc {
                    channels.push(input.channel());
                    sensors.push(sensor);
                }
            }
        }
        if channels.is_empty() {
            return None;
        }
        let rate = DataRate::from_sps(u32::from(a.data_rate_sps)).unwrap_or(DataRate::Sps860);
        let mode = match a.mode {
            AdsMode::SingleShot => ScanMode::SingleShot,
            AdsMode::Continuous => ScanMode::Continuous,
        };
        let pga_bits = build::ADS_FULL_SCALES_V
            .iter()
            .position(|&v| (v - a.full_scale_v).abs() < 1e-9)
            .unwrap_or(1);
        let bus_timing = if a.i2c_khz == 100 {
            rig_drivers::scan::I2cTiming::standard_mode()
        } else {
            rig_drivers::scan::I2cTiming::fast_mode()
        };
        let mut plan = ScanPlan::new(a.address, &channels, rate, mode)
            .with_pga(Pga::from_bits(pga_bits as u16))
            .with_bus(bus_timing);
        for (c, s) in plan.channels.iter_mut().zip(sensors) {
            c.sensor = Some(s);
        }
        Some(plan)
    }

    /// The wheels reading each ADS1115, as (ADS1115 index, [(wheel n, input)]) in file order:
    /// the inputs its scan plan must convert every tick.
    pub fn ads1115_inputs(&self) -> Vec<(usize, Vec<(u32, AdcInput)>)> {
        (0..self.ads1115.len())
            .map(|i| {
                let inputs = self
                    .wheels
                    .iter()
                    .filter_map(|w| match w.current {
                        CurrentSensor::Acs712 { adc, input, .. } if adc == i => Some((w.n, input)),
                        _ => None,
                    })
                    .collect();
                (i, inputs)
            })
            .collect()
    }
}
