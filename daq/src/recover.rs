//! Salvaging an unfinished or damaged MCAP file into a complete one.
//!
//! A recorder killed with SIGKILL leaves a file without summary or footer, often ending inside a
//! half-written chunk; a bad disk or a bad copy can damage a chunk in the middle. [`recover`]
//! reads the file front to back with its own framing (see `salvage`): every chunk that
//! decompresses and checks its CRC is kept, a damaged one is skipped whole and the walk goes on
//! at the next chunk, and every skip is reported ([`Skipped`]: where, how many bytes, chunks and
//! messages). It rewrites every schema, channel, message, metadata record and attachment it
//! finds, ids unchanged, into a new file that the `mcap` writer finishes with a full summary
//! (chunk indexes, statistics). The input is never modified, and nothing a recording names (a path
//! in its metadata, say) is ever opened.
//!
//! A file is *finished* ([`End::Finished`]) only when it ends with the magic after a footer whose
//! summary offsets point inside the file and whose summary parses ([`is_finished`]); a file cut
//! anywhere before its end is unfinished and salvaged.
//!
//! ```no_run
//! let report = rig_daq::recover::recover("run.mcap".as_ref(), None).unwrap();
//! println!("{} messages into {}", report.messages, report.output.display());
//! ```

mod salvage;

use std::collections::{HashMap, HashSet};
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::Record;

use crate::error::{Error, Result};
use crate::reader::End;
pub(crate) use salvage::footer_problem;
pub use salvage::Skipped;
use salvage::{read_summary, walk, WalkEnd, MAGIC};

/// What [`recover`] did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecoverReport {
    /// The finished file written.
    pub output: PathBuf,
    /// Messages copied.
    pub messages: u64,
    /// Metadata records copied.
    pub metadata: u64,
    /// Attachments copied.
    pub attachments: u64,
    /// Log time of the last message copied (ns), if any.
    pub last_log_time: Option<u64>,
    /// How the input ended: [`End::Finished`] only for a file with an intact footer and summary.
    pub input_end: End,
    /// Damaged stretches skipped, in file order (a cut end is not one: see `input_end`).
    pub skipped: Vec<Skipped>,
    /// Messages dropped because their channel's record was in a damaged stretch.
    pub orphaned: u64,
    /// Messages dropped because their contents do not decode as their topic's (whole records
    /// whose bytes are damaged, e.g. an empty `/daq/timing` message): copied, they would make
    /// the recovered file unreadable to rig.
    pub undecodable: u64,
    /// The first undecodable message: its topic, sequence number and why.
    pub first_undecodable: Option<String>,
    /// Messages the input's own summary counts, when its summary is intact.
    pub expected_messages: Option<u64>,
}

impl RecoverReport {
    /// Messages lost: exact when the input's summary counted them, else those known lost (the
    /// message indexes after damaged chunks, and orphans); a cut end loses an unknown number.
    pub fn lost_messages(&self) -> u64 {
        match self.expected_messages {
            Some(n) => n.saturating_sub(self.messages),
            None => {
                self.skipped.iter().map(|s| s.messages).sum::<u64>()
                    + self.orphaned
                    + self.undecodable
            }
        }
    }
}

/// `run.mcap` → `run.recovered.mcap`.
pub fn default_output(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    input.with_file_name(format!("{stem}.recovered.mcap"))
}

/// True when `path` is a finished MCAP file: it ends with the magic after a footer whose
/// summary offsets point inside the file, after a data-end record, and whose summary section
/// (if any) parses. Reads only the start and the summary, not the data.
pub fn is_finished(path: &Path) -> Result<bool> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let problem = footer_problem(&file, len).map_err(|e| Error::io(path, e))?;
    Ok(problem.is_none() && check_start(path, &file, len).is_ok())
}

/// Refuse a file that is empty, shorter than the magic or does not start with it.
fn check_start(path: &Path, file: &File, len: u64) -> Result<()> {
    use std::os::unix::fs::FileExt;
    match len {
        0 => {
            return Err(Error::EmptyFile {
                path: path.to_path_buf(),
            })
        }
        1..8 => {
            return Err(Error::TooShort {
                path: path.to_path_buf(),
                len,
            })
        }
        _ => {}
    }
    let mut head = [0u8; 8];
    file.read_exact_at(&mut head, 0)
        .map_err(|e| Error::io(path, e))?;
    if head != MAGIC {
        return Err(Error::NotMcap {
            path: path.to_path_buf(),
            first_bytes: head.to_vec(),
        });
    }
    Ok(())
}

/// Rewrite what is complete in `input` into `output` (default [`default_output`]), which must not
/// exist yet.
///
/// Refuses, writing nothing, a file that is empty ([`Error::EmptyFile`]), shorter than the
/// magic ([`Error::TooShort`]), not MCAP ([`Error::NotMcap`]) or holds nothing after its header
/// ([`Error::HeaderOnly`]). On any error the half-written output is removed, so a retry is
/// never blocked by it.
pub fn recover(input: &Path, output: Option<&Path>) -> Result<RecoverReport> {
    let output = output.map_or_else(|| default_output(input), Path::to_path_buf);
    let file = File::open(input).map_err(|e| Error::io(input, e))?;
    let len = file.metadata().map_err(|e| Error::io(input, e))?.len();
    check_start(input, &file, len)?;
    let out_file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&output)
        .map_err(|e| Error::io(&output, e))?;
    let result = rewrite(input, &file, len, out_file, &output);
    if result.is_err() {
        // Best effort: the error being returned says what went wrong; a file we created and
        // could not finish is no use to anyone.
        let _ = std::fs::remove_file(&output);
    }
    result
}

fn rewrite(
    input: &Path,
    file: &File,
    len: u64,
    out_file: File,
    output: &Path,
) -> Result<RecoverReport> {
    let in_err = |e| Error::io(input, e);
    let out_err = |e| Error::mcap(output, e);
    let footer = footer_problem(file, len).map_err(in_err)?;
    // An intact summary names every schema and channel, even those whose records were lost.
    let summary = match footer {
        None => read_summary(file, len).map_err(in_err)?.ok().flatten(),
        Some(_) => None,
    };
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .create(BufWriter::new(out_file))
        .map_err(out_err)?;
    let mut report = RecoverReport {
        output: output.to_path_buf(),
        messages: 0,
        metadata: 0,
        attachments: 0,
        last_log_time: None,
        input_end: End::Unfinished,
        skipped: Vec::new(),
        orphaned: 0,
        undecodable: 0,
        first_undecodable: None,
        expected_messages: summary
            .as_ref()
            .and_then(|s| s.stats.as_ref())
            .map(|s| s.message_count),
    };
    let mut schemas: HashSet<u16> = HashSet::new();
    // Each channel's topic and message encoding, to check a message decodes before it is copied.
    let mut channels: HashMap<u16, (String, String)> = HashMap::new();
    if let Some(summary) = &summary {
        let mut by_id: Vec<_> = summary.schemas.values().collect();
        by_id.sort_by_key(|s| s.id);
        for s in by_id {
            writer
                .add_schema_with_id(s.id, &s.name, &s.encoding, &s.data)
                .map_err(out_err)?;
            schemas.insert(s.id);
        }
        let mut by_id: Vec<_> = summary.channels.values().collect();
        by_id.sort_by_key(|c| c.id);
        for c in by_id {
            let schema_id = c.schema.as_ref().map_or(0, |s| s.id);
            writer
                .add_channel_with_id(c.id, schema_id, &c.topic, &c.message_encoding, &c.metadata)
                .map_err(out_err)?;
            channels.insert(c.id, (c.topic.clone(), c.message_encoding.clone()));
        }
    }
    let walked = walk(
        file,
        len,
        |record| {
            match record {
                Record::Schema { header, data } => {
                    writer
                        .add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                        .map_err(out_err)?;
                    schemas.insert(header.id);
                }
                // A channel whose schema was lost cannot be written; its messages are counted
                // as orphans.
                Record::Channel(c) if c.schema_id == 0 || schemas.contains(&c.schema_id) => {
                    writer
                        .add_channel_with_id(
                            c.id,
                            c.schema_id,
                            &c.topic,
                            &c.message_encoding,
                            &c.metadata,
                        )
                        .map_err(out_err)?;
                    channels.insert(c.id, (c.topic, c.message_encoding));
                }
                Record::Message { header, data } => {
                    let Some((topic, encoding)) = channels.get(&header.channel_id) else {
                        report.orphaned += 1;
                        return Ok(());
                    };
                    if let Err(why) = crate::reader::message_decodes(topic, encoding, &data) {
                        report.undecodable += 1;
                        report.first_undecodable.get_or_insert_with(|| {
                            format!("{topic} message {}: {why}", header.sequence)
                        });
                        return Ok(());
                    }
                    writer
                        .write_to_known_channel(&header, &data)
                        .map_err(out_err)?;
                    report.messages += 1;
                    report.last_log_time = Some(header.log_time);
                }
                Record::Metadata(m) => {
                    writer.write_metadata(&m).map_err(out_err)?;
                    report.metadata += 1;
                }
                Record::Attachment { header, data, .. } => {
                    writer
                        .attach(&mcap::Attachment {
                            log_time: header.log_time,
                            create_time: header.create_time,
                            name: header.name,
                            media_type: header.media_type,
                            data,
                        })
                        .map_err(out_err)?;
                    report.attachments += 1;
                }
                _ => {}
            }
            Ok(())
        },
        in_err,
    )?;
    if walked.visited == 0 && summary.is_none() {
        return Err(Error::HeaderOnly {
            path: input.to_path_buf(),
            len,
        });
    }
    report.skipped = walked.skipped;
    report.input_end = match (walked.end, footer) {
        (WalkEnd::DataEnd(_), None) => End::Finished,
        (WalkEnd::DataEnd(at), Some(problem)) => End::Truncated(format!(
            "the data section is complete (data end at byte {at}) but its summary or footer is \
             not: {problem}"
        )),
        (WalkEnd::BetweenRecords, _) => End::Unfinished,
        (WalkEnd::Cut { offset, reason }, _) => {
            End::Truncated(format!("at byte {offset}: {reason}"))
        }
    };
    writer.finish().map_err(out_err)?;
    let out = writer
        .into_inner()
        .into_inner()
        .map_err(|e| Error::io(output, e.into_error()))?;
    out.sync_all().map_err(|e| Error::io(output, e))?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_name_sits_beside_the_input() {
        assert_eq!(
            default_output(Path::new("/data/run-003.mcap")),
            PathBuf::from("/data/run-003.recovered.mcap")
        );
    }

    #[test]
    fn a_failed_recovery_leaves_no_output_behind() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("garbage.mcap");
        std::fs::write(&input, b"Carrots and other things that are not MCAP").unwrap();
        let err = recover(&input, None).unwrap_err();
        assert!(err.to_string().contains("garbage.mcap"), "{err}");
        assert!(!default_output(&input).exists());
        // And so a second try fails the same way, not with "File exists".
        let again = recover(&input, None).unwrap_err();
        assert_eq!(again.to_string(), err.to_string());
    }
}
