//! A drive module's sample stream over rig's protocol, on any [`Link`] (serial, CAN, in-process).

use std::collections::VecDeque;
use std::time::Duration;

use rig_clock::Clock;
use rig_drivers::acs712::Acs712;
use rig_drivers::ads1115::{Channel, Pga};
use rig_drivers::link::{
    self, Command, Counters, FaultCode, Identity, Link, Message, Mode, SensorKind, SeqTracker,
};

use super::{Source, SourceError};
use crate::calibration::Calibration;
use crate::command::WheelCommand;
use crate::recorder::schema::LinkHealth;
use crate::sample::{Quantity, Sample, Topic, Unit};
use crate::scheduler::Tick;
use crate::timesync::{ClockEstimate, DelayEnvelope, TimeSync, TimeSyncConfig, Verdict};

/// How long [`ModuleSource::open`] waits for a module's `IDENTITY`.
pub const IDENTIFY_TIMEOUT: Duration = Duration::from_millis(250);
/// How many times [`ModuleSource::open`] sends `IDENTIFY`.
pub const IDENTIFY_TRIES: u32 = 3;
/// How long a module on a serial port gets to answer `IDENTIFY` (tries of [`IDENTIFY_TIMEOUT`]
/// until then): opening the port of an Arduino Mega-class board pulses DTR, which resets the
/// board, and its bootloader waits about 1 s for an upload before the firmware starts (hosts
/// commonly wait 1–3 s after opening such a port).
pub const SERIAL_IDENTIFY_WINDOW: Duration = Duration::from_secs(3);
/// Most frames taken from the link in one poll, so a flood cannot hold the tick.
const MAX_FRAMES_PER_POLL: usize = 64;

/// Faults a module may have waiting for the tick loop ([`Source::take_fault`]).
const MAX_PENDING_FAULTS: usize = 8;

/// A module fault in words, for the ones that mean the wheel no longer does what it is told
/// (its motor stopped or its current is unknown): `None` for `BAD_FRAME` (the module dropped one
/// of the host's frames, which the next tick's `COMMAND` repairs) and the reserved codes.
fn fault_words(code: FaultCode, detail: u16) -> Option<String> {
    Some(match code {
        FaultCode::Watchdog => {
            format!("FAULT WATCHDOG: no COMMAND for {detail} ms, the module stopped its motor")
        }
        FaultCode::Adc => format!("FAULT ADC: its current sensor failed (I2C error {detail})"),
        FaultCode::Overcurrent => format!("FAULT OVERCURRENT (detail {detail})"),
        FaultCode::Motor => format!(
            "FAULT MOTOR (detail {detail}): its motor driver reports a fault, or it refused a \
             command mode"
        ),
        FaultCode::BadFrame | FaultCode::Reserved(_) => return None,
    })
}
/// Ticks between two `TIME_SYNC`s (100 ms at 5 ms): ten round trips a second, so the fastest
/// of them (the ones the estimate keeps) are many enough to fit a drift within a few ppm in
/// 10 s on a link whose round trips vary by milliseconds. 11 bytes each way: 0.1 % of 115 200
/// baud.
pub const SYNC_EVERY_TICKS: u64 = 20;
/// Round trips the estimate keeps ([`TimeSyncConfig::window`]): the last 25 s at one every
/// [`SYNC_EVERY_TICKS`] of 5 ms.
const SYNC_WINDOW: usize = 256;
/// `TIME_SYNC`s on the first ticks, one a tick, so an estimate exists from the start.
pub const SYNC_BURST: u64 = 4;
/// A `TIME_SYNC` unanswered this long is given up and counted in the health's `timeouts`.
pub const SYNC_TIMEOUT: Duration = Duration::from_millis(100);

/// Host time per bin of the samples' delay envelope (200 samples at 5 ms).
const ENVELOPE_BIN: Duration = Duration::from_secs(1);
/// Bins the envelope fits: the last minute.
const ENVELOPE_BINS: usize = 60;

/// The estimator's settings for a module's `TIME_SYNC`s: with ten round trips a second it can
/// afford to keep only those within 20 % of the fastest. A reply that waited behind a `SAMPLE`
/// on the module's line waited on the way back only, which shifts its midpoint by half the wait;
/// and as the module's clock drifts against the ticks, how often that happens drifts too,
/// which a loose filter reads as drift (−38 ppm fitted for +40 ppm with the default 1.5×).
fn sync_config() -> TimeSyncConfig {
    TimeSyncConfig {
        window: SYNC_WINDOW,
        rtt_window: SYNC_WINDOW,
        rtt_factor: 1.2,
        ..TimeSyncConfig::default()
    }
}

/// One wheel's current read from a module channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModuleChannel {
    /// Wheel number (the topic's `<n>`).
    pub wheel: u8,
    /// Channel index in the module's samples.
    pub channel: u8,
    /// Calibration applied to the current.
    pub calibration: Calibration,
    /// The ACS712 behind the channel's ADC codes, used when the module sends no amps.
    pub acs712: Acs712,
}

/// A drive module: sends it the tick's command, turns its `SAMPLE`s into samples.
pub struct ModuleSource<L> {
    name: String,
    id: u8,
    link: L,
    clock: Clock,
    identity: Identity,
    channels: Vec<ModuleChannel>,
    seq: SeqTracker,
    seq_counters: Counters,
    read_failures: u64,
    faults: u64,
    /// Faults that stop a `stop_on_fault` run, not yet taken by the tick loop (bounded: a
    /// module repeating one fault every period adds nothing after the first few).
    pending_faults: VecDeque<String>,
    time_high: u64,
    last_time_us: Option<u32>,
    /// The last module time seen unwrapped (a sample or a reply), to unwrap replies near it.
    last_module_us: Option<u64>,
    sync: TimeSync,
    /// `TIME_SYNC`s sent and not answered yet: token and host send time.
    sync_pending: VecDeque<(u32, Duration)>,
    sync_timeouts: u64,
    /// The tick the last `TIME_SYNC` round was handled on (sent or not due).
    sync_tick: Option<u64>,
    /// The tick the `TIME_SYNC` burst counts from: 0, or the first poll after a reconnect.
    sync_from: u64,
    /// The link's reconnect count when last looked at.
    reconnects_seen: u64,
    /// The samples' one-way delays, for the drift, where the link stamps arrivals.
    envelope: DelayEnvelope,
    /// The tick period, to give a sample the tick due at or after its arrival rather than the
    /// tick whose poll happened to read it ([`ModuleSource::with_period`]).
    period: Option<Duration>,
}

impl<L: Link + Send> ModuleSource<L> {
    /// Ask module `id` on `link` who it is and make its source. Fails if it does not answer
    /// within [`IDENTIFY_TIMEOUT`] in [`IDENTIFY_TRIES`] tries, or lacks a channel a wheel reads.
    pub fn open(
        name: &str,
        id: u8,
        link: L,
        clock: Clock,
        channels: Vec<ModuleChannel>,
    ) -> Result<Self, SourceError> {
        Self::open_within(
            name,
            id,
            link,
            clock,
            channels,
            IDENTIFY_TIMEOUT * IDENTIFY_TRIES,
        )
    }

    /// [`ModuleSource::open`], sending `IDENTIFY` every [`IDENTIFY_TIMEOUT`] until the module
    /// answers or `window` has passed (at least one try): for modules that take a while to
    /// start listening, such as a board that resets when its serial port opens
    /// ([`SERIAL_IDENTIFY_WINDOW`]).
    pub fn open_within(
        name: &str,
        id: u8,
        mut link: L,
        clock: Clock,
        channels: Vec<ModuleChannel>,
        window: Duration,
    ) -> Result<Self, SourceError> {
        // A lost frame (noise, a module still booting) is worth another try or two.
        let max_tries = window.div_duration_f64(IDENTIFY_TIMEOUT).ceil().max(1.0) as u32;
        let mut tries = 0;
        let identity = loop {
            tries += 1;
            match link::identify(&mut link, &clock, id, IDENTIFY_TIMEOUT) {
                Ok(identity) => break identity,
                Err(e) if tries >= max_tries => {
                    return Err(SourceError::Link {
                        module: name.to_string(),
                        detail: format!("no IDENTITY after {tries} tries: {e}"),
                    })
                }
                Err(e) => tracing::debug!(module = name, "IDENTIFY try {tries}: {e}"),
            }
        };
        if let Some(c) = channels.iter().find(|c| c.channel >= identity.channels) {
            return Err(SourceError::Open {
                device: format!("module {name}"),
                detail: format!(
                    "wheel {} reads channel {} but the module has {} channels",
                    c.wheel, c.channel, identity.channels
                ),
            });
        }
        if identity.capabilities & Identity::CAP_DUTY == 0 {
            tracing::warn!(
                module = name,
                "the module does not list DUTY commands among its capabilities; it will answer them with FAULT MOTOR"
            );
        }
        Ok(ModuleSource {
            name: name.to_string(),
            id,
            link,
            clock,
            identity,
            channels,
            seq: SeqTracker::default(),
            seq_counters: Counters::default(),
            read_failures: 0,
            faults: 0,
            pending_faults: VecDeque::new(),
            time_high: 0,
            last_time_us: None,
            last_module_us: None,
            sync: TimeSync::new(sync_config()),
            sync_pending: VecDeque::new(),
            sync_timeouts: 0,
            sync_tick: None,
            sync_from: 0,
            reconnects_seen: 0,
            envelope: DelayEnvelope::new(ENVELOPE_BIN, ENVELOPE_BINS),
            period: None,
        })
    }

    /// Stamp each sample with the first tick due at or after its arrival on a link that stamps
    /// arrivals (the tick a punctual loop would have read it on), instead of the tick whose
    /// poll read it: a tick that wakes late otherwise takes in the sample that arrived after
    /// its deadline too, so one tick gets two samples and the next none.
    pub fn with_period(mut self, period: Duration) -> Self {
        self.period = Some(period).filter(|p| !p.is_zero());
        self
    }

    /// `FAULT` messages the module has sent so far (each is also logged).
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// What the module said it is.
    pub fn identity(&self) -> &Identity {
        &self.identity
    }

    /// The link (for tests).
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// Unwrap the module's 32-bit µs clock (wraps every 71.6 minutes).
    fn unwrap_time(&mut self, t_us: u32) -> u64 {
        if let Some(last) = self.last_time_us {
            if t_us < last && last - t_us > u32::MAX / 2 {
                self.time_high += 1 << 32;
            }
        }
        self.last_time_us = Some(t_us);
        let t = self.time_high + u64::from(t_us);
        self.last_module_us = Some(t);
        t
    }

    /// The module time closest to the last one seen with these low 32 bits (a reply may come
    /// just before or after a sample whose time wrapped).
    fn unwrap_near(&self, t_us: u32) -> u64 {
        let Some(last) = self.last_module_us else {
            return u64::from(t_us);
        };
        let base = last & !0xFFFF_FFFF;
        [
            base.checked_sub(1 << 32),
            Some(base),
            base.checked_add(1 << 32),
        ]
        .into_iter()
        .flatten()
        .map(|high| high + u64::from(t_us))
        .min_by_key(|t| t.abs_diff(last))
        .unwrap_or(u64::from(t_us))
    }

    /// The module clock against the host clock, once a `TIME_SYNC` has been answered: the
    /// offset from the round trips, the drift from the samples' arrival envelope once it spans
    /// [`crate::timesync::MIN_BINS`] seconds on a link that stamps arrivals (a serial port's
    /// reader thread), else from the round trips too.
    pub fn clock_estimate(&self) -> Option<ClockEstimate> {
        match self.envelope.drift_ppm() {
            Some(drift_ppm) => self.sync.estimate_with_drift(drift_ppm),
            None => self.sync.estimate(),
        }
    }

    /// Pair a `TIME_SYNC_REPLY` read at host time `recv` with its request.
    fn sync_reply(&mut self, token: u32, module_time_us: u32, recv: Duration) {
        let Some(i) = self.sync_pending.iter().position(|(t, _)| *t == token) else {
            tracing::debug!(module = %self.name, token, "TIME_SYNC_REPLY to no request");
            return;
        };
        let Some((_, send)) = self.sync_pending.remove(i) else {
            return;
        };
        let module_us = self.unwrap_near(module_time_us);
        self.last_module_us = Some(module_us);
        if let Verdict::Backwards { send_us, recv_us } = self.sync.observe(send, recv, module_us) {
            tracing::debug!(module = %self.name, send_us, recv_us, "TIME_SYNC_REPLY before its request");
        }
    }

    /// Once a tick: give up unanswered `TIME_SYNC`s and, on a sync tick, send one. The reply
    /// is read by a later poll, so the tick never waits for it.
    fn sync_request(&mut self, tick: &Tick) -> Result<(), SourceError> {
        if self.sync_tick == Some(tick.index) {
            return Ok(());
        }
        self.sync_tick = Some(tick.index);
        let now = self.clock.now();
        while let Some(&(_, send)) = self.sync_pending.front() {
            if now.saturating_sub(send) < SYNC_TIMEOUT {
                break;
            }
            self.sync_pending.pop_front();
            self.sync_timeouts += 1;
        }
        let since = tick.index.saturating_sub(self.sync_from);
        if since >= SYNC_BURST && !tick.index.is_multiple_of(SYNC_EVERY_TICKS) {
            return Ok(());
        }
        // The low 32 bits of the send time in µs, as docs/protocol.md says rig sends.
        let token = now.as_micros() as u32;
        self.link
            .send(self.id, &Message::TimeSync { token })
            .map_err(|e| self.link_err(e))?;
        self.sync_pending.push_back((token, now));
        Ok(())
    }

    /// Amps of a channel: the module's own figure when it sends one, else its code through
    /// the ACS712 and ADS1115 settings it declared.
    fn amps(&self, s: &link::Sample, ch: usize, acs712: &Acs712) -> f64 {
        if s.has_amps() {
            return f64::from(s.amps_ma[ch]) / 1000.0;
        }
        let info = self.identity.channel[ch];
        let code = s.codes[ch];
        match info.sensor {
            SensorKind::Acs712SingleEnded | SensorKind::Acs712Differential => acs712
                .amps_from_code(
                    Channel::from_bits(u16::from(info.mux)),
                    Pga::from_bits(u16::from(info.pga)),
                    code,
                ),
            // Without amps on the wire an INA219 code is its current register in mA.
            SensorKind::Ina219 | SensorKind::Other(_) => f64::from(code) / 1000.0,
        }
    }

    /// After the link reopened its port: what is behind it may be a new device (a module that
    /// reset, a board plugged back), so its clock starts afresh: a new estimate from a new burst
    /// of `TIME_SYNC`s, and an `IDENTIFY` whose answer is checked against the first one.
    fn reconnected(&mut self, tick: &Tick) {
        tracing::info!(module = %self.name, tick = tick.index, "link back; the module clock is estimated afresh");
        self.time_high = 0;
        self.last_time_us = None;
        self.last_module_us = None;
        self.sync = TimeSync::new(sync_config());
        self.envelope.reset();
        self.sync_pending.clear();
        self.sync_tick = None;
        self.sync_from = tick.index;
        if let Err(e) = self.link.send(self.id, &Message::Identify) {
            tracing::debug!(module = %self.name, "IDENTIFY after the reconnect: {e}");
        }
    }

    fn link_err(&self, e: link::Error) -> SourceError {
        SourceError::Link {
            module: self.name.clone(),
            detail: e.to_string(),
        }
    }
}

/// The first tick due at or after `at` (tick `k` is due at `tick.deadline + (k − tick.index) ·
/// period`), at most one past `tick`: samples read by a late poll that arrived after its
/// deadline belong to the next tick.
fn tick_due_at(tick: &Tick, period: Duration, at: Duration) -> u64 {
    if at <= tick.deadline {
        let behind = (tick.deadline - at).as_nanos() / period.as_nanos();
        tick.index
            .saturating_sub(u64::try_from(behind).unwrap_or(u64::MAX))
    } else {
        tick.index + 1
    }
}

/// The host tick whose low 32 bits are `wire`, nearest to `now` (the wire tick wraps after 248
/// days at 5 ms; a command is never that old).
fn unwrap_tick(now: u64, wire: u32) -> u64 {
    let base = now & !0xFFFF_FFFF;
    [
        base.checked_sub(1 << 32),
        Some(base),
        base.checked_add(1 << 32),
    ]
    .into_iter()
    .flatten()
    .map(|high| high | u64::from(wire))
    .min_by_key(|t| t.abs_diff(now))
    .unwrap_or(u64::from(wire))
}

impl<L: Link + Send> Source for ModuleSource<L> {
    fn name(&self) -> &str {
        &self.name
    }

    fn command(&mut self, tick: &Tick, command: WheelCommand) -> Result<(), SourceError> {
        // Before the COMMAND, so the request does not wait behind it on the wire: the sooner the
        // module answers, the sooner the reply is back before the next poll, ahead of a SAMPLE.
        // A TIME_SYNC that cannot be sent must not cost the COMMAND: the COMMAND's own send
        // reports a broken link.
        if let Err(e) = self.sync_request(tick) {
            tracing::debug!(module = %self.name, "TIME_SYNC: {e}");
        }
        let (mode, value) = match command {
            WheelCommand::Stop => (Mode::Duty, 0),
            WheelCommand::Duty(d) => (Mode::Duty, (d.clamp(-1.0, 1.0) * 10_000.0).round() as i16),
            // mrad/s on the wire: ±32.767 rad/s, beyond any wheel this protocol drives.
            WheelCommand::Speed(w) => (
                Mode::Speed,
                (w * 1000.0).round().clamp(-32_767.0, 32_767.0) as i16,
            ),
        };
        let message = Message::Command(Command {
            // The wire tick is 32 bits: at 5 ms it wraps after 248 days.
            tick: tick.index as u32,
            mode,
            value,
        });
        self.link
            .send(self.id, &message)
            .map_err(|e| self.link_err(e))
    }

    fn poll(&mut self, tick: &Tick, out: &mut Vec<Sample>) -> Result<(), SourceError> {
        let reconnects = self.link.counters().reconnects;
        if reconnects != self.reconnects_seen {
            self.reconnects_seen = reconnects;
            self.reconnected(tick);
        }
        for _ in 0..MAX_FRAMES_PER_POLL {
            let frame = match self.link.recv(Duration::ZERO) {
                Ok(Some(f)) => f,
                Ok(None) => break,
                Err(e) => return Err(self.link_err(e)),
            };
            if frame.module != self.id {
                continue;
            }
            match frame.message {
                Message::Sample(s) => {
                    let event = self.seq.observe(self.id, s.seq, &mut self.seq_counters);
                    let device_time_us = self.unwrap_time(s.module_time_us);
                    if s.flags & link::Sample::FLAG_READ_FAILED != 0 {
                        self.read_failures += 1;
                        continue;
                    }
                    // When its bytes arrived, where the link knows it.
                    let arrived = self.link.arrived_at();
                    let host_time = arrived.unwrap_or_else(|| self.clock.now());
                    // Only a real reader thread's stamps: on the virtual clock the round trips
                    // are exact already, and the fit of record stays theirs.
                    if let (Some(at), false) = (arrived, self.clock.is_virtual()) {
                        self.envelope.observe(at, device_time_us);
                    }
                    let sample_tick = match (arrived, self.period) {
                        (Some(at), Some(period)) => tick_due_at(tick, period, at),
                        _ => tick.index,
                    };
                    let applied = (s.command_tick != link::Sample::NO_COMMAND)
                        .then(|| unwrap_tick(tick.index, s.command_tick));
                    for c in &self.channels {
                        let ch = usize::from(c.channel);
                        out.push(Sample {
                            topic: Topic::new(c.wheel, Quantity::Current),
                            tick: sample_tick,
                            host_time,
                            device_time_us: Some(device_time_us),
                            sequence: Some(event.unwrapped),
                            raw: i32::from(s.codes[ch]),
                            value: c.calibration.apply(self.amps(&s, ch, &c.acs712)),
                            unit: Unit::Ampere,
                        });
                        if let Some(applied) = applied {
                            out.push(Sample {
                                topic: Topic::new(c.wheel, Quantity::Applied),
                                tick: sample_tick,
                                host_time,
                                device_time_us: Some(device_time_us),
                                sequence: Some(event.unwrapped),
                                // The wire's 32 bits (wraps after 248 days at 5 ms).
                                raw: s.command_tick as i32,
                                value: applied as f64,
                                unit: Unit::Raw,
                            });
                        }
                    }
                }
                Message::TimeSyncReply {
                    token,
                    module_time_us,
                } => {
                    // When its bytes arrived, not when this poll read them.
                    let recv = self.link.arrived_at().unwrap_or_else(|| self.clock.now());
                    self.sync_reply(token, module_time_us, recv);
                }
                Message::Identity(identity) if identity != self.identity => {
                    tracing::warn!(
                        module = %self.name,
                        "after the reconnect the module is another one: {identity:?}, was {:?}",
                        self.identity
                    );
                }
                Message::Fault { code, detail } => {
                    self.faults += 1;
                    tracing::warn!(module = %self.name, "FAULT {code:?} (detail {detail})");
                    if let Some(words) = fault_words(code, detail) {
                        if self.pending_faults.len() < MAX_PENDING_FAULTS {
                            self.pending_faults.push_back(words);
                        }
                    }
                }
                _ => {}
            }
        }
        if !self.link.connected() {
            let since = self
                .link
                .down_since()
                .map(|t| {
                    format!(
                        " {:.0} ms",
                        self.clock.now().saturating_sub(t).as_secs_f64() * 1e3
                    )
                })
                .unwrap_or_default();
            return Err(SourceError::Link {
                module: self.name.clone(),
                detail: format!("link down for{since}; reopening it in the background"),
            });
        }
        // Sources that are not commanded send their TIME_SYNC here.
        self.sync_request(tick)
    }

    fn connected(&self) -> bool {
        self.link.connected()
    }

    fn take_fault(&mut self) -> Option<String> {
        self.pending_faults.pop_front()
    }

    fn health(&self) -> Option<LinkHealth> {
        let c = self.link.counters();
        Some(LinkHealth {
            frames: c.frames,
            crc_errors: c.crc_errors,
            dropped: self.seq_counters.samples_lost,
            resync_bytes: c.skipped_bytes,
            timeouts: self.sync_timeouts,
            queue_full: c.queue_full,
            wrong_direction: c.wrong_direction,
        })
    }

    fn clock(&self) -> Option<ClockEstimate> {
        self.clock_estimate()
    }

    fn samples_per_tick(&self) -> u32 {
        0
    }

    fn failed_reads(&self) -> u64 {
        self.read_failures
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        self.link
            .send(self.id, &Message::StopAll)
            .map_err(|e| self.link_err(e))
    }
}
