//! Walking a damaged or unfinished MCAP file record by record, and telling a finished one.
//!
//! [`walk`] reads the data section with its own framing (opcode, length, body) instead of the
//! `mcap` crate's linear reader, so that a record it cannot use does not end the walk: a chunk
//! whose CRC fails or whose records do not parse is skipped whole, and the walk goes on at the
//! next record (when the chunk's frame is intact) or at the next chunk found by scanning forward
//! (when it is not). Every chunk handed on has decompressed and checked its CRC, so every record
//! visited is one the writer completed.
//!
//! [`footer_problem`] says whether a file is finished: it ends with the magic and a footer whose
//! summary offsets point inside the file, after a data-end record, and whose summary parses.

use std::fs::File;
use std::io::{self, SeekFrom};
use std::os::unix::fs::FileExt;

use mcap::records::{op, Record};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};

/// The 8 bytes that open and close every MCAP file.
pub(crate) const MAGIC: &[u8] = mcap::MAGIC;
/// Opcode and record length.
const FRAME: u64 = 9;
/// A footer record and the end magic: opcode, length, three fields, magic.
const FOOTER_AND_MAGIC: u64 = FRAME + 20 + 8;
/// A data-end record: opcode, length, CRC.
const DATA_END: u64 = FRAME + 4;
/// The largest record accepted (rig's chunks are 1 MiB before compression).
const RECORD_LIMIT: u64 = 1 << 30;
/// How much the forward scan for the next chunk reads at a time.
const SCAN_WINDOW: usize = 64 * 1024;

/// A stretch of the input that [`walk`] skipped and the walk went on after.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Skipped {
    /// Byte offset of the first byte skipped.
    pub offset: u64,
    /// Bytes skipped.
    pub bytes: u64,
    /// Chunks lost in it: 1 for a chunk whose frame was intact, else 0 (unknown).
    pub chunks: u64,
    /// Messages lost in it, counted from the message indexes that follow a lost chunk (0 when
    /// there are none to count).
    pub messages: u64,
    /// What was wrong with the first record skipped.
    pub reason: String,
}

/// How a walk ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum WalkEnd {
    /// At a data-end record at this offset.
    DataEnd(u64),
    /// At the end of the input, after a complete record.
    BetweenRecords,
    /// Inside a record (or at a damaged one with no chunk after it), at this offset.
    Cut { offset: u64, reason: String },
}

/// What [`walk`] found besides the records it visited.
#[derive(Clone, Debug)]
pub(crate) struct Walk {
    pub end: WalkEnd,
    pub skipped: Vec<Skipped>,
    /// Records visited (schemas, channels, messages, metadata, attachments, ...).
    pub visited: u64,
}

/// Read `buf.len()` bytes at `offset`, or fewer at the end of the file; the count read.
fn read_at(file: &File, offset: u64, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match file.read_at(&mut buf[got..], offset + got as u64) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Opcode and length of the record at `offset` (`len` bytes in the file, at least `offset + 9`).
fn frame_at(file: &File, offset: u64) -> io::Result<(u8, u64)> {
    let mut head = [0u8; FRAME as usize];
    let got = read_at(file, offset, &mut head)?;
    if got < head.len() {
        return Err(io::ErrorKind::UnexpectedEof.into());
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&head[1..]);
    Ok((head[0], u64::from_le_bytes(len)))
}

/// The body of the record at `offset` whose frame said `rlen` bytes.
fn body_at(file: &File, offset: u64, rlen: u64) -> io::Result<Vec<u8>> {
    let n = usize::try_from(rlen).map_err(|_| io::Error::from(io::ErrorKind::OutOfMemory))?;
    let mut body = vec![0u8; n];
    if read_at(file, offset + FRAME, &mut body)? < n {
        return Err(io::ErrorKind::UnexpectedEof.into());
    }
    Ok(body)
}

/// Decompress a chunk record's body, check its CRC and parse every record in it; all or nothing.
fn open_chunk(body: &[u8]) -> Result<Vec<Record<'static>>, String> {
    // `chunk` checks the header's sizes against the body and grows its memory with what it
    // decompresses; every inner record's lengths are checked before the `mcap` crate parses it
    // (the crate reserves a string's stated length before reading it: found by fuzzing,
    // fuzz/regressions/mcap_file/).
    let inner = crate::chunk::decompress(body)?;
    let mut records = Vec::new();
    for record in crate::chunk::records(&inner) {
        let (opcode, data) = record?;
        crate::reader::check_lengths(opcode, data)
            .map_err(|e| format!("record {opcode:#04x} inside: {e}"))?;
        let record = mcap::parse_record(opcode, data).map_err(|e| e.to_string())?;
        records.push(record.into_owned());
    }
    Ok(records)
}

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    let s = b.get(at..at + 8)?;
    let mut a = [0u8; 8];
    a.copy_from_slice(s);
    Some(u64::from_le_bytes(a))
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    let s = b.get(at..at + 4)?;
    let mut a = [0u8; 4];
    a.copy_from_slice(s);
    Some(u32::from_le_bytes(a))
}

/// True when `head` (starting at a chunk's opcode) frames a chunk of `rlen` bytes consistently:
/// a known compression and a compressed size that fills the record exactly. Cheap enough to try
/// at every `0x06` byte of a damaged stretch before reading a body.
fn chunk_frame_plausible(head: &[u8], rlen: u64) -> bool {
    // start, end, uncompressed size (u64 each), uncompressed CRC (u32), compression string.
    let at = FRAME as usize + 8 + 8 + 8 + 4;
    let Some(clen) = le_u32(head, at) else {
        return false;
    };
    let Some(name) = head.get(at + 4..at + 4 + clen as usize) else {
        return false;
    };
    if !matches!(name, b"" | b"zstd" | b"lz4") {
        return false;
    }
    let header_len = (at + 4 + clen as usize + 8) as u64 - FRAME;
    le_u64(head, at + 4 + clen as usize)
        .is_some_and(|size| size.checked_add(header_len) == Some(rlen))
}

/// The offset of the first chunk at or after `from` that frames, decompresses and checks, if
/// any.
fn find_chunk(file: &File, from: u64, len: u64) -> io::Result<Option<u64>> {
    // Room for a chunk's frame and header (with a 4-byte compression name) past the window.
    const HEAD: usize = FRAME as usize + 44;
    let mut base = from;
    let mut window = vec![0u8; SCAN_WINDOW + HEAD];
    while base + FRAME <= len {
        let got = read_at(file, base, &mut window)?;
        let scan = got.min(SCAN_WINDOW);
        for i in (0..scan).filter(|&i| window[i] == op::CHUNK) {
            let at = base + i as u64;
            let Some(rlen) = le_u64(&window[..got], i + 1) else {
                continue;
            };
            if rlen > len.saturating_sub(at + FRAME)
                || rlen > RECORD_LIMIT
                || !chunk_frame_plausible(&window[i..got], rlen)
            {
                continue;
            }
            if open_chunk(&body_at(file, at, rlen)?).is_ok() {
                return Ok(Some(at));
            }
        }
        if got < window.len() {
            return Ok(None);
        }
        base += SCAN_WINDOW as u64;
    }
    Ok(None)
}

/// Walk the data section of `file` (`len` bytes, starting with the magic) from its first record,
/// handing each schema, channel, message, metadata and attachment record to `visit`, skipping
/// damaged chunks. Stops at the data-end record or the end of the file; an error from `visit`
/// (or from reading the file) stops it and is returned.
pub(crate) fn walk<E>(
    file: &File,
    len: u64,
    mut visit: impl FnMut(Record<'static>) -> Result<(), E>,
    io_err: impl Fn(io::Error) -> E,
) -> Result<Walk, E> {
    let mut walk = Walk {
        end: WalkEnd::BetweenRecords,
        skipped: Vec::new(),
        visited: 0,
    };
    let mut pos = MAGIC.len() as u64;
    // After a skip: the next record must be a chunk that checks (or the message indexes and
    // data end that may follow a lost chunk), not just anything that parses.
    let mut suspect = false;
    // The skipped chunk whose message indexes are being counted.
    let mut counting: Option<usize> = None;
    loop {
        let remaining = len - pos;
        if remaining == 0 {
            walk.end = WalkEnd::BetweenRecords;
            break;
        }
        if remaining < FRAME {
            walk.end = WalkEnd::Cut {
                offset: pos,
                reason: format!("the last {remaining} bytes are less than a record's frame"),
            };
            break;
        }
        let (opcode, rlen) = frame_at(file, pos).map_err(&io_err)?;
        let fits = rlen <= remaining - FRAME && rlen <= RECORD_LIMIT;
        let known = (op::HEADER..=op::DATA_END).contains(&opcode);
        let problem = if !known {
            Some(format!("unknown opcode {opcode:#04x}"))
        } else if !fits {
            Some(format!(
                "a record (opcode {opcode:#04x}) of {rlen} bytes where {} remain",
                remaining - FRAME
            ))
        } else {
            let body = body_at(file, pos, rlen).map_err(&io_err)?;
            if opcode == op::CHUNK {
                match open_chunk(&body) {
                    Ok(records) => {
                        for r in records {
                            walk.visited += 1;
                            visit(r)?;
                        }
                        suspect = false;
                        counting = None;
                        None
                    }
                    Err(e) => Some(format!("damaged chunk: {e}")),
                }
            } else {
                let parsed = crate::reader::check_lengths(opcode, &body)
                    .map_err(|e| e.to_string())
                    .and_then(|()| mcap::parse_record(opcode, &body).map_err(|e| e.to_string()));
                match parsed {
                    Ok(Record::DataEnd(_)) => {
                        walk.end = WalkEnd::DataEnd(pos);
                        break;
                    }
                    Ok(Record::MessageIndex(index)) => {
                        if let Some(s) = counting.and_then(|i| walk.skipped.get_mut(i)) {
                            s.messages += index.records.len() as u64;
                        }
                        None
                    }
                    Ok(_) if suspect => Some(format!(
                        "a record (opcode {opcode:#04x}) right after a damaged stretch"
                    )),
                    // Only the first record of the file is the header; a summary record means
                    // the data section ended without its data-end record.
                    Ok(Record::Header(_)) | Ok(Record::Footer(_)) => None,
                    Ok(r) => {
                        walk.visited += 1;
                        visit(r.into_owned())?;
                        counting = None;
                        None
                    }
                    Err(e) => Some(format!("damaged record (opcode {opcode:#04x}): {e}")),
                }
            }
        };
        let Some(reason) = problem else {
            pos += FRAME + rlen;
            continue;
        };
        // A damaged record whose frame is intact ends where its frame says; else scan forward.
        let framed = known && fits;
        let next = if framed {
            Some(pos + FRAME + rlen)
        } else {
            find_chunk(file, pos + 1, len).map_err(&io_err)?
        };
        match next {
            Some(next) => {
                let lost_chunk = framed && opcode == op::CHUNK;
                walk.skipped.push(Skipped {
                    offset: pos,
                    bytes: next - pos,
                    chunks: u64::from(lost_chunk),
                    messages: 0,
                    reason,
                });
                counting = lost_chunk.then_some(walk.skipped.len() - 1);
                suspect = true;
                pos = next;
            }
            None => {
                walk.end = WalkEnd::Cut {
                    offset: pos,
                    reason,
                };
                break;
            }
        }
    }
    Ok(walk)
}

/// `None` when `file` (`len` bytes) is finished: it ends with the magic after a footer whose
/// summary offsets point inside the file, right after a data-end record, and whose summary
/// section parses. Otherwise what is missing or wrong, in words.
pub(crate) fn footer_problem(file: &File, len: u64) -> io::Result<Option<String>> {
    let min = MAGIC.len() as u64 + DATA_END + FOOTER_AND_MAGIC;
    if len < min {
        return Ok(Some(format!(
            "{len} bytes, shorter than the smallest finished file ({min})"
        )));
    }
    let footer_at = len - FOOTER_AND_MAGIC;
    let mut tail = [0u8; FOOTER_AND_MAGIC as usize];
    if read_at(file, footer_at, &mut tail)? < tail.len() {
        return Err(io::ErrorKind::UnexpectedEof.into());
    }
    if &tail[29..] != MAGIC {
        return Ok(Some("no end magic (cut before its end)".into()));
    }
    if tail[0] != op::FOOTER || le_u64(&tail, 1) != Some(20) {
        return Ok(Some(format!(
            "no footer record before the end magic (byte {footer_at})"
        )));
    }
    let summary_start = le_u64(&tail, 9).unwrap_or(0);
    let offsets_start = le_u64(&tail, 17).unwrap_or(0);
    let data_end_before = if summary_start == 0 {
        footer_at
    } else {
        summary_start
    };
    if summary_start != 0 && !(min - FOOTER_AND_MAGIC..=footer_at).contains(&summary_start) {
        return Ok(Some(format!(
            "the footer's summary start {summary_start} is outside the file's {len} bytes"
        )));
    }
    if offsets_start != 0 && !(summary_start.max(1)..=footer_at).contains(&offsets_start) {
        return Ok(Some(format!(
            "the footer's summary offsets start {offsets_start} is outside the summary \
             ({summary_start}..{footer_at})"
        )));
    }
    let (opcode, rlen) = frame_at(file, data_end_before - DATA_END)?;
    if opcode != op::DATA_END || rlen != 4 {
        return Ok(Some(format!(
            "no data-end record before byte {data_end_before}"
        )));
    }
    Ok(read_summary(file, len)?.err())
}

/// Every record of the summary section (from the footer's summary start to the footer) framed
/// inside it and with its length fields inside the record ([`crate::reader::check_lengths`]):
/// the crate's summary reader reserves a string's stated length before it reads it, so a
/// damaged channel topic length in the summary asked for 4 GiB. Files too short for a footer,
/// or whose footer says there is no summary, pass (the crate's reader says what is wrong).
fn summary_lengths(file: &File, len: u64) -> io::Result<Result<(), String>> {
    let Some(footer_at) = len.checked_sub(FOOTER_AND_MAGIC) else {
        return Ok(Ok(()));
    };
    let mut tail = [0u8; FOOTER_AND_MAGIC as usize];
    if read_at(file, footer_at, &mut tail)? < tail.len() || tail[0] != op::FOOTER {
        return Ok(Ok(()));
    }
    let mut pos = le_u64(&tail, 9).unwrap_or(0);
    if pos == 0 || pos > footer_at {
        return Ok(Ok(()));
    }
    while pos < footer_at {
        if footer_at - pos < FRAME {
            return Ok(Err(format!(
                "the summary ends inside a record's frame at byte {pos}"
            )));
        }
        let (opcode, rlen) = frame_at(file, pos)?;
        if rlen > footer_at - pos - FRAME || rlen > RECORD_LIMIT {
            return Ok(Err(format!(
                "the summary's record 0x{opcode:02x} at byte {pos} says {rlen} bytes, past the \
                 footer at {footer_at}"
            )));
        }
        let body = body_at(file, pos, rlen)?;
        if let Err(e) = crate::reader::check_lengths(opcode, &body) {
            return Ok(Err(format!(
                "the summary's record 0x{opcode:02x} at byte {pos} is damaged: {e}"
            )));
        }
        pos += FRAME + rlen;
    }
    Ok(Ok(()))
}

/// The summary section of `file` as the `mcap` crate reads it (`None`: the footer says there
/// is none), or why it does not parse.
pub(crate) fn read_summary(
    file: &File,
    len: u64,
) -> io::Result<Result<Option<mcap::Summary>, String>> {
    if let Err(e) = summary_lengths(file, len)? {
        return Ok(Err(e));
    }
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(RECORD_LIMIT as usize),
    );
    let mut pos = 0u64;
    while let Some(event) = reader.next_event() {
        match event {
            Err(e) => return Ok(Err(format!("the summary does not parse: {e}"))),
            Ok(SummaryReadEvent::ReadRequest(n)) => {
                // A piece at a time, as in `reader::scan`: memory follows the file, not a length.
                let got = read_at(file, pos, reader.insert(n.min(crate::reader::READ_PIECE)))?;
                reader.notify_read(got);
                pos += got as u64;
            }
            Ok(SummaryReadEvent::SeekRequest(to)) => {
                let target = match to {
                    SeekFrom::Start(p) => Some(p),
                    SeekFrom::End(d) => len.checked_add_signed(d),
                    SeekFrom::Current(d) => pos.checked_add_signed(d),
                };
                match target {
                    Some(p) if p <= len => {
                        pos = p;
                        reader.notify_seeked(p);
                    }
                    _ => return Ok(Err(format!("the summary points outside the file ({to:?})"))),
                }
            }
        }
    }
    Ok(Ok(reader.finish()))
}
