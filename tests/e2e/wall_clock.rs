//! The host's wall clock stepped during `rig record`, as an NTP step or an operator's `date -s`
//! would: run under libfaketime (the Debian `faketime` package), which fakes `CLOCK_REALTIME`
//! only (`FAKETIME_DONT_FAKE_MONOTONIC=1`) and re-reads its offset from a file on every call, so
//! the test steps the clock by writing that file mid-run. Ticks, sample times and the tick
//! loop's timing come from the monotonic clock and do not move; the wall clock is metadata (the
//! recording's start, its file names).

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rig_daq::reader::{self, End};
use rig_daq::sample::{Quantity, Topic};

use super::util::{parse_summary, repo, rig, wait_until};

fn libfaketime() -> Option<PathBuf> {
    [
        "/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1",
        "/usr/lib/aarch64-linux-gnu/faketime/libfaketime.so.1",
        "/usr/lib/faketime/libfaketime.so.1",
        "/usr/local/lib/faketime/libfaketime.so.1",
    ]
    .iter()
    .map(PathBuf::from)
    .find(|p| p.exists())
}

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    files.retain(|p| p.extension().is_some_and(|e| e == "mcap"));
    // NAME.mcap, then NAME-001.mcap, NAME-002.mcap, …
    files.sort_by_key(|p| (p.as_os_str().len(), p.clone()));
    files
}

#[test]
fn a_wall_clock_stepped_back_an_hour_mid_run_changes_no_tick_and_no_sample_time() {
    let Some(lib) = libfaketime() else {
        println!("skipped: no libfaketime (apt-get install faketime)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let offset = dir.path().join("faketime");
    std::fs::write(&offset, "+0\n").unwrap();
    let out = dir.path().join("out");
    let wall_before = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
    let child = rig()
        .arg("record")
        .arg("--config")
        .arg(repo("configs/mock-diff2.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--duration", "3s", "--rotate-every", "1s"])
        .args(["--no-stream", "--no-realtime"])
        .env("LD_PRELOAD", &lib)
        .env("FAKETIME_TIMESTAMP_FILE", &offset)
        .env("FAKETIME_NO_CACHE", "1")
        .env("FAKETIME_DONT_FAKE_MONOTONIC", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Under way once its first file exists; then, half a second on, an hour back.
    assert!(wait_until(Duration::from_secs(10), || !mcap_files(&out).is_empty()));
    std::thread::sleep(Duration::from_millis(500));
    std::fs::write(&offset, "-3600\n").unwrap();
    let run = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    parse_summary(&stdout);
    // The step is real for a process under the same settings: `date` reads an hour back.
    let date = std::process::Command::new("date")
        .arg("+%s")
        .env("LD_PRELOAD", &lib)
        .env("FAKETIME_TIMESTAMP_FILE", &offset)
        .env("FAKETIME_NO_CACHE", "1")
        .env("FAKETIME_DONT_FAKE_MONOTONIC", "1")
        .output()
        .unwrap();
    let faked_s: u64 = String::from_utf8_lossy(&date.stdout)
        .trim()
        .parse()
        .unwrap();
    let now_s = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs();
    assert!(
        (now_s - 3600).abs_diff(faked_s) < 30,
        "faked {faked_s}, now {now_s}"
    );
    // Three seconds of ticks, measured on the monotonic clock.
    assert!(stdout.contains(" in 600 ticks (3.000 s"), "{stdout}");

    let files = mcap_files(&out);
    assert_eq!(files.len(), 3, "{files:?}");
    // The files are named after the start, before the step, and numbered in order.
    let first = files[0].file_stem().unwrap().to_string_lossy().into_owned();
    assert_eq!(
        files
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect::<Vec<_>>(),
        [
            format!("{first}.mcap"),
            format!("{first}-001.mcap"),
            format!("{first}-002.mcap")
        ]
    );
    let mut ticks = Vec::new();
    for (i, f) in files.iter().enumerate() {
        let rec = reader::read(f).unwrap();
        assert_eq!(rec.end, End::Finished);
        let meta = &rec.metadata["rig"];
        assert_eq!(meta["clock"], "monotonic");
        assert_eq!(meta["file_index"], i.to_string());
        // The wall clock at the start is metadata, the same in every file: the time before
        // the step, within a few seconds of this test's own (unfaked) clock.
        let epoch_ns: u128 = meta["clock_epoch_unix_ns"].parse().unwrap();
        let epoch = Duration::from_nanos(epoch_ns as u64);
        assert!(
            epoch >= wall_before && epoch < wall_before + Duration::from_secs(30),
            "{epoch:?} against {wall_before:?}"
        );
        // Each command's host time is its tick's deadline on the monotonic clock, within
        // the tick's lateness: no hour appears anywhere.
        for s in rec.samples_of(Topic::new(1, Quantity::Command)) {
            let due = Duration::from_millis(5) * (s.tick as u32 + 1);
            assert!(
                s.host_time.abs_diff(due) < Duration::from_millis(500),
                "{f:?}: tick {} at {:?}",
                s.tick,
                s.host_time
            );
            ticks.push(s.tick);
        }
    }
    // Every tick once, in order, across the files.
    let executed = ticks.len();
    ticks.dedup();
    assert_eq!(ticks.len(), executed);
    assert!(ticks.windows(2).all(|w| w[1] > w[0]));
    assert!(executed > 500, "{executed}");
}
