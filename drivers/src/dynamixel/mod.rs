//! Dynamixel Protocol 2.0 servos over serial (the MX-64AT of the source platform's drive modules).
//!
//! - [`packet`]: the sans-IO codec: [`encode`](packet::encode) instruction packets,
//!   [`Decoder`](packet::Decoder) for a byte stream (resynchronises after garbage, counts CRC
//!   errors), byte stuffing, [`Status`](packet::Status) packets and their error byte;
//! - [`crc`]: the protocol's CRC-16 (CRC-16/UMTS from the `crc` crate);
//! - [`control_table`]: item addresses and sizes, and [`Model`](control_table::Model) with
//!   the units of each model, so raw values convert in one place;
//! - [`mx64`]: the whole MX-64(2.0) control table as data (defaults, ranges, access);
//! - [`timing`]: wire-time arithmetic (bytes × 10 bits / baud, return delay) of transactions;
//! - [`bus`]: the blocking client [`Bus`] / [`DynamixelBus`]: ping, read, write, sync read,
//!   sync write and typed helpers;
//! - [`Error`]: one error type whose variants carry the numbers that explain them.
//!
//! The mock chain that answers like real servos over a pseudo-terminal is
//! [`crate::mock::dynamixel`]. Sources for every constant are in docs/dynamixel.md.
//!
//! ```
//! use rig_drivers::dynamixel::packet::{encode, Decoder, Instruction};
//!
//! // The e-manual's Ping of ID 1, and back.
//! let mut wire = Vec::new();
//! encode(1, Instruction::Ping.code(), &[], &mut wire).unwrap();
//! assert_eq!(wire, [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E]);
//! let mut d = Decoder::new();
//! d.push(&wire);
//! let p = d.next_packet().unwrap().unwrap();
//! assert_eq!((p.id, p.instruction, p.params.len()), (1, 0x01, 0));
//! ```

pub mod bus;
pub mod control_table;
pub mod crc;
pub mod error;
pub mod mx64;
pub mod packet;
pub mod port;
pub mod timing;

pub use bus::{Bus, BusStats, DynamixelBus, PingInfo, DEFAULT_RESPONSE_TIMEOUT};
pub use control_table::Model;
pub use error::{Error, Result, StatusErrorKind};
pub use port::Port;
