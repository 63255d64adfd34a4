//! rig's drive-module protocol (docs/protocol.md): messages, framing, serial and CAN transports.
//!
//! - [`message`]: the [`Message`] enum with typed payloads, and payload bytes;
//! - [`codec`]: serial framing, sans-IO: [`encode`] and the streaming [`Decoder`] (COBS, CRC-16,
//!   resynchronisation) with its [`Counters`];
//! - [`can`]: the same messages on classic CAN frames, [`CanEncoder`] / [`CanDecoder`];
//! - [`Link`]: the blocking, timeout-bounded transport trait, implemented by [`SerialLink`]
//!   (`serialport`, reconnects a vanished port) and [`CanLink`] over a [`CanTransport`]: the
//!   in-process [`CanBus`] for tests, or SocketCAN on Linux ([`SocketCan`]); and
//!   [`ThreadedSerialLink`], the serial link rig's tick uses: a reader thread stamps each frame
//!   on arrival and reopens a vanished port in the background, so sending never waits;
//! - [`conformance`]: the suite `rig check-module` runs, every rule of the spec checked against
//!   a live module.
//!
//! Transports are thin: all protocol logic is in the codecs, which the mocks use too.

pub mod can;
pub mod can_bus;
pub mod codec;
pub mod conformance;
pub mod counters;
pub mod error;
pub mod fields;
pub mod message;
pub mod serial;
pub mod threaded;

use std::time::Duration;

pub use can::{can_id, CanDecoder, CanEncoder, CanFrame, CanFrames};
#[cfg(target_os = "linux")]
pub use can_bus::SocketCan;
pub use can_bus::{CanBus, CanEndpoint, CanLink, CanTransport};
pub use codec::{encode, Decoder, Frame, CRC16, MAX_FRAME, MAX_RUN, MAX_WIRE};
pub use counters::{Counters, SeqEvent, SeqTracker};
pub use error::{Error, Result};
pub use message::{
    ChannelInfo, Command, FaultCode, Identity, Message, Mode, ModuleState, Sample, SensorKind,
    BROADCAST, MAX_CHANNELS, PROTOCOL_VERSION,
};
pub use serial::{Reconnect, SerialLink};
pub use threaded::{ThreadedSerialLink, BACKGROUND_RECONNECT, QUEUE_FRAMES};

/// How long a drive module waits without a `COMMAND` or `HEARTBEAT` before it stops its motor
/// (the protocol's watchdog, docs/protocol.md): a host must command every module more often.
pub const WATCHDOG: Duration = Duration::from_millis(100);

/// A blocking link to drive modules: send a message to a module, receive the next message
/// from any module within a timeout.
pub trait Link {
    /// Send `message` to `module` (or [`BROADCAST`]).
    fn send(&mut self, module: u8, message: &Message) -> Result<()>;
    /// The next message, or `Ok(None)` when none arrived within `timeout`. Never blocks longer
    /// than `timeout` plus, after a failure, the bounded reconnect attempts.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>>;
    /// Health counters so far.
    fn counters(&self) -> Counters;
    /// The host time the frame `recv` last returned arrived, where the link knows it better
    /// than the caller's clock after `recv` (a link that queues frames with their arrival
    /// times); `None`: take the time `recv` returned. A `TIME_SYNC_REPLY` is stamped with it, so
    /// a reply read a tick after it arrived does not read as a round trip a tick long.
    fn arrived_at(&self) -> Option<Duration> {
        None
    }
    /// Whether the link can carry frames now: `false` while a vanished port is reopened in the
    /// background ([`ThreadedSerialLink`]). Links that reconnect inside their calls (or never
    /// lose their peer) are always up.
    fn connected(&self) -> bool {
        true
    }
    /// While not [`connected`](Link::connected): the host time the peer was found gone.
    fn down_since(&self) -> Option<Duration> {
        None
    }
}

impl<L: Link + ?Sized> Link for Box<L> {
    fn send(&mut self, module: u8, message: &Message) -> Result<()> {
        (**self).send(module, message)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>> {
        (**self).recv(timeout)
    }
    fn counters(&self) -> Counters {
        (**self).counters()
    }
    fn arrived_at(&self) -> Option<Duration> {
        (**self).arrived_at()
    }
    fn connected(&self) -> bool {
        (**self).connected()
    }
    fn down_since(&self) -> Option<Duration> {
        (**self).down_since()
    }
}

/// Send `message` to `module` and wait up to `timeout` for the reply: `take` sees every frame
/// that arrives meanwhile (it may keep the ones it does not want) and returns `Some` for the
/// reply. A silent module gives [`Error::Timeout`], never a hang.
pub fn request<L: Link + ?Sized, T>(
    link: &mut L,
    clock: &rig_clock::Clock,
    module: u8,
    message: &Message,
    timeout: Duration,
    waiting_for: &'static str,
    mut take: impl FnMut(Frame) -> Option<T>,
) -> Result<T> {
    link.send(module, message)?;
    let start = clock.now();
    let deadline = start + timeout;
    loop {
        let now = clock.now();
        if now >= deadline {
            return Err(Error::timeout(module, waiting_for, now - start));
        }
        if let Some(f) = link.recv(deadline - now)? {
            if let Some(t) = take(f) {
                return Ok(t);
            }
        }
    }
}

/// Ask `module` for its `IDENTITY`; other frames that arrive meanwhile are dropped. Asked at
/// [`BROADCAST`], the first module to answer (with its own id) is the reply.
pub fn identify<L: Link + ?Sized>(
    link: &mut L,
    clock: &rig_clock::Clock,
    module: u8,
    timeout: Duration,
) -> Result<Identity> {
    request(
        link,
        clock,
        module,
        &Message::Identify,
        timeout,
        "IDENTITY",
        |f| match f.message {
            Message::Identity(id) if f.module == module || module == BROADCAST => Some(id),
            _ => None,
        },
    )
}
