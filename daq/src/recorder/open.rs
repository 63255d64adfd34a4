//! Opening a recording file (schemas, fixed channels, session) and stopping on an I/O error.

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::PathBuf;
use std::time::Duration;

use mcap::records::Metadata;

use super::file::{self, Track, TrackedFile};
use super::schema;
use super::{Compression, OpenFile, Recorder, SampleEncoding, Schemas, QUANTITIES};
use crate::error::{is_disk_full, Error, Result};
use crate::sample::{Sample, Topic};

impl Recorder {
    pub(super) fn open_file(&self, path: PathBuf) -> Result<OpenFile> {
        let mut oo = OpenOptions::new();
        oo.write(true);
        if self.options.overwrite {
            oo.create(true).truncate(true);
        } else {
            oo.create_new(true);
        }
        let file: File = oo.open(&path).map_err(|e| Error::io(&path, e))?;
        // An advisory lock for as long as this file is open: `rig record` salvages unfinished
        // files in its output folder on start, and must leave one that another recorder is
        // still writing alone (see `daemon::files::is_unfinished`).
        lock_exclusive(&file);
        let (tracked, track) = TrackedFile::new(file);
        let compression = match self.options.compression {
            Compression::None => None,
            Compression::Zstd => Some(mcap::Compression::Zstd),
        };
        let opts = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(self.options.chunk_size))
            // One thread: the tick loop's chunks are small and a 2-core rig has no core to spare.
            .compression_threads(0)
            .profile("")
            .library(format!("rig {}", self.options.session.rig_version));
        let mut writer = opts
            .create(BufWriter::with_capacity(64 * 1024, tracked))
            .map_err(|e| Error::mcap(&path, e))?;
        let now = self.clock.now();
        let r = (|| {
            let schemas = Schemas {
                sample: match self.options.sample_encoding {
                    SampleEncoding::Cdr => writer.add_schema(
                        schema::SAMPLE_SCHEMA_NAME,
                        "ros2msg",
                        schema::SAMPLE_ROS2MSG.as_bytes(),
                    )?,
                    SampleEncoding::Json => writer.add_schema(
                        "rig.Sample",
                        "jsonschema",
                        schema::SAMPLE_JSON_SCHEMA.as_bytes(),
                    )?,
                },
                timing: writer.add_schema(
                    "rig.Timing",
                    "jsonschema",
                    schema::TIMING_JSON_SCHEMA.as_bytes(),
                )?,
                gap: writer.add_schema(
                    "rig.Gap",
                    "jsonschema",
                    schema::GAP_JSON_SCHEMA.as_bytes(),
                )?,
                health: writer.add_schema(
                    "rig.LinkHealth",
                    "jsonschema",
                    schema::HEALTH_JSON_SCHEMA.as_bytes(),
                )?,
                clock: writer.add_schema(
                    "rig.ModuleClock",
                    "jsonschema",
                    schema::CLOCK_JSON_SCHEMA.as_bytes(),
                )?,
                event: writer.add_schema(
                    "rig.Event",
                    "jsonschema",
                    schema::EVENT_JSON_SCHEMA.as_bytes(),
                )?,
                pose: writer.add_schema(
                    "rig.Pose2D",
                    "jsonschema",
                    schema::POSE_JSON_SCHEMA.as_bytes(),
                )?,
                twist: writer.add_schema(
                    "rig.Twist2D",
                    "jsonschema",
                    schema::TWIST_JSON_SCHEMA.as_bytes(),
                )?,
            };
            let none = BTreeMap::new();
            let timing = writer.add_channel(schemas.timing, schema::TIMING_TOPIC, "json", &none)?;
            let gap = writer.add_channel(schemas.gap, schema::GAPS_TOPIC, "json", &none)?;
            self.write_session(&mut writer, now)?;
            Ok::<_, mcap::McapError>((schemas, timing, gap))
        })();
        let (schemas, timing_channel, gap_channel) = r.map_err(|e| Error::mcap(&path, e))?;
        // Header, schemas, metadata and attachments reach the disk before any sample, so a
        // cut-back file always keeps them.
        writer.flush().map_err(|e| Error::mcap(&path, e))?;
        let flushed = Flushed {
            end: track.end(),
            messages: 0,
        };
        Ok(OpenFile {
            path,
            writer,
            track,
            schemas,
            sample_channels: Vec::new(),
            timing_channel,
            gap_channel,
            module_channels: HashMap::new(),
            sequence: 0,
            messages: 0,
            samples: 0,
            flushed,
            flushed_before: flushed,
            opened_at: now,
        })
    }

    fn write_session(
        &self,
        writer: &mut mcap::Writer<BufWriter<TrackedFile>>,
        now: Duration,
    ) -> mcap::McapResult<()> {
        let s = &self.options.session;
        let mut meta = s.extra.clone();
        meta.insert("rig_version".into(), s.rig_version.clone());
        meta.insert("host".into(), s.host.clone());
        meta.insert("clock_epoch_unix_ns".into(), self.epoch_unix_ns.to_string());
        meta.insert("file_index".into(), self.file_index.to_string());
        meta.insert(
            "clock".into(),
            if self.clock.is_virtual() {
                "virtual"
            } else {
                "monotonic"
            }
            .into(),
        );
        writer.write_metadata(&Metadata {
            name: "rig".into(),
            metadata: meta,
        })?;
        let t = self.log_time(now);
        for a in &s.attachments {
            writer.attach(&mcap::Attachment {
                log_time: t,
                create_time: t,
                name: a.name.clone(),
                media_type: a.media_type.clone(),
                data: std::borrow::Cow::Borrowed(&a.data),
            })?;
        }
        Ok(())
    }
}

/// How far a file had reached at a successful flush.
#[derive(Clone, Copy, Debug)]
pub(super) struct Flushed {
    /// File length.
    pub end: u64,
    /// Messages written.
    pub messages: u64,
}

/// The error for an I/O failure on `path`; on a full disk, first cut the file back to the last
/// flush (`flushed[0]`) and close it there. When the 50 closing bytes do not fit after it (the
/// limit fell within them), cut back one flush further (`flushed[1]`): a finished file that
/// lost one more flush interval beats an unfinished one.
pub(super) fn stop_error(
    path: PathBuf,
    track: &Track,
    flushed: [Flushed; 2],
    io: std::io::Error,
) -> Error {
    if !is_disk_full(&io) {
        return Error::io(path, io);
    }
    let written_bytes = track.end();
    let (kept_bytes, kept_messages, finished) = close_at_a_flush(flushed, |end| {
        file::close_in_place(&path, end).inspect_err(|e| {
            // The error line says what was kept; this is for the logs.
            tracing::info!(
                "{}: no room to close the file at byte {end} ({e})",
                path.display()
            );
        })
    });
    if !finished {
        tracing::error!(
            "{}: could not close the cut-back file; it stays unfinished",
            path.display()
        );
    }
    Error::DiskFull {
        path,
        written_bytes,
        kept_bytes,
        kept_messages,
        finished,
        source: io,
    }
}

/// Close the file at the first of `flushed` where `close` succeeds: (length, messages kept,
/// finished). None does: the file stays cut back at the last flush, unfinished.
fn close_at_a_flush(
    flushed: [Flushed; 2],
    mut close: impl FnMut(u64) -> std::io::Result<u64>,
) -> (u64, u64, bool) {
    for at in flushed {
        if let Ok(len) = close(at.end) {
            return (len, at.messages, true);
        }
    }
    (flushed[0].end, flushed[0].messages, false)
}

pub(super) fn add_sample_channel(
    f: &mut OpenFile,
    sample: &Sample,
    encoding: SampleEncoding,
) -> mcap::McapResult<u16> {
    let topic: Topic = sample.topic;
    let meta = BTreeMap::from([
        ("wheel".to_string(), topic.wheel.to_string()),
        (
            "quantity".to_string(),
            topic.quantity.topic_suffix().to_string(),
        ),
        ("unit".to_string(), sample.unit.symbol().to_string()),
    ]);
    let id = f.writer.add_channel(
        f.schemas.sample,
        &topic.name(),
        encoding.message_encoding(),
        &meta,
    )?;
    let slot = usize::from(topic.wheel) * QUANTITIES + topic.quantity as usize;
    if f.sample_channels.len() <= slot {
        f.sample_channels.resize(slot + 1, 0);
    }
    f.sample_channels[slot] = id;
    Ok(id)
}

/// Take `flock(LOCK_EX | LOCK_NB)` on a file just created. Failing to lock (a filesystem without
/// locks) only costs the protection against salvaging a live file, so it is logged, not fatal.
fn lock_exclusive(file: &File) {
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a valid, owned file descriptor; no memory is shared with the kernel.
    let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc != 0 {
        tracing::debug!(
            "cannot lock the recording file: {}",
            std::io::Error::last_os_error()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_with_no_room_after_its_last_flush_closes_one_flush_earlier() {
        let flushed = [
            Flushed {
                end: 65_536,
                messages: 1626,
            },
            Flushed {
                end: 61_000,
                messages: 1500,
            },
        ];
        // A 64 KiB limit: the 50 closing bytes fit only after the earlier flush.
        let limit = |end: u64| {
            if end + 50 <= 65_536 {
                Ok(end + 50)
            } else {
                Err(std::io::Error::from_raw_os_error(libc::EFBIG))
            }
        };
        assert_eq!(close_at_a_flush(flushed, limit), (61_050, 1500, true));
        // With room, the last flush is kept.
        assert_eq!(
            close_at_a_flush(flushed, |end| Ok(end + 50)),
            (65_586, 1626, true)
        );
        // No room anywhere: unfinished, cut back at the last flush.
        let full = |_| Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
        assert_eq!(close_at_a_flush(flushed, full), (65_536, 1626, false));
    }
}
