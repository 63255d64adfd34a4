//! `rig demo`, `rig check-config`, `rig record` refusing what it cannot open, and the mocks
//! ending on a signal.

use crate::util::{repo, rig, run};

#[test]
fn demo_runs_the_hil_square_of_all_five_configurations_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(rig().arg("demo").arg("--out").arg(dir.path()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for name in ["diff2", "diff4", "omni3", "omni4", "mecanum4"] {
        let file = dir.path().join(format!("hil-{name}-square.mcap"));
        assert!(file.exists(), "{name}: no {}", file.display());
        assert!(
            stdout.contains(&format!("{name}: lag ")),
            "{name} missing from:\n{stdout}"
        );
    }
    for needle in [
        "stopped: path finished",
        "mean error",
        "energy per configuration",
        "report.md",
        "Foxglove",
    ] {
        assert!(stdout.contains(needle), "{needle} missing from:\n{stdout}");
    }
    let report = std::fs::read_to_string(dir.path().join("report/report.md")).unwrap();
    assert!(
        report.contains("mecanum4") && report.contains("energy.svg"),
        "{report}"
    );
}

#[test]
fn demo_writes_to_the_users_cache_folder_by_default() {
    let home = tempfile::tempdir().unwrap();
    let out = run(rig()
        .args(["demo", "--only", "diff2"])
        .env_remove("XDG_CACHE_HOME")
        .env("HOME", home.path()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let file = home.path().join(".cache/rig/demo/hil-diff2-square.mcap");
    assert!(file.exists(), "{stdout}");
    // A second run in the same place replaces its own files.
    run(rig()
        .args(["demo", "--only", "diff2"])
        .env_remove("XDG_CACHE_HOME")
        .env("HOME", home.path()));
    let e = rig().args(["demo", "--only", "diff3"]).output().unwrap();
    assert!(String::from_utf8_lossy(&e.stderr).contains("unknown configuration `diff3`"));
}

#[test]
fn check_config_names_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("rig.toml");
    std::fs::write(
        &bad,
        "[rig]\nperiod_ms = 0\nsupply_v = 12\n\n[[module]]\nname = \"m1\"\nkind = \"usb\"\nid = 1\n",
    )
    .unwrap();
    let out = rig().arg("check-config").arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let b = bad.display();
    assert!(
        stderr.contains(&format!(
            "{b}:2:13: period_ms must be within 0.1…1000 ms, got 0"
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!(
            "{b}:7:8: unknown module kind `usb`, expected serial, can, dynamixel or mock"
        )),
        "{stderr}"
    );
    assert!(stderr.contains("2 problems in"), "{stderr}");
    // A good one says what it understood.
    let out = run(rig().arg("check-config").arg(repo("configs/hardware.toml")));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("ads1115 adc0 scan fits the tick"),
        "{stdout}"
    );
    // `record` refuses the bad file the same way, before opening anything.
    let out = rig()
        .args(["record", "--config"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains(":2:13: period_ms"));
}

#[test]
fn a_module_that_is_not_there_fails_cleanly_before_recording() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("rig.toml");
    std::fs::write(
        &cfg,
        "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[module]]\nname = \"left\"\nkind = \"serial\"\n\
         id = 1\nport = \"/dev/ttyRIGNONE0\"\n[[wheel]]\nn = 1\nmodule = \"left\"\n\
         current = { source = \"module\" }\n",
    )
    .unwrap();
    let out = rig()
        .args(["record", "--duration", "1s", "--no-stream", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("rig: error: module left: cannot open:"),
        "{stderr}"
    );
    assert!(stderr.contains("/dev/ttyRIGNONE0"), "{stderr}");
    // Nothing was recorded.
    assert!(
        !dir.path().join("out").exists()
            || std::fs::read_dir(dir.path().join("out"))
                .unwrap()
                .next()
                .is_none()
    );
}

#[test]
fn check_config_shows_a_calibration_file_by_its_absolute_path() {
    let dir = tempfile::tempdir().unwrap();
    let conf = dir.path().join("conf");
    std::fs::create_dir(&conf).unwrap();
    std::fs::write(
        conf.join("w1.toml"),
        "format = 1\nsensor = \"bench sensor\"\ncoefficients = [0.01, 1.02]\n",
    )
    .unwrap();
    let text = std::fs::read_to_string(repo("configs/mock-diff2.toml"))
        .unwrap()
        .replacen(
            "current = { source = \"module\", channel = 0 }",
            "current = { source = \"module\", channel = 0, calibration = \"w1.toml\" }",
            1,
        );
    std::fs::write(conf.join("rig.toml"), text).unwrap();
    // Named relative to the working folder, as a user types it.
    let out = run(rig()
        .current_dir(dir.path())
        .args(["check-config", "conf/rig.toml"]));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let abs = conf.join("w1.toml");
    assert!(
        stdout.contains(&format!(
            "calibrated I = 0.01 + 1.02·x (from {}: bench sensor)",
            abs.display()
        )),
        "{stdout}"
    );
}

/// Starts `rig mock <what> --pty`, waits for the path it prints, sends `signal` and returns what
/// it wrote to stderr, with its exit status.
fn mock_stopped_by(what: &str, signal: libc::c_int) -> (std::process::ExitStatus, String) {
    use std::io::Read;
    let (mut child, path) = crate::util::spawn_announced(
        rig()
            .args(["mock", what, "--pty"])
            .stderr(std::process::Stdio::piped()),
    );
    assert!(path.starts_with("/dev/"), "{what} printed {path:?}");
    let pid = libc::pid_t::try_from(child.id()).unwrap();
    // SAFETY: kill(2) on our own child's pid with a valid signal number.
    assert_eq!(unsafe { libc::kill(pid, signal) }, 0);
    let status = crate::util::wait_with_timeout(&mut child, std::time::Duration::from_secs(10));
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    (status, err)
}

#[test]
fn the_mock_module_and_chain_end_on_sigterm_or_sigint_with_their_counts() {
    // Ctrl-C or SIGTERM from a script ends a mock as cleanly as its `--seconds`: exit 0 and
    // the counts, which tests (hil_lockstep) and a person at the bench read.
    for signal in [libc::SIGTERM, libc::SIGINT] {
        let (status, err) = mock_stopped_by("module", signal);
        assert_eq!(status.code(), Some(0), "{err}");
        assert!(
            err.contains("rig: mock module done: 0 frames sent, 0 received, 0 writes failed, 0 STOP_ALL received"),
            "{err}"
        );
        let (status, err) = mock_stopped_by("dynamixel", signal);
        assert_eq!(status.code(), Some(0), "{err}");
        assert!(
            err.contains("rig: mock Dynamixel chain done: 0 instruction packets, 0 CRC errors"),
            "{err}"
        );
    }
}
