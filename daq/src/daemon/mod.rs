//! The headless recording session behind `rig record`: config in, MCAP out, clean stop on signals.
//!
//! [`TickLoop`] is the one tick loop of rig, with a small lifecycle that `rig record`,
//! `rig hil run` and `rig sensors` all drive: [`TickLoop::open`] (output folder, stream,
//! recorder, scheduler) → [`TickLoop::tick`] (`scheduler.wait_next` → the tick's commands from a
//! [`Commander`] → command every drive module → poll every [`Source`] → hand the tick's samples
//! to the recorder thread, and a snapshot to the live stream several times a second, through
//! bounded channels) → [`TickLoop::finish`] (every motor stopped at once, the file finished).
//! [`record`] and [`record_with`] drive it to the end. On the real clock the tick thread
//! does no file or socket I/O, and when a consumer is behind it drops and counts. On the virtual
//! clock nothing can be late: the tick thread writes the file itself, so flushes and rotation
//! fall on the ticks' own times (see `sink`).
//!
//! The recorder starts a new file when the current one reaches a size or an age (the config's
//! `[recording]`, overridden by [`RecordOptions`]): `NAME.mcap`, `NAME-001.mcap`, ... in the same
//! folder, each a complete recording with the session's metadata and attachments.
//!
//! It stops when the duration is reached or the [`StopFlag`] is raised (SIGINT/SIGTERM through
//! [`SignalGuard`]), stops the motors, finishes the file and returns a [`RecordSummary`] whose
//! `Display` is the one-line summary `rig record` prints, naming every file.
//!
//! Before it starts, [`recover_unfinished`] salvages any unfinished file a killed recording left
//! in the output folder.
//!
//! [`Source`]: crate::source::Source

mod files;
mod recording;
mod rig;
mod signals;
mod sink;
mod summary;
mod tick_loop;
mod writer;

use std::path::PathBuf;
use std::time::Duration;

use rig_clock::Clock;

use crate::command::{Commander, NeedsKinematics, ProfileCommander};
use crate::config::{ConfigError, RigConfig};
use crate::recorder::{Session, SessionAttachment};
use crate::source::SourceError;

pub use files::{recording_path, recover_unfinished, Recovered};
pub use recording::{Recording, RecordingMaker};
pub use rig::{mock, open_rig, open_rig_with, Rig, RigSource};
pub use signals::{ignore_file_size_signal, SignalGuard, StopFlag};
pub use summary::{drift_text, Drops, GapKind, LinkGap, RecordSummary, StopCause};
pub use tick_loop::{TickLoop, TickOutcome};

/// Why a recording could not start or did not finish cleanly.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The output folder could not be made or read.
    #[error("{}: {error}", path.display())]
    OutputDir {
        /// The folder.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// The recorder (or the recovery of an old file) failed.
    #[error(transparent)]
    Recorder(#[from] crate::error::Error),
    /// A source could not be opened.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// A thread or the signal handlers could not be set up.
    #[error("cannot start the {what}: {error}")]
    Setup {
        /// What could not be started.
        what: &'static str,
        /// Why.
        error: std::io::Error,
    },
    /// A virtual-time recording without a duration would fill the disk at full speed.
    #[error("a virtual-time recording needs a duration (--duration)")]
    VirtualTimeNeedsDuration,
    /// The config's command profile needs a commander this crate cannot make.
    #[error(transparent)]
    NeedsKinematics(#[from] NeedsKinematics),
}

/// How to run one recording (the command line's overrides of the config).
#[derive(Clone, Debug, Default)]
pub struct RecordOptions {
    /// Stop after this long on the rig's clock; `None`: run until stopped.
    pub duration: Option<Duration>,
    /// Output folder instead of the config's.
    pub out_dir: Option<PathBuf>,
    /// File name instead of `rig-<UTC date>-<time>.mcap`.
    pub file_name: Option<String>,
    /// Force the virtual clock on (`Some(true)`) or off; `None`: as the config says.
    pub virtual_time: Option<bool>,
    /// Stream socket instead of the config's; ignored when the stream is off.
    pub socket: Option<PathBuf>,
    /// Serve the live stream (and the config does not switch it off).
    pub stream: bool,
    /// Raised to stop the recording.
    pub stop: StopFlag,
    /// Ask for SCHED_FIFO and locked memory for the tick thread (real clock only; `rig record`
    /// asks unless `--no-realtime`).
    pub realtime: bool,
    /// Start a new file at this size instead of the config's `rotate_mb`.
    pub rotate_bytes: Option<u64>,
    /// Start a new file after this long instead of the config's `rotate_s`.
    pub rotate_every: Option<Duration>,
    /// Fixed Unix time (ns) of the clock's epoch, for byte-identical virtual-time files.
    pub clock_epoch_unix_ns: Option<u64>,
    /// More session metadata (key, value) for the file's `rig` metadata record: what a HIL run
    /// replays, for example.
    pub session_extra: Vec<(String, String)>,
    /// More attachments for every file (a model's parameter file, a replayed CSV).
    pub attachments: Vec<SessionAttachment>,
    /// Stop every motor at once when a drive module's link fails, a device reports a fault (a
    /// module's `FAULT` other than `BAD_FRAME`, a servo's hardware error) or a sensor that
    /// answered stops answering (HIL runs), instead of counting the loss and going on
    /// (recordings; the faults are still events in the file).
    pub stop_on_fault: bool,
    /// How the tick thread waits for each deadline on the real clock (default: the adaptive
    /// spin; `rig record --spin` chooses).
    pub wait: crate::scheduler::Wait,
    /// Open without a file: the ticks run (commands, polls, the live stream) and nothing is
    /// recorded until a recording is attached ([`TickLoop::attach_recording`]); the terminal
    /// UI starts this way.
    pub start_idle: bool,
    /// Never record (`rig sensors`): no output folder is made or salvaged, and
    /// [`TickLoop::attach_recording`] refuses every recording. Implies `start_idle`.
    pub no_output: bool,
}

/// Seconds between two `/daq/timing` and `/link/*/health` records (and progress log lines).
const STATS_EVERY_S: f64 = 1.0;
/// Snapshots per second on the live stream.
const SNAPSHOTS_PER_S: f64 = 10.0;

/// The session metadata a file carries: the config text, calibrations, the numbers that matter.
fn session(config: &RigConfig, virtual_time: bool) -> Session {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_default();
    let mut s = Session::new(env!("CARGO_PKG_VERSION"), host)
        .with_config(config.text.clone())
        .with_extra("rig.name", config.name.clone())
        .with_extra("rig.config_file", config.file.display().to_string())
        .with_extra(
            "rig.period_ms",
            format!("{}", config.period.as_secs_f64() * 1e3),
        )
        .with_extra("rig.supply_v", format!("{}", config.supply_v))
        .with_extra(
            "rig.clock",
            if virtual_time { "virtual" } else { "monotonic" },
        )
        .with_extra("rig.wheels", config.wheels.len().to_string());
    if let Some(c) = config.configuration {
        s = s.with_extra("rig.configuration", c.name());
    }
    for w in &config.wheels {
        s = s
            .with_extra(
                format!("wheel.{}.module", w.n),
                config
                    .module_of(w)
                    .map_or_else(|| "none".to_string(), |m| m.name.clone()),
            )
            .with_extra(
                format!("wheel.{}.calibration", w.n),
                w.calibration.to_string(),
            )
            .with_extra(
                format!("wheel.{}.gain", w.n),
                w.calibration.gain().to_string(),
            )
            .with_extra(
                format!("wheel.{}.offset_a", w.n),
                w.calibration.offset_a().to_string(),
            );
        if let Some(file) = &w.calibration_file {
            s = s
                .with_extra(
                    format!("wheel.{}.calibration_sensor", w.n),
                    file.sensor.clone(),
                )
                .with_extra(
                    format!("wheel.{}.calibration_file", w.n),
                    file.path.display().to_string(),
                )
                .with_calibration(&format!("wheel{}", w.n), file.text.clone());
            if let Some(date) = &file.date {
                s = s.with_extra(format!("wheel.{}.calibration_date", w.n), date.clone());
            }
            if let Some(reference) = &file.reference {
                s = s.with_extra(
                    format!("wheel.{}.calibration_reference", w.n),
                    reference.clone(),
                );
            }
        }
    }
    s
}

/// Record `config` with the sources in `rig`, commanding what the config's `[command]` says,
/// until the duration passes or `options.stop` is raised. See the module docs.
///
/// The `square` profile is made from the configuration's kinematics, which this crate does not
/// hold: pass a commander built by `rig_hil::lockstep::OpenLoop` to [`record_with`] instead.
pub fn record(
    config: &RigConfig,
    rig: Rig,
    options: RecordOptions,
) -> Result<RecordSummary, DaemonError> {
    let mut commander = ProfileCommander::new(config.command.clone())?;
    record_with(config, rig, options, &mut commander)
}

/// Record with the commands of `commander`: [`TickLoop::open`], [`TickLoop::tick`] until it
/// says stop, [`TickLoop::finish`].
pub fn record_with(
    config: &RigConfig,
    rig: Rig,
    options: RecordOptions,
    commander: &mut dyn Commander,
) -> Result<RecordSummary, DaemonError> {
    let mut run = TickLoop::open(config, rig, options)?;
    while run.tick(commander) == TickOutcome::Continue {}
    run.finish()
}

/// The clock a config asks for, with the command line's override.
pub fn clock_for(config: &RigConfig, virtual_time: Option<bool>) -> Clock {
    if virtual_time.unwrap_or(config.virtual_time) {
        Clock::virtual_clock()
    } else {
        Clock::monotonic()
    }
}
