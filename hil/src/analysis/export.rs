//! Every topic of a recording as a CSV table, for pandas, MATLAB's `readtable` or a
//! spreadsheet.
//!
//! One file per topic, named after it (`/wheel/1/current` → `wheel_1_current.csv`,
//! `/link/m1/clock` → `link_m1_clock.csv`). The first column is `time_s`, the message's time in
//! seconds on the rig's clock (its log time less the recording's `clock_epoch_unix_ns`; the
//! same as its `host_time_ns` where it has one), then one column per field in the message's
//! own order: for samples (`rig_msgs/msg/Sample`, CDR or JSON) `tick`, `host_time_ns`,
//! `device_time_us`, `sequence`, `value`, `raw`, `unit`; for JSON records their keys, nested
//! objects flattened as `outer.inner`. A field a message does not have (a sample without a
//! device time, a JSON `null`) is an empty cell, which both readers take as missing (NaN).
//! Topics in any other encoding are listed as skipped, not guessed at.
//!
//! It reads the file with the `mcap` crate, not rig's typed reader, so topics rig writes but
//! does not read back (`/wheel/<n>/current_aligned`) and other programs' JSON topics come out
//! too.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use rig_daq::recorder::schema::{decode_sample, decode_sample_json, SAMPLE_SCHEMA_NAME};
use rig_daq::sample::{Quantity, Sample, Topic};
use serde::de::{Deserialize, Deserializer, MapAccess, Visitor};

use super::{AnalysisError, Result};

/// What [`export_csv`] wrote.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExportSummary {
    /// Per topic written: topic, file, rows.
    pub tables: Vec<(String, PathBuf, u64)>,
    /// Topics left out because their encoding is neither a rig sample nor JSON, with it.
    pub skipped: Vec<(String, String)>,
}

/// The CSV file name of a topic: its name without the leading `/`, `/` as `_`, and any
/// character a file name or a MATLAB reader dislikes as `_`.
pub fn file_name(topic: &str) -> String {
    let stem: String = topic
        .trim_start_matches('/')
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{}.csv", if stem.is_empty() { "_" } else { &stem })
}

/// The rig's clock epoch of a recording (`clock_epoch_unix_ns` in its `rig` metadata), ns; 0
/// when it has none, so that `time_s` is then the Unix time of the message.
fn clock_epoch_ns(path: &Path, bytes: &[u8]) -> u64 {
    /// Why the walk stopped early: the field was found, or the file could not be read.
    struct Stop;
    impl From<rig_daq::error::Error> for Stop {
        fn from(_: rig_daq::error::Error) -> Self {
            Stop
        }
    }
    let mut epoch = 0;
    // The first `rig` metadata record with the field; a file it cannot read has none.
    let _ = rig_daq::reader::for_each_record(path, bytes, |record| {
        if let Record::Metadata(m) = record {
            if m.name == "rig" {
                if let Some(ns) = m
                    .metadata
                    .get("clock_epoch_unix_ns")
                    .and_then(|v| v.parse().ok())
                {
                    epoch = ns;
                    return Err(Stop);
                }
            }
        }
        Ok(())
    });
    epoch
}

/// A JSON object with its keys in the order they come in the text.
struct Ordered(Vec<(String, serde_json::Value)>);

impl<'de> Deserialize<'de> for Ordered {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Ordered;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<Ordered, A::Error> {
                let mut out = Vec::new();
                while let Some(entry) = map.next_entry::<String, serde_json::Value>()? {
                    out.push(entry);
                }
                Ok(Ordered(out))
            }
        }
        d.deserialize_map(V)
    }
}

/// `(column, cell)` pairs of a JSON value: objects flattened with `.`, `null` empty, strings
/// as they are, arrays as JSON text.
fn flatten(prefix: &str, value: &serde_json::Value, out: &mut Vec<(String, String)>) {
    use serde_json::Value;
    match value {
        Value::Object(map) => {
            for (k, v) in map {
                flatten(&format!("{prefix}.{k}"), v, out);
            }
        }
        Value::Null => out.push((prefix.to_owned(), String::new())),
        Value::String(s) => out.push((prefix.to_owned(), s.clone())),
        other => out.push((prefix.to_owned(), other.to_string())),
    }
}

/// The columns and cells of one sample.
fn sample_cells(s: &Sample) -> Vec<(String, String)> {
    let opt = |v: Option<u64>| v.map(|v| v.to_string()).unwrap_or_default();
    [
        ("tick", s.tick.to_string()),
        ("host_time_ns", s.host_time.as_nanos().to_string()),
        ("device_time_us", opt(s.device_time_us)),
        ("sequence", opt(s.sequence)),
        ("value", s.value.to_string()),
        ("raw", s.raw.to_string()),
        ("unit", s.unit.symbol().to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect()
}

/// One open table: its columns (from the first message) and its writer.
struct Table {
    path: PathBuf,
    columns: Vec<String>,
    writer: ::csv::Writer<BufWriter<File>>,
    rows: u64,
}

impl Table {
    fn create(path: PathBuf, columns: Vec<String>) -> Result<Self> {
        let file = File::create(&path).map_err(|source| AnalysisError::Io {
            path: path.clone(),
            source,
        })?;
        let writer = ::csv::Writer::from_writer(BufWriter::new(file));
        let mut header = vec!["time_s".to_owned()];
        header.extend(columns.iter().cloned());
        let mut table = Table {
            path,
            columns,
            writer,
            rows: 0,
        };
        table.write(&header)?;
        Ok(table)
    }

    fn write(&mut self, cells: &[String]) -> Result<()> {
        self.writer
            .write_record(cells)
            .map_err(|e| csv_write(&self.path, e))
    }

    /// A row: `time_s`, then each column's cell (empty where the message lacks it).
    fn row(&mut self, time_s: f64, cells: &[(String, String)]) -> Result<()> {
        let mut row = Vec::with_capacity(self.columns.len() + 1);
        row.push(time_s.to_string());
        for c in &self.columns {
            row.push(
                cells
                    .iter()
                    .find(|(k, _)| k == c)
                    .map(|(_, v)| v.clone())
                    .unwrap_or_default(),
            );
        }
        self.write(&row)?;
        self.rows += 1;
        Ok(())
    }
}

fn csv_write(path: &Path, e: ::csv::Error) -> AnalysisError {
    match e.into_kind() {
        ::csv::ErrorKind::Io(source) => AnalysisError::Io {
            path: path.to_owned(),
            source,
        },
        other => AnalysisError::Recording {
            path: path.to_owned(),
            message: format!("{other:?}"),
        },
    }
}

/// Write every topic of the recording `mcap_path` (or only `topics`, by exact name) as a CSV
/// file in `dir` (created if missing). A topic asked for that the file does not have is
/// refused, naming the ones it has, before anything is written.
pub fn export_csv(
    mcap_path: &Path,
    dir: &Path,
    topics: Option<&[String]>,
) -> Result<ExportSummary> {
    let bytes = std::fs::read(mcap_path).map_err(|source| AnalysisError::Io {
        path: mcap_path.to_owned(),
        source,
    })?;
    if let Some(wanted) = topics {
        // The channels the data section defines (an unfinished file has no summary).
        let mut have: Vec<String> = Vec::new();
        rig_daq::reader::for_each_record(mcap_path, &bytes, |record| {
            if let Record::Channel(c) = record {
                if !have.contains(&c.topic) {
                    have.push(c.topic);
                }
            }
            Ok::<(), AnalysisError>(())
        })?;
        if let Some(missing) = wanted.iter().find(|t| !have.contains(t)) {
            let mut have = have;
            have.sort();
            return Err(AnalysisError::UnknownTopic {
                path: mcap_path.to_owned(),
                topic: missing.clone(),
                available: have,
            });
        }
    }
    std::fs::create_dir_all(dir).map_err(|source| AnalysisError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let epoch_ns = clock_epoch_ns(mcap_path, &bytes);
    let mut tables: HashMap<String, Table> = HashMap::new();
    let mut order: Vec<String> = Vec::new();
    let mut skipped: BTreeMap<String, String> = BTreeMap::new();
    let end = rig_daq::reader::for_each_message(mcap_path, &bytes, |message| {
        let channel = &message.channel;
        if topics.is_some_and(|t| !t.contains(&channel.topic)) {
            return Ok(());
        }
        let is_sample = channel
            .schema
            .as_ref()
            .is_some_and(|s| s.name == SAMPLE_SCHEMA_NAME);
        // The topic only names the decoded sample; the table's file name comes from the channel.
        let any_topic = Topic::new(0, Quantity::Current);
        let undecodable = |reason: String| AnalysisError::Recording {
            path: mcap_path.to_owned(),
            message: format!("{} message {}: {reason}", channel.topic, message.sequence),
        };
        let cells = match channel.message_encoding.as_str() {
            "cdr" if is_sample => {
                sample_cells(&decode_sample(any_topic, &message.data).map_err(undecodable)?)
            }
            "json" if is_sample => {
                sample_cells(&decode_sample_json(any_topic, &message.data).map_err(undecodable)?)
            }
            "json" => {
                let object: Ordered = serde_json::from_slice(&message.data)
                    .map_err(|e| undecodable(e.to_string()))?;
                let mut cells = Vec::new();
                for (k, v) in &object.0 {
                    flatten(k, v, &mut cells);
                }
                cells
            }
            other => {
                skipped
                    .entry(channel.topic.clone())
                    .or_insert_with(|| other.to_owned());
                return Ok(());
            }
        };
        let time_s = message.log_time.saturating_sub(epoch_ns) as f64 * 1e-9;
        let table = match tables.get_mut(&channel.topic) {
            Some(t) => t,
            None => {
                let path = dir.join(file_name(&channel.topic));
                let columns = cells.iter().map(|(k, _)| k.clone()).collect();
                order.push(channel.topic.clone());
                tables
                    .entry(channel.topic.clone())
                    .or_insert(Table::create(path, columns)?)
            }
        };
        table.row(time_s, &cells)?;
        Ok::<(), AnalysisError>(())
    })?;
    if let rig_daq::reader::End::Truncated(reason) = end {
        return Err(AnalysisError::Recording {
            path: mcap_path.to_owned(),
            message: format!(
                "damaged or cut short ({reason}); `rig recover` salvages what is whole"
            ),
        });
    }
    let mut summary = ExportSummary {
        skipped: skipped.into_iter().collect(),
        ..ExportSummary::default()
    };
    order.sort();
    for topic in order {
        let Some(mut table) = tables.remove(&topic) else {
            continue;
        };
        table.writer.flush().map_err(|source| AnalysisError::Io {
            path: table.path.clone(),
            source,
        })?;
        summary.tables.push((topic, table.path, table.rows));
    }
    Ok(summary)
}
