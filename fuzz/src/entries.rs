// The fuzz entry points: each takes any bytes, feeds them to one of rig's parsers the way the
// outside world would, and checks what must hold whatever the input. A panic or a broken
// invariant is a bug; every rejection must come back as a typed error. Shared with the main
// package's stable regression test through `#[path]`, so it uses only rig's public API.

use std::path::Path;
use std::time::Duration;

use rig_drivers::dynamixel::packet::{self, Status};
use rig_drivers::link::{CanDecoder, CanFrame, Decoder};

/// Split `data` into chunks at the lengths its own bytes suggest, as reads from a port do.
fn chunks(data: &[u8]) -> impl Iterator<Item = &[u8]> {
    let mut rest = data;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        let n = (usize::from(rest[0]) % 64 + 1).min(rest.len());
        let (head, tail) = rest.split_at(n);
        rest = tail;
        Some(head)
    })
}

/// The serial frame decoder (COBS + CRC + message parse), fed in port-sized chunks: it consumes
/// every byte, counts every byte, and never yields a frame for a module id above 0x7F.
pub fn frame_decoder(data: &[u8]) {
    let mut decoder = Decoder::new();
    for chunk in chunks(data) {
        let mut used = 0;
        while used < chunk.len() {
            let (n, frame) = decoder.push(&chunk[used..]);
            assert!(n > 0 || frame.is_some(), "no progress");
            assert!(used + n <= chunk.len());
            used += n;
            if let Some(f) = frame {
                assert!(f.module <= 0x7F, "module id {}", f.module);
            }
        }
    }
    assert_eq!(decoder.counters().bytes, data.len() as u64);
}

/// The CAN decoder (segmented messages reassembled per module), fed frames cut from the input:
/// two bytes of identifier, one of length, then the data.
pub fn can_decoder(data: &[u8]) {
    let mut decoder = CanDecoder::new();
    let mut rest = data;
    let mut frames = 0u64;
    while rest.len() >= 3 {
        let id = u16::from_le_bytes([rest[0], rest[1]]) & 0x7FF;
        let len = (usize::from(rest[2]) % 9).min(rest.len() - 3);
        let Some(frame) = CanFrame::new(id, &rest[3..3 + len]) else {
            panic!("an 11-bit id and ≤ 8 bytes must make a frame");
        };
        let _ = decoder.push(&frame);
        frames += 1;
        rest = &rest[3 + len..];
    }
    assert_eq!(decoder.counters().bytes, frames);
}

/// The Dynamixel Protocol 2.0 decoder: packets out of any byte stream, status packets read from
/// them, and nothing left buffered that it could have decided on.
pub fn dynamixel_decoder(data: &[u8]) {
    let mut decoder = packet::Decoder::new();
    for chunk in chunks(data) {
        decoder.push(chunk);
        while let Some(p) = decoder.next_packet() {
            if let Ok(p) = p {
                if let Ok(s) = Status::from_packet(p) {
                    let _ = s.check();
                }
            }
        }
        assert!(decoder.buffered() <= data.len());
    }
}

/// Text for the text parsers: the input as UTF-8, or nothing (they take `&str`; invalid UTF-8
/// is refused before them by `read_to_string`).
fn text(data: &[u8]) -> Option<&str> {
    std::str::from_utf8(data).ok()
}

/// A `rig.toml`: either a config or errors, each at a line and column inside the text.
pub fn rig_config(data: &[u8]) {
    let Some(text) = text(data) else { return };
    if let Err(e) = rig_daq::config::RigConfig::parse(text, Path::new("fuzz/rig.toml")) {
        let lines = text.lines().count().max(1) + 1;
        for d in e.diagnostics() {
            assert!(d.line >= 1 && d.line <= lines, "line {} of {lines}", d.line);
            assert!(d.col >= 1, "column {}", d.col);
            assert!(!d.message.is_empty());
        }
        let _ = e.to_string();
    }
}

/// A model parameter file.
pub fn model_params(data: &[u8]) {
    let Some(text) = text(data) else { return };
    if let Err(e) = rig_hil::Params::from_toml_str(text, Path::new("fuzz/model.toml")) {
        let _ = e.to_string();
    }
}

/// A calibration file.
pub fn calibration_file(data: &[u8]) {
    let Some(text) = text(data) else { return };
    if let Err(e) =
        rig_daq::calibration::CalibrationFile::parse(text, Path::new("fuzz/calibration.toml"))
    {
        let _ = e.to_string();
    }
}

/// CSV import: a log for `rig analyze` and a command export for `rig hil run --sim`.
pub fn csv_import(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let _ = rig_hil::analysis::csv::read_csv_str(text, "fuzz.csv");
    let _ = rig_hil::lockstep::replay_from_csv_str(
        text,
        Path::new("fuzz.csv"),
        Duration::from_millis(5),
        &[1, 2],
    );
}

/// A recording as found on disk (cut, corrupted, or not MCAP at all): rig's reader, `rig export`
/// and `rig recover` take it; whatever recover writes is a finished file rig's reader reads whole.
pub fn mcap_file(data: &[u8]) {
    let Ok(dir) = tempfile::tempdir() else { return };
    let input = dir.path().join("in.mcap");
    if std::fs::write(&input, data).is_err() {
        return;
    }
    let _ = rig_daq::reader::read(&input);
    let _ = rig_daq::recover::is_finished(&input);
    // `rig export`: every topic as CSV, through the same record checks.
    let _ = rig_hil::analysis::export::export_csv(&input, &dir.path().join("csv"), None);
    let output = dir.path().join("out.mcap");
    if let Ok(report) = rig_daq::recover::recover(&input, Some(&output)) {
        match rig_daq::reader::read(&report.output) {
            Ok(rec) => assert!(
                matches!(rec.end, rig_daq::reader::End::Finished),
                "recover wrote an unfinished file: {:?}",
                rec.end
            ),
            Err(e) => panic!("recover wrote a file rig cannot read: {e}"),
        }
    } else {
        assert!(!output.exists(), "a failed recover left its output behind");
    }
}
