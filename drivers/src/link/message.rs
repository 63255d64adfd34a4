//! The message set of docs/protocol.md with typed payloads, and their payload bytes.
//!
//! Payload encoding and parsing live here because serial and CAN carry the same payloads; only
//! the framing around them differs ([`super::codec`], [`super::can`]).

use super::error::{Error, Result};
pub use super::fields::{FaultCode, Mode, ModuleState, SensorKind};

/// Protocol version carried in every serial frame.
pub const PROTOCOL_VERSION: u8 = 0x01;
/// The broadcast module id: a module handles a frame sent to it as if addressed to itself, for
/// every host → module type (rig's host uses it for `STOP_ALL`), and answers with its own id.
pub const BROADCAST: u8 = 0x7F;
/// Most channels a module reports.
pub const MAX_CHANNELS: usize = 4;
/// Longest payload of any message: a 4-channel `SAMPLE` with module-side amps.
pub const MAX_PAYLOAD: usize = 12 + 4 * MAX_CHANNELS;

/// Message type numbers (also the CAN priority: lower wins arbitration).
pub mod kind {
    /// `STOP_ALL`
    pub const STOP_ALL: u8 = 0x0;
    /// `FAULT`
    pub const FAULT: u8 = 0x1;
    /// `COMMAND`
    pub const COMMAND: u8 = 0x2;
    /// `SAMPLE`
    pub const SAMPLE: u8 = 0x3;
    /// `TIME_SYNC`
    pub const TIME_SYNC: u8 = 0x4;
    /// `TIME_SYNC_REPLY`
    pub const TIME_SYNC_REPLY: u8 = 0x5;
    /// `HEARTBEAT`
    pub const HEARTBEAT: u8 = 0x6;
    /// `IDENTIFY`
    pub const IDENTIFY: u8 = 0x7;
    /// `IDENTITY`
    pub const IDENTITY: u8 = 0x8;
}

/// `COMMAND` payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Command {
    /// The host tick this command belongs to.
    pub tick: u32,
    /// What `value` means.
    pub mode: Mode,
    /// `Speed`: mrad/s of the wheel, positive = forward; `Duty`: −10000…10000.
    pub value: i16,
}

/// `SAMPLE` payload. Slots of `codes` and `amps_ma` past `channels` are zero when decoded and
/// ignored when encoded; `amps_ma` is on the wire only when [`Sample::FLAG_AMPS`] is set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sample {
    /// +1 per sample, wraps at 65536.
    pub seq: u16,
    /// The module clock when the conversion finished, µs, wraps at 2³².
    pub module_time_us: u32,
    /// The tick of the last applied `COMMAND`, or [`Sample::NO_COMMAND`].
    pub command_tick: u32,
    /// Bit 0 [`Sample::FLAG_AMPS`], bit 1 [`Sample::FLAG_READ_FAILED`]; other bits kept as sent.
    pub flags: u8,
    /// Channels in use, 1…4.
    pub channels: u8,
    /// Raw ADC codes, in `IDENTITY` channel order.
    pub codes: [i16; MAX_CHANNELS],
    /// Module-side current per channel, mA (only with [`Sample::FLAG_AMPS`]).
    pub amps_ma: [i16; MAX_CHANNELS],
}

impl Sample {
    /// `command_tick` before any command was applied.
    pub const NO_COMMAND: u32 = u32::MAX;
    /// Flag: module-side amps follow the codes.
    pub const FLAG_AMPS: u8 = 1 << 0;
    /// Flag: a sensor read failed this period (its code is 0).
    pub const FLAG_READ_FAILED: u8 = 1 << 1;

    /// True when module-side amps are on the wire.
    pub fn has_amps(&self) -> bool {
        self.flags & Self::FLAG_AMPS != 0
    }
    /// The codes in use.
    pub fn codes(&self) -> &[i16] {
        &self.codes[..usize::from(self.channels).min(MAX_CHANNELS)]
    }
    fn payload_len(&self) -> usize {
        let n = usize::from(self.channels);
        12 + 2 * n + if self.has_amps() { 2 * n } else { 0 }
    }
}

/// One channel of an `IDENTITY`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelInfo {
    /// The sensor on this channel.
    pub sensor: SensorKind,
    /// ADS1115 MUX field 0–7, else 0.
    pub mux: u8,
    /// ADS1115 PGA field 0–7, else 0.
    pub pga: u8,
}

impl Default for ChannelInfo {
    fn default() -> Self {
        ChannelInfo {
            sensor: SensorKind::Acs712SingleEnded,
            mux: 0,
            pga: 0,
        }
    }
}

/// `IDENTITY` payload. Slots of `channel` past `channels` are default when decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Identity {
    /// Firmware major version.
    pub firmware_major: u8,
    /// Firmware minor version.
    pub firmware_minor: u8,
    /// `CAP_*` bits.
    pub capabilities: u16,
    /// Sample period, µs (5000 by default).
    pub sample_period_us: u32,
    /// Channels, 0…4.
    pub channels: u8,
    /// Per channel.
    pub channel: [ChannelInfo; MAX_CHANNELS],
}

impl Identity {
    /// Capability: `SPEED` commands.
    pub const CAP_SPEED: u16 = 1 << 0;
    /// Capability: `DUTY` commands.
    pub const CAP_DUTY: u16 = 1 << 1;
    /// Capability: time sync.
    pub const CAP_TIME_SYNC: u16 = 1 << 2;
    /// Capability: module-side amps.
    pub const CAP_AMPS: u16 = 1 << 3;
}

/// One protocol message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Message {
    /// 0x0: stop the motor at once, end the sample stream.
    StopAll,
    /// 0x1: a module reports a fault.
    Fault {
        /// What.
        code: FaultCode,
        /// Code-specific detail.
        detail: u16,
    },
    /// 0x2: the command of one host tick.
    Command(Command),
    /// 0x3: one sample period's readings.
    Sample(Sample),
    /// 0x4: ask for the module clock.
    TimeSync {
        /// Echoed back.
        token: u32,
    },
    /// 0x5: the module clock, at once.
    TimeSyncReply {
        /// The request's token.
        token: u32,
        /// Module clock when it handled the request, µs.
        module_time_us: u32,
    },
    /// 0x6: keeps the watchdog fed (host) or says the module is alive (module).
    Heartbeat {
        /// The sender's state.
        state: ModuleState,
    },
    /// 0x7: ask for an `IDENTITY`.
    Identify,
    /// 0x8: what the module is.
    Identity(Identity),
}

/// Why a payload did not parse.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParseError {
    /// Type 0x9–0xFF.
    UnknownType(u8),
    /// The payload length does not match the type (or its channel count is out of range).
    BadLength {
        /// Message type.
        kind: u8,
        /// Length received.
        len: usize,
    },
}

impl Message {
    /// Whether a module sends this type to the host (`FAULT`, `SAMPLE`, `TIME_SYNC_REPLY`,
    /// `IDENTITY`); the others go from the host to modules.
    pub fn is_module_to_host(&self) -> bool {
        matches!(
            self,
            Message::Fault { .. }
                | Message::Sample(_)
                | Message::TimeSyncReply { .. }
                | Message::Identity(_)
        )
    }

    /// The type number.
    pub fn kind(&self) -> u8 {
        match self {
            Message::StopAll => kind::STOP_ALL,
            Message::Fault { .. } => kind::FAULT,
            Message::Command(_) => kind::COMMAND,
            Message::Sample(_) => kind::SAMPLE,
            Message::TimeSync { .. } => kind::TIME_SYNC,
            Message::TimeSyncReply { .. } => kind::TIME_SYNC_REPLY,
            Message::Heartbeat { .. } => kind::HEARTBEAT,
            Message::Identify => kind::IDENTIFY,
            Message::Identity(_) => kind::IDENTITY,
        }
    }

    /// Payload length in bytes.
    pub fn payload_len(&self) -> usize {
        match self {
            Message::StopAll | Message::Identify => 0,
            Message::Fault { .. } => 3,
            Message::Command(_) => 7,
            Message::Sample(s) => s.payload_len(),
            Message::TimeSync { .. } => 4,
            Message::TimeSyncReply { .. } => 8,
            Message::Heartbeat { .. } => 1,
            Message::Identity(id) => 9 + 3 * usize::from(id.channels),
        }
    }

    /// Write the payload into `out`, returning its length. Checks channel counts.
    pub fn write_payload(&self, out: &mut [u8]) -> Result<usize> {
        check_channels(self)?;
        let len = self.payload_len();
        if out.len() < len {
            return Err(Error::BufferTooSmall {
                needed: len,
                available: out.len(),
            });
        }
        let out = &mut out[..len];
        match self {
            Message::StopAll | Message::Identify => {}
            Message::Fault { code, detail } => {
                out[0] = code.to_u8();
                out[1..3].copy_from_slice(&detail.to_le_bytes());
            }
            Message::Command(c) => {
                out[0..4].copy_from_slice(&c.tick.to_le_bytes());
                out[4] = c.mode.to_u8();
                out[5..7].copy_from_slice(&c.value.to_le_bytes());
            }
            Message::Sample(s) => {
                out[0..2].copy_from_slice(&s.seq.to_le_bytes());
                out[2..6].copy_from_slice(&s.module_time_us.to_le_bytes());
                out[6..10].copy_from_slice(&s.command_tick.to_le_bytes());
                out[10] = s.flags;
                out[11] = s.channels;
                let n = usize::from(s.channels);
                for i in 0..n {
                    out[12 + 2 * i..14 + 2 * i].copy_from_slice(&s.codes[i].to_le_bytes());
                }
                if s.has_amps() {
                    let base = 12 + 2 * n;
                    for i in 0..n {
                        out[base + 2 * i..base + 2 + 2 * i]
                            .copy_from_slice(&s.amps_ma[i].to_le_bytes());
                    }
                }
            }
            Message::TimeSync { token } => out.copy_from_slice(&token.to_le_bytes()),
            Message::TimeSyncReply {
                token,
                module_time_us,
            } => {
                out[0..4].copy_from_slice(&token.to_le_bytes());
                out[4..8].copy_from_slice(&module_time_us.to_le_bytes());
            }
            Message::Heartbeat { state } => out[0] = state.to_u8(),
            Message::Identity(id) => {
                out[0] = id.firmware_major;
                out[1] = id.firmware_minor;
                out[2..4].copy_from_slice(&id.capabilities.to_le_bytes());
                out[4..8].copy_from_slice(&id.sample_period_us.to_le_bytes());
                out[8] = id.channels;
                for (i, ch) in id.channel[..usize::from(id.channels)].iter().enumerate() {
                    out[9 + 3 * i] = ch.sensor.to_u8();
                    out[10 + 3 * i] = ch.mux;
                    out[11 + 3 * i] = ch.pga;
                }
            }
        }
        Ok(len)
    }

    /// Parse a payload of type `kind`. Every byte sequence either parses to exactly one message
    /// (which [`Message::write_payload`] turns back into the same bytes) or is rejected.
    pub fn parse(kind: u8, p: &[u8]) -> Result<Message, ParseError> {
        let bad = ParseError::BadLength { kind, len: p.len() };
        let fixed = |n: usize| if p.len() == n { Ok(()) } else { Err(bad) };
        Ok(match kind {
            kind::STOP_ALL => {
                fixed(0)?;
                Message::StopAll
            }
            kind::FAULT => {
                fixed(3)?;
                Message::Fault {
                    code: FaultCode::from_u8(p[0]),
                    detail: u16_at(p, 1),
                }
            }
            kind::COMMAND => {
                fixed(7)?;
                Message::Command(Command {
                    tick: u32_at(p, 0),
                    mode: Mode::from_u8(p[4]),
                    value: i16_at(p, 5),
                })
            }
            kind::SAMPLE => {
                if p.len() < 12 {
                    return Err(bad);
                }
                let flags = p[10];
                let channels = p[11];
                let n = usize::from(channels);
                let amps = flags & Sample::FLAG_AMPS != 0;
                let want = 12 + 2 * n + if amps { 2 * n } else { 0 };
                if !(1..=MAX_CHANNELS).contains(&n) || p.len() != want {
                    return Err(bad);
                }
                let mut s = Sample {
                    seq: u16_at(p, 0),
                    module_time_us: u32_at(p, 2),
                    command_tick: u32_at(p, 6),
                    flags,
                    channels,
                    codes: [0; MAX_CHANNELS],
                    amps_ma: [0; MAX_CHANNELS],
                };
                for i in 0..n {
                    s.codes[i] = i16_at(p, 12 + 2 * i);
                    if amps {
                        s.amps_ma[i] = i16_at(p, 12 + 2 * n + 2 * i);
                    }
                }
                Message::Sample(s)
            }
            kind::TIME_SYNC => {
                fixed(4)?;
                Message::TimeSync {
                    token: u32_at(p, 0),
                }
            }
            kind::TIME_SYNC_REPLY => {
                fixed(8)?;
                Message::TimeSyncReply {
                    token: u32_at(p, 0),
                    module_time_us: u32_at(p, 4),
                }
            }
            kind::HEARTBEAT => {
                fixed(1)?;
                Message::Heartbeat {
                    state: ModuleState::from_u8(p[0]),
                }
            }
            kind::IDENTIFY => {
                fixed(0)?;
                Message::Identify
            }
            kind::IDENTITY => {
                if p.len() < 9 {
                    return Err(bad);
                }
                let channels = p[8];
                let n = usize::from(channels);
                if n > MAX_CHANNELS || p.len() != 9 + 3 * n {
                    return Err(bad);
                }
                let mut id = Identity {
                    firmware_major: p[0],
                    firmware_minor: p[1],
                    capabilities: u16_at(p, 2),
                    sample_period_us: u32_at(p, 4),
                    channels,
                    channel: [ChannelInfo::default(); MAX_CHANNELS],
                };
                for (i, ch) in id.channel[..n].iter_mut().enumerate() {
                    *ch = ChannelInfo {
                        sensor: SensorKind::from_u8(p[9 + 3 * i]),
                        mux: p[10 + 3 * i],
                        pga: p[11 + 3 * i],
                    };
                }
                Message::Identity(id)
            }
            other => return Err(ParseError::UnknownType(other)),
        })
    }
}

fn check_channels(m: &Message) -> Result<()> {
    let (field, value, min, max) = match m {
        Message::Sample(s) => ("SAMPLE channels", s.channels, 1, MAX_CHANNELS as u32),
        Message::Identity(id) => ("IDENTITY channels", id.channels, 0, MAX_CHANNELS as u32),
        _ => return Ok(()),
    };
    let v = u32::from(value);
    if v < min || v > max {
        return Err(Error::InvalidField {
            field,
            value: v,
            min,
            max,
        });
    }
    Ok(())
}

fn u16_at(p: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([p[i], p[i + 1]])
}
fn i16_at(p: &[u8], i: usize) -> i16 {
    i16::from_le_bytes([p[i], p[i + 1]])
}
fn u32_at(p: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_payload_bytes_match_the_spec_table() {
        let m = Message::Command(Command {
            tick: 0x0403_0201,
            mode: Mode::Duty,
            value: -2,
        });
        let mut out = [0u8; MAX_PAYLOAD];
        let n = m.write_payload(&mut out).unwrap();
        assert_eq!(&out[..n], &[0x01, 0x02, 0x03, 0x04, 0x01, 0xFE, 0xFF]);
        assert_eq!(Message::parse(kind::COMMAND, &out[..n]), Ok(m));
    }

    #[test]
    fn two_channel_sample_is_16_bytes_and_amps_double_the_codes() {
        let mut s = Sample {
            seq: 7,
            module_time_us: 1,
            command_tick: Sample::NO_COMMAND,
            flags: 0,
            channels: 2,
            codes: [100, -100, 0, 0],
            amps_ma: [0; 4],
        };
        assert_eq!(Message::Sample(s).payload_len(), 16);
        s.flags = Sample::FLAG_AMPS;
        s.amps_ma = [1500, -20, 0, 0];
        let mut out = [0u8; MAX_PAYLOAD];
        let n = Message::Sample(s).write_payload(&mut out).unwrap();
        assert_eq!(n, 20);
        assert_eq!(&out[16..20], &[0xDC, 0x05, 0xEC, 0xFF]);
        assert_eq!(
            Message::parse(kind::SAMPLE, &out[..n]),
            Ok(Message::Sample(s))
        );
        // Without the flag the same bytes are four too many.
        out[10] = 0;
        assert_eq!(
            Message::parse(kind::SAMPLE, &out[..n]),
            Err(ParseError::BadLength { kind: 3, len: 20 })
        );
    }

    #[test]
    fn channel_counts_outside_the_spec_are_refused_both_ways() {
        let s = Sample {
            seq: 0,
            module_time_us: 0,
            command_tick: 0,
            flags: 0,
            channels: 5,
            codes: [0; 4],
            amps_ma: [0; 4],
        };
        let mut out = [0u8; 64];
        assert!(matches!(
            Message::Sample(s).write_payload(&mut out),
            Err(Error::InvalidField {
                value: 5,
                max: 4,
                ..
            })
        ));
        let zero = [0u8; 12];
        assert!(Message::parse(kind::SAMPLE, &zero).is_err());
        assert_eq!(Message::parse(0x9, &[]), Err(ParseError::UnknownType(0x9)));
    }
}
