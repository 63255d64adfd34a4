//! Sans-IO packet codec: instruction and status packets, byte stuffing, and a stream decoder
//! that resynchronises after garbage.
//!
//! Wire layout (both directions):
//! `FF FF FD 00 | id | len_l len_h | instruction | params… | crc_l crc_h`, where `len` counts the
//! instruction, the (stuffed) parameters and the two CRC bytes, and the CRC covers everything
//! before it. A status packet is instruction `0x55` whose first parameter is the error byte.

use super::crc::crc16;
use super::error::{Error, Result, StatusErrorKind};

/// The four header bytes (three header bytes and the reserved `0x00`).
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// Broadcast ID: every servo executes the packet.
pub const BROADCAST_ID: u8 = 0xFE;
/// Highest ID a single servo can have.
pub const MAX_ID: u8 = 252;
/// Largest length field accepted (the DYNAMIXEL SDK's receive buffer is 1024 bytes).
pub const MAX_LENGTH_FIELD: usize = 1017;
/// Bytes before the instruction: header, id, length.
const PREFIX_LEN: usize = 7;
/// The alert bit of a status packet's error byte.
pub const ALERT_BIT: u8 = 0x80;

/// Protocol 2.0 instruction codes used by rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Instruction {
    /// Check a servo exists; it answers model number and firmware version.
    Ping = 0x01,
    /// Read a control-table range.
    Read = 0x02,
    /// Write a control-table range.
    Write = 0x03,
    /// Write a range to be applied on the next Action.
    RegWrite = 0x04,
    /// Apply the registered Reg Write.
    Action = 0x05,
    /// Restore the factory defaults (option 0xFF all, 0x01 all but ID, 0x02 all but ID and
    /// baud rate).
    FactoryReset = 0x06,
    /// Restart the servo (clears Hardware Error Status, RAM back to defaults).
    Reboot = 0x08,
    /// Reset the multi-turn count (parameters `01 44 58 4C 22`).
    Clear = 0x10,
    /// The answer to an instruction.
    Status = 0x55,
    /// Read the same range from several servos (sent to the broadcast ID).
    SyncRead = 0x82,
    /// Write the same range on several servos (sent to the broadcast ID, no answer).
    SyncWrite = 0x83,
    /// Sync Read answered with one combined status packet.
    FastSyncRead = 0x8A,
    /// Read a different range from each of several servos.
    BulkRead = 0x92,
    /// Write a different range on each of several servos (no answer).
    BulkWrite = 0x93,
}

impl Instruction {
    /// The instruction byte on the wire.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The instruction for a byte, if rig knows it.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0x01 => Self::Ping,
            0x02 => Self::Read,
            0x03 => Self::Write,
            0x04 => Self::RegWrite,
            0x05 => Self::Action,
            0x06 => Self::FactoryReset,
            0x08 => Self::Reboot,
            0x10 => Self::Clear,
            0x55 => Self::Status,
            0x82 => Self::SyncRead,
            0x83 => Self::SyncWrite,
            0x8A => Self::FastSyncRead,
            0x92 => Self::BulkRead,
            0x93 => Self::BulkWrite,
            _ => return None,
        })
    }
}

/// Tracks how much of the pattern `FF FF FD` the bytes so far end with.
#[derive(Clone, Copy, Default)]
struct Pattern(u8);

impl Pattern {
    /// Feed one original (unstuffed) byte; true when it completes `FF FF FD`.
    fn step(&mut self, b: u8) -> bool {
        self.0 = match (self.0, b) {
            (0, 0xFF) => 1,
            (1, 0xFF) | (2, 0xFF) => 2,
            (2, 0xFD) => 3,
            _ => 0,
        };
        if self.0 == 3 {
            self.0 = 0;
            true
        } else {
            false
        }
    }
}

/// Byte-stuff `data` (instruction and parameters) onto `out`: after every `FF FF FD` an extra
/// `FD` is added, so a header can never appear inside a packet.
pub fn stuff(data: &[u8], out: &mut Vec<u8>) {
    let mut p = Pattern::default();
    for &b in data {
        out.push(b);
        if p.step(b) {
            out.push(0xFD);
        }
    }
}

/// Undo [`stuff`]. Fails with the offset of the byte that should have been the stuffing `FD`.
pub fn unstuff(data: &[u8]) -> std::result::Result<Vec<u8>, usize> {
    let mut out = Vec::with_capacity(data.len());
    let mut p = Pattern::default();
    let mut bytes = data.iter().enumerate();
    while let Some((_, &b)) = bytes.next() {
        out.push(b);
        if p.step(b) {
            match bytes.next() {
                Some((_, 0xFD)) => {}
                Some((i, _)) => return Err(i),
                // A packet cannot end on a bare FF FF FD: the sender would have stuffed it.
                None => return Err(data.len()),
            }
        }
    }
    Ok(out)
}

/// Append one packet (header, id, length, stuffed instruction+params, CRC) to `out`.
pub fn encode(id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) -> Result<()> {
    let start = out.len();
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&[0, 0]);
    let body_start = out.len();
    out.push(instruction);
    // Stuff instruction and params as one run (the instruction byte is never FF or FD in
    // practice, but the pattern is tracked across it as the protocol says).
    let mut p = Pattern::default();
    p.step(instruction);
    for &b in params {
        out.push(b);
        if p.step(b) {
            out.push(0xFD);
        }
    }
    let len = out.len() - body_start + 2;
    if len > MAX_LENGTH_FIELD {
        out.truncate(start);
        return Err(Error::TooLong {
            len,
            max: MAX_LENGTH_FIELD,
        });
    }
    let len_bytes = (len as u16).to_le_bytes();
    out[start + 5] = len_bytes[0];
    out[start + 6] = len_bytes[1];
    let crc = crc16(&out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(())
}

/// One decoded packet, unstuffed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    /// The ID field.
    pub id: u8,
    /// The instruction byte.
    pub instruction: u8,
    /// The parameters (for a status packet: error byte first).
    pub params: Vec<u8>,
}

impl Packet {
    /// Encode this packet onto `out`.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        encode(self.id, self.instruction, &self.params, out)
    }
}

/// A status packet: the answer of one servo.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    /// The answering servo.
    pub id: u8,
    /// The error byte: alert bit 0x80 and error number in bits 0..6.
    pub error: u8,
    /// The data (for Read and Sync Read, the bytes read; for Ping, model number and firmware).
    pub params: Vec<u8>,
}

impl Status {
    /// Interpret a packet as a status packet.
    pub fn from_packet(p: Packet) -> Result<Self> {
        if p.instruction != Instruction::Status.code() || p.params.is_empty() {
            return Err(Error::NotStatus {
                id: p.id,
                instruction: p.instruction,
                params: p.params.len(),
            });
        }
        let mut params = p.params;
        let error = params.remove(0);
        Ok(Status {
            id: p.id,
            error,
            params,
        })
    }

    /// Encode as a status packet onto `out` (used by the mock servos).
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        let mut params = Vec::with_capacity(self.params.len() + 1);
        params.push(self.error);
        params.extend_from_slice(&self.params);
        encode(self.id, Instruction::Status.code(), &params, out)
    }

    /// The status as a result: an error number becomes [`Error::Status`], a bare alert bit
    /// becomes [`Error::Alert`] (keeping the data), otherwise the status itself.
    pub fn check(self) -> Result<Self> {
        if let Some(kind) = StatusErrorKind::from_error_byte(self.error) {
            return Err(Error::Status {
                id: self.id,
                error: self.error,
                kind,
            });
        }
        if self.error & ALERT_BIT != 0 {
            return Err(Error::Alert {
                id: self.id,
                error: self.error,
                params: self.params,
            });
        }
        Ok(self)
    }
}

/// What the decoder has seen, for link-health reporting.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Packets decoded with a good CRC.
    pub packets: u64,
    /// Candidate packets rejected for a CRC mismatch.
    pub crc_errors: u64,
    /// Packets with a good CRC but broken byte stuffing.
    pub stuffing_errors: u64,
    /// Times the decoder dropped bytes to look for the next header.
    pub resyncs: u64,
    /// Bytes dropped while resynchronising.
    pub bytes_skipped: u64,
}

/// Stream decoder: push bytes as they arrive, pull packets out.
///
/// After garbage or a damaged packet it drops bytes up to the next header, dropping a failed
/// candidate's header only one byte at a time so a real header inside it is still found. A
/// false header whose length field is plausible holds back later packets until that many
/// bytes have arrived (then its CRC fails and decoding resumes).
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: Vec<u8>,
    max_length_field: usize,
    stats: DecoderStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// A decoder accepting length fields up to [`MAX_LENGTH_FIELD`].
    pub fn new() -> Self {
        Self::with_max_length(MAX_LENGTH_FIELD)
    }

    /// A decoder accepting length fields up to `max_length_field` (at least 3). A smaller limit
    /// makes false headers in garbage cheaper.
    pub fn with_max_length(max_length_field: usize) -> Self {
        Decoder {
            buf: Vec::new(),
            max_length_field: max_length_field.max(3),
            stats: DecoderStats::default(),
        }
    }

    /// Append received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes buffered but not yet decoded.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Drop everything buffered (counted as skipped).
    pub fn clear(&mut self) {
        if !self.buf.is_empty() {
            self.skip(self.buf.len());
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    fn skip(&mut self, n: usize) {
        self.buf.drain(..n);
        self.stats.resyncs += 1;
        self.stats.bytes_skipped += n as u64;
    }

    /// The next packet, a damaged candidate (`Some(Err)`, already skipped), or `None` when more
    /// bytes are needed.
    pub fn next_packet(&mut self) -> Option<Result<Packet>> {
        loop {
            match self.buf.windows(4).position(|w| w == HEADER) {
                Some(0) => {}
                Some(p) => self.skip(p),
                None => {
                    // Keep a tail that could be the start of a header.
                    let keep = (1..=3.min(self.buf.len()))
                        .rev()
                        .find(|&k| self.buf[self.buf.len() - k..] == HEADER[..k])
                        .unwrap_or(0);
                    let drop = self.buf.len() - keep;
                    if drop > 0 {
                        self.skip(drop);
                    }
                    return None;
                }
            }
            if self.buf.len() < PREFIX_LEN {
                return None;
            }
            let id = self.buf[4];
            let len = usize::from(u16::from_le_bytes([self.buf[5], self.buf[6]]));
            // id 0xFD and 0xFF are never used; a length below 3 cannot hold instruction + CRC.
            if len < 3 || len > self.max_length_field || id == 0xFD || id == 0xFF {
                self.skip(1);
                continue;
            }
            let total = PREFIX_LEN + len;
            if self.buf.len() < total {
                return None;
            }
            let got = u16::from_le_bytes([self.buf[total - 2], self.buf[total - 1]]);
            let expected = crc16(&self.buf[..total - 2]);
            if got != expected {
                self.stats.crc_errors += 1;
                self.skip(1);
                return Some(Err(Error::Crc { id, expected, got }));
            }
            let body = unstuff(&self.buf[PREFIX_LEN..total - 2]);
            self.buf.drain(..total);
            return Some(match body {
                Ok(body) => match body.split_first() {
                    Some((&instruction, params)) => {
                        self.stats.packets += 1;
                        Ok(Packet {
                            id,
                            instruction,
                            params: params.to_vec(),
                        })
                    }
                    // len >= 3 leaves at least the instruction byte; kept as an error, not a panic.
                    None => Err(Error::Stuffing { id, offset: 0 }),
                },
                Err(offset) => {
                    self.stats.stuffing_errors += 1;
                    Err(Error::Stuffing { id, offset })
                }
            });
        }
    }
}
