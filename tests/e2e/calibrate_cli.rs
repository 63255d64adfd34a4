//! `rig calibrate` end to end on the mock calibration bench (configs/mock-calibrate.toml): its
//! sensor chain reads 1.025 × the true current + 60 mA, so a good calibration is
//! c1 = 1/1.025 and c0 = −0.06/1.025 A. Each path gets the true current its own way: typed
//! through a real pseudo-terminal and piped on stdin (the test knows it: the bench holds the
//! wheel, so duty d draws 4.8 A × d), read by `rig mock meter` over TCP and over a PTY (from
//! the bench's probe file), and read by sigrok's `demo` driver (whose values define the
//! current the bench is set to).

use std::io::{Read, Write};
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use rig_daq::calibration::CalibrationFile;
use rig_daq::sample::{Quantity, Topic};

use super::util::{repo, rig, spawn_announced, wait_with_timeout};

const GAIN: f64 = 1.025;
const OFFSET_A: f64 = 0.06;
/// The held motor: 12 V over 2.5 Ω.
const AMPS_PER_DUTY: f64 = 4.8;
const DUTIES: [f64; 9] = [-0.6, -0.45, -0.3, -0.15, 0.1, 0.2, 0.35, 0.5, 0.6];

/// Gain within 0.2 %, offset within 3 mA: the sensor's own noise leaves 1.3–1.9 mA on each
/// point's mean of 100–200 samples, and readings are rounded to 1 mA (an offset to 0.2 % of
/// its own 60 mA, 0.12 mA, is below the ADS1115's 0.68 mA step through the ACS712). And the
/// calibrated sensor, which is what a recording uses, within 0.2 % of the swept span of the
/// true current everywhere on that span.
fn assert_fitted_back(coefficients: &[f64], what: &str) {
    let (c0, c1) = (coefficients[0], coefficients[1]);
    let span = AMPS_PER_DUTY * (DUTIES[DUTIES.len() - 1] - DUTIES[0]);
    for step in 0..=20 {
        let truth = AMPS_PER_DUTY * DUTIES[0] + span * f64::from(step) / 20.0;
        let raw = GAIN * truth + OFFSET_A;
        let calibrated = c0 + c1 * raw;
        assert!(
            (calibrated - truth).abs() < 0.002 * span,
            "{what}: {truth:.3} A reads {calibrated:.4} A calibrated, beyond 0.2 % of {span:.2} A"
        );
    }
    let gain_error = (c1 * GAIN - 1.0).abs();
    assert!(
        gain_error < 0.002,
        "{what}: c1 = {c1}, {:.3} % off",
        gain_error * 100.0
    );
    assert!(
        (c0 + OFFSET_A / GAIN).abs() < 0.003,
        "{what}: c0 = {c0}, want {}",
        -OFFSET_A / GAIN
    );
}

fn plan(dir: &Path, extra: &str) -> PathBuf {
    let p = dir.join("plan.toml");
    let points: Vec<String> = DUTIES.iter().map(|d| d.to_string()).collect();
    std::fs::write(
        &p,
        format!(
            "points = [{}]\nsettle_s = 0.1\nsamples = 100\n{extra}",
            points.join(", ")
        ),
    )
    .unwrap();
    p
}

fn calibrate(dir: &Path) -> Command {
    let mut c = rig();
    c.args(["calibrate", "--config"])
        .arg(repo("configs/mock-calibrate.toml"))
        .args(["--wheel", "1", "--virtual-time", "--out"])
        .arg(dir.join("wheel1.toml"))
        .arg("--recordings")
        .arg(dir.join("rec"));
    c
}

fn json_of(stdout: &[u8]) -> serde_json::Value {
    let text = String::from_utf8_lossy(stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn coefficients(v: &serde_json::Value) -> Vec<f64> {
    v["coefficients"]
        .as_array()
        .unwrap_or_else(|| panic!("no coefficients in {v}"))
        .iter()
        .map(|c| c.as_f64().unwrap())
        .collect()
}

#[test]
fn stdin_script_mode_fits_the_known_chain_and_writes_a_file_that_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let readings: String = DUTIES
        .iter()
        .map(|d| format!("{:.3}\n", d * AMPS_PER_DUTY))
        .collect();
    let mut child = calibrate(dir.path())
        .arg("--plan")
        .arg(plan(dir.path(), "[reference]\ninstrument = \"Fluke 115, 6 A DC\"\naccuracy = { percent = 1.0, counts = 3, resolution_a = 0.001 }\n"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(readings.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json_of(&out.stdout);
    assert_eq!(v["status"], "fitted");
    assert_fitted_back(&coefficients(&v), "stdin");
    assert_eq!(v["points"].as_array().unwrap().len(), 9);
    let held: Vec<bool> = v["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["held_out"].as_bool().unwrap())
        .collect();
    assert_eq!(held.iter().filter(|h| **h).count(), 2);
    // The chain reads 2.5 % high and 60 mA off before; after, within a fraction of a percent.
    let before = v["validation"]["held_out_before"]["min_pct"]
        .as_f64()
        .unwrap();
    let after = v["validation"]["held_out_after"]["max_pct"]
        .as_f64()
        .unwrap();
    // After: the sensor noise left on a 100-sample mean, 2–3 mA at -0.72 A.
    assert!(
        before > 4.0 && after < 1.0,
        "before {before} %, after {after} %"
    );

    let file = CalibrationFile::load(&dir.path().join("wheel1.toml")).unwrap();
    assert_fitted_back(file.calibration.coefficients(), "the file");
    assert_eq!(file.reference.as_deref(), Some("Fluke 115, 6 A DC"));
    assert_eq!(file.provenance.accuracy.unwrap().counts, 3.0);
    assert_eq!(file.provenance.points.len(), 9);
    assert_eq!(file.provenance.coefficient_errors.len(), 2);
    assert!(file
        .provenance
        .chain
        .as_deref()
        .unwrap()
        .contains("ACS712-05B"));
    let (lo, hi) = file.valid_a.unwrap();
    assert!(lo < -2.8 && hi > 2.9, "{lo} … {hi}");

    // `show` prints it whole.
    let shown = rig()
        .args(["calibrate", "show"])
        .arg(dir.path().join("wheel1.toml"))
        .output()
        .unwrap();
    let shown = String::from_utf8_lossy(&shown.stdout);
    for want in [
        "sensor:      ACS712-05B on wheel 1 (module m1)",
        "c1 = 0.97",
        "held out, after",
        "(held out)",
    ] {
        assert!(shown.contains(want), "no `{want}` in\n{shown}");
    }
}

#[test]
fn script_mode_refuses_with_exit_1_and_cannot_run_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    // Four points, one held out: three to fit a line is too few.
    let p = dir.path().join("few.toml");
    std::fs::write(
        &p,
        "points = [-0.5, -0.2, 0.2, 0.5]\nsettle_s = 0.05\nsamples = 20\n",
    )
    .unwrap();
    let mut child = calibrate(dir.path())
        .arg("--plan")
        .arg(&p)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"-2.4\n-0.96\n0.96\n2.4\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let v = json_of(&out.stdout);
    assert_eq!(v["status"], "refused");
    let why = v["refusal"].as_str().unwrap();
    assert!(
        why.starts_with("3 points to fit a linear calibration, which needs at least 4"),
        "{why}"
    );
    assert!(!dir.path().join("wheel1.toml").exists());

    // A line that is not a reading: could not run, and says which line.
    let mut child = calibrate(dir.path())
        .arg("--plan")
        .arg(plan(dir.path(), ""))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"-2.88\nabc\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let v = json_of(&out.stdout);
    assert_eq!(v["status"], "error");
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains("stdin line 2: `abc` is not a current"),
        "{v}"
    );
}

/// A pseudo-terminal pair: (master, slave).
fn openpty() -> (OwnedFd, OwnedFd) {
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty writes two new descriptors into the two ints; null name/termios/winsize
    // are allowed.
    let r = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both are fresh descriptors this process owns.
    unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) }
}

/// What a terminal shows, as it arrives.
struct Screen {
    rx: mpsc::Receiver<Vec<u8>>,
    text: String,
}

impl Screen {
    /// Wait until the screen shows `pattern` `count` times in all.
    fn wait_for(&mut self, pattern: &str, count: usize) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while self.text.matches(pattern).count() < count {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(bytes) => self.text.push_str(&String::from_utf8_lossy(&bytes)),
                Err(_) => panic!("no {count}× `{pattern}` on the screen:\n{}", self.text),
            }
        }
    }
}

#[test]
fn a_person_types_readings_through_a_terminal_with_units_typos_undo_and_empty_lines() {
    let dir = tempfile::tempdir().unwrap();
    let (master, slave) = openpty();
    let mut child = calibrate(dir.path())
        .stdin(Stdio::from(slave.try_clone().unwrap()))
        .stdout(Stdio::from(slave.try_clone().unwrap()))
        .stderr(Stdio::from(slave))
        .spawn()
        .unwrap();
    let mut keyboard = std::fs::File::from(master.try_clone().unwrap());
    let mut display = std::fs::File::from(master);
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        // EIO once the child has exited and closed its end.
        while let Ok(n) = display.read(&mut buf) {
            if n == 0 || tx.send(buf[..n].to_vec()).is_err() {
                break;
            }
        }
    });
    let mut screen = Screen {
        rx,
        text: String::new(),
    };
    let prompt = "Meter reading? ";
    let mut prompts = 0;
    let mut answer = |screen: &mut Screen, line: &str| {
        prompts += 1;
        screen.wait_for(prompt, prompts);
        keyboard.write_all(format!("{line}\r").as_bytes()).unwrap();
    };
    // Point 1: an empty line first (asked again), then with a unit.
    answer(&mut screen, "");
    answer(&mut screen, "-2.88 A");
    // Point 2: a typo, then milliamps.
    answer(&mut screen, "-2l60");
    answer(&mut screen, "-2160 mA");
    // Point 3: a second thought: undo point 2 and take it again.
    answer(&mut screen, "u");
    answer(&mut screen, "-2.16");
    for line in [
        "-1.44", "-720mA", "0.48", "960 mA", "1.68 A", "2.4", "2.880",
    ] {
        answer(&mut screen, line);
    }
    screen.wait_for("wrote ", 1);
    let status = wait_with_timeout(&mut child, Duration::from_secs(30));
    assert!(status.success(), "{}", screen.text);
    let text = &screen.text;
    assert!(text.contains("`-2l60` is not a current"), "{text}");
    assert!(text.contains("undone: point 2 again"), "{text}");
    // Point 2: its progress line and prompt, the re-ask after the typo, and after the undo
    // its progress line and prompt again.
    assert_eq!(text.matches("[2/9] duty -0.450").count(), 5, "{text}");
    assert!(text.contains("held out, after"), "{text}");
    let file = CalibrationFile::load(&dir.path().join("wheel1.toml")).unwrap();
    assert_fitted_back(file.calibration.coefficients(), "typed");
    assert_eq!(file.provenance.points.len(), 9);
    assert!((file.provenance.points[1].reference_a + 2.16).abs() < 1e-12);
}

/// Start `rig mock meter` and return it with the first line it prints (its address).
fn mock_meter(args: &[&str], probe: &Path) -> (Child, String) {
    spawn_announced(
        rig()
            .args(["mock", "meter"])
            .args(args)
            .arg("--probe")
            .arg(probe)
            .args(["--seconds", "60"])
            .stderr(Stdio::null()),
    )
}

fn calibrate_against_meter(reference: &str, dir: &Path, probe: &Path) -> serde_json::Value {
    let out = calibrate(dir)
        .arg("--plan")
        .arg(plan(dir, ""))
        .args(["--reference", reference, "--mock-probe"])
        .arg(probe)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    json_of(&out.stdout)
}

#[test]
fn a_scpi_meter_over_tcp_reads_the_true_current() {
    let dir = tempfile::tempdir().unwrap();
    let probe = dir.path().join("probe");
    let (mut meter, address) = mock_meter(&["--tcp", "127.0.0.1:0"], &probe);
    let v = calibrate_against_meter(&format!("scpi:{address}"), dir.path(), &probe);
    let _ = meter.kill();
    let _ = meter.wait();
    assert_fitted_back(&coefficients(&v), "SCPI over TCP");
    assert!(
        v["instrument"]
            .as_str()
            .unwrap()
            .starts_with("rig,mock DMM"),
        "{v}"
    );
    // The meter read what flowed: 4.8 A × duty, to its 0.1 mA.
    let first = v["points"][0]["reference_a"].as_f64().unwrap();
    assert!((first + 2.88).abs() < 2e-4, "{first}");
}

#[test]
fn a_scpi_meter_over_a_pseudo_terminal_reads_the_true_current() {
    let dir = tempfile::tempdir().unwrap();
    let probe = dir.path().join("probe");
    let (mut meter, path) = mock_meter(&["--pty"], &probe);
    assert!(path.starts_with("/dev/pts/"), "{path}");
    let v = calibrate_against_meter(&format!("scpi-serial:{path}@115200"), dir.path(), &probe);
    let _ = meter.kill();
    let _ = meter.wait();
    assert_fitted_back(&coefficients(&v), "SCPI over a PTY");
}

#[test]
fn sigrok_demo_readings_define_the_current_and_the_chain_is_fitted_back() {
    let have = Command::new("sigrok-cli")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            std::env::var_os("RIG_SIGROK_REQUIRED").is_none(),
            "RIG_SIGROK_REQUIRED is set but sigrok-cli is not installed (scripts/setup-debian.sh)"
        );
        eprintln!("skipped: sigrok-cli is not installed");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("manual.toml");
    // Manual points: the current each is set to is what the meter reads (the bench follows).
    std::fs::write(
        &p,
        "mode = \"manual\"\npoints = [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]\nsettle_s = 0.1\n\
         samples = 100\n",
    )
    .unwrap();
    let out = calibrate(dir.path())
        .arg("--plan")
        .arg(&p)
        // The demo's A4 is a random ±10 V; across a 4 Ω shunt that is ±2.5 A. 20 readings a
        // second, streamed, so each point takes a fresh one.
        .args([
            "--reference",
            "sigrok:demo",
            "--sigrok-channel",
            "A4",
            "--shunt-ohm",
            "4",
        ])
        .args(["--sigrok-arg=--config", "--sigrok-arg=samplerate=20"])
        .args(["--sigrok-arg=--samples", "--sigrok-arg=100000000"])
        .arg("--mock-follow-reference")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json_of(&out.stdout);
    assert_fitted_back(&coefficients(&v), "sigrok demo");
    let refs: Vec<f64> = v["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["reference_a"].as_f64().unwrap())
        .collect();
    let spread = refs.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - refs.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(spread > 1.0, "the demo's readings hardly moved: {refs:?}");
    assert!(
        v["instrument"]
            .as_str()
            .unwrap()
            .contains("sigrok driver demo"),
        "{v}"
    );
}

#[test]
fn a_recording_after_calibrating_carries_the_coefficients_and_shows_corrected_currents() {
    let dir = tempfile::tempdir().unwrap();
    let readings: String = DUTIES
        .iter()
        .map(|d| format!("{:.4}\n", d * AMPS_PER_DUTY))
        .collect();
    let mut child = calibrate(dir.path())
        .arg("--plan")
        .arg(plan(dir.path(), ""))
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(readings.as_bytes())
        .unwrap();
    assert!(child.wait().unwrap().success());
    let cal = dir.path().join("wheel1.toml");
    let file = CalibrationFile::load(&cal).unwrap();

    // The same mock module driving its free wheel at a constant duty: with the erroneous chain
    // and the new file, and with a perfect chain and no file.
    let base = std::fs::read_to_string(repo("configs/mock-calibrate.toml")).unwrap();
    let base = base.replace("output_dir = \"../recordings/calibrate\"", "")
        + "\n[command]\nprofile = \"constant\"\nduty = 0.3\n";
    let calibrated = base.replace(
        "current = { source = \"module\", channel = 0 }",
        &format!(
            "current = {{ source = \"module\", channel = 0, calibration = \"{}\" }}",
            cal.display()
        ),
    );
    let perfect = base
        .replace("sensor_gain = 1.025", "sensor_gain = 1.0")
        .replace("sensor_offset_a = 0.06", "sensor_offset_a = 0.0");
    let mut means = Vec::new();
    for (name, text) in [
        ("calibrated", &calibrated),
        ("perfect", &perfect),
        ("raw", &base),
    ] {
        let config = dir.path().join(format!("{name}.toml"));
        std::fs::write(&config, text).unwrap();
        let out_dir = dir.path().join(name);
        let out = rig()
            .args(["record", "--config"])
            .arg(&config)
            .args(["--duration", "3s", "--virtual-time", "--no-stream", "--out"])
            .arg(&out_dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let mcap = std::fs::read_dir(&out_dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|e| e == "mcap"))
            .unwrap();
        let rec = rig_daq::reader::read(&mcap).unwrap();
        if name == "calibrated" {
            let attached = rec
                .attachment("calibration/wheel1.toml")
                .expect("the file is attached");
            assert_eq!(attached, file.text.as_bytes());
            let meta = &rec.metadata["rig"];
            assert_eq!(meta["wheel.1.calibration"], file.calibration.to_string());
        }
        // The last 2 s: the wheel has spun up and its current is steady.
        let currents: Vec<f64> = rec
            .samples_of(Topic::new(1, Quantity::Current))
            .filter(|s| s.tick >= 200)
            .map(|s| s.value)
            .collect();
        assert!(currents.len() > 300, "{name}: {} samples", currents.len());
        means.push(currents.iter().sum::<f64>() / currents.len() as f64);
    }
    let (calibrated, perfect, raw) = (means[0], means[1], means[2]);
    // The uncalibrated chain is 2.5 % + 60 mA off; calibrated, it reads what a perfect chain reads.
    assert!(
        (raw - (GAIN * perfect + OFFSET_A)).abs() < 0.003,
        "raw {raw}, perfect {perfect}"
    );
    assert!(
        (calibrated - perfect).abs() < 0.002 + 0.002 * perfect.abs(),
        "calibrated {calibrated} A, perfect chain {perfect} A"
    );
}

#[test]
fn zero_moves_only_the_offset_of_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("w1.toml");
    std::fs::write(
        &cal,
        "format = 1\nsensor = \"w1\"\ndate = 2026-12-01\ncoefficients = [-0.1, 0.97]\n",
    )
    .unwrap();
    let text = std::fs::read_to_string(repo("configs/mock-calibrate.toml"))
        .unwrap()
        .replace("output_dir = \"../recordings/calibrate\"", "")
        .replace(
            "current = { source = \"module\", channel = 0 }",
            &format!(
                "current = {{ source = \"module\", channel = 0, calibration = \"{}\" }}",
                cal.display()
            ),
        );
    let config = dir.path().join("rig.toml");
    std::fs::write(&config, text).unwrap();
    let out = rig()
        .args(["calibrate", "--zero", "--virtual-time", "--config"])
        .arg(&config)
        .arg("--recordings")
        .arg(dir.path().join("rec"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let after = CalibrationFile::load(&cal).unwrap();
    let c = after.calibration.coefficients();
    assert_eq!(c[1], 0.97, "the gain is kept");
    // The stopped chain reads its 60 mA zero error; 0.97 × 0.06 + c0 = 0.
    assert!((c[0] + 0.97 * OFFSET_A).abs() < 0.002, "c0 = {}", c[0]);
    assert!(after.zeroed.is_some());
    assert_eq!(after.date.as_deref(), Some("2026-12-01"));
}
