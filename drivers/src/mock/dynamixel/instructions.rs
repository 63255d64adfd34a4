//! What the chain does with one instruction packet, and which servos answer it in what order.
//!
//! Answers follow Status Return Level(68) as it stood when the packet arrived: 0 answers Ping
//! only, 1 also the reads (Read, Sync Read, Fast Sync Read, Bulk Read), 2 everything. Packets
//! to the broadcast ID get no answer except Ping and the multi-servo reads.

use std::time::Duration;

use crate::dynamixel::crc::crc16;
use crate::dynamixel::packet::{Instruction, Packet, BROADCAST_ID, HEADER};
use crate::dynamixel::StatusErrorKind;

use super::servo::Servo;

/// One answer: its encoded bytes and the servo's return delay and baud rate that time it.
pub(super) struct Reply {
    /// ID of the answering servo (the broadcast ID for a Fast Sync Read's combined packet).
    pub id: u8,
    pub bytes: Vec<u8>,
    /// Return Delay Time(9) value of the answering servo.
    pub return_delay: u8,
    /// Baud rate of the answering servo, bps.
    pub baud: u32,
}

fn le_u16(p: &[u8]) -> u16 {
    match p {
        [a, b, ..] => u16::from_le_bytes([*a, *b]),
        [a] => u16::from(*a),
        [] => 0,
    }
}

fn code(r: Result<(), StatusErrorKind>) -> u8 {
    r.err().map_or(0, StatusErrorKind::code)
}

/// Which answers a servo at Status Return Level `level` sends to `instruction`.
fn answers(level: u8, instruction: Instruction) -> bool {
    match instruction {
        Instruction::Ping => true,
        Instruction::Read
        | Instruction::SyncRead
        | Instruction::FastSyncRead
        | Instruction::BulkRead => level >= 1,
        _ => level >= 2,
    }
}

fn reply(s: &Servo, id: u8, error: u8, params: Vec<u8>) -> Reply {
    let mut status = s.status(error, params);
    status.id = id;
    let mut bytes = Vec::with_capacity(16);
    // A status packet of at most a few hundred bytes always encodes.
    if status.encode(&mut bytes).is_err() {
        bytes.clear();
    }
    Reply {
        id,
        bytes,
        return_delay: s.return_delay(),
        baud: s.baud(),
    }
}

/// The servos listening at `now`, by index, whose current ID is `id`.
fn find(servos: &mut [Servo], id: u8, now: Duration) -> Option<usize> {
    (0..servos.len()).find(|&i| servos[i].id() == id && servos[i].listening(now))
}

/// Answers of the chain to one instruction packet, in the order the servos send them.
pub(super) fn handle(servos: &mut [Servo], p: &Packet, now: Duration) -> Vec<Reply> {
    let broadcast = p.id == BROADCAST_ID;
    let params = &p.params[..];
    let Some(instruction) = Instruction::from_code(p.instruction) else {
        // An unknown instruction to one servo: Instruction error.
        return match find(servos, p.id, now) {
            Some(i) if !broadcast && servos[i].status_return_level() >= 2 => {
                vec![reply(
                    &servos[i],
                    p.id,
                    StatusErrorKind::Instruction.code(),
                    vec![],
                )]
            }
            _ => Vec::new(),
        };
    };
    match instruction {
        Instruction::SyncRead | Instruction::FastSyncRead => {
            return sync_read(servos, p, instruction, now)
        }
        Instruction::BulkRead => return bulk_read(servos, params, now),
        Instruction::SyncWrite if broadcast => {
            sync_write(servos, params, now);
            return Vec::new();
        }
        Instruction::BulkWrite if broadcast => {
            bulk_write(servos, params, now);
            return Vec::new();
        }
        _ => {}
    }
    let targets: Vec<usize> = if broadcast {
        (0..servos.len())
            .filter(|&i| servos[i].listening(now))
            .collect()
    } else {
        find(servos, p.id, now).into_iter().collect()
    };
    let mut out = Vec::new();
    for i in targets {
        let s = &mut servos[i];
        let level = s.status_return_level();
        let id = s.id();
        let (error, data) = match instruction {
            Instruction::Ping => {
                let mut d = s.config.model.model_number().to_le_bytes().to_vec();
                d.push(s.config.firmware_version);
                (0, d)
            }
            Instruction::Read if params.len() != 4 => (StatusErrorKind::DataLength.code(), vec![]),
            Instruction::Read => match s.read(le_u16(params), le_u16(&params[2..])) {
                Ok(d) => (0, d),
                Err(k) => (k.code(), vec![]),
            },
            Instruction::Write | Instruction::RegWrite if params.len() < 3 => {
                (StatusErrorKind::DataLength.code(), vec![])
            }
            Instruction::Write => (code(s.write(le_u16(params), &params[2..])), vec![]),
            Instruction::RegWrite => (code(s.reg_write(le_u16(params), &params[2..])), vec![]),
            Instruction::Action => (code(s.action()), vec![]),
            Instruction::Reboot => (0, vec![]),
            Instruction::Clear => (code(s.clear(params)), vec![]),
            Instruction::FactoryReset => match params {
                // Reset All by broadcast is refused (it would give every servo ID 1).
                [0xFF] if broadcast => continue,
                [option] => (code(s.factory_reset(*option, now)), vec![]),
                _ => (StatusErrorKind::DataLength.code(), vec![]),
            },
            // Read, Write and the rest to the broadcast ID; Status packets from elsewhere.
            _ => (StatusErrorKind::Instruction.code(), vec![]),
        };
        if instruction == Instruction::Reboot {
            s.reboot(now);
        }
        let answered =
            answers(level, instruction) && (!broadcast || instruction == Instruction::Ping);
        if answered {
            // The answer carries the ID the packet was sent to, even when it changed ID.
            let id = if broadcast { id } else { p.id };
            out.push(reply(s, id, error, data));
        }
    }
    out
}

/// Sync Read and Fast Sync Read: address, length, then the IDs that answer in turn.
fn sync_read(servos: &mut [Servo], p: &Packet, inst: Instruction, now: Duration) -> Vec<Reply> {
    let params = &p.params[..];
    if p.id != BROADCAST_ID || params.len() < 5 {
        return Vec::new();
    }
    let (address, len) = (le_u16(params), le_u16(&params[2..]));
    let mut out = Vec::new();
    for &id in &params[4..] {
        let Some(i) = find(servos, id, now) else {
            continue;
        };
        let s = &servos[i];
        if !answers(s.status_return_level(), inst) {
            continue;
        }
        let (error, data) = match s.read(address, len) {
            Ok(d) => (0, d),
            Err(k) => (k.code(), vec![0; usize::from(len)]),
        };
        if inst == Instruction::SyncRead {
            let data = if error == 0 { data } else { vec![] };
            out.push(reply(s, id, error, data));
        } else {
            let alert = if s.hardware_error() != 0 { 0x80 } else { 0 };
            out.push(Reply {
                id,
                bytes: [&[error | alert, id][..], &data[..]].concat(),
                return_delay: s.return_delay(),
                baud: s.baud(),
            });
        }
    }
    if inst == Instruction::FastSyncRead && !out.is_empty() {
        return vec![fast_packet(out)];
    }
    out
}

/// Fast Sync Read's one status packet: `FF FF FD 00 FE len 55`, then per servo
/// `error id data crc`, the last crc being the packet's (the intermediate ones are the CRC of
/// the packet so far, which the DYNAMIXEL SDK does not check). Not byte-stuffed.
fn fast_packet(parts: Vec<Reply>) -> Reply {
    let body: usize = parts.iter().map(|r| r.bytes.len() + 2).sum();
    let len = (1 + body) as u16;
    let mut bytes = HEADER.to_vec();
    bytes.push(BROADCAST_ID);
    bytes.extend_from_slice(&len.to_le_bytes());
    bytes.push(Instruction::Status.code());
    let (return_delay, baud) = (parts[0].return_delay, parts[0].baud);
    for part in &parts {
        bytes.extend_from_slice(&part.bytes);
        let crc = crc16(&bytes);
        bytes.extend_from_slice(&crc.to_le_bytes());
    }
    Reply {
        id: BROADCAST_ID,
        bytes,
        return_delay,
        baud,
    }
}

/// Bulk Read: `id, address, length` per servo, each answering in turn with its own range.
fn bulk_read(servos: &mut [Servo], params: &[u8], now: Duration) -> Vec<Reply> {
    let mut out = Vec::new();
    for chunk in params.chunks_exact(5) {
        let (id, address, len) = (chunk[0], le_u16(&chunk[1..]), le_u16(&chunk[3..]));
        let Some(i) = find(servos, id, now) else {
            continue;
        };
        let s = &servos[i];
        if !answers(s.status_return_level(), Instruction::BulkRead) {
            continue;
        }
        out.push(match s.read(address, len) {
            Ok(d) => reply(s, id, 0, d),
            Err(k) => reply(s, id, k.code(), vec![]),
        });
    }
    out
}

/// Sync Write: address, length, then `id, data` per servo.
fn sync_write(servos: &mut [Servo], params: &[u8], now: Duration) {
    if params.len() < 4 {
        return;
    }
    let (address, len) = (le_u16(params), usize::from(le_u16(&params[2..])));
    for chunk in params[4..].chunks_exact(len + 1) {
        if let Some(i) = find(servos, chunk[0], now) {
            // Nobody answers a Sync Write, so a refused value is simply not stored.
            let _ = servos[i].write(address, &chunk[1..]);
        }
    }
}

/// Bulk Write: `id, address, length, data` per servo.
fn bulk_write(servos: &mut [Servo], params: &[u8], now: Duration) {
    let mut rest = params;
    while rest.len() >= 5 {
        let (id, address, len) = (rest[0], le_u16(&rest[1..]), usize::from(le_u16(&rest[3..])));
        let Some(data) = rest.get(5..5 + len) else {
            return;
        };
        if let Some(i) = find(servos, id, now) {
            // Nobody answers a Bulk Write, so a refused value is simply not stored.
            let _ = servos[i].write(address, data);
        }
        rest = &rest[5 + len..];
    }
}
