//! Opening an MCAP chunk record: its header's sizes checked against its body, its records
//! decompressed into memory that grows with the bytes the chunk really holds, its CRC checked,
//! then split into records. The reader and `rig recover` both open chunks here.
//!
//! Why not the `mcap` crate's reader: before decompressing a chunk it sets aside (and zeroes) as
//! much memory as the chunk's header says it holds uncompressed. A damaged or hostile header of
//! a 2 KB file asked for 944 MB (found by fuzzing, `fuzz/regressions/mcap_file/`).

use std::io::Read;

/// The most a chunk may hold uncompressed: far above what any recorder writes (rig's chunks are
/// well under a megabyte, other tools' a few), far below what a damaged size field could say.
pub(crate) const MAX_UNCOMPRESSED: u64 = 256 << 20;

/// A chunk body's header (after the record's opcode and length).
struct Header<'a> {
    uncompressed_size: u64,
    uncompressed_crc: u32,
    compression: &'a [u8],
    compressed: &'a [u8],
}

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    let s = b.get(at..at.checked_add(8)?)?;
    let mut a = [0u8; 8];
    a.copy_from_slice(s);
    Some(u64::from_le_bytes(a))
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    let s = b.get(at..at.checked_add(4)?)?;
    let mut a = [0u8; 4];
    a.copy_from_slice(s);
    Some(u32::from_le_bytes(a))
}

/// Start and end time (u64 each), uncompressed size (u64), CRC (u32), compression (string),
/// compressed size (u64) and that many bytes, filling the body exactly.
fn header(body: &[u8]) -> Result<Header<'_>, String> {
    let short = || format!("its header is cut off ({} bytes)", body.len());
    let uncompressed_size = le_u64(body, 16).ok_or_else(short)?;
    let uncompressed_crc = le_u32(body, 24).ok_or_else(short)?;
    let name_len = le_u32(body, 28).ok_or_else(short)? as usize;
    let compression = body
        .get(32..32usize.saturating_add(name_len))
        .ok_or_else(|| {
            format!(
                "its compression name of {name_len} bytes does not fit its {} bytes",
                body.len()
            )
        })?;
    let at = 32 + name_len;
    let compressed_size = le_u64(body, at).ok_or_else(short)?;
    let rest = &body[at + 8..];
    if compressed_size != rest.len() as u64 {
        return Err(format!(
            "it says {compressed_size} compressed bytes, its record holds {}",
            rest.len()
        ));
    }
    if uncompressed_size > MAX_UNCOMPRESSED {
        return Err(format!(
            "it says {uncompressed_size} bytes uncompressed, more than the {MAX_UNCOMPRESSED} rig opens"
        ));
    }
    Ok(Header {
        uncompressed_size,
        uncompressed_crc,
        compression,
        compressed: rest,
    })
}

/// The records a chunk's body holds, decompressed and checked against its CRC (when it has
/// one), as the bytes of its records back to back. All or nothing: an error says what is wrong.
pub(crate) fn decompress(body: &[u8]) -> Result<Vec<u8>, String> {
    let h = header(body)?;
    let records = match h.compression {
        b"" => h.compressed.to_vec(),
        b"zstd" => {
            let decoder = zstd::stream::read::Decoder::with_buffer(h.compressed)
                .map_err(|e| format!("zstd: {e}"))?;
            // One byte past the stated size, to tell "more than it says" from "exactly".
            let mut out = Vec::new();
            decoder
                .take(h.uncompressed_size + 1)
                .read_to_end(&mut out)
                .map_err(|e| format!("zstd: {e}"))?;
            out
        }
        other => {
            return Err(format!(
                "its compression `{}` is not one rig reads (it reads zstd and uncompressed chunks)",
                String::from_utf8_lossy(other)
            ))
        }
    };
    if records.len() as u64 != h.uncompressed_size {
        let held = if records.len() as u64 > h.uncompressed_size {
            "more than that".to_owned()
        } else {
            records.len().to_string()
        };
        return Err(format!(
            "it says {} bytes uncompressed, it holds {held}",
            h.uncompressed_size
        ));
    }
    if h.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(&records);
        if calculated != h.uncompressed_crc {
            return Err(format!(
                "its CRC does not match (saved {:#010x}, calculated {calculated:#010x})",
                h.uncompressed_crc
            ));
        }
    }
    Ok(records)
}

/// The records in a chunk's decompressed bytes, as `(opcode, body)`, each one's frame checked
/// against what is left; a frame that does not fit ends the walk with an error.
pub(crate) fn records(bytes: &[u8]) -> impl Iterator<Item = Result<(u8, &[u8]), String>> {
    let mut rest = bytes;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        let Some(len) = le_u64(rest, 1) else {
            let left = rest.len();
            rest = &[];
            return Some(Err(format!(
                "a record's frame is cut off ({left} bytes left in the chunk)"
            )));
        };
        let opcode = rest[0];
        let left = rest.len() as u64 - 9;
        if len > left {
            rest = &[];
            return Some(Err(format!(
                "record {opcode:#04x} says {len} bytes, {left} are left in the chunk"
            )));
        }
        let (body, after) = rest[9..].split_at(len as usize);
        rest = after;
        Some(Ok((opcode, body)))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chunk body around `records` with `compression`.
    fn body(records: &[u8], compression: &str, uncompressed_size: u64, crc: u32) -> Vec<u8> {
        let compressed = match compression {
            "zstd" => zstd::bulk::compress(records, 3).unwrap(),
            _ => records.to_vec(),
        };
        let mut b = Vec::new();
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend_from_slice(&uncompressed_size.to_le_bytes());
        b.extend_from_slice(&crc.to_le_bytes());
        b.extend_from_slice(&(compression.len() as u32).to_le_bytes());
        b.extend_from_slice(compression.as_bytes());
        b.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
        b.extend_from_slice(&compressed);
        b
    }

    fn two_records() -> Vec<u8> {
        let mut r = Vec::new();
        for (op, data) in [(0x05u8, &b"abc"[..]), (0x07, &b""[..])] {
            r.push(op);
            r.extend_from_slice(&(data.len() as u64).to_le_bytes());
            r.extend_from_slice(data);
        }
        r
    }

    #[test]
    fn a_chunk_opens_to_its_records_compressed_or_not() {
        let records = two_records();
        for compression in ["", "zstd"] {
            let crc = crc32fast::hash(&records);
            for crc in [crc, 0] {
                let b = body(&records, compression, records.len() as u64, crc);
                let out = decompress(&b).unwrap();
                assert_eq!(out, records);
                let split: Vec<_> = records_of(&out);
                assert_eq!(split, vec![(0x05, b"abc".to_vec()), (0x07, vec![])]);
            }
        }
    }

    fn records_of(bytes: &[u8]) -> Vec<(u8, Vec<u8>)> {
        records(bytes)
            .map(|r| r.map(|(op, b)| (op, b.to_vec())).unwrap())
            .collect()
    }

    #[test]
    fn a_stated_size_that_is_not_the_content_is_refused_without_allocating_it() {
        let records = two_records();
        let crc = crc32fast::hash(&records);
        // 944 MB claimed by a chunk of 30-odd bytes: refused by the cap.
        let err = decompress(&body(&records, "zstd", 989_858_785, crc)).unwrap_err();
        assert!(err.contains("more than the 268435456 rig opens"), "{err}");
        // Under the cap but more than the content: refused once the content runs out.
        let err = decompress(&body(&records, "zstd", 200 << 20, crc)).unwrap_err();
        assert!(err.contains("it holds 21"), "{err}");
        // Less than the content.
        let err = decompress(&body(&records, "zstd", 5, crc)).unwrap_err();
        assert!(err.contains("it holds more than that"), "{err}");
        let err = decompress(&body(&records, "", 5, crc)).unwrap_err();
        assert!(err.contains("it holds more than that"), "{err}");
    }

    #[test]
    fn damage_is_named() {
        let records = two_records();
        let n = records.len() as u64;
        let err = decompress(&body(&records, "zstd", n, 1234)).unwrap_err();
        assert!(err.contains("CRC does not match"), "{err}");
        let err = decompress(&body(&records, "lz4", n, 0)).unwrap_err();
        assert!(err.contains("`lz4` is not one rig reads"), "{err}");
        // A flipped byte in the compressed data: a zstd error, or else the CRC.
        let mut b = body(&records, "zstd", n, crc32fast::hash(&records));
        let last = b.len() - 3;
        b[last] ^= 0xff;
        assert!(decompress(&b).is_err());
        b.truncate(50);
        let err = decompress(&b).unwrap_err();
        assert!(err.contains("compressed bytes, its record holds"), "{err}");
        assert!(decompress(&[0; 10]).unwrap_err().contains("cut off"));
        // A compression name longer than the body.
        let mut b = body(&records, "", n, 0);
        b[28..32].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decompress(&b).unwrap_err().contains("does not fit"));
    }

    #[test]
    fn inner_frames_are_checked_against_what_is_left() {
        let mut r = two_records();
        r.extend_from_slice(&[0x05, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 1]);
        let got: Vec<_> = records(&r).collect();
        assert_eq!(got.len(), 3);
        assert!(got[2].as_ref().unwrap_err().contains("1 are left"));
        let got: Vec<_> = records(&[0x05, 1, 0]).collect();
        assert!(got[0].as_ref().unwrap_err().contains("frame is cut off"));
    }
}
