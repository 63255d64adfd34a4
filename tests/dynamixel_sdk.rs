//! `rig mock dynamixel --pty` checked from outside with ROBOTIS's own host library: starts the
//! binary, reads the PTY path it prints, and runs `tests/dynamixel_sdk_conformance.py` (the
//! `dynamixel-sdk` package from PyPI, PacketHandler(2.0)) against it. Every row of the
//! conformance list is one assertion in the script.
//!
//! Skipped with a printed `skipped: …` when the Python cannot import `dynamixel_sdk`, unless
//! `RIG_DYNAMIXEL_SDK_REQUIRED` is set (CI installs it through `scripts/setup-debian.sh`).

#[allow(dead_code)] // only `python()` is used here
#[path = "../daq/tests/common/mod.rs"]
mod python_probe;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// Kills the mock when the test ends, however it ends.
struct Mock(Child);

impl Drop for Mock {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn sdk_available() -> bool {
    let python = python_probe::python();
    let probe = Command::new(&python)
        .args(["-c", "import dynamixel_sdk"])
        .output();
    if matches!(probe, Ok(ref o) if o.status.success()) {
        return true;
    }
    assert!(
        std::env::var_os("RIG_DYNAMIXEL_SDK_REQUIRED").is_none(),
        "RIG_DYNAMIXEL_SDK_REQUIRED is set but {} cannot import dynamixel_sdk",
        python.display()
    );
    println!("skipped: {} cannot import dynamixel_sdk", python.display());
    false
}

#[test]
fn the_official_sdk_finds_the_mock_chain_as_the_e_manual_says() {
    if !sdk_available() {
        return;
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_rig"))
        .args([
            "mock",
            "dynamixel",
            "--pty",
            "--ids",
            "1,2,3,4",
            "--model",
            "mx64",
            "--baud",
            "57600",
            "--overload",
            "4",
            "--seconds",
            "120",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("starts rig mock dynamixel");
    let stdout = child.stdout.take().expect("stdout piped");
    let mock = Mock(child);
    let mut path = String::new();
    BufReader::new(stdout)
        .read_line(&mut path)
        .expect("reads the PTY path");
    let path = path.trim();
    assert!(path.starts_with("/dev/"), "printed {path:?}");

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/dynamixel_sdk_conformance.py");
    let out = Command::new(python_probe::python())
        .arg(&script)
        .arg(path)
        // The SDK waits 2 × its USB latency timer (16 ms) + wire time for an answer. The mock
        // servo is a process of its own, and on a loaded test machine its answer can be
        // scheduled later than that: 100 ms keeps the checks about the protocol, not the load.
        .env("RIG_SDK_LATENCY_MS", "100")
        .output()
        .expect("runs the conformance script");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "conformance failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Every check printed `ok`; the count guards against a script that stopped early.
    let passed = stdout.lines().filter(|l| l.starts_with("ok ")).count();
    assert!(passed >= 110, "only {passed} checks ran");
    assert!(!stdout.contains("FAIL"));
    drop(mock);
}
