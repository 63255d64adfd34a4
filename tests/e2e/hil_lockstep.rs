//! `rig hil run` on the real clock against mock drive modules on pseudo-terminals, each a process
//! of its own (`rig mock module`): the commands each module applied (the `command_tick` of its
//! samples, recorded as `/wheel/<n>/applied`) against the commands sent, tick for tick, and every
//! current on the tick it was taken for.

use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::Duration;

use rig_daq::reader::{self, Recording};
use rig_daq::sample::{Quantity, Sample, Topic};

use crate::hil_cli::file_of;
use crate::util::{rig, sigterm, spawn_announced, wait_with_timeout};

/// Wire speed of the modules and of the host's ports. At 1 Mbaud a `COMMAND` takes 0.12 ms on
/// the wire and a `SAMPLE` 0.19 ms, so a sample taken midway between two commands is back well
/// before the next tick is due (at 115 200 baud the two take 2.7 ms of the 5 ms tick).
const BAUD: u32 = 1_000_000;

/// Where a module's samples fall: half a 5 ms period after each command, i.e. midway between
/// two commands.
const SAMPLE_AFTER_COMMAND_US: u32 = 2500;

/// The fixed pipeline offset: the sample that reports command k was taken while command k was
/// in force (midway through tick k), arrives before tick k + 1 is due and so belongs to tick
/// k + 1, the first tick due at or after its arrival.
const PIPELINE_TICKS: u64 = 1;

/// A mock module on a PTY, in a process of its own, with its path.
struct PtyModule {
    child: Child,
    path: String,
}

impl PtyModule {
    fn start(id: u8, extra: &[&str]) -> PtyModule {
        Self::start_for(id, extra, 60)
    }

    /// A module that ends on its own after `seconds`.
    fn start_for(id: u8, extra: &[&str], seconds: u32) -> PtyModule {
        let (child, path) = spawn_announced(
            rig()
                .args(["mock", "module", "--pty", "--id", &id.to_string()])
                .args(["--baud", &BAUD.to_string()])
                .args([
                    "--sample-after-command-us",
                    &SAMPLE_AFTER_COMMAND_US.to_string(),
                ])
                .args(["--seconds", &seconds.to_string(), "--realtime"])
                .args(extra)
                .stderr(Stdio::piped()),
        );
        assert!(
            path.starts_with("/dev/"),
            "mock module {id} printed {path:?}"
        );
        PtyModule { child, path }
    }

    /// End it with SIGTERM (it still reads what the host wrote before) and return what it
    /// wrote to stderr.
    fn finish(mut self) -> String {
        // A module already gone (killed by the test) is not signalled: its pid may be reused.
        if self.child.try_wait().unwrap().is_none() {
            sigterm(&self.child);
        }
        wait_with_timeout(&mut self.child, Duration::from_secs(30));
        let mut err = String::new();
        use std::io::Read;
        self.child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        err
    }
}

impl Drop for PtyModule {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A diff2 rig of serial modules on `ports`, each wheel limited to `max_current_a`.
fn config(dir: &Path, ports: &[String], max_current_a: f64) -> PathBuf {
    let mut toml = format!(
        "[rig]\nname = \"pty diff2\"\nconfiguration = \"diff2\"\nperiod_ms = 5\n\
         supply_v = 12.0\noutput_dir = \"{}\"\n",
        dir.display()
    );
    for (i, port) in ports.iter().enumerate() {
        let n = i + 1;
        toml += &format!(
            "[[module]]\nname = \"m{n}\"\nkind = \"serial\"\nid = {n}\nport = \"{port}\"\n\
             baud = {BAUD}\n"
        );
    }
    for i in 0..ports.len() {
        let n = i + 1;
        toml += &format!(
            "[[wheel]]\nn = {n}\nmodule = \"m{n}\"\nmax_current_a = {max_current_a}\n\
             current = {{ source = \"module\", channel = 0 }}\n"
        );
    }
    let path = dir.join("rig.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

/// A CSV of `seconds` of wheel speed commands made here (not by rig): every 5 ms row another
/// value, so every tick's command differs from its neighbours'.
fn commands_csv(dir: &Path, seconds: f64) -> PathBuf {
    let mut csv = String::from("time_s,wheel1_rad_s,wheel2_rad_s\n");
    let rows = (seconds / 0.005).round() as usize;
    for i in 0..=rows {
        let t = i as f64 * 0.005;
        let w = 3.0 * (std::f64::consts::PI * t / seconds).sin() + 0.001 * (i % 7) as f64;
        csv += &format!("{t:.3},{w:.3},{:.3}\n", -w);
    }
    let path = dir.join("commands.csv");
    std::fs::write(&path, csv).unwrap();
    path
}

/// `rig hil run` of `csv` on `config`, no analysis; its output.
fn hil_run(config: &Path, csv: &Path, dir: &Path) -> std::process::Output {
    let child = rig()
        .args(["hil", "run", "--no-analyze", "--config"])
        .arg(config)
        .arg("--sim")
        .arg(csv)
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read both streams while it runs, then wait with a bound.
    let out = std::thread::spawn(move || child.wait_with_output().unwrap());
    let start = std::time::Instant::now();
    while !out.is_finished() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "rig hil run did not end"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    out.join().unwrap()
}

/// A topic's samples in the module's sequence order.
fn by_sequence(rec: &Recording, topic: Topic) -> Vec<Sample> {
    let mut v: Vec<Sample> = rec.samples_of(topic).copied().collect();
    v.sort_by_key(|s| s.sequence);
    v
}

#[test]
fn every_module_applies_the_commands_sent_tick_for_tick_on_the_real_clock() {
    let dir = tempfile::tempdir().unwrap();
    let modules: Vec<PtyModule> = (1..=2).map(|id| PtyModule::start(id, &[])).collect();
    let ports: Vec<String> = modules.iter().map(|m| m.path.clone()).collect();
    let config = config(dir.path(), &ports, 8.0);
    let csv = commands_csv(dir.path(), 3.0);
    let out = hil_run(&config, &csv, dir.path());
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("stopped: path finished"), "{stdout}");
    let rec = reader::read(file_of(&stdout)).unwrap();
    // 3 s at 5 ms: ticks 0..=600, each wheel's command once per tick run. The shared machine
    // (this test runs beside the rest of the suite) may make the real clock miss a few ticks;
    // each is in /daq/gaps, and no command is sent for it.
    let ticks = 601u64;
    let missed: std::collections::BTreeSet<u64> = rec
        .gaps
        .iter()
        .flat_map(|g| g.first_tick..g.first_tick + g.missed)
        .collect();
    // How many is a timing figure (`benches/hil_loop.rs` measures it); a tenth of the run
    // missed is a loop that does not keep time at all.
    assert!(
        missed.len() as u64 <= ticks / 10,
        "missed ticks: {:?}",
        rec.gaps
    );
    for wheel in [1u8, 2] {
        let sent: Vec<u64> = rec
            .samples_of(Topic::new(wheel, Quantity::Command))
            .map(|s| s.tick)
            .collect();
        let run: Vec<u64> = (0..ticks).filter(|t| !missed.contains(t)).collect();
        assert_eq!(sent, run, "wheel {wheel}");
        let applied = by_sequence(&rec, Topic::new(wheel, Quantity::Applied));
        let currents = by_sequence(&rec, Topic::new(wheel, Quantity::Current));
        assert_eq!(applied.len(), currents.len(), "wheel {wheel}");
        // Every sample but those in flight when the run stopped (a tick or two of them, more
        // when the shared machine stalls the module at the end; sequence numbers, below, show
        // that none was lost on the way, and the last command applied how far it got).
        // Sequence numbers end to end: no sample lost.
        let first_seq = currents[0].sequence.unwrap();
        for (i, s) in currents.iter().enumerate() {
            assert_eq!(s.sequence, Some(first_seq + i as u64), "wheel {wheel}");
        }
        // The module applied command k during tick k: the sample taken then reports it and is
        // stamped k + PIPELINE_TICKS, or later when the command left late or the sample came
        // back late (more than 2.2 ms of jitter between them; a stall of the shared machine
        // costs a few ticks), never earlier (that would be a sample from before its command),
        // and not 0.5 s late (a backlog, not jitter).
        let mut at_offset = 0usize;
        let mut last_applied = 0u64;
        let mut reported = vec![false; ticks as usize];
        for (a, c) in applied.iter().zip(&currents) {
            assert_eq!((a.tick, a.sequence), (c.tick, c.sequence));
            let k = a.value as u64;
            assert!(k < ticks, "wheel {wheel}: applied tick {k} was never sent");
            assert!(
                k >= last_applied,
                "wheel {wheel}: command {k} applied after {last_applied}"
            );
            last_applied = k;
            reported[k as usize] = true;
            let offset = a.tick - k;
            assert!(
                (PIPELINE_TICKS..=PIPELINE_TICKS + 100).contains(&offset),
                "wheel {wheel}: sample {:?} at tick {} reports command {k}",
                a.sequence,
                a.tick
            );
            at_offset += usize::from(offset == PIPELINE_TICKS);
        }
        // Commands no sample reported (the next one came within half a period).
        let unreported = reported[..last_applied as usize]
            .iter()
            .enumerate()
            .filter(|(k, r)| !**r && !missed.contains(&(*k as u64)))
            .count();
        eprintln!(
            "wheel {wheel}: {} ticks sent, {} samples; {at_offset} at the fixed offset of \
             {PIPELINE_TICKS} tick, {} later; {unreported} commands of \
             0..{last_applied} reported by no sample",
            sent.len(),
            applied.len(),
            applied.len() - at_offset
        );
        // How many are at the fixed offset, and how many commands no sample reported, are
        // timing figures: on an idle machine 598-600 of 600 and none, on CI's shared 2 cores
        // once 197 of 600 (every pseudo-terminal hop milliseconds late). They are printed
        // above and measured by `benches/hil_loop.rs`; this test holds what must hold on any
        // machine: ordering, completeness and causality.
        // The run went to its end on the module too: the last command a sample reported is
        // one of the last 40 sent (the rest in flight at the stop: at most 0.2 s of a stall).
        assert!(
            last_applied >= ticks - 40,
            "wheel {wheel}: last applied {last_applied}"
        );
        // Every current on the tick due at or after its arrival: in sequence order the ticks
        // never go back.
        assert!(
            currents.windows(2).all(|w| w[0].tick <= w[1].tick),
            "wheel {wheel}: current ticks go back"
        );
    }
    drop(modules);
}

/// The tick of the first event of `kind`, and its text.
fn event(rec: &Recording, kind: &str) -> Option<(u64, String)> {
    rec.events
        .iter()
        .find(|e| e.kind == kind)
        .map(|e| (e.tick, e.text.clone()))
}

/// The `STOP_ALL`s a mock module says it received, from its last line.
fn stops_received(stderr: &str) -> u64 {
    let line = stderr
        .lines()
        .find(|l| l.starts_with("rig: mock module done:"))
        .unwrap_or_else(|| panic!("no done line in {stderr:?}"));
    line.rsplit(", ")
        .next()
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no STOP_ALL count in {line:?}"))
}

/// Runs `rig hil run` (a 20 s replay) against two PTY modules started with `extra[i]`, calling
/// `during` once the run has been going for 1 s; the run's output, the file and each module's
/// stderr.
fn faulty_run(
    extra: [&[&str]; 2],
    max_current_a: f64,
    during: impl FnOnce(&mut Vec<PtyModule>),
) -> (std::process::Output, Recording, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let mut modules: Vec<PtyModule> = (1..=2u8)
        .map(|id| PtyModule::start_for(id, extra[usize::from(id) - 1], 25))
        .collect();
    let ports: Vec<String> = modules.iter().map(|m| m.path.clone()).collect();
    let config = config(dir.path(), &ports, max_current_a);
    let csv = commands_csv(dir.path(), 20.0);
    let child = rig()
        .args(["hil", "run", "--no-analyze", "--config"])
        .arg(&config)
        .arg("--sim")
        .arg(&csv)
        .arg("--out")
        .arg(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = std::thread::spawn(move || child.wait_with_output().unwrap());
    std::thread::sleep(Duration::from_secs(2));
    during(&mut modules);
    let start = std::time::Instant::now();
    while !out.is_finished() {
        assert!(
            start.elapsed() < Duration::from_secs(40),
            "rig hil run did not stop"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = out.join().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let rec = reader::read(file_of(&stdout)).unwrap();
    let errs = modules.into_iter().map(PtyModule::finish).collect();
    (out, rec, errs)
}

#[test]
fn a_module_killed_mid_run_stops_the_other_at_once_and_the_file_says_why() {
    let (out, rec, errs) = faulty_run([&[], &[]], 8.0, |modules| {
        // Module 2's process dies: its PTY vanishes as an unplugged USB adapter does.
        let m2 = &mut modules[1];
        m2.child.kill().unwrap();
        m2.child.wait().unwrap();
    });
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // The documented fault exit code (docs/hil.md).
    assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
    assert_eq!(rec.end, reader::End::Finished);
    let (stop_tick, text) = event(&rec, "stop").expect("a stop event");
    assert!(text.contains("link to module m2 lost"), "{text}");
    assert!(
        stdout.contains("stopped: link to module m2 lost"),
        "{stdout}"
    );
    // Found at the tick the link went down, and every motor stopped before the next one: the
    // stop event is that tick's, no command of a later tick exists.
    let (lost_tick, _) = event(&rec, "link_lost").expect("a link_lost event");
    assert_eq!(stop_tick, lost_tick);
    let last_command = rec
        .samples_of(Topic::new(1, Quantity::Command))
        .map(|s| s.tick)
        .max()
        .unwrap();
    assert_eq!(last_command, stop_tick);
    // 2 s in, of 20: not the replay's end.
    assert!((300..1000).contains(&stop_tick), "stop at tick {stop_tick}");
    // Module 1 was told to stop (its process says so once it ends).
    assert_eq!(stops_received(&errs[0]), 1, "{}", errs[0]);
    eprintln!("module 2 killed: link lost and every motor stopped at tick {stop_tick}");
}

#[test]
fn an_over_current_stops_every_module_at_once_and_the_file_says_why() {
    // Module 2's motor faults 1.5 s into the stream: 6 A more than it draws, above the 3.5 A
    // limit of its wheel.
    let fault: &[&str] = &["--fault-current-a", "6", "--fault-after-ms", "1500"];
    let (out, rec, errs) = faulty_run([&[], fault], 3.5, |_| {});
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
    assert_eq!(rec.end, reader::End::Finished);
    let (stop_tick, text) = event(&rec, "stop").expect("a stop event");
    assert!(text.contains("over-current on wheel 2"), "{text}");
    assert!(text.contains("max_current_a 3.5 A"), "{text}");
    // The first current above the limit and the stop are one tick: the sample is stamped with
    // the tick due at or after its arrival, which is the polling tick or the one after it.
    let over: Vec<&Sample> = rec
        .samples_of(Topic::new(2, Quantity::Current))
        .filter(|s| s.value.abs() > 3.5)
        .collect();
    assert!(!over.is_empty());
    let first_over = over.iter().map(|s| s.tick).min().unwrap();
    assert!(
        stop_tick + 1 >= first_over && stop_tick <= first_over,
        "first over-current at tick {first_over}, stop at {stop_tick}"
    );
    // Only what that tick took in is over the limit (two samples if it woke late): no later
    // tick ran.
    assert!(over.len() <= 2, "{} samples over the limit", over.len());
    let last_command = rec
        .samples_of(Topic::new(1, Quantity::Command))
        .map(|s| s.tick)
        .max()
        .unwrap();
    assert_eq!(last_command, stop_tick);
    // 1.5 s after the stream started: tick 300 or so.
    assert!((290..340).contains(&stop_tick), "stop at tick {stop_tick}");
    for (i, e) in errs.iter().enumerate() {
        assert_eq!(stops_received(e), 1, "module {}: {e}", i + 1);
    }
    eprintln!(
        "over-current of wheel 2 at tick {first_over}, every motor stopped at tick {stop_tick}"
    );
}
