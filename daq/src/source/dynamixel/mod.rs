//! Dynamixel servos as drive modules: goal velocity from the tick's duty, present current and
//! velocity back.
//!
//! The servos on one port form a chain ([`chain`]): each servo is its own [`DynamixelSource`]
//! (its own module name, wheel and health topic), and they share the bus. Each tick the
//! servos' goals go out in one Sync Write once the last of them has its command, and the
//! first poll reads Present Current and Present Velocity of every servo with one Sync Read
//! (or Fast Sync Read); the other polls take their servo's part of it. A servo that does not
//! answer fails its own polls only: it leaves the Sync Read, so the others keep their timing,
//! and is read alone every [`ChainOptions::probe_every`] ticks until it answers again.

mod chain;

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};

use rig_clock::Clock;
use rig_drivers::dynamixel::{Bus, DynamixelBus, Port};

use super::{Source, SourceError};
use crate::calibration::Calibration;
use crate::command::WheelCommand;
use crate::config::RigConfig;
use crate::recorder::schema::LinkHealth;
use crate::sample::{Quantity, Sample, Topic, Unit};
use crate::scheduler::Tick;

use chain::Chain;
pub use chain::{ChainOptions, ChainServo, ChainStats};

/// Output-shaft speed that duty 1.0 asks for: the MX-64AT's no-load speed at 12 V (63 rpm).
/// A Dynamixel has no duty command in velocity mode, so the duty profile is scaled to it.
pub const FULL_DUTY_RAD_S: f64 = 63.0 * 2.0 * std::f64::consts::PI / 60.0;

/// Operating Mode(11) value for velocity control.
const VELOCITY_MODE: u32 = 1;

/// Return Delay Time(9) set at start-up: 0 instead of the factory 250 (500 µs), so each answer
/// leaves at once; at 1 Mbps that is what lets a read of every servo fit a 5 ms tick
/// (docs/dynamixel.md, "Timing on a real bus").
pub const START_RETURN_DELAY: u8 = 0;

/// One servo of a Dynamixel chain.
pub struct DynamixelSource<P> {
    name: String,
    index: usize,
    /// Whether this servo reports the bus's own counters (CRC errors, resync bytes) in its
    /// health: the chain's first, so they are counted once.
    reports_bus: bool,
    chain: Arc<Mutex<Chain<P>>>,
}

impl<P: Port + Send> DynamixelSource<P> {
    /// Ping servo `id` on `bus` (whose clock is `clock`), lower its Return Delay Time to
    /// [`START_RETURN_DELAY`], put it in velocity mode with torque on, and make its source for
    /// wheel `wheel`: a chain of one.
    pub fn open(
        name: &str,
        id: u8,
        bus: Bus<P>,
        wheel: u8,
        calibration: Calibration,
        clock: Clock,
    ) -> Result<Self, SourceError> {
        let servo = ChainServo {
            name: name.to_string(),
            id,
            wheel,
            calibration,
        };
        let mut sources = Self::open_chain(bus, vec![servo], clock, ChainOptions::default())?;
        sources.pop().ok_or_else(|| SourceError::Open {
            device: format!("dynamixel {name} (id {id})"),
            detail: "no servo".into(),
        })
    }

    /// Set up every servo of `servos` on `bus` as [`DynamixelSource::open`] does, and make one
    /// source per servo, in the same order, sharing the bus: one Sync Write and one Sync Read
    /// per tick for all of them.
    pub fn open_chain(
        bus: Bus<P>,
        servos: Vec<ChainServo>,
        clock: Clock,
        options: ChainOptions,
    ) -> Result<Vec<Self>, SourceError> {
        let names: Vec<String> = servos.iter().map(|s| s.name.clone()).collect();
        let chain = Chain::open(bus, servos, clock, options, START_RETURN_DELAY).map_err(
            |(name, id, e)| SourceError::Open {
                device: format!("dynamixel {name} (id {id})"),
                detail: e.to_string(),
            },
        )?;
        let chain = Arc::new(Mutex::new(chain));
        Ok(names
            .into_iter()
            .enumerate()
            .map(|(index, name)| DynamixelSource {
                name,
                index,
                reports_bus: index == 0,
                chain: chain.clone(),
            })
            .collect())
    }

    fn lock(&self) -> MutexGuard<'_, Chain<P>> {
        // A panic elsewhere poisons the lock; the bus is still usable.
        self.chain.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn err(&self, e: impl std::fmt::Display) -> SourceError {
        SourceError::Link {
            module: self.name.clone(),
            detail: e.to_string(),
        }
    }

    /// The chain's counters (shared by every servo of the chain).
    pub fn chain_stats(&self) -> ChainStats {
        self.lock().stats
    }

    /// This servo's answers that carried the alert bit of a hardware error, so far (each is
    /// still recorded: the readings are good, but the servo's torque is off).
    pub fn hardware_alerts(&self) -> u64 {
        self.lock().slots[self.index].alerts
    }
}

impl<P: Port + Send> Source for DynamixelSource<P> {
    fn name(&self) -> &str {
        &self.name
    }

    fn command(&mut self, tick: &Tick, command: WheelCommand) -> Result<(), SourceError> {
        // A servo in velocity mode: a duty is a fraction of the speed at full duty.
        let v = match command {
            WheelCommand::Stop => 0.0,
            WheelCommand::Duty(d) => d.clamp(-1.0, 1.0) * FULL_DUTY_RAD_S,
            WheelCommand::Speed(w) => w,
        };
        let r = self.lock().command(self.index, tick.index, v);
        r.map_err(|e| self.err(format!("sync write of the chain's goals: {e}")))
    }

    fn poll(&mut self, tick: &Tick, out: &mut Vec<Sample>) -> Result<(), SourceError> {
        let mut chain = self.lock();
        if let Err(e) = chain.transact(tick.index) {
            drop(chain);
            return Err(self.err(e));
        }
        let slot = &chain.slots[self.index];
        let Some(r) = slot.reading.filter(|r| r.tick == tick.index) else {
            let detail = format!("id {}: {}", slot.servo.id, slot.last_error);
            drop(chain);
            return Err(self.err(detail));
        };
        let wheel = slot.servo.wheel;
        let current_a = slot
            .servo
            .calibration
            .apply(slot.model.current_a(r.current_raw));
        let speed_rad_s = slot.model.velocity_rad_s(r.velocity_raw);
        let sample = |quantity, raw, value, unit| Sample {
            topic: Topic::new(wheel, quantity),
            tick: tick.index,
            host_time: r.host_time,
            device_time_us: None,
            sequence: None,
            raw,
            value,
            unit,
        };
        out.push(sample(
            Quantity::Current,
            i32::from(r.current_raw),
            current_a,
            Unit::Ampere,
        ));
        out.push(sample(
            Quantity::Speed,
            r.velocity_raw,
            speed_rad_s,
            Unit::RadianPerSecond,
        ));
        Ok(())
    }

    fn health(&self) -> Option<LinkHealth> {
        let chain = self.lock();
        let slot = &chain.slots[self.index];
        let d = chain.bus.decoder_stats();
        let (crc_errors, resync_bytes) = if self.reports_bus {
            (d.crc_errors, d.bytes_skipped)
        } else {
            (0, 0)
        };
        Some(LinkHealth {
            frames: slot.answers,
            crc_errors,
            dropped: 0,
            resync_bytes,
            timeouts: slot.timeouts,
            queue_full: 0,
            wrong_direction: 0,
        })
    }

    fn samples_per_tick(&self) -> u32 {
        2
    }

    fn take_fault(&mut self) -> Option<String> {
        let mut chain = self.lock();
        let slot = &mut chain.slots[self.index];
        let id = slot.servo.id;
        slot.new_fault.take().map(|f| format!("id {id}: {f}"))
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        let r = self.lock().stop(self.index);
        r.map_err(|e| self.err(e))
    }
}

/// Open every Dynamixel chain `config` names on `clock` ([`RigConfig::dynamixel_chains`]): one
/// bus per port at its baud rate, one source per servo, keyed by its index in
/// [`RigConfig::modules`]. A servo's wheel is the first wheel (in file order) on its module.
pub fn open_dynamixel_chains(
    config: &RigConfig,
    clock: &Clock,
) -> Result<BTreeMap<usize, Box<dyn Source>>, SourceError> {
    let mut out: BTreeMap<usize, Box<dyn Source>> = BTreeMap::new();
    for c in config.dynamixel_chains() {
        let port = c.port.to_string_lossy().into_owned();
        let mut servos = Vec::with_capacity(c.modules.len());
        for &i in &c.modules {
            let m = &config.modules[i];
            let Some(w) = config.wheels.iter().find(|w| w.module == Some(i)) else {
                return Err(SourceError::Open {
                    device: format!("module {}", m.name),
                    detail: "no wheel uses this Dynamixel".into(),
                });
            };
            servos.push(ChainServo {
                name: m.name.clone(),
                id: m.id,
                wheel: u8::try_from(w.n).unwrap_or(u8::MAX),
                calibration: w.calibration,
            });
        }
        let bus =
            DynamixelBus::open(&port, c.baud, clock.clone()).map_err(|e| SourceError::Open {
                device: format!("dynamixel chain on {port}"),
                detail: e.to_string(),
            })?;
        let options = ChainOptions {
            // A missing servo may cost one tick, no more.
            response_slack: config.period,
            fast_sync_read: c.fast_sync_read,
            ..ChainOptions::default()
        };
        let sources = DynamixelSource::open_chain(bus, servos, clock.clone(), options)?;
        for (&i, s) in c.modules.iter().zip(sources) {
            out.insert(i, Box::new(s));
        }
    }
    Ok(out)
}
