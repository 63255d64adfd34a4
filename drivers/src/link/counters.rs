//! Link health counters and per-module sample sequence tracking.

use super::message::BROADCAST;

/// What a decoder (and the link around it) has seen. Every dropped byte or frame is counted
/// under exactly one reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Messages decoded and delivered.
    pub frames: u64,
    /// Bytes (serial) or CAN frames received.
    pub bytes: u64,
    /// Serial frames dropped: CRC mismatch.
    pub crc_errors: u64,
    /// Serial frames dropped: not valid COBS.
    pub cobs_errors: u64,
    /// Serial frames dropped: shorter than 5 bytes after COBS decoding.
    pub runts: u64,
    /// Serial frames dropped: protocol version other than 1.
    pub bad_version: u64,
    /// Frames dropped: module id above 0x7F.
    pub bad_module: u64,
    /// Frames dropped: message type 0x9–0xFF.
    pub unknown_type: u64,
    /// Frames dropped: payload length does not match the type (or channel count out of range).
    pub bad_length: u64,
    /// Serial runs longer than 67 bytes without a delimiter.
    pub oversize: u64,
    /// Good frames found after skipping garbage in front of them (framing recovered).
    pub resyncs: u64,
    /// Bytes thrown away: garbage, and the bytes of dropped frames.
    pub skipped_bytes: u64,
    /// CAN: segmented messages dropped (missing index, new counter before the last segment).
    pub segment_errors: u64,
    /// CAN: frames that are not classic 11-bit data frames (extended, remote, error).
    pub foreign_frames: u64,
    /// `SAMPLE` sequence gaps (each gap counted once).
    pub seq_gaps: u64,
    /// Samples missing in those gaps.
    pub samples_lost: u64,
    /// `SAMPLE`s whose seq repeated or went backwards (a module restart, a duplicate).
    pub seq_resets: u64,
    /// Successful reconnects of a vanished port.
    pub reconnects: u64,
    /// Good frames dropped because the link's receive queue was full: a sender flooding the
    /// wire faster than the ticks take its frames (the threaded serial link).
    pub queue_full: u64,
    /// Good frames of a host → module type that arrived at the host (a module's stray
    /// `HEARTBEAT`, an echo of the host's own frames): set aside by the threaded serial link's
    /// reader, never queued.
    pub wrong_direction: u64,
}

impl Counters {
    /// Every frame dropped for any reason.
    pub fn dropped(&self) -> u64 {
        self.crc_errors
            + self.cobs_errors
            + self.runts
            + self.bad_version
            + self.bad_module
            + self.unknown_type
            + self.bad_length
            + self.segment_errors
            + self.queue_full
            + self.wrong_direction
    }
}

/// What one `SAMPLE` seq says about the stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeqEvent {
    /// The seq unwrapped to 64 bits (the first sample of a module keeps its 16-bit value).
    pub unwrapped: u64,
    /// Samples missing just before this one.
    pub lost: u64,
}

/// Unwraps each module's 16-bit sample seq and counts gaps. No allocation: one slot per id.
#[derive(Clone, Debug)]
pub struct SeqTracker {
    last: [Option<u64>; BROADCAST as usize + 1],
}

impl Default for SeqTracker {
    fn default() -> Self {
        SeqTracker {
            last: [None; BROADCAST as usize + 1],
        }
    }
}

impl SeqTracker {
    /// Record `seq` from `module`, updating `c`. A step of +1 is normal; a forward step of up
    /// to 32768 is a gap; anything else (repeat, backwards) restarts the count at that seq.
    pub fn observe(&mut self, module: u8, seq: u16, c: &mut Counters) -> SeqEvent {
        let slot = &mut self.last[usize::from(module & BROADCAST)];
        let event = match *slot {
            None => SeqEvent {
                unwrapped: u64::from(seq),
                lost: 0,
            },
            Some(prev) => {
                let step = seq.wrapping_sub(prev as u16);
                if step == 0 || step > 0x8000 {
                    c.seq_resets += 1;
                    // A new epoch above everything seen: the unwrapped seq never repeats or
                    // goes back (a module restart must not give two samples one number), and
                    // its low 16 bits stay the wire's.
                    SeqEvent {
                        unwrapped: ((prev >> 16) + 1) << 16 | u64::from(seq),
                        lost: 0,
                    }
                } else {
                    let lost = u64::from(step - 1);
                    if lost > 0 {
                        c.seq_gaps += 1;
                        c.samples_lost += lost;
                    }
                    SeqEvent {
                        unwrapped: prev + u64::from(step),
                        lost,
                    }
                }
            }
        };
        *slot = Some(event.unwrapped);
        event
    }

    /// The last unwrapped seq of `module`.
    pub fn last(&self, module: u8) -> Option<u64> {
        self.last[usize::from(module & BROADCAST)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwraps_across_65536_and_counts_gaps() {
        let mut t = SeqTracker::default();
        let mut c = Counters::default();
        assert_eq!(t.observe(3, 65534, &mut c).unwrapped, 65534);
        assert_eq!(t.observe(3, 65535, &mut c).unwrapped, 65535);
        let e = t.observe(3, 2, &mut c); // 0 and 1 lost
        assert_eq!(
            e,
            SeqEvent {
                unwrapped: 65538,
                lost: 2
            }
        );
        assert_eq!((c.seq_gaps, c.samples_lost), (1, 2));
        // Another module is independent.
        assert_eq!(t.observe(4, 2, &mut c).lost, 0);
        // A repeat is a reset, not 65535 lost samples.
        assert_eq!(t.observe(3, 2, &mut c).lost, 0);
        assert_eq!((c.seq_gaps, c.samples_lost, c.seq_resets), (1, 2, 1));
    }

    #[test]
    fn a_restart_starts_a_new_epoch_and_never_repeats_a_number() {
        let mut t = SeqTracker::default();
        let mut c = Counters::default();
        for seq in 0..=4464u16 {
            t.observe(1, seq, &mut c);
        }
        for seq in 0..=65535u16 {
            t.observe(1, seq.wrapping_add(4465), &mut c);
        }
        assert_eq!(t.last(1), Some(70_000));
        // The module restarts and counts from 0 again.
        let e = t.observe(1, 0, &mut c);
        assert_eq!(
            e,
            SeqEvent {
                unwrapped: 131_072,
                lost: 0
            }
        );
        assert_eq!(t.observe(1, 1, &mut c).unwrapped, 131_073);
        assert_eq!((c.seq_resets, c.seq_gaps), (1, 0));
    }
}
