//! A register-accurate mock ADS1115.
//!
//! Registers, power-up values and field meanings follow the datasheet (SBAS444; see
//! `docs/registers.md`). Time comes from a [`Clock`] (virtual or real); the chip's state is
//! brought up to date on every bus access, so no thread runs behind it:
//!
//! - single-shot: writing OS = 1 while idle starts one conversion with the config just written;
//!   it takes start-up + 1/DR (oscillator factor applied). OS reads 0 while busy, 1 when idle. A
//!   write with OS = 1 during a conversion starts nothing.
//! - continuous: conversions follow back to back every 1/DR; a new config applies from the
//!   conversion after the one in flight (so a mux change costs up to two periods); OS reads 0.
//! - each input is a [`Signal`], sampled when the conversion completes (or averaged over the
//!   conversion, [`MockAds1115::with_window_average`]); code = clamp(round(V / LSB)) in two's
//!   complement, clipping at full scale.
//! - comparator: traditional and window modes, queue 1/2/4, latching (cleared by reading the
//!   conversion register), polarity; and the conversion-ready mode (Hi MSB = 1, Lo MSB = 0,
//!   queue on): asserted after a single-shot conversion until the next starts, an 8 µs pulse per
//!   conversion in continuous mode.
//! - the general-call reset (0x00, 0x06) restores power-up state.
//! - a fault knob, [`MockAds1115::with_nack_burst`]: from a given time the chip NACKs a number
//!   of transactions in a row (a chip browning out, a glitching bus), its registers untouched.

use std::time::Duration;

use rig_clock::Clock;

use super::bus::{I2cDevice, Nack};
use super::signal::Signal;
use crate::ads1115::{config as cfg, register, volts_to_code, Channel, DataRate, Pga};

/// Start-up of the oscillator before a conversion out of power-down (datasheet: ≈25 µs).
pub const DEFAULT_STARTUP: Duration = Duration::from_micros(25);

/// Width of the ALERT/RDY pulse at the end of each continuous conversion (datasheet: ≈8 µs).
pub const RDY_PULSE: Duration = Duration::from_micros(8);

/// Continuous conversions evaluated one by one after a long gap; older ones are skipped, since
/// only the comparator queue (at most 4 deep) could notice them.
const MAX_CATCH_UP: u64 = 64;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Settings {
    channel: Channel,
    pga: Pga,
    data_rate: DataRate,
}

impl Settings {
    fn of(config: u16) -> Settings {
        Settings {
            channel: Channel::from_bits(config >> cfg::MUX_SHIFT),
            pga: Pga::from_bits(config >> cfg::PGA_SHIFT),
            data_rate: DataRate::from_bits(config >> cfg::DR_SHIFT),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Power-down: idle, OS reads 1.
    PowerDown,
    /// One conversion running, ending at `end`.
    SingleShot { settings: Settings, end: Duration },
    /// Back-to-back conversions; the one in flight ends at `end`. `stop` = MODE was set to
    /// single-shot: power down once the conversion in flight completes.
    Continuous {
        settings: Settings,
        end: Duration,
        stop: bool,
    },
}

/// The mock chip. Attach it to a [`super::bus::MockBus`] at 0x48..=0x4B.
pub struct MockAds1115 {
    clock: Clock,
    inputs: [Signal; 4],
    rate_factor: f64,
    startup: Duration,
    /// Input samples averaged over each conversion; 1 = the value at its end.
    average_points: u32,
    pointer: u8,
    /// Config as written, OS bit excluded (OS is state, not storage).
    config: u16,
    conversion: i16,
    lo_thresh: u16,
    hi_thresh: u16,
    state: State,
    comparator_count: u8,
    alert_asserted: bool,
    last_end: Option<Duration>,
    conversions: u64,
    conversions_started: u64,
    /// NACK bursts still to come: (clock time, transactions), in time order.
    nack_bursts: Vec<(Duration, u32)>,
    /// Transactions still to NACK in the burst under way.
    nacks_left: u32,
    /// Transactions NACKed so far.
    nacked: u64,
}

impl MockAds1115 {
    /// A chip at power-up, all inputs at 0 V, nominal oscillator, 25 µs start-up.
    pub fn new(clock: Clock) -> Self {
        MockAds1115 {
            clock,
            inputs: Default::default(),
            rate_factor: 1.0,
            startup: DEFAULT_STARTUP,
            average_points: 1,
            pointer: register::CONVERSION,
            config: cfg::RESET & !cfg::OS,
            conversion: 0,
            lo_thresh: 0x8000,
            hi_thresh: 0x7FFF,
            state: State::PowerDown,
            comparator_count: 0,
            alert_asserted: false,
            last_end: None,
            conversions: 0,
            conversions_started: 0,
            nack_bursts: Vec::new(),
            nacks_left: 0,
            nacked: 0,
        }
    }

    /// From clock time `at`, NACK the next `transactions` transactions addressed to the chip,
    /// writes and reads alike, at their first byte; the registers and conversions go on
    /// untouched. Several bursts may be set.
    pub fn with_nack_burst(mut self, at: Duration, transactions: u32) -> Self {
        let i = self.nack_bursts.partition_point(|b| b.0 <= at);
        self.nack_bursts.insert(i, (at, transactions));
        self
    }

    /// Transactions NACKed so far by [`MockAds1115::with_nack_burst`].
    pub fn nacked(&self) -> u64 {
        self.nacked
    }

    /// Whether this transaction is NACKed (a burst due now or under way).
    fn nack_now(&mut self) -> bool {
        let now = self.clock.now();
        while self.nack_bursts.first().is_some_and(|b| b.0 <= now) {
            let (_, n) = self.nack_bursts.remove(0);
            self.nacks_left = self.nacks_left.saturating_add(n);
        }
        if self.nacks_left == 0 {
            return false;
        }
        self.nacks_left -= 1;
        self.nacked += 1;
        true
    }

    /// Feeds analog input `ain` (0..=3; others ignored) from a signal, volts against GND.
    pub fn set_input(&mut self, ain: usize, signal: Signal) {
        if let Some(slot) = self.inputs.get_mut(ain) {
            *slot = signal;
        }
    }

    /// Builder form of [`MockAds1115::set_input`].
    pub fn with_input(mut self, ain: usize, signal: Signal) -> Self {
        self.set_input(ain, signal);
        self
    }

    /// Runs the oscillator at `rate_factor` × nominal (the datasheet allows 0.9..=1.1).
    pub fn with_rate_factor(mut self, rate_factor: f64) -> Self {
        if rate_factor.is_finite() && rate_factor > 0.0 {
            self.rate_factor = rate_factor;
        }
        self
    }

    /// Changes the oscillator factor from the next conversion on (a chip drifting with
    /// temperature, or one out of specification).
    pub fn set_rate_factor(&mut self, rate_factor: f64) {
        if rate_factor.is_finite() && rate_factor > 0.0 {
            self.update();
            self.rate_factor = rate_factor;
        }
    }

    /// Averages `points` input samples spread evenly over each conversion instead of taking
    /// the value at its end: closer to a ΔΣ converter, which integrates over the conversion
    /// (the real digital filter is a sinc, not a plain mean). Each sample calls the input's
    /// signal, so per-call noise is averaged too.
    pub fn with_window_average(mut self, points: u32) -> Self {
        self.average_points = points.max(1);
        self
    }

    /// Sets the start-up time out of power-down (25 µs datasheet, up to ≈110 µs reported).
    pub fn with_startup(mut self, startup: Duration) -> Self {
        self.startup = startup;
        self
    }

    /// Conversions completed since power-up, as of now.
    pub fn conversion_count(&mut self) -> u64 {
        self.update();
        self.conversions
    }

    /// Conversions started since power-up (the stray ones included), as of now.
    pub fn conversions_started(&mut self) -> u64 {
        self.update();
        self.conversions_started
    }

    /// The config register as the bus would read it now.
    pub fn config_register(&mut self) -> u16 {
        self.update();
        self.config
            | if self.state == State::PowerDown {
                cfg::OS
            } else {
                0
            }
    }

    /// True while a conversion is running.
    pub fn is_converting(&mut self) -> bool {
        self.update();
        self.state != State::PowerDown
    }

    /// True when ALERT/RDY is asserted (comparator alert, or conversion ready in RDY mode).
    pub fn alert_asserted(&mut self) -> bool {
        self.update();
        if self.comparator_off() {
            return false;
        }
        if self.rdy_mode() {
            return match self.state {
                State::PowerDown => self.last_end.is_some(),
                State::SingleShot { .. } => false,
                State::Continuous { .. } => self
                    .last_end
                    .is_some_and(|t| self.clock.now() < t + RDY_PULSE),
            };
        }
        self.alert_asserted
    }

    /// Logic level of the open-drain ALERT/RDY pin (with its pull-up): false = low.
    pub fn alert_pin_high(&mut self) -> bool {
        let active_high = self.config & cfg::COMP_POL != 0;
        let asserted = self.alert_asserted();
        // Comparator off: high-Z, pulled up.
        if self.comparator_off() {
            return true;
        }
        asserted == active_high
    }

    fn comparator_off(&self) -> bool {
        self.config & cfg::COMP_QUE_MASK == cfg::COMP_QUE_MASK
    }

    fn rdy_mode(&self) -> bool {
        self.hi_thresh & 0x8000 != 0 && self.lo_thresh & 0x8000 == 0
    }

    fn conversion_time(&self, s: &Settings) -> Duration {
        s.data_rate.conversion_time(self.rate_factor)
    }

    /// Completes every conversion due by now.
    fn update(&mut self) {
        let now = self.clock.now();
        loop {
            match self.state {
                State::PowerDown => return,
                State::SingleShot { settings, end } => {
                    if end > now {
                        return;
                    }
                    self.complete(settings, end);
                    self.state = State::PowerDown;
                }
                State::Continuous {
                    settings,
                    mut end,
                    stop,
                } => {
                    if end > now {
                        return;
                    }
                    if stop {
                        self.complete(settings, end);
                        self.state = State::PowerDown;
                        return;
                    }
                    // After a long gap, skip straight to the last few conversions.
                    let next = Settings::of(self.config);
                    let period = self.conversion_time(&next);
                    if now > end + period * MAX_CATCH_UP as u32 {
                        self.complete(settings, end);
                        let skip = (now - end).as_nanos() / period.as_nanos().max(1);
                        let skip = skip.saturating_sub(MAX_CATCH_UP as u128);
                        end += period * u32::try_from(skip).unwrap_or(u32::MAX);
                        self.conversions_started += u64::try_from(skip).unwrap_or(u64::MAX);
                        self.conversions += u64::try_from(skip).unwrap_or(u64::MAX);
                    } else {
                        self.complete(settings, end);
                    }
                    self.conversions_started += 1;
                    self.state = State::Continuous {
                        settings: next,
                        end: end + period,
                        stop: false,
                    };
                }
            }
        }
    }

    /// One conversion finished at `t`: sample the inputs, store the code, run the comparator.
    fn complete(&mut self, s: Settings, t: Duration) {
        let (p, n) = s.channel.inputs();
        let points = self.average_points.max(1);
        let period = self.conversion_time(&s);
        let mut sum_v = 0.0;
        for k in 0..points {
            // Evenly over the conversion, the last point at its end.
            let back = period.mul_f64(f64::from(points - 1 - k) / f64::from(points));
            let tk = t.saturating_sub(back);
            let vp = self.inputs[p].value_at(tk);
            let vn = n.map_or(0.0, |n| self.inputs[n].value_at(tk));
            sum_v += vp - vn;
        }
        let code = volts_to_code(sum_v / f64::from(points), s.pga);
        self.conversion = code;
        self.conversions += 1;
        self.last_end = Some(t);
        self.run_comparator(code);
    }

    fn run_comparator(&mut self, code: i16) {
        if self.comparator_off() || self.rdy_mode() {
            self.comparator_count = 0;
            return;
        }
        let hi = self.hi_thresh as i16;
        let lo = self.lo_thresh as i16;
        let window = self.config & cfg::COMP_MODE != 0;
        let latching = self.config & cfg::COMP_LAT != 0;
        let queue = match self.config & cfg::COMP_QUE_MASK {
            0 => 1,
            1 => 2,
            _ => 4,
        };
        let beyond = if window {
            code > hi || code < lo
        } else {
            code > hi
        };
        if beyond {
            self.comparator_count = self.comparator_count.saturating_add(1);
            if self.comparator_count >= queue {
                self.alert_asserted = true;
            }
        } else {
            self.comparator_count = 0;
            // Non-latching: traditional releases below Lo (hysteresis), window once inside it.
            let release = if window { true } else { code < lo };
            if !latching && release {
                self.alert_asserted = false;
            }
        }
    }

    fn write_config(&mut self, value: u16) {
        let now = self.clock.now();
        self.config = value & !cfg::OS;
        let single_shot = value & cfg::MODE != 0;
        let start = value & cfg::OS != 0;
        let settings = Settings::of(self.config);
        self.state = match self.state {
            State::PowerDown if single_shot && start => {
                self.conversions_started += 1;
                State::SingleShot {
                    settings,
                    end: now + self.startup + self.conversion_time(&settings),
                }
            }
            State::PowerDown if !single_shot => {
                self.conversions_started += 1;
                State::Continuous {
                    settings,
                    end: now + self.startup + self.conversion_time(&settings),
                    stop: false,
                }
            }
            State::PowerDown => State::PowerDown,
            // The conversion in flight finishes with its own settings either way.
            State::SingleShot { settings, end } if !single_shot => State::Continuous {
                settings,
                end,
                stop: false,
            },
            busy @ State::SingleShot { .. } => busy,
            State::Continuous { settings, end, .. } => State::Continuous {
                settings,
                end,
                stop: single_shot,
            },
        };
    }

    fn reset(&mut self) {
        let clock = self.clock.clone();
        let inputs = std::mem::take(&mut self.inputs);
        let (rate_factor, startup) = (self.rate_factor, self.startup);
        *self = MockAds1115::new(clock);
        self.inputs = inputs;
        self.rate_factor = rate_factor;
        self.startup = startup;
    }

    fn register_value(&mut self, reg: u8) -> u16 {
        match reg {
            register::CONVERSION => {
                if self.config & cfg::COMP_LAT != 0 {
                    self.alert_asserted = false;
                }
                self.conversion as u16
            }
            register::CONFIG => {
                self.config
                    | if self.state == State::PowerDown {
                        cfg::OS
                    } else {
                        0
                    }
            }
            register::LO_THRESH => self.lo_thresh,
            _ => self.hi_thresh,
        }
    }
}

impl I2cDevice for MockAds1115 {
    fn write(&mut self, bytes: &[u8]) -> Result<(), Nack> {
        self.update();
        if self.nack_now() {
            return Err(Nack { byte_index: 0 });
        }
        let Some((&pointer, data)) = bytes.split_first() else {
            return Ok(()); // address-only probe
        };
        // Only P[1:0] are decoded; the other pointer bits must be zero.
        if pointer & !0b11 != 0 {
            return Err(Nack { byte_index: 0 });
        }
        self.pointer = pointer;
        if data.len() < 2 {
            return Ok(()); // pointer set; a lone data byte never latches into a register
        }
        let value = u16::from_be_bytes([data[0], data[1]]);
        match pointer {
            register::CONVERSION => {} // read-only: written bytes are ignored
            register::CONFIG => self.write_config(value),
            register::LO_THRESH => self.lo_thresh = value,
            _ => self.hi_thresh = value,
        }
        Ok(())
    }

    fn read(&mut self, buf: &mut [u8]) -> Result<(), Nack> {
        self.update();
        if self.nack_now() {
            return Err(Nack { byte_index: 0 });
        }
        let bytes = self.register_value(self.pointer).to_be_bytes();
        for (i, b) in buf.iter_mut().enumerate() {
            *b = bytes[i % 2];
        }
        Ok(())
    }

    fn general_call(&mut self, bytes: &[u8]) {
        if bytes.first() == Some(&0x06) {
            self.reset();
        }
    }
}
