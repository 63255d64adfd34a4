//! A Dynamixel servo as a drive module: goal velocity from the tick's duty, present current back.

use rig_clock::Clock;
use rig_drivers::dynamixel::control_table::{self as ct, Model};
use rig_drivers::dynamixel::{Bus, Port};

use super::{Source, SourceError};
use crate::calibration::Calibration;
use crate::command::WheelCommand;
use crate::recorder::schema::LinkHealth;
use crate::sample::{Quantity, Sample, Topic, Unit};
use crate::scheduler::Tick;

/// Output-shaft speed that duty 1.0 asks for: the MX-64AT's no-load speed at 12 V (63 rpm).
/// A Dynamixel has no duty command in velocity mode, so the duty profile is scaled to it.
pub const FULL_DUTY_RAD_S: f64 = 63.0 * 2.0 * std::f64::consts::PI / 60.0;

/// Operating Mode(11) value for velocity control.
const VELOCITY_MODE: u32 = 1;

/// Return Delay Time(9) set at start-up: 0 instead of the factory 250 (500 µs), so each answer
/// leaves at once; at 1 Mbps that is what lets a read of every servo fit a 5 ms tick
/// (docs/dynamixel.md, "Timing on a real bus").
pub const START_RETURN_DELAY: u8 = 0;

/// One servo on a Dynamixel bus.
pub struct DynamixelSource<P> {
    name: String,
    id: u8,
    wheel: u8,
    calibration: Calibration,
    bus: Bus<P>,
    model: Model,
    clock: Clock,
}

impl<P: Port + Send> DynamixelSource<P> {
    /// Ping servo `id` on `bus` (whose clock is `clock`), lower its Return Delay Time to
    /// [`START_RETURN_DELAY`], put it in velocity mode with torque on, and make its source for
    /// wheel `wheel`.
    pub fn open(
        name: &str,
        id: u8,
        mut bus: Bus<P>,
        wheel: u8,
        calibration: Calibration,
        clock: Clock,
    ) -> Result<Self, SourceError> {
        let open_err = |e: rig_drivers::dynamixel::Error| SourceError::Open {
            device: format!("dynamixel {name} (id {id})"),
            detail: e.to_string(),
        };
        let model = bus.model_of(id).map_err(open_err)?;
        // Operating Mode and Return Delay Time are EEPROM: writable only with the torque off.
        bus.set_torque(id, false).map_err(open_err)?;
        bus.set_return_delay_time(id, START_RETURN_DELAY)
            .map_err(open_err)?;
        bus.write_item(id, ct::OPERATING_MODE, VELOCITY_MODE)
            .map_err(open_err)?;
        bus.set_torque(id, true).map_err(open_err)?;
        Ok(DynamixelSource {
            name: name.to_string(),
            id,
            wheel,
            calibration,
            bus,
            model,
            clock,
        })
    }

    fn err(&self, e: rig_drivers::dynamixel::Error) -> SourceError {
        SourceError::Link {
            module: self.name.clone(),
            detail: e.to_string(),
        }
    }
}

impl<P: Port + Send> Source for DynamixelSource<P> {
    fn name(&self) -> &str {
        &self.name
    }

    fn command(&mut self, _tick: &Tick, command: WheelCommand) -> Result<(), SourceError> {
        // A servo in velocity mode: a duty is a fraction of the speed at full duty.
        let v = match command {
            WheelCommand::Stop => 0.0,
            WheelCommand::Duty(d) => d.clamp(-1.0, 1.0) * FULL_DUTY_RAD_S,
            WheelCommand::Speed(w) => w,
        };
        self.bus
            .set_goal_velocity_rad_s(self.id, v)
            .map_err(|e| self.err(e))
    }

    fn poll(&mut self, tick: &Tick, out: &mut Vec<Sample>) -> Result<(), SourceError> {
        let raw = match self.bus.read_item(self.id, ct::PRESENT_CURRENT) {
            Ok(r) => r as u16 as i16,
            Err(e) => return Err(self.err(e)),
        };
        out.push(Sample {
            topic: Topic::new(self.wheel, Quantity::Current),
            tick: tick.index,
            host_time: self.clock.now(),
            device_time_us: None,
            sequence: None,
            raw: i32::from(raw),
            value: self.calibration.apply(self.model.current_a(raw)),
            unit: Unit::Ampere,
        });
        Ok(())
    }

    fn health(&self) -> Option<LinkHealth> {
        let s = self.bus.stats();
        let d = self.bus.decoder_stats();
        Some(LinkHealth {
            frames: d.packets,
            crc_errors: d.crc_errors,
            dropped: 0,
            resync_bytes: d.bytes_skipped,
            timeouts: s.timeouts,
        })
    }

    fn samples_per_tick(&self) -> u32 {
        1
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        let r = self.bus.set_goal_velocity_rad_s(self.id, 0.0);
        let t = self.bus.set_torque(self.id, false);
        r.and(t).map_err(|e| self.err(e))
    }
}
