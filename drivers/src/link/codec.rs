//! Serial framing, sans-IO: [`encode`] a message into a COBS frame, push received bytes into a
//! [`Decoder`] and pull [`Frame`]s out.
//!
//! Frame before COBS: `version, type, module, payload…, crc16 (LE)`; CRC-16/IBM-3740 over all
//! bytes before it. After COBS a `0x00` delimiter ends the frame.
//!
//! Resynchronisation: bytes accumulate up to the next `0x00`. A run that does not decode as one
//! good frame is searched for a good frame at a later start offset, so garbage in front of a frame
//! (with no `0x00` of its own) costs only the garbage, never the frame. A run longer than 67 bytes
//! is counted as oversize; its last 67 bytes are kept for that search.
//!
//! The decode path allocates nothing: the run and the decoded frame live in fixed arrays.
//!
//! ```
//! use rig_drivers::link::{encode, Decoder, Message, MAX_WIRE};
//! let mut wire = [0u8; MAX_WIRE];
//! let n = encode(&Message::TimeSync { token: 42 }, 3, &mut wire).unwrap();
//! let mut dec = Decoder::new();
//! let frames: Vec<_> = dec.frames(&wire[..n]).collect();
//! assert_eq!(frames[0].module, 3);
//! assert_eq!(frames[0].message, Message::TimeSync { token: 42 });
//! ```

use crc::{Crc, Table, CRC_16_IBM_3740};

use super::counters::{Counters, SeqTracker};
use super::error::{Error, Result};
use super::message::{Message, ParseError, BROADCAST, MAX_PAYLOAD, PROTOCOL_VERSION};

/// CRC-16/IBM-3740 (CCITT-FALSE); slice-by-16 tables for speed on the host.
pub const CRC16: Crc<u16, Table<16>> = Crc::<u16, Table<16>>::new(&CRC_16_IBM_3740);

/// Longest frame before COBS, by the spec.
pub const MAX_FRAME: usize = 64;
/// Longest run of encoded bytes before the delimiter that the decoder accepts.
pub const MAX_RUN: usize = 67;
/// Bytes an encoded frame can take on the wire, delimiter included: enough for [`encode`].
pub const MAX_WIRE: usize = MAX_RUN + 1;
/// Header (version, type, module) plus CRC.
const OVERHEAD: usize = 5;
const _: () = assert!(MAX_PAYLOAD + OVERHEAD <= MAX_FRAME);

/// A decoded message and the module id of its frame (sender for module → host messages,
/// addressee for host → module ones).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Module id, 0…0x7F.
    pub module: u8,
    /// The message.
    pub message: Message,
}

/// Encode `message` for `module` as one serial frame (COBS + `0x00`) into `out`, returning the
/// byte count. `out` of [`MAX_WIRE`] bytes always suffices.
pub fn encode(message: &Message, module: u8, out: &mut [u8]) -> Result<usize> {
    if module > BROADCAST {
        return Err(Error::BadModuleId(module));
    }
    let mut raw = [0u8; MAX_FRAME];
    raw[0] = PROTOCOL_VERSION;
    raw[1] = message.kind();
    raw[2] = module;
    let n = message.write_payload(&mut raw[3..3 + MAX_PAYLOAD])?;
    let crc = CRC16.checksum(&raw[..3 + n]);
    raw[3 + n..5 + n].copy_from_slice(&crc.to_le_bytes());
    let raw = &raw[..5 + n];
    let needed = cobs::max_encoding_length(raw.len()) + 1;
    if out.len() < needed {
        return Err(Error::BufferTooSmall {
            needed,
            available: out.len(),
        });
    }
    let len = cobs::encode(raw, out);
    out[len] = 0;
    Ok(len + 1)
}

/// Why one run was not a frame (each maps to one counter).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Reject {
    Cobs,
    Runt,
    Crc,
    Version,
    Module,
    Kind,
    Length,
}

/// Validate one COBS-encoded run (no delimiter); `scratch` receives the decoded bytes.
fn check_run(run: &[u8], scratch: &mut [u8; MAX_RUN], check_crc: bool) -> Result<Frame, Reject> {
    let src = &mut scratch[..run.len()];
    src.copy_from_slice(run);
    let n = cobs::decode_in_place(src).map_err(|_| Reject::Cobs)?;
    let raw = &src[..n];
    if n < OVERHEAD {
        return Err(Reject::Runt);
    }
    let body = &raw[..n - 2];
    let crc = u16::from_le_bytes([raw[n - 2], raw[n - 1]]);
    if check_crc && CRC16.checksum(body) != crc {
        return Err(Reject::Crc);
    }
    if body[0] != PROTOCOL_VERSION {
        return Err(Reject::Version);
    }
    let module = body[2];
    if module > BROADCAST {
        return Err(Reject::Module);
    }
    match Message::parse(body[1], &body[3..]) {
        Ok(message) => Ok(Frame { module, message }),
        Err(ParseError::UnknownType(_)) => Err(Reject::Kind),
        Err(ParseError::BadLength { .. }) => Err(Reject::Length),
    }
}

/// Streaming serial decoder with [`Counters`] and per-module `SAMPLE` sequence tracking.
#[derive(Clone, Debug)]
pub struct Decoder {
    run: [u8; MAX_RUN],
    len: usize,
    /// The current run overflowed: `run` holds its last `MAX_RUN` bytes.
    overflowed: bool,
    scratch: [u8; MAX_RUN],
    counters: Counters,
    seq: SeqTracker,
    check_crc: bool,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Decoder {
            run: [0; MAX_RUN],
            len: 0,
            overflowed: false,
            scratch: [0; MAX_RUN],
            counters: Counters::default(),
            seq: SeqTracker::default(),
            check_crc: true,
        }
    }

    /// Stop checking CRCs (a frame with a wrong one is taken as good). Only for a mock module
    /// that plays a broken receiver, so the conformance suite can be shown to catch it.
    pub fn skip_crc_check(&mut self) {
        self.check_crc = false;
    }

    /// What has been seen so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Mutable counters, for a transport that adds its own (reconnects).
    pub fn counters_mut(&mut self) -> &mut Counters {
        &mut self.counters
    }

    /// The per-module `SAMPLE` seq tracker.
    pub fn seq(&self) -> &SeqTracker {
        &self.seq
    }

    /// Forget a partial run (after a reconnect: its bytes belong to a dead connection).
    pub fn reset_run(&mut self) {
        if self.len > 0 {
            self.counters.skipped_bytes += self.len as u64;
        }
        self.len = 0;
        self.overflowed = false;
    }

    /// Consume bytes from `input` up to and including the delimiter that completes the next good
    /// frame, or all of it. Returns the bytes consumed and that frame, if any.
    pub fn push(&mut self, input: &[u8]) -> (usize, Option<Frame>) {
        let mut used = 0;
        while used < input.len() {
            let rest = &input[used..];
            match rest.iter().position(|&b| b == 0) {
                None => {
                    self.append(rest);
                    self.counters.bytes += rest.len() as u64;
                    return (input.len(), None);
                }
                Some(p) => {
                    self.append(&rest[..p]);
                    self.counters.bytes += p as u64 + 1;
                    used += p + 1;
                    if let Some(f) = self.finish_run() {
                        return (used, Some(f));
                    }
                }
            }
        }
        (used, None)
    }

    /// Iterate over the frames in `input` (all of it is consumed).
    pub fn frames<'d, 'i>(&'d mut self, input: &'i [u8]) -> Frames<'d, 'i> {
        Frames {
            decoder: self,
            input,
        }
    }

    fn append(&mut self, bytes: &[u8]) {
        let free = MAX_RUN - self.len;
        if bytes.len() <= free {
            self.run[self.len..self.len + bytes.len()].copy_from_slice(bytes);
            self.len += bytes.len();
            return;
        }
        // Over-long: keep the last MAX_RUN bytes, in which a good frame may still end.
        if !self.overflowed {
            self.overflowed = true;
            self.counters.oversize += 1;
        }
        let total = self.len + bytes.len();
        let drop = total - MAX_RUN;
        self.counters.skipped_bytes += drop as u64;
        if bytes.len() >= MAX_RUN {
            self.run.copy_from_slice(&bytes[bytes.len() - MAX_RUN..]);
        } else {
            self.run.copy_within(drop..self.len, 0);
            let keep = self.len - drop;
            self.run[keep..].copy_from_slice(bytes);
        }
        self.len = MAX_RUN;
    }

    fn finish_run(&mut self) -> Option<Frame> {
        let len = std::mem::take(&mut self.len);
        let overflowed = std::mem::take(&mut self.overflowed);
        if len == 0 {
            return None; // an empty run: back-to-back delimiters are allowed
        }
        let first = match check_run(&self.run[..len], &mut self.scratch, self.check_crc) {
            Ok(f) => {
                if overflowed {
                    self.counters.resyncs += 1;
                }
                return Some(self.deliver(f));
            }
            Err(r) => r,
        };
        // Garbage in front of a frame: look for a good frame starting later in the run.
        for start in 1..len.saturating_sub(OVERHEAD) {
            if let Ok(f) = check_run(&self.run[start..len], &mut self.scratch, self.check_crc) {
                self.counters.resyncs += 1;
                self.counters.skipped_bytes += start as u64;
                return Some(self.deliver(f));
            }
        }
        self.counters.skipped_bytes += len as u64;
        let c = &mut self.counters;
        match first {
            Reject::Cobs => c.cobs_errors += 1,
            Reject::Runt => c.runts += 1,
            Reject::Crc => c.crc_errors += 1,
            Reject::Version => c.bad_version += 1,
            Reject::Module => c.bad_module += 1,
            Reject::Kind => c.unknown_type += 1,
            Reject::Length => c.bad_length += 1,
        }
        None
    }

    fn deliver(&mut self, f: Frame) -> Frame {
        self.counters.frames += 1;
        if let Message::Sample(s) = &f.message {
            self.seq.observe(f.module, s.seq, &mut self.counters);
        }
        f
    }
}

/// Iterator from [`Decoder::frames`].
#[derive(Debug)]
pub struct Frames<'d, 'i> {
    decoder: &'d mut Decoder,
    input: &'i [u8],
}

impl Iterator for Frames<'_, '_> {
    type Item = Frame;
    fn next(&mut self) -> Option<Frame> {
        while !self.input.is_empty() {
            let (used, f) = self.decoder.push(self.input);
            self.input = &self.input[used..];
            if f.is_some() {
                return f;
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::message::{Command, Mode};

    fn wire(m: &Message, module: u8) -> Vec<u8> {
        let mut out = [0u8; MAX_WIRE];
        let n = encode(m, module, &mut out).unwrap();
        out[..n].to_vec()
    }

    #[test]
    fn crc_check_value_is_0x29b1() {
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
    }

    #[test]
    fn heartbeat_frame_bytes_by_hand() {
        // 01 06 02 01 + CRC; COBS: no zeros inside, so one code byte 0x07 in front.
        let raw = [0x01, 0x06, 0x02, 0x01];
        let crc = CRC16.checksum(&raw).to_le_bytes();
        let w = wire(
            &Message::Heartbeat {
                state: crate::link::ModuleState::Running,
            },
            2,
        );
        assert_eq!(w, vec![0x07, 0x01, 0x06, 0x02, 0x01, crc[0], crc[1], 0x00]);
    }

    #[test]
    fn command_is_14_bytes_on_the_wire() {
        let c = Message::Command(Command {
            tick: 9,
            mode: Mode::Speed,
            value: 1000,
        });
        assert_eq!(wire(&c, 1).len(), 14);
    }

    #[test]
    fn garbage_without_delimiter_in_front_is_skipped_not_the_frame() {
        let m = Message::TimeSync { token: 0xDEAD_BEEF };
        let mut bytes = vec![0x55, 0x13, 0x02];
        bytes.extend(wire(&m, 5));
        let mut d = Decoder::new();
        let got: Vec<_> = d.frames(&bytes).collect();
        assert_eq!(
            got,
            vec![Frame {
                module: 5,
                message: m
            }]
        );
        assert_eq!(d.counters().resyncs, 1);
        assert_eq!(d.counters().skipped_bytes, 3);
        assert_eq!(d.counters().dropped(), 0);
    }

    #[test]
    fn a_flipped_bit_is_one_crc_error_and_the_next_frame_survives() {
        let m = Message::TimeSync { token: 1 };
        let mut bad = wire(&m, 5);
        bad[4] ^= 0x10;
        bad.extend(wire(&m, 6));
        let mut d = Decoder::new();
        let got: Vec<_> = d.frames(&bad).collect();
        assert_eq!(
            got,
            vec![Frame {
                module: 6,
                message: m
            }]
        );
        assert_eq!(d.counters().crc_errors, 1);
        assert_eq!(d.counters().frames, 1);
    }

    #[test]
    fn long_garbage_is_oversize_then_the_frame_is_found() {
        let m = Message::Identify;
        let mut bytes = vec![0xAB; 300];
        bytes.extend(wire(&m, 1));
        let mut d = Decoder::new();
        // Byte by byte, to exercise the sliding window.
        let mut got = Vec::new();
        for b in &bytes {
            if let (_, Some(f)) = d.push(std::slice::from_ref(b)) {
                got.push(f);
            }
        }
        assert_eq!(got.len(), 1);
        assert_eq!(d.counters().oversize, 1);
        assert_eq!(d.counters().resyncs, 1);
        assert_eq!(d.counters().skipped_bytes, 300);
    }

    #[test]
    fn torn_frame_split_anywhere_still_decodes() {
        let m = Message::TimeSyncReply {
            token: 7,
            module_time_us: 0x0100_0000,
        };
        let w = wire(&m, 9);
        for cut in 0..w.len() {
            let mut d = Decoder::new();
            let (a, f1) = d.push(&w[..cut]);
            assert_eq!((a, f1), (cut, None));
            let (_, f2) = d.push(&w[cut..]);
            assert_eq!(f2.map(|f| f.message), Some(m), "cut at {cut}");
        }
    }

    #[test]
    fn wrong_version_and_runt_are_counted_apart() {
        let mut d = Decoder::new();
        // A runt: COBS of [1, 2] then delimiter.
        let _ = d.frames(&[0x03, 0x01, 0x02, 0x00]).count();
        assert_eq!(d.counters().runts, 1);
        // Version 2 with a valid CRC.
        let raw = [0x02, 0x07, 0x01];
        let crc = CRC16.checksum(&raw).to_le_bytes();
        let mut enc = [0u8; 16];
        let n = cobs::encode(&[raw[0], raw[1], raw[2], crc[0], crc[1]], &mut enc);
        let mut bytes = enc[..n].to_vec();
        bytes.push(0);
        let _ = d.frames(&bytes).count();
        assert_eq!(d.counters().bad_version, 1);
    }

    #[test]
    fn module_id_above_broadcast_cannot_be_encoded() {
        let mut out = [0u8; MAX_WIRE];
        assert!(matches!(
            encode(&Message::StopAll, 0x80, &mut out),
            Err(Error::BadModuleId(0x80))
        ));
    }
}
