//! The MX-64(2.0) control table as data: every item's address, size, access, factory default
//! and the range the servo accepts, from the ROBOTIS e-manual (sources in docs/dynamixel.md).
//!
//! The mock servo builds its table from [`specs`] and polices writes with [`Spec::check`]; the
//! host side only needs the [`Item`] constants of [`super::control_table`].
//!
//! ```
//! use rig_drivers::dynamixel::control_table as ct;
//! use rig_drivers::dynamixel::mx64::{spec_at, Range};
//!
//! let rdt = spec_at(ct::RETURN_DELAY_TIME.address).unwrap();
//! assert_eq!((rdt.name, rdt.default), ("Return Delay Time", 250));
//! assert_eq!(rdt.range, Range::Fixed(0, 254));
//! ```

use super::control_table::{self as ct, Item};
use super::error::StatusErrorKind;

/// One past the last address of the table (Indirect Data 56 is at 661).
pub const TABLE_END: u16 = 662;

/// What values an item accepts, and which error answers the others.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Range {
    /// Read-only: a write is an Access error (0x07).
    ReadOnly,
    /// `min..=max`; outside is a Data Range error (0x04).
    Fixed(i64, i64),
    /// One of these values; others are a Data Range error (0x04).
    OneOf(&'static [i64]),
    /// `-limit..=limit` where `limit` is the value of another item; outside is a Data Limit
    /// error (0x06), as for Goal Velocity beyond Velocity Limit(44).
    PlusMinus(Item),
    /// Goal Position: Min..=Max Position Limit (48, 52) in position control mode (3), else
    /// ±1 048 575; outside is a Data Limit error (0x06).
    GoalPosition,
}

/// One control-table item with what the servo knows about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Spec {
    /// Address, size and access.
    pub item: Item,
    /// The e-manual's name.
    pub name: &'static str,
    /// Value after a factory reset (the e-manual's "initial value"; 0 where it gives "-").
    pub default: i64,
    /// Whether the value is signed (two's complement over its size).
    pub signed: bool,
    /// Accepted values.
    pub range: Range,
}

const fn rw(item: Item, name: &'static str, default: i64, range: Range) -> Spec {
    Spec {
        item,
        name,
        default,
        signed: false,
        range,
    }
}

const fn signed(item: Item, name: &'static str, default: i64, range: Range) -> Spec {
    Spec {
        item,
        name,
        default,
        signed: true,
        range,
    }
}

const fn ro(item: Item, name: &'static str, default: i64, signed: bool) -> Spec {
    Spec {
        item,
        name,
        default,
        signed,
        range: Range::ReadOnly,
    }
}

const GAIN: Range = Range::Fixed(0, 16_383);

/// The named items in address order (the indirect ones come from [`spec_at`] / [`specs`]).
pub const NAMED: [Spec; 52] = [
    ro(ct::MODEL_NUMBER, "Model Number", 311, false),
    ro(ct::MODEL_INFORMATION, "Model Information", 0, false),
    ro(ct::FIRMWARE_VERSION, "Firmware Version", 0, false),
    rw(ct::ID, "ID", 1, Range::Fixed(0, 252)),
    rw(ct::BAUD_RATE, "Baud Rate", 1, Range::Fixed(0, 7)),
    rw(
        ct::RETURN_DELAY_TIME,
        "Return Delay Time",
        250,
        Range::Fixed(0, 254),
    ),
    rw(ct::DRIVE_MODE, "Drive Mode", 0, Range::OneOf(&[0, 1, 4, 5])),
    rw(
        ct::OPERATING_MODE,
        "Operating Mode",
        3,
        Range::OneOf(&[0, 1, 3, 4, 5, 16]),
    ),
    rw(ct::SECONDARY_ID, "Secondary ID", 255, Range::Fixed(0, 255)),
    rw(ct::PROTOCOL_TYPE, "Protocol Type", 2, Range::Fixed(1, 2)),
    signed(
        ct::HOMING_OFFSET,
        "Homing Offset",
        0,
        Range::Fixed(-1_044_479, 1_044_479),
    ),
    rw(
        ct::MOVING_THRESHOLD,
        "Moving Threshold",
        10,
        Range::Fixed(0, 1023),
    ),
    rw(
        ct::TEMPERATURE_LIMIT,
        "Temperature Limit",
        80,
        Range::Fixed(0, 100),
    ),
    rw(
        ct::MAX_VOLTAGE_LIMIT,
        "Max Voltage Limit",
        160,
        Range::Fixed(95, 160),
    ),
    rw(
        ct::MIN_VOLTAGE_LIMIT,
        "Min Voltage Limit",
        95,
        Range::Fixed(95, 160),
    ),
    rw(ct::PWM_LIMIT, "PWM Limit", 885, Range::Fixed(0, 885)),
    rw(
        ct::CURRENT_LIMIT,
        "Current Limit",
        1941,
        Range::Fixed(0, 1941),
    ),
    rw(
        ct::ACCELERATION_LIMIT,
        "Acceleration Limit",
        32_767,
        Range::Fixed(0, 32_767),
    ),
    rw(
        ct::VELOCITY_LIMIT,
        "Velocity Limit",
        435,
        Range::Fixed(0, 1023),
    ),
    rw(
        ct::MAX_POSITION_LIMIT,
        "Max Position Limit",
        4095,
        Range::Fixed(0, 4095),
    ),
    rw(
        ct::MIN_POSITION_LIMIT,
        "Min Position Limit",
        0,
        Range::Fixed(0, 4095),
    ),
    rw(ct::SHUTDOWN, "Shutdown", 52, Range::Fixed(0, 255)),
    rw(ct::TORQUE_ENABLE, "Torque Enable", 0, Range::Fixed(0, 1)),
    rw(ct::LED, "LED", 0, Range::Fixed(0, 1)),
    rw(
        ct::STATUS_RETURN_LEVEL,
        "Status Return Level",
        2,
        Range::Fixed(0, 2),
    ),
    ro(
        ct::REGISTERED_INSTRUCTION,
        "Registered Instruction",
        0,
        false,
    ),
    ro(ct::HARDWARE_ERROR_STATUS, "Hardware Error Status", 0, false),
    rw(ct::VELOCITY_I_GAIN, "Velocity I Gain", 1920, GAIN),
    rw(ct::VELOCITY_P_GAIN, "Velocity P Gain", 100, GAIN),
    rw(ct::POSITION_D_GAIN, "Position D Gain", 0, GAIN),
    rw(ct::POSITION_I_GAIN, "Position I Gain", 0, GAIN),
    rw(ct::POSITION_P_GAIN, "Position P Gain", 850, GAIN),
    rw(ct::FEEDFORWARD_2ND_GAIN, "Feedforward 2nd Gain", 0, GAIN),
    rw(ct::FEEDFORWARD_1ST_GAIN, "Feedforward 1st Gain", 0, GAIN),
    rw(ct::BUS_WATCHDOG, "Bus Watchdog", 0, Range::Fixed(0, 127)),
    signed(ct::GOAL_PWM, "Goal PWM", 0, Range::PlusMinus(ct::PWM_LIMIT)),
    signed(
        ct::GOAL_CURRENT,
        "Goal Current",
        0,
        Range::PlusMinus(ct::CURRENT_LIMIT),
    ),
    signed(
        ct::GOAL_VELOCITY,
        "Goal Velocity",
        0,
        Range::PlusMinus(ct::VELOCITY_LIMIT),
    ),
    rw(
        ct::PROFILE_ACCELERATION,
        "Profile Acceleration",
        0,
        Range::Fixed(0, 32_767),
    ),
    rw(
        ct::PROFILE_VELOCITY,
        "Profile Velocity",
        0,
        Range::Fixed(0, 32_767),
    ),
    signed(ct::GOAL_POSITION, "Goal Position", 0, Range::GoalPosition),
    ro(ct::REALTIME_TICK, "Realtime Tick", 0, false),
    ro(ct::MOVING, "Moving", 0, false),
    ro(ct::MOVING_STATUS, "Moving Status", 0, false),
    ro(ct::PRESENT_PWM, "Present PWM", 0, true),
    ro(ct::PRESENT_CURRENT, "Present Current", 0, true),
    ro(ct::PRESENT_VELOCITY, "Present Velocity", 0, true),
    ro(ct::PRESENT_POSITION, "Present Position", 0, true),
    ro(ct::VELOCITY_TRAJECTORY, "Velocity Trajectory", 0, true),
    ro(ct::POSITION_TRAJECTORY, "Position Trajectory", 0, true),
    ro(ct::PRESENT_INPUT_VOLTAGE, "Present Input Voltage", 0, false),
    ro(ct::PRESENT_TEMPERATURE, "Present Temperature", 0, false),
];

/// The indirect item starting at `address`, if any: Indirect Address n (default: the address
/// of Indirect Data n; accepts 64..=661) or Indirect Data n.
fn indirect_at(address: u16) -> Option<Spec> {
    (1..=56u8).find_map(|n| {
        let a = ct::indirect_address(n)?;
        let d = ct::indirect_data(n)?;
        if a.address == address {
            Some(rw(
                a,
                "Indirect Address",
                i64::from(d.address),
                Range::Fixed(i64::from(ct::RAM_START), i64::from(TABLE_END) - 1),
            ))
        } else if d.address == address {
            Some(rw(d, "Indirect Data", 0, Range::Fixed(0, 255)))
        } else {
            None
        }
    })
}

/// The item that starts at `address`.
pub fn spec_at(address: u16) -> Option<Spec> {
    NAMED
        .iter()
        .find(|s| s.item.address == address)
        .copied()
        .or_else(|| indirect_at(address))
}

/// The item that covers `address` (starts at or before it), if any.
pub fn spec_covering(address: u16) -> Option<Spec> {
    (address.saturating_sub(3)..=address)
        .rev()
        .filter_map(spec_at)
        .find(|s| s.item.address <= address && address < s.item.end())
}

/// Every item, named and indirect, in address order.
pub fn specs() -> Vec<Spec> {
    let mut all: Vec<Spec> = NAMED.to_vec();
    all.extend((0..TABLE_END).filter_map(indirect_at));
    all.sort_by_key(|s| s.item.address);
    all
}

impl Spec {
    /// Decode this item's raw little-endian value (sign-extended if signed).
    pub fn decode(&self, raw: u32) -> i64 {
        let bits = 8 * u32::from(self.item.size.min(4));
        if self.signed && bits < 64 {
            let shift = 64 - bits;
            (i64::from(raw) << shift) >> shift
        } else {
            i64::from(raw)
        }
    }

    /// Check `value` against the range; `limit` reads another item's value (decoded) and
    /// `mode` is the Operating Mode. The error the servo answers with, if any.
    pub fn check(
        &self,
        value: i64,
        mode: i64,
        limit: impl Fn(Item) -> i64,
    ) -> Result<(), StatusErrorKind> {
        let ok = match self.range {
            Range::ReadOnly => return Err(StatusErrorKind::Access),
            Range::Fixed(min, max) => (min..=max).contains(&value),
            Range::OneOf(values) => values.contains(&value),
            Range::PlusMinus(item) => {
                let l = limit(item).abs();
                return if (-l..=l).contains(&value) {
                    Ok(())
                } else {
                    Err(StatusErrorKind::DataLimit)
                };
            }
            Range::GoalPosition => {
                let ok = if mode == 3 {
                    (limit(ct::MIN_POSITION_LIMIT)..=limit(ct::MAX_POSITION_LIMIT)).contains(&value)
                } else {
                    (-1_048_575..=1_048_575).contains(&value)
                };
                return if ok {
                    Ok(())
                } else {
                    Err(StatusErrorKind::DataLimit)
                };
            }
        };
        if ok {
            Ok(())
        } else {
            Err(StatusErrorKind::DataRange)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_are_sorted_disjoint_and_inside_the_table() {
        let all = specs();
        assert_eq!(all.len(), 52 + 112);
        for w in all.windows(2) {
            assert!(
                w[0].item.end() <= w[1].item.address,
                "{:?} / {:?}",
                w[0],
                w[1]
            );
        }
        assert!(all.iter().all(|s| s.item.end() <= TABLE_END));
        // Defaults fit their ranges.
        for s in all.iter().filter(|s| s.range != Range::ReadOnly) {
            assert_eq!(
                s.check(s.default, 3, |i| if i == ct::MIN_POSITION_LIMIT {
                    0
                } else {
                    4095
                }),
                Ok(()),
                "default of {} out of range",
                s.name
            );
        }
    }

    #[test]
    fn covering_and_ranges() {
        assert_eq!(spec_covering(130).map(|s| s.name), Some("Present Velocity"));
        assert_eq!(spec_covering(150), None);
        assert_eq!(spec_at(168).map(|s| s.default), Some(224));
        assert_eq!(spec_at(578).map(|s| s.default), Some(634));
        let mode = spec_at(11).unwrap();
        assert_eq!(mode.check(2, 3, |_| 0), Err(StatusErrorKind::DataRange));
        assert_eq!(mode.check(16, 3, |_| 0), Ok(()));
        let v = spec_at(104).unwrap();
        assert_eq!(v.decode(u32::MAX), -1);
        assert_eq!(v.check(-436, 1, |_| 435), Err(StatusErrorKind::DataLimit));
    }
}
