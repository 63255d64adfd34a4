//! The suite's side of the conversation: sending, waiting with timeouts, fences, lockstep
//! streams, and describing what came back.

use std::time::Duration;

use rig_clock::Clock;

use super::{Options, RawLink};
use crate::link::codec::{encode, Frame, CRC16, MAX_WIRE};
use crate::link::message::{
    Command, FaultCode, Identity, Message, Mode, ModuleState, Sample, PROTOCOL_VERSION,
};

/// Why a check failed: what the spec asks for and what came back.
#[derive(Debug)]
pub(crate) struct Failure {
    pub expected: String,
    pub got: String,
}

/// A check step: its value, or the failure that ends the check.
pub(crate) type Step<T> = std::result::Result<T, Failure>;

/// Shorthand for a [`Failure`].
pub(crate) fn fail<T>(expected: impl Into<String>, got: impl Into<String>) -> Step<T> {
    Err(Failure {
        expected: expected.into(),
        got: got.into(),
    })
}

/// What a lockstep feeds the module with, one frame per `SAMPLE` received.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Feed {
    /// A `COMMAND` with value 0 in the session's mode, a new tick each; every 8th followed at
    /// once by a `TIME_SYNC`, so the module time it was applied by is known.
    Command,
    /// A `COMMAND` with this reserved mode (which must feed nothing).
    ReservedMode(u8),
    /// A `HEARTBEAT` with this state byte.
    Heartbeat(u8),
}

/// What a lockstep saw.
#[derive(Clone, Debug, Default)]
pub(crate) struct Capture {
    pub samples: Vec<Sample>,
    /// `FAULT`s other than the watchdog, in order.
    pub faults: Vec<(FaultCode, u16)>,
    /// The watchdog fault's detail, if it fired (the lockstep ends there).
    pub watchdog: Option<u16>,
    /// Frames that are neither (time-sync replies excepted).
    pub others: Vec<Frame>,
    /// Ticks sent, in order.
    pub ticks: Vec<u32>,
    /// (tick, module time by which it had been applied): from the `TIME_SYNC` after it.
    pub applied_by: Vec<(u32, u32)>,
    /// Feed frames sent.
    pub fed: usize,
}

/// One run of the suite against one module.
pub(crate) struct Session<'l> {
    link: &'l mut dyn RawLink,
    pub opts: Options,
    pub clock: Clock,
    /// The module's `IDENTITY`, once the identify check has it.
    pub identity: Option<Identity>,
    /// The detail of the last `FAULT BAD_FRAME` seen anywhere (the module's running count).
    pub last_bad_frame: Option<u16>,
    /// The tick of the last valid `COMMAND` sent to the module, once one was.
    pub last_tick: Option<u32>,
    next_tick: u32,
    next_token: u32,
    /// The stream capture the stream checks share.
    pub stream: Option<std::result::Result<Capture, (String, String)>>,
}

impl<'l> Session<'l> {
    pub fn new(link: &'l mut dyn RawLink, opts: Options, clock: Clock) -> Self {
        Session {
            link,
            opts,
            clock,
            identity: None,
            last_bad_frame: None,
            last_tick: None,
            next_tick: 1000,
            next_token: 0x00C0_FFEE,
            stream: None,
        }
    }

    pub fn id(&self) -> u8 {
        self.opts.module
    }

    /// The sample period the module announced (5 ms before it did).
    pub fn period_us(&self) -> u32 {
        self.identity.map_or(5000, |i| i.sample_period_us.max(1))
    }

    /// Whether fences and module-time reads may use `TIME_SYNC`.
    pub fn has_sync(&self) -> bool {
        self.identity
            .is_some_and(|i| i.capabilities & Identity::CAP_TIME_SYNC != 0)
    }

    /// The mode the suite commands in: `DUTY` if the module has it, else `SPEED`.
    pub fn mode(&self) -> Mode {
        match self.identity {
            Some(i) if i.capabilities & Identity::CAP_DUTY == 0 => Mode::Speed,
            _ => Mode::Duty,
        }
    }

    /// The wire time of `bytes` at the configured baud, µs (10 bits per byte).
    pub fn wire_us(&self, bytes: usize) -> u32 {
        u32::try_from(bytes as u64 * 10_000_000 / u64::from(self.opts.baud.max(1)))
            .unwrap_or(u32::MAX)
    }

    pub fn tick(&mut self) -> u32 {
        self.next_tick = self.next_tick.wrapping_add(1);
        self.next_tick
    }

    fn token(&mut self) -> u32 {
        self.next_token = self.next_token.wrapping_add(1);
        self.next_token
    }

    fn link_failed<T>(&self, e: crate::link::Error) -> Step<T> {
        fail("the link to carry frames", e.to_string())
    }

    pub fn send(&mut self, module: u8, m: &Message) -> Step<()> {
        match self.link.send(module, m) {
            Ok(()) => Ok(()),
            Err(e) => self.link_failed(e),
        }
    }

    pub fn raw(&mut self, bytes: &[u8]) -> Step<()> {
        match self.link.write_raw(bytes) {
            Ok(()) => Ok(()),
            Err(e) => self.link_failed(e),
        }
    }

    /// A `COMMAND` with value 0 (the suite never turns a motor).
    pub fn command(&mut self, tick: u32, mode: Mode) -> Message {
        Message::Command(Command {
            tick,
            mode,
            value: 0,
        })
    }

    /// Send a valid `COMMAND` with a new tick; returns the tick.
    pub fn send_command(&mut self) -> Step<u32> {
        let tick = self.tick();
        let m = self.command(tick, self.mode());
        self.send(self.id(), &m)?;
        self.last_tick = Some(tick);
        Ok(tick)
    }

    /// The next frame within `timeout`, if any.
    pub fn recv(&mut self, timeout: Duration) -> Step<Option<Frame>> {
        match self.link.recv(timeout) {
            Ok(f) => {
                if let Some(Frame {
                    message:
                        Message::Fault {
                            code: FaultCode::BadFrame,
                            detail,
                        },
                    ..
                }) = f
                {
                    self.last_bad_frame = Some(detail);
                }
                Ok(f)
            }
            Err(e) => self.link_failed(e),
        }
    }

    /// Wait up to `timeout` for a frame `want` accepts; returns it and the frames before it.
    pub fn wait_for(
        &mut self,
        what: &str,
        timeout: Duration,
        mut want: impl FnMut(&Frame) -> bool,
    ) -> Step<(Frame, Vec<Frame>)> {
        let start = self.clock.now();
        let deadline = start + timeout;
        let mut before = Vec::new();
        loop {
            let now = self.clock.now();
            if now >= deadline {
                let got = if before.is_empty() {
                    format!("nothing within {} ms", timeout.as_millis())
                } else {
                    format!(
                        "within {} ms only {}",
                        timeout.as_millis(),
                        show_all(&before)
                    )
                };
                return fail(what, got);
            }
            match self.recv(deadline - now)? {
                Some(f) if want(&f) => return Ok((f, before)),
                Some(f) => before.push(f),
                None => {}
            }
        }
    }

    /// Read the module clock: `TIME_SYNC`, wait for its reply. Returns the module time and the
    /// frames that came before the reply.
    pub fn module_time(&mut self) -> Step<(u32, Vec<Frame>)> {
        let token = self.token();
        let bytes = wire(self.id(), &Message::TimeSync { token });
        self.raw(&bytes)?;
        self.sync_reply(token)
    }

    /// Wait for the `TIME_SYNC_REPLY` with `token`.
    pub fn sync_reply(&mut self, token: u32) -> Step<(u32, Vec<Frame>)> {
        let (f, before) = self.wait_for(
            "a TIME_SYNC_REPLY echoing the token",
            self.opts.frame_timeout,
            |f| matches!(f.message, Message::TimeSyncReply { token: t, .. } if t == token),
        )?;
        match f.message {
            Message::TimeSyncReply { module_time_us, .. } => Ok((module_time_us, before)),
            _ => fail("a TIME_SYNC_REPLY", show(&f)),
        }
    }

    /// Everything the module sent in answer to what was sent before: a `TIME_SYNC` (or, for a
    /// module without time sync, an `IDENTIFY`) and the frames before its answer, which a
    /// module handling its input in order sends first.
    pub fn fence(&mut self) -> Step<Vec<Frame>> {
        if self.has_sync() {
            return self.module_time().map(|(_, before)| before);
        }
        let id = self.id();
        self.send(id, &Message::Identify)?;
        let (_, before) = self.wait_for(
            "the IDENTITY answering the fence IDENTIFY",
            self.opts.frame_timeout,
            |f| f.module == id && matches!(f.message, Message::Identity(_)),
        )?;
        Ok(before)
    }

    /// Collect every frame for `module_us` of the module's clock (wall time without time
    /// sync), ending with a fence.
    pub fn quiet_for(&mut self, module_us: u32) -> Step<Vec<Frame>> {
        let mut seen = Vec::new();
        if !self.has_sync() {
            let end = self.clock.now() + Duration::from_micros(u64::from(module_us));
            while self.clock.now() < end {
                let left = end.saturating_sub(self.clock.now());
                seen.extend(self.recv(left)?);
            }
            seen.extend(self.fence()?);
            return Ok(seen);
        }
        let (t0, before) = self.module_time()?;
        seen.extend(before);
        let give_up = self.clock.now()
            + self.opts.frame_timeout
            + Duration::from_micros(4 * u64::from(module_us));
        loop {
            let step = Duration::from_micros(u64::from(module_us / 4).clamp(1000, 20_000));
            let end = self.clock.now() + step;
            while self.clock.now() < end {
                let left = end.saturating_sub(self.clock.now());
                seen.extend(self.recv(left)?);
            }
            let (t, before) = self.module_time()?;
            seen.extend(before);
            if t.wrapping_sub(t0) >= module_us {
                return Ok(seen);
            }
            if self.clock.now() > give_up {
                return fail(
                    format!("the module clock to advance {module_us} µs"),
                    format!("it advanced {} µs", t.wrapping_sub(t0)),
                );
            }
        }
    }

    /// Stop the module (`STOP_ALL` to its id) and drain what it had in flight.
    pub fn reset(&mut self) -> Step<()> {
        let id = self.id();
        self.send(id, &Message::StopAll)?;
        self.fence().map(|_| ())
    }

    /// Start the stream with a valid `COMMAND`; returns its tick and the first `SAMPLE`.
    pub fn start_stream(&mut self) -> Step<(u32, Sample)> {
        let tick = self.send_command()?;
        let (f, _) = self.wait_for(
            "a SAMPLE after the first COMMAND",
            self.opts.frame_timeout,
            is_sample,
        )?;
        Ok((tick, sample_of(&f)))
    }

    /// Feed the running stream one frame per `SAMPLE` received until `count` samples came or
    /// the watchdog fired. A module that goes silent fails with what it last said.
    pub fn lockstep(&mut self, count: usize, feed: Feed) -> Step<Capture> {
        let mut c = Capture::default();
        let id = self.id();
        let mut pending_sync: Vec<(u32, u32)> = Vec::new();
        while c.samples.len() < count {
            let Some(f) = self.recv(self.opts.frame_timeout)? else {
                return fail(
                    "a SAMPLE every period while the stream is fed",
                    format!(
                        "nothing for {} ms after {} samples",
                        self.opts.frame_timeout.as_millis(),
                        c.samples.len()
                    ),
                );
            };
            match f.message {
                Message::Sample(s) if f.module == id => {
                    c.samples.push(s);
                    self.feed(feed, &mut c, &mut pending_sync)?;
                }
                Message::Fault {
                    code: FaultCode::Watchdog,
                    detail,
                } if f.module == id => {
                    c.watchdog = Some(detail);
                    break;
                }
                Message::Fault { code, detail } if f.module == id => c.faults.push((code, detail)),
                Message::TimeSyncReply {
                    token,
                    module_time_us,
                } if f.module == id => {
                    if let Some(i) = pending_sync.iter().position(|p| p.0 == token) {
                        let (_, tick) = pending_sync.remove(i);
                        c.applied_by.push((tick, module_time_us));
                    }
                }
                _ => c.others.push(f),
            }
        }
        Ok(c)
    }

    fn feed(&mut self, feed: Feed, c: &mut Capture, syncs: &mut Vec<(u32, u32)>) -> Step<()> {
        let id = self.id();
        c.fed += 1;
        match feed {
            Feed::Command => {
                let tick = self.tick();
                let mut bytes = wire(id, &self.command(tick, self.mode()));
                if c.fed.is_multiple_of(8) && self.has_sync() {
                    let token = self.token();
                    bytes.extend(wire(id, &Message::TimeSync { token }));
                    syncs.push((token, tick));
                }
                self.raw(&bytes)?;
                self.last_tick = Some(tick);
                c.ticks.push(tick);
            }
            Feed::ReservedMode(m) => {
                let tick = self.tick();
                let msg = self.command(tick, Mode::Reserved(m));
                self.send(id, &msg)?;
                c.ticks.push(tick);
            }
            Feed::Heartbeat(state) => self.send(
                id,
                &Message::Heartbeat {
                    state: ModuleState::from_u8(state),
                },
            )?,
        }
        Ok(())
    }
}

/// One message as the wire carries it to `module`.
pub(crate) fn wire(module: u8, m: &Message) -> Vec<u8> {
    let mut buf = [0u8; MAX_WIRE];
    // The suite only encodes messages it built within the protocol's ranges.
    let n = encode(m, module, &mut buf).unwrap_or(0);
    buf[..n].to_vec()
}

/// A frame built by hand: any version, type and payload, the CRC xored with `crc_xor` (0 for
/// a good one), COBS-encoded and delimited.
pub(crate) fn raw_frame(
    version: u8,
    kind: u8,
    module: u8,
    payload: &[u8],
    crc_xor: u16,
) -> Vec<u8> {
    let mut raw = vec![version, kind, module];
    raw.extend_from_slice(payload);
    let crc = CRC16.checksum(&raw) ^ crc_xor;
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut out = vec![0u8; cobs::max_encoding_length(raw.len()) + 1];
    let n = cobs::encode(&raw, &mut out);
    out.truncate(n);
    out.push(0);
    out
}

/// A good frame of version [`PROTOCOL_VERSION`].
pub(crate) fn good_frame(kind: u8, module: u8, payload: &[u8]) -> Vec<u8> {
    raw_frame(PROTOCOL_VERSION, kind, module, payload, 0)
}

/// `n` bytes of garbage without a `0x00`, the same every run.
pub(crate) fn garbage(n: usize, seed: u32) -> Vec<u8> {
    let mut x = seed | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x % 255) as u8 + 1
        })
        .collect()
}

pub(crate) fn is_sample(f: &Frame) -> bool {
    matches!(f.message, Message::Sample(_))
}

pub(crate) fn sample_of(f: &Frame) -> Sample {
    match f.message {
        Message::Sample(s) => s,
        // Callers only pass frames `is_sample` accepted.
        _ => Sample {
            seq: 0,
            module_time_us: 0,
            command_tick: Sample::NO_COMMAND,
            flags: 0,
            channels: 0,
            codes: [0; 4],
            amps_ma: [0; 4],
        },
    }
}

/// The `FAULT`s among `frames` with this code.
pub(crate) fn faults(frames: &[Frame], code: FaultCode) -> Vec<u16> {
    frames
        .iter()
        .filter_map(|f| match f.message {
            Message::Fault { code: c, detail } if c == code => Some(detail),
            _ => None,
        })
        .collect()
}

pub(crate) fn fault_name(code: FaultCode) -> String {
    match code {
        FaultCode::Watchdog => "WATCHDOG".into(),
        FaultCode::Adc => "ADC".into(),
        FaultCode::Overcurrent => "OVERCURRENT".into(),
        FaultCode::BadFrame => "BAD_FRAME".into(),
        FaultCode::Motor => "MOTOR".into(),
        FaultCode::Reserved(b) => format!("code {b}"),
    }
}

/// One frame, briefly, as a table cell shows it.
pub(crate) fn show(f: &Frame) -> String {
    let body = match f.message {
        Message::StopAll => "STOP_ALL".to_owned(),
        Message::Fault { code, detail } => format!("FAULT {} detail {detail}", fault_name(code)),
        Message::Command(c) => format!("COMMAND tick {}", c.tick),
        Message::Sample(s) => format!(
            "SAMPLE seq {} t {} µs tick {}",
            s.seq,
            s.module_time_us,
            if s.command_tick == Sample::NO_COMMAND {
                "none".to_owned()
            } else {
                s.command_tick.to_string()
            }
        ),
        Message::TimeSync { token } => format!("TIME_SYNC {token:#x}"),
        Message::TimeSyncReply {
            token,
            module_time_us,
        } => format!("TIME_SYNC_REPLY {token:#x} at {module_time_us} µs"),
        Message::Heartbeat { state } => format!("HEARTBEAT {}", state.to_u8()),
        Message::Identify => "IDENTIFY".to_owned(),
        Message::Identity(i) => format!(
            "IDENTITY v{}.{} caps {:#x} {} µs {} ch",
            i.firmware_major, i.firmware_minor, i.capabilities, i.sample_period_us, i.channels
        ),
    };
    format!("{body} (id {})", f.module)
}

/// Several frames, the first few in full.
pub(crate) fn show_all(frames: &[Frame]) -> String {
    if frames.is_empty() {
        return "nothing".to_owned();
    }
    let mut s: Vec<String> = frames.iter().take(4).map(show).collect();
    if frames.len() > 4 {
        s.push(format!("… {} more", frames.len() - 4));
    }
    s.join(", ")
}
