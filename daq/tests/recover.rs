//! Crash and full-disk behaviour with real processes: a recorder SIGKILLed mid-recording loses at
//! most the last flush interval after `recover`, and a recorder hitting RLIMIT_FSIZE stops with a
//! clear error and leaves a finished, readable file.
//!
//! Each scenario runs its recorder in a child process: this test binary re-run with `--exact
//! <child test> --ignored`, the child test reading its orders from the environment.

mod common;

use std::io::{BufRead, BufReader};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use rig_clock::Clock;
use rig_daq::error::Error;
use rig_daq::reader::{self, End};
use rig_daq::recorder::{Recorder, RecorderOptions, Session};
use rig_daq::recover;
use rig_daq::sample::{Quantity, Sample, Topic, Unit};
use rig_daq::scheduler::{Scheduler, SchedulerOptions, Wait};

const PERIOD: Duration = Duration::from_millis(5);
const WHEELS: u8 = 4;
const FLUSH: Duration = Duration::from_millis(250);

fn sample(wheel: u8, tick: u64, host_time: Duration) -> Sample {
    Sample {
        topic: Topic::new(wheel, Quantity::Current),
        tick,
        host_time,
        device_time_us: None,
        sequence: Some(tick),
        raw: (tick % 30_000) as i32,
        value: f64::from(wheel) + tick as f64 * 1e-3,
        unit: Unit::Ampere,
    }
}

fn options() -> RecorderOptions {
    RecorderOptions {
        flush_interval: FLUSH,
        session: Session::new("test", "host").with_config("[rig]\n"),
        ..RecorderOptions::default()
    }
}

fn child(test: &str, env: &[(&str, &Path)]) -> Command {
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args([
        "--exact",
        test,
        "--ignored",
        "--nocapture",
        "--test-threads",
        "1",
    ]);
    for (k, v) in env {
        c.env(k, v);
    }
    c
}

/// Child: record 4 wheels on the real clock at 5 ms, printing `tick N` after each tick's writes.
#[test]
#[ignore = "child process of killed_recording_recovers_all_but_the_last_flush_interval"]
fn child_records_until_killed() {
    let path = PathBuf::from(std::env::var_os("RIG_TEST_MCAP").unwrap());
    let clock = Clock::monotonic();
    let opts = SchedulerOptions {
        wait: Wait::Sleep,
        ..Default::default()
    };
    let mut sched = Scheduler::new(clock.clone(), PERIOD, opts).unwrap();
    let mut rec = Recorder::create(&path, &clock, options()).unwrap();
    loop {
        let t = sched.wait_next();
        if let Some(gap) = t.gap() {
            rec.write_gap(&gap).unwrap();
        }
        for wheel in 0..WHEELS {
            rec.write(&sample(wheel, t.index, clock.now())).unwrap();
        }
        println!("tick {}", t.index);
    }
}

#[test]
fn killed_recording_recovers_all_but_the_last_flush_interval() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let mut proc = child("child_records_until_killed", &[("RIG_TEST_MCAP", &path)])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut last_seen = None;
    for line in BufReader::new(proc.stdout.take().unwrap()).lines() {
        let line = line.unwrap();
        if let Some(n) = line.strip_prefix("tick ") {
            let n: u64 = n.parse().unwrap();
            last_seen = Some(n);
            // About 1.6 s in, and not on a flush boundary by construction of anything.
            if n >= 321 {
                proc.kill().unwrap(); // SIGKILL
                break;
            }
        }
    }
    let status = proc.wait().unwrap();
    assert_eq!(status.signal(), Some(libc::SIGKILL));
    let last_seen = last_seen.expect("the child printed no tick (did it start?)");

    // The killed file: no footer; our reader reads it up to the last complete chunk.
    let raw = reader::read(&path).unwrap();
    assert_ne!(raw.end, End::Finished);

    let report = recover::recover(&path, None).unwrap();
    assert_eq!(report.output, dir.path().join("killed.recovered.mcap"));
    assert_eq!(report.messages as usize, raw.samples.len() + raw.gaps.len());
    assert_eq!(report.attachments, 1);
    let rec = reader::read(&report.output).unwrap();
    assert_eq!(rec.end, End::Finished);
    assert!(
        rec.samples == raw.samples,
        "recovered samples differ from the killed file's"
    );
    assert_eq!(rec.attachment("rig.toml"), Some(&b"[rig]\n"[..]));

    // Every tick up to the last recovered one is there for all wheels, or recorded as a gap.
    let last = rec.samples.last().unwrap().tick;
    let mut covered = vec![0u8; last as usize + 1];
    for s in &rec.samples {
        covered[s.tick as usize] += 1;
    }
    for g in &rec.gaps {
        for k in g.first_tick..g.first_tick + g.missed {
            covered[k as usize] += WHEELS;
        }
    }
    // A flush can fall between two wheels of the last tick, so that one may be partial.
    let bad = covered[..last as usize].iter().position(|&c| c != WHEELS);
    assert_eq!(bad, None, "ticks missing or doubled before {last}");
    assert!((1..=WHEELS).contains(&covered[last as usize]));
    // Lost: at most one flush interval of ticks (50) plus the tick being written.
    let lost_ticks = last_seen.saturating_sub(last);
    let max_lost = (FLUSH.as_nanos() / PERIOD.as_nanos()) as u64 + 1;
    assert!(
        lost_ticks <= max_lost,
        "lost {lost_ticks} ticks (last printed {last_seen}, last recovered {last})"
    );
    println!("last printed tick {last_seen}, last recovered {last}: lost {lost_ticks} ticks");
    // The mcap crate finds the recovered file's summary.
    let bytes = std::fs::read(&report.output).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.stats.unwrap().message_count, report.messages);
}

/// File-size limit of the full-disk child.
const FSIZE_LIMIT: u64 = 96 * 1024;

/// Child: limit the file size (EFBIG acts as a full disk), ignore SIGXFSZ, record on a virtual
/// clock until the recorder stops, print what it said.
#[test]
#[ignore = "child process of full_disk_stops_with_a_clear_error_and_a_finished_file"]
fn child_records_until_disk_full() {
    let path = PathBuf::from(std::env::var_os("RIG_TEST_MCAP").unwrap());
    let limit = libc::rlimit {
        rlim_cur: FSIZE_LIMIT,
        rlim_max: FSIZE_LIMIT,
    };
    // SAFETY: plain syscalls with valid arguments; this process only runs this test.
    unsafe {
        assert_eq!(libc::setrlimit(libc::RLIMIT_FSIZE, &limit), 0);
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
    let clock = Clock::virtual_clock();
    let mut sched = Scheduler::new(clock.clone(), PERIOD, SchedulerOptions::default()).unwrap();
    let mut rec = Recorder::create(&path, &clock, options()).unwrap();
    let mut written = 0u64;
    loop {
        let t = sched.wait_next();
        for wheel in 0..WHEELS {
            match rec.write(&sample(wheel, t.index, clock.now())) {
                Ok(()) => written += 1,
                Err(e) => {
                    let kept = match &e {
                        Error::DiskFull { kept_messages, .. } => *kept_messages,
                        _ => u64::MAX,
                    };
                    println!("@written {written} kept {kept}");
                    println!("@error {e}");
                    let cause = std::error::Error::source(&e).map(ToString::to_string);
                    println!("@cause {}", cause.unwrap_or_default());
                    let again = rec.write(&sample(0, t.index, clock.now())).unwrap_err();
                    println!("@again {again}");
                    let fin = rec.finish().unwrap_err();
                    println!("@finish {fin}");
                    return;
                }
            }
        }
    }
}

#[test]
fn full_disk_stops_with_a_clear_error_and_a_finished_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    let out = child("child_records_until_disk_full", &[("RIG_TEST_MCAP", &path)])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "child failed: {stdout}");
    let line = |p: &str| {
        stdout
            .lines()
            .find_map(|l| l.find(p).map(|i| &l[i + p.len()..]))
            .unwrap_or_else(|| panic!("no {p:?} in {stdout}"))
            .to_string()
    };
    let counts: Vec<u64> = line("@written ")
        .split(" kept ")
        .map(|n| n.parse().unwrap())
        .collect();
    let (written, kept) = (counts[0], counts[1]);
    let error = line("@error ");
    assert!(
        error.contains("file-size limit (RLIMIT_FSIZE, ulimit -f) reached after"),
        "{error}"
    );
    // The OS error is the source, not also part of the message (chains would print it twice).
    assert!(!error.contains("os error"), "{error}");
    assert_eq!(line("@cause "), "File too large (os error 27)");
    assert!(error.contains("finished and readable"), "{error}");
    assert!(line("@again ").contains("stopped on an earlier error"));
    assert!(line("@finish ").contains("stopped on an earlier error"));

    let len = std::fs::metadata(&path).unwrap().len();
    assert!(len <= FSIZE_LIMIT, "{len}");
    let rec = reader::read(&path).unwrap();
    assert_eq!(rec.end, End::Finished);
    assert_eq!(rec.samples.len() as u64, kept);
    // All but at most one flush interval of samples survived (50 ticks × 4 wheels)...
    assert!(written - kept <= 50 * u64::from(WHEELS), "{written} {kept}");
    // ...and the kept ones are the first ones, complete and in order.
    for (i, s) in rec.samples.iter().enumerate() {
        let tick = i as u64 / u64::from(WHEELS);
        assert_eq!(*s, sample((i % 4) as u8, tick, PERIOD * (tick as u32 + 1)));
    }
    assert!(kept > 1000, "only {kept} samples in {len} bytes");

    // The independent Python reader opens it as a finished file, too.
    if !common::python_has("mcap.reader") {
        return;
    }
    let n: u64 = common::run_python(
        "import sys\nfrom mcap.reader import make_reader\n\
         r = make_reader(open(sys.argv[1], 'rb'))\n\
         print(sum(1 for _ in r.iter_messages()))",
        &path,
    )
    .trim()
    .parse()
    .unwrap();
    assert_eq!(n, kept);
}

/// Cut a finished recording at many points, as a crash could: recovery never fails past the
/// header, always yields a prefix of the original samples, and yields more the later the cut.
#[test]
fn recovery_of_every_cut_point_gives_a_growing_prefix() {
    let dir = scratch();
    let full = dir.path().join("full.mcap");
    let clock = Clock::virtual_clock();
    let mut sched = Scheduler::new(clock.clone(), PERIOD, SchedulerOptions::default()).unwrap();
    let mut rec = Recorder::create(&full, &clock, options()).unwrap();
    for _ in 0..2000 {
        let t = sched.wait_next();
        for wheel in 0..WHEELS {
            rec.write(&sample(wheel, t.index, clock.now())).unwrap();
        }
    }
    rec.finish().unwrap();
    let bytes = std::fs::read(&full).unwrap();
    let original = reader::read(&full).unwrap().samples;
    assert_eq!(original.len(), 8000);

    let mut last_count = 0;
    let mut distinct = std::collections::BTreeSet::new();
    let step = bytes.len() / 97;
    for (i, cut) in (0..bytes.len())
        .step_by(step)
        .chain([bytes.len()])
        .enumerate()
    {
        let cut_path = dir.path().join(format!("cut{i}.mcap"));
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        let out = dir.path().join(format!("cut{i}.out.mcap"));
        match recover::recover(&cut_path, Some(&out)) {
            Ok(report) => {
                let got = reader::read(&out).unwrap();
                assert_eq!(got.end, End::Finished);
                let n = got.samples.len();
                assert!(got.samples[..] == original[..n], "cut {cut}: not a prefix");
                assert!(n >= last_count, "cut {cut}: {n} < {last_count}");
                assert_eq!(report.messages as usize, n);
                last_count = n;
                distinct.insert(n);
            }
            Err(Error::EmptyFile { .. }) => assert_eq!(cut, 0),
            Err(Error::TooShort { len, .. }) => assert!(len < 8 && len == cut as u64),
            Err(Error::HeaderOnly { .. }) => assert!(distinct.is_empty(), "cut {cut} refused"),
            Err(e) => panic!("cut {cut}: {e}"),
        }
    }
    // The uncut file gives everything; the cuts in between give many different prefixes (the
    // file has ~40 chunks, one per 250 ms).
    assert_eq!(last_count, 8000);
    assert!(distinct.len() > 30, "{distinct:?}");
}

/// A scratch folder for the tests that recover hundreds of cuts: in /dev/shm when there is one,
/// since each recovery ends with an fsync that a loaded disk makes slow.
fn scratch() -> tempfile::TempDir {
    let shm = Path::new("/dev/shm");
    if shm.is_dir() {
        if let Ok(dir) = tempfile::tempdir_in(shm) {
            return dir;
        }
    }
    tempfile::tempdir().unwrap()
}

/// The offset just past the file's header record: cuts before it hold nothing to salvage.
fn n_header(bytes: &[u8]) -> usize {
    let len = u64::from_le_bytes(bytes[9..17].try_into().unwrap()) as usize;
    8 + 9 + len
}

/// A finished multi-chunk recording: `ticks` ticks of 4 wheels, flushed every 250 ms.
fn recorded(path: &Path, ticks: u64) -> Vec<u8> {
    let clock = Clock::virtual_clock();
    let mut sched = Scheduler::new(clock.clone(), PERIOD, SchedulerOptions::default()).unwrap();
    let mut rec = Recorder::create(path, &clock, options()).unwrap();
    for _ in 0..ticks {
        let t = sched.wait_next();
        for wheel in 0..WHEELS {
            rec.write(&sample(wheel, t.index, clock.now())).unwrap();
        }
    }
    rec.finish().unwrap();
    std::fs::read(path).unwrap()
}

/// The example recording in `recordings/`.
fn example() -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../recordings/mock-diff2-2s.mcap");
    std::fs::read(path).unwrap()
}

/// Messages in a finished file, read by the `mcap` crate (every one must read), and checked
/// against its summary's statistics.
fn crate_reads(bytes: &[u8]) -> u64 {
    let mut n = 0;
    for m in mcap::MessageStream::new(bytes).unwrap() {
        m.unwrap();
        n += 1;
    }
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    assert_eq!(summary.stats.unwrap().message_count, n);
    n
}

/// Write `bytes` as `name` in `dir` and recover it beside; the report or error, and the output's
/// path.
fn recover_bytes(
    dir: &Path,
    name: &str,
    bytes: &[u8],
) -> (Result<recover::RecoverReport, Error>, PathBuf) {
    let input = dir.join(format!("{name}.mcap"));
    std::fs::write(&input, bytes).unwrap();
    let out = dir.join(format!("{name}.out.mcap"));
    (recover::recover(&input, Some(&out)), out)
}

/// Each chunk's start offset and message count, from the finished file's own index.
fn chunks_of(bytes: &[u8]) -> Vec<(u64, u64)> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    summary
        .chunk_indexes
        .iter()
        .map(|c| {
            (
                c.chunk_start_offset,
                summary.stream_chunk(bytes, c).unwrap().count() as u64,
            )
        })
        .collect()
}

#[test]
fn a_file_cut_short_of_its_footer_is_not_called_finished() {
    let dir = scratch();
    let bytes = example();
    let total = crate_reads(&bytes);
    for cut in 1..=821 {
        let (got, out) = recover_bytes(
            dir.path(),
            &format!("cut{cut}"),
            &bytes[..bytes.len() - cut],
        );
        let report = got.unwrap_or_else(|e| panic!("cut {cut}: {e}"));
        assert_ne!(report.input_end, End::Finished, "cut {cut}");
        assert!(!recover::is_finished(&dir.path().join(format!("cut{cut}.mcap"))).unwrap());
        // The data section is whole until the cut reaches into it.
        let n = crate_reads(&std::fs::read(&out).unwrap());
        assert_eq!(n, report.messages);
        assert!(n <= total);
    }
    // Cutting only the summary keeps every message.
    let (got, _) = recover_bytes(dir.path(), "footer", &bytes[..bytes.len() - 8]);
    assert_eq!(got.unwrap().messages, total);
    // The whole file is finished.
    let (got, _) = recover_bytes(dir.path(), "whole", &bytes);
    assert_eq!(got.unwrap().input_end, End::Finished);
}

#[test]
fn a_file_cut_before_its_first_record_is_refused_with_what_it_is() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = example();
    for cut in 0..n_header(&bytes) + 1 {
        let (got, out) = recover_bytes(dir.path(), &format!("cut{cut}"), &bytes[..cut]);
        let err = got.unwrap_err();
        let text = err.to_string();
        match cut {
            0 => assert!(matches!(err, Error::EmptyFile { .. }) && text.contains("empty file")),
            1..8 => assert!(
                matches!(err, Error::TooShort { len, .. } if len == cut as u64)
                    && text.contains(&format!("{cut} bytes, too short to be MCAP")),
                "{text}"
            ),
            _ => assert!(
                matches!(err, Error::HeaderOnly { .. })
                    && text.contains("MCAP header only")
                    && text.contains("nothing to salvage"),
                "cut {cut}: {text}"
            ),
        }
        // No empty "recovered" file is left behind.
        assert!(!out.exists(), "cut {cut}");
    }
    // Not MCAP at all: said so, with the first bytes.
    let (got, _) = recover_bytes(dir.path(), "text", b"Carrots and other things");
    let text = got.unwrap_err().to_string();
    assert!(
        text.contains("not an MCAP file") && text.contains("43, 61, 72"),
        "{text}"
    );
}

#[test]
fn a_corrupt_chunk_in_the_middle_is_skipped_and_the_salvage_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = recorded(&dir.path().join("full.mcap"), 2000);
    let total = crate_reads(&bytes);
    let chunks = chunks_of(&bytes);
    assert!(chunks.len() > 30, "{}", chunks.len());
    let mid = chunks.len() / 2;
    let (start, in_mid) = chunks[mid];
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let index = &summary.chunk_indexes[mid];

    // One byte in the middle of the chunk's compressed data.
    let mut damaged = bytes.clone();
    let at = (index.compressed_data_offset().unwrap() + index.compressed_size / 2) as usize;
    damaged[at] ^= 0x5a;
    let (got, out) = recover_bytes(dir.path(), "byte", &damaged);
    let report = got.unwrap();
    assert_eq!(report.messages, total - in_mid);
    assert_eq!(crate_reads(&std::fs::read(&out).unwrap()), total - in_mid);
    assert_eq!(report.skipped.len(), 1, "{:?}", report.skipped);
    let s = &report.skipped[0];
    assert_eq!((s.offset, s.chunks, s.messages), (start, 1, in_mid));
    assert_eq!(report.lost_messages(), in_mid);
    // The messages before and after the damaged chunk are the original ones, in order.
    let original = reader::read(dir.path().join("full.mcap")).unwrap().samples;
    let got = reader::read(&out).unwrap().samples;
    let first = chunks[..mid].iter().map(|c| c.1 as usize).sum::<usize>();
    assert!(got[..first] == original[..first]);
    assert!(got[first..] == original[first + in_mid as usize..]);

    // The chunk's length field itself damaged: the walk finds the next chunk by scanning.
    let mut damaged = bytes.clone();
    damaged[start as usize + 1..start as usize + 9].copy_from_slice(&[0xee; 8]);
    let (got, out) = recover_bytes(dir.path(), "frame", &damaged);
    let report = got.unwrap();
    assert_eq!(report.messages, total - in_mid);
    assert_eq!(crate_reads(&std::fs::read(&out).unwrap()), total - in_mid);
    assert_eq!(report.skipped.len(), 1, "{:?}", report.skipped);
    assert_eq!(report.skipped[0].offset, start);
    assert_eq!(
        report.skipped[0].offset + report.skipped[0].bytes,
        chunks[mid + 1].0
    );
    // The summary is intact, so the loss is known exactly.
    assert_eq!(report.lost_messages(), in_mid);

    // And in a file that was also cut (no summary): the same, counted from the message indexes.
    let mut damaged = bytes[..chunks[mid + 3].0 as usize + 100].to_vec();
    damaged[at] ^= 0x5a;
    let (got, _) = recover_bytes(dir.path(), "cut", &damaged);
    let report = got.unwrap();
    let kept: u64 = chunks[..mid + 3].iter().map(|c| c.1).sum::<u64>() - in_mid;
    assert_eq!(report.messages, kept);
    assert_eq!(report.skipped[0].messages, in_mid);
    assert!(
        matches!(report.input_end, End::Truncated(_)),
        "{:?}",
        report.input_end
    );
}

/// Cut points: every byte of the first 64 and of the last `tail` bytes, every 1 KiB in between.
fn sampled_cuts(len: usize, tail: usize) -> Vec<usize> {
    let mut cuts: Vec<usize> = (0..64.min(len)).collect();
    cuts.extend((64..len).step_by(1024));
    cuts.extend(len.saturating_sub(tail).max(64)..=len);
    cuts.sort_unstable();
    cuts.dedup();
    cuts
}

/// Recover every sampled cut of `bytes`: never a panic; a typed refusal or a finished file the
/// `mcap` crate reads fully; never fewer messages for a longer cut. The recovered files, for
/// the Python reader.
fn check_cuts(dir: &Path, name: &str, bytes: &[u8], tail: usize) -> Vec<(PathBuf, u64)> {
    let mut last = 0;
    let mut outs = Vec::new();
    for cut in sampled_cuts(bytes.len(), tail) {
        let (got, out) = recover_bytes(dir, &format!("{name}-{cut}"), &bytes[..cut]);
        match got {
            Ok(report) => {
                let n = crate_reads(&std::fs::read(&out).unwrap());
                assert_eq!(n, report.messages, "cut {cut}");
                assert!(
                    n >= last,
                    "cut {cut}: {n} messages < {last} of a shorter cut"
                );
                last = n;
                outs.push((out, n));
            }
            // Refused only while the cut holds nothing but the header (the next record cut).
            Err(Error::EmptyFile { .. } | Error::TooShort { .. } | Error::HeaderOnly { .. }) => {
                assert!(
                    outs.is_empty(),
                    "cut {cut} refused after a longer one was not"
                );
                assert!(!out.exists());
            }
            Err(e) => panic!("cut {cut}: {e}"),
        }
    }
    assert_eq!(last, crate_reads(bytes));
    outs
}

#[test]
fn recovery_of_sampled_cuts_never_panics_and_never_loses_more_for_a_longer_cut() {
    let dir = scratch();
    let mut outs = check_cuts(dir.path(), "example", &example(), 1024);
    // Many chunks; its summary's end was cut byte by byte in the example already.
    let fresh = recorded(&dir.path().join("fresh.mcap"), 1000);
    outs.extend(check_cuts(dir.path(), "fresh", &fresh, 256));

    // The independent Python reader reads every recovered file, with the same counts.
    if !common::python_has("mcap.reader") {
        return;
    }
    let list = dir.path().join("list.txt");
    let lines: Vec<String> = outs
        .iter()
        .map(|(p, n)| format!("{} {n}", p.display()))
        .collect();
    std::fs::write(&list, lines.join("\n")).unwrap();
    let bad = common::run_python(
        "import sys\nfrom mcap.reader import make_reader\n\
         for line in open(sys.argv[1]).read().splitlines():\n\
         \x20   path, n = line.rsplit(' ', 1)\n\
         \x20   with open(path, 'rb') as f:\n\
         \x20       r = make_reader(f)\n\
         \x20       got = sum(1 for _ in r.iter_messages())\n\
         \x20       s = r.get_summary()\n\
         \x20   if got != int(n) or s is None or s.statistics.message_count != got:\n\
         \x20       print(path, got, n)",
        &list,
    );
    assert_eq!(bad.trim(), "", "files the Python reader reads differently");
}

#[test]
fn a_path_named_in_a_recordings_metadata_is_never_opened() {
    let dir = tempfile::tempdir().unwrap();
    // A FIFO: opening it would block until a writer comes, so a salvage that followed the
    // path would hang here instead of finishing.
    let fifo = dir.path().join("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo with a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let missing = dir.path().join("never-created");
    let path = dir.path().join("named.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
        let named = [
            ("config".to_string(), fifo.display().to_string()),
            ("calibration".to_string(), missing.display().to_string()),
            ("up".to_string(), "../../../../etc/shadow".to_string()),
        ];
        w.write_metadata(&mcap::records::Metadata {
            name: "rig".into(),
            metadata: named.into_iter().collect(),
        })
        .unwrap();
        let ch = w
            .add_channel(0, fifo.to_str().unwrap(), "json", &Default::default())
            .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: 1,
                publish_time: 1,
            },
            b"{}",
        )
        .unwrap();
        w.attach(&mcap::Attachment {
            log_time: 1,
            create_time: 1,
            name: missing.display().to_string(),
            media_type: "text/plain".into(),
            data: std::borrow::Cow::Borrowed(b"x"),
        })
        .unwrap();
        w.finish().unwrap();
    }
    // Cut off the summary, so the salvage walks the data.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 8]).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let input = path.clone();
    std::thread::spawn(move || tx.send(recover::recover(&input, None).map(|r| r.messages)));
    let got = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("recover hung: it opened a path named in the recording");
    assert_eq!(got.unwrap(), 1);
    assert!(!missing.exists());
}

/// Found by the `mcap_file` fuzz target: a file whose records are whole but one message's bytes
/// are not what its topic holds (an empty `/daq/timing` message). `rig recover` copied it, and
/// the file it wrote was one rig's own reader refuses ("EOF while parsing a value"). Now a
/// message is copied only if it decodes as its topic's; the rest are dropped and counted.
#[test]
fn messages_whose_contents_do_not_decode_are_dropped_and_counted_so_the_output_reads() {
    let dir = scratch();
    let original = example();
    let (mut timing_seen, mut sample_seen) = (false, false);
    let (mut total, mut damaged) = (0u64, Vec::new());
    let mut bytes = Vec::new();
    {
        let mut w = mcap::Writer::new(std::io::Cursor::new(&mut bytes)).unwrap();
        for m in mcap::MessageStream::new(&original).unwrap() {
            let mut m = m.unwrap();
            total += 1;
            if !timing_seen && m.channel.topic == "/daq/timing" {
                timing_seen = true;
                damaged.push(m.sequence);
                m.data = std::borrow::Cow::Owned(Vec::new());
            } else if !sample_seen && m.channel.topic == "/wheel/1/current" && total > 20 {
                sample_seen = true;
                damaged.push(m.sequence);
                m.data = std::borrow::Cow::Owned(m.data[..10].to_vec());
            }
            w.write(&m).unwrap();
        }
        w.finish().unwrap();
    }
    assert!(timing_seen && sample_seen);
    // rig's reader refuses the damaged input, at the first damaged message.
    let input = dir.path().join("bad-contents.mcap");
    std::fs::write(&input, &bytes).unwrap();
    let err = reader::read(&input).unwrap_err().to_string();
    assert!(
        err.contains("/daq/timing") || err.contains("/wheel/1/current"),
        "{err}"
    );
    let (report, out) = recover_bytes(dir.path(), "bad-contents", &bytes);
    let report = report.unwrap();
    assert_eq!(report.undecodable, 2, "{report:?}");
    assert_eq!(report.messages, total - 2);
    assert_eq!(report.lost_messages(), 2);
    let first = report.first_undecodable.as_deref().unwrap();
    assert!(
        first.starts_with("/daq/timing message") || first.starts_with("/wheel/1/current message"),
        "{first}"
    );
    // The output reads back through rig's reader, every other message in it.
    let rec = reader::read(&out).unwrap();
    assert_eq!(rec.end, End::Finished);
    let wheel1 = rec
        .samples_of(Topic::parse("/wheel/1/current").unwrap())
        .count() as u64;
    let wheel1_before = mcap::MessageStream::new(&original)
        .unwrap()
        .filter(|m| m.as_ref().unwrap().channel.topic == "/wheel/1/current")
        .count() as u64;
    assert_eq!(wheel1, wheel1_before - 1);
    assert_eq!(crate_reads(&std::fs::read(&out).unwrap()), total - 2);
}
