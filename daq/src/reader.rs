//! Reading rig's MCAP recordings back.
//!
//! [`read`] returns everything in a file as rig's own types: the [`Sample`]s of every
//! `/wheel/<n>/<quantity>` topic, the `/daq/timing`, `/daq/gaps`, `/daq/events`,
//! `/link/<module>/health`, `/link/<module>/clock`, `/model/pose` and `/model/twist` records, the
//! metadata and the attachments. It reads the file front to back, so it also reads an
//! unfinished file (a killed recorder) up to its last complete chunk, and says so in
//! [`Recording::end`]. [`for_each`] streams the same items one by one, for files too long to
//! hold in memory.
//!
//! ```no_run
//! let rec = rig_daq::reader::read("run.mcap").unwrap();
//! let amps: Vec<f64> = rec.samples.iter().map(|s| s.value).collect();
//! println!("{} samples, {:?}", amps.len(), rec.end);
//! ```

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{Error, Result};
use crate::recorder::schema::{
    self, ClockRecord, EventRecord, GapRecord, HealthRecord, PoseRecord, TimingRecord, TwistRecord,
};
use crate::recorder::SessionAttachment;
use crate::sample::{BodyState, Sample, Topic};

/// How the data section of a file ended.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum End {
    /// A data-end record: the recorder finished the file.
    Finished,
    /// The file stops after a complete record without a data-end record (killed between chunks).
    #[default]
    Unfinished,
    /// The file stops inside a record (killed mid-chunk) or a record is damaged; everything before
    /// it was read. The reason says what the reader met.
    Truncated(String),
}

/// Everything in one recording file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recording {
    /// Samples, in file order.
    pub samples: Vec<Sample>,
    /// `/daq/timing` records.
    pub timing: Vec<TimingRecord>,
    /// `/daq/gaps` records.
    pub gaps: Vec<GapRecord>,
    /// `/daq/events` records (stop causes, moves, marks).
    pub events: Vec<EventRecord>,
    /// `/link/<module>/health` records with their module name.
    pub health: Vec<(String, HealthRecord)>,
    /// `/link/<module>/clock` records with their module name.
    pub clock: Vec<(String, ClockRecord)>,
    /// `/model/pose` records (a HIL run's model), in file order.
    pub pose: Vec<PoseRecord>,
    /// `/model/twist` records, in file order.
    pub twist: Vec<TwistRecord>,
    /// Metadata records by name (`rig`: version, host, ...).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments (the config, calibrations, ...).
    pub attachments: Vec<SessionAttachment>,
    /// Messages per topic, every topic including ones rig does not know.
    pub topic_counts: BTreeMap<String, u64>,
    /// How the file ended.
    pub end: End,
}

impl Recording {
    /// The samples of one topic, in file order.
    pub fn samples_of(&self, topic: Topic) -> impl Iterator<Item = &Sample> + '_ {
        self.samples.iter().filter(move |s| s.topic == topic)
    }

    /// The model's body state per tick: each `/model/pose` joined with the `/model/twist` of
    /// its tick (a pose without one is left out).
    pub fn body(&self) -> Vec<BodyState> {
        let twists: HashMap<u64, &TwistRecord> = self.twist.iter().map(|t| (t.tick, t)).collect();
        self.pose
            .iter()
            .filter_map(|p| Some(schema::body_state(p, twists.get(&p.tick)?)))
            .collect()
    }

    /// An attachment's bytes by name.
    pub fn attachment(&self, name: &str) -> Option<&[u8]> {
        self.attachments
            .iter()
            .find(|a| a.name == name)
            .map(|a| a.data.as_slice())
    }
}

#[derive(Clone, Debug)]
enum Kind {
    Sample(Topic),
    JsonSample(Topic),
    Timing,
    Gap,
    Event,
    Pose,
    Twist,
    Health(String),
    Clock(String),
    Other,
}

fn kind_of(topic: &str) -> Kind {
    if let Some(t) = Topic::parse(topic) {
        return Kind::Sample(t);
    }
    if topic == schema::TIMING_TOPIC {
        return Kind::Timing;
    }
    if topic == schema::GAPS_TOPIC {
        return Kind::Gap;
    }
    if topic == schema::EVENTS_TOPIC {
        return Kind::Event;
    }
    if topic == schema::POSE_TOPIC {
        return Kind::Pose;
    }
    if topic == schema::TWIST_TOPIC {
        return Kind::Twist;
    }
    let Some((module, leaf)) = topic.strip_prefix("/link/").and_then(|r| r.split_once('/')) else {
        return Kind::Other;
    };
    match leaf {
        "health" => Kind::Health(module.to_string()),
        "clock" => Kind::Clock(module.to_string()),
        _ => Kind::Other,
    }
}

/// How a message on `topic` with `message_encoding` is decoded.
fn channel_kind(topic: &str, message_encoding: &str) -> Kind {
    match kind_of(topic) {
        Kind::Sample(t) if message_encoding == "json" => Kind::JsonSample(t),
        k => k,
    }
}

/// One message's contents as what [`for_each`] hands out, or why they do not decode.
fn decode_item(topic: &str, kind: &Kind, data: &[u8]) -> std::result::Result<Item, String> {
    let json = |e: serde_json::Error| e.to_string();
    Ok(match kind {
        Kind::Sample(t) => Item::Sample(schema::decode_sample(*t, data)?),
        Kind::JsonSample(t) => Item::Sample(schema::decode_sample_json(*t, data)?),
        Kind::Timing => Item::Timing(serde_json::from_slice(data).map_err(json)?),
        Kind::Gap => Item::Gap(serde_json::from_slice(data).map_err(json)?),
        Kind::Event => Item::Event(serde_json::from_slice(data).map_err(json)?),
        Kind::Pose => Item::Pose(serde_json::from_slice(data).map_err(json)?),
        Kind::Twist => Item::Twist(serde_json::from_slice(data).map_err(json)?),
        Kind::Health(m) => Item::Health(m.clone(), serde_json::from_slice(data).map_err(json)?),
        Kind::Clock(m) => Item::Clock(m.clone(), serde_json::from_slice(data).map_err(json)?),
        Kind::Other => Item::Other {
            topic: topic.to_owned(),
        },
    })
}

/// Whether rig's reader decodes a message on `topic` (sent with `message_encoding`) holding
/// `data`, and if not why: what `rig recover` checks before it copies a message, so that the
/// file it writes reads back.
pub(crate) fn message_decodes(
    topic: &str,
    message_encoding: &str,
    data: &[u8],
) -> std::result::Result<(), String> {
    decode_item(topic, &channel_kind(topic, message_encoding), data).map(|_| ())
}

/// One thing found in a recording, handed out by [`for_each`] in file order.
#[derive(Clone, Debug, PartialEq)]
pub enum Item {
    /// A sample.
    Sample(Sample),
    /// A `/daq/timing` record.
    Timing(TimingRecord),
    /// A `/daq/gaps` record.
    Gap(GapRecord),
    /// A `/daq/events` record.
    Event(EventRecord),
    /// A `/model/pose` record.
    Pose(PoseRecord),
    /// A `/model/twist` record.
    Twist(TwistRecord),
    /// A `/link/<module>/health` record with its module name.
    Health(String, HealthRecord),
    /// A `/link/<module>/clock` record with its module name.
    Clock(String, ClockRecord),
    /// A metadata record: name and key/values.
    Metadata(String, BTreeMap<String, String>),
    /// An attachment.
    Attachment(SessionAttachment),
    /// A message on a topic rig does not know (counted, not decoded).
    Other {
        /// Its topic.
        topic: String,
    },
}

/// Stream a rig recording (finished or not) through `visit`, item by item, without holding it in
/// memory: for recordings too long for [`read`]. Returns how the file ended; an error from
/// `visit` stops the walk and is returned.
pub fn for_each(path: impl AsRef<Path>, mut visit: impl FnMut(Item) -> Result<()>) -> Result<End> {
    let path = path.as_ref();
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut channels: HashMap<u16, (String, Kind)> = HashMap::new();
    scan(path, BufReader::new(file), |record| {
        let item = match record {
            Record::Channel(c) => {
                let kind = channel_kind(&c.topic, &c.message_encoding);
                channels.insert(c.id, (c.topic, kind));
                return Ok(());
            }
            Record::Message { header, data } => {
                let Some((topic, kind)) = channels.get(&header.channel_id) else {
                    return Err(decode_error(
                        path,
                        "?",
                        header.sequence,
                        format!("unknown channel {}", header.channel_id),
                    ));
                };
                decode_item(topic, kind, &data)
                    .map_err(|reason| decode_error(path, topic, header.sequence, reason))?
            }
            Record::Metadata(m) => Item::Metadata(m.name, m.metadata),
            Record::Attachment { header, data, .. } => Item::Attachment(SessionAttachment {
                name: header.name,
                media_type: header.media_type,
                data: data.into_owned(),
            }),
            _ => return Ok(()),
        };
        visit(item)
    })
}

/// Read a rig recording (finished or not) into memory.
pub fn read(path: impl AsRef<Path>) -> Result<Recording> {
    let mut rec = Recording::default();
    let end = for_each(path, |item| {
        let topic = match item {
            Item::Sample(s) => {
                rec.samples.push(s);
                s.topic.name()
            }
            Item::Timing(t) => {
                rec.timing.push(t);
                schema::TIMING_TOPIC.to_string()
            }
            Item::Gap(g) => {
                rec.gaps.push(g);
                schema::GAPS_TOPIC.to_string()
            }
            Item::Event(e) => {
                rec.events.push(e);
                schema::EVENTS_TOPIC.to_string()
            }
            Item::Pose(p) => {
                rec.pose.push(p);
                schema::POSE_TOPIC.to_string()
            }
            Item::Twist(t) => {
                rec.twist.push(t);
                schema::TWIST_TOPIC.to_string()
            }
            Item::Health(m, h) => {
                let topic = schema::health_topic(&m);
                rec.health.push((m, h));
                topic
            }
            Item::Clock(m, c) => {
                let topic = schema::clock_topic(&m);
                rec.clock.push((m, c));
                topic
            }
            Item::Other { topic } => topic,
            Item::Metadata(name, m) => {
                rec.metadata.insert(name, m);
                return Ok(());
            }
            Item::Attachment(a) => {
                rec.attachments.push(a);
                return Ok(());
            }
        };
        *rec.topic_counts.entry(topic).or_insert(0) += 1;
        Ok(())
    })?;
    rec.end = end;
    Ok(rec)
}

fn decode_error(path: &Path, topic: &str, sequence: u32, reason: String) -> Error {
    Error::Decode {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        sequence,
        reason,
    }
}

/// The most [`scan`] and the salvage read from a file in one go.
pub(crate) const READ_PIECE: usize = 1 << 20;

/// What one record of the data section does to a [`scan`].
enum Step {
    Next,
    Started,
    Finished,
}

/// Walk the data section of an MCAP stream record by record, the records inside chunks included,
/// handing each to `visit`. Stops at the data-end record, at the end of the input, or at the first
/// record that is cut off or damaged; a chunk is only opened once its CRC checks, so every record
/// handed out is one the writer completed.
pub(crate) fn scan<R: Read, E: From<Error>>(
    path: &Path,
    mut input: R,
    mut visit: impl FnMut(Record<'_>) -> std::result::Result<(), E>,
) -> std::result::Result<End, E> {
    // Chunks come out whole and rig opens them (`chunk`): the crate's reader would set aside as
    // much memory as a chunk's header claims before decompressing it.
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_emit_chunks(true)
            .with_record_length_limit(1 << 30),
    );
    let mut one =
        |opcode: u8, data: &[u8]| -> std::result::Result<std::result::Result<Step, String>, E> {
            match check_lengths(opcode, data)
                .map_err(|e| format!("record 0x{opcode:02x} damaged: {e}"))
                .and_then(|()| mcap::parse_record(opcode, data).map_err(|e| e.to_string()))
            {
                Ok(Record::Header(_)) => Ok(Ok(Step::Started)),
                Ok(Record::DataEnd(_)) => Ok(Ok(Step::Finished)),
                Ok(record) => visit(record).map(|()| Ok(Step::Next)),
                Err(e) => Ok(Err(e)),
            }
        };
    let mut first_bytes: Vec<u8> = Vec::new();
    let mut total = 0u64;
    let mut started = false;
    loop {
        let event = match reader.next_event() {
            None if !started => return Err(start_error(path, first_bytes, total).into()),
            None => return Ok(End::Unfinished),
            Some(Ok(ev)) => ev,
            Some(Err(e)) => {
                if !started {
                    return Err(start_error(path, first_bytes, total).into());
                }
                return Ok(End::Truncated(e.to_string()));
            }
        };
        match event {
            LinearReadEvent::ReadRequest(n) => {
                // The reader asks for a whole record at once, as long as its length field says;
                // reading it a piece at a time keeps memory to the bytes the file really holds
                // (a damaged length of 1 GiB in a 4 KiB file is found short, not allocated).
                let buf = reader.insert(n.min(READ_PIECE));
                let got = read_some(&mut input, buf).map_err(|e| E::from(Error::io(path, e)))?;
                total += got as u64;
                if first_bytes.len() < 8 {
                    let take = (8 - first_bytes.len()).min(got);
                    first_bytes.extend_from_slice(&buf[..take]);
                }
                reader.notify_read(got);
            }
            LinearReadEvent::Record {
                opcode: mcap::records::op::CHUNK,
                data,
            } => {
                let inner = match check_lengths(mcap::records::op::CHUNK, data)
                    .and_then(|()| crate::chunk::decompress(data))
                {
                    Ok(inner) => inner,
                    Err(e) => return Ok(End::Truncated(format!("chunk damaged: {e}"))),
                };
                for record in crate::chunk::records(&inner) {
                    let step = match record {
                        Ok((opcode, data)) => one(opcode, data)?,
                        Err(e) => Err(format!("chunk damaged: {e}")),
                    };
                    match step {
                        Ok(Step::Next) => {}
                        Ok(Step::Started) => started = true,
                        Ok(Step::Finished) => return Ok(End::Finished),
                        Err(e) => return Ok(End::Truncated(e)),
                    }
                }
            }
            LinearReadEvent::Record { opcode, data } => match one(opcode, data)? {
                Ok(Step::Next) => {}
                Ok(Step::Started) => started = true,
                Ok(Step::Finished) => return Ok(End::Finished),
                Err(e) => return Ok(End::Truncated(e)),
            },
        }
    }
}

/// Every record of the MCAP file held in `bytes` (named `path` in errors), as [`for_each`] walks
/// it: the data section front to back, the records inside chunks included, each record's length
/// fields checked against its own size before the `mcap` crate parses it. For tools that read
/// other topics than rig's (`rig export`, the aligned copy `rig analyze` writes).
pub fn for_each_record<E: From<Error>>(
    path: &Path,
    bytes: &[u8],
    visit: impl FnMut(Record<'_>) -> std::result::Result<(), E>,
) -> std::result::Result<End, E> {
    scan(path, bytes, visit)
}

/// Every message of the MCAP file held in `bytes`, with its channel and schema, in file order
/// (what `mcap::MessageStream` gives, through [`for_each_record`]'s checks). A message on a
/// channel the file never defined is an error.
pub fn for_each_message<E: From<Error>>(
    path: &Path,
    bytes: &[u8],
    mut visit: impl FnMut(mcap::Message<'_>) -> std::result::Result<(), E>,
) -> std::result::Result<End, E> {
    use std::sync::Arc;
    let mut schemas: HashMap<u16, Arc<mcap::Schema<'static>>> = HashMap::new();
    let mut channels: HashMap<u16, Arc<mcap::Channel<'static>>> = HashMap::new();
    scan(path, bytes, |record| {
        match record {
            Record::Schema { header, data } => {
                schemas.insert(
                    header.id,
                    Arc::new(mcap::Schema {
                        id: header.id,
                        name: header.name,
                        encoding: header.encoding,
                        data: std::borrow::Cow::Owned(data.into_owned()),
                    }),
                );
            }
            Record::Channel(c) => {
                let schema = (c.schema_id != 0)
                    .then(|| schemas.get(&c.schema_id).cloned())
                    .flatten();
                channels.insert(
                    c.id,
                    Arc::new(mcap::Channel {
                        id: c.id,
                        topic: c.topic,
                        schema,
                        message_encoding: c.message_encoding,
                        metadata: c.metadata,
                    }),
                );
            }
            Record::Message { header, data } => {
                let Some(channel) = channels.get(&header.channel_id) else {
                    return Err(decode_error(
                        path,
                        "?",
                        header.sequence,
                        format!("unknown channel {}", header.channel_id),
                    )
                    .into());
                };
                visit(mcap::Message {
                    channel: channel.clone(),
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data,
                })?;
            }
            _ => {}
        }
        Ok(())
    })
}

/// Checks every length field of a record against the record's own size before the `mcap` crate
/// parses it: the crate reserves a string's or a byte field's stated length before it reads it,
/// so a damaged length (a few bytes of a cut or corrupted file) would ask for up to 4 GiB, which
/// a board with strict memory overcommit refuses by aborting the process.
pub(crate) fn check_lengths(opcode: u8, body: &[u8]) -> std::result::Result<(), String> {
    struct Cursor<'a>(&'a [u8]);
    impl Cursor<'_> {
        fn skip(&mut self, n: u64, what: &str) -> std::result::Result<(), String> {
            let left = self.0.len() as u64;
            if n > left {
                return Err(format!("{what} of {n} bytes, {left} left in the record"));
            }
            self.0 = &self.0[n as usize..];
            Ok(())
        }
        fn len32(&mut self, what: &str) -> std::result::Result<u64, String> {
            let b = self
                .0
                .get(..4)
                .ok_or(format!("{what}: its length is cut off"))?;
            self.0 = &self.0[4..];
            Ok(u64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
        }
        fn len64(&mut self, what: &str) -> std::result::Result<u64, String> {
            let b = self
                .0
                .get(..8)
                .ok_or(format!("{what}: its length is cut off"))?;
            self.0 = &self.0[8..];
            let mut a = [0u8; 8];
            a.copy_from_slice(b);
            Ok(u64::from_le_bytes(a))
        }
        fn string(&mut self, what: &str) -> std::result::Result<(), String> {
            let n = self.len32(what)?;
            self.skip(n, what)
        }
        /// A u32 byte length and that many bytes (a byte field, an array, a map).
        fn field32(&mut self, what: &str) -> std::result::Result<(), String> {
            let n = self.len32(what)?;
            self.skip(n, what)
        }
        /// A map of strings: its byte length, then key and value strings inside it.
        fn string_map(&mut self, what: &str) -> std::result::Result<(), String> {
            let n = self.len32(what)?;
            let start = self.0;
            self.skip(n, what)?;
            let mut inner = Cursor(&start[..n as usize]);
            while !inner.0.is_empty() {
                inner.string(what)?;
                inner.string(what)?;
            }
            Ok(())
        }
    }
    let mut c = Cursor(body);
    match opcode {
        // Header: profile, library.
        0x01 => {
            c.string("profile")?;
            c.string("library")
        }
        // Schema: id, name, encoding, data.
        0x03 => {
            c.skip(2, "schema id")?;
            c.string("schema name")?;
            c.string("schema encoding")?;
            c.field32("schema data")
        }
        // Channel: id, schema id, topic, message encoding, metadata.
        0x04 => {
            c.skip(4, "channel ids")?;
            c.string("topic")?;
            c.string("message encoding")?;
            c.string_map("channel metadata")
        }
        // Chunk: times, sizes, CRC, compression, records.
        0x06 => {
            c.skip(28, "chunk header")?;
            c.string("compression")?;
            let n = c.len64("chunk records")?;
            c.skip(n, "chunk records")
        }
        // Message index: channel id, (time, offset) array.
        0x07 => {
            c.skip(2, "channel id")?;
            c.field32("message index")
        }
        // Chunk index: times, offset, length, index offsets map, index length, compression.
        0x08 => {
            c.skip(32, "chunk index")?;
            c.field32("message index offsets")?;
            c.skip(8, "message index length")?;
            c.string("compression")
        }
        // Attachment: times, name, media type, data, CRC.
        0x09 => {
            c.skip(16, "attachment times")?;
            c.string("attachment name")?;
            c.string("media type")?;
            let n = c.len64("attachment data")?;
            c.skip(n, "attachment data")
        }
        // Attachment index: offset, length, times, data size, name, media type.
        0x0A => {
            c.skip(40, "attachment index")?;
            c.string("attachment name")?;
            c.string("media type")
        }
        // Statistics: message count (8), schema count (2), channel, attachment, metadata and
        // chunk counts (4 each), start and end times (8 each), then the per-channel counts map.
        0x0B => {
            c.skip(42, "statistics")?;
            c.field32("channel message counts")
        }
        // Metadata: name, map.
        0x0C => {
            c.string("metadata name")?;
            c.string_map("metadata")
        }
        // Metadata index: offset, length, name.
        0x0D => {
            c.skip(16, "metadata index")?;
            c.string("metadata name")
        }
        // Footer, message, summary offset, data end, and records of other opcodes: no
        // length fields, or none the crate parses.
        _ => Ok(()),
    }
}

/// Why a stream that never reached its header record is refused: empty, shorter than the
/// magic, not MCAP (with its first bytes), or the magic with its header record cut off.
fn start_error(path: &Path, first_bytes: Vec<u8>, total: u64) -> Error {
    let path = path.to_path_buf();
    match total {
        0 => Error::EmptyFile { path },
        1..8 => Error::TooShort { path, len: total },
        _ if first_bytes != mcap::MAGIC => Error::NotMcap { path, first_bytes },
        _ => Error::HeaderOnly { path, len: total },
    }
}

/// One `read`, retried on EINTR.
fn read_some<R: Read>(input: &mut R, buf: &mut [u8]) -> std::io::Result<usize> {
    loop {
        match input.read(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            r => return r,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_map_to_kinds() {
        assert!(matches!(kind_of("/wheel/1/current"), Kind::Sample(t) if t.wheel == 1));
        assert!(matches!(kind_of("/daq/timing"), Kind::Timing));
        assert!(matches!(kind_of("/daq/gaps"), Kind::Gap));
        assert!(matches!(kind_of("/model/pose"), Kind::Pose));
        assert!(matches!(kind_of("/model/twist"), Kind::Twist));
        assert!(matches!(kind_of("/link/front_left/health"), Kind::Health(m) if m == "front_left"));
        assert!(matches!(kind_of("/link/a/b/health"), Kind::Other));
        assert!(matches!(kind_of("/link/m1/clock"), Kind::Clock(m) if m == "m1"));
        assert!(matches!(kind_of("/link/m1/other"), Kind::Other));
        assert!(matches!(kind_of("/camera"), Kind::Other));
    }

    #[test]
    fn a_file_that_is_not_mcap_is_refused_with_its_first_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.mcap");
        std::fs::write(&p, b"hello, world").unwrap();
        match read(&p) {
            Err(Error::NotMcap { first_bytes, .. }) => assert_eq!(first_bytes, b"hello, w"),
            other => panic!("{other:?}"),
        }
    }
}
