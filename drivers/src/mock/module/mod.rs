//! A mock drive module: the firmware of docs/protocol.md in software, around a DC motor with
//! wheel load, an ACS712 → ADS1115 sensor chain, a command-to-current lag and its own drifting
//! clock. It is the CI stand-in for a real module.
//!
//! [`MockModule`] is sans-IO and takes time as an argument: [`MockModule::handle_at`] a message
//! received at a host time, [`MockModule::advance_to`] a host time; both return what the module
//! sends, stamped with the host time it sends it. [`serve`] puts it on a wire:
//! [`serve::ModuleLink`] in-process (a [`crate::link::Link`], deterministic on a virtual clock),
//! [`serve::serve_serial`] on a real port or PTY in real time, [`serve::CanNode`] on a CAN bus.
//!
//! Knobs ([`ModuleConfig`]): `lag_ms` (command to current), `drift_ppm` and `clock_offset_us`
//! (the module clock is `offset + host × (1 + drift)`), `drop_rate` and `corrupt_rate` (per
//! frame sent), `noise_v_rms` (sensor output noise), `seed` (noise and faults), the sensor
//! chain (`variant`, `vcc_v`, `wiring`, `pga`, `data_rate`), the chain's own error against the
//! true current (`sensor_gain`, `sensor_offset_a`: what a calibration has to find), the motor
//! (`motor`), `baud` (wire pacing), `module_amps`, and on a serial wire seconds of line noise
//! (`garbage_ms`) or a flood of frames at the port's full speed (`flood_ms`), `first_seq` (the
//! first sample's seq, so a wrap of the 16-bit seq comes within seconds), and `breaks`:
//! deliberate departures from docs/protocol.md ([`Break`]), so the conformance suite
//! ([`crate::link::conformance`]) can be shown to catch each by name.
//!
//! The sensor chain is the real one in software: the motor current feeds an
//! [`Acs712Model`](crate::mock::signal::Acs712Model) whose output is an input of a
//! register-accurate [`MockAds1115`](crate::mock::ads1115::MockAds1115) on a mock I²C bus, read
//! through rig's own [`Ads1115`](crate::ads1115::Ads1115) driver in continuous mode, as the
//! firmware reads the chip.

pub mod plant;
pub mod serve;

use std::collections::VecDeque;
use std::time::Duration;

use rig_clock::Clock;

pub use plant::{DcMotor, DcMotorParams, Drive, Plant};

use crate::acs712::{Acs712, Variant, Wiring};
use crate::ads1115::{Ads1115, Channel, DataRate, Pga, DEFAULT_ADDRESS};
use crate::link::{
    ChannelInfo, Command, FaultCode, Frame, Identity, Message, Mode, ModuleState, Sample,
    SensorKind, BROADCAST, MAX_CHANNELS,
};
use crate::mock::ads1115::MockAds1115;
use crate::mock::bus::MockBus;
use crate::mock::signal::{Acs712Model, SharedValue, Signal};

/// No `COMMAND`/`HEARTBEAT` for this long while the stream runs stops the motor (protocol §6).
pub const WATCHDOG: Duration = crate::link::WATCHDOG;

/// Everything about a mock module. `Default` is a realistic module 1.
#[derive(Clone, Debug, PartialEq)]
pub struct ModuleConfig {
    /// Module id, 0…0x7E.
    pub id: u8,
    /// Sample period on the module's clock, µs.
    pub sample_period_us: u32,
    /// Command-to-current lag (driver and PWM filter), ms.
    pub lag_ms: f64,
    /// Module clock rate error, ppm (positive: the module clock runs fast).
    pub drift_ppm: f64,
    /// Module clock at host time zero, µs.
    pub clock_offset_us: u64,
    /// Probability that a frame the module sends is lost.
    pub drop_rate: f64,
    /// Probability that a frame the module sends has one bit flipped (serial; on CAN, whose
    /// controller retransmits corrupted frames, it is ignored).
    pub corrupt_rate: f64,
    /// ACS712 output noise, volts RMS (the 05B datasheet gives about 3.5 mV).
    pub noise_v_rms: f64,
    /// Seed of the noise and the fault draws.
    pub seed: u64,
    /// The ACS712 part.
    pub variant: Variant,
    /// The sensor's supply, volts.
    pub vcc_v: f64,
    /// How the sensor reaches the ADC.
    pub wiring: Wiring,
    /// ADS1115 range.
    pub pga: Pga,
    /// ADS1115 data rate.
    pub data_rate: DataRate,
    /// Send module-side amps in each `SAMPLE`.
    pub module_amps: bool,
    /// The motor and load.
    pub motor: DcMotorParams,
    /// Wire speed the mock paces itself to, baud (10 bits per byte).
    pub baud: u32,
    /// The sensor chain's gain error: the ACS712 sees `sensor_gain · I + sensor_offset_a` for a
    /// true motor current `I` (a real part's sensitivity is 180…190 mV/A against the nominal
    /// 185, a gain of 0.973…1.027). 1 for a perfect chain.
    pub sensor_gain: f64,
    /// The sensor chain's zero error, amperes at the sensor's input (the 05B's ±40 mV output
    /// offset is ±0.22 A). 0 for a perfect chain.
    pub sensor_offset_a: f64,
    /// How long the module takes to answer a `TIME_SYNC`, µs: 0 answers at once, more plays a
    /// firmware that handles it late in its main loop. The reply carries the module time it is
    /// sent at, as the protocol asks, so only the round trip grows.
    pub sync_reply_delay_us: u32,
    /// Take the next sample this long after each `COMMAND`, µs, instead of on the module's own
    /// timer alone (`None`, the default): a module locked to the host's commands. At half the
    /// host's period each sample falls midway between two commands and reports the last one
    /// (its `command_tick`) whatever the commands' jitter up to half a period; on its own timer
    /// a module samples at a fixed phase set by the first command, and wherever that falls near
    /// a later command's arrival, jitter decides which of the two a sample reports.
    pub sample_after_command_us: Option<u32>,
    /// A fault on the motor (a stall, a short): from `fault_after_ms` after the stream started,
    /// the sensor sees this much more current, A. 0: none.
    pub fault_current_a: f64,
    /// When [`ModuleConfig::fault_current_a`] starts, ms after the stream started.
    pub fault_after_ms: u64,
    /// Line noise on a serial wire ([`serve::serve_serial`] only): for this long, ms, the
    /// module sends random bytes at its baud instead of its frames (which are lost, its
    /// sequence going on). 0: none.
    pub garbage_ms: u64,
    /// When [`ModuleConfig::garbage_ms`] starts, ms after the stream first started.
    pub garbage_after_ms: u64,
    /// A runaway sender on a serial wire ([`serve::serve_serial`] only): for this long, ms,
    /// the module writes valid `HEARTBEAT IDLE` frames as fast as the port takes them, between
    /// its own frames. 0: none.
    pub flood_ms: u64,
    /// When [`ModuleConfig::flood_ms`] starts, ms after the stream first started.
    pub flood_after_ms: u64,
    /// The seq of the module's first `SAMPLE` (0 at power-up, as firmware starts): near 65535
    /// the 16-bit wrap comes within seconds instead of 5½ minutes.
    pub first_seq: u16,
    /// Departures from the spec to play (none for a module that keeps it).
    pub breaks: Vec<Break>,
}

/// A deliberate departure from docs/protocol.md, for showing that the conformance suite catches
/// it (`rig mock module --break watchdog,crc`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Break {
    /// The watchdog never fires: silence leaves the stream (and motor) running.
    Watchdog,
    /// Discarded frames earn no `FAULT BAD_FRAME`.
    BadFrame,
    /// The receiver skips the CRC check: a frame with a wrong CRC is acted on.
    Crc,
    /// A `COMMAND` with a reserved mode is applied as `DUTY`, with no `FAULT MOTOR`.
    UnknownMode,
    /// `STOP_ALL` to the broadcast id is ignored (only the module's own id stops it).
    StopBroadcast,
    /// The 20th `SAMPLE` of each stream is not sent, its seq skipped, as if the module had
    /// lost it.
    Seq,
    /// Frames for any module id are acted on, as if addressed to this module.
    OtherId,
    /// HEARTBEAT does not feed the watchdog (only COMMAND does).
    Heartbeat,
}

impl Break {
    /// Every break, in the order `--help` lists them.
    pub const ALL: [Break; 8] = [
        Break::Watchdog,
        Break::BadFrame,
        Break::Crc,
        Break::UnknownMode,
        Break::StopBroadcast,
        Break::Seq,
        Break::OtherId,
        Break::Heartbeat,
    ];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Break::Watchdog => "watchdog",
            Break::BadFrame => "bad-frame",
            Break::Crc => "crc",
            Break::UnknownMode => "unknown-mode",
            Break::StopBroadcast => "stop-broadcast",
            Break::Seq => "seq",
            Break::OtherId => "other-id",
            Break::Heartbeat => "heartbeat",
        }
    }
}

impl std::str::FromStr for Break {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Break::ALL
            .into_iter()
            .find(|b| b.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Break::ALL.iter().map(|b| b.name()).collect();
                format!("unknown break {s:?}; one of {}", names.join(", "))
            })
    }
}

impl Default for ModuleConfig {
    fn default() -> Self {
        ModuleConfig {
            id: 1,
            sample_period_us: 5000,
            lag_ms: 2.0,
            drift_ppm: 40.0,
            clock_offset_us: 1_000_000,
            drop_rate: 0.0,
            corrupt_rate: 0.0,
            noise_v_rms: 0.021 / 6.0,
            seed: 1,
            variant: Variant::A05B,
            vcc_v: 5.0,
            wiring: Wiring::SingleEnded,
            pga: Pga::Within4_096V,
            data_rate: DataRate::Sps860,
            module_amps: false,
            motor: DcMotorParams::default(),
            baud: 115_200,
            sensor_gain: 1.0,
            sensor_offset_a: 0.0,
            sync_reply_delay_us: 0,
            sample_after_command_us: None,
            fault_current_a: 0.0,
            fault_after_ms: 0,
            garbage_ms: 0,
            garbage_after_ms: 0,
            flood_ms: 0,
            flood_after_ms: 0,
            first_seq: 0,
            breaks: Vec::new(),
        }
    }
}

impl ModuleConfig {
    /// Whether the module plays this departure from the spec.
    pub fn breaks(&self, b: Break) -> bool {
        self.breaks.contains(&b)
    }

    /// The ADS1115 channel the wiring uses (AIN0, or AIN0 − AIN3).
    pub fn channel(&self) -> Channel {
        match self.wiring {
            Wiring::SingleEnded => Channel::SingleA0,
            Wiring::Differential => Channel::DifferentialA0A3,
        }
    }

    /// The module clock at a host time, µs (not wrapped).
    pub fn module_time_us(&self, host: Duration) -> u64 {
        let host_us = host.as_secs_f64() * 1e6;
        self.clock_offset_us + (host_us * (1.0 + self.drift_ppm * 1e-6)).floor() as u64
    }

    /// The host time at which the module clock reads `module_us` (the earliest such time).
    pub fn host_time_of(&self, module_us: u64) -> Duration {
        let since = module_us.saturating_sub(self.clock_offset_us) as f64;
        let host_us = (since / (1.0 + self.drift_ppm * 1e-6)).ceil();
        let mut t = Duration::from_micros(host_us as u64);
        // Floating error at the boundary: step to the first host µs that reads module_us.
        while self.module_time_us(t) < module_us {
            t += Duration::from_micros(1);
        }
        t
    }

    /// The wire time of `bytes` bytes at the configured baud.
    pub fn wire_time(&self, bytes: usize) -> Duration {
        Duration::from_secs_f64(bytes as f64 * 10.0 / f64::from(self.baud.max(1)))
    }
}

/// Why a mock module could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ModuleError {
    /// The id is broadcast or above.
    #[error("module id {0:#04x} is not 0x00..=0x7e")]
    BadId(u8),
    /// The mock ADC did not take its configuration.
    #[error("mock ADS1115 setup failed: {0}")]
    Adc(String),
}

/// A message the module sends, and the host time it leaves the module.
pub type Outgoing = (Duration, Message);

/// The mock module (see the module docs).
pub struct MockModule<P: Plant = DcMotor> {
    config: ModuleConfig,
    plant: P,
    current: SharedValue,
    adc: Ads1115<MockBus>,
    sensor: Acs712,
    /// Host time the plant has been stepped to.
    now: Duration,
    drive: Drive,
    /// Drives waiting out the lag: (host time they take effect, drive).
    pending: VecDeque<(Duration, Drive)>,
    command_tick: u32,
    streaming: bool,
    seq: u16,
    /// Module time of the next sample, µs.
    next_sample_us: u64,
    last_feed: Duration,
    true_current_a: f64,
    /// Before this host time the ADC has no valid conversion yet.
    adc_ready: Duration,
    /// Host time the sample stream first started (for the fault knob).
    stream_started: Option<Duration>,
    /// Samples sent since the stream last started.
    stream_samples: u32,
}

impl<P: Plant> std::fmt::Debug for MockModule<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MockModule")
            .field("id", &self.config.id)
            .field("streaming", &self.streaming)
            .field("seq", &self.seq)
            .finish()
    }
}

impl MockModule<DcMotor> {
    /// A module with the [`DcMotor`] of `config.motor`, on `clock` (virtual or monotonic).
    pub fn new(config: ModuleConfig, clock: Clock) -> Result<Self, ModuleError> {
        let motor = DcMotor::new(config.motor);
        Self::with_plant(config, clock, motor)
    }
}

impl<P: Plant> MockModule<P> {
    /// A module driving any [`Plant`].
    pub fn with_plant(
        config: ModuleConfig,
        clock: Clock,
        mut plant: P,
    ) -> Result<Self, ModuleError> {
        if config.id >= BROADCAST {
            return Err(ModuleError::BadId(config.id));
        }
        // The chain reads its zero error before the motor ever runs.
        let current = SharedValue::new(config.sensor_offset_a);
        let model = Acs712Model::new(config.variant, config.vcc_v)
            .with_noise(config.noise_v_rms, config.seed);
        let chip = MockAds1115::new(clock.clone())
            .with_input(0, model.output(Signal::shared(current.clone())))
            .with_input(3, model.reference());
        let bus = MockBus::new();
        bus.attach(DEFAULT_ADDRESS, chip)
            .map_err(|e| ModuleError::Adc(e.to_string()))?;
        let mut adc =
            Ads1115::new(bus, DEFAULT_ADDRESS).map_err(|e| ModuleError::Adc(e.to_string()))?;
        let adc_err = |e: crate::ads1115::Error<_>| ModuleError::Adc(e.to_string());
        // In single-shot mode each setter starts a conversion: the data rate first, so the
        // stray one is short; the new PGA and mux apply from the conversions after it.
        adc.set_data_rate(config.data_rate).map_err(adc_err)?;
        adc.set_pga(config.pga).map_err(adc_err)?;
        adc.into_continuous().map_err(adc_err)?;
        adc.select_channel(config.channel()).map_err(adc_err)?;
        let now = clock.now();
        plant.start_at(now);
        // Stray conversion, one with the old mux, one with the new: then codes are good
        // (with the oscillator at its slowest, −10 %).
        let adc_ready =
            now + crate::mock::ads1115::DEFAULT_STARTUP + config.data_rate.conversion_time(0.9) * 3;
        let first_seq = config.first_seq;
        Ok(MockModule {
            sensor: Acs712::new(config.variant, config.vcc_v),
            config,
            plant,
            current,
            adc,
            now,
            drive: Drive::Stopped,
            pending: VecDeque::new(),
            command_tick: Sample::NO_COMMAND,
            streaming: false,
            seq: first_seq,
            next_sample_us: 0,
            last_feed: now,
            true_current_a: 0.0,
            adc_ready,
            stream_started: None,
            stream_samples: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ModuleConfig {
        &self.config
    }

    /// Module id.
    pub fn id(&self) -> u8 {
        self.config.id
    }

    /// The motor current now (before the sensor), amps.
    pub fn true_current_a(&self) -> f64 {
        self.true_current_a
    }

    /// The plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// True while samples stream.
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// What the module answers to `IDENTIFY`.
    pub fn identity(&self) -> Identity {
        let mut caps = Identity::CAP_SPEED | Identity::CAP_DUTY | Identity::CAP_TIME_SYNC;
        if self.config.module_amps {
            caps |= Identity::CAP_AMPS;
        }
        let mut channel = [ChannelInfo::default(); MAX_CHANNELS];
        channel[0] = ChannelInfo {
            sensor: match self.config.wiring {
                Wiring::SingleEnded => SensorKind::Acs712SingleEnded,
                Wiring::Differential => SensorKind::Acs712Differential,
            },
            mux: self.config.channel().bits() as u8,
            pga: self.config.pga.bits() as u8,
        };
        Identity {
            firmware_major: 1,
            firmware_minor: 0,
            capabilities: caps,
            sample_period_us: self.config.sample_period_us,
            channels: 1,
            channel,
        }
    }

    /// The host time of the next thing the module does on its own (sample, lagged drive
    /// change, watchdog), if any.
    pub fn next_event(&self) -> Option<Duration> {
        let mut next: Option<Duration> = self.pending.front().map(|p| p.0);
        let mut consider = |t: Duration| next = Some(next.map_or(t, |n| n.min(t)));
        if self.streaming {
            consider(self.config.host_time_of(self.next_sample_us));
            // The watchdog arms with the stream, whatever the motor output (protocol §6).
            if !self.config.breaks(Break::Watchdog) {
                consider(self.last_feed + WATCHDOG);
            }
        }
        next
    }

    fn step_plant_to(&mut self, t: Duration) {
        if t > self.now {
            let dt_s = (t - self.now).as_secs_f64();
            self.true_current_a = self.plant.step(self.drive, dt_s);
            let fault_a = match self.stream_started {
                Some(s)
                    if self.config.fault_current_a != 0.0
                        && t >= s + Duration::from_millis(self.config.fault_after_ms) =>
                {
                    self.config.fault_current_a
                }
                _ => 0.0,
            };
            self.true_current_a += fault_a;
            self.current
                .set(self.config.sensor_gain * self.true_current_a + self.config.sensor_offset_a);
            self.now = t;
        }
    }

    /// Run the module up to host time `t` (times before the last call are ignored); what it
    /// sends on its own in that time (samples, a watchdog fault) is appended to `out`.
    pub fn advance_to(&mut self, t: Duration, out: &mut Vec<Outgoing>) {
        while let Some(e) = self.next_event().filter(|e| *e <= t) {
            let e = e.max(self.now);
            self.step_plant_to(e);
            while let Some(&(at, d)) = self.pending.front() {
                if at > e {
                    break;
                }
                self.drive = d;
                self.pending.pop_front();
            }
            if self.streaming
                && e >= self.last_feed + WATCHDOG
                && !self.config.breaks(Break::Watchdog)
            {
                self.stop();
                // The detail is the silence, ms (as the reference firmware sends it).
                let silence_ms = (e - self.last_feed).as_millis();
                out.push((
                    e,
                    Message::Fault {
                        code: FaultCode::Watchdog,
                        detail: u16::try_from(silence_ms).unwrap_or(u16::MAX),
                    },
                ));
            }
            if self.streaming && e >= self.config.host_time_of(self.next_sample_us) {
                let s = self.sample(self.next_sample_us);
                out.push((e, Message::Sample(s)));
                self.seq = self.seq.wrapping_add(1);
                self.stream_samples += 1;
                if self.config.breaks(Break::Seq) && self.stream_samples == 19 {
                    self.seq = self.seq.wrapping_add(1);
                }
                self.next_sample_us += u64::from(self.config.sample_period_us.max(1));
            }
        }
        self.step_plant_to(t);
    }

    fn sample(&mut self, module_us: u64) -> Sample {
        let mut s = Sample {
            seq: self.seq,
            module_time_us: module_us as u32,
            command_tick: self.command_tick,
            flags: 0,
            channels: 1,
            codes: [0; MAX_CHANNELS],
            amps_ma: [0; MAX_CHANNELS],
        };
        let read = if self.now < self.adc_ready {
            Err(())
        } else {
            self.adc.read_latest().map_err(|_| ())
        };
        match read {
            Ok(code) => {
                s.codes[0] = code;
                if self.config.module_amps {
                    s.flags |= Sample::FLAG_AMPS;
                    let a =
                        self.sensor
                            .amps_from_code(self.config.channel(), self.config.pga, code);
                    s.amps_ma[0] = (a * 1000.0).round().clamp(-32768.0, 32767.0) as i16;
                }
            }
            Err(()) => s.flags |= Sample::FLAG_READ_FAILED,
        }
        s
    }

    fn stop(&mut self) {
        self.drive = Drive::Stopped;
        self.pending.clear();
        self.streaming = false;
    }

    fn start_stream(&mut self, t: Duration) {
        if !self.streaming {
            self.streaming = true;
            self.stream_samples = 0;
            self.stream_started.get_or_insert(t);
            // First sample one period from now, on the module's clock.
            self.next_sample_us =
                self.config.module_time_us(t) + u64::from(self.config.sample_period_us);
        }
    }

    /// Take a frame received at host time `t`; replies go to `out`. Frames for other modules
    /// are ignored.
    pub fn handle_at(&mut self, t: Duration, frame: &Frame, out: &mut Vec<Outgoing>) {
        if frame.module != self.config.id
            && frame.module != BROADCAST
            && !self.config.breaks(Break::OtherId)
        {
            return;
        }
        self.advance_to(t, out);
        let t = t.max(self.now);
        match frame.message {
            Message::StopAll
                if frame.module == BROADCAST && self.config.breaks(Break::StopBroadcast) => {}
            Message::StopAll => self.stop(),
            Message::Command(c) => self.command(t, c, out),
            Message::Heartbeat { state } => {
                if !self.config.breaks(Break::Heartbeat) {
                    self.last_feed = t;
                }
                if state == ModuleState::Running {
                    self.start_stream(t);
                }
            }
            Message::TimeSync { token } => {
                let at = t + Duration::from_micros(u64::from(self.config.sync_reply_delay_us));
                out.push((
                    at,
                    Message::TimeSyncReply {
                        token,
                        module_time_us: self.config.module_time_us(at) as u32,
                    },
                ));
            }
            Message::Identify => out.push((t, Message::Identity(self.identity()))),
            // Module → host messages sent to a module are ignored, as firmware would.
            Message::Fault { .. }
            | Message::Sample(_)
            | Message::TimeSyncReply { .. }
            | Message::Identity(_) => {}
        }
    }

    fn command(&mut self, t: Duration, c: Command, out: &mut Vec<Outgoing>) {
        let drive = match c.mode {
            Mode::Speed => Drive::Speed {
                wheel_rad_s: f64::from(c.value) / 1000.0,
            },
            Mode::Duty => Drive::Duty {
                duty: (f64::from(c.value) / 10000.0).clamp(-1.0, 1.0),
            },
            Mode::Reserved(_) if self.config.breaks(Break::UnknownMode) => Drive::Duty {
                duty: (f64::from(c.value) / 10000.0).clamp(-1.0, 1.0),
            },
            Mode::Reserved(m) => {
                out.push((
                    t,
                    Message::Fault {
                        code: FaultCode::Motor,
                        detail: u16::from(m),
                    },
                ));
                return;
            }
        };
        self.command_tick = c.tick;
        self.last_feed = t;
        self.start_stream(t);
        if let Some(after) = self.config.sample_after_command_us {
            self.next_sample_us = self.config.module_time_us(t) + u64::from(after);
        }
        let lag = Duration::from_secs_f64(self.config.lag_ms.max(0.0) / 1000.0);
        self.pending.push_back((t + lag, drive));
    }
}

#[cfg(test)]
mod tests;
