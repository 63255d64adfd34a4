//! The serial link over real pseudo-terminals: round trips with the mock module, garbage and
//! torn frames, a silent module, a module that streams and then goes silent, a port that
//! vanishes.
//!
//! A test whose link reopens a vanished port never points it at `/dev/pts/N` itself: Linux
//! gives the lowest free pts index to the next PTY opened, so once this test's PTY is gone a
//! test running in parallel in this binary may own `/dev/pts/N`, and a reconnect by that path
//! would take its PTY. Such a link opens a [`StablePath`], a symlink in a directory of the
//! test's own (as `/dev/serial/by-id/...` is for a USB adapter), which is removed *before* the
//! PTY is dropped and only ever points at a PTY the test still holds.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread;
use std::time::Duration;

use rig_clock::Clock;
use rig_drivers::link::{
    encode, identify, request, Command, Error, Frame, Link, Message, Mode, ModuleState, Reconnect,
    SerialLink, ThreadedSerialLink, MAX_WIRE,
};
use rig_drivers::mock::module::serve::serve_serial;
use rig_drivers::mock::module::{MockModule, ModuleConfig};
use serialport::{SerialPort, TTYPort};

fn wire(m: &Message, module: u8) -> Vec<u8> {
    let mut out = [0u8; MAX_WIRE];
    let n = encode(m, module, &mut out).expect("encodes");
    out[..n].to_vec()
}

fn quick_reconnect() -> Reconnect {
    Reconnect {
        attempts: 3,
        first_backoff: Duration::from_millis(10),
        max_backoff: Duration::from_millis(20),
    }
}

/// A PTY pair; the slave stays open in the returned handle so the master never sees a hang-up.
fn pty() -> (TTYPort, TTYPort, String) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().expect("slave has a path");
    (master, slave, path)
}

/// A stable name for a PTY slave: the symlink `port` in a directory only this test uses (see
/// the module docs). Removed with its directory on drop.
struct StablePath {
    dir: PathBuf,
    link: PathBuf,
}

impl StablePath {
    /// A fresh directory for `test` (the process id keeps concurrent runs apart); no link yet.
    fn new(test: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("rig-link-pty-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("test directory");
        let link = dir.join("port");
        StablePath { dir, link }
    }

    /// Point the name at `pts`, a slave this test holds open.
    fn plug(&self, pts: &str) {
        let _ = std::fs::remove_file(&self.link);
        std::os::unix::fs::symlink(pts, &self.link).expect("symlink");
    }

    /// Remove the name, as an unplugged adapter's device node goes away.
    fn unplug(&self) {
        std::fs::remove_file(&self.link).expect("remove the symlink");
    }

    fn path(&self) -> &str {
        self.link.to_str().expect("utf-8 temp dir")
    }
}

impl Drop for StablePath {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[test]
fn round_trips_with_the_mock_module_over_a_pty() {
    let (mut master, _slave, path) = pty();
    let clock = Clock::monotonic();
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let (clock, stop) = (clock.clone(), Arc::clone(&stop));
        thread::spawn(move || {
            let config = ModuleConfig {
                id: 2,
                ..ModuleConfig::default()
            };
            let mut module = MockModule::new(config, clock.clone()).expect("module");
            serve_serial(&mut module, &mut master, &clock, &stop)
        })
    };
    let mut link = SerialLink::open_with(&path, 115_200, quick_reconnect(), clock.clone())
        .expect("open the PTY slave by path");
    let id = identify(&mut link, &clock, 2, Duration::from_secs(2)).expect("IDENTITY");
    assert_eq!(
        (id.firmware_major, id.sample_period_us, id.channels),
        (1, 5000, 1)
    );
    // Time sync: the token comes back.
    let reply = request(
        &mut link,
        &clock,
        2,
        &Message::TimeSync { token: 0xC0FFEE },
        Duration::from_secs(2),
        "TIME_SYNC_REPLY",
        |f| match f.message {
            Message::TimeSyncReply { token, .. } => Some(token),
            _ => None,
        },
    )
    .expect("reply");
    assert_eq!(reply, 0xC0FFEE);
    // Stream: a command every 5 ms for 60 ticks; every sample arrives, in order.
    let mut seqs = Vec::new();
    for tick in 0..60u32 {
        let c = Command {
            tick,
            mode: Mode::Duty,
            value: 3000,
        };
        link.send(2, &Message::Command(c)).expect("send");
        let deadline = clock.now() + Duration::from_millis(5);
        while let Some(f) = link
            .recv(deadline.saturating_sub(clock.now()))
            .expect("recv")
        {
            if let Message::Sample(s) = f.message {
                assert_eq!(f.module, 2);
                seqs.push(s.seq);
            }
        }
    }
    link.send(2, &Message::StopAll).expect("stop");
    stop.store(true, Ordering::Relaxed);
    let stats = server.join().expect("server thread").expect("serve");
    assert!(seqs.len() >= 30, "only {} samples in 300 ms", seqs.len());
    for w in seqs.windows(2) {
        assert_eq!(w[1], w[0].wrapping_add(1));
    }
    let c = link.counters();
    assert_eq!((c.dropped(), c.samples_lost, c.resyncs), (0, 0, 0));
    assert!(stats.frames_received >= 62); // IDENTIFY, TIME_SYNC, 60 commands
}

#[test]
fn what_the_host_wrote_before_the_stop_is_still_read() {
    // A host's last STOP_ALL, then the module stopped (SIGTERM, `--seconds`) before its loop
    // came round: the frames already written are taken in and counted, not left unread.
    let (mut master, mut slave, _path) = pty();
    let mut bytes = wire(&Message::StopAll, 0x7F);
    bytes.extend(wire(&Message::StopAll, 2));
    bytes.extend(wire(&Message::StopAll, 3)); // another module's: received, not counted
    slave.write_all(&bytes).expect("write");
    let clock = Clock::monotonic();
    let stop = AtomicBool::new(true);
    let config = ModuleConfig {
        id: 2,
        ..ModuleConfig::default()
    };
    let mut module = MockModule::new(config, clock.clone()).expect("module");
    let stats = serve_serial(&mut module, &mut master, &clock, &stop).expect("serve");
    assert_eq!((stats.frames_received, stats.stops_received), (3, 2));
}

#[test]
fn garbage_between_frames_is_skipped_and_counted_and_nothing_after_it_is_lost() {
    let (mut master, _slave, path) = pty();
    let clock = Clock::monotonic();
    let mut link = SerialLink::open_with(&path, 115_200, quick_reconnect(), clock).expect("open");
    let msgs: Vec<Message> = (0..50)
        .map(|i| Message::TimeSyncReply {
            token: i,
            module_time_us: 1000 * i,
        })
        .collect();
    let garbage: [&[u8]; 4] = [
        b"\x13\x37garbage without a delimiter",
        b"\x00\x00\x00",
        b"noise\x00then more noise",
        &[0xFF; 100], // longer than any frame
    ];
    let mut bytes = Vec::new();
    let mut garbage_len = 0;
    for (i, m) in msgs.iter().enumerate() {
        let g = garbage[i % garbage.len()];
        bytes.extend_from_slice(g);
        garbage_len += g.iter().filter(|&&b| b != 0).count();
        bytes.extend(wire(m, 4));
    }
    master.write_all(&bytes).expect("write");
    let mut got = Vec::new();
    while got.len() < msgs.len() {
        match link.recv(Duration::from_secs(2)).expect("recv") {
            Some(f) => got.push(f.message),
            None => break,
        }
    }
    assert_eq!(got, msgs);
    let c = link.counters();
    // Garbage with no delimiter of its own is recovered in front of each frame; "noise\0" is
    // its own bad run.
    assert_eq!(c.frames, 50);
    assert_eq!(c.skipped_bytes, garbage_len as u64);
    assert_eq!(c.oversize, 12); // the 100-byte runs
    assert!(c.resyncs >= 37, "{c:?}");
}

#[test]
fn torn_frames_are_reassembled_or_dropped_alone() {
    let (mut master, _slave, path) = pty();
    let clock = Clock::monotonic();
    let mut link = SerialLink::open_with(&path, 115_200, quick_reconnect(), clock).expect("open");
    let a = Message::TimeSync { token: 1 };
    let b = Message::TimeSync { token: 2 };
    // A frame torn across two writes with a pause: the halves land in different reads.
    let w = wire(&a, 1);
    master.write_all(&w[..3]).expect("write");
    assert_eq!(link.recv(Duration::from_millis(30)).expect("recv"), None);
    master.write_all(&w[3..]).expect("write");
    let f = link.recv(Duration::from_secs(1)).expect("recv");
    assert_eq!(
        f,
        Some(Frame {
            module: 1,
            message: a
        })
    );
    // A frame cut short (the sender reset mid-frame) and followed by a whole one.
    let mut bytes = w[..5].to_vec();
    bytes.push(0);
    bytes.extend(wire(&b, 1));
    master.write_all(&bytes).expect("write");
    let f = link.recv(Duration::from_secs(1)).expect("recv");
    assert_eq!(f.map(|f| f.message), Some(b));
    assert_eq!(link.counters().dropped(), 1);
}

#[test]
fn a_module_that_stops_answering_is_a_timeout_not_a_hang() {
    let (_master, _slave, path) = pty();
    let clock = Clock::monotonic();
    let mut link =
        SerialLink::open_with(&path, 115_200, quick_reconnect(), clock.clone()).expect("open");
    let err = identify(&mut link, &clock, 3, Duration::from_millis(200)).unwrap_err();
    match err {
        Error::Timeout {
            module, waited_ms, ..
        } => {
            assert_eq!(module, 3);
            assert!(waited_ms >= 200);
        }
        other => panic!("expected a timeout, got {other}"),
    }
}

#[test]
fn a_module_that_streams_then_goes_silent_is_a_timeout_with_no_phantom_frames() {
    // Where something must arrive, a generous timeout; where silence is expected, a short one
    // (a stall cannot make silence fail).
    const ANSWER: Duration = Duration::from_secs(2);
    const SILENCE: Duration = Duration::from_millis(300);
    let (master, slave, pts) = pty();
    let port = StablePath::new("goes-silent");
    port.plug(&pts);
    let clock = Clock::monotonic();
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let (clock, stop) = (clock.clone(), Arc::clone(&stop));
        thread::spawn(move || {
            let mut master = master;
            let config = ModuleConfig {
                id: 3,
                ..ModuleConfig::default()
            };
            let mut module = MockModule::new(config, clock.clone()).expect("module");
            let stats = serve_serial(&mut module, &mut master, &clock, &stop);
            // The PTY outlives the module's thread: a hung firmware keeps its adapter plugged.
            (master, stats)
        })
    };
    let mut link = SerialLink::open_with(port.path(), 115_200, quick_reconnect(), clock.clone())
        .expect("open");
    let id = identify(&mut link, &clock, 3, ANSWER).expect("IDENTITY");
    assert_eq!(id.sample_period_us, 5000);
    // HEARTBEAT(RUNNING) starts the stream with the motor stopped; the watchdog arms with the
    // stream whatever the motor does, so a HEARTBEAT(IDLE) every 5 samples (25 ms) feeds it.
    link.send(
        3,
        &Message::Heartbeat {
            state: ModuleState::Running,
        },
    )
    .expect("send");
    let mut seqs = Vec::new();
    while seqs.len() < 20 {
        match link.recv(ANSWER).expect("recv") {
            Some(Frame {
                module: 3,
                message: Message::Sample(s),
            }) => {
                seqs.push(s.seq);
                if seqs.len() % 5 == 0 {
                    let idle = Message::Heartbeat {
                        state: ModuleState::Idle,
                    };
                    link.send(3, &idle).expect("send");
                }
            }
            other => panic!("expected a SAMPLE from module 3, got {other:?}"),
        }
    }
    // Mid-session the module stops: its thread ends, its end of the PTY stays open.
    stop.store(true, Ordering::Relaxed);
    let (master, stats) = server.join().expect("server thread");
    let stats = stats.expect("serve");
    // Every frame it wrote is queued in the PTY by now; drain them (they continue the stream).
    while let Some(f) = link.recv(SILENCE).expect("recv") {
        match f.message {
            Message::Sample(s) if f.module == 3 => seqs.push(s.seq),
            other => panic!("expected a SAMPLE, got {other:?}"),
        }
    }
    let c = link.counters();
    // No phantom frames and none lost: the link delivered exactly what the module wrote.
    assert_eq!(c.frames, stats.frames_sent, "{c:?} vs {stats:?}");
    assert_eq!(c.frames, 1 + seqs.len() as u64); // IDENTITY and the samples
    assert_eq!(stats.write_failures, 0);
    assert_eq!(
        (c.dropped(), c.samples_lost, c.seq_gaps),
        (0, 0, 0),
        "{c:?}"
    );
    let want: Vec<u16> = (0..seqs.len() as u16).collect();
    assert_eq!(seqs, want);
    // The silence itself: a receive times out with nothing, a request fails with the typed
    // timeout, neither hangs, and nothing is counted.
    let before = clock.now();
    assert_eq!(link.recv(SILENCE).expect("recv"), None);
    assert!(clock.now() - before >= SILENCE);
    match identify(&mut link, &clock, 3, SILENCE) {
        Err(Error::Timeout {
            module: 3,
            waiting_for: "IDENTITY",
            waited_ms,
        }) => assert!(waited_ms >= 300, "{waited_ms}"),
        other => panic!("expected a timeout, got {other:?}"),
    }
    assert_eq!(link.counters(), c);
    // Then the module's end goes away too (name first, see the module docs): the documented
    // Disconnected after the reconnect attempts, still with nothing counted.
    port.unplug();
    drop(master);
    drop(slave);
    match link.recv(SILENCE) {
        Err(Error::Disconnected { attempts: 3, .. }) => {}
        other => panic!("expected Disconnected, got {other:?}"),
    }
    assert_eq!(link.counters(), c);
}

#[test]
fn a_vanished_port_is_retried_then_reported() {
    let (master, slave, pts) = pty();
    let port = StablePath::new("vanished");
    port.plug(&pts);
    let clock = Clock::monotonic();
    let mut link = SerialLink::open_with(port.path(), 115_200, quick_reconnect(), clock.clone())
        .expect("open");
    // Unplugged: the name goes first, then the device. The reconnects look only at the name, so
    // they cannot open whichever PTY gets this pts index next.
    port.unplug();
    drop(master);
    drop(slave);
    let err = link.recv(Duration::from_millis(100)).unwrap_err();
    match &err {
        Error::Disconnected { attempts, last, .. } => {
            assert_eq!(*attempts, 3);
            // Each attempt failed on the missing name, not on some other port.
            assert!(last.contains("No such file"), "{last}");
        }
        other => panic!("expected Disconnected, got {other}"),
    }
    assert!(err.to_string().contains(port.path()), "{err}");
    assert_eq!(link.counters().reconnects, 0);
    // A port that was never there: the open is retried too, then a clear error.
    let err = SerialLink::open_with("/dev/rig-no-such-port", 115_200, quick_reconnect(), clock)
        .unwrap_err();
    assert!(matches!(err, Error::Open { attempts: 4, .. }), "{err}");
}

/// A link opened on a stable name for a PTY, with patient reconnects (3 s or more), and the
/// adapter then unplugged (name first, then device): while the name is gone the reconnects
/// fail, and it only ever points at a PTY the test holds.
fn opened_then_unplugged(test: &str) -> (StablePath, SerialLink) {
    let port = StablePath::new(test);
    let (master1, slave1, pts1) = pty();
    port.plug(&pts1);
    let patient = Reconnect {
        attempts: 300,
        first_backoff: Duration::from_millis(10),
        max_backoff: Duration::from_millis(20),
    };
    let link =
        SerialLink::open_with(port.path(), 115_200, patient, Clock::monotonic()).expect("open");
    port.unplug();
    drop(master1);
    drop(slave1);
    (port, link)
}

#[test]
fn a_port_that_comes_back_is_reopened_and_the_next_frame_leads_with_a_delimiter() {
    use std::io::Read;
    let (port, mut link) = opened_then_unplugged("comes-back");
    let (tx, rx) = std::sync::mpsc::channel();
    let replug = {
        let link_path = port.link.clone();
        thread::spawn(move || {
            thread::sleep(Duration::from_millis(50));
            let (mut master2, slave2, pts2) = pty();
            // The frame waits in the new PTY's input queue until the link has reopened (the
            // slave is raw and held open here, and opening it flushes nothing): no race.
            master2
                .write_all(&wire(&Message::TimeSync { token: 77 }, 1))
                .expect("write");
            std::os::unix::fs::symlink(&pts2, &link_path).expect("symlink");
            // Keep the new PTY until the host has written to it, then read that.
            let _: () = rx.recv().expect("host done");
            let mut first = [0u8; 1];
            master2
                .set_timeout(Duration::from_secs(2))
                .expect("timeout");
            master2.read_exact(&mut first).expect("read");
            drop(slave2);
            first[0]
        })
    };
    let f = link.recv(Duration::from_secs(5)).expect("reconnects");
    assert_eq!(f.map(|f| f.message), Some(Message::TimeSync { token: 77 }));
    assert_eq!(link.counters().reconnects, 1);
    link.send(1, &Message::Identify).expect("send");
    tx.send(()).expect("signal");
    assert_eq!(replug.join().expect("thread"), 0x00);
}

#[test]
fn a_send_that_finds_the_port_gone_reconnects_and_leads_with_a_delimiter() {
    use std::io::Read;
    let (port, mut link) = opened_then_unplugged("send-comes-back");
    let replug = {
        let link_path = port.link.clone();
        thread::spawn(move || {
            thread::sleep(Duration::from_millis(50));
            let (mut master2, slave2, pts2) = pty();
            std::os::unix::fs::symlink(&pts2, &link_path).expect("symlink");
            master2
                .set_timeout(Duration::from_secs(5))
                .expect("timeout");
            // The delimiter and the whole frame, however the bytes arrive.
            let want = 1 + wire(&Message::Identify, 1).len();
            let mut got = Vec::new();
            while got.len() < want {
                let mut buf = [0u8; 64];
                let n = master2.read(&mut buf).expect("read");
                got.extend_from_slice(&buf[..n]);
            }
            drop(slave2);
            got
        })
    };
    // The write hits the vanished port, the link reopens it and writes again.
    link.send(1, &Message::Identify).expect("send reconnects");
    assert_eq!(link.counters().reconnects, 1);
    let got = replug.join().expect("thread");
    let mut want = vec![0u8];
    want.extend_from_slice(&wire(&Message::Identify, 1));
    assert_eq!(got, want);
}

/// A [`ThreadedSerialLink`] on a stable name for a fresh PTY, with the mock module's end of it.
fn threaded_on(port: &StablePath, clock: &Clock) -> (ThreadedSerialLink, TTYPort, TTYPort) {
    let (master, slave, pts) = pty();
    port.plug(&pts);
    let link = ThreadedSerialLink::open(port.path(), 115_200, quick_reconnect(), clock.clone())
        .expect("open");
    (link, master, slave)
}

#[test]
fn a_threaded_link_stamps_a_frame_when_it_arrived_not_when_it_was_read() {
    let port = StablePath::new("threaded-stamp");
    let clock = Clock::monotonic();
    let (mut link, mut master, _slave) = threaded_on(&port, &clock);
    let sent = clock.now();
    let reply = Message::TimeSyncReply {
        token: 9,
        module_time_us: 1234,
    };
    master.write_all(&wire(&reply, 1)).expect("write");
    // Read a long while after it arrived, as a tick busy elsewhere would.
    thread::sleep(Duration::from_millis(60));
    let f = link
        .recv(Duration::ZERO)
        .expect("recv")
        .expect("the frame is queued");
    assert_eq!(f.message, reply);
    let arrived = link.arrived_at().expect("stamped");
    let read = clock.now();
    assert!(arrived >= sent, "{arrived:?} before {sent:?}");
    // Stamped by the reader thread within a few ms of the write, not 60 ms later.
    assert!(
        read - arrived >= Duration::from_millis(40),
        "stamped {:?} after the write, read {:?} after",
        arrived - sent,
        read - sent
    );
    assert_eq!(link.counters().frames, 1);
}

#[test]
fn a_threaded_link_sets_host_types_aside_and_counts_what_its_full_queue_drops() {
    use rig_drivers::link::{Sample, QUEUE_FRAMES};
    let port = StablePath::new("threaded-queue");
    let clock = Clock::monotonic();
    let (mut link, mut master, _slave) = threaded_on(&port, &clock);
    let sample = |seq: u16| {
        let mut codes = [0i16; rig_drivers::link::MAX_CHANNELS];
        codes[0] = seq as i16;
        Message::Sample(Sample {
            seq,
            module_time_us: u32::from(seq) * 5000,
            command_tick: 0,
            flags: 0,
            channels: 1,
            codes,
            amps_ma: [0; rig_drivers::link::MAX_CHANNELS],
        })
    };
    // While nothing reads the link: 6000 samples, with a stray HEARTBEAT after every 60th.
    let (samples, strays) = (6000u16, 100u64);
    let mut bytes = Vec::new();
    for seq in 0..samples {
        bytes.extend(wire(&sample(seq), 1));
        if seq % 60 == 59 {
            bytes.extend(wire(
                &Message::Heartbeat {
                    state: ModuleState::Running,
                },
                1,
            ));
        }
    }
    let writer = thread::spawn(move || {
        master.write_all(&bytes).expect("write");
        master
    });
    let decoded = u64::from(samples) + strays;
    let t = clock.now();
    while link.counters().frames < decoded {
        assert!(
            clock.now() - t < Duration::from_secs(20),
            "{:?}",
            link.counters()
        );
        thread::sleep(Duration::from_millis(5));
    }
    let _master = writer.join().expect("writer");
    let c = link.counters();
    // The HEARTBEATs never took a place in the queue; the samples beyond its 4096 were
    // dropped, each counted.
    assert_eq!(c.wrong_direction, strays, "{c:?}");
    assert_eq!(
        c.queue_full,
        u64::from(samples) - QUEUE_FRAMES as u64,
        "{c:?}"
    );
    let mut got = Vec::new();
    while let Some(f) = link.recv(Duration::ZERO).expect("recv") {
        let Message::Sample(s) = f.message else {
            panic!("{:?}", f.message)
        };
        got.push(s.seq);
    }
    assert_eq!(got, (0..QUEUE_FRAMES as u16).collect::<Vec<_>>());
}

#[test]
fn a_threaded_link_reopens_a_vanished_port_in_the_background_and_never_blocks() {
    use std::io::Read;
    let port = StablePath::new("threaded-replug");
    let clock = Clock::monotonic();
    let (mut link, mut master, mut slave) = threaded_on(&port, &clock);
    assert!(link.connected());
    for round in 1..=3u64 {
        // Unplugged: name first, then the device.
        port.unplug();
        drop((master, slave));
        let gone = clock.now();
        while link.connected() {
            assert!(clock.now() - gone < Duration::from_secs(2), "never noticed");
            thread::sleep(Duration::from_millis(1));
        }
        assert!(link.down_since().is_some());
        // Neither sending nor receiving waits for the port while it is gone.
        let t = clock.now();
        let err = link.send(1, &Message::Identify).unwrap_err();
        assert!(matches!(err, Error::Reconnecting { .. }), "{err}");
        assert_eq!(link.recv(Duration::ZERO).expect("recv"), None);
        assert!(
            clock.now() - t < Duration::from_millis(50),
            "{:?}",
            clock.now() - t
        );
        thread::sleep(Duration::from_millis(100));
        // Plugged back as a new device at the same name.
        let (mut m2, s2, pts2) = pty();
        port.plug(&pts2);
        let plugged = clock.now();
        while !link.connected() {
            assert!(
                clock.now() - plugged < Duration::from_secs(1),
                "round {round}: not reconnected within 1 s"
            );
            thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(link.counters().reconnects, round);
        assert_eq!(link.down_since(), None);
        // The first frame after the reopen leads with a delimiter.
        link.send(1, &Message::Identify).expect("send");
        m2.set_timeout(Duration::from_secs(2)).expect("timeout");
        let want = 1 + wire(&Message::Identify, 1).len();
        let mut got = Vec::new();
        while got.len() < want {
            let mut buf = [0u8; 64];
            let n = m2.read(&mut buf).expect("read");
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got[0], 0x00);
        assert_eq!(&got[1..], &wire(&Message::Identify, 1)[..]);
        // And frames flow from the new device.
        let reply = Message::TimeSyncReply {
            token: 3,
            module_time_us: 3000,
        };
        m2.write_all(&wire(&reply, 1)).expect("write");
        let f = link.recv(Duration::from_secs(2)).expect("recv");
        assert_eq!(f.map(|f| f.message), Some(reply));
        (master, slave) = (m2, s2);
    }
}

/// The mock module answers every frame it discards with `FAULT BAD_FRAME`, the running count as
/// its detail: a frame with a bad CRC is one, an over-long run (200 bytes without a `0x00`) is
/// one however long, and an empty run between two `0x00` is none.
#[test]
fn the_mock_module_answers_each_discarded_frame_with_fault_bad_frame() {
    let (master, _slave, pts) = pty();
    let clock = Clock::monotonic();
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let (clock, stop) = (clock.clone(), Arc::clone(&stop));
        thread::spawn(move || {
            let mut master = master;
            let mut module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
            serve_serial(&mut module, &mut master, &clock, &stop)
        })
    };
    let mut link = SerialLink::open(&pts, 115_200).expect("open");
    let mut bad_crc = wire(&Message::Identify, 1);
    // The CRC's first byte (never 0x00 in this frame's COBS), one bit flipped to another
    // non-zero value: the run still ends where it did.
    let at = bad_crc.len() - 3;
    bad_crc[at] ^= if bad_crc[at] == 0x01 { 0x02 } else { 0x01 };
    link.write_raw(&bad_crc).unwrap();
    link.write_raw(&[0, 0, 0]).unwrap();
    link.write_raw(&[0x55; 200]).unwrap();
    link.write_raw(&[0]).unwrap();
    link.write_raw(&wire(&Message::Identify, 1)).unwrap();
    let mut got = Vec::new();
    while got.len() < 3 {
        match link.recv(Duration::from_secs(2)).expect("recv") {
            Some(f) => got.push(f.message),
            None => break,
        }
    }
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap().unwrap();
    use rig_drivers::link::FaultCode;
    assert_eq!(
        got[..2],
        [
            Message::Fault {
                code: FaultCode::BadFrame,
                detail: 1
            },
            Message::Fault {
                code: FaultCode::BadFrame,
                detail: 2
            },
        ],
        "{got:?}"
    );
    assert!(matches!(got[2], Message::Identity(_)), "{got:?}");
}
