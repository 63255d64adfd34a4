//! The output folder: names of new recordings, and salvaging the unfinished ones a killed
//! recording left behind.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use super::DaemonError;

/// The 8 bytes that open and close every MCAP file.
const MCAP_MAGIC: &[u8] = mcap::MAGIC;

/// An unfinished file found in the output folder, and what became of it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Recovered {
    /// The unfinished file, renamed to `<name>.mcap.unfinished` (kept, never deleted), or to
    /// `<name>.mcap.damaged` when nothing could be salvaged from it.
    pub unfinished: PathBuf,
    /// The complete file written from it; `None` when it could not be salvaged.
    pub recovered: Option<PathBuf>,
    /// Messages saved.
    pub messages: u64,
    /// Damaged stretches skipped inside it (each reported with its offset by the warning).
    pub skipped: usize,
    /// Why nothing could be salvaged (the file was moved aside as `.damaged`).
    pub damaged: Option<String>,
}

/// A new file in `dir` named for the UTC time now: `rig-YYYYMMDD-HHMMSS.mcap` (with `_2`, `_3`,
/// ... when that name is taken).
pub fn recording_path(dir: &Path) -> PathBuf {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    free_path(dir, &format!("rig-{}", utc_stamp(secs)))
}

/// `dir/stem.mcap`, or the first free `dir/stem_K.mcap` from K = 2: distinct from rotation's
/// `-001`, `-002` suffixes.
fn free_path(dir: &Path, stem: &str) -> PathBuf {
    let mut path = dir.join(format!("{stem}.mcap"));
    let mut k = 2;
    while path.exists() {
        path = dir.join(format!("{stem}_{k}.mcap"));
        k += 1;
    }
    path
}

/// `YYYYMMDD-HHMMSS` of a Unix time (UTC, proleptic Gregorian).
fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let rem = unix_s % 86_400;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// `<stem>.<a>.<b>` beside `path`, or `<stem>.<a>-N.<b>` for the first N not taken, so that a
/// salvage left half-done by an earlier crash (or a `rig recover` run by hand) never blocks the
/// next start.
fn free_name(path: &Path, stem: &str, a: &str, b: &str) -> PathBuf {
    let first = path.with_file_name(format!("{stem}.{a}.{b}"));
    if !first.exists() {
        return first;
    }
    (1u32..)
        .map(|n| path.with_file_name(format!("{stem}.{a}-{n}.{b}")))
        .find(|p| !p.exists())
        .unwrap_or(first)
}

/// True when another open file description holds an exclusive `flock` on `f` (a recorder that
/// is still writing it). The probe's own lock, if it got one, is released when `f` closes.
fn is_locked(f: &std::fs::File) -> bool {
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a valid, owned file descriptor.
    let rc = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_SH | libc::LOCK_NB) };
    rc != 0 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::WouldBlock
}

/// True when `path` starts like an MCAP file but is not finished (see
/// [`crate::recover::is_finished`]: the magic after a footer whose summary parses): a recording
/// that was killed, or cut short, before it could write its footer.
pub(super) fn is_unfinished(path: &Path) -> std::io::Result<bool> {
    let mut f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    let mut head = [0u8; 8];
    if len < 8 || f.read_exact(&mut head).is_err() || head != MCAP_MAGIC {
        // Not an MCAP file at all: not ours to touch.
        return Ok(false);
    }
    if is_locked(&f) {
        // Another recorder holds it: it is being written right now, not unfinished.
        return Ok(false);
    }
    Ok(crate::recover::footer_problem(&f, len)?.is_some())
}

/// True when `err` is about writing `output` (a full disk, a folder we cannot write), not about
/// the file being salvaged: that stops the start, as the recording could not write either.
fn is_about_output(err: &crate::error::Error, output: &Path) -> bool {
    use crate::error::Error;
    match err {
        Error::Io { path, .. } | Error::Mcap { path, .. } | Error::DiskFull { path, .. } => {
            path == output
        }
        _ => false,
    }
}

/// Salvage every unfinished `*.mcap` in `dir`: write `<name>.recovered.mcap` with every complete
/// chunk, then rename the original to `<name>.mcap.unfinished` so it is kept but not found again.
/// A file that cannot be salvaged (empty past its header, unreadable, ...) is moved aside as
/// `<name>.mcap.damaged` with a warning, and the others are still salvaged: one bad file never
/// keeps a recording from starting. Only a folder that cannot be read or renamed in, or a
/// salvage that cannot write its output, is an error.
pub fn recover_unfinished(dir: &Path) -> Result<Vec<Recovered>, DaemonError> {
    let derr = |error| DaemonError::OutputDir {
        path: dir.to_path_buf(),
        error,
    };
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(derr)? {
        let path = entry.map_err(derr)?.path();
        if path.extension().is_none_or(|e| e != "mcap") {
            continue;
        }
        match is_unfinished(&path) {
            Ok(true) => found.push(path),
            Ok(false) => {}
            Err(error) => tracing::warn!(
                "cannot tell whether {} is finished ({error}); left as it is",
                path.display()
            ),
        }
    }
    found.sort();
    let mut out = Vec::new();
    for path in found {
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let recovered = free_name(&path, &stem, "recovered", "mcap");
        let rename = |to: &Path| {
            std::fs::rename(&path, to).map_err(|error| DaemonError::OutputDir {
                path: path.clone(),
                error,
            })
        };
        match crate::recover::recover(&path, Some(&recovered)) {
            Ok(report) => {
                let unfinished = free_name(&path, &stem, "mcap", "unfinished");
                rename(&unfinished)?;
                tracing::warn!(
                    "recovered unfinished {} into {} ({} messages); the original is kept as {}",
                    path.display(),
                    recovered.display(),
                    report.messages,
                    unfinished.display()
                );
                for s in &report.skipped {
                    tracing::warn!(
                        "{}: skipped {} damaged bytes at byte {} ({} chunks, {} messages lost): {}",
                        path.display(),
                        s.bytes,
                        s.offset,
                        s.chunks,
                        s.messages,
                        s.reason
                    );
                }
                out.push(Recovered {
                    unfinished,
                    recovered: Some(recovered),
                    messages: report.messages,
                    skipped: report.skipped.len(),
                    damaged: None,
                });
            }
            Err(e) if is_about_output(&e, &recovered) => return Err(e.into()),
            Err(e) => {
                let damaged = free_name(&path, &stem, "mcap", "damaged");
                rename(&damaged)?;
                tracing::warn!(
                    "cannot salvage {e}; moved it aside as {} and recording anyway",
                    damaged.display()
                );
                out.push(Recovered {
                    unfinished: damaged,
                    recovered: None,
                    messages: 0,
                    skipped: 0,
                    damaged: Some(e.to_string()),
                });
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_taken_name_gets_the_next_free_suffix_unlike_rotation() {
        let dir = tempfile::tempdir().unwrap();
        let first = free_path(dir.path(), "rig-20261213-120000");
        assert_eq!(first, dir.path().join("rig-20261213-120000.mcap"));
        std::fs::write(&first, b"").unwrap();
        // A rotated file of the same stem does not count as taking a suffix.
        std::fs::write(dir.path().join("rig-20261213-120000-001.mcap"), b"").unwrap();
        let second = free_path(dir.path(), "rig-20261213-120000");
        assert_eq!(second, dir.path().join("rig-20261213-120000_2.mcap"));
        std::fs::write(&second, b"").unwrap();
        let third = free_path(dir.path(), "rig-20261213-120000");
        assert_eq!(third, dir.path().join("rig-20261213-120000_3.mcap"));
    }

    #[test]
    fn utc_stamps_match_known_dates() {
        assert_eq!(utc_stamp(0), "19700101-000000");
        // 2000-02-29 12:34:56 UTC, a leap day.
        assert_eq!(utc_stamp(951_827_696), "20000229-123456");
        // 2026-12-13 11:44:33 UTC.
        assert_eq!(utc_stamp(1_797_162_273), "20261213-114433");
    }

    fn unfinished_file(path: &Path, clock: &rig_clock::Clock) -> crate::recorder::Recorder {
        use crate::recorder::{Recorder, RecorderOptions};
        use crate::sample::{Quantity, Sample, Topic, Unit};
        let mut rec = Recorder::create(path, clock, RecorderOptions::default()).unwrap();
        for tick in 0..100u64 {
            clock.advance(std::time::Duration::from_millis(5));
            let topic = Topic::new(1, Quantity::Current);
            rec.write(&Sample {
                topic,
                tick,
                host_time: clock.now(),
                device_time_us: None,
                sequence: None,
                raw: 20_000,
                value: 0.5,
                unit: Unit::Ampere,
            })
            .unwrap();
        }
        rec.flush().unwrap();
        rec
    }

    #[test]
    fn a_file_another_recorder_is_writing_is_left_alone() {
        let dir = tempfile::tempdir().unwrap();
        let clock = rig_clock::Clock::virtual_clock();
        let live = dir.path().join("live.mcap");
        let rec = unfinished_file(&live, &clock);
        // Open, flushed, no footer yet: it looks unfinished, but its recorder holds the lock.
        assert!(recover_unfinished(dir.path()).unwrap().is_empty());
        assert!(live.exists());
        rec.finish().unwrap();
        assert!(recover_unfinished(dir.path()).unwrap().is_empty());
    }

    #[test]
    fn salvage_never_collides_with_an_earlier_recovered_file() {
        let dir = tempfile::tempdir().unwrap();
        let clock = rig_clock::Clock::virtual_clock();
        let path = dir.path().join("run.mcap");
        let rec = unfinished_file(&path, &clock);
        // Copy the unfinished bytes while the recorder still holds the original open.
        let crashed = dir.path().join("crashed.mcap");
        std::fs::copy(&path, &crashed).unwrap();
        rec.finish().unwrap();
        std::fs::remove_file(&path).unwrap();
        // As if `rig recover` had been run by hand, or an earlier salvage died before renaming.
        std::fs::write(dir.path().join("crashed.recovered.mcap"), b"taken").unwrap();
        let done = recover_unfinished(dir.path()).unwrap();
        assert_eq!(done.len(), 1);
        assert_eq!(
            done[0].recovered,
            Some(dir.path().join("crashed.recovered-1.mcap"))
        );
        assert_eq!(
            done[0].unfinished,
            dir.path().join("crashed.mcap.unfinished")
        );
        let back = crate::reader::read(done[0].recovered.as_ref().unwrap()).unwrap();
        assert_eq!(back.samples.len(), 100);
    }

    #[test]
    fn one_damaged_file_does_not_stop_the_salvage_of_the_others() {
        let dir = tempfile::tempdir().unwrap();
        let clock = rig_clock::Clock::virtual_clock();
        let path = dir.path().join("run.mcap");
        let rec = unfinished_file(&path, &clock);
        let bytes = std::fs::read(&path).unwrap();
        rec.finish().unwrap();
        std::fs::remove_file(&path).unwrap();
        // Sorted first: the header-only file is met before the good one.
        std::fs::write(dir.path().join("a-header-only.mcap"), &bytes[..30]).unwrap();
        std::fs::write(dir.path().join("b-killed.mcap"), &bytes).unwrap();
        // Not MCAP: not ours, left alone.
        std::fs::write(dir.path().join("c-notes.mcap"), b"hello").unwrap();
        let done = recover_unfinished(dir.path()).unwrap();
        assert_eq!(done.len(), 2, "{done:?}");
        let damaged = dir.path().join("a-header-only.mcap.damaged");
        assert_eq!(done[0].unfinished, damaged);
        assert_eq!(done[0].recovered, None);
        assert!(done[0]
            .damaged
            .as_deref()
            .unwrap()
            .contains("MCAP header only"));
        assert!(damaged.exists() && !dir.path().join("a-header-only.mcap").exists());
        assert_eq!(done[1].messages, 100);
        assert_eq!(
            done[1].recovered,
            Some(dir.path().join("b-killed.recovered.mcap"))
        );
        assert!(dir.path().join("c-notes.mcap").exists());
        // Nothing is found again on the next start.
        assert!(recover_unfinished(dir.path()).unwrap().is_empty());
    }

    #[test]
    fn a_file_that_ends_with_the_magic_but_not_a_footer_is_unfinished() {
        let dir = tempfile::tempdir().unwrap();
        let clock = rig_clock::Clock::virtual_clock();
        let path = dir.path().join("run.mcap");
        unfinished_file(&path, &clock).finish().unwrap();
        assert!(!is_unfinished(&path).unwrap());
        let mut bytes = std::fs::read(&path).unwrap();
        // Cut off the summary but end with the magic again.
        bytes.truncate(bytes.len() - 200);
        bytes.extend_from_slice(MCAP_MAGIC);
        std::fs::write(&path, &bytes).unwrap();
        assert!(is_unfinished(&path).unwrap());
    }
}
