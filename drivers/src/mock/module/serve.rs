//! Putting a [`MockModule`] on a wire: in-process ([`ModuleLink`]), a serial port or PTY in real
//! time ([`serve_serial`]), or a CAN bus ([`CanNode`]). Faults (`drop_rate`, `corrupt_rate`) are
//! applied here, to the frames the module sends.

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rig_clock::Clock;
use serialport::SerialPort;

use super::{Break, MockModule, Outgoing, Plant};
use crate::link::{
    encode, CanDecoder, CanEncoder, CanTransport, Counters, Decoder, Frame, Link, Message, Result,
    MAX_WIRE,
};

/// Seeded frame faults: drop a frame, or flip one bit of it.
#[derive(Clone, Debug)]
pub struct Impairments {
    drop_rate: f64,
    corrupt_rate: f64,
    rng: StdRng,
    /// Frames dropped so far.
    pub dropped: u64,
    /// Frames corrupted so far.
    pub corrupted: u64,
}

impl Impairments {
    /// Faults at these rates (0…1), from `seed`.
    pub fn new(drop_rate: f64, corrupt_rate: f64, seed: u64) -> Self {
        Impairments {
            drop_rate: drop_rate.clamp(0.0, 1.0),
            corrupt_rate: corrupt_rate.clamp(0.0, 1.0),
            // A different stream from the sensor noise of the same seed.
            rng: StdRng::seed_from_u64(seed ^ 0x5EED_FA17),
            dropped: 0,
            corrupted: 0,
        }
    }

    /// Whether to drop the next frame.
    pub fn drop_frame(&mut self) -> bool {
        let d = self.drop_rate > 0.0 && self.rng.random_bool(self.drop_rate);
        self.dropped += u64::from(d);
        d
    }

    /// Maybe flip one bit of an encoded serial frame, never its delimiter and never into or out
    /// of a `0x00` (so one corruption costs exactly one frame).
    pub fn corrupt(&mut self, wire: &mut [u8]) {
        if self.corrupt_rate <= 0.0 || wire.len() < 2 || !self.rng.random_bool(self.corrupt_rate) {
            return;
        }
        let i = self.rng.random_range(0..wire.len() - 1);
        let bit = self.rng.random_range(0..8u32);
        for k in 0..8 {
            let flipped = wire[i] ^ (1u8 << ((bit + k) % 8));
            if flipped != 0 {
                wire[i] = flipped;
                self.corrupted += 1;
                return;
            }
        }
    }
}

/// A `FAULT BAD_FRAME` for each frame the module's decoder discarded since the last call, each
/// with the running count as its detail (docs/protocol.md: one per run that fails COBS, length,
/// CRC, version or payload-length checks; an over-long run is one however long it is; a
/// well-formed frame of a reserved type or for another id is ignored, not bad).
/// With `silent` ([`Break::BadFrame`]) the count goes on but no fault is sent.
fn bad_frame_faults(
    dec: &Decoder,
    reported: &mut u64,
    t: Duration,
    out: &mut Vec<Outgoing>,
    silent: bool,
) {
    let c = dec.counters();
    let discarded = c.cobs_errors + c.runts + c.crc_errors + c.bad_version + c.bad_length;
    if silent {
        *reported = discarded;
    }
    while *reported < discarded {
        *reported += 1;
        out.push((
            t,
            Message::Fault {
                code: crate::link::FaultCode::BadFrame,
                // The running count, wrapping at 65536 as the wire's u16 does.
                detail: *reported as u16,
            },
        ));
    }
}

/// Encode one outgoing message as the module's wire bytes, with faults. `None`: dropped.
fn module_wire(
    module: u8,
    m: &Message,
    faults: &mut Impairments,
    buf: &mut [u8; MAX_WIRE],
) -> Option<usize> {
    let n = encode(m, module, buf).ok()?;
    if faults.drop_frame() {
        return None;
    }
    faults.corrupt(&mut buf[..n]);
    Some(n)
}

/// An in-process serial link to one mock module: the host end is a [`Link`], bytes cross the
/// real codec both ways at the configured baud, and on a virtual clock everything is
/// deterministic and as fast as the CPU allows (the clock jumps to the next event).
pub struct ModuleLink<P: Plant = super::DcMotor> {
    module: MockModule<P>,
    clock: Clock,
    faults: Impairments,
    to_module: VecDeque<(Duration, Vec<u8>)>,
    to_host: VecDeque<(Duration, Vec<u8>)>,
    host_line_free: Duration,
    module_line_free: Duration,
    host_dec: Decoder,
    module_dec: Decoder,
    /// Decoded frames for the host with the time their last byte arrived.
    host_frames: VecDeque<(Duration, Frame)>,
    /// Arrival time of the frame `recv` returned last.
    last_arrival: Option<Duration>,
    scratch: Vec<Outgoing>,
    /// What the module sends later than now (a delayed `TIME_SYNC_REPLY`), in time order: it
    /// takes the line when due, not before, so frames due earlier are not held behind it.
    later: VecDeque<Outgoing>,
    /// Discarded frames already answered with `FAULT BAD_FRAME`.
    bad_frames: u64,
    /// Silence the module (it goes on running but sends nothing): a module that stops answering.
    pub mute: bool,
}

impl<P: Plant> std::fmt::Debug for ModuleLink<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModuleLink")
            .field("module", &self.module.id())
            .finish()
    }
}

impl<P: Plant> ModuleLink<P> {
    /// Wrap `module`; time comes from `clock` (use the module's).
    pub fn new(module: MockModule<P>, clock: Clock) -> Self {
        let c = module.config();
        let faults = Impairments::new(c.drop_rate, c.corrupt_rate, c.seed);
        let mut module_dec = Decoder::new();
        if c.breaks(Break::Crc) {
            module_dec.skip_crc_check();
        }
        ModuleLink {
            module,
            clock,
            faults,
            to_module: VecDeque::new(),
            to_host: VecDeque::new(),
            host_line_free: Duration::ZERO,
            module_line_free: Duration::ZERO,
            host_dec: Decoder::new(),
            module_dec,
            host_frames: VecDeque::new(),
            last_arrival: None,
            scratch: Vec::new(),
            later: VecDeque::new(),
            bad_frames: 0,
            mute: false,
        }
    }

    /// The module.
    pub fn module(&self) -> &MockModule<P> {
        &self.module
    }

    /// Faults applied so far.
    pub fn impairments(&self) -> &Impairments {
        &self.faults
    }

    /// Run everything up to `now`: deliver host bytes, run the module, queue what it sends.
    fn pump(&mut self, now: Duration) {
        while let Some((at, _)) = self.to_module.front() {
            if *at > now {
                break;
            }
            let at = *at;
            let Some((_, bytes)) = self.to_module.pop_front() else {
                break;
            };
            self.module.advance_to(at, &mut self.scratch);
            let mut rest = &bytes[..];
            while !rest.is_empty() {
                let (used, f) = self.module_dec.push(rest);
                rest = &rest[used..];
                bad_frame_faults(
                    &self.module_dec,
                    &mut self.bad_frames,
                    at,
                    &mut self.scratch,
                    self.module.config().breaks(Break::BadFrame),
                );
                if let Some(f) = f {
                    self.module.handle_at(at, &f, &mut self.scratch);
                }
            }
        }
        self.module.advance_to(now, &mut self.scratch);
        let id = self.module.id();
        let mut buf = [0u8; MAX_WIRE];
        for o in self.scratch.drain(..) {
            let i = self.later.partition_point(|l| l.0 <= o.0);
            self.later.insert(i, o);
        }
        while self.later.front().is_some_and(|o| o.0 <= now) {
            let Some((t, m)) = self.later.pop_front() else {
                break;
            };
            if self.mute {
                continue;
            }
            if let Some(n) = module_wire(id, &m, &mut self.faults, &mut buf) {
                let arrive = t.max(self.module_line_free) + self.module.config().wire_time(n);
                self.module_line_free = arrive;
                self.to_host.push_back((arrive, buf[..n].to_vec()));
            }
        }
    }
}

impl<P: Plant> Link for ModuleLink<P> {
    fn send(&mut self, module: u8, message: &Message) -> Result<()> {
        let mut buf = [0u8; MAX_WIRE];
        let n = encode(message, module, &mut buf)?;
        let now = self.clock.now();
        self.pump(now);
        let arrive = now.max(self.host_line_free) + self.module.config().wire_time(n);
        self.host_line_free = arrive;
        self.to_module.push_back((arrive, buf[..n].to_vec()));
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>> {
        let deadline = self.clock.now() + timeout;
        loop {
            if let Some((at, f)) = self.host_frames.pop_front() {
                self.last_arrival = Some(at);
                return Ok(Some(f));
            }
            let now = self.clock.now();
            self.pump(now);
            while let Some((at, _)) = self.to_host.front() {
                if *at > now {
                    break;
                }
                if let Some((at, bytes)) = self.to_host.pop_front() {
                    self.host_frames
                        .extend(self.host_dec.frames(&bytes).map(|f| (at, f)));
                }
            }
            if !self.host_frames.is_empty() {
                continue;
            }
            if now >= deadline {
                return Ok(None);
            }
            let next = [
                self.to_host.front().map(|x| x.0),
                self.to_module.front().map(|x| x.0),
                self.module.next_event(),
                self.later.front().map(|x| x.0),
            ]
            .into_iter()
            .flatten()
            .filter(|t| *t > now)
            .fold(deadline, Duration::min);
            self.clock.sleep_until(next);
        }
    }

    fn counters(&self) -> Counters {
        *self.host_dec.counters()
    }

    fn arrived_at(&self) -> Option<Duration> {
        self.last_arrival
    }
}

impl<P: Plant> crate::link::conformance::RawLink for ModuleLink<P> {
    fn write_raw(&mut self, bytes: &[u8]) -> Result<()> {
        let now = self.clock.now();
        self.pump(now);
        let arrive = now.max(self.host_line_free) + self.module.config().wire_time(bytes.len());
        self.host_line_free = arrive;
        self.to_module.push_back((arrive, bytes.to_vec()));
        Ok(())
    }
}

/// What [`serve_serial`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Frames written.
    pub frames_sent: u64,
    /// Frames the module's decoder accepted.
    pub frames_received: u64,
    /// Writes that failed (no peer on the PTY); those frames are lost.
    pub write_failures: u64,
    /// `STOP_ALL`s received for this module (its id or broadcast).
    pub stops_received: u64,
    /// `COMMAND`s received for this module (its id or broadcast): what can turn its motor.
    pub commands_received: u64,
    /// Random bytes sent as line noise ([`ModuleConfig::garbage_ms`](super::ModuleConfig)).
    pub garbage_bytes: u64,
    /// Of those, the bytes other than `0x00`: what a receiver has to skip (a `0x00` only ends
    /// a run).
    pub garbage_nonzero_bytes: u64,
    /// Frames the noise replaced (not sent).
    pub frames_garbled: u64,
    /// `SAMPLE`s among them.
    pub samples_garbled: u64,
    /// The seq of the first `SAMPLE` sent after the noise ended.
    pub first_seq_after_garbage: Option<u16>,
    /// `HEARTBEAT` frames of the flood ([`ModuleConfig::flood_ms`](super::ModuleConfig))
    /// written, each whole.
    pub flood_frames: u64,
}

/// A span of time after the sample stream first started, from a pair of knobs.
#[derive(Clone, Copy, Debug)]
struct Window {
    after: Duration,
    len: Duration,
}

impl Window {
    /// `None` for a zero length: the knob is off.
    fn new(after_ms: u64, len_ms: u64) -> Option<Window> {
        (len_ms > 0).then(|| Window {
            after: Duration::from_millis(after_ms),
            len: Duration::from_millis(len_ms),
        })
    }

    /// When it starts, if the stream has started (at `t0`).
    fn start(&self, t0: Option<Duration>) -> Option<Duration> {
        t0.map(|t0| t0 + self.after)
    }

    fn contains(&self, t0: Option<Duration>, now: Duration) -> bool {
        self.start(t0)
            .is_some_and(|s| now >= s && now < s + self.len)
    }
}

/// Line noise in place of the module's frames, at the wire's speed.
struct Noise {
    window: Window,
    rng: StdRng,
    /// Bytes handed to the port since the noise started (what the wire has carried).
    written: u64,
    /// The last byte written, so the noise can end on one other than `0x00`.
    last: u8,
    started: bool,
    ended: bool,
}

/// Frames written as fast as the port takes them: a buffer of whole frames and how far into
/// it the writes have got, so a flood never ends inside a frame.
struct Flood {
    window: Window,
    buf: Vec<u8>,
    frame_len: usize,
    at: usize,
    /// Bytes written in all.
    bytes: u64,
}

impl Flood {
    fn new(window: Window, module: u8) -> Result<Flood> {
        let mut one = [0u8; MAX_WIRE];
        let n = encode(
            &Message::Heartbeat {
                state: crate::link::ModuleState::Idle,
            },
            module,
            &mut one,
        )?;
        // 4 KiB or so per write: one PTY buffer's worth.
        let buf = one[..n].repeat(4096 / n);
        Ok(Flood {
            window,
            buf,
            frame_len: n,
            at: 0,
            bytes: 0,
        })
    }

    /// Write what the port takes now (waiting at most its timeout for room).
    fn write(&mut self, port: &mut dyn SerialPort) {
        // A full port (timed out) or none: nothing written, the next pass tries again.
        if let Ok(n) = port.write(&self.buf[self.at..]) {
            self.at = (self.at + n) % self.buf.len();
            self.bytes += n as u64;
        }
    }

    /// Frames written whole.
    fn frames(&self) -> u64 {
        self.bytes / self.frame_len as u64
    }

    /// Whether a frame is half written.
    fn mid_frame(&self) -> bool {
        !self.at.is_multiple_of(self.frame_len)
    }
}

/// Serve `module` on an open port (a UART or a PTY master) in real time on `clock` until `stop`
/// is set, paced to `config.baud` both ways (a PTY ignores the baud rate): a received frame is
/// handled, and a sent one handed over, when its last byte would have crossed the wire. On stop
/// it still reads what the peer had written (for up to 100 ms), then waits up to 1 s for the
/// peer to drain what was written, since closing early would cost the peer its unread bytes.
/// The wire faults of the configuration (`garbage_ms`, `flood_ms`) are played here.
pub fn serve_serial<P: Plant>(
    module: &mut MockModule<P>,
    port: &mut dyn SerialPort,
    clock: &Clock,
    stop: &AtomicBool,
) -> Result<ServeStats> {
    let c = module.config().clone();
    let mut faults = Impairments::new(c.drop_rate, c.corrupt_rate, c.seed);
    let mut dec = Decoder::new();
    if c.breaks(Break::Crc) {
        dec.skip_crc_check();
    }
    let mut rx = [0u8; 256];
    let mut out = Vec::new();
    let mut stats = ServeStats::default();
    let mut line_free = clock.now();
    let mut rx_free = clock.now();
    let mut buf = [0u8; MAX_WIRE];
    // What the module sends later than now (a delayed `TIME_SYNC_REPLY`), in time order.
    let mut later: VecDeque<Outgoing> = VecDeque::new();
    // When the sample stream first started: the wire faults' windows count from it.
    let mut stream_t0: Option<Duration> = None;
    let mut noise = Window::new(c.garbage_after_ms, c.garbage_ms).map(|window| Noise {
        window,
        rng: StdRng::seed_from_u64(c.seed ^ 0x6A2B_A6E5),
        written: 0,
        last: 0,
        started: false,
        ended: false,
    });
    let mut flood = match Window::new(c.flood_after_ms, c.flood_ms) {
        Some(w) => Some(Flood::new(w, c.id)?),
        None => None,
    };
    let mut garbage = Vec::new();
    let mut bad_frames = 0u64;
    // Once stopped, what the peer already wrote is still read (a host's last STOP_ALL, sent
    // just before the stop): the loop goes on without waiting until a read finds nothing.
    let mut stopping: Option<Duration> = None;
    loop {
        let now = clock.now();
        if stopping.is_none() && stop.load(Ordering::Relaxed) {
            stopping = Some(now + Duration::from_millis(100));
        }
        let flooding = flood
            .as_ref()
            .is_some_and(|f| f.window.contains(stream_t0, now) || f.mid_frame());
        let wait = [module.next_event(), later.front().map(|o| o.0)]
            .into_iter()
            .flatten()
            .map(|e| e.saturating_sub(now))
            .fold(Duration::from_millis(2), Duration::min);
        // A flood writes between reads without waiting for them.
        let _ = port.set_timeout(if flooding || stopping.is_some() {
            Duration::ZERO
        } else {
            wait
        });
        let read = port.read(&mut rx);
        if stopping.is_some_and(|end| now >= end || !matches!(read, Ok(n) if n > 0)) {
            break;
        }
        match read {
            Ok(n) => {
                // A PTY delivers at once; a UART only when the last bit is in.
                rx_free = rx_free.max(clock.now()) + c.wire_time(n);
                pace_until(clock, rx_free);
                let t = clock.now();
                let mut rest = &rx[..n];
                while !rest.is_empty() {
                    let (used, f) = dec.push(rest);
                    rest = &rest[used..];
                    // The frames discarded on the way, in their order with the good one.
                    bad_frame_faults(
                        &dec,
                        &mut bad_frames,
                        t,
                        &mut out,
                        c.breaks(Break::BadFrame),
                    );
                    let Some(f) = f else { continue };
                    stats.frames_received += 1;
                    if f.module == c.id || f.module == crate::link::BROADCAST {
                        match f.message {
                            Message::StopAll => stats.stops_received += 1,
                            Message::Command(_) => stats.commands_received += 1,
                            _ => {}
                        }
                    }
                    module.handle_at(t, &f, &mut out);
                }
            }
            Err(e) if e.kind() == ErrorKind::TimedOut => {}
            // No peer on the PTY yet (or it closed): wait for one.
            Err(_) => clock.sleep(wait.max(Duration::from_millis(1))),
        }
        let now = clock.now();
        module.advance_to(now, &mut out);
        if stream_t0.is_none() && module.is_streaming() {
            stream_t0 = Some(now);
        }
        for o in out.drain(..) {
            let i = later.partition_point(|l| l.0 <= o.0);
            later.insert(i, o);
        }
        let mut noisy = false;
        if let Some(n) = noise.as_mut() {
            noisy = n.window.contains(stream_t0, now);
            if noisy {
                // As many bytes as the wire carries in the time since the noise began.
                let since = now.saturating_sub(n.window.start(stream_t0).unwrap_or(now));
                let due = (since.as_secs_f64() * f64::from(c.baud.max(1)) / 10.0) as u64;
                let count = due.saturating_sub(n.written).min(4096) as usize;
                garbage.clear();
                garbage.extend((0..count).map(|_| n.rng.random::<u8>()));
                n.started = true;
                n.write(port, &garbage, &mut stats);
            } else if n.started && !n.ended {
                n.ended = true;
                // End on a byte other than 0x00, so the first frame after the noise runs
                // into it: the hard case, where a receiver must find the frame inside a run.
                if n.last == 0 {
                    n.write(port, &[0x5A], &mut stats);
                }
            }
        }
        let mut write_timeout_raised = false;
        while later.front().is_some_and(|o| o.0 <= now) {
            let Some((_, m)) = later.pop_front() else {
                break;
            };
            if noisy {
                stats.frames_garbled += 1;
                stats.samples_garbled += u64::from(matches!(m, Message::Sample(_)));
                continue;
            }
            let Some(n) = module_wire(c.id, &m, &mut faults, &mut buf) else {
                continue;
            };
            // Hand the frame over when a UART would have finished sending it.
            line_free = clock.now().max(line_free) + c.wire_time(n);
            pace_until(clock, line_free);
            if flooding && !write_timeout_raised {
                // The flood keeps the port's buffer full: wait for room rather than tear a frame.
                let _ = port.set_timeout(Duration::from_millis(100));
                write_timeout_raised = true;
            }
            match port.write_all(&buf[..n]) {
                Ok(()) => {
                    stats.frames_sent += 1;
                    if let Message::Sample(s) = m {
                        if noise.as_ref().is_some_and(|n| n.ended)
                            && stats.first_seq_after_garbage.is_none()
                        {
                            stats.first_seq_after_garbage = Some(s.seq);
                        }
                    }
                }
                Err(_) => stats.write_failures += 1,
            }
        }
        if let (Some(f), true) = (flood.as_mut(), flooding) {
            let _ = port.set_timeout(Duration::from_millis(1));
            f.write(port);
            stats.flood_frames = f.frames();
        }
    }
    let give_up = clock.now() + Duration::from_secs(1);
    while port.bytes_to_write().unwrap_or(0) > 0 && clock.now() < give_up {
        clock.sleep(Duration::from_millis(1));
    }
    Ok(stats)
}

impl Noise {
    fn write(&mut self, port: &mut dyn SerialPort, bytes: &[u8], stats: &mut ServeStats) {
        if bytes.is_empty() {
            return;
        }
        // Counted as sent whether or not the peer takes them: noise has no frames to lose.
        self.written += bytes.len() as u64;
        if port.write_all(bytes).is_ok() {
            stats.garbage_bytes += bytes.len() as u64;
            stats.garbage_nonzero_bytes += bytes.iter().filter(|&&b| b != 0).count() as u64;
            self.last = bytes[bytes.len() - 1];
        }
    }
}

/// A mock module on a CAN bus. [`CanNode::pump`] runs it up to now once (for a test that steps
/// a virtual clock); [`CanNode::serve`] loops in real time until stopped.
pub struct CanNode<P: Plant, T: CanTransport> {
    /// The module.
    pub module: MockModule<P>,
    transport: T,
    encoder: CanEncoder,
    decoder: CanDecoder,
    faults: Impairments,
    out: Vec<Outgoing>,
    /// Off the bus (a transceiver that dropped out, a loose connector): the module runs on but
    /// hears nothing and sends nothing; what it would have sent is counted.
    pub mute: bool,
    /// Frames not sent while muted.
    pub muted_frames: u64,
}

impl<P: Plant, T: CanTransport> std::fmt::Debug for CanNode<P, T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CanNode")
            .field("module", &self.module.id())
            .finish()
    }
}

impl<P: Plant, T: CanTransport> CanNode<P, T> {
    /// Put `module` on `transport`. `drop_rate` drops single frames (segments), so
    /// reassembly losses are exercised; `corrupt_rate` does not apply on CAN.
    pub fn new(module: MockModule<P>, transport: T) -> Self {
        let c = module.config();
        let faults = Impairments::new(c.drop_rate, 0.0, c.seed);
        CanNode {
            module,
            transport,
            encoder: CanEncoder::default(),
            decoder: CanDecoder::new(),
            faults,
            out: Vec::new(),
            mute: false,
            muted_frames: 0,
        }
    }

    /// Take every frame waiting (up to `wait`), run the module to `now`, send what it says.
    pub fn pump(&mut self, now: Duration, wait: Duration) -> Result<()> {
        let mut wait = wait;
        while let Some(f) = self.transport.recv_frame(wait)? {
            wait = Duration::ZERO;
            if self.mute {
                continue;
            }
            if let Some(frame) = self.decoder.push(&f) {
                self.module.handle_at(now, &frame, &mut self.out);
            }
        }
        self.module.advance_to(now, &mut self.out);
        let id = self.module.id();
        for (_, m) in std::mem::take(&mut self.out) {
            for f in self.encoder.encode(&m, id)?.iter() {
                if self.mute {
                    self.muted_frames += 1;
                } else if !self.faults.drop_frame() {
                    self.transport.send_frame(f)?;
                }
            }
        }
        Ok(())
    }

    /// Serve in real time on `clock` until `stop`.
    pub fn serve(&mut self, clock: &Clock, stop: &AtomicBool) -> Result<()> {
        while !stop.load(Ordering::Relaxed) {
            let now = clock.now();
            let wait = self
                .module
                .next_event()
                .map_or(Duration::from_millis(2), |e| e.saturating_sub(now))
                .min(Duration::from_millis(2));
            self.pump(clock.now(), wait)?;
        }
        Ok(())
    }

    /// The module's decoder counters (what the host sent).
    pub fn counters(&self) -> &Counters {
        self.decoder.counters()
    }
}

/// Sleep to `t` unless it is closer than the kernel's timer slack (50 µs), which a sleep would
/// overshoot anyway; so pacing at a high baud costs nothing.
fn pace_until(clock: &Clock, t: Duration) {
    if t > clock.now() + Duration::from_micros(50) {
        clock.sleep_until(t);
    }
}

/// A fresh pseudo-terminal for [`serve_serial`]: serve on `master`, keep `slave` open (so the
/// master never sees a hang-up while no host is attached), give `path` to the host.
#[cfg(unix)]
#[derive(Debug)]
pub struct Pty {
    /// The end the mock serves on.
    pub master: serialport::TTYPort,
    /// The end a host opens by `path`; held open by the mock.
    pub slave: serialport::TTYPort,
    /// The slave's path, e.g. `/dev/pts/3`.
    pub path: String,
}

#[cfg(unix)]
impl Pty {
    /// Open a new pair.
    pub fn open() -> Result<Pty> {
        let (master, slave) =
            serialport::TTYPort::pair().map_err(|source| crate::link::Error::Open {
                path: "/dev/ptmx".to_owned(),
                baud: 0,
                attempts: 1,
                source,
            })?;
        let path = slave.name().unwrap_or_default();
        Ok(Pty {
            master,
            slave,
            path,
        })
    }
}
