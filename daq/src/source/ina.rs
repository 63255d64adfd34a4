//! An INA219 as a source: its current register, calibrated, and its bus voltage.

use rig_clock::Clock;
use rig_drivers::ina219::{Error, Ina219};

use super::{Source, SourceError};
use crate::calibration::Calibration;
use crate::sample::{Quantity, Sample, Topic, Unit};
use crate::scheduler::Tick;

/// One INA219 read every tick (continuous conversions; a 12-bit shunt + bus cycle takes about
/// 1.1 ms, well inside a tick).
pub struct Ina219Source<I2C> {
    name: String,
    chip: Ina219<I2C>,
    wheel: u8,
    calibration: Calibration,
    clock: Clock,
}

impl<I2C> Ina219Source<I2C> {
    /// A source for wheel `wheel` reading `chip`.
    pub fn new(
        name: &str,
        chip: Ina219<I2C>,
        wheel: u8,
        calibration: Calibration,
        clock: Clock,
    ) -> Self {
        Ina219Source {
            name: name.to_string(),
            chip,
            wheel,
            calibration,
            clock,
        }
    }
}

impl<I2C, E> Source for Ina219Source<I2C>
where
    I2C: embedded_hal::i2c::I2c<Error = E> + Send,
    E: embedded_hal::i2c::Error,
{
    fn name(&self) -> &str {
        &self.name
    }

    fn poll(&mut self, tick: &Tick, out: &mut Vec<Sample>) -> Result<(), SourceError> {
        let reading = self.chip.read().map_err(|e| {
            let sensor = format!("ina219 {}", self.name);
            let detail = e.to_string();
            match e {
                Error::Saturated { .. }
                | Error::Overflow { .. }
                | Error::CalibrationLost { .. } => SourceError::Refused { sensor, detail },
                _ => SourceError::Bus { sensor, detail },
            }
        })?;
        let Some(r) = reading else {
            return Err(SourceError::NotReady {
                sensor: format!("ina219 {}", self.name),
            });
        };
        let host_time = self.clock.now();
        let sample = |quantity, raw: i64, value, unit| Sample {
            topic: Topic::new(self.wheel, quantity),
            tick: tick.index,
            host_time,
            device_time_us: None,
            sequence: None,
            raw: raw.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
            value,
            unit,
        };
        out.push(sample(
            Quantity::Current,
            r.current_raw,
            self.calibration.apply(r.current_a),
            Unit::Ampere,
        ));
        out.push(sample(
            Quantity::BusVoltage,
            i64::from(r.bus_raw),
            r.bus_voltage_v,
            Unit::Volt,
        ));
        Ok(())
    }

    fn samples_per_tick(&self) -> u32 {
        2
    }
}
