//! The tick thread of a session at the terminal: rig's one [`TickLoop`], driven by what the
//! person asks for ([`Control`]), telling the screen what happened ([`Update`]).
//!
//! The loop runs on its own thread at the config's tick; the screen runs on another. Between
//! them only channels: controls come in through an unbounded channel read without waiting before
//! each tick; currents go out every few ticks and the state every 100 ms through a bounded
//! channel that drops (and counts) when the screen is behind; notes go out unbounded. Files are
//! created by the screen's thread and finished by a finisher thread, so the tick thread does no
//! file I/O: it only attaches and detaches recordings.

use std::panic::AssertUnwindSafe;
use std::sync::mpsc::{self, Receiver, Sender, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::Duration;

use rig_daq::command::{Commander, TickContext, WheelCommand};
use rig_daq::config::RigConfig;
use rig_daq::daemon::{
    DaemonError, RecordOptions, RecordSummary, Recording, RecordingMaker, Rig, StopCause, TickLoop,
    TickOutcome,
};
use rig_daq::sample::{BodyState, Quantity, Sample};
use rig_daq::timesync::ClockEstimate;
use rig_hil::lockstep::{OpenLoop, Replay};

use crate::update::{Chunk, Link, Motors, Status, Timing, Update};

/// Ticks per chunk of currents sent to the screen (20 ms at 5 ms).
const CHUNK_TICKS: usize = 4;
/// Status updates per second.
const STATUS_PER_S: f64 = 10.0;
/// Chunks and statuses the screen may lag behind before they are dropped (about 2 s).
const QUEUE: usize = 128;

/// What the person asks the tick thread for.
#[derive(Debug)]
pub enum Control {
    /// Record into this recording from the next tick.
    StartRecording(Recording),
    /// Stop recording (the file is finished on the finisher thread).
    StopRecording,
    /// Write a mark into the recording at the next tick.
    Mark,
    /// Start the HIL replay at tick `first_tick`, recording into `recording` (whose metadata
    /// names the moves from that tick).
    StartHil {
        /// The replay.
        replay: Box<Replay>,
        /// The loop's tick of the replay's tick 0.
        first_tick: u64,
        /// Its recording.
        recording: Recording,
    },
    /// Drive the config's `[command]` profile, open loop.
    Drive,
    /// Stop every motor now (and any HIL run).
    StopAll,
    /// End the session: stop every motor, finish the recording.
    Quit,
}

/// The screen's side of a running session.
pub struct Session {
    control: Sender<Control>,
    updates: Receiver<Update>,
    notes: Receiver<Update>,
    maker: RecordingMaker,
    thread: Option<JoinHandle<Result<RecordSummary, DaemonError>>>,
}

impl Session {
    /// Open the tick loop of `config` on `rig` on a thread of its own (SCHED_FIFO asked for
    /// there when `options.realtime`), with `open_loop` as the `d` profile. Returns once the
    /// loop is open: the ticks run from then on, with every motor stopped.
    pub fn spawn(
        config: &RigConfig,
        rig: Rig,
        mut options: RecordOptions,
        open_loop: Option<OpenLoop>,
    ) -> Result<Session, DaemonError> {
        options.start_idle = true;
        let (control_tx, control_rx) = mpsc::channel();
        let (update_tx, updates) = mpsc::sync_channel(QUEUE);
        let (note_tx, notes) = mpsc::channel();
        let (opened_tx, opened_rx) = mpsc::sync_channel(1);
        let (finish_tx, finish_rx) = mpsc::channel::<Recording>();
        {
            let notes = note_tx.clone();
            std::thread::Builder::new()
                .name("rig-tui-finish".into())
                .spawn(move || finisher(finish_rx, notes))
                .map_err(|error| DaemonError::Setup {
                    what: "finisher thread",
                    error,
                })?;
        }
        let config = config.clone();
        let thread = std::thread::Builder::new()
            .name("rig-tick".into())
            .spawn(move || {
                let tick_loop = match TickLoop::open(&config, rig, options) {
                    Ok(t) => t,
                    Err(e) => {
                        let text = e.to_string();
                        let _ = opened_tx.send(Err(e));
                        return Err(DaemonError::Setup {
                            what: "tick loop",
                            error: std::io::Error::other(text),
                        });
                    }
                };
                let _ = opened_tx.send(Ok(tick_loop.recording_maker()));
                let period_s = config.period.as_secs_f64();
                let wheel_modules = config
                    .wheels
                    .iter()
                    .map(|w| config.module_of(w).map(|m| m.name.clone()))
                    .collect();
                let ticker = Ticker {
                    bench: Bench::new(tick_loop.wheels().len(), open_loop, config.period),
                    tick_loop,
                    control: control_rx,
                    updates: update_tx,
                    notes: note_tx,
                    finish: finish_tx,
                    status_every: ((1.0 / STATUS_PER_S / period_s).round() as u64).max(1),
                    chunk: Chunk::default(),
                    sample_times: SampleTimes::new(wheel_modules),
                    chunks_dropped: 0,
                    marks: 0,
                    acks: Vec::new(),
                };
                ticker.run()
            })
            .map_err(|error| DaemonError::Setup {
                what: "tick thread",
                error,
            })?;
        match opened_rx.recv() {
            Ok(Ok(maker)) => Ok(Session {
                control: control_tx,
                updates,
                notes,
                maker,
                thread: Some(thread),
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => Err(DaemonError::Setup {
                what: "tick thread",
                error: std::io::Error::other("the tick thread ended before the loop opened"),
            }),
        }
    }

    /// Makes recordings with the loop's session metadata (on the calling thread).
    pub fn maker(&self) -> &RecordingMaker {
        &self.maker
    }

    /// Ask the tick thread for something. False once it has ended.
    pub fn send(&self, control: Control) -> bool {
        self.control.send(control).is_ok()
    }

    /// Every update waiting, notes first (they are never dropped).
    pub fn drain(&self, out: &mut Vec<Update>) {
        out.extend(self.notes.try_iter());
        out.extend(self.updates.try_iter());
    }

    /// Wait for the tick thread to end (after [`Control::Quit`], a signal or a fault): the
    /// run's summary.
    pub fn join(mut self) -> Result<RecordSummary, DaemonError> {
        let _ = self.control.send(Control::Quit);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            _ => Err(DaemonError::Setup {
                what: "tick thread",
                error: std::io::Error::other("the tick thread panicked"),
            }),
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        // A session dropped without `join` (a panic on the screen's thread) still stops the
        // motors and finishes the file.
        if let Some(t) = self.thread.take() {
            let _ = self.control.send(Control::Quit);
            let _ = t.join();
        }
    }
}

/// Finish detached recordings, one after the other.
fn finisher(rx: Receiver<Recording>, notes: Sender<Update>) {
    for recording in rx {
        let path = recording.path().display().to_string();
        let result = recording.finish().map(|s| {
            let files: Vec<String> = s
                .files
                .iter()
                .map(|f| f.path.display().to_string())
                .collect();
            format!("{} samples in {}", s.samples(), files.join(", "))
        });
        let note = match &result {
            Ok(s) => format!("recording finished: {s}"),
            Err(e) => format!("recording {path} failed: {e}"),
        };
        let _ = notes.send(Update::Note(note));
        let _ = notes.send(Update::RecordingFinished(result.map_err(|e| e.to_string())));
    }
}

/// What to tell the screen after the next tick (it has the tick number then).
enum Ack {
    Mark(u64),
    StopAll,
    Drive,
}

struct Ticker {
    tick_loop: TickLoop,
    bench: Bench,
    control: Receiver<Control>,
    updates: SyncSender<Update>,
    notes: Sender<Update>,
    finish: Sender<Recording>,
    status_every: u64,
    chunk: Chunk,
    sample_times: SampleTimes,
    chunks_dropped: u64,
    marks: u64,
    acks: Vec<Ack>,
}

impl Ticker {
    fn run(mut self) -> Result<RecordSummary, DaemonError> {
        let ran = std::panic::catch_unwind(AssertUnwindSafe(|| self.ticks()));
        if ran.is_err() {
            let _ = self.notes.send(Update::Note(
                "the tick thread panicked: stopping every motor, finishing the file".into(),
            ));
        }
        let summary = self.tick_loop.finish();
        let _ = self.notes.send(Update::Ended(match &summary {
            Ok(s) => s.stop.to_string(),
            Err(e) => format!("finishing failed: {e}"),
        }));
        summary
    }

    fn note(&self, text: String) {
        let _ = self.notes.send(Update::Note(text));
    }

    fn ticks(&mut self) {
        loop {
            while let Ok(c) = self.control.try_recv() {
                self.handle(c);
            }
            match self.tick_loop.tick(&mut self.bench) {
                TickOutcome::Continue => {}
                TickOutcome::Stopped(cause) => {
                    if cause.is_fault() {
                        self.note(format!("stopped every motor: {cause}"));
                    }
                    return;
                }
            }
            self.after_tick();
        }
    }

    fn handle(&mut self, c: Control) {
        let next = self.bench.last.index + u64::from(self.bench.ran);
        match c {
            Control::StartRecording(r) => self.attach(r, next),
            Control::StopRecording => match self.tick_loop.detach_recording() {
                Some(r) => {
                    let _ = self.finish.send(r);
                }
                None => self.note("not recording".into()),
            },
            Control::Mark => {
                self.marks += 1;
                if self.tick_loop.is_recording() {
                    self.tick_loop.event("mark", format!("mark {}", self.marks));
                    self.acks.push(Ack::Mark(self.marks));
                } else {
                    self.note(format!(
                        "mark {} not written: not recording (r starts a recording)",
                        self.marks
                    ));
                }
            }
            Control::StartHil {
                replay,
                first_tick,
                recording,
            } => {
                if let Some(r) = self.tick_loop.detach_recording() {
                    let _ = self.finish.send(r);
                }
                self.attach(recording, next);
                if next > first_tick {
                    self.note(format!(
                        "the HIL run starts {} ticks late: its moves in the file are early by that",
                        next - first_tick
                    ));
                }
                self.tick_loop
                    .event("hil", format!("{} from tick {first_tick}", replay.origin));
                self.bench.mode = Mode::Hil {
                    replay,
                    first_tick: first_tick.max(next),
                };
            }
            Control::Drive => {
                if self.bench.open_loop.is_none() {
                    self.note(
                        "no [command] profile to drive (it needs [rig] configuration)".into(),
                    );
                    return;
                }
                self.abort_hil("driving the profile instead");
                self.bench.mode = Mode::Drive { first_tick: next };
                self.acks.push(Ack::Drive);
            }
            Control::StopAll => {
                self.abort_hil("stopped from the terminal");
                self.bench.mode = Mode::Stopped;
                self.tick_loop
                    .event("stop", "every motor stopped from the terminal");
                self.acks.push(Ack::StopAll);
            }
            Control::Quit => self.tick_loop.request_stop(StopCause::Requested),
        }
    }

    fn attach(&mut self, r: Recording, next: u64) {
        let file = r.path().to_path_buf();
        match self.tick_loop.attach_recording(r) {
            Ok(()) => {
                let _ = self.notes.send(Update::RecordingStarted {
                    tick: next,
                    file: file.clone(),
                });
                self.note(format!(
                    "recording into {} from tick {next}",
                    file.display()
                ));
            }
            Err(r) => {
                self.note("already recording".into());
                let _ = self.finish.send(*r);
            }
        }
    }

    fn abort_hil(&mut self, why: &str) {
        if let Mode::Hil { replay, .. } = &self.bench.mode {
            self.note(format!("HIL run of {} aborted: {why}", replay.origin));
            self.tick_loop.event("hil", format!("aborted: {why}"));
        }
    }

    fn after_tick(&mut self) {
        let cx = self.bench.last;
        for ack in self.acks.drain(..) {
            let text = match ack {
                Ack::Mark(n) => format!("mark {n} written at tick {}", cx.index),
                Ack::StopAll => format!(
                    "STOP ALL: every motor commanded to stop at tick {} ({} wheels)",
                    cx.index,
                    self.bench.simulated_a.len()
                ),
                Ack::Drive => format!("driving the [command] profile from tick {}", cx.index),
            };
            let _ = self.notes.send(Update::Note(text));
        }
        if self.bench.hil_done {
            self.bench.hil_done = false;
            self.bench.mode = Mode::Stopped;
            self.note(format!("HIL run finished at tick {}: motors stopped, file finishing (rig analyze compares)", cx.index));
            if let Some(r) = self.tick_loop.detach_recording() {
                let _ = self.finish.send(r);
            }
        }
        if cx.index.is_multiple_of(self.status_every) || !self.sample_times.ready {
            self.sample_times.refresh(&self.tick_loop);
        }
        self.sample_times.saw_tick(&cx);
        let c = &mut self.chunk;
        c.ticks.push(cx.index);
        c.t_s.push(cx.t.as_secs_f64());
        for (i, latest) in self.tick_loop.latest().iter().enumerate() {
            let this_tick = latest.filter(|s| s.tick == cx.index);
            c.measured_a.push(this_tick.map_or(f64::NAN, |s| s.value));
            c.measured_t_s
                .push(this_tick.map_or(f64::NAN, |s| self.sample_times.of(i, &s)));
            c.simulated_a
                .push(self.bench.simulated_a.get(i).copied().unwrap_or(f64::NAN));
        }
        if c.len() >= CHUNK_TICKS {
            let chunk = std::mem::take(&mut self.chunk);
            self.push(Update::Chunk(chunk));
        }
        if cx.index.is_multiple_of(self.status_every) {
            let status = self.status(&cx);
            self.push(Update::Status(status));
        }
    }

    fn push(&mut self, update: Update) {
        match self.updates.try_send(update) {
            Ok(()) | Err(TrySendError::Disconnected(_)) => {}
            Err(TrySendError::Full(_)) => self.chunks_dropped += 1,
        }
    }

    fn status(&self, cx: &TickContext) -> Status {
        let tl = &self.tick_loop;
        let clocks = tl.link_clocks();
        Status {
            tick: cx.index,
            t_s: cx.t.as_secs_f64(),
            timing: Timing::from(&tl.scheduler().stats()),
            dropped: tl.drops().total(),
            links: tl
                .link_health()
                .into_iter()
                .map(|(name, health)| Link {
                    clock: clocks.iter().find(|c| c.0 == name).map(|c| c.1),
                    name,
                    health,
                })
                .collect(),
            file: tl.current_file(),
            motors: self.bench.motors(cx),
            chunks_dropped: self.chunks_dropped,
        }
    }
}

/// When each wheel's samples were taken, on the tick times' scale (`TickContext::t`): a module's
/// sample through its clock estimate (as the analysis places it), any other at its host time.
struct SampleTimes {
    /// Per wheel (config order), the module whose clock stamps its samples.
    modules: Vec<Option<String>>,
    /// Per wheel, that module's clock estimate, refreshed with each status.
    clocks: Vec<Option<ClockEstimate>>,
    /// The clock's time of the loop's first deadline (`t` = 0), s: the least of a tick's wake-up
    /// time less its `t` so far, so a late wake-up does not move it.
    epoch_s: f64,
    /// The clocks were read once.
    ready: bool,
}

impl SampleTimes {
    fn new(modules: Vec<Option<String>>) -> SampleTimes {
        let clocks = vec![None; modules.len()];
        SampleTimes {
            modules,
            clocks,
            epoch_s: f64::INFINITY,
            ready: false,
        }
    }

    fn refresh(&mut self, tick_loop: &TickLoop) {
        let clocks = tick_loop.link_clocks();
        for (slot, module) in self.clocks.iter_mut().zip(&self.modules) {
            *slot = module
                .as_ref()
                .and_then(|m| clocks.iter().find(|c| &c.0 == m))
                .map(|c| c.1);
        }
        self.ready = true;
    }

    fn saw_tick(&mut self, cx: &TickContext) {
        self.epoch_s = self
            .epoch_s
            .min(cx.host_time.as_secs_f64() - cx.t.as_secs_f64());
    }

    /// When wheel `i`'s sample `s` was taken, s on the tick times' scale.
    fn of(&self, i: usize, s: &Sample) -> f64 {
        let clock = self.clocks.get(i).copied().flatten();
        let taken = s
            .device_time_us
            .zip(clock)
            .and_then(|(us, c)| c.host_time_of(us))
            .unwrap_or(s.host_time);
        taken.as_secs_f64() - self.epoch_s
    }
}

/// What the bench commands.
enum Mode {
    Stopped,
    Drive {
        first_tick: u64,
    },
    Hil {
        replay: Box<Replay>,
        first_tick: u64,
    },
}

/// The [`Commander`] of a session at the terminal: every motor stopped, the open-loop profile,
/// or a HIL replay from a tick on; it keeps the tick's simulated currents for the screen.
struct Bench {
    mode: Mode,
    open_loop: Option<OpenLoop>,
    last: TickContext,
    ran: bool,
    simulated_a: Vec<f64>,
    hil_done: bool,
    period: Duration,
}

impl Bench {
    fn new(wheels: usize, open_loop: Option<OpenLoop>, period: Duration) -> Bench {
        Bench {
            period,
            mode: Mode::Stopped,
            open_loop,
            last: TickContext {
                index: 0,
                t: Duration::ZERO,
                host_time: Duration::ZERO,
            },
            ran: false,
            simulated_a: vec![f64::NAN; wheels],
            hil_done: false,
        }
    }

    /// `cx` as seen from a start at `first_tick` (its index and time from there; a tick's
    /// deadline is its index × the period).
    fn shifted(cx: &TickContext, first_tick: u64, period: Duration) -> TickContext {
        let k = cx.index - first_tick;
        TickContext {
            index: k,
            t: cx
                .t
                .saturating_sub(period * u32::try_from(first_tick).unwrap_or(u32::MAX)),
            host_time: cx.host_time,
        }
    }

    fn motors(&self, cx: &TickContext) -> Motors {
        match &self.mode {
            Mode::Stopped => Motors::Stopped,
            Mode::Drive { .. } => Motors::Driving,
            Mode::Hil { replay, first_tick } => Motors::Hil {
                origin: replay.origin.clone(),
                first_tick: *first_tick,
                ticks: replay.len() as u64,
                current: self.describe(cx).unwrap_or_default(),
            },
        }
    }
}

impl Commander for Bench {
    fn command(&mut self, cx: &TickContext, out: &mut [WheelCommand], extra: &mut Vec<Sample>) {
        self.last = *cx;
        self.ran = true;
        self.simulated_a.fill(f64::NAN);
        let period = self.period;
        match &mut self.mode {
            Mode::Stopped => out.fill(WheelCommand::Stop),
            Mode::Drive { first_tick } => match &mut self.open_loop {
                Some(ol) if cx.index >= *first_tick => {
                    ol.command(&Self::shifted(cx, *first_tick, period), out, extra)
                }
                _ => out.fill(WheelCommand::Stop),
            },
            Mode::Hil { replay, first_tick } => {
                if cx.index < *first_tick {
                    out.fill(WheelCommand::Stop);
                    return;
                }
                let rel = Self::shifted(cx, *first_tick, period);
                let before = extra.len();
                replay.command(&rel, out, extra);
                for s in &mut extra[before..] {
                    // Stamped with the loop's tick, beside the measured current of that tick.
                    s.tick = cx.index;
                    if s.topic.quantity == Quantity::Simulated {
                        if let Some(i) = replay.wheels.iter().position(|&w| w == s.topic.wheel) {
                            self.simulated_a[i] = s.value;
                        }
                    }
                }
                if replay.finished(&rel) {
                    self.hil_done = true;
                }
            }
        }
    }

    fn describe(&self, cx: &TickContext) -> Option<String> {
        match &self.mode {
            Mode::Stopped => Some("motors stopped".into()),
            Mode::Drive { .. } => Some("driving the [command] profile".into()),
            Mode::Hil { replay, first_tick } if cx.index >= *first_tick => {
                replay.describe(&Self::shifted(cx, *first_tick, self.period))
            }
            Mode::Hil { .. } => Some("HIL run about to start".into()),
        }
    }

    fn body(&self, cx: &TickContext) -> Option<BodyState> {
        match &self.mode {
            Mode::Hil { replay, first_tick } if cx.index >= *first_tick => {
                // The replay's tick k is the loop's tick first_tick + k: stamped with the loop's.
                let mut b = replay.body(&Self::shifted(cx, *first_tick, self.period))?;
                b.tick = cx.index;
                b.host_time = cx.host_time;
                Some(b)
            }
            _ => None,
        }
    }
}
