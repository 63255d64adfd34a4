//! The MCAP recorder: schemas, topics, chunked zstd compression, periodic flush, rotation.
//!
//! ```
//! use std::time::Duration;
//! use rig_clock::Clock;
//! use rig_daq::recorder::{Recorder, RecorderOptions, Session};
//! use rig_daq::sample::{Quantity, Sample, Topic, Unit};
//!
//! let dir = tempfile::tempdir().unwrap();
//! let clock = Clock::virtual_clock();
//! let session = Session::new("0.1.0", "bench-host").with_config("[rig]\nperiod_ms = 5\n");
//! let mut rec = Recorder::create(dir.path().join("run.mcap"), &clock,
//!     RecorderOptions { session, ..RecorderOptions::default() }).unwrap();
//! for tick in 0..10u64 {
//!     clock.advance(Duration::from_millis(5));
//!     rec.write(&Sample {
//!         topic: Topic::new(0, Quantity::Current),
//!         tick,
//!         host_time: clock.now(),
//!         device_time_us: None,
//!         sequence: None,
//!         raw: 13_400,
//!         value: 0.25,
//!         unit: Unit::Ampere,
//!     }).unwrap();
//! }
//! let summary = rec.finish().unwrap();
//! assert_eq!(summary.files[0].samples, 10);
//! ```
//!
//! # What is in a file
//! - `/wheel/<n>/<quantity>` — one message per [`Sample`], CDR with the `ros2msg` schema
//!   [`schema::SAMPLE_ROS2MSG`] (`rig_msgs/msg/Sample`); channel metadata names wheel,
//!   quantity and unit.
//! - `/daq/timing` (JSON, [`schema::TimingRecord`]), `/daq/gaps` (JSON, [`schema::GapRecord`]),
//!   `/link/<module>/health` (JSON, [`schema::HealthRecord`]), `/link/<module>/clock` (JSON,
//!   [`schema::ClockRecord`]).
//! - Metadata record `rig` (version, host, start time, file index, the caller's extra keys) and
//!   one attachment per [`SessionAttachment`] (the config, each calibration), in every file of a
//!   rotated recording, so each file stands alone.
//!
//! `log_time` is wall time: the Unix time of the clock's epoch plus the sample's host time.
//!
//! # Losing at most one flush interval
//! Every write checks the clock; once [`RecorderOptions::flush_interval`] has passed since the
//! last flush, the open chunk is closed and handed to the kernel. A killed process therefore loses
//! at most the samples of the last interval; `rig recover` rewrites the rest into a finished file.
//! (Power loss is another matter: only [`Recorder::finish`] calls `fsync`.)
//!
//! # Full disk
//! On ENOSPC, EFBIG or EDQUOT the recorder stops, cuts the file back to its last complete chunk,
//! closes it with a data-end record and footer (no summary section, which every reader accepts)
//! and returns [`Error::DiskFull`]. Every later write returns [`Error::RecorderStopped`].

mod file;
mod open;
mod options;
pub mod schema;

pub use options::{
    Compression, FileSummary, RecorderOptions, Rotate, SampleEncoding, Session, SessionAttachment,
    Summary,
};

use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mcap::records::MessageHeader;
use rig_clock::Clock;

use crate::error::{Error, Result};
use crate::sample::{BodyState, Quantity, Sample};
use crate::scheduler::{Gap, TimingStats};
use crate::timesync::ClockEstimate;
use file::{Track, TrackedFile};
use open::{add_sample_channel, stop_error, Flushed};
use schema::{ClockRecord, EventRecord, GapRecord, HealthRecord, LinkHealth, TimingRecord};

/// Schema ids of one file.
#[derive(Debug, Clone, Copy)]
struct Schemas {
    sample: u16,
    timing: u16,
    gap: u16,
    health: u16,
    clock: u16,
    event: u16,
    pose: u16,
    twist: u16,
}

/// The file being written.
struct OpenFile {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<TrackedFile>>,
    track: Arc<Track>,
    schemas: Schemas,
    /// Channel id per `wheel * Q + quantity`; 0 = not added yet.
    sample_channels: Vec<u16>,
    timing_channel: u16,
    gap_channel: u16,
    /// Channel id per `/link/<module>/…` topic.
    module_channels: HashMap<String, u16>,
    sequence: u32,
    messages: u64,
    samples: u64,
    /// Messages and file length at the last successful flush: what survives a crash.
    flushed: Flushed,
    /// The same at the flush before it: where a file that fills up right after a flush is cut
    /// back to when the closing records do not fit after the last one.
    flushed_before: Flushed,
    opened_at: Duration,
}

const QUANTITIES: usize = Quantity::ALL.len();

/// Writes samples and statistics into MCAP files. See the module docs.
pub struct Recorder {
    clock: Clock,
    options: RecorderOptions,
    base_path: PathBuf,
    epoch_unix_ns: u64,
    file_index: u32,
    current: Option<OpenFile>,
    files: Vec<FileSummary>,
    next_flush: Duration,
    /// Reused buffer for JSON samples.
    json_buf: Vec<u8>,
    /// The file of the error that stopped the recorder, if one did.
    stopped: Option<PathBuf>,
}

impl Recorder {
    /// Create `path` and start recording into it, timing flushes on `clock`.
    pub fn create(path: impl AsRef<Path>, clock: &Clock, options: RecorderOptions) -> Result<Self> {
        let now = clock.now();
        let epoch_unix_ns = options.clock_epoch_unix_ns.unwrap_or_else(|| {
            let unix = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .unwrap_or_default();
            as_ns(unix.saturating_sub(now))
        });
        let mut rec = Recorder {
            clock: clock.clone(),
            base_path: path.as_ref().to_path_buf(),
            epoch_unix_ns,
            file_index: 0,
            current: None,
            files: Vec::new(),
            next_flush: now + options.flush_interval,
            json_buf: Vec::with_capacity(256),
            stopped: None,
            options,
        };
        rec.current = Some(rec.open_file(rec.base_path.clone())?);
        Ok(rec)
    }

    /// The file being written now.
    pub fn current_path(&self) -> Option<&Path> {
        self.current.as_ref().map(|f| f.path.as_path())
    }

    /// Record one sample on its topic.
    pub fn write(&mut self, sample: &Sample) -> Result<()> {
        let wheel = usize::from(sample.topic.wheel);
        let slot = wheel * QUANTITIES + sample.topic.quantity as usize;
        let log_time = self.log_time(sample.host_time);
        let encoding = self.options.sample_encoding;
        let f = self.file()?;
        let channel = match f.sample_channels.get(slot) {
            Some(&id) if id != 0 => id,
            _ => {
                let r = add_sample_channel(f, sample, encoding);
                self.check(r)?
            }
        };
        match self.options.sample_encoding {
            SampleEncoding::Cdr => {
                let mut buf = [0u8; schema::SAMPLE_MAX_BYTES];
                let n = schema::encode_sample(sample, &mut buf);
                self.write_message(channel, log_time, &buf[..n])?;
            }
            SampleEncoding::Json => {
                let mut buf = std::mem::take(&mut self.json_buf);
                buf.clear();
                schema::encode_sample_json(sample, &mut buf);
                let r = self.write_message(channel, log_time, &buf);
                self.json_buf = buf;
                r?;
            }
        }
        if let Some(f) = self.current.as_mut() {
            f.samples += 1;
        }
        self.after_write()
    }

    /// Record the scheduler's statistics on `/daq/timing`, stamped `tick`.
    pub fn write_timing(&mut self, tick: u64, stats: &TimingStats) -> Result<()> {
        let now = self.clock.now();
        let us = |d: Duration| d.as_secs_f64() * 1e6;
        let record = TimingRecord {
            tick,
            host_time_ns: as_ns(now),
            period_us: us(stats.period),
            ticks: stats.ticks,
            overruns: stats.overruns,
            missed: stats.missed,
            gaps: stats.gaps,
            lateness_p50_us: us(stats.lateness_p50),
            lateness_p99_us: us(stats.lateness_p99),
            lateness_p999_us: us(stats.lateness_p999),
            lateness_max_us: us(stats.lateness_max),
            spin_us_per_tick: us(stats.spin_per_tick()),
            spin_fraction: stats.spin_fraction(),
            spin_now_us: us(stats.spin_now),
            work_mean_us: us(stats.work_mean),
            work_p99_us: us(stats.work_p99),
        };
        let channel = self.file()?.timing_channel;
        self.write_json(channel, now, &record)
    }

    /// Record a run of missed ticks on `/daq/gaps`.
    pub fn write_gap(&mut self, gap: &Gap) -> Result<()> {
        let now = self.clock.now();
        let record = GapRecord {
            first_tick: gap.first_tick,
            missed: gap.missed,
            host_time_ns: as_ns(now),
        };
        let channel = self.file()?.gap_channel;
        self.write_json(channel, now, &record)
    }

    /// Record a link's counters on `/link/<module>/health`.
    pub fn write_health(&mut self, module: &str, tick: u64, health: &LinkHealth) -> Result<()> {
        let now = self.clock.now();
        let record = HealthRecord {
            tick,
            host_time_ns: as_ns(now),
            health: *health,
        };
        let schema = self.file()?.schemas.health;
        let channel = self.module_channel(schema, schema::health_topic(module), module)?;
        self.write_json(channel, now, &record)
    }

    /// Record a module clock's estimate on `/link/<module>/clock`.
    pub fn write_clock(&mut self, module: &str, tick: u64, clock: &ClockEstimate) -> Result<()> {
        let now = self.clock.now();
        let record = ClockRecord {
            tick,
            host_time_ns: as_ns(now),
            offset_us: clock.offset_us,
            drift_ppm: clock.drift_ppm,
            rtt_min_us: clock.rtt_min_us,
            rtt_p50_us: clock.rtt_p50_us,
            samples: clock.samples as u64,
        };
        let schema = self.file()?.schemas.clock;
        let channel = self.module_channel(schema, schema::clock_topic(module), module)?;
        self.write_json(channel, now, &record)
    }

    /// Record an event on `/daq/events` (its channel is added with the first event).
    pub fn write_event(&mut self, tick: u64, kind: &str, text: &str) -> Result<()> {
        let now = self.clock.now();
        let record = EventRecord {
            tick,
            host_time_ns: as_ns(now),
            kind: kind.to_string(),
            text: text.to_string(),
        };
        let schema = self.file()?.schemas.event;
        let channel = self.topic_channel(schema, schema::EVENTS_TOPIC.to_string(), None)?;
        self.write_json(channel, now, &record)
    }

    /// Record the model's body state on `/model/pose` and `/model/twist` (their channels are
    /// added with the first one).
    pub fn write_body(&mut self, body: &BodyState) -> Result<()> {
        let (pose, twist) = {
            let f = self.file()?;
            (f.schemas.pose, f.schemas.twist)
        };
        let channel = self.topic_channel(pose, schema::POSE_TOPIC.to_string(), None)?;
        self.write_json(channel, body.host_time, &schema::PoseRecord::of(body))?;
        let channel = self.topic_channel(twist, schema::TWIST_TOPIC.to_string(), None)?;
        self.write_json(channel, body.host_time, &schema::TwistRecord::of(body))
    }

    /// The channel of a `/link/<module>/…` topic, added on first use.
    fn module_channel(&mut self, schema: u16, topic: String, module: &str) -> Result<u16> {
        self.topic_channel(schema, topic, Some(module))
    }

    /// The channel of a JSON topic added on first use, with its module's name if it has one.
    fn topic_channel(&mut self, schema: u16, topic: String, module: Option<&str>) -> Result<u16> {
        let f = self.file()?;
        if let Some(&id) = f.module_channels.get(&topic) {
            return Ok(id);
        }
        let meta = module
            .map(|m| BTreeMap::from([("module".to_string(), m.to_string())]))
            .unwrap_or_default();
        let r = f.writer.add_channel(schema, &topic, "json", &meta);
        let id = self.check(r)?;
        if let Some(f) = self.current.as_mut() {
            f.module_channels.insert(topic, id);
        }
        Ok(id)
    }

    /// Close the open chunk now and hand it to the kernel.
    pub fn flush(&mut self) -> Result<()> {
        let f = self.file()?;
        let r = f.writer.flush();
        self.check(r)?;
        if let Some(f) = self.current.as_mut() {
            f.flushed_before = f.flushed;
            f.flushed = Flushed {
                end: f.track.end(),
                messages: f.messages,
            };
        }
        self.next_flush = self.clock.now() + self.options.flush_interval;
        Ok(())
    }

    /// Flush (and rotate) if the flush interval is up, without writing anything: for loops that
    /// may go quiet, so the last samples before a pause still reach the disk in time.
    pub fn flush_if_due(&mut self) -> Result<()> {
        self.file()?;
        self.after_write()
    }

    /// Finish the open file (summary, footer, fsync) and say what was written.
    pub fn finish(mut self) -> Result<Summary> {
        self.finish_current()?;
        Ok(Summary {
            files: std::mem::take(&mut self.files),
        })
    }

    fn finish_current(&mut self) -> Result<()> {
        if self.current.is_none() {
            return match &self.stopped {
                Some(path) => Err(Error::RecorderStopped { path: path.clone() }),
                None => Ok(()),
            };
        }
        // Flush first, so a disk that fills up while the summary is written loses no data.
        self.flush()?;
        let Some(mut f) = self.current.take() else {
            return Ok(());
        };
        let summary = match f.writer.finish() {
            Ok(s) => s,
            Err(e) => return Err(self.fail(f, e)),
        };
        let OpenFile {
            path,
            writer,
            track,
            samples,
            flushed,
            flushed_before,
            ..
        } = f;
        let synced = writer
            .into_inner()
            .into_inner()
            .map_err(|e| e.into_error())
            .and_then(|t| t.sync());
        if let Err(e) = synced {
            self.stopped = Some(path.clone());
            let io = track.take_error().unwrap_or(e);
            return Err(stop_error(path, &track, [flushed, flushed_before], io));
        }
        let stats = summary.stats.unwrap_or_default();
        self.files.push(FileSummary {
            path,
            messages: stats.message_count,
            samples,
            chunks: stats.chunk_count,
            bytes: track.end(),
        });
        Ok(())
    }

    fn file(&mut self) -> Result<&mut OpenFile> {
        match (&mut self.current, &self.stopped) {
            (Some(f), _) => Ok(f),
            (None, Some(path)) => Err(Error::RecorderStopped { path: path.clone() }),
            (None, None) => Err(Error::RecorderStopped {
                path: self.base_path.clone(),
            }),
        }
    }

    fn log_time(&self, host_time: Duration) -> u64 {
        self.epoch_unix_ns.saturating_add(as_ns(host_time))
    }

    fn write_json<T: serde::Serialize>(
        &mut self,
        channel: u16,
        now: Duration,
        record: &T,
    ) -> Result<()> {
        // Serialising these plain structs cannot fail; an error would be a bug, not input.
        let data = serde_json::to_vec(record).unwrap_or_default();
        self.write_message(channel, self.log_time(now), &data)?;
        self.after_write()
    }

    fn write_message(&mut self, channel: u16, log_time: u64, data: &[u8]) -> Result<()> {
        let f = self.file()?;
        let header = MessageHeader {
            channel_id: channel,
            sequence: f.sequence,
            log_time,
            publish_time: log_time,
        };
        f.sequence = f.sequence.wrapping_add(1);
        let r = f.writer.write_to_known_channel(&header, data);
        self.check(r)?;
        if let Some(f) = self.current.as_mut() {
            f.messages += 1;
        }
        Ok(())
    }

    /// Flush when the interval is up; rotate when the file is big or old enough.
    fn after_write(&mut self) -> Result<()> {
        let now = self.clock.now();
        if now >= self.next_flush {
            self.flush()?;
            if let (Some(max), Some(f)) = (self.options.rotate.max_duration, &self.current) {
                if now.saturating_sub(f.opened_at) >= max {
                    return self.rotate();
                }
            }
        }
        if let (Some(max), Some(f)) = (self.options.rotate.max_bytes, &self.current) {
            if f.track.end() >= max {
                return self.rotate();
            }
        }
        Ok(())
    }

    fn rotate(&mut self) -> Result<()> {
        self.finish_current()?;
        self.file_index += 1;
        let path = rotated_path(&self.base_path, self.file_index);
        match self.open_file(path.clone()) {
            Ok(f) => {
                self.current = Some(f);
                Ok(())
            }
            Err(e) => {
                self.stopped = Some(path);
                Err(e)
            }
        }
    }

    /// Turn a writer error into ours, stopping the recorder on it.
    fn check<T>(&mut self, r: mcap::McapResult<T>) -> Result<T> {
        match r {
            Ok(v) => Ok(v),
            Err(e) => match self.current.take() {
                Some(f) => Err(self.fail(f, e)),
                None => Err(Error::mcap(&self.base_path, e)),
            },
        }
    }

    /// Stop for good after `err` on file `f`.
    fn fail(&mut self, f: OpenFile, err: mcap::McapError) -> Error {
        self.stopped = Some(f.path.clone());
        let OpenFile {
            path,
            writer,
            track,
            flushed,
            flushed_before,
            ..
        } = f;
        let first = track.take_error();
        // The writer's Drop tries `finish`; the tracked file refuses those writes after a failure.
        drop(writer);
        let io = match (first, err) {
            (Some(io), _) => io,
            (None, mcap::McapError::Io(io)) => io,
            (None, other) => return Error::mcap(path, other),
        };
        stop_error(path, &track, [flushed, flushed_before], io)
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.current.is_some() {
            if let Err(e) = self.finish_current() {
                tracing::error!("recorder dropped without finish(), and finishing failed: {e}");
            }
        }
    }
}

/// The `index`-th file of a rotated recording: `run.mcap`, `run-001.mcap`, `run-002.mcap`, ...
pub fn rotated_path(base: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return base.to_path_buf();
    }
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match base.extension() {
        Some(ext) => format!("{stem}-{index:03}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{index:03}"),
    };
    base.with_file_name(name)
}

fn as_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The daemon moves the recorder onto its own writer thread.
    #[test]
    fn recorder_is_send() {
        fn send<T: Send>() {}
        send::<Recorder>();
    }

    #[test]
    fn rotated_names_count_from_001_beside_the_first() {
        let base = Path::new("/data/run.mcap");
        assert_eq!(rotated_path(base, 0), PathBuf::from("/data/run.mcap"));
        assert_eq!(rotated_path(base, 1), PathBuf::from("/data/run-001.mcap"));
        assert_eq!(rotated_path(base, 12), PathBuf::from("/data/run-012.mcap"));
        assert_eq!(rotated_path(Path::new("run"), 2), PathBuf::from("run-002"));
    }
}
