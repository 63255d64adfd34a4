//! `rig check-module` end to end: the conformance suite in one process against `rig mock module`
//! in another, over a real pseudo-terminal. The clean mock passes every check (exit 0, the wrap
//! skipped and said so); each `--break` fails exactly the checks it should, by name (exit 1);
//! `--mock` runs the same without a second process; a missing port, or one where no module
//! answers, is said plainly.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Output, Stdio};

/// Kills the mock module when the test ends, however it ends.
struct Mock(Child);

impl Drop for Mock {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `rig mock module` with `extra` flags; returns it and the PTY path it printed.
fn mock(extra: &[&str]) -> (Mock, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rig"))
        .args(["mock", "module", "--pty", "--seconds", "60"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("starts rig mock module");
    let stdout = child.stdout.take().expect("stdout piped");
    let mock = Mock(child);
    let mut path = String::new();
    BufReader::new(stdout).read_line(&mut path).unwrap();
    let path = path.trim().to_owned();
    assert!(path.starts_with("/dev/"), "printed {path:?}");
    (mock, path)
}

fn check(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rig"))
        .arg("check-module")
        .args(args)
        .output()
        .expect("runs rig check-module")
}

/// The names of the failed and skipped checks in a `--json` report, and how many rows it has.
fn verdicts(out: &Output) -> (Vec<String>, Vec<String>, usize) {
    let text = String::from_utf8_lossy(&out.stdout);
    let json: serde_json::Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"));
    let rows = json["results"].as_array().expect("results").clone();
    let named = |v: &str| -> Vec<String> {
        rows.iter()
            .filter(|r| r["verdict"] == v)
            .map(|r| r["name"].as_str().unwrap_or("").to_owned())
            .collect()
    };
    (named("fail"), named("skip"), rows.len())
}

#[test]
fn the_mock_module_in_its_own_process_passes_every_check() {
    let (_mock, path) = mock(&[]);
    let out = check(&[&path]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{table}");
    let rows: Vec<&str> = table.lines().collect();
    // A header, 29 checks, the summary.
    assert_eq!(rows.len(), 31, "{table}");
    assert!(
        rows[0].contains("check") && rows[0].contains("section"),
        "{table}"
    );
    for name in [
        "identify",
        "crc-bad",
        "over-long-run",
        "watchdog",
        "stop-all-broadcast",
    ] {
        assert!(
            rows.iter()
                .any(|r| r.starts_with("PASS  ") && r.split_whitespace().nth(1) == Some(name)),
            "{name} passed: {table}"
        );
    }
    let wrap = rows
        .iter()
        .find(|r| r.contains("seq-wrap"))
        .expect("a seq-wrap row");
    assert!(
        wrap.starts_with("SKIP") && wrap.contains("not checked: needs 32"),
        "{wrap}"
    );
    assert_eq!(
        rows[30], "module 0x01: 28 passed, 0 failed, 1 skipped",
        "{table}"
    );
}

#[test]
fn a_near_wrap_is_checked_and_json_says_so() {
    let (_mock, path) = mock(&["--first-seq", "65400", "--id", "7"]);
    let out = check(&[&path, "--id", "7", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let (failed, skipped, rows) = verdicts(&out);
    assert_eq!((failed.len(), skipped.len(), rows), (0, 0, 29));
}

/// One `--break`, and the checks it must fail, exactly, in the suite's order.
fn broken(b: &str, want: &[&str]) {
    let (_mock, path) = mock(&["--break", b]);
    let out = check(&[&path, "--json"]);
    let (failed, _, _) = verdicts(&out);
    assert_eq!(failed, want, "--break {b}");
    assert_eq!(out.status.code(), Some(1), "--break {b}");
}

#[test]
fn break_watchdog() {
    broken("watchdog", &["unknown-mode-running", "watchdog"]);
}

#[test]
fn break_bad_frame() {
    broken(
        "bad-frame",
        &[
            "crc-bad",
            "bad-frame-kinds",
            "resync-after-garbage",
            "over-long-run",
        ],
    );
}

#[test]
fn break_crc() {
    broken("crc", &["crc-bad"]);
}

#[test]
fn break_unknown_mode() {
    broken(
        "unknown-mode",
        &["unknown-mode-idle", "unknown-mode-running"],
    );
}

#[test]
fn break_stop_broadcast() {
    broken("stop-broadcast", &["stop-all-broadcast"]);
}

#[test]
fn break_seq() {
    broken("seq", &["seq-contiguous"]);
}

#[test]
fn break_other_id() {
    broken("other-id", &["other-id-ignored"]);
}

#[test]
fn break_heartbeat() {
    broken(
        "heartbeat",
        &[
            "heartbeat-running",
            "heartbeat-feeds",
            "heartbeat-reserved-state",
        ],
    );
}

#[test]
fn the_built_in_mock_shows_a_failure_in_the_table() {
    let out = check(&["--mock", "--break", "crc"]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{table}");
    let at = table
        .lines()
        .position(|l| l.starts_with("FAIL  crc-bad"))
        .unwrap_or_else(|| panic!("no FAIL crc-bad row: {table}"));
    let rows: Vec<&str> = table.lines().collect();
    assert_eq!(
        rows[at + 1].trim(),
        "expected: an IDENTIFY with a bad CRC discarded, not answered"
    );
    assert!(
        rows[at + 2].trim().starts_with("got:      IDENTITY v1.0"),
        "{table}"
    );
    assert!(
        table.ends_with("module 0x01: 27 passed, 1 failed, 1 skipped\n"),
        "{table}"
    );
}

#[test]
fn a_port_that_is_not_there_is_said_plainly() {
    let out = check(&["/dev/rig-no-such-port"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        err.contains("/dev/rig-no-such-port: no such serial port"),
        "{err}"
    );
    assert!(out.stdout.is_empty());
}

#[test]
fn a_port_where_no_module_answers_is_said_plainly_within_seconds() {
    // A pseudo-terminal with a Dynamixel chain behind it: bytes go in, no IDENTITY comes out.
    let mut child = Command::new(env!("CARGO_BIN_EXE_rig"))
        .args(["mock", "dynamixel", "--pty", "--seconds", "30"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("starts rig mock dynamixel");
    let stdout = child.stdout.take().expect("stdout piped");
    let _chain = Mock(child);
    let mut path = String::new();
    BufReader::new(stdout).read_line(&mut path).unwrap();
    let out = check(&[path.trim()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no IDENTITY from module 1 on") && err.contains("within 3 s"),
        "{err}"
    );
}
