//! Control-table items and per-model units, so raw values convert in one place.
//!
//! Addresses and sizes are those of the MX-64(2.0) control table (ROBOTIS e-manual,
//! <https://emanual.robotis.com/docs/en/dxl/mx/mx-64-2/>); see docs/dynamixel.md for sources.

use std::f64::consts::PI;

use super::error::{Error, Result};

/// One control-table item: where it is and how many bytes it has (little-endian on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Item {
    /// Start address.
    pub address: u16,
    /// Size in bytes (1, 2 or 4).
    pub size: u16,
    /// True when the host may write it (RAM area items marked RW).
    pub writable: bool,
}

impl Item {
    /// A read-only item.
    pub const fn ro(address: u16, size: u16) -> Self {
        Item {
            address,
            size,
            writable: false,
        }
    }
    /// A writable item.
    pub const fn rw(address: u16, size: u16) -> Self {
        Item {
            address,
            size,
            writable: true,
        }
    }

    /// One past the last address.
    pub const fn end(&self) -> u16 {
        self.address + self.size
    }
}

/// Model Number (0, 2 B, read-only).
pub const MODEL_NUMBER: Item = Item::ro(0, 2);
/// Model Information (2, 4 B, read-only).
pub const MODEL_INFORMATION: Item = Item::ro(2, 4);
/// Firmware Version (6, 1 B, read-only).
pub const FIRMWARE_VERSION: Item = Item::ro(6, 1);
/// ID (7, 1 B, EEPROM; 0..=252).
pub const ID: Item = Item::rw(7, 1);
/// Baud Rate (8, 1 B, EEPROM; a code, see [`super::timing::baud_of_code`]; default 1 = 57 600).
pub const BAUD_RATE: Item = Item::rw(8, 1);
/// Return Delay Time (9, 1 B, EEPROM; 2 µs units; default 250 = 500 µs).
pub const RETURN_DELAY_TIME: Item = Item::rw(9, 1);
/// Drive Mode (10, 1 B, EEPROM; bit 0 reverse, bit 2 time-based profile).
pub const DRIVE_MODE: Item = Item::rw(10, 1);
/// Operating Mode (11, 1 B, EEPROM; 0 current, 1 velocity, 3 position, 4 extended position,
/// 5 current-based position, 16 PWM).
pub const OPERATING_MODE: Item = Item::rw(11, 1);
/// Secondary (Shadow) ID (12, 1 B, EEPROM; default 255 = none).
pub const SECONDARY_ID: Item = Item::rw(12, 1);
/// Protocol Type (13, 1 B, EEPROM; default 2).
pub const PROTOCOL_TYPE: Item = Item::rw(13, 1);
/// Homing Offset (20, 4 B, EEPROM, signed).
pub const HOMING_OFFSET: Item = Item::rw(20, 4);
/// Moving Threshold (24, 4 B, EEPROM; 0.229 rpm; default 10).
pub const MOVING_THRESHOLD: Item = Item::rw(24, 4);
/// Temperature Limit (31, 1 B, EEPROM; °C).
pub const TEMPERATURE_LIMIT: Item = Item::rw(31, 1);
/// Max Voltage Limit (32, 2 B, EEPROM; 0.1 V).
pub const MAX_VOLTAGE_LIMIT: Item = Item::rw(32, 2);
/// Min Voltage Limit (34, 2 B, EEPROM; 0.1 V).
pub const MIN_VOLTAGE_LIMIT: Item = Item::rw(34, 2);
/// PWM Limit (36, 2 B, EEPROM; default 885 = 100 %).
pub const PWM_LIMIT: Item = Item::rw(36, 2);
/// Current Limit (38, 2 B, EEPROM; 3.36 mA; default 1941).
pub const CURRENT_LIMIT: Item = Item::rw(38, 2);
/// Acceleration Limit (40, 4 B, EEPROM).
pub const ACCELERATION_LIMIT: Item = Item::rw(40, 4);
/// Velocity Limit (44, 4 B, EEPROM, 0.229 rpm; initial 435; 0..=1023).
pub const VELOCITY_LIMIT: Item = Item::rw(44, 4);
/// Max Position Limit (48, 4 B, EEPROM; default 4095).
pub const MAX_POSITION_LIMIT: Item = Item::rw(48, 4);
/// Min Position Limit (52, 4 B, EEPROM; default 0).
pub const MIN_POSITION_LIMIT: Item = Item::rw(52, 4);
/// Shutdown (63, 1 B, EEPROM; which hardware errors shut down; default 52).
pub const SHUTDOWN: Item = Item::rw(63, 1);
/// Torque Enable (64, 1 B; 0 off, 1 on). Items below it are EEPROM: writable only with torque off.
pub const TORQUE_ENABLE: Item = Item::rw(64, 1);
/// LED (65, 1 B).
pub const LED: Item = Item::rw(65, 1);
/// Status Return Level (68, 1 B; 0 Ping only, 1 Ping and Read, 2 all; default 2).
pub const STATUS_RETURN_LEVEL: Item = Item::rw(68, 1);
/// Registered Instruction (69, 1 B, read-only; 1 while a Reg Write waits for Action).
pub const REGISTERED_INSTRUCTION: Item = Item::ro(69, 1);
/// Hardware Error Status (70, 1 B, read-only; bit 5 overload, 4 electrical shock, 3 encoder,
/// 2 overheating, 0 input voltage).
pub const HARDWARE_ERROR_STATUS: Item = Item::ro(70, 1);
/// Velocity I Gain (76, 2 B; default 1920).
pub const VELOCITY_I_GAIN: Item = Item::rw(76, 2);
/// Velocity P Gain (78, 2 B; default 100).
pub const VELOCITY_P_GAIN: Item = Item::rw(78, 2);
/// Position D Gain (80, 2 B).
pub const POSITION_D_GAIN: Item = Item::rw(80, 2);
/// Position I Gain (82, 2 B).
pub const POSITION_I_GAIN: Item = Item::rw(82, 2);
/// Position P Gain (84, 2 B; default 850).
pub const POSITION_P_GAIN: Item = Item::rw(84, 2);
/// Feedforward 2nd Gain (88, 2 B).
pub const FEEDFORWARD_2ND_GAIN: Item = Item::rw(88, 2);
/// Feedforward 1st Gain (90, 2 B).
pub const FEEDFORWARD_1ST_GAIN: Item = Item::rw(90, 2);
/// Bus Watchdog (98, 1 B; 20 ms units, 0 off).
pub const BUS_WATCHDOG: Item = Item::rw(98, 1);
/// Goal PWM (100, 2 B, signed, ±PWM Limit).
pub const GOAL_PWM: Item = Item::rw(100, 2);
/// Goal Current (102, 2 B, signed, current unit of the model).
pub const GOAL_CURRENT: Item = Item::rw(102, 2);
/// Goal Velocity (104, 4 B, signed, 0.229 rpm).
pub const GOAL_VELOCITY: Item = Item::rw(104, 4);
/// Profile Acceleration (108, 4 B; 214.577 rev/min² in velocity-based profiles; 0 = none).
pub const PROFILE_ACCELERATION: Item = Item::rw(108, 4);
/// Profile Velocity (112, 4 B; 0.229 rpm; 0 = none).
pub const PROFILE_VELOCITY: Item = Item::rw(112, 4);
/// Goal Position (116, 4 B).
pub const GOAL_POSITION: Item = Item::rw(116, 4);
/// Realtime Tick (120, 2 B, read-only; ms, wraps after 32767).
pub const REALTIME_TICK: Item = Item::ro(120, 2);
/// Moving (122, 1 B, read-only; 1 while |Present Velocity| > Moving Threshold).
pub const MOVING: Item = Item::ro(122, 1);
/// Moving Status (123, 1 B, read-only; bit 1 profile ongoing, bits 4–5 profile type).
pub const MOVING_STATUS: Item = Item::ro(123, 1);
/// Present PWM (124, 2 B, signed, read-only).
pub const PRESENT_PWM: Item = Item::ro(124, 2);
/// Present Current (126, 2 B, signed, current unit of the model).
pub const PRESENT_CURRENT: Item = Item::ro(126, 2);
/// Present Velocity (128, 4 B, signed, 0.229 rpm).
pub const PRESENT_VELOCITY: Item = Item::ro(128, 4);
/// Present Position (132, 4 B).
pub const PRESENT_POSITION: Item = Item::ro(132, 4);
/// Velocity Trajectory (136, 4 B, signed, read-only; the profile's target velocity).
pub const VELOCITY_TRAJECTORY: Item = Item::ro(136, 4);
/// Position Trajectory (140, 4 B, read-only).
pub const POSITION_TRAJECTORY: Item = Item::ro(140, 4);
/// Present Input Voltage (144, 2 B, 0.1 V).
pub const PRESENT_INPUT_VOLTAGE: Item = Item::ro(144, 2);
/// Present Temperature (146, 1 B, °C).
pub const PRESENT_TEMPERATURE: Item = Item::ro(146, 1);

/// First address of the RAM area; below it is EEPROM.
pub const RAM_START: u16 = 64;

/// Indirect Address `n` (1..=56): 2 B at 168 + 2(n−1) for n ≤ 28, at 578 + 2(n−29) above.
pub fn indirect_address(n: u8) -> Option<Item> {
    match n {
        1..=28 => Some(Item::rw(168 + 2 * (u16::from(n) - 1), 2)),
        29..=56 => Some(Item::rw(578 + 2 * (u16::from(n) - 29), 2)),
        _ => None,
    }
}

/// Indirect Data `n` (1..=56): 1 B at 224 + (n−1) for n ≤ 28, at 634 + (n−29) above.
pub fn indirect_data(n: u8) -> Option<Item> {
    match n {
        1..=28 => Some(Item::rw(224 + (u16::from(n) - 1), 1)),
        29..=56 => Some(Item::rw(634 + (u16::from(n) - 29), 1)),
        _ => None,
    }
}

/// Servo models rig knows, with the units of their items.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Model {
    /// MX-64T/R/AT/AR with the MX(2.0) firmware (Protocol 2.0), model number 311.
    Mx64,
}

impl Model {
    /// Model for a model number read from address 0.
    pub fn from_model_number(n: u16) -> Option<Self> {
        match n {
            311 => Some(Model::Mx64),
            _ => None,
        }
    }

    /// Model number stored at address 0.
    pub fn model_number(self) -> u16 {
        match self {
            Model::Mx64 => 311,
        }
    }

    /// Amps per raw unit of Present/Goal Current ("about 3.36 mA" on MX-64(2.0)).
    pub fn current_unit_a(self) -> f64 {
        match self {
            Model::Mx64 => 3.36e-3,
        }
    }

    /// rpm per raw unit of Present/Goal Velocity (0.229 rpm).
    pub fn velocity_unit_rpm(self) -> f64 {
        match self {
            Model::Mx64 => 0.229,
        }
    }

    /// No-load speed of the output shaft at 12 V, rad/s (63 rpm on MX-64(2.0)).
    pub fn no_load_rad_s(self) -> f64 {
        match self {
            Model::Mx64 => 63.0 * 2.0 * PI / 60.0,
        }
    }

    /// rad/s per raw unit of velocity.
    pub fn velocity_unit_rad_s(self) -> f64 {
        self.velocity_unit_rpm() * 2.0 * PI / 60.0
    }

    /// Present Current raw value (signed 16-bit) to amps.
    pub fn current_a(self, raw: i16) -> f64 {
        f64::from(raw) * self.current_unit_a()
    }

    /// Velocity raw value (signed 32-bit) to rad/s at the output shaft.
    pub fn velocity_rad_s(self, raw: i32) -> f64 {
        f64::from(raw) * self.velocity_unit_rad_s()
    }

    /// rad/s to the nearest raw velocity value; non-finite or out-of-i32 values are errors
    /// (the servo itself further limits to ±Velocity Limit(44) with a Data Limit error).
    pub fn velocity_raw(self, velocity_rad_s: f64) -> Result<i32> {
        let raw = (velocity_rad_s / self.velocity_unit_rad_s()).round();
        if raw.is_finite() && raw >= f64::from(i32::MIN) && raw <= f64::from(i32::MAX) {
            Ok(raw as i32)
        } else {
            Err(Error::OutOfRange {
                value: velocity_rad_s,
                unit: "rad/s",
                raw: raw as i64,
                min: i64::from(i32::MIN),
                max: i64::from(i32::MAX),
            })
        }
    }

    /// Amps to the nearest raw current value (signed 16-bit).
    pub fn current_raw(self, current_a: f64) -> Result<i16> {
        let raw = (current_a / self.current_unit_a()).round();
        if raw.is_finite() && raw >= f64::from(i16::MIN) && raw <= f64::from(i16::MAX) {
            Ok(raw as i16)
        } else {
            Err(Error::OutOfRange {
                value: current_a,
                unit: "A",
                raw: raw as i64,
                min: i64::from(i16::MIN),
                max: i64::from(i16::MAX),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mx64_units() {
        let m = Model::Mx64;
        assert_eq!(Model::from_model_number(311), Some(m));
        assert_eq!(Model::from_model_number(310), None); // MX-64 on Protocol 1.0
                                                         // 1000 raw = 3.36 A; -298 raw = -1.00128 A.
        assert!((m.current_a(1000) - 3.36).abs() < 1e-12);
        assert!((m.current_a(-298) + 1.00128).abs() < 1e-12);
        // 100 raw = 22.9 rpm = 2.39809 rad/s.
        assert!((m.velocity_rad_s(100) - 22.9 * 2.0 * PI / 60.0).abs() < 1e-12);
        assert_eq!(m.velocity_raw(22.9 * 2.0 * PI / 60.0).unwrap(), 100);
        assert_eq!(m.velocity_raw(-1.0).unwrap(), -42); // -1 rad/s = -9.549 rpm = -41.7 raw
        assert_eq!(m.current_raw(1.0).unwrap(), 298); // 1 A / 3.36 mA = 297.6
        assert!(matches!(
            m.velocity_raw(f64::NAN),
            Err(Error::OutOfRange { .. })
        ));
        assert!(matches!(
            m.current_raw(200.0),
            Err(Error::OutOfRange { .. })
        ));
    }

    #[test]
    fn indirect_items() {
        assert_eq!(indirect_address(1), Some(Item::rw(168, 2)));
        assert_eq!(indirect_address(28), Some(Item::rw(222, 2)));
        assert_eq!(indirect_address(29), Some(Item::rw(578, 2)));
        assert_eq!(indirect_address(56), Some(Item::rw(632, 2)));
        assert_eq!(indirect_data(28), Some(Item::rw(251, 1)));
        assert_eq!(indirect_data(56), Some(Item::rw(661, 1)));
        assert_eq!((indirect_address(0), indirect_data(57)), (None, None));
    }
}
