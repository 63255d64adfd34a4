//! Drive modules on real pseudo-terminals that vanish and come back while `rig record`'s tick
//! loop runs: the tick keeps its period, the link's gap is recorded with its length, the other
//! modules' samples are untouched, and the summary says what the file holds.
//!
//! Each module's port is a stable name (a symlink in the test's own folder, as
//! `/dev/serial/by-id/…` is for a USB adapter) that is removed before its PTY closes, so a
//! reconnect by that name only ever finds this test's PTY (Linux hands a freed `/dev/pts/N` to
//! the next PTY opened, maybe another test's).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use rig_clock::Clock;
use rig_daq::config::RigConfig;
use rig_daq::daemon::{self, RecordOptions, RecordSummary};
use rig_daq::reader::{self, End, Recording};
use rig_daq::sample::{Quantity, Sample, Topic};
use rig_drivers::mock::module::serve::{serve_serial, Pty};
use rig_drivers::mock::module::{MockModule, ModuleConfig};

/// A mock module that is plugged in at `link` for each `(from, to)` of `plugged` (times on
/// `clock`; `to` = `None`: until the test ends), each time as a new device (a new PTY and a new
/// module, whose clock and sequence start again). Sends the clock time of every plug.
struct Module {
    thread: Option<JoinHandle<()>>,
    done: Arc<AtomicBool>,
    plugs: mpsc::Receiver<Duration>,
    plugged_at: Vec<Duration>,
}

impl Module {
    fn start(
        config: ModuleConfig,
        link: PathBuf,
        clock: &Clock,
        plugged: Vec<(Duration, Option<Duration>)>,
    ) -> Module {
        let done = Arc::new(AtomicBool::new(false));
        let (tx, plugs) = mpsc::channel();
        let thread = {
            let (clock, done) = (clock.clone(), Arc::clone(&done));
            std::thread::spawn(move || {
                for (from, to) in plugged {
                    clock.sleep_until(from);
                    let mut pty = Pty::open().expect("a pseudo-terminal");
                    let mut module = MockModule::new(config.clone(), clock.clone()).unwrap();
                    let _ = std::fs::remove_file(&link);
                    std::os::unix::fs::symlink(&pty.path, &link).expect("symlink");
                    let _ = tx.send(clock.now());
                    let stop = Arc::new(AtomicBool::new(false));
                    let timer = {
                        let (clock, stop, done) = (clock.clone(), Arc::clone(&stop), done.clone());
                        std::thread::spawn(move || {
                            while !done.load(Ordering::Acquire)
                                && to.is_none_or(|to| clock.now() < to)
                            {
                                clock.sleep(Duration::from_millis(2));
                            }
                            stop.store(true, Ordering::Release);
                        })
                    };
                    serve_serial(&mut module, &mut pty.master, &clock, &stop).unwrap();
                    timer.join().unwrap();
                    // Unplugged: the name goes first, then the device.
                    std::fs::remove_file(&link).expect("remove the symlink");
                    drop(pty);
                    if done.load(Ordering::Acquire) {
                        return;
                    }
                }
            })
        };
        // The first plug is there before the rig opens its port.
        let first = plugs.recv_timeout(Duration::from_secs(5)).expect("plugged");
        Module {
            thread: Some(thread),
            done,
            plugs,
            plugged_at: vec![first],
        }
    }

    /// The clock times the module was plugged in at, so far.
    fn plugged_at(&mut self) -> &[Duration] {
        self.plugged_at.extend(self.plugs.try_iter());
        &self.plugged_at
    }
}

impl Drop for Module {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

const S: Duration = Duration::from_secs(1);

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

/// A rig of modules `m1`, `m2`, … (ids 1, 2, …) on the ports `ports`, one wheel each.
fn config(ports: &[&Path]) -> RigConfig {
    let mut text = String::from(
        "[rig]\nperiod_ms = 5\nsupply_v = 12\n[command]\nprofile = \"constant\"\nduty = 0.3\n",
    );
    for (i, port) in ports.iter().enumerate() {
        let n = i + 1;
        text += &format!(
            "[[module]]\nname = \"m{n}\"\nkind = \"serial\"\nid = {n}\nport = \"{}\"\n",
            port.display()
        );
    }
    for n in 1..=ports.len() {
        text += &format!(
            "[[wheel]]\nn = {n}\nmodule = \"m{n}\"\ncurrent = {{ source = \"module\" }}\n"
        );
    }
    RigConfig::parse(&text, Path::new("unplug.toml")).unwrap()
}

fn module_config(id: u8) -> ModuleConfig {
    ModuleConfig {
        id,
        seed: u64::from(id),
        ..ModuleConfig::default()
    }
}

/// Record `duration` of `config` on `clock` (no SCHED_FIFO, as `--no-realtime`) into `dir`.
fn record(config: &RigConfig, clock: &Clock, dir: &Path, duration: Duration) -> RecordSummary {
    let rig = daemon::open_rig(config, clock.clone()).unwrap();
    daemon::record(
        config,
        rig,
        RecordOptions {
            duration: Some(duration),
            out_dir: Some(dir.to_path_buf()),
            realtime: false,
            ..RecordOptions::default()
        },
    )
    .unwrap()
}

/// The summary's tick timing is the file's: its last `/daq/timing` record and its `/daq/gaps`.
fn summary_agrees_with_the_file(summary: &RecordSummary, rec: &Recording) {
    let last = rec.timing.last().expect("a /daq/timing record");
    assert_eq!(
        (last.ticks, last.missed, last.gaps, last.overruns),
        (
            summary.timing.ticks,
            summary.timing.missed,
            summary.timing.gaps,
            summary.timing.overruns
        ),
        "{summary}"
    );
    let gap_ticks: u64 = rec.gaps.iter().map(|g| g.missed).sum();
    assert_eq!(gap_ticks, summary.timing.missed, "{summary}");
    assert!(
        summary.to_string().contains(&format!(
            "ticks ({:.3} s, {} missed)",
            summary.duration.as_secs_f64(),
            summary.timing.missed
        )),
        "{summary}"
    );
    // Written once each: the closing statistics do not repeat the last tick's.
    let mut ticks: Vec<u64> = rec.timing.iter().map(|t| t.tick).collect();
    ticks.dedup();
    assert_eq!(ticks.len(), rec.timing.len(), "{ticks:?}");
    let mut health: Vec<(String, u64)> = rec
        .health
        .iter()
        .map(|(m, h)| (m.clone(), h.tick))
        .collect();
    let n = health.len();
    health.sort();
    health.dedup();
    assert_eq!(health.len(), n, "a health record written twice");
}

fn currents(rec: &Recording, wheel: u8) -> Vec<&Sample> {
    rec.samples_of(Topic::new(wheel, Quantity::Current))
        .collect()
}

/// One real-time recording of this file at a time: each runs a tick thread and module processes
/// on the machine's clock, and the drift test reads microseconds of arrival time, which the
/// others' threads (on 2 cores, beside the rest of the suite) would skew.
fn alone() -> MutexGuard<'static, ()> {
    static ONE: Mutex<()> = Mutex::new(());
    // A failed test poisons the lock; the next still runs alone.
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn a_module_that_vanishes_does_not_stall_the_tick_and_the_summary_agrees_with_the_file() {
    let _alone = alone();
    let dir = tempfile::tempdir().unwrap();
    let port = dir.path().join("ttyUSB-m1");
    let clock = Clock::monotonic();
    // Gone after 1 s of a 3 s recording, for good.
    let module = Module::start(
        module_config(1),
        port.clone(),
        &clock,
        vec![(Duration::ZERO, Some(clock.now() + S))],
    );
    let config = config(&[&port]);
    let started = std::time::Instant::now();
    let summary = record(&config, &clock, dir.path(), 3 * S);
    let wall = started.elapsed();
    drop(module);
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    assert_eq!(summary.ticks, 600, "{summary}");
    // A reconnect held the tick about 1.5 s an attempt before (619 ticks missed at a time);
    // now the ticks go on while the port is gone. Generous for a loaded box.
    assert!(summary.timing.missed < 100, "{summary}");
    assert!(wall < 3 * S + S, "{wall:?}: {summary}");
    summary_agrees_with_the_file(&summary, &rec);
    // The gap is the link's, recorded with its length and still open at the end.
    let [gap] = &summary.link_gaps[..] else {
        panic!("{:?}", summary.link_gaps);
    };
    assert_eq!((gap.module.as_str(), gap.back), ("m1", false));
    assert!((150..=300).contains(&gap.first_tick), "{gap}");
    assert_eq!(gap.first_tick + gap.ticks, 600, "{gap}");
    assert!(summary.to_string().contains("link down m1"), "{summary}");
    let kinds: Vec<&str> = rec.events.iter().map(|e| e.kind.as_str()).collect();
    assert!(
        kinds.contains(&"link_lost") && kinds.contains(&"link_down"),
        "{kinds:?}"
    );
    // Samples until it went, none after.
    let got = currents(&rec, 1);
    assert!(got.len() > 100, "{}", got.len());
    assert!(
        got.iter().all(|s| s.tick < gap.first_tick),
        "{:?}",
        got.last()
    );
}

#[test]
fn a_module_plugged_back_three_times_is_found_again_within_a_second_and_the_others_are_untouched() {
    let _alone = alone();
    let dir = tempfile::tempdir().unwrap();
    let (p1, p2) = (dir.path().join("ttyUSB-m1"), dir.path().join("ttyUSB-m2"));
    let clock = Clock::monotonic();
    let t0 = clock.now();
    let m1 = Module::start(
        module_config(1),
        p1.clone(),
        &clock,
        vec![(Duration::ZERO, None)],
    );
    // m2: 0.8 s in, 0.4 s out, three times, then in to the end.
    let plugged = vec![
        (Duration::ZERO, Some(t0 + ms(800))),
        (t0 + ms(1200), Some(t0 + ms(2000))),
        (t0 + ms(2400), Some(t0 + ms(3200))),
        (t0 + ms(3600), None),
    ];
    let mut m2 = Module::start(module_config(2), p2.clone(), &clock, plugged);
    let config = config(&[&p1, &p2]);
    let summary = record(&config, &clock, dir.path(), 4500 * ms(1));
    let plugs = m2.plugged_at().to_vec();
    drop((m1, m2));
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    summary_agrees_with_the_file(&summary, &rec);
    assert!(summary.timing.missed < 100, "{summary}");

    // Three gaps, all m2's, each back; each as long as the module was out (0.4 s) plus the
    // time to notice and reopen.
    assert_eq!(summary.link_gaps.len(), 3, "{:?}", summary.link_gaps);
    for g in &summary.link_gaps {
        assert!(g.module == "m2" && g.back, "{g}");
        let d = g.duration.as_secs_f64();
        assert!((0.3..1.0).contains(&d), "{g}");
        // Its length in ticks is its length in time.
        assert!((g.ticks as f64 * 0.005 - d).abs() < 0.05, "{g}");
    }
    let backs: Vec<&str> = rec
        .events
        .iter()
        .filter(|e| e.kind == "link_back")
        .map(|e| e.text.as_str())
        .collect();
    assert_eq!(backs.len(), 3, "{backs:?}");
    assert!(
        backs
            .iter()
            .all(|t| t.starts_with("module m2: link down from tick")),
        "{backs:?}"
    );

    // Reconnected within 1 s of each plug: m2's first current after it.
    assert_eq!(plugs.len(), 4, "{plugs:?}");
    let m2_currents = currents(&rec, 2);
    for &plug in &plugs[1..] {
        let first = m2_currents
            .iter()
            .find(|s| s.host_time > plug)
            .unwrap_or_else(|| panic!("no m2 sample after the plug at {plug:?}"));
        assert!(
            first.host_time - plug < S,
            "{:?} after the plug",
            first.host_time - plug
        );
    }
    // m2's sequence starts a new epoch with each new device, and never repeats a number.
    for pair in m2_currents.windows(2) {
        assert!(
            pair[1].sequence > pair[0].sequence,
            "{:?} then {:?}",
            pair[0],
            pair[1]
        );
    }

    // m1 saw none of it: every sample of its sequence, 5000 µs apart on its clock.
    let m1_currents = currents(&rec, 1);
    assert!(m1_currents.len() > 800, "{}", m1_currents.len());
    for pair in m1_currents.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        assert_eq!(b.sequence, a.sequence.map(|q| q + 1), "{a:?} then {b:?}");
        assert_eq!(
            b.device_time_us,
            a.device_time_us.map(|t| t + 5000),
            "{a:?} then {b:?}"
        );
    }
    let m1_health = rec.health.iter().rev().find(|(m, _)| m == "m1").unwrap();
    assert_eq!(m1_health.1.health.dropped, 0);
}

/// A module's drift in 10 s over a PTY paced to 115 200 baud, whose `TIME_SYNC` round trips
/// vary from 2.5 to 6 ms with the samples queued on the module's line (and more on a loaded
/// box): fitted from the round trips alone it came out −116 … +194 ppm for a true +40 (three
/// runs), so the drift comes from the samples' arrival envelope. Whether the module answers at
/// once or 3 ms late.
#[test]
fn drift_is_found_within_20_ppm_in_10_s_of_pty_modules_that_answer_fast_or_slow() {
    let _alone = alone();
    let dir = tempfile::tempdir().unwrap();
    let (p1, p2) = (
        dir.path().join("ttyUSB-fast"),
        dir.path().join("ttyUSB-slow"),
    );
    let clock = Clock::monotonic();
    let fast = Module::start(
        module_config(1),
        p1.clone(),
        &clock,
        vec![(Duration::ZERO, None)],
    );
    // A firmware that answers TIME_SYNC 3 ms late, in its main loop.
    let slow = Module::start(
        ModuleConfig {
            sync_reply_delay_us: 3000,
            ..module_config(2)
        },
        p2.clone(),
        &clock,
        vec![(Duration::ZERO, None)],
    );
    let config = config(&[&p1, &p2]);
    let summary = record(&config, &clock, dir.path(), 10 * S);
    drop((fast, slow));
    let truth_ppm = ModuleConfig::default().drift_ppm;
    assert_eq!(summary.clocks.len(), 2, "{summary}");
    let estimate = |m: &str| summary.clocks.iter().find(|(n, _)| n == m).unwrap().1;
    for m in ["m1", "m2"] {
        eprintln!("{m}: {:?}", estimate(m));
    }
    for m in ["m1", "m2"] {
        let e = estimate(m);
        assert!(e.drift_fitted, "{m}: {e:?}");
        assert!(
            (e.drift_ppm - truth_ppm).abs() < 20.0,
            "{m}: {:+.1} ppm against {truth_ppm} ppm ({e:?})",
            e.drift_ppm
        );
    }
    let fast = estimate("m1");
    // The round trips are the wire's (the idle machine gives about 1 ms, a loaded one 3–5 ms:
    // a timing figure, not asserted), the slow module's longer by its delay: never shorter than
    // the delay itself, and on a loaded machine longer than the fast one's by less than all of
    // it (5.76 against 3.71 ms once, the fast one's replies queued behind its samples).
    let slow = estimate("m2");
    assert!(
        slow.rtt_min_us >= 3000 && slow.rtt_min_us >= fast.rtt_min_us + 1000,
        "{slow:?} against {fast:?}"
    );
}
