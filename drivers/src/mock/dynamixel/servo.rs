//! One mock servo: its control table (the whole MX-64(2.0) table of [`mx64`]), the write rules
//! of the e-manual, and the motion model that keeps the status items moving.

use std::f64::consts::PI;
use std::time::Duration;

use crate::dynamixel::control_table::{self as ct, Item};
use crate::dynamixel::mx64::{self, Spec, TABLE_END};
use crate::dynamixel::packet::Status;
use crate::dynamixel::timing;
use crate::dynamixel::StatusErrorKind;

use super::ServoConfig;

/// How long a servo stays silent after Reboot or Factory Reset, on the chain's clock. The
/// e-manual gives no boot time; this is a guess of the right order (unverified).
pub const BOOT_TIME: Duration = Duration::from_millis(200);

/// Realtime Tick(120) wraps after this many ms.
const TICK_WRAP_MS: u128 = 32_768;

/// Profile Acceleration(108) unit in a velocity-based profile: 214.577 rev/min².
const PROFILE_ACCELERATION_UNIT_RPM_PER_MIN: f64 = 214.577;

/// The Clear instruction's parameters (clear the multi-turn count).
pub const CLEAR_MULTI_TURN: [u8; 5] = [0x01, 0x44, 0x58, 0x4C, 0x22];

pub(super) struct Servo {
    pub config: ServoConfig,
    table: Vec<u8>,
    /// Shaft velocity, rad/s.
    pub velocity_rad_s: f64,
    /// Velocity Trajectory of the profile, rad/s.
    trajectory_rad_s: f64,
    position_rad: f64,
    updated: Duration,
    pub silent: bool,
    /// Silent until this time after a Reboot or Factory Reset.
    pub booting_until: Option<Duration>,
    /// A Reg Write waiting for Action: address and data.
    registered: Option<(u16, Vec<u8>)>,
}

impl Servo {
    pub fn new(config: ServoConfig, now: Duration) -> Self {
        let mut s = Servo {
            table: vec![0; usize::from(TABLE_END)],
            velocity_rad_s: 0.0,
            trajectory_rad_s: 0.0,
            position_rad: 0.0,
            updated: now,
            silent: false,
            booting_until: None,
            registered: None,
            config,
        };
        s.reset(|_| true);
        s.put(ct::ID, u32::from(s.config.id));
        let baud = timing::code_of_baud(s.config.baud).unwrap_or(1);
        s.put(ct::BAUD_RATE, u32::from(baud));
        s
    }

    /// Put the factory default into every item `which` selects; fixed identity items after.
    fn reset(&mut self, which: impl Fn(&Spec) -> bool) {
        for spec in mx64::specs().iter().filter(|s| which(s)) {
            self.put(spec.item, spec.default as u32);
        }
        self.put(
            ct::MODEL_NUMBER,
            u32::from(self.config.model.model_number()),
        );
        self.put(
            ct::FIRMWARE_VERSION,
            u32::from(self.config.firmware_version),
        );
        self.put(ct::PRESENT_INPUT_VOLTAGE, 120);
        self.put(ct::PRESENT_TEMPERATURE, 30);
        self.registered = None;
    }

    pub fn get(&self, item: Item) -> u32 {
        let a = usize::from(item.address);
        let n = usize::from(item.size.min(4));
        self.table.get(a..a + n).map_or(0, |b| {
            b.iter().rev().fold(0, |acc, &b| (acc << 8) | u32::from(b))
        })
    }

    /// The decoded (sign-extended where the item is signed) value of `item`.
    fn value(&self, item: Item) -> i64 {
        let raw = self.get(item);
        mx64::spec_at(item.address).map_or(i64::from(raw), |s| s.decode(raw))
    }

    pub fn put(&mut self, item: Item, value: u32) {
        let a = usize::from(item.address);
        let n = usize::from(item.size.min(4));
        if let Some(dst) = self.table.get_mut(a..a + n) {
            dst.copy_from_slice(&value.to_le_bytes()[..n]);
        }
    }

    /// Its current ID (a write to ID(7) takes effect at once).
    pub fn id(&self) -> u8 {
        self.get(ct::ID) as u8
    }

    pub fn status_return_level(&self) -> u8 {
        self.get(ct::STATUS_RETURN_LEVEL) as u8
    }

    pub fn return_delay(&self) -> u8 {
        self.get(ct::RETURN_DELAY_TIME) as u8
    }

    /// Its baud rate in bps (57 600 for an unknown code, which a range check prevents).
    pub fn baud(&self) -> u32 {
        timing::baud_of_code(self.get(ct::BAUD_RATE) as u8).unwrap_or(57_600)
    }

    pub fn hardware_error(&self) -> u8 {
        self.get(ct::HARDWARE_ERROR_STATUS) as u8
    }

    /// True when it hears packets: not silenced and not booting at `now`.
    pub fn listening(&mut self, now: Duration) -> bool {
        if let Some(t) = self.booting_until {
            if now < t {
                return false;
            }
            self.booting_until = None;
        }
        !self.silent
    }

    /// Advance the motion model and the status items to `now`.
    pub fn advance(&mut self, now: Duration) {
        let dt_s = now.saturating_sub(self.updated).as_secs_f64();
        self.updated = now;
        let model = self.config.model;
        let torque = self.get(ct::TORQUE_ENABLE) != 0;
        // Goal Velocity acts only in velocity control mode; position control is not modelled
        // (the shaft comes to rest).
        let velocity_mode = self.get(ct::OPERATING_MODE) == 1;
        let goal_rad_s = if torque && velocity_mode {
            model.velocity_rad_s(self.value(ct::GOAL_VELOCITY) as i32)
        } else {
            0.0
        };
        // Velocity Trajectory: a step to the goal, or a ramp at Profile Acceleration(108).
        let accel_raw = self.get(ct::PROFILE_ACCELERATION);
        let v0_traj = self.trajectory_rad_s;
        // With torque off there is no profile: the shaft just coasts to rest.
        self.trajectory_rad_s = if accel_raw == 0 || !torque {
            goal_rad_s
        } else {
            let a_rad_s2 =
                f64::from(accel_raw) * PROFILE_ACCELERATION_UNIT_RPM_PER_MIN * 2.0 * PI / 3600.0;
            let step = a_rad_s2 * dt_s;
            v0_traj + (goal_rad_s - v0_traj).clamp(-step, step)
        };
        let target_rad_s = self.trajectory_rad_s;
        // Exact solution of dv/dt = (target - v)/tau over dt (target held at its new value),
        // and its integral for position. A non-positive time constant means no lag at all.
        let tau_s = self.config.lag_tau_s.max(0.0);
        let decay = if tau_s > 0.0 {
            (-dt_s / tau_s).exp()
        } else {
            0.0
        };
        let v0 = self.velocity_rad_s;
        self.velocity_rad_s = target_rad_s + (v0 - target_rad_s) * decay;
        self.position_rad += target_rad_s * dt_s + (v0 - target_rad_s) * tau_s * (1.0 - decay);
        let v = self.velocity_rad_s;
        let current_a = if torque {
            (self.config.idle_current_a + self.config.current_a_per_rad_s * v.abs()) * v.signum()
        } else {
            0.0
        };
        let vel_raw = (v / model.velocity_unit_rad_s()).round() as i32;
        let cur_raw = (current_a / model.current_unit_a()).round() as i16;
        let pos_raw = (self.position_rad / (2.0 * PI) * 4096.0).round() as i32;
        let traj_raw = (target_rad_s / model.velocity_unit_rad_s()).round() as i32;
        // Present PWM: the share of the no-load speed the shaft turns at, of PWM Limit(36).
        let pwm_limit = f64::from(self.get(ct::PWM_LIMIT));
        let pwm_raw = if torque {
            (v / model.no_load_rad_s() * 885.0)
                .clamp(-pwm_limit, pwm_limit)
                .round() as i16
        } else {
            0
        };
        let moving = vel_raw.unsigned_abs() > self.get(ct::MOVING_THRESHOLD);
        // Moving Status: bit 1 while the profile has not reached the goal, bits 4-5 the
        // profile type (0x10 rectangular with an acceleration set, 0x00 no profile).
        let ongoing = (goal_rad_s - target_rad_s).abs() > 1e-9;
        let profile_type = if accel_raw == 0 { 0 } else { 0x10 };
        let moving_status = profile_type | if ongoing { 0x02 } else { 0 };
        let tick_ms = (now.as_millis() % TICK_WRAP_MS) as u32;
        self.put(ct::PRESENT_VELOCITY, vel_raw as u32);
        self.put(ct::PRESENT_CURRENT, u32::from(cur_raw as u16));
        self.put(ct::PRESENT_POSITION, pos_raw as u32);
        self.put(ct::VELOCITY_TRAJECTORY, traj_raw as u32);
        self.put(ct::PRESENT_PWM, u32::from(pwm_raw as u16));
        self.put(ct::MOVING, u32::from(moving));
        self.put(ct::MOVING_STATUS, moving_status);
        self.put(ct::REALTIME_TICK, tick_ms);
    }

    /// Where Indirect Data at `address` points, if `address` is one.
    fn indirect_target(&self, address: u16) -> Option<u16> {
        let n = (1..=56u8).find(|&n| ct::indirect_data(n).is_some_and(|d| d.address == address))?;
        let a = ct::indirect_address(n)?;
        Some(self.get(a) as u16)
    }

    /// Check a write of `data` at `address`: whole writable items only (Access, Data Length),
    /// EEPROM only with torque off (Access), each value in its range (Data Range, Data Limit).
    fn check_write(&self, address: u16, data: &[u8]) -> Result<(), StatusErrorKind> {
        let start = usize::from(address);
        let end = start + data.len();
        if data.is_empty() || end > usize::from(TABLE_END) {
            return Err(StatusErrorKind::Access);
        }
        let torque = self.get(ct::TORQUE_ENABLE) != 0;
        let mode = self.value(ct::OPERATING_MODE);
        let mut at = start;
        while at < end {
            let a = at as u16;
            if let Some(target) = self.indirect_target(a) {
                // Indirect Data writes through to the byte it points at (no range check).
                let ok = mx64::spec_covering(target).is_some_and(|s| {
                    s.range != mx64::Range::ReadOnly && (s.item.address >= ct::RAM_START || !torque)
                });
                if !ok {
                    return Err(StatusErrorKind::Access);
                }
                at += 1;
                continue;
            }
            let Some(spec) = mx64::spec_at(a) else {
                return Err(if mx64::spec_covering(a).is_some() {
                    StatusErrorKind::DataLength
                } else {
                    StatusErrorKind::Access
                });
            };
            if spec.range == mx64::Range::ReadOnly || (a < ct::RAM_START && torque) {
                return Err(StatusErrorKind::Access);
            }
            let item_end = usize::from(spec.item.end());
            if item_end > end {
                return Err(StatusErrorKind::DataLength);
            }
            let raw = data[at - start..item_end - start]
                .iter()
                .rev()
                .fold(0u32, |acc, &b| (acc << 8) | u32::from(b));
            spec.check(spec.decode(raw), mode, |i| self.value(i))?;
            at = item_end;
        }
        let te = usize::from(ct::TORQUE_ENABLE.address);
        if self.hardware_error() != 0 && (start..end).contains(&te) && data[te - start] != 0 {
            // After a shutdown only a reboot turns torque back on.
            return Err(StatusErrorKind::ResultFail);
        }
        Ok(())
    }

    /// Apply a write; the error to answer with, if any.
    pub fn write(&mut self, address: u16, data: &[u8]) -> Result<(), StatusErrorKind> {
        self.check_write(address, data)?;
        for (i, &b) in data.iter().enumerate() {
            let a = address + i as u16;
            let dst = self.indirect_target(a).unwrap_or(a);
            if let Some(slot) = self.table.get_mut(usize::from(dst)) {
                *slot = b;
            }
        }
        Ok(())
    }

    /// Register a write for Action (checked now, applied then).
    pub fn reg_write(&mut self, address: u16, data: &[u8]) -> Result<(), StatusErrorKind> {
        self.check_write(address, data)?;
        self.registered = Some((address, data.to_vec()));
        self.put(ct::REGISTERED_INSTRUCTION, 1);
        Ok(())
    }

    /// Apply the registered write, if any.
    pub fn action(&mut self) -> Result<(), StatusErrorKind> {
        self.put(ct::REGISTERED_INSTRUCTION, 0);
        match self.registered.take() {
            Some((address, data)) => self.write(address, &data),
            None => Ok(()),
        }
    }

    pub fn read(&self, address: u16, len: u16) -> Result<Vec<u8>, StatusErrorKind> {
        let a = usize::from(address);
        let end = a + usize::from(len);
        if len == 0 || end > usize::from(TABLE_END) {
            return Err(StatusErrorKind::Access);
        }
        Ok((address..address + len)
            .map(|x| {
                let src = self.indirect_target(x).unwrap_or(x);
                self.table.get(usize::from(src)).copied().unwrap_or(0)
            })
            .collect())
    }

    /// Reboot: Hardware Error Status cleared, the RAM area back to its defaults, the
    /// multi-turn count gone, silent for [`BOOT_TIME`].
    pub fn reboot(&mut self, now: Duration) {
        self.reset(|s| s.item.address >= ct::RAM_START);
        self.velocity_rad_s = 0.0;
        self.trajectory_rad_s = 0.0;
        self.position_rad = self.position_rad.rem_euclid(2.0 * PI);
        self.updated = now;
        self.booting_until = Some(now + BOOT_TIME);
    }

    /// Factory Reset with `option` (0xFF all, 0x01 all but ID, 0x02 all but ID and Baud Rate),
    /// then a reboot.
    pub fn factory_reset(&mut self, option: u8, now: Duration) -> Result<(), StatusErrorKind> {
        let keep: &[u16] = match option {
            0xFF => &[],
            0x01 => &[ct::ID.address],
            0x02 => &[ct::ID.address, ct::BAUD_RATE.address],
            _ => return Err(StatusErrorKind::DataRange),
        };
        self.reset(|s| !keep.contains(&s.item.address));
        self.reboot(now);
        Ok(())
    }

    /// Clear: the multi-turn count of Present Position, only while stopped.
    pub fn clear(&mut self, params: &[u8]) -> Result<(), StatusErrorKind> {
        if params != CLEAR_MULTI_TURN {
            return Err(StatusErrorKind::DataRange);
        }
        if self.get(ct::MOVING) != 0 {
            return Err(StatusErrorKind::ResultFail);
        }
        self.position_rad = self.position_rad.rem_euclid(2.0 * PI);
        let pos_raw = (self.position_rad / (2.0 * PI) * 4096.0).round() as i32;
        self.put(ct::PRESENT_POSITION, pos_raw as u32);
        Ok(())
    }

    /// A status packet of this servo: `error` plus the alert bit while a hardware error stands.
    pub fn status(&self, error: u8, params: Vec<u8>) -> Status {
        let alert = if self.hardware_error() != 0 { 0x80 } else { 0 };
        Status {
            id: self.id(),
            error: error | alert,
            params,
        }
    }
}
