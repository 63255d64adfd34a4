//! The aligned measurement written back as a recording: a copy of the original MCAP file
//! (every message, metadata record and attachment) with one more topic per wheel,
//! `/wheel/<n>/current_aligned`.
//!
//! Its samples are the measured current shifted by the found lag and resampled onto the
//! simulated tick grid, so sample k of `/wheel/<n>/current_aligned` and of
//! `/wheel/<n>/simulated` belong to the same tick and can be subtracted as they are: `tick` is
//! the grid point's tick, `host_time_ns` the time that tick was due, `value` the current in A,
//! `raw` 0 and no device time or sequence (they belong to no single frame). Same
//! `rig_msgs/msg/Sample` schema and CDR encoding as every rig sample; the channel's metadata
//! adds `lag_s`, the shift applied (the run's overall lag).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::Duration;

use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions};
use rig_daq::recorder::schema::{
    encode_sample, SAMPLE_MAX_BYTES, SAMPLE_ROS2MSG, SAMPLE_SCHEMA_NAME,
};
use rig_daq::sample::{Quantity, Sample, Topic, Unit};

use super::{AnalysisError, Result, RunAnalysis};

/// Where a recording's ticks are on its time lines.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeBase {
    /// Tick period, s.
    pub period_s: f64,
    /// Host time (rig clock) at which tick 0 was due, s.
    pub tick_zero_s: f64,
    /// Unix time of the rig clock's zero, ns (MCAP log times are this plus host time).
    pub clock_epoch_unix_ns: u64,
}

/// The topic of wheel `n`'s aligned measurement.
pub fn aligned_topic(n: u8) -> String {
    format!("/wheel/{n}/current_aligned")
}

/// Copy `source` to `out` with `/wheel/<n>/current_aligned` added for every wheel of `run`
/// named `wheel<n>` (the names [`crate::recording`] gives); returns the aligned samples
/// written. `out` must not be `source`.
pub fn write_aligned(source: &Path, out: &Path, run: &RunAnalysis, base: TimeBase) -> Result<u64> {
    let same = match (source.canonicalize(), out.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(AnalysisError::Recording {
            path: out.to_owned(),
            message: "the aligned recording would overwrite its source; give another file".into(),
        });
    }
    let bytes = std::fs::read(source).map_err(|source_err| AnalysisError::Io {
        path: source.to_owned(),
        source: source_err,
    })?;
    let write_err = |e: mcap::McapError| AnalysisError::Recording {
        path: out.to_owned(),
        message: e.to_string(),
    };
    let file = File::create(out).map_err(|source| AnalysisError::Io {
        path: out.to_owned(),
        source,
    })?;
    let mut writer = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .profile("")
        .library(concat!("rig-hil ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(write_err)?;
    // Every message as it was, with its channel and schema ids; rig's reader checks each
    // record's lengths before the crate parses it.
    let damaged = |end| match end {
        rig_daq::reader::End::Truncated(reason) => Err(AnalysisError::Recording {
            path: source.to_owned(),
            message: format!(
                "damaged or cut short ({reason}); `rig recover` salvages what is whole"
            ),
        }),
        _ => Ok(()),
    };
    damaged(rig_daq::reader::for_each_message(
        source,
        &bytes,
        |message| writer.write(&message).map_err(write_err),
    )?)?;
    // Metadata and attachments, from the records themselves.
    rig_daq::reader::for_each_record(source, &bytes, |record| {
        match record {
            mcap::records::Record::Metadata(m) => writer
                .write_metadata(&Metadata {
                    name: m.name,
                    metadata: m.metadata,
                })
                .map_err(write_err)?,
            mcap::records::Record::Attachment { header, data, .. } => writer
                .attach(&Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data: Cow::Borrowed(&data),
                })
                .map_err(write_err)?,
            _ => {}
        }
        Ok::<(), AnalysisError>(())
    })?;
    let schema_id = writer
        .add_schema(SAMPLE_SCHEMA_NAME, "ros2msg", SAMPLE_ROS2MSG.as_bytes())
        .map_err(write_err)?;
    let mut written = 0;
    let mut buf = [0u8; SAMPLE_MAX_BYTES];
    for wheel in &run.wheels {
        let Some(n) = wheel
            .name
            .strip_prefix("wheel")
            .and_then(|n| n.parse::<u8>().ok())
        else {
            continue;
        };
        // The shift applied: the overall lag (what the comparison uses).
        let lag_s = run.lag_s;
        let metadata = BTreeMap::from([
            ("wheel".to_owned(), n.to_string()),
            ("quantity".to_owned(), "current_aligned".to_owned()),
            ("unit".to_owned(), "A".to_owned()),
            ("lag_s".to_owned(), lag_s.to_string()),
        ]);
        let channel_id = writer
            .add_channel(schema_id, &aligned_topic(n), "cdr", &metadata)
            .map_err(write_err)?;
        let aligned = &wheel.aligned;
        for (sequence, (&t_s, &current_a)) in
            aligned.time_s.iter().zip(&aligned.measured_a).enumerate()
        {
            let host_s = (base.tick_zero_s + t_s).max(0.0);
            let sample = Sample {
                topic: Topic::new(n, Quantity::Current),
                tick: (t_s / base.period_s).round().max(0.0) as u64,
                host_time: Duration::from_secs_f64(host_s),
                device_time_us: None,
                sequence: None,
                raw: 0,
                value: current_a,
                unit: Unit::Ampere,
            };
            let len = encode_sample(&sample, &mut buf);
            let log_time = base
                .clock_epoch_unix_ns
                .saturating_add(sample.host_time.as_nanos() as u64);
            writer
                .write_to_known_channel(
                    &MessageHeader {
                        channel_id,
                        sequence: sequence as u32,
                        log_time,
                        publish_time: log_time,
                    },
                    &buf[..len],
                )
                .map_err(write_err)?;
            written += 1;
        }
    }
    writer.finish().map_err(write_err)?;
    // Flush here, not in a drop that would swallow a full disk.
    writer
        .into_inner()
        .into_inner()
        .map_err(|e| AnalysisError::Io {
            path: out.to_owned(),
            source: e.into_error(),
        })?;
    Ok(written)
}
