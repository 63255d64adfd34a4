//! The one tick loop: open → tick → finish, driven by every caller (see the module docs above).
//!
//! Inside a tick, in this order: wait for the deadline; ask the [`Commander`] for every wheel's
//! command; send every drive module its command (all of them before any poll, so every module
//! gets tick k's command at the same point of the tick); poll every source; check the safety
//! limits; hand the batch to the sink. Stopping is one place too: [`TickLoop::finish`] stops
//! every motor before it touches the file, whatever ended the run.

use std::path::PathBuf;
use std::time::Duration;

use rig_clock::Clock;

use super::recording::{Recording, RecordingMaker};
use super::sink::Sink;
use super::summary::{Drops, GapKind, LinkGap, RecordSummary, StopCause};
use super::writer::{Batch, Handoff};
use super::{recover_unfinished, DaemonError, RecordOptions, Rig};
use super::{Recovered, SNAPSHOTS_PER_S, STATS_EVERY_S};
use crate::command::{Commander, TickContext, WheelCommand};
use crate::config::RigConfig;
use crate::recorder::schema::LinkHealth;
use crate::sample::{BodyState, Quantity, Sample, Topic};
use crate::scheduler::{Scheduler, SchedulerOptions, Tick};
use crate::source::SourceError;
use crate::stream::{Message, PairedEnergy, Publisher, Snapshot, StreamServer, WheelSnapshot};

/// Ticks without a current from a sensor that had been answering before a HIL run (with
/// `stop_on_fault`) stops: 100 ms at 5 ms, long enough for a module's frame to be lost twice.
const SILENT_TICKS: u64 = 20;

/// One wheel's figures for the live stream.
#[derive(Clone, Copy, Debug, Default)]
struct WheelEnergy {
    /// Energy of every measured current so far, J.
    measured_j: f64,
    /// Measured and simulated energy over the ticks with both, once there is one.
    paired: Option<PairedEnergy>,
    /// The latest simulated current, A.
    simulated_a: Option<f64>,
    /// This tick's measured and simulated current, while the tick is counted.
    this_tick: (Option<f64>, Option<f64>),
}

/// What [`TickLoop::tick`] did.
#[derive(Clone, Debug, PartialEq)]
pub enum TickOutcome {
    /// A tick ran; call again.
    Continue,
    /// The run is over (the cause is in the summary); call [`TickLoop::finish`].
    Stopped(StopCause),
}

/// The tick loop of one recording. See the module docs.
pub struct TickLoop {
    config: RigConfig,
    rig: Rig,
    options: RecordOptions,
    clock: Clock,
    virtual_time: bool,
    path: PathBuf,
    recovered: Vec<Recovered>,
    stream: Option<StreamServer>,
    publisher: Option<Publisher>,
    writer: Option<Sink>,
    /// No recording by choice ([`RecordOptions::start_idle`], [`TickLoop::detach_recording`]):
    /// the ticks run and nothing is written.
    idle: bool,
    /// The sample buffer of an idle tick, reused.
    spare: Vec<Sample>,
    maker: RecordingMaker,
    scheduler: Scheduler,
    stats_every: u64,
    snapshot_every: u64,
    total_ticks: Option<u64>,
    polled_per_tick: u64,
    wheel_numbers: Vec<u32>,
    commands: Vec<WheelCommand>,
    drops: Drops,
    samples_sent: u64,
    latest: Vec<Option<Sample>>,
    /// Per wheel, its energies so far and its latest simulated current (for the live stream).
    energy: Vec<WheelEnergy>,
    /// Per wheel, the tick of its last current sample.
    last_current_tick: Vec<Option<u64>>,
    calibrated_span: Vec<Option<(f64, f64)>>,
    outside: Vec<u64>,
    start: Duration,
    last_tick: u64,
    ran_any: bool,
    stop: Option<StopCause>,
    /// Events for the next batch (`kind`, `text`).
    events: Vec<(String, String)>,
    /// The commander's description at the last tick, to log a line when it changes.
    last_described: Option<String>,
    /// Thread CPU time at the first tick.
    cpu_start: Option<Duration>,
    /// Per source: whether its command or poll failed this tick.
    failed: Vec<bool>,
    /// Per source: since when (tick, host time) its link is down.
    down: Vec<Option<(u64, Duration, GapKind)>>,
    /// Per source: the latest tick a sample of this tick's poll carries (a sample that arrived
    /// after the deadline carries the next tick, so a link lost in the same poll is down only
    /// from the tick after that).
    polled_up_to: Vec<Option<u64>>,
    /// Links that were down and came back.
    link_gaps: Vec<LinkGap>,
    /// The tick and timing the last statistics (timing, health, clock) went out with.
    stats_sent: Option<(u64, crate::scheduler::TimingStats)>,
    /// A tick the scheduler handed out that did not run, because the run stopped while waiting
    /// for it: its wait is in the closing statistics, which therefore carry its number (not the
    /// last tick run's, which a statistics tick may already have written).
    unrun_tick: Option<u64>,
}

/// One line for a source's failure: a warning the first time, then quiet while it stays down
/// (a vanished port would otherwise log 200 lines a second).
fn report(first: bool, tick: u64, e: &SourceError) {
    if first {
        tracing::warn!("tick {tick}: {e}");
    } else {
        tracing::debug!("tick {tick}: {e}");
    }
}

impl TickLoop {
    /// Make the output folder (salvaging what a killed recording left there), serve the live
    /// stream, create the first file and the scheduler: tick 0 is due one period after this.
    pub fn open(
        config: &RigConfig,
        rig: Rig,
        options: RecordOptions,
    ) -> Result<TickLoop, DaemonError> {
        let virtual_time = rig.clock.is_virtual();
        if virtual_time && options.duration.is_none() {
            return Err(DaemonError::VirtualTimeNeedsDuration);
        }
        let out_dir = options
            .out_dir
            .clone()
            .unwrap_or_else(|| config.output_dir.clone());
        let recovered = if options.no_output {
            Vec::new()
        } else {
            std::fs::create_dir_all(&out_dir).map_err(|error| DaemonError::OutputDir {
                path: out_dir.clone(),
                error,
            })?;
            recover_unfinished(&out_dir)?
        };
        // The stream first, before any file exists.
        let stream = if options.stream && config.stream.enabled {
            let socket = options
                .socket
                .clone()
                .or_else(|| config.stream.socket.clone())
                .unwrap_or_else(crate::stream::default_socket_path);
            // The recording matters more than watching it: a stream that cannot be served (a
            // folder others can enter, another recording on the socket) is logged, not fatal.
            match StreamServer::bind(&socket) {
                Ok(server) => {
                    tracing::info!(socket = %socket.display(), "live stream");
                    Some(server)
                }
                Err(e) => {
                    tracing::warn!("no live stream: {e}");
                    None
                }
            }
        } else {
            None
        };
        let clock = rig.clock.clone();
        let maker = RecordingMaker::new(config, &options, clock.clone(), virtual_time, out_dir);
        let (writer, path) = if options.start_idle || options.no_output {
            (None, PathBuf::new())
        } else {
            let recording = maker.create(options.file_name.as_deref(), &[], &[])?;
            let path = recording.path().to_path_buf();
            (Some(recording.sink), path)
        };
        let publisher = stream.as_ref().map(StreamServer::publisher);
        if options.realtime && !virtual_time {
            // After the other threads exist, so only the tick thread runs SCHED_FIFO.
            let grant = crate::scheduler::request_realtime(80);
            tracing::info!(?grant, "realtime");
        }
        // Made last: tick 0 is due one period from now.
        let scheduler_options = SchedulerOptions {
            wait: options.wait,
            start: None,
        };
        let scheduler = match Scheduler::new(clock.clone(), config.period, scheduler_options) {
            Ok(s) => s,
            Err(e) => {
                // Finish the (empty) file rather than leave it unfinished.
                if let Some(writer) = writer {
                    writer.finish()?;
                }
                return Err(e.into());
            }
        };
        let period_s = config.period.as_secs_f64();
        let n = config.wheels.len();
        // Per wheel, the calibrated currents its calibration file's points covered: a calibration
        // rises, so a value outside them is a raw current outside `valid_a`, extrapolated.
        let calibrated_span = config
            .wheels
            .iter()
            .map(|w| {
                let (lo, hi) = w.calibration_file.as_ref()?.valid_a?;
                Some((w.calibration.apply(lo), w.calibration.apply(hi)))
            })
            .collect();
        Ok(TickLoop {
            stats_every: ((STATS_EVERY_S / period_s).round() as u64).max(1),
            snapshot_every: ((1.0 / SNAPSHOTS_PER_S / period_s).round() as u64).max(1),
            total_ticks: options
                .duration
                .map(|d| (d.as_secs_f64() / period_s).round() as u64),
            polled_per_tick: rig
                .sources
                .iter()
                .map(|s| u64::from(s.source.samples_per_tick()))
                .sum(),
            wheel_numbers: config.wheels.iter().map(|w| w.n).collect(),
            commands: vec![WheelCommand::Stop; n],
            drops: Drops::default(),
            samples_sent: 0,
            latest: vec![None; n],
            energy: vec![WheelEnergy::default(); n],
            last_current_tick: vec![None; n],
            calibrated_span,
            outside: vec![0; n],
            start: clock.now(),
            last_tick: 0,
            ran_any: false,
            stop: None,
            events: Vec::new(),
            last_described: None,
            cpu_start: None,
            failed: vec![false; rig.sources.len()],
            down: vec![None; rig.sources.len()],
            polled_up_to: vec![None; rig.sources.len()],
            link_gaps: Vec::new(),
            stats_sent: None,
            unrun_tick: None,
            config: config.clone(),
            rig,
            options,
            clock,
            virtual_time,
            path,
            recovered,
            stream,
            publisher,
            idle: writer.is_none(),
            writer,
            spare: Vec::with_capacity(64),
            maker,
            scheduler,
        })
    }

    /// Makes recordings with this loop's session metadata, on another thread (see
    /// [`TickLoop::attach_recording`]).
    pub fn recording_maker(&self) -> RecordingMaker {
        self.maker.clone()
    }

    /// True while a recording is attached (always, unless the loop was opened with
    /// [`RecordOptions::start_idle`] or its recording was detached).
    pub fn is_recording(&self) -> bool {
        self.writer.is_some()
    }

    /// Record from the next tick into `recording` (made by [`TickLoop::recording_maker`] on
    /// another thread, so the tick thread does no file I/O). Hands it back when a recording is
    /// already attached, or the loop was opened with [`RecordOptions::no_output`].
    pub fn attach_recording(&mut self, recording: Recording) -> Result<(), Box<Recording>> {
        if self.writer.is_some() || self.options.no_output {
            return Err(Box::new(recording));
        }
        self.path = recording.path().to_path_buf();
        self.writer = Some(recording.sink);
        self.idle = false;
        Ok(())
    }

    /// Stop recording (the ticks go on): the recording's closing statistics and a `stop` event
    /// are queued, and the recording is handed over for the caller to finish on another thread
    /// ([`Recording::finish`]). `None` when nothing was recording.
    pub fn detach_recording(&mut self) -> Option<Recording> {
        let mut sink = self.writer.take()?;
        self.idle = true;
        let mut events = std::mem::take(&mut self.events);
        events.push(("stop".into(), "recording stopped".into()));
        // Losing this to a full queue would only lose statistics.
        let _ = sink.send(Batch {
            tick: self.last_tick,
            samples: Vec::new(),
            gap: None,
            timing: Some(self.scheduler.stats()),
            health: health(&self.rig),
            clock: clocks(&self.rig),
            events,
            body: None,
            closing: true,
        });
        Some(Recording {
            sink,
            path: std::mem::take(&mut self.path),
        })
    }

    /// The file being written now, if a recording is attached.
    pub fn current_file(&self) -> Option<PathBuf> {
        let w = self.writer.as_ref()?;
        Some(w.current_file().unwrap_or_else(|| self.path.clone()))
    }

    /// Samples lost so far, by cause (bus errors and sequence gaps as far as counted yet).
    pub fn drops(&self) -> Drops {
        self.drops
    }

    /// Each drive module's link counters now (name, counters).
    pub fn link_health(&self) -> Vec<(String, LinkHealth)> {
        health(&self.rig)
    }

    /// Each drive module's clock against the host's now (name, estimate).
    pub fn link_clocks(&self) -> Vec<(String, crate::timesync::ClockEstimate)> {
        clocks(&self.rig)
    }

    /// Each module's counters and clock for the live stream.
    fn link_snapshots(&self) -> Vec<crate::stream::LinkSnapshot> {
        let clocks = self.link_clocks();
        self.link_health()
            .into_iter()
            .map(|(name, health)| {
                let clock = clocks.iter().find(|(m, _)| *m == name).map(|(_, c)| *c);
                crate::stream::LinkSnapshot {
                    name,
                    health,
                    clock,
                }
            })
            .collect()
    }

    /// The wheel numbers, in the config's order: the slots of a commander's output.
    pub fn wheels(&self) -> &[u32] {
        &self.wheel_numbers
    }

    /// The scheduler (its statistics so far).
    pub fn scheduler(&self) -> &Scheduler {
        &self.scheduler
    }

    /// The scheduler, to change how it waits between ticks ([`Scheduler::set_wait`]; a
    /// benchmark interleaving wait methods in one run).
    pub fn scheduler_mut(&mut self) -> &mut Scheduler {
        &mut self.scheduler
    }

    /// The latest calibrated current sample per wheel (config order).
    pub fn latest(&self) -> &[Option<Sample>] {
        &self.latest
    }

    /// Record an event (`kind`, `text`) with the next tick's batch: a mark, a note.
    pub fn event(&mut self, kind: &str, text: impl Into<String>) {
        self.events.push((kind.to_string(), text.into()));
    }

    /// Ask the run to stop after this tick (a person pressed stop, a caller's own limit).
    pub fn request_stop(&mut self, cause: StopCause) {
        self.stop.get_or_insert(cause);
    }

    /// Run one tick with `commander`'s commands. Returns [`TickOutcome::Stopped`] once the run
    /// is over: the duration is reached, the commander has finished, a stop was asked for, the
    /// writer failed, or (with `stop_on_fault`) a safety limit tripped.
    pub fn tick(&mut self, commander: &mut dyn Commander) -> TickOutcome {
        if let Some(cause) = self.stop_cause_before() {
            return TickOutcome::Stopped(cause);
        }
        let tick = self.scheduler.wait_next();
        if self.total_ticks.is_some_and(|total| tick.index >= total) {
            self.unrun_tick = Some(tick.index);
            return TickOutcome::Stopped(self.stop.get_or_insert(StopCause::Duration).clone());
        }
        if let Some(cause) = self.stop_cause_before() {
            self.unrun_tick = Some(tick.index);
            return TickOutcome::Stopped(cause);
        }
        let woke = self.clock.now();
        if self.cpu_start.is_none() {
            self.cpu_start = crate::scheduler::thread_cpu_time();
        }
        self.last_tick = tick.index;
        self.ran_any = true;
        self.drops.missed_ticks += tick.missed_before * self.polled_per_tick;
        let t = tick.deadline.saturating_sub(self.start);
        let cx = TickContext {
            index: tick.index,
            t,
            host_time: woke,
        };
        let mut samples = match self.writer.as_mut() {
            Some(writer) => writer.buffer(),
            None if self.idle => std::mem::take(&mut self.spare),
            None => return TickOutcome::Stopped(StopCause::WriterFailed),
        };
        commander.command(&cx, &mut self.commands, &mut samples);
        let body = commander.body(&cx);
        if let Some(d) = commander.describe(&cx) {
            if self.last_described.as_deref() != Some(d.as_str()) {
                tracing::info!(tick = tick.index, "{d}");
                self.events.push(("move".into(), d.clone()));
                self.last_described = Some(d);
            }
        }
        self.send_commands(&tick, &mut samples);
        // A link that failed while commands went out: no polls (a vanished port's reconnect
        // would hold the tick), straight on to stopping every motor.
        if !self.stop.as_ref().is_some_and(StopCause::is_fault) {
            self.poll_sources(&tick, &mut samples);
        }
        self.track_links(&tick, woke);
        self.take_faults(&tick);
        self.check_currents(&tick, &samples);
        self.add_energy(&samples);
        if commander.finished(&cx) {
            self.stop.get_or_insert(StopCause::Finished);
        }
        self.hand_off(&tick, t, samples, body);
        self.scheduler.tick_done();
        TickOutcome::Continue
    }

    /// Why the run must stop before the next tick, if it must.
    fn stop_cause_before(&mut self) -> Option<StopCause> {
        let done = self
            .total_ticks
            .is_some_and(|total| self.ran_any && self.last_tick + 1 >= total);
        if done {
            self.stop.get_or_insert(StopCause::Duration);
        }
        if let Some(signal) = self.options.stop.signal() {
            self.stop.get_or_insert(StopCause::Signal(signal));
        } else if self.options.stop.is_raised() {
            self.stop.get_or_insert(StopCause::Requested);
        }
        if self.writer.as_ref().map_or(!self.idle, Sink::has_failed) {
            self.stop.get_or_insert(StopCause::WriterFailed);
        }
        self.stop.clone()
    }

    fn send_commands(&mut self, tick: &Tick, samples: &mut Vec<Sample>) {
        let now = self.clock.now();
        self.failed.iter_mut().for_each(|f| *f = false);
        for (i, rs) in self.rig.sources.iter_mut().enumerate() {
            let Some(position) = rs.drives else { continue };
            let command = self.commands[position];
            if let Err(e) = rs.source.command(tick, command) {
                report(self.down[i].is_none(), tick.index, &e);
                self.failed[i] = true;
                if self.options.stop_on_fault {
                    self.stop.get_or_insert(StopCause::LinkLost {
                        module: rs.source.name().to_string(),
                        detail: e.to_string(),
                    });
                }
            }
            let (value, raw, unit) = command.recorded();
            samples.push(Sample {
                topic: Topic::new(wheel_topic(self.wheel_numbers[position]), Quantity::Command),
                tick: tick.index,
                host_time: now,
                device_time_us: None,
                sequence: None,
                raw,
                value,
                unit,
            });
        }
    }

    fn poll_sources(&mut self, tick: &Tick, samples: &mut Vec<Sample>) {
        for (i, rs) in self.rig.sources.iter_mut().enumerate() {
            let before = samples.len();
            let polled = rs.source.poll(tick, samples);
            self.polled_up_to[i] = samples[before..].iter().map(|s| s.tick).max();
            if let Err(e) = polled {
                // A link that is down loses what its module streams, which the sequence
                // numbers count; its gap is recorded on its own (`track_links`).
                if rs.source.connected() {
                    self.drops.bus_errors += u64::from(rs.source.samples_per_tick().max(1));
                }
                report(self.down[i].is_none() && !self.failed[i], tick.index, &e);
                self.failed[i] = true;
                if self.options.stop_on_fault && matches!(e, SourceError::Link { .. }) {
                    self.stop.get_or_insert(StopCause::LinkLost {
                        module: rs.source.name().to_string(),
                        detail: e.to_string(),
                    });
                    // The other sources' samples of this tick are not worth a stalled stop.
                    break;
                }
            }
        }
    }

    /// Each fault a device reported is an event (`device_fault`); with `stop_on_fault` the first
    /// stops the run, since that wheel no longer follows its commands.
    fn take_faults(&mut self, tick: &Tick) {
        for rs in &mut self.rig.sources {
            while let Some(detail) = rs.source.take_fault() {
                let device = rs.source.name().to_string();
                tracing::warn!(tick = tick.index, "{device}: {detail}");
                self.events.push((
                    "device_fault".into(),
                    format!("{device}: {detail} (tick {})", tick.index),
                ));
                if self.options.stop_on_fault {
                    self.stop
                        .get_or_insert(StopCause::DeviceFault { device, detail });
                }
            }
        }
    }

    /// A link found down is an event (`link_lost`), and so is its return (`link_back`, with
    /// how long it was gone); the run goes on meanwhile, unless `stop_on_fault` stops it.
    fn track_links(&mut self, tick: &Tick, now: Duration) {
        for (i, rs) in self.rig.sources.iter().enumerate() {
            let up = !self.failed[i] && rs.source.connected();
            match (up, self.down[i]) {
                (false, None) => {
                    // Sources behind a link report its health; sensors on a bus do not.
                    let kind = if rs.source.health().is_some() {
                        GapKind::Link
                    } else {
                        GapKind::Readings
                    };
                    // The first tick without its samples.
                    let first = self.polled_up_to[i]
                        .map_or(tick.index, |t| tick.index.max(t.saturating_add(1)));
                    self.down[i] = Some((first, now, kind));
                    let name = rs.source.name();
                    self.events.push((
                        LinkGap::event_kinds(kind)[0].into(),
                        LinkGap::start_text(name, kind, first),
                    ));
                }
                (true, Some((first_tick, since, kind))) => {
                    self.down[i] = None;
                    let gap = LinkGap {
                        module: rs.source.name().to_string(),
                        kind,
                        first_tick,
                        ticks: tick.index.saturating_sub(first_tick),
                        duration: now.saturating_sub(since),
                        back: true,
                    };
                    tracing::warn!("{gap}; back at tick {}", tick.index);
                    self.events
                        .push((LinkGap::event_kinds(kind)[1].into(), gap.to_string()));
                    self.link_gaps.push(gap);
                }
                _ => {}
            }
        }
    }

    /// Latest values, calibration span, over-current and silent sensors.
    fn check_currents(&mut self, tick: &Tick, samples: &[Sample]) {
        for s in samples {
            if s.topic.quantity != Quantity::Current {
                continue;
            }
            let Some(i) = self
                .wheel_numbers
                .iter()
                .position(|&n| wheel_topic(n) == s.topic.wheel)
            else {
                continue;
            };
            self.latest[i] = Some(*s);
            self.last_current_tick[i] = Some(tick.index);
            if let Some((lo, hi)) = self.calibrated_span[i] {
                if !(lo..=hi).contains(&s.value) {
                    if self.outside[i] == 0 {
                        tracing::warn!(
                            "wheel {}: {:.3} A is outside the {lo:.3} … {hi:.3} A its \
                             calibration file covered (extrapolated; counted in the summary)",
                            self.wheel_numbers[i],
                            s.value
                        );
                    }
                    self.outside[i] += 1;
                }
            }
            if let Some(limit_a) = self.config.wheels[i].max_current_a {
                if s.value.abs() > limit_a {
                    self.stop.get_or_insert(StopCause::OverCurrent {
                        wheel: self.wheel_numbers[i],
                        current_a: s.value,
                        limit_a,
                    });
                }
            }
        }
        if self.options.stop_on_fault {
            for (i, last) in self.last_current_tick.iter().enumerate() {
                if let Some(last) = *last {
                    let silent = tick.index.saturating_sub(last);
                    if silent >= SILENT_TICKS {
                        self.stop.get_or_insert(StopCause::SensorSilent {
                            wheel: self.wheel_numbers[i],
                            ticks: silent,
                        });
                    }
                }
            }
        }
    }

    /// Each wheel's energy of this tick's samples: every measured current, and measured and
    /// simulated over the ticks that have both (the live stream's figures; the analysis of the
    /// file is what reports).
    fn add_energy(&mut self, samples: &[Sample]) {
        let joules_per_amp = self.config.supply_v * self.config.period.as_secs_f64();
        for e in &mut self.energy {
            e.this_tick = (None, None);
        }
        for s in samples {
            let is_current = match s.topic.quantity {
                Quantity::Current => true,
                Quantity::Simulated => false,
                _ => continue,
            };
            let Some(i) = self
                .wheel_numbers
                .iter()
                .position(|&n| wheel_topic(n) == s.topic.wheel)
            else {
                continue;
            };
            let e = &mut self.energy[i];
            if is_current {
                e.measured_j += s.value.abs() * joules_per_amp;
                e.this_tick.0 = Some(s.value);
            } else {
                e.simulated_a = Some(s.value);
                e.this_tick.1 = Some(s.value);
            }
        }
        for e in &mut self.energy {
            if let (Some(m), Some(s)) = e.this_tick {
                let p = e.paired.get_or_insert_with(PairedEnergy::default);
                p.measured_j += m.abs() * joules_per_amp;
                p.simulated_j += s.abs() * joules_per_amp;
            }
        }
    }

    fn hand_off(
        &mut self,
        tick: &Tick,
        t: Duration,
        samples: Vec<Sample>,
        body: Option<BodyState>,
    ) {
        // The last tick's statistics are `finish`'s, written once (after the motors stop).
        let last = self.stop.is_some()
            || self
                .total_ticks
                .is_some_and(|total| tick.index + 1 >= total);
        let stats_due = tick.index % self.stats_every == self.stats_every - 1 && !last;
        let timing = stats_due.then(|| self.scheduler.stats());
        if let Some(t) = timing {
            self.stats_sent = Some((tick.index, t));
        }
        let n_samples = samples.len() as u64;
        let batch = Batch {
            tick: tick.index,
            samples,
            gap: tick.gap(),
            timing,
            health: if stats_due {
                health(&self.rig)
            } else {
                Vec::new()
            },
            clock: if stats_due {
                clocks(&self.rig)
            } else {
                Vec::new()
            },
            events: std::mem::take(&mut self.events),
            body,
            closing: false,
        };
        let Some(writer) = self.writer.as_mut() else {
            // Idle: nothing is written (events included); the buffer is kept for the next tick.
            let mut samples = batch.samples;
            samples.clear();
            self.spare = samples;
            self.publish(tick, t);
            return;
        };
        match writer.send(batch) {
            Handoff::Queued => self.samples_sent += n_samples,
            Handoff::Dropped(n) => self.drops.behind += n as u64,
            Handoff::WriterGone => {
                self.stop.get_or_insert(StopCause::WriterFailed);
            }
        }
        if stats_due {
            let st = self.scheduler.stats();
            // A progress line every 10 s at info (journald), every second at debug.
            let every_10s = (tick.index / self.stats_every) % 10 == 9;
            let (tick_no, dropped) = (tick.index, self.drops.total());
            let p99_us = st.lateness_p99.as_micros() as u64;
            if every_10s {
                tracing::info!(
                    tick = tick_no,
                    samples = self.samples_sent,
                    dropped,
                    lateness_p99_us = p99_us,
                    missed_ticks = st.missed,
                    "progress"
                );
            } else {
                tracing::debug!(
                    tick = tick_no,
                    samples = self.samples_sent,
                    dropped,
                    lateness_p99_us = p99_us,
                    "progress"
                );
            }
        }
        self.publish(tick, t);
    }

    /// A snapshot to the live stream, several times a second.
    fn publish(&self, tick: &Tick, t: Duration) {
        if let Some(p) = &self.publisher {
            if tick.index.is_multiple_of(self.snapshot_every) {
                // The file now: a rotation moves it on.
                let file = self
                    .current_file()
                    .map(|f| f.display().to_string())
                    .unwrap_or_default();
                let st = self.scheduler.stats();
                p.publish(Message::Snapshot(Snapshot {
                    tick: tick.index,
                    t_s: t.as_secs_f64(),
                    samples: self.samples_sent,
                    dropped: self.drops.total(),
                    missed_ticks: st.missed,
                    lateness_p99_us: st.lateness_p99.as_secs_f64() * 1e6,
                    wheels: self
                        .wheel_numbers
                        .iter()
                        .zip(&self.latest)
                        .zip(&self.energy)
                        .map(|((&n, s), e)| WheelSnapshot {
                            n,
                            current_a: s.map_or(0.0, |s| s.value),
                            raw: s.map_or(0, |s| s.raw),
                            simulated_a: e.simulated_a,
                            energy_j: Some(e.measured_j),
                            paired_energy_j: e.paired,
                        })
                        .collect(),
                    file,
                    links: self.link_snapshots(),
                    supply_v: Some(self.config.supply_v),
                }));
            }
        }
    }

    /// Stop every motor, write the closing statistics and the stop's cause, finish the file(s)
    /// and say what was recorded.
    pub fn finish(mut self) -> Result<RecordSummary, DaemonError> {
        // Motors off before anything else.
        for rs in &mut self.rig.sources {
            if let Err(e) = rs.source.stop() {
                tracing::warn!("{}: stop: {e}", rs.source.name());
            }
        }
        let cpu = match (self.cpu_start, crate::scheduler::thread_cpu_time()) {
            (Some(a), Some(b)) => Some(b.saturating_sub(a)),
            _ => None,
        };
        let stop = self.stop.clone().unwrap_or(StopCause::Requested);
        if stop.is_fault() {
            tracing::error!("stopped every motor: {stop}");
        }
        let rig = &self.rig;
        self.drops.bus_errors += rig
            .sources
            .iter()
            .map(|s| s.source.failed_reads())
            .sum::<u64>();
        self.drops.sequence_gaps = rig
            .sources
            .iter()
            .filter_map(|s| s.source.health())
            .map(|h| h.dropped)
            .sum();
        let timing = self.scheduler.stats();
        let now = self.clock.now();
        for (i, down) in self.down.iter_mut().enumerate() {
            if let Some((first_tick, since, kind)) = down.take() {
                let gap = LinkGap {
                    module: self.rig.sources[i].source.name().to_string(),
                    kind,
                    first_tick,
                    ticks: (self.last_tick + 1).saturating_sub(first_tick),
                    duration: now.saturating_sub(since),
                    back: false,
                };
                self.events
                    .push((LinkGap::event_kinds(kind)[2].into(), gap.to_string()));
                self.link_gaps.push(gap);
            }
        }
        let mut events = std::mem::take(&mut self.events);
        events.push(("stop".into(), stop.to_string()));
        // Final statistics, so the file's last /daq/timing and health records match the summary;
        // once per tick: a run stopped from outside right after a statistics tick has them.
        let stats_tick = self.unrun_tick.unwrap_or(self.last_tick);
        let fresh = self.stats_sent != Some((stats_tick, timing)) || !self.ran_any;
        let final_batch = Batch {
            tick: stats_tick,
            samples: Vec::new(),
            gap: None,
            timing: fresh.then_some(timing),
            health: if fresh { health(rig) } else { Vec::new() },
            clock: if fresh { clocks(rig) } else { Vec::new() },
            events,
            body: None,
            closing: true,
        };
        let clocks = clocks(rig);
        let file_summary = match self.writer.take() {
            Some(mut writer) => {
                // Losing this to a full queue would only lose statistics the summary line repeats.
                let _ = writer.send(final_batch);
                writer.finish()?
            }
            // Idle at the end: no file to finish.
            None if self.idle => crate::recorder::Summary::default(),
            None => {
                return Err(DaemonError::Setup {
                    what: "recorder",
                    error: std::io::Error::other("the recorder is gone"),
                })
            }
        };
        let ticks = if self.ran_any { self.last_tick + 1 } else { 0 };
        let summary = RecordSummary {
            files: file_summary.files.iter().map(|f| f.path.clone()).collect(),
            samples: file_summary.samples(),
            ticks,
            duration: self.config.period * u32::try_from(ticks).unwrap_or(u32::MAX),
            drops: self.drops,
            timing,
            signal: self.options.stop.signal(),
            recovered: std::mem::take(&mut self.recovered),
            virtual_time: self.virtual_time,
            clocks,
            outside_calibration: self
                .wheel_numbers
                .iter()
                .zip(&self.outside)
                .filter(|(_, &k)| k > 0)
                .map(|(&n, &k)| (n, k))
                .collect(),
            stop,
            cpu_per_tick: cpu.map(|c| c / u32::try_from(ticks.max(1)).unwrap_or(u32::MAX)),
            link_gaps: std::mem::take(&mut self.link_gaps),
        };
        if let Some(p) = self.publisher.take() {
            p.publish(Message::End {
                summary: summary.to_string(),
            });
        }
        if let Some(s) = self.stream.take() {
            if s.dropped() > 0 {
                tracing::info!(
                    "stream: {} snapshots were dropped while its thread was behind",
                    s.dropped()
                );
            }
            s.shutdown();
        }
        Ok(summary)
    }
}

/// The topic's wheel field for wheel number `n` (numbers above 255 are refused by the config).
fn wheel_topic(n: u32) -> u8 {
    u8::try_from(n).unwrap_or(u8::MAX)
}

fn health(rig: &Rig) -> Vec<(String, crate::recorder::schema::LinkHealth)> {
    rig.sources
        .iter()
        .filter_map(|s| s.source.health().map(|h| (s.source.name().to_string(), h)))
        .collect()
}

fn clocks(rig: &Rig) -> Vec<(String, crate::timesync::ClockEstimate)> {
    rig.sources
        .iter()
        .filter_map(|s| s.source.clock().map(|c| (s.source.name().to_string(), c)))
        .collect()
}
