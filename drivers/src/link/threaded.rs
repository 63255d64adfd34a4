//! [`ThreadedSerialLink`]: a serial link whose reading and reconnecting run on a thread of
//! their own, so the thread that sends (rig's tick) never waits on a port.
//!
//! The reader thread blocks in `read`, decodes what arrives and queues each frame with the host
//! time its bytes were read: a frame's stamp is its arrival on the wire, not the moment a later
//! tick looked at the queue (a `TIME_SYNC_REPLY` thus measures the wire's round trip). When the
//! port vanishes the reader marks the link down, and reopens the port by its path in the
//! background, with backoff, for as long as the link lives; meanwhile [`Link::send`] fails at
//! once with [`Error::Reconnecting`] and [`Link::recv`] finds nothing. After a reopen the next
//! frame sent leads with a `0x00`, so the module resynchronises at once.

use std::io::{ErrorKind, Read, Write};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use rig_clock::Clock;
use serialport::SerialPort;
use tracing::{info, warn};

use super::codec::{encode, Decoder, Frame, MAX_WIRE};
use super::counters::Counters;
use super::error::{Error, Result};
use super::message::Message;
use super::serial::{open_port, Reconnect};
use super::Link;

/// Frames the reader queues before it drops new ones (and counts them): a second of a
/// 4-channel module at 1 kHz, far more than a tick leaves behind.
pub const QUEUE_FRAMES: usize = 4096;

/// How a [`ThreadedSerialLink`] reopens a vanished port: every attempt is in the background,
/// so it keeps trying; the backoff only bounds how soon a replugged port is found.
pub const BACKGROUND_RECONNECT: Reconnect = Reconnect {
    attempts: u32::MAX,
    first_backoff: Duration::from_millis(20),
    max_backoff: Duration::from_millis(200),
};

/// What the sending side and the reader share.
struct Shared {
    /// The port the sender writes to (a duplicate of the reader's), `None` while it is gone.
    writer: Mutex<Writer>,
    /// The reader has the port open.
    connected: AtomicBool,
    /// A write failed for a reason other than a timeout: the reader should reopen the port.
    write_failed: AtomicBool,
    /// The link was dropped: the reader ends.
    stop: AtomicBool,
    /// The reader's decoder counters, copied after every read.
    counters: Mutex<Counters>,
    /// Frames dropped because the queue was full (a flood the ticks cannot drain).
    queue_full: AtomicU64,
    /// Host time the port was last found gone, µs (valid while not connected).
    down_since_us: AtomicU64,
}

struct Writer {
    port: Option<Box<dyn SerialPort>>,
    lead_delimiter: bool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere while holding the lock leaves plain data behind; go on with it.
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A [`Link`] over a serial port, read by a thread of its own (see the module docs). Wants a
/// monotonic [`Clock`]: port timeouts are real time.
pub struct ThreadedSerialLink {
    path: String,
    shared: Arc<Shared>,
    frames: Receiver<(Duration, Frame)>,
    last_arrival: Option<Duration>,
    reader: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for ThreadedSerialLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ThreadedSerialLink")
            .field("path", &self.path)
            .field("connected", &self.connected())
            .finish()
    }
}

impl ThreadedSerialLink {
    /// Open `path` at `baud` (a port not there yet is retried by `open_retry`, on this thread),
    /// then hand it to the reader thread, which reopens it by `path` whenever it vanishes, with
    /// the backoff of [`BACKGROUND_RECONNECT`].
    pub fn open(path: &str, baud: u32, open_retry: Reconnect, clock: Clock) -> Result<Self> {
        let port = super::serial::open_retrying(path, baud, open_retry, &clock)?;
        let writer = port.try_clone().map_err(|source| Error::Open {
            path: path.to_owned(),
            baud,
            attempts: 1,
            source,
        })?;
        let shared = Arc::new(Shared {
            writer: Mutex::new(Writer {
                port: Some(writer),
                lead_delimiter: false,
            }),
            connected: AtomicBool::new(true),
            write_failed: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            counters: Mutex::new(Counters::default()),
            queue_full: AtomicU64::new(0),
            down_since_us: AtomicU64::new(0),
        });
        let (tx, frames) = mpsc::sync_channel(QUEUE_FRAMES);
        let reader = Reader {
            path: path.to_owned(),
            baud,
            clock,
            shared: Arc::clone(&shared),
            tx,
            decoder: Decoder::new(),
        };
        let reader = std::thread::Builder::new()
            .name(format!("serial {path}"))
            .spawn(move || reader.run(port))
            .map_err(|e| Error::Io {
                port: path.to_owned(),
                source: e,
            })?;
        Ok(ThreadedSerialLink {
            path: path.to_owned(),
            shared,
            frames,
            last_arrival: None,
            reader: Some(reader),
        })
    }

    /// The port path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Frames dropped because the queue was full.
    pub fn queue_full(&self) -> u64 {
        self.shared.queue_full.load(Ordering::Relaxed)
    }

    /// Write raw bytes (for tests and tools that inject garbage).
    pub fn write_raw(&mut self, bytes: &[u8]) -> Result<()> {
        let mut w = lock(&self.shared.writer);
        let lead = w.lead_delimiter;
        let Some(port) = w.port.as_mut() else {
            return Err(self.reconnecting());
        };
        let written = if lead {
            port.write_all(&[0]).and_then(|()| port.write_all(bytes))
        } else {
            port.write_all(bytes)
        };
        match written {
            Ok(()) => {
                w.lead_delimiter = false;
                Ok(())
            }
            Err(source) => {
                if source.kind() != ErrorKind::TimedOut {
                    // Gone, most likely: the reader finds out on its next read, or by this.
                    w.port = None;
                    self.shared.write_failed.store(true, Ordering::Release);
                }
                Err(Error::Io {
                    port: self.path.clone(),
                    source,
                })
            }
        }
    }

    fn reconnecting(&self) -> Error {
        Error::Reconnecting {
            path: self.path.clone(),
        }
    }
}

impl Drop for ThreadedSerialLink {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(reader) = self.reader.take() {
            // The reader wakes within its read timeout or backoff step.
            let _ = reader.join();
        }
    }
}

impl Link for ThreadedSerialLink {
    fn send(&mut self, module: u8, message: &Message) -> Result<()> {
        let mut buf = [0u8; MAX_WIRE];
        let n = encode(message, module, &mut buf)?;
        self.write_raw(&buf[..n])
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>> {
        let got = if timeout.is_zero() {
            self.frames.try_recv().ok()
        } else {
            match self.frames.recv_timeout(timeout) {
                Ok(f) => Some(f),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => return Err(Error::Closed),
            }
        };
        Ok(got.map(|(at, f)| {
            self.last_arrival = Some(at);
            f
        }))
    }

    fn counters(&self) -> Counters {
        *lock(&self.shared.counters)
    }

    fn arrived_at(&self) -> Option<Duration> {
        self.last_arrival
    }

    fn connected(&self) -> bool {
        self.shared.connected.load(Ordering::Acquire)
    }

    fn down_since(&self) -> Option<Duration> {
        (!self.connected())
            .then(|| Duration::from_micros(self.shared.down_since_us.load(Ordering::Acquire)))
    }
}

/// The reader thread's state.
struct Reader {
    path: String,
    baud: u32,
    clock: Clock,
    shared: Arc<Shared>,
    tx: SyncSender<(Duration, Frame)>,
    decoder: Decoder,
}

/// Longest sleep of the reconnect loop between looks at `stop`.
const STOP_POLL: Duration = Duration::from_millis(20);

impl Reader {
    fn run(mut self, mut port: Box<dyn SerialPort>) {
        let mut rx = [0u8; 512];
        while !self.shared.stop.load(Ordering::Acquire) {
            if self.shared.write_failed.swap(false, Ordering::AcqRel) {
                match self.vanished("a write failed".to_owned()) {
                    Some(p) => port = p,
                    None => return,
                }
                continue;
            }
            match port.read(&mut rx) {
                Ok(0) => {}
                Ok(n) => {
                    let at = self.clock.now();
                    self.push(&rx[..n], at);
                    continue;
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                    ) =>
                {
                    continue
                }
                Err(e) => {
                    match self.vanished(e.to_string()) {
                        Some(p) => port = p,
                        None => return,
                    }
                    continue;
                }
            }
            // A read of 0 bytes: end of file, the device is gone.
            match self.vanished("end of file".to_owned()) {
                Some(p) => port = p,
                None => return,
            }
        }
    }

    fn push(&mut self, mut bytes: &[u8], at: Duration) {
        while !bytes.is_empty() {
            let (used, frame) = self.decoder.push(bytes);
            bytes = &bytes[used..];
            if let Some(f) = frame {
                // The host end takes only what modules send: a flood of host → module types
                // (a stray HEARTBEAT stream, an echo) is counted here, not queued ahead of the
                // module's samples.
                if !f.message.is_module_to_host() {
                    self.decoder.counters_mut().wrong_direction += 1;
                    continue;
                }
                match self.tx.try_send((at, f)) {
                    Ok(()) => {}
                    Err(TrySendError::Full(_)) => {
                        self.shared.queue_full.fetch_add(1, Ordering::Relaxed);
                        self.decoder.counters_mut().queue_full += 1;
                    }
                    // The link is being dropped.
                    Err(TrySendError::Disconnected(_)) => return,
                }
            }
        }
        *lock(&self.shared.counters) = *self.decoder.counters();
    }

    /// The port is gone: mark the link down and reopen it by its path until it is back (the new
    /// port) or the link is dropped (`None`).
    fn vanished(&mut self, cause: String) -> Option<Box<dyn SerialPort>> {
        let since = self.clock.now();
        self.shared
            .down_since_us
            .store(since.as_micros() as u64, Ordering::Release);
        self.shared.connected.store(false, Ordering::Release);
        lock(&self.shared.writer).port = None;
        self.decoder.reset_run();
        warn!(path = %self.path, %cause, "serial port vanished; reopening it in the background");
        let mut backoff = BACKGROUND_RECONNECT.first_backoff;
        let mut attempts = 0u64;
        loop {
            let until = self.clock.now() + backoff;
            while self.clock.now() < until {
                if self.shared.stop.load(Ordering::Acquire) {
                    return None;
                }
                self.clock
                    .sleep(until.saturating_sub(self.clock.now()).min(STOP_POLL));
            }
            attempts += 1;
            let opened =
                open_port(&self.path, self.baud).and_then(|p| p.try_clone().map(|w| (p, w)));
            if let Ok((port, writer)) = opened {
                self.decoder.counters_mut().reconnects += 1;
                *lock(&self.shared.counters) = *self.decoder.counters();
                *lock(&self.shared.writer) = Writer {
                    port: Some(writer),
                    lead_delimiter: true,
                };
                self.shared.write_failed.store(false, Ordering::Release);
                self.shared.connected.store(true, Ordering::Release);
                let gone_ms = (self.clock.now().saturating_sub(since)).as_millis();
                info!(path = %self.path, attempts, gone_ms, "serial port reopened");
                return Some(port);
            }
            backoff = (backoff * 2).min(BACKGROUND_RECONNECT.max_backoff);
        }
    }
}
