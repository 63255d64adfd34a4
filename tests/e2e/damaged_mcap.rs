//! Recordings whose length fields are damaged: a few bytes of a cut or corrupted file that say a
//! string, a byte field or an index is up to 4 GiB long. The `mcap` crate reserves such a length
//! before it reads it, which a board with strict memory overcommit answers by aborting the
//! process. rig checks each record's lengths against the record first, so `rig export`,
//! `rig analyze`'s reader and `rig recover` refuse these files in words; run here under a 500 MB
//! address-space limit (`ulimit -v`), where the reservation would abort them (signal 6).

use std::path::Path;

use crate::util::rig;

const MAGIC: &[u8] = b"\x89MCAP0\r\n";
const HUGE: u32 = 0x7FFF_FFF0;

fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
    let mut r = vec![opcode];
    r.extend_from_slice(&(body.len() as u64).to_le_bytes());
    r.extend_from_slice(body);
    r
}

fn string(s: &[u8]) -> Vec<u8> {
    let mut r = (s.len() as u32).to_le_bytes().to_vec();
    r.extend_from_slice(s);
    r
}

/// MAGIC, a header, `records`, a data end, MAGIC.
fn file(records: &[Vec<u8>]) -> Vec<u8> {
    let mut f = MAGIC.to_vec();
    f.extend(record(0x01, &[string(b""), string(b"rig")].concat()));
    for r in records {
        f.extend_from_slice(r);
    }
    f.extend(record(0x0F, &0u32.to_le_bytes()));
    f.extend_from_slice(MAGIC);
    f
}

/// One file per kind of damaged length, each named for what it holds.
fn damaged_files() -> Vec<(&'static str, Vec<u8>)> {
    let huge = HUGE.to_le_bytes();
    // A channel inside an uncompressed chunk (CRC 0: not checked) whose topic is "2 GiB" long.
    let channel = record(
        0x04,
        &[&[1, 0, 0, 0][..], &huge, b"/wheel/1/current"].concat(),
    );
    let chunk = [
        &0u64.to_le_bytes()[..],
        &0u64.to_le_bytes(),
        &(channel.len() as u64).to_le_bytes(),
        &0u32.to_le_bytes(),
        &string(b""),
        &(channel.len() as u64).to_le_bytes(),
        &channel,
    ]
    .concat();
    vec![
        (
            "metadata-name",
            file(&[record(
                0x0C,
                &[&huge[..], &[b'x'; 16], &0u32.to_le_bytes()].concat(),
            )]),
        ),
        (
            "metadata-map",
            file(&[record(
                0x0C,
                &[&string(b"rig")[..], &huge, &[b'y'; 16]].concat(),
            )]),
        ),
        (
            "message-index",
            file(&[record(0x07, &[&[1, 0][..], &huge, &[0; 16]].concat())]),
        ),
        (
            "chunk-compression",
            file(&[record(
                0x06,
                &[&[0u8; 28][..], &huge, b"zstd", &0u64.to_le_bytes()].concat(),
            )]),
        ),
        ("channel-in-chunk", file(&[record(0x06, &chunk)])),
    ]
}

/// `rig ARGS` under a 500 MB address-space limit: its exit code and stderr.
fn rig_limited(args: &[&str]) -> (Option<i32>, String) {
    rig_limited_to(500_000, args)
}

/// `rig args` under an address-space limit of `kb` kB.
fn rig_limited_to(kb: u64, args: &[&str]) -> (Option<i32>, String) {
    let bin = rig().get_program().to_owned();
    let mut script = format!("ulimit -v {kb}; exec \"$0\"");
    for i in 0..args.len() {
        script.push_str(&format!(" \"${}\"", i + 1));
    }
    let out = std::process::Command::new("sh")
        .arg("-c")
        .arg(script)
        .arg(bin)
        .args(args)
        .env_remove("RIG_LOG")
        .output()
        .expect("sh runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 temp path")
}

#[test]
fn damaged_length_fields_are_refused_in_words_not_by_aborting() {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in damaged_files() {
        let input = dir.path().join(format!("{name}.mcap"));
        std::fs::write(&input, bytes).unwrap();
        let csv = dir.path().join(format!("{name}-csv"));
        let (code, stderr) = rig_limited(&["export", path_str(&input), "--csv", path_str(&csv)]);
        assert_eq!(code, Some(1), "{name}: rig export: {stderr}");
        assert!(
            stderr.contains("damaged") || stderr.contains("exceeds space in record"),
            "{name}: {stderr}"
        );
        let out = dir.path().join(format!("{name}-recovered.mcap"));
        let (code, stderr) = rig_limited(&["recover", path_str(&input), "-o", path_str(&out)]);
        assert_eq!(code, Some(1), "{name}: rig recover: {stderr}");
        assert!(stderr.contains("nothing to salvage"), "{name}: {stderr}");
        // rig's reader (what `rig analyze` reads through) in this process: the record is
        // named as damaged, nothing before it is lost.
        let rec = rig_daq::reader::read(&input).unwrap();
        let rig_daq::reader::End::Truncated(reason) = &rec.end else {
            panic!("{name}: {:?}", rec.end)
        };
        assert!(
            reason.contains("damaged") || reason.contains("exceeds"),
            "{name}: {reason}"
        );
    }
}

/// Found by the `mcap_file` fuzz target's long run: a recording whose data section is whole but
/// whose summary section holds a channel with a message-encoding length of 4 GiB. `rig recover`
/// read the summary through the crate's summary reader, which reserved that length first: under
/// the limit it aborted ("memory allocation of 4294967292 bytes failed", exit 134). Now each
/// summary record's lengths are checked before the crate parses it: the summary is named as
/// damaged and the data section is salvaged.
#[test]
fn a_summary_record_with_a_damaged_length_is_named_and_the_data_salvaged() {
    let dir = tempfile::tempdir().unwrap();
    let input = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/regressions/mcap_file/oom-summary-channel");
    let out = dir.path().join("recovered.mcap");
    let (code, stderr) = rig_limited(&["recover", path_str(&input), "-o", path_str(&out)]);
    assert_eq!(code, Some(0), "rig recover: {stderr}");
    let rec = rig_daq::reader::read(&out).unwrap();
    assert_eq!(rec.end, rig_daq::reader::End::Finished);
    // 18 messages come through (12 of them samples); the damaged metadata before them is
    // skipped, the summary is rebuilt.
    assert_eq!(rec.samples.len(), 12, "{stderr}");
    let csv = dir.path().join("csv");
    let (code, stderr) = rig_limited(&["export", path_str(&input), "--csv", path_str(&csv)]);
    assert_eq!(code, Some(1), "rig export: {stderr}");
    assert!(stderr.contains("damaged"), "{stderr}");
}

/// A record whose length field says 900 MB in a file of a few hundred bytes (a cut file whose
/// length bytes were damaged, or a corrupt sector). The `mcap` crate's reader asks for the whole
/// record at once; rig used to hand it a buffer of that size, zeroed, before reading a byte,
/// which under the limit aborted the process. Now rig reads a record a piece at a time, so
/// memory follows the bytes the file holds: the record is found cut short, what came before it
/// is kept.
#[test]
fn a_record_longer_than_its_file_is_found_short_without_allocating_its_length() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = MAGIC.to_vec();
    bytes.extend(record(0x01, &[string(b""), string(b"rig")].concat()));
    // A metadata record declaring 900 MB, followed by 200 bytes of it.
    bytes.push(0x0C);
    bytes.extend_from_slice(&900_000_000u64.to_le_bytes());
    bytes.extend_from_slice(&[b'z'; 200]);
    let input = dir.path().join("long-record.mcap");
    std::fs::write(&input, &bytes).unwrap();
    let csv = dir.path().join("csv");
    let (code, stderr) = rig_limited(&["export", path_str(&input), "--csv", path_str(&csv)]);
    assert_ne!(code, Some(134), "rig export aborted: {stderr}");
    assert_ne!(code, None, "rig export was killed: {stderr}");
    let out = dir.path().join("recovered.mcap");
    let (code, stderr) = rig_limited(&["recover", path_str(&input), "-o", path_str(&out)]);
    assert_eq!(code, Some(1), "rig recover: {stderr}");
    assert!(stderr.contains("nothing to salvage"), "{stderr}");
    // In this process, through rig's reader: the file is cut short, nothing is lost before it.
    let rec = rig_daq::reader::read(&input).unwrap();
    assert!(
        matches!(
            rec.end,
            rig_daq::reader::End::Truncated(_) | rig_daq::reader::End::Unfinished
        ),
        "{:?}",
        rec.end
    );
    // Memory followed the file: this process's peak resident size stayed far below 900 MB.
    let peak_kb = peak_rss_kb();
    assert!(peak_kb < 400_000, "peak RSS {peak_kb} kB");
}

/// This process's peak resident size, kB.
fn peak_rss_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

/// A chunk whose header says 944 MB uncompressed around a few bytes of zstd (found by fuzzing:
/// `fuzz/regressions/mcap_file/timeout-chunk-claims-944mb`, a 1938-byte file). The `mcap`
/// crate's reader sets aside and zeroes a chunk's stated size before decompressing it: 2.3 s
/// and 944 MB for `rig export` of a 2 KB file, an abort under the limit. rig now opens chunks
/// itself, its memory growing with what the chunk really decompresses to, and refuses the
/// chunk in words: what it said, what it held.
#[test]
fn a_chunk_claiming_more_than_it_holds_is_refused_without_allocating_its_claim() {
    let dir = tempfile::tempdir().unwrap();
    // A schema record inside the chunk, compressed for real.
    let inner = record(
        0x03,
        &[
            1u16.to_le_bytes().to_vec(),
            string(b"s"),
            string(b"jsonschema"),
            string(b"{}"),
        ]
        .concat(),
    );
    let compressed = zstd::bulk::compress(&inner, 3).unwrap();
    let claimed: u64 = 989_858_785;
    let mut body = Vec::new();
    body.extend_from_slice(&0u64.to_le_bytes());
    body.extend_from_slice(&0u64.to_le_bytes());
    body.extend_from_slice(&claimed.to_le_bytes());
    body.extend_from_slice(&crc32fast::hash(&inner).to_le_bytes());
    body.extend(string(b"zstd"));
    body.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
    body.extend_from_slice(&compressed);
    let bytes = file(&[record(0x06, &body)]);
    assert!(bytes.len() < 200);
    let input = dir.path().join("chunk-claim.mcap");
    std::fs::write(&input, &bytes).unwrap();
    let csv = dir.path().join("csv");
    let (code, stderr) = rig_limited(&["export", path_str(&input), "--csv", path_str(&csv)]);
    assert_eq!(code, Some(1), "rig export: {stderr}");
    assert!(
        stderr.contains("says 989858785 bytes uncompressed, more than the 268435456 rig opens"),
        "{stderr}"
    );
    let out = dir.path().join("recovered.mcap");
    let (code, stderr) = rig_limited(&["recover", path_str(&input), "-o", path_str(&out)]);
    assert_ne!(code, Some(134), "rig recover aborted: {stderr}");
    assert_ne!(code, None, "rig recover was killed: {stderr}");
    // Under rig's cap the claim is refused once the content runs out, not set aside: 200 MB
    // claimed, 30-odd bytes held, under a limit of 200 MB that setting it aside would exceed.
    let mut small_claim = body.clone();
    small_claim[16..24].copy_from_slice(&(200u64 << 20).to_le_bytes());
    let input2 = dir.path().join("chunk-claim-200mb.mcap");
    std::fs::write(&input2, file(&[record(0x06, &small_claim)])).unwrap();
    let (code, stderr) = rig_limited_to(
        200_000,
        &["export", path_str(&input2), "--csv", path_str(&csv)],
    );
    assert_eq!(code, Some(1), "rig export: {stderr}");
    assert!(
        stderr.contains(&format!(
            "says {} bytes uncompressed, it holds {}",
            200u64 << 20,
            inner.len()
        )),
        "{stderr}"
    );
    // In this process, through rig's reader: damaged, in words, and memory followed the file
    // (the peak is the whole test process's, other tests included).
    for path in [&input, &input2] {
        let rec = rig_daq::reader::read(path).unwrap();
        assert!(
            matches!(rec.end, rig_daq::reader::End::Truncated(_)),
            "{:?}",
            rec.end
        );
    }
    let peak_kb = peak_rss_kb();
    assert!(peak_kb < 400_000, "peak RSS {peak_kb} kB");
}
