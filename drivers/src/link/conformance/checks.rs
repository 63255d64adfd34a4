//! The checks, one function each, in the order they run. docs/protocol.md ("Checking a module:
//! rig check-module") lists them with the rule each tests.

use std::ops::RangeInclusive;

use super::session::{
    fail, faults, garbage, good_frame, is_sample, raw_frame, sample_of, show, show_all, wire,
    Capture, Feed, Session, Step,
};
use super::Verdict;
use crate::link::message::{kind, Identity, Message, Mode, ModuleState, BROADCAST};
use crate::link::{FaultCode, Frame, SensorKind, MAX_CHANNELS};

/// One check: its name, the spec section it tests, and the function that runs it.
#[derive(Clone, Copy)]
pub struct Check {
    /// Short name, the table's first column (`crc-bad`).
    pub name: &'static str,
    /// The docs/protocol.md section whose rule it tests.
    pub section: &'static str,
    pub(super) run: fn(&mut Session<'_>) -> Step<Verdict>,
}

impl std::fmt::Debug for Check {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Check")
            .field("name", &self.name)
            .field("section", &self.section)
            .finish()
    }
}

/// The watchdog's `FAULT` detail a module may send: the silence in ms, which is 100 at the
/// limit; 10 ms are allowed for a module's main loop to notice.
pub const WATCHDOG_DETAIL_MS: RangeInclusive<u16> = 100..=110;

/// Samples a fed stream runs for in the stream checks (200 ms at 5 ms).
const STREAM_SAMPLES: usize = 40;

/// Samples that cover well over the watchdog's 100 ms at 5 ms (150 ms).
const PAST_WATCHDOG: usize = 30;

/// Every check, in order.
pub const CHECKS: &[Check] = &[
    Check {
        name: "identify",
        section: "IDENTIFY and IDENTITY",
        run: identify,
    },
    Check {
        name: "identify-broadcast",
        section: "Module ids and broadcast",
        run: identify_broadcast,
    },
    Check {
        name: "other-id-ignored",
        section: "Module ids and broadcast",
        run: other_id_ignored,
    },
    Check {
        name: "empty-runs",
        section: "Serial carrier",
        run: empty_runs,
    },
    Check {
        name: "crc-bad",
        section: "Serial carrier; FAULT",
        run: crc_bad,
    },
    Check {
        name: "bad-frame-kinds",
        section: "FAULT (BAD_FRAME)",
        run: bad_frame_kinds,
    },
    Check {
        name: "reserved-type-ignored",
        section: "Messages; FAULT (BAD_FRAME)",
        run: reserved_type_ignored,
    },
    Check {
        name: "resync-after-garbage",
        section: "Serial carrier",
        run: resync_after_garbage,
    },
    Check {
        name: "garbage-into-frame",
        section: "Serial carrier",
        run: garbage_into_frame,
    },
    Check {
        name: "over-long-run",
        section: "FAULT (BAD_FRAME); Serial carrier",
        run: over_long_run,
    },
    Check {
        name: "time-sync",
        section: "TIME_SYNC and TIME_SYNC_REPLY; Timing",
        run: time_sync,
    },
    Check {
        name: "idle-quiet",
        section: "Roles and flow; HEARTBEAT",
        run: idle_quiet,
    },
    Check {
        name: "first-sample",
        section: "SAMPLE (the first SAMPLE of a stream)",
        run: first_sample,
    },
    Check {
        name: "command-duty",
        section: "COMMAND",
        run: command_duty,
    },
    Check {
        name: "command-speed",
        section: "COMMAND",
        run: command_speed,
    },
    Check {
        name: "unknown-mode-idle",
        section: "COMMAND",
        run: unknown_mode_idle,
    },
    Check {
        name: "unknown-mode-running",
        section: "COMMAND; Roles and flow 6",
        run: unknown_mode_running,
    },
    Check {
        name: "seq-contiguous",
        section: "SAMPLE",
        run: seq_contiguous,
    },
    Check {
        name: "sample-period",
        section: "SAMPLE; IDENTITY",
        run: sample_period,
    },
    Check {
        name: "command-tick-echo",
        section: "SAMPLE",
        run: command_tick_echo,
    },
    Check {
        name: "sample-fields",
        section: "SAMPLE; IDENTITY",
        run: sample_fields,
    },
    Check {
        name: "seq-wrap",
        section: "SAMPLE",
        run: seq_wrap,
    },
    Check {
        name: "heartbeat-running",
        section: "HEARTBEAT; Roles and flow 2",
        run: heartbeat_running,
    },
    Check {
        name: "heartbeat-feeds",
        section: "HEARTBEAT; Roles and flow 6",
        run: heartbeat_feeds,
    },
    Check {
        name: "heartbeat-reserved-state",
        section: "HEARTBEAT",
        run: heartbeat_reserved_state,
    },
    Check {
        name: "watchdog",
        section: "Roles and flow 6; Timing",
        run: watchdog,
    },
    Check {
        name: "stop-all",
        section: "STOP_ALL",
        run: stop_all_addressed,
    },
    Check {
        name: "stop-all-broadcast",
        section: "STOP_ALL; Module ids and broadcast",
        run: stop_all_broadcast,
    },
    Check {
        name: "stream-restart",
        section: "STOP_ALL; SAMPLE",
        run: stream_restart,
    },
];

fn pass(seen: impl Into<String>) -> Step<Verdict> {
    Ok(Verdict::Pass { seen: seen.into() })
}

fn skip(reason: impl Into<String>) -> Step<Verdict> {
    Ok(Verdict::Skip {
        reason: reason.into(),
    })
}

fn ms(us: u32) -> String {
    format!("{:.1} ms", f64::from(us) / 1000.0)
}

/// Frames that are not `SAMPLE`s (what an idle or ignoring module must not send).
fn not_samples(frames: &[Frame]) -> Vec<Frame> {
    frames.iter().filter(|f| !is_sample(f)).copied().collect()
}

/// Frames among `frames` that are anything but what `keep` allows.
fn unexpected(frames: &[Frame], keep: impl Fn(&Frame) -> bool) -> Vec<Frame> {
    frames.iter().filter(|f| !keep(f)).copied().collect()
}

/// Whether `f` is a `FAULT BAD_FRAME`.
fn is_bad_frame(f: &Frame) -> bool {
    matches!(
        f.message,
        Message::Fault {
            code: FaultCode::BadFrame,
            ..
        }
    )
}

/// The identity, or a failure saying the identify check must pass first.
fn identity(s: &Session<'_>) -> Step<Identity> {
    match s.identity {
        Some(i) => Ok(i),
        None => fail("an IDENTITY (check identify)", "none was received"),
    }
}

fn identify(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let start = s.clock.now();
    s.send(id, &Message::Identify)?;
    let (f, before) = s.wait_for(
        "an IDENTITY from the module's id within 250 ms",
        std::time::Duration::from_millis(250),
        |f| matches!(f.message, Message::Identity(_)),
    )?;
    let took_us = u32::try_from((s.clock.now() - start).as_micros()).unwrap_or(u32::MAX);
    let Message::Identity(i) = f.message else {
        return fail("an IDENTITY", show(&f));
    };
    if f.module != id {
        return fail(format!("an IDENTITY from id {id}"), show(&f));
    }
    let stray = not_samples(&before);
    if !stray.is_empty() {
        return fail("only the IDENTITY", show_all(&stray));
    }
    let mut problems = Vec::new();
    if usize::from(i.channels) > MAX_CHANNELS {
        problems.push(format!("{} channels (0…4)", i.channels));
    }
    if i.sample_period_us == 0 {
        problems.push("sample period 0 µs".to_owned());
    }
    for (k, c) in i.channel[..usize::from(i.channels).min(MAX_CHANNELS)]
        .iter()
        .enumerate()
    {
        match c.sensor {
            SensorKind::Acs712SingleEnded | SensorKind::Acs712Differential => {
                if c.mux > 7 || c.pga > 7 {
                    problems.push(format!("channel {k}: mux {} pga {} (0…7)", c.mux, c.pga));
                }
            }
            SensorKind::Ina219 | SensorKind::Other(3) => {
                if c.mux != 0 || c.pga != 0 {
                    problems.push(format!(
                        "channel {k}: mux {} pga {} (0 for a non-ADS1115 sensor)",
                        c.mux, c.pga
                    ));
                }
            }
            SensorKind::Other(b) => problems.push(format!("channel {k}: sensor {b} (0…3)")),
        }
    }
    if i.capabilities & !0x000F != 0 {
        problems.push(format!(
            "capabilities {:#06x}: bits 4–15 are not defined",
            i.capabilities
        ));
    }
    if !problems.is_empty() {
        return fail("IDENTITY fields within the spec", problems.join("; "));
    }
    // Exactly one answer.
    let after = s.fence()?;
    let extra = not_samples(&after);
    if !extra.is_empty() {
        return fail("one IDENTITY per IDENTIFY", show_all(&extra));
    }
    s.identity = Some(i);
    let caps: Vec<&str> = [
        (Identity::CAP_SPEED, "SPEED"),
        (Identity::CAP_DUTY, "DUTY"),
        (Identity::CAP_TIME_SYNC, "sync"),
        (Identity::CAP_AMPS, "amps"),
    ]
    .iter()
    .filter(|(b, _)| i.capabilities & b != 0)
    .map(|(_, n)| *n)
    .collect();
    pass(format!(
        "v{}.{}, {}, {} µs, {} ch, in {}",
        i.firmware_major,
        i.firmware_minor,
        caps.join("|"),
        i.sample_period_us,
        i.channels,
        ms(took_us)
    ))
}

fn identify_broadcast(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    s.send(BROADCAST, &Message::Identify)?;
    let (f, _) = s.wait_for(
        "an IDENTITY answering the broadcast IDENTIFY",
        std::time::Duration::from_millis(250),
        |f| matches!(f.message, Message::Identity(_)),
    )?;
    if f.module != id {
        return fail(
            format!("the IDENTITY from the module's own id {id}"),
            show(&f),
        );
    }
    let extra = not_samples(&s.fence()?);
    if !extra.is_empty() {
        return fail("one IDENTITY", show_all(&extra));
    }
    pass(format!("IDENTITY from id {id}"))
}

fn other_id(s: &Session<'_>) -> u8 {
    (s.id() + 1) % BROADCAST
}

fn other_id_ignored(s: &mut Session<'_>) -> Step<Verdict> {
    let other = other_id(s);
    let tick = s.tick();
    let cmd = s.command(tick, s.mode());
    for m in [
        Message::Identify,
        Message::TimeSync { token: 0x0BAD_1D00 },
        cmd,
        Message::Heartbeat {
            state: ModuleState::Running,
        },
    ] {
        s.send(other, &m)?;
    }
    let seen = s.quiet_for(4 * s.period_us())?;
    if !seen.is_empty() {
        return fail(
            format!("no answer and no stream for frames to id {other}"),
            show_all(&seen),
        );
    }
    pass(format!(
        "IDENTIFY, TIME_SYNC, COMMAND, HEARTBEAT to id {other}: no answer"
    ))
}

fn empty_runs(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let mut bytes = vec![0, 0, 0];
    bytes.extend(wire(id, &Message::Identify));
    bytes.extend([0, 0]);
    s.raw(&bytes)?;
    let seen = not_samples(&s.fence()?);
    let identities = seen
        .iter()
        .filter(|f| matches!(f.message, Message::Identity(_)))
        .count();
    if identities != 1 || seen.len() != 1 {
        return fail("one IDENTITY, no BAD_FRAME for empty runs", show_all(&seen));
    }
    pass("00 00 00 + IDENTIFY + 00 00: one IDENTITY")
}

/// The `BAD_FRAME`s among `seen` are exactly `n`, counting on from `before`.
fn bad_frames_counted(seen: &[Frame], n: usize, before: Option<u16>, what: &str) -> Step<String> {
    let details = faults(seen, FaultCode::BadFrame);
    if details.len() != n {
        return fail(
            format!("{n} FAULT BAD_FRAME for {what}"),
            if details.is_empty() {
                format!("none ({})", show_all(seen))
            } else {
                show_all(seen)
            },
        );
    }
    let mut prev = before;
    for d in &details {
        if let Some(p) = prev {
            if *d != p.wrapping_add(1) {
                return fail(
                    format!("BAD_FRAME details counting on from {p}"),
                    format!("{details:?}"),
                );
            }
        }
        prev = Some(*d);
    }
    Ok(format!("BAD_FRAME detail {details:?}"))
}

fn crc_bad(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let before = s.last_bad_frame;
    s.raw(&raw_frame(1, kind::IDENTIFY, id, &[], 0x0101))?;
    let seen = not_samples(&s.fence()?);
    if seen
        .iter()
        .any(|f| matches!(f.message, Message::Identity(_)))
    {
        return fail(
            "an IDENTIFY with a bad CRC discarded, not answered",
            show_all(&seen),
        );
    }
    let counted = bad_frames_counted(&seen, 1, before, "a bad CRC")?;
    let extra = unexpected(&seen, is_bad_frame);
    if !extra.is_empty() {
        return fail("only the BAD_FRAME", show_all(&extra));
    }
    pass(format!("no IDENTITY, {counted}"))
}

fn bad_frame_kinds(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let before = s.last_bad_frame;
    let mut bytes = Vec::new();
    // COBS: the code byte promises 4 bytes, 2 follow.
    bytes.extend([0x05, 0x01, 0x02, 0x00]);
    // Shorter than 5 bytes: 01 02 decoded.
    bytes.extend([0x03, 0x01, 0x02, 0x00]);
    // Version 2, good CRC.
    bytes.extend(raw_frame(2, kind::IDENTIFY, id, &[], 0));
    // IDENTIFY with a 1-byte payload, good CRC.
    bytes.extend(good_frame(kind::IDENTIFY, id, &[0x11]));
    s.raw(&bytes)?;
    let seen = not_samples(&s.fence()?);
    let counted = bad_frames_counted(
        &seen,
        4,
        before,
        "a COBS error, a runt, version 2 and a length mismatch",
    )?;
    let extra = unexpected(&seen, is_bad_frame);
    if !extra.is_empty() {
        return fail("only the four BAD_FRAMEs", show_all(&extra));
    }
    pass(format!("COBS, runt, version, length: {counted}"))
}

fn reserved_type_ignored(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let mut bytes = good_frame(0x9, id, &[]);
    bytes.extend(good_frame(0xF, id, &[1, 2, 3]));
    s.raw(&bytes)?;
    let seen = s.fence()?;
    if !seen.is_empty() {
        return fail(
            "well-formed frames of types 0x9 and 0xF ignored (no BAD_FRAME, no answer)",
            show_all(&seen),
        );
    }
    pass("types 0x9, 0xF: ignored")
}

fn resync_after_garbage(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let before = s.last_bad_frame;
    let mut bytes = garbage(20, 7);
    bytes.push(0);
    bytes.extend(wire(id, &Message::Identify));
    s.raw(&bytes)?;
    let seen = not_samples(&s.fence()?);
    let counted = bad_frames_counted(&seen, 1, before, "20 garbage bytes ended by 0x00")?;
    let ids = seen
        .iter()
        .filter(|f| matches!(f.message, Message::Identity(_)))
        .count();
    if ids != 1 || seen.len() != 2 {
        return fail(
            "the IDENTIFY after the garbage's 0x00 answered",
            show_all(&seen),
        );
    }
    pass(format!("{counted}, then the IDENTITY"))
}

fn garbage_into_frame(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let before = s.last_bad_frame;
    let mut bytes = garbage(20, 11);
    bytes.extend(wire(id, &Message::Identify));
    s.raw(&bytes)?;
    let seen = not_samples(&s.fence()?);
    let identities = seen
        .iter()
        .filter(|f| matches!(f.message, Message::Identity(_)))
        .count();
    let bad = faults(&seen, FaultCode::BadFrame);
    let how = match (identities, bad.len(), seen.len()) {
        (1, 0, 1) => "frame found inside the run (IDENTITY)".to_owned(),
        (0, 1, 1) => bad_frames_counted(&seen, 1, before, "the run")?
            .replace("BAD_FRAME", "run discarded as one BAD_FRAME"),
        _ => {
            return fail(
                "the IDENTITY found in the run, or the run one BAD_FRAME",
                show_all(&seen),
            )
        }
    };
    // Whatever it did, the next frame after a 0x00 is answered.
    let mut next = vec![0];
    next.extend(wire(id, &Message::Identify));
    s.raw(&next)?;
    let after = not_samples(&s.fence()?);
    if after.len() != 1 || !matches!(after[0].message, Message::Identity(_)) {
        return fail("an IDENTITY for the next IDENTIFY", show_all(&after));
    }
    pass(how)
}

fn over_long_run(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let before = s.last_bad_frame;
    let mut bytes = garbage(300, 23);
    bytes.push(0);
    s.raw(&bytes)?;
    let seen = not_samples(&s.fence()?);
    let counted = bad_frames_counted(&seen, 1, before, "a 300-byte run")?;
    if seen.len() != 1 {
        return fail("only one BAD_FRAME", show_all(&seen));
    }
    s.send(id, &Message::Identify)?;
    let after = not_samples(&s.fence()?);
    if after.len() != 1 || !matches!(after[0].message, Message::Identity(_)) {
        return fail("an IDENTITY for the IDENTIFY after it", show_all(&after));
    }
    pass(format!("300 bytes: one {counted}, then IDENTITY"))
}

fn time_sync(s: &mut Session<'_>) -> Step<Verdict> {
    let i = identity(s)?;
    if i.capabilities & Identity::CAP_TIME_SYNC == 0 {
        return skip("the module does not claim time sync (capability bit 2)");
    }
    let first_sent = s.clock.now();
    let mut times = Vec::new();
    let mut worst = std::time::Duration::ZERO;
    for _ in 0..5 {
        let sent = s.clock.now();
        let (t, before) = s.module_time()?;
        let rtt = s.clock.now() - sent;
        worst = worst.max(rtt);
        let stray = not_samples(&before);
        if !stray.is_empty() {
            return fail("only TIME_SYNC_REPLYs", show_all(&stray));
        }
        times.push(t);
        s.clock.sleep(std::time::Duration::from_millis(10));
    }
    let host_us = u64::try_from((s.clock.now() - first_sent).as_micros()).unwrap_or(u64::MAX);
    if worst > std::time::Duration::from_millis(100) {
        return fail(
            "every reply within 100 ms (rig gives a request up then)",
            format!("slowest {} ms", worst.as_millis()),
        );
    }
    for w in times.windows(2) {
        let d = w[1].wrapping_sub(w[0]);
        if d == 0 || d > u32::MAX / 2 {
            return fail(
                "module times that increase from reply to reply",
                format!("{times:?}"),
            );
        }
    }
    let module_us = u64::from(times[4].wrapping_sub(times[0]));
    if module_us > host_us + host_us / 1000 + 1000 {
        return fail(
            "the module clock no faster than the host's (within 0.1 %)",
            format!("{module_us} µs of module time in {host_us} µs"),
        );
    }
    pass(format!(
        "5 replies, tokens echoed, clock rising, slowest round trip {} ms",
        worst.as_millis()
    ))
}

fn idle_quiet(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    for state in [ModuleState::Idle, ModuleState::Fault] {
        s.send(id, &Message::Heartbeat { state })?;
    }
    s.send(id, &Message::Identify)?;
    let seen = s.quiet_for(4 * s.period_us())?;
    let bad = unexpected(&seen, |f| matches!(f.message, Message::Identity(_)));
    if !bad.is_empty() {
        return fail(
            "no SAMPLE or FAULT from a stopped module after HEARTBEAT IDLE, FAULT, IDENTIFY, TIME_SYNC",
            show_all(&bad),
        );
    }
    pass(format!(
        "nothing for {} after STOP_ALL",
        ms(4 * s.period_us())
    ))
}

fn first_sample(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let period = s.period_us();
    if !s.has_sync() {
        let (tick, first) = s.start_stream()?;
        if first.command_tick != tick {
            return fail(
                format!("the first SAMPLE carrying tick {tick}"),
                format!("tick {}", first.command_tick),
            );
        }
        return pass("stream started (its timing not checked: no time sync)");
    }
    // TIME_SYNC and COMMAND back to back: the reply's time is the COMMAND's, less its wire time.
    let tick = s.tick();
    let mut bytes = wire(id, &Message::TimeSync { token: 0x0DD0_0003 });
    bytes.extend(wire(id, &s.command(tick, s.mode())));
    s.raw(&bytes)?;
    s.last_tick = Some(tick);
    // The SAMPLE first: a module that answers late may send it before the reply.
    let (f, before) = s.wait_for(
        "a SAMPLE after the COMMAND",
        s.opts.frame_timeout,
        is_sample,
    )?;
    let first = sample_of(&f);
    let reply = |f: &Frame| match f.message {
        Message::TimeSyncReply {
            token: 0x0DD0_0003,
            module_time_us,
        } => Some(module_time_us),
        _ => None,
    };
    let stray: Vec<Frame> = before
        .iter()
        .filter(|f| reply(f).is_none())
        .copied()
        .collect();
    if !stray.is_empty() {
        return fail("only the SAMPLE", show_all(&stray));
    }
    let t_sync = match before.iter().find_map(reply) {
        Some(t) => t,
        None => s.sync_reply(0x0DD0_0003)?.0,
    };
    // Stamped before the reply is fine (a reply carries the time it is sent, and the stream
    // can only have started at the COMMAND); the COMMAND's own wire time and 1 ms of sending
    // separate the TIME_SYNC from it.
    let after = first.module_time_us.wrapping_sub(t_sync);
    let limit = period + s.wire_us(14) + 1000;
    if after <= u32::MAX / 2 && after > limit {
        return fail(
            format!(
                "the first SAMPLE within one period ({}) of the COMMAND",
                ms(period)
            ),
            format!("{} after the TIME_SYNC before it", ms(after)),
        );
    }
    if first.command_tick != tick {
        return fail(
            format!("the first SAMPLE carrying tick {tick}"),
            format!("tick {}", first.command_tick),
        );
    }
    pass(format!(
        "first SAMPLE {} after the COMMAND, tick {tick}",
        ms(if after > u32::MAX / 2 { 0 } else { after })
    ))
}

fn command_mode(s: &mut Session<'_>, mode: Mode, cap: u16, name: &str) -> Step<Verdict> {
    let i = identity(s)?;
    let id = s.id();
    let tick = s.tick();
    let m = s.command(tick, mode);
    s.send(id, &m)?;
    if i.capabilities & cap == 0 {
        // A mode the module lacks: FAULT MOTOR with the mode, no stream.
        let seen = s.quiet_for(4 * s.period_us())?;
        let want = vec![u16::from(mode.to_u8())];
        if faults(&seen, FaultCode::Motor) != want || seen.len() != 1 {
            return fail(
                format!(
                    "FAULT MOTOR detail {} for a {name} COMMAND the module lacks",
                    mode.to_u8()
                ),
                show_all(&seen),
            );
        }
        return pass(format!("{name} not claimed: FAULT MOTOR, no stream"));
    }
    s.last_tick = Some(tick);
    let (f, before) = s.wait_for(
        &format!("a SAMPLE after a {name} COMMAND"),
        s.opts.frame_timeout,
        is_sample,
    )?;
    let stray = not_samples(&before);
    if !stray.is_empty() {
        return fail(format!("a {name} COMMAND accepted"), show_all(&stray));
    }
    let first = sample_of(&f);
    if first.command_tick != tick {
        return fail(
            format!("the first SAMPLE carrying tick {tick}"),
            format!("tick {}", first.command_tick),
        );
    }
    // Keep commanding in this mode: each new tick is echoed.
    let mut last = tick;
    for _ in 0..5 {
        last = s.tick();
        let m = s.command(last, mode);
        s.send(id, &m)?;
        s.last_tick = Some(last);
        let (_, before) = s.wait_for("a SAMPLE", s.opts.frame_timeout, is_sample)?;
        if !not_samples(&before).is_empty() {
            return fail(format!("{name} COMMANDs accepted"), show_all(&before));
        }
    }
    // The last tick shows within 20 samples, the host repeating it (which feeds the watchdog).
    let mut got = Vec::new();
    while got.len() < 20 {
        let (f, _) = s.wait_for("a SAMPLE", s.opts.frame_timeout, is_sample)?;
        let t = sample_of(&f).command_tick;
        if t == last {
            break;
        }
        got.push(t);
        let m = s.command(last, mode);
        s.send(id, &m)?;
    }
    if got.len() == 20 {
        return fail(
            format!("SAMPLEs carrying the last {name} tick {last}"),
            format!("ticks {:?}", &got[got.len() - 3..]),
        );
    }
    pass(format!("stream started, ticks echoed ({tick}…{last})"))
}

fn command_duty(s: &mut Session<'_>) -> Step<Verdict> {
    command_mode(s, Mode::Duty, Identity::CAP_DUTY, "DUTY")
}

fn command_speed(s: &mut Session<'_>) -> Step<Verdict> {
    command_mode(s, Mode::Speed, Identity::CAP_SPEED, "SPEED")
}

fn unknown_mode_idle(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    for mode in [2u8, 255] {
        let tick = s.tick();
        let m = s.command(tick, Mode::Reserved(mode));
        s.send(id, &m)?;
    }
    let seen = s.quiet_for(4 * s.period_us())?;
    let motor = faults(&seen, FaultCode::Motor);
    if motor != [2, 255] || seen.len() != 2 {
        return fail(
            "FAULT MOTOR detail 2, then 255, and no stream",
            show_all(&seen),
        );
    }
    pass("modes 2, 255: FAULT MOTOR each, no stream")
}

fn unknown_mode_running(s: &mut Session<'_>) -> Step<Verdict> {
    let (tick, _) = s.start_stream()?;
    let c = s.lockstep(STREAM_SAMPLES, Feed::ReservedMode(7))?;
    if let Some(moved) = c.samples.iter().find(|x| x.command_tick != tick) {
        return fail(
            format!("command_tick staying {tick} under mode-7 COMMANDs"),
            format!("SAMPLE seq {} tick {}", moved.seq, moved.command_tick),
        );
    }
    let Some(detail) = c.watchdog else {
        return fail(
            "FAULT WATCHDOG 100 ms after the last valid COMMAND (mode 7 feeds nothing)",
            format!("{} samples and no watchdog", c.samples.len()),
        );
    };
    let motor = c
        .faults
        .iter()
        .filter(|(code, d)| *code == FaultCode::Motor && *d == 7)
        .count();
    // Commands sent right before the watchdog may be answered after it.
    let rest = s.fence()?;
    let motor = motor + faults(&rest, FaultCode::Motor).len();
    if motor != c.fed {
        return fail(
            format!("one FAULT MOTOR detail 7 per mode-7 COMMAND ({})", c.fed),
            format!("{motor}"),
        );
    }
    pass(format!(
        "{} mode-7 COMMANDs: {motor} FAULT MOTOR, tick kept, watchdog {detail} ms",
        c.fed
    ))
}

/// The fed stream the stream checks share, captured once.
fn stream<'c>(s: &'c mut Session<'_>) -> Step<&'c Capture> {
    if s.stream.is_none() {
        let got = s
            .start_stream()
            .and_then(|(_, first)| {
                let mut c = s.lockstep(STREAM_SAMPLES, Feed::Command)?;
                c.samples.insert(0, first);
                Ok(c)
            })
            .map_err(|f| (f.expected, f.got));
        s.stream = Some(got);
    }
    match &s.stream {
        Some(Ok(c)) => {
            if let Some(d) = c.watchdog {
                return fail(
                    "no watchdog while a COMMAND follows every SAMPLE",
                    format!(
                        "FAULT WATCHDOG detail {d} after {} samples",
                        c.samples.len()
                    ),
                );
            }
            Ok(c)
        }
        Some(Err((e, g))) => fail(e.clone(), g.clone()),
        None => fail("a stream", "none"),
    }
}

fn seq_contiguous(s: &mut Session<'_>) -> Step<Verdict> {
    let c = stream(s)?;
    for w in c.samples.windows(2) {
        if w[1].seq != w[0].seq.wrapping_add(1) {
            return fail(
                format!("seq {} after {}", w[0].seq.wrapping_add(1), w[0].seq),
                format!("seq {}", w[1].seq),
            );
        }
    }
    let n = c.samples.len();
    pass(format!(
        "{n} samples, seq {}…{}",
        c.samples[0].seq,
        c.samples[n - 1].seq
    ))
}

fn sample_period(s: &mut Session<'_>) -> Step<Verdict> {
    let period = s.period_us();
    let c = stream(s)?;
    let n = c.samples.len();
    let mut worst = 0u32;
    for w in c.samples.windows(2) {
        let d = w[1].module_time_us.wrapping_sub(w[0].module_time_us);
        let off = d.abs_diff(period);
        worst = worst.max(off);
        if off > period / 5 {
            return fail(
                format!("SAMPLEs {} apart (±20 %)", ms(period)),
                format!("seq {} → {}: {} µs", w[0].seq, w[1].seq, d),
            );
        }
    }
    let span = c.samples[n - 1]
        .module_time_us
        .wrapping_sub(c.samples[0].module_time_us);
    let mean = f64::from(span) / (n - 1) as f64;
    if (mean - f64::from(period)).abs() > f64::from(period) / 100.0 {
        return fail(
            format!("a mean period of {} µs (±1 %)", period),
            format!("{mean:.1} µs over {n} samples"),
        );
    }
    pass(format!(
        "mean {mean:.1} µs over {n} samples, worst step {worst} µs off"
    ))
}

fn command_tick_echo(s: &mut Session<'_>) -> Step<Verdict> {
    let c = stream(s)?;
    let sent: std::collections::BTreeSet<u32> = c.ticks.iter().copied().collect();
    let first = c.samples[0].command_tick;
    let mut prev = first;
    for x in &c.samples[1..] {
        if x.command_tick != first && !sent.contains(&x.command_tick) {
            return fail(
                "command_tick a tick the host sent",
                format!("SAMPLE seq {} tick {}", x.seq, x.command_tick),
            );
        }
        if x.command_tick.wrapping_sub(prev) > u32::MAX / 2 {
            return fail(
                "command_tick never going back",
                format!("tick {} after {prev}", x.command_tick),
            );
        }
        prev = x.command_tick;
    }
    // A sample taken after a command was applied carries that tick or a later one.
    let mut checked = 0;
    for &(tick, by_us) in &c.applied_by {
        for x in &c.samples {
            let later = x.module_time_us.wrapping_sub(by_us);
            if later > 0 && later < u32::MAX / 2 {
                checked += 1;
                if x.command_tick.wrapping_sub(tick) > u32::MAX / 2 {
                    return fail(
                        format!(
                            "SAMPLEs after module time {by_us} µs carrying tick {tick} or later"
                        ),
                        format!(
                            "SAMPLE seq {} at {} µs: tick {}",
                            x.seq, x.module_time_us, x.command_tick
                        ),
                    );
                }
            }
        }
    }
    pass(format!(
        "{} ticks sent, echoed in order; {} samples checked against {} time-synced ticks",
        c.ticks.len(),
        checked,
        c.applied_by.len()
    ))
}

fn sample_fields(s: &mut Session<'_>) -> Step<Verdict> {
    let i = identity(s)?;
    let c = stream(s)?;
    let channels = i.channels.max(1);
    for x in &c.samples {
        if x.channels != channels {
            return fail(
                format!("{channels} channels, as the IDENTITY says"),
                format!("SAMPLE seq {}: {} channels", x.seq, x.channels),
            );
        }
        if x.flags & !0b11 != 0 {
            return fail(
                "flag bits 2…7 clear (reserved)",
                format!("SAMPLE seq {}: flags {:#04x}", x.seq, x.flags),
            );
        }
        if x.has_amps() && i.capabilities & Identity::CAP_AMPS == 0 {
            return fail(
                "module-side amps only from a module claiming them (capability bit 3)",
                format!("SAMPLE seq {}: flags {:#04x}", x.seq, x.flags),
            );
        }
    }
    if !c.others.is_empty() || !c.faults.is_empty() {
        return fail("only SAMPLEs while the stream is fed", show_all(&c.others));
    }
    pass(format!("{channels} channel(s), reserved flags clear"))
}

fn seq_wrap(s: &mut Session<'_>) -> Step<Verdict> {
    let period = s.period_us();
    let (_, first) = s.start_stream()?;
    let to_wrap = 65536 - u32::from(first.seq);
    let needed_s = f64::from(to_wrap) * f64::from(period) / 1e6;
    if needed_s > s.opts.wrap_budget.as_secs_f64() {
        return skip(format!(
            "not checked: needs {needed_s:.0} s of stream (seq {} now, {} µs period; \
             --wrap-budget {:.0}s)",
            first.seq,
            period,
            s.opts.wrap_budget.as_secs_f64()
        ));
    }
    let c = s.lockstep(to_wrap as usize + 2, Feed::Command)?;
    if let Some(d) = c.watchdog {
        return fail(
            "no watchdog while fed",
            format!("FAULT WATCHDOG detail {d}"),
        );
    }
    let mut prev = first.seq;
    for x in &c.samples {
        if x.seq != prev.wrapping_add(1) {
            return fail(
                format!("seq {} after {prev}", prev.wrapping_add(1)),
                format!("seq {}", x.seq),
            );
        }
        prev = x.seq;
    }
    pass(format!("seq {} → 65535 → 0 → {prev}", first.seq))
}

fn heartbeat_running(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let last = s.last_tick;
    s.send(
        id,
        &Message::Heartbeat {
            state: ModuleState::Running,
        },
    )?;
    let (f, before) = s.wait_for(
        "a SAMPLE after HEARTBEAT RUNNING",
        s.opts.frame_timeout,
        is_sample,
    )?;
    let stray = not_samples(&before);
    if !stray.is_empty() {
        return fail("only SAMPLEs", show_all(&stray));
    }
    let first = sample_of(&f);
    if let Some(t) = last {
        if first.command_tick != t {
            return fail(
                format!("command_tick {t}, the last COMMAND applied"),
                format!("tick {}", first.command_tick),
            );
        }
    }
    let c = s.lockstep(PAST_WATCHDOG, Feed::Heartbeat(1))?;
    if let Some(d) = c.watchdog {
        return fail(
            "HEARTBEAT RUNNING feeding the watchdog",
            format!(
                "FAULT WATCHDOG detail {d} after {} samples",
                c.samples.len()
            ),
        );
    }
    pass(format!(
        "stream started, {} samples on heartbeats alone",
        c.samples.len() + 1
    ))
}

fn heartbeat_feeds(s: &mut Session<'_>) -> Step<Verdict> {
    let (tick, _) = s.start_stream()?;
    let mut n = 0;
    for state in [0u8, 2] {
        let c = s.lockstep(PAST_WATCHDOG, Feed::Heartbeat(state))?;
        let name = if state == 0 { "IDLE" } else { "FAULT" };
        if let Some(d) = c.watchdog {
            return fail(
                format!("HEARTBEAT {name} feeding the watchdog"),
                format!(
                    "FAULT WATCHDOG detail {d} after {} samples",
                    c.samples.len()
                ),
            );
        }
        if let Some(x) = c.samples.iter().find(|x| x.command_tick != tick) {
            return fail(
                format!("HEARTBEAT {name} changing nothing (tick {tick})"),
                format!("SAMPLE seq {} tick {}", x.seq, x.command_tick),
            );
        }
        n += c.samples.len();
    }
    pass(format!(
        "{n} samples on HEARTBEAT IDLE, then FAULT; no watchdog"
    ))
}

fn heartbeat_reserved_state(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    let mut bytes = good_frame(kind::HEARTBEAT, id, &[3]);
    bytes.extend(good_frame(kind::HEARTBEAT, id, &[200]));
    s.raw(&bytes)?;
    let seen = s.quiet_for(4 * s.period_us())?;
    if !seen.is_empty() {
        return fail(
            "HEARTBEAT 3 and 200 taken as IDLE: no BAD_FRAME, no stream",
            show_all(&seen),
        );
    }
    s.start_stream()?;
    let c = s.lockstep(PAST_WATCHDOG, Feed::Heartbeat(3))?;
    if let Some(d) = c.watchdog {
        return fail(
            "HEARTBEAT 3 feeding the watchdog, as IDLE does",
            format!(
                "FAULT WATCHDOG detail {d} after {} samples",
                c.samples.len()
            ),
        );
    }
    pass(format!(
        "states 3, 200: no stream, no BAD_FRAME; {} samples fed by state 3",
        c.samples.len()
    ))
}

fn watchdog(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    s.start_stream()?;
    let c = s.lockstep(5, Feed::Command)?;
    if let Some(d) = c.watchdog {
        return fail(
            "no watchdog while fed",
            format!("FAULT WATCHDOG detail {d}"),
        );
    }
    // The last COMMAND, at value 0: the watchdog arms whatever the motor output.
    let tick = s.tick();
    let mut bytes = wire(id, &s.command(tick, s.mode()));
    let (t_cmd, early) = if s.has_sync() {
        bytes.extend(wire(id, &Message::TimeSync { token: 0x0DD0_0001 }));
        s.raw(&bytes)?;
        let (t, early) = s.sync_reply(0x0DD0_0001)?;
        (Some(t), early)
    } else {
        s.raw(&bytes)?;
        (None, Vec::new())
    };
    s.last_tick = Some(tick);
    let is_watchdog = |f: &Frame| {
        matches!(
            f.message,
            Message::Fault {
                code: FaultCode::Watchdog,
                ..
            }
        )
    };
    // A module that answers the TIME_SYNC late may have fired before its reply.
    let (f, before) = match early.iter().position(is_watchdog) {
        Some(i) => (early[i], early[..i].to_vec()),
        None => s.wait_for(
            "FAULT WATCHDOG after 100 ms without COMMAND or HEARTBEAT",
            s.opts.frame_timeout + crate::link::WATCHDOG,
            is_watchdog,
        )?,
    };
    let Message::Fault { detail, .. } = f.message else {
        return fail("FAULT WATCHDOG", show(&f));
    };
    let stray = not_samples(&before);
    if !stray.is_empty() {
        return fail("only SAMPLEs before the watchdog", show_all(&stray));
    }
    if !WATCHDOG_DETAIL_MS.contains(&detail) {
        return fail(
            "detail = the silence in ms, 100…110",
            format!("detail {detail}"),
        );
    }
    let mut fired = String::new();
    if let Some(t_cmd) = t_cmd {
        let (t_after, _) = s.module_time()?;
        let silence = t_after.wrapping_sub(t_cmd);
        if silence < 100_000 {
            return fail(
                "no watchdog before 100 ms of silence",
                format!("fired within {} of the last COMMAND", ms(silence)),
            );
        }
        fired = format!(", read {} after the COMMAND", ms(silence));
    }
    let seen = s.quiet_for(4 * s.period_us())?;
    if !seen.is_empty() {
        return fail("the stream ended at the watchdog", show_all(&seen));
    }
    pass(format!(
        "at value 0: FAULT WATCHDOG detail {detail}{fired}, stream ended"
    ))
}

fn stop_all(s: &mut Session<'_>, to: u8) -> Step<Verdict> {
    s.start_stream()?;
    let c = s.lockstep(5, Feed::Command)?;
    if let Some(d) = c.watchdog {
        return fail(
            "no watchdog while fed",
            format!("FAULT WATCHDOG detail {d}"),
        );
    }
    let Some(last) = c.samples.last().copied() else {
        return fail("SAMPLEs", "none");
    };
    let mut bytes = wire(to, &Message::StopAll);
    if !s.has_sync() {
        s.raw(&bytes)?;
        let seen = s.quiet_for(150_000)?;
        // Up to two SAMPLEs may have been in flight.
        if !not_samples(&seen).is_empty() || seen.len() > 2 {
            return fail("the stream ended at STOP_ALL", show_all(&seen));
        }
        return pass("stream ended (judged by wall time: no time sync)");
    }
    let id = s.id();
    bytes.extend(wire(id, &Message::TimeSync { token: 0x0DD0_0002 }));
    s.raw(&bytes)?;
    let (t_stop, in_flight) = s.sync_reply(0x0DD0_0002)?;
    for f in &in_flight {
        match f.message {
            // Stamped at or before the module handled the TIME_SYNC after the STOP_ALL.
            Message::Sample(x) if t_stop.wrapping_sub(x.module_time_us) <= u32::MAX / 2 => {}
            Message::Sample(_) => {
                return fail(
                    format!("no SAMPLE stamped after the STOP_ALL (handled by {t_stop} µs)"),
                    show(f),
                )
            }
            _ => return fail("only SAMPLEs in flight", show(f)),
        }
    }
    // Past the watchdog: neither samples nor a watchdog fault (STOP_ALL disarms it).
    let seen = s.quiet_for(150_000)?;
    if !seen.is_empty() {
        return fail(
            "no SAMPLE and no FAULT for 150 ms after STOP_ALL",
            show_all(&seen),
        );
    }
    pass(format!(
        "stream ended after seq {}; quiet for 150 ms, no watchdog",
        last.seq
    ))
}

fn stop_all_addressed(s: &mut Session<'_>) -> Step<Verdict> {
    let id = s.id();
    stop_all(s, id)
}

fn stop_all_broadcast(s: &mut Session<'_>) -> Step<Verdict> {
    stop_all(s, BROADCAST)
}

fn stream_restart(s: &mut Session<'_>) -> Step<Verdict> {
    let (_, a) = s.start_stream()?;
    let c = s.lockstep(3, Feed::Command)?;
    let mut last = c.samples.last().copied().unwrap_or(a);
    let id = s.id();
    s.send(id, &Message::StopAll)?;
    // SAMPLEs in flight when the STOP_ALL arrived count as sent.
    for f in s.fence()? {
        if let Message::Sample(x) = f.message {
            last = x;
        }
    }
    let (tick, b) = s.start_stream()?;
    if b.seq != last.seq.wrapping_add(1) {
        return fail(
            format!(
                "seq {} after a stop (it goes on, +1 per sample)",
                last.seq.wrapping_add(1)
            ),
            format!("seq {}", b.seq),
        );
    }
    if b.command_tick != tick {
        return fail(
            format!("the new stream's first SAMPLE carrying tick {tick}"),
            format!("tick {}", b.command_tick),
        );
    }
    pass(format!(
        "restarted by COMMAND, seq {} → {}",
        last.seq, b.seq
    ))
}
