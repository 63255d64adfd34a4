//! One Dynamixel bus shared by the servos on it: one Sync Write of every goal velocity and one
//! Sync Read (or Fast Sync Read) of every present current and velocity per tick, whichever
//! servo's source asks first; a servo that does not answer leaves the transaction and is
//! retried alone now and then.

use std::time::Duration;

use rig_clock::Clock;
use rig_drivers::dynamixel::bus::{split_current_velocity, CURRENT_VELOCITY_LEN};
use rig_drivers::dynamixel::control_table::{self as ct, Model};
use rig_drivers::dynamixel::{Bus, Error, Port};

use crate::calibration::Calibration;

/// The response timeout of the set-up writes (at least; a bus with a longer one keeps it).
pub const SETUP_TIMEOUT: Duration = Duration::from_millis(100);
/// Attempts of each set-up step before the chain is refused.
pub const SETUP_ATTEMPTS: u32 = 3;

/// Run one set-up step, again after an answer that came late or damaged (the step is a ping
/// or a write of the same value, so repeating it is harmless); any other error at once.
fn setup_step<T>(mut step: impl FnMut() -> Result<T, Error>) -> Result<T, Error> {
    let mut attempt = 1;
    loop {
        match step() {
            Err(Error::Timeout { .. } | Error::Crc { .. } | Error::Stuffing { .. })
                if attempt < SETUP_ATTEMPTS =>
            {
                attempt += 1;
            }
            r => return r,
        }
    }
}

/// How a chain reads its servos each tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChainOptions {
    /// Added to each transaction's wire time as the response timeout during the run (the
    /// start-up writes keep the bus's own, longer timeout). A servo that does not answer
    /// within it costs that much of its tick once, then leaves the Sync Read.
    pub response_slack: Duration,
    /// A servo leaves the Sync Read after this many reads in a row without its answer (a
    /// stalled host or one late answer costs a tick, not `probe_every`).
    pub absent_after: u32,
    /// A servo that stopped answering is read alone every this many ticks until it answers
    /// again (then it rejoins the Sync Read).
    pub probe_every: u64,
    /// Read with Fast Sync Read (0x8A, one status packet for all servos) instead of Sync Read;
    /// a Fast Sync Read that fails is followed by a Sync Read in the same tick, which tells
    /// which servo is missing. Off by default: the MX-64(2.0) page does not say its firmware
    /// has it.
    pub fast_sync_read: bool,
}

impl Default for ChainOptions {
    fn default() -> Self {
        ChainOptions {
            response_slack: Duration::from_millis(5),
            absent_after: 3,
            probe_every: 20,
            fast_sync_read: false,
        }
    }
}

/// A servo of a chain, as configured.
#[derive(Clone, Debug, PartialEq)]
pub struct ChainServo {
    /// Its module's name (for logs and `/link/<name>/health`).
    pub name: String,
    /// Its id on the bus.
    pub id: u8,
    /// The topic's wheel number it reports for.
    pub wheel: u8,
    /// Calibration applied to its present current.
    pub calibration: Calibration,
}

/// One tick's reading of a servo: raw Present Current and Present Velocity, and when they came.
#[derive(Clone, Copy, Debug)]
pub(super) struct Reading {
    pub tick: u64,
    pub current_raw: i16,
    pub velocity_raw: i32,
    pub host_time: Duration,
}

pub(super) struct Slot {
    pub servo: ChainServo,
    pub model: Model,
    goal_rad_s: f64,
    commanded: Option<u64>,
    pub reading: Option<Reading>,
    /// The tick it stopped answering at, while it does not answer.
    absent_since: Option<u64>,
    /// Reads in a row without its answer.
    misses: u32,
    pub last_error: String,
    pub answers: u64,
    pub timeouts: u64,
    /// Answers that carried the alert bit (a hardware error: the servo has turned its torque
    /// off until it is rebooted).
    pub alerts: u64,
    /// Whether its last answer carried the alert bit.
    alerting: bool,
    /// A hardware error that began and has not been taken by the tick loop yet.
    pub new_fault: Option<String>,
}

/// What a transaction counted, for the benchmark and the tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ChainStats {
    /// Ticks whose goals went out in one Sync Write.
    pub sync_writes: u64,
    /// Sync Reads (or Fast Sync Reads) of the servos that answer.
    pub group_reads: u64,
    /// Fast Sync Reads that failed and were followed by a Sync Read.
    pub fast_fallbacks: u64,
    /// Reads of one servo that had stopped answering.
    pub probes: u64,
}

pub(super) struct Chain<P> {
    pub bus: Bus<P>,
    clock: Clock,
    pub slots: Vec<Slot>,
    options: ChainOptions,
    written: Option<u64>,
    read: Option<u64>,
    pub stats: ChainStats,
}

impl<P: Port> Chain<P> {
    /// Set up every servo (torque off, Return Delay Time, velocity mode, torque on), then lower
    /// the bus's response timeout to the run's.
    pub fn open(
        mut bus: Bus<P>,
        servos: Vec<ChainServo>,
        clock: Clock,
        options: ChainOptions,
        return_delay: u8,
    ) -> Result<Self, (String, u8, Error)> {
        let mut slots = Vec::with_capacity(servos.len());
        // Set-up is not bound to a tick: give each answer time for a busy host (the paced mock
        // runs as a process of its own) and try each step again after a late or damaged
        // answer, so one scheduling hiccup at start-up does not refuse the whole chain.
        let setup_timeout = bus.timeout().max(SETUP_TIMEOUT);
        bus.set_timeout(setup_timeout);
        for servo in servos {
            let id = servo.id;
            let fail = |e| (servo.name.clone(), id, e);
            let model = setup_step(|| bus.model_of(id)).map_err(fail)?;
            // Operating Mode and Return Delay Time are EEPROM: writable only with the torque off.
            setup_step(|| bus.set_torque(id, false)).map_err(fail)?;
            setup_step(|| bus.set_return_delay_time(id, return_delay)).map_err(fail)?;
            setup_step(|| bus.write_item(id, ct::OPERATING_MODE, super::VELOCITY_MODE))
                .map_err(fail)?;
            setup_step(|| bus.set_torque(id, true)).map_err(fail)?;
            slots.push(Slot {
                servo,
                model,
                goal_rad_s: 0.0,
                commanded: None,
                reading: None,
                absent_since: None,
                misses: 0,
                last_error: String::new(),
                answers: 0,
                timeouts: 0,
                alerts: 0,
                alerting: false,
                new_fault: None,
            });
        }
        bus.set_timeout(options.response_slack);
        Ok(Chain {
            bus,
            clock,
            slots,
            options,
            written: None,
            read: None,
            stats: ChainStats::default(),
        })
    }

    /// Servo `i`'s goal for tick `tick`; once every servo has its goal for the tick, all of them
    /// go out in one Sync Write.
    pub fn command(&mut self, i: usize, tick: u64, goal_rad_s: f64) -> Result<(), Error> {
        let Some(slot) = self.slots.get_mut(i) else {
            return Ok(());
        };
        slot.goal_rad_s = goal_rad_s;
        slot.commanded = Some(tick);
        if self.slots.iter().all(|s| s.commanded == Some(tick)) {
            self.write(tick)?;
        }
        Ok(())
    }

    fn write(&mut self, tick: u64) -> Result<(), Error> {
        if self.written == Some(tick) {
            return Ok(());
        }
        self.written = Some(tick);
        let goals: Vec<(u8, f64)> = self
            .slots
            .iter()
            .map(|s| (s.servo.id, s.goal_rad_s))
            .collect();
        self.stats.sync_writes += 1;
        self.bus.sync_set_goal_velocity_rad_s(&goals)
    }

    /// Make sure tick `tick`'s goals are out and its readings in (once per tick, whoever asks
    /// first). `Err` only when the port itself failed.
    pub fn transact(&mut self, tick: u64) -> Result<(), Error> {
        if self.read == Some(tick) {
            return Ok(());
        }
        self.read = Some(tick);
        // Goals of servos whose commands came but not all of them (a stop mid-tick).
        if self.slots.iter().any(|s| s.commanded == Some(tick)) {
            self.write(tick)?;
        }
        let present: Vec<usize> = (0..self.slots.len())
            .filter(|&i| self.slots[i].absent_since.is_none())
            .collect();
        if !present.is_empty() {
            let ids: Vec<u8> = present.iter().map(|&i| self.slots[i].servo.id).collect();
            let results = self.group_read(&ids)?;
            for (&i, r) in present.iter().zip(results) {
                self.take(i, tick, r);
            }
        }
        let every = self.options.probe_every.max(1);
        for i in 0..self.slots.len() {
            let Some(since) = self.slots[i].absent_since else {
                continue;
            };
            if tick == since || !(tick - since).is_multiple_of(every) {
                continue;
            }
            self.stats.probes += 1;
            let id = self.slots[i].servo.id;
            let r = self
                .bus
                .read(id, ct::PRESENT_CURRENT.address, CURRENT_VELOCITY_LEN);
            if r.is_ok() {
                self.slots[i].absent_since = None;
            }
            self.take(i, tick, r);
        }
        Ok(())
    }

    fn group_read(&mut self, ids: &[u8]) -> Result<Vec<Result<Vec<u8>, Error>>, Error> {
        let (address, len) = (ct::PRESENT_CURRENT.address, CURRENT_VELOCITY_LEN);
        self.stats.group_reads += 1;
        if self.options.fast_sync_read {
            match self.bus.fast_sync_read(ids, address, len) {
                Ok(data) => return Ok(data.into_iter().map(Ok).collect()),
                Err(Error::Io(e)) => return Err(Error::Io(e)),
                Err(e) => {
                    tracing::debug!("fast sync read of {ids:?}: {e}; reading with Sync Read");
                    self.stats.fast_fallbacks += 1;
                }
            }
        }
        self.bus.sync_read_each(ids, address, len)
    }

    /// Keep servo `i`'s answer for `tick`, or why it has none.
    fn take(&mut self, i: usize, tick: u64, r: Result<Vec<u8>, Error>) {
        let now = self.clock.now();
        let slot = &mut self.slots[i];
        let data = match r {
            Ok(d) => {
                if std::mem::take(&mut slot.alerting) {
                    tracing::info!(
                        "dynamixel {} (id {}): hardware error cleared at tick {tick}",
                        slot.servo.name,
                        slot.servo.id
                    );
                }
                d
            }
            // Processed, with the alert bit of a hardware error: the data is good, but the
            // servo has shut its torque off, so its wheel no longer follows the commands.
            Err(Error::Alert { params, .. }) => {
                slot.alerts += 1;
                if !std::mem::replace(&mut slot.alerting, true) {
                    slot.new_fault = Some(format!(
                        "hardware error at tick {tick} (alert bit): its torque is off until it \
                         is rebooted"
                    ));
                    tracing::warn!(
                        "dynamixel {} (id {}) reports a hardware error at tick {tick} (alert bit): \
                         its torque is off until it is rebooted; see its Hardware Error Status(70)",
                        slot.servo.name,
                        slot.servo.id
                    );
                }
                params
            }
            Err(e) => {
                if matches!(e, Error::Timeout { .. } | Error::Crc { .. }) {
                    slot.timeouts += 1;
                    slot.misses = slot.misses.saturating_add(1);
                    if slot.absent_since.is_none() && slot.misses >= self.options.absent_after {
                        slot.absent_since = Some(tick);
                        tracing::warn!(
                            "dynamixel {} (id {}) stopped answering at tick {tick}: {e}; \
                             reading it alone every {} ticks",
                            slot.servo.name,
                            slot.servo.id,
                            self.options.probe_every
                        );
                    }
                }
                slot.last_error = e.to_string();
                return;
            }
        };
        let (current_raw, velocity_raw) = split_current_velocity(&data);
        slot.answers += 1;
        slot.misses = 0;
        slot.reading = Some(Reading {
            tick,
            current_raw,
            velocity_raw,
            host_time: now,
        });
    }

    /// Goal 0 and torque off for servo `i`, each acknowledged.
    pub fn stop(&mut self, i: usize) -> Result<(), Error> {
        let Some(id) = self.slots.get(i).map(|s| s.servo.id) else {
            return Ok(());
        };
        let r = self.bus.set_goal_velocity_rad_s(id, 0.0);
        let t = self.bus.set_torque(id, false);
        r.and(t)
    }
}
