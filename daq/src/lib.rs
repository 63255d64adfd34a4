//! Data acquisition for rig: the tick scheduler on the rig's [`rig_clock::Clock`], sample
//! sources, the MCAP recorder and reader, recovery of unfinished files and the recording daemon.
#![deny(missing_docs)]

pub mod calibration;
mod chunk;
pub mod command;
pub mod config;
pub mod daemon;
pub mod error;
pub mod reader;
pub mod recorder;
pub mod recover;
pub mod sample;
pub mod scheduler;
pub mod source;
pub mod stream;
pub mod timesync;
