//! The recording daemon's tick loop with deterministic test sources on the virtual clock:
//! what goes in is what the file holds, losses are counted by cause, a stop finishes the file,
//! unfinished files are salvaged on start, and the live stream carries snapshots and the summary.

use std::path::Path;
use std::time::Duration;

use rig_clock::Clock;
use rig_daq::command::{Playback, WheelCommand};
use rig_daq::config::RigConfig;
use rig_daq::daemon::{self, DaemonError, RecordOptions, Rig, RigSource, StopFlag};
use rig_daq::reader::{self, End};
use rig_daq::sample::{Quantity, Sample, Topic, Unit};
use rig_daq::scheduler::Tick;
use rig_daq::source::{Source, SourceError};
use rig_daq::stream::{Message, StreamClient};

const CONFIG: &str = r#"[rig]
name = "test rig"
configuration = "diff2"
period_ms = 5
supply_v = 12.0

[command]
profile = "constant"
duty = 0.5

[[module]]
name = "m1"
kind = "mock"
id = 1

[[module]]
name = "m2"
kind = "mock"
id = 2

[[wheel]]
n = 1
module = "m1"
current = { source = "module", gain = 2.0, offset_a = 0.1 }

[[wheel]]
n = 2
module = "m2"
current = { source = "module" }
"#;

/// A source that yields one current per tick for wheel `wheel`: raw = tick, value = tick / 1000
/// A; every `fail_every`-th poll fails; at `stop_at` it raises the stop flag.
struct Counting {
    wheel: u8,
    fail_every: Option<u64>,
    /// From this tick on the source yields nothing (a sensor that stopped answering).
    silent_from: Option<u64>,
    /// At this tick its link fails when it is commanded (an unplugged module).
    unplugged_at: Option<u64>,
    /// From this tick on its polls fail; the first one still hands over a sample that arrived
    /// after the tick's deadline, so it carries the next tick (a module cut off right after
    /// its last sample).
    lost_after_late_sample_at: Option<u64>,
    /// At this tick the device reports a fault (a module's over-current FAULT).
    fault_at: Option<u64>,
    last_polled: Option<u64>,
    stop_at: Option<(u64, StopFlag)>,
    commands: Vec<(u64, WheelCommand)>,
    stopped: bool,
}

impl Counting {
    fn new(wheel: u8) -> Self {
        Counting {
            wheel,
            fail_every: None,
            silent_from: None,
            unplugged_at: None,
            lost_after_late_sample_at: None,
            fault_at: None,
            last_polled: None,
            stop_at: None,
            commands: Vec::new(),
            stopped: false,
        }
    }
}

impl Source for Counting {
    fn name(&self) -> &str {
        "counting"
    }
    fn command(&mut self, tick: &Tick, command: WheelCommand) -> Result<(), SourceError> {
        if self.unplugged_at.is_some_and(|k| tick.index >= k) {
            return Err(SourceError::Link {
                module: "counting".into(),
                detail: "broken pipe".into(),
            });
        }
        self.commands.push((tick.index, command));
        Ok(())
    }
    fn poll(&mut self, tick: &Tick, out: &mut Vec<Sample>) -> Result<(), SourceError> {
        self.last_polled = Some(tick.index);
        if let Some((at, flag)) = &self.stop_at {
            if tick.index == *at {
                flag.raise();
            }
        }
        if self.silent_from.is_some_and(|k| tick.index >= k) {
            return Ok(());
        }
        if let Some(k) = self.lost_after_late_sample_at.filter(|&k| tick.index >= k) {
            if tick.index == k {
                out.push(Sample {
                    tick: k + 1,
                    sequence: Some(k + 1),
                    ..counting_sample(self.wheel, tick)
                });
            }
            return Err(SourceError::Link {
                module: "counting".into(),
                detail: "end of file".into(),
            });
        }
        if self.fail_every.is_some_and(|n| tick.index % n == n - 1) {
            return Err(SourceError::Bus {
                sensor: "counting".into(),
                detail: "NACK".into(),
            });
        }
        out.push(counting_sample(self.wheel, tick));
        Ok(())
    }
    fn samples_per_tick(&self) -> u32 {
        1
    }
    fn stop(&mut self) -> Result<(), SourceError> {
        self.stopped = true;
        Ok(())
    }
    fn take_fault(&mut self) -> Option<String> {
        (self.last_polled.is_some() && self.last_polled == self.fault_at).then(|| {
            self.fault_at = None;
            "FAULT OVERCURRENT (detail 3)".to_string()
        })
    }
}

/// The sample `Counting` yields for `wheel` at `tick`.
fn counting_sample(wheel: u8, tick: &Tick) -> Sample {
    Sample {
        topic: Topic::new(wheel, Quantity::Current),
        tick: tick.index,
        host_time: tick.deadline,
        device_time_us: None,
        sequence: Some(tick.index),
        raw: tick.index as i32,
        value: tick.index as f64 / 1000.0,
        unit: Unit::Ampere,
    }
}

fn config() -> RigConfig {
    RigConfig::parse(CONFIG, Path::new("rig.toml")).unwrap()
}

fn rig(clock: &Clock, sources: Vec<Counting>) -> Rig {
    Rig {
        clock: clock.clone(),
        sources: sources
            .into_iter()
            .enumerate()
            .map(|(i, s)| RigSource {
                source: Box::new(s),
                drives: Some(i),
            })
            .collect(),
    }
}

fn options(dir: &Path, duration_ms: u64) -> RecordOptions {
    RecordOptions {
        duration: Some(Duration::from_millis(duration_ms)),
        out_dir: Some(dir.to_path_buf()),
        file_name: Some("run.mcap".into()),
        stream: false,
        clock_epoch_unix_ns: Some(1_767_225_600_000_000_000),
        ..RecordOptions::default()
    }
}

#[test]
fn what_the_sources_yield_is_what_the_file_holds() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    // Straights of 20 ticks, turns of 10 in which wheel 2 runs backwards, as a commander plays
    // them.
    let rows = (0..200u64)
        .map(|k| {
            let turn = matches!(k % 30, 20..=29);
            let w2 = if turn { -0.5 } else { 0.5 };
            vec![WheelCommand::Duty(0.5), WheelCommand::Duty(w2)]
        })
        .collect();
    let summary = daemon::record_with(
        &config(),
        rig(&clock, vec![Counting::new(1), Counting::new(2)]),
        options(dir.path(), 1000),
        &mut Playback { rows },
    )
    .unwrap();
    // 1 s at 5 ms: 200 ticks; per tick 2 currents + 2 commands.
    assert_eq!(summary.ticks, 200);
    assert_eq!(summary.samples, 800);
    assert_eq!(summary.duration, Duration::from_secs(1));
    assert_eq!(summary.drops.total(), 0);
    assert_eq!(summary.files, vec![dir.path().join("run.mcap")]);

    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    assert_eq!(rec.samples.len() as u64, summary.samples);
    let w1: Vec<&Sample> = rec.samples_of(Topic::new(1, Quantity::Current)).collect();
    assert_eq!(w1.len(), 200);
    assert_eq!(
        (w1[123].tick, w1[123].raw, w1[123].value),
        (123, 123, 0.123)
    );
    // What the commander said, tick for tick, on each wheel's command topic.
    let cmd = |wheel, tick: usize| {
        rec.samples_of(Topic::new(wheel, Quantity::Command))
            .nth(tick)
            .map(|s| (s.value, s.raw, s.unit))
            .unwrap()
    };
    assert_eq!(cmd(1, 5), (0.5, 5000, Unit::Duty));
    assert_eq!(cmd(2, 5), (0.5, 5000, Unit::Duty));
    assert_eq!(cmd(1, 25), (0.5, 5000, Unit::Duty));
    assert_eq!(cmd(2, 25), (-0.5, -5000, Unit::Duty));
    assert_eq!(cmd(2, 30), (0.5, 5000, Unit::Duty));
    // Metadata and the config itself travel with the file.
    let meta = &rec.metadata["rig"];
    assert_eq!(meta["rig.configuration"], "diff2");
    assert_eq!(meta["rig.period_ms"], "5");
    assert_eq!(meta["wheel.1.gain"], "2");
    assert_eq!(meta["wheel.1.offset_a"], "0.1");
    assert_eq!(rec.attachment("rig.toml"), Some(CONFIG.as_bytes()));
    // Timing once a second and at the end: the last record covers every tick.
    let last = rec.timing.last().unwrap();
    assert_eq!((last.ticks, last.missed), (200, 0));
}

#[test]
fn failed_polls_are_counted_as_bus_errors_and_missing_from_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let mut flaky = Counting::new(1);
    flaky.fail_every = Some(10);
    let summary = daemon::record(
        &config(),
        rig(&clock, vec![flaky, Counting::new(2)]),
        options(dir.path(), 1000),
    )
    .unwrap();
    assert_eq!(summary.drops.bus_errors, 20);
    assert_eq!(summary.drops.total(), 20);
    assert_eq!(summary.samples, 800 - 20);
    let rec = reader::read(&summary.files[0]).unwrap();
    let ticks: Vec<u64> = rec
        .samples_of(Topic::new(1, Quantity::Current))
        .map(|s| s.tick)
        .collect();
    assert_eq!(ticks.len(), 180);
    assert!(!ticks.contains(&9) && !ticks.contains(&199) && ticks.contains(&10));
    assert!(summary.to_string().contains("bus errors 20"), "{summary}");
}

#[test]
fn a_gap_starts_after_the_last_sample_even_one_stamped_the_next_tick() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let mut cut = Counting::new(1);
    cut.lost_after_late_sample_at = Some(100);
    let summary = daemon::record(
        &config(),
        rig(&clock, vec![cut, Counting::new(2)]),
        options(dir.path(), 1000),
    )
    .unwrap();
    let rec = reader::read(&summary.files[0]).unwrap();
    let ticks: Vec<u64> = rec
        .samples_of(Topic::new(1, Quantity::Current))
        .map(|s| s.tick)
        .collect();
    // Ticks 0..=99 polled, 101 handed over by the poll of 100 (tick 100 has none).
    assert_eq!(ticks.last(), Some(&101));
    assert_eq!(ticks.len(), 101);
    let [gap] = &summary.link_gaps[..] else {
        panic!("{:?}", summary.link_gaps);
    };
    // The first tick without a sample after the last one: 102, not the poll's 100.
    assert_eq!((gap.first_tick, gap.back), (102, false));
    assert_eq!(gap.first_tick + gap.ticks, 200, "{gap}");
    let lost = rec
        .events
        .iter()
        .find(|e| e.kind == "readings_lost")
        .unwrap();
    assert!(lost.text.contains("from tick 102"), "{lost:?}");
}

#[test]
fn raising_the_stop_flag_finishes_the_file_at_that_tick() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let stop = StopFlag::new();
    let mut s = Counting::new(1);
    s.stop_at = Some((99, stop.clone()));
    let summary = daemon::record(
        &config(),
        rig(&clock, vec![s]),
        RecordOptions {
            stop,
            ..options(dir.path(), 60_000)
        },
    )
    .unwrap();
    // Tick 99 ran to the end; the loop stopped before tick 100.
    assert_eq!(summary.ticks, 100);
    assert_eq!(summary.samples, 200);
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    assert_eq!(rec.samples.len(), 200);
}

#[test]
fn an_unfinished_file_in_the_output_folder_is_salvaged_first() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let first = daemon::record(
        &config(),
        rig(&clock, vec![Counting::new(1)]),
        options(dir.path(), 2000),
    )
    .unwrap();
    // Cut the finished file in half, as a power cut mid-recording would leave it.
    let bytes = std::fs::read(&first.files[0]).unwrap();
    let killed = dir.path().join("killed.mcap");
    std::fs::write(&killed, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::remove_file(&first.files[0]).unwrap();
    let salvaged_messages = reader::read(&killed)
        .unwrap()
        .topic_counts
        .values()
        .sum::<u64>();
    assert!(salvaged_messages > 0);

    let clock = Clock::virtual_clock();
    let second = daemon::record(
        &config(),
        rig(&clock, vec![Counting::new(1)]),
        options(dir.path(), 100),
    )
    .unwrap();
    assert_eq!(second.recovered.len(), 1);
    let r = &second.recovered[0];
    assert_eq!(r.recovered, Some(dir.path().join("killed.recovered.mcap")));
    assert_eq!(r.damaged, None);
    assert_eq!(r.unfinished, dir.path().join("killed.mcap.unfinished"));
    assert_eq!(r.messages, salvaged_messages);
    assert!(!killed.exists());
    let rec = reader::read(r.recovered.as_ref().unwrap()).unwrap();
    assert_eq!(rec.end, End::Finished);
    // The salvaged file is not salvaged again.
    let clock = Clock::virtual_clock();
    let third = daemon::record(
        &config(),
        rig(&clock, vec![Counting::new(1)]),
        RecordOptions {
            file_name: Some("third.mcap".into()),
            ..options(dir.path(), 100)
        },
    )
    .unwrap();
    assert!(third.recovered.is_empty());
}

#[test]
fn the_stream_carries_snapshots_and_ends_with_the_summary() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("sock").join("record.sock");
    let clock = Clock::virtual_clock();
    // A source that holds the first tick until a watcher is connected, so none is missed.
    struct WaitForWatcher {
        inner: Counting,
        socket: std::path::PathBuf,
        client: std::sync::mpsc::SyncSender<StreamClient>,
        connected: bool,
    }
    impl Source for WaitForWatcher {
        fn name(&self) -> &str {
            "wait"
        }
        fn poll(&mut self, tick: &Tick, out: &mut Vec<Sample>) -> Result<(), SourceError> {
            if !self.connected {
                let c = StreamClient::connect(&self.socket).unwrap();
                self.client.send(c).unwrap();
                // No wait for the server thread: a client connected before a message is
                // published gets it.
                self.connected = true;
            }
            self.inner.poll(tick, out)
        }
        fn samples_per_tick(&self) -> u32 {
            1
        }
    }
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    let source = WaitForWatcher {
        inner: Counting::new(1),
        socket: socket.clone(),
        client: tx,
        connected: false,
    };
    let watcher = std::thread::spawn(move || {
        let mut client: StreamClient = rx.recv().unwrap();
        let mut snapshots = Vec::new();
        let mut end = None;
        while let Some(m) = client.next_message() {
            match m.unwrap() {
                Message::Snapshot(s) => snapshots.push(s),
                Message::End { summary } => end = Some(summary),
            }
        }
        (snapshots, end)
    });
    let summary = daemon::record(
        &config(),
        Rig {
            clock: clock.clone(),
            sources: vec![RigSource {
                source: Box::new(source),
                drives: None,
            }],
        },
        RecordOptions {
            stream: true,
            socket: Some(socket.clone()),
            // Rotating halfway: the snapshots follow the recording onto its second file.
            rotate_every: Some(Duration::from_millis(500)),
            ..options(dir.path(), 1000)
        },
    )
    .unwrap();
    let (snapshots, end) = watcher.join().unwrap();
    let first = dir.path().join("run.mcap").display().to_string();
    let second = dir.path().join("run-001.mcap").display().to_string();
    // Tick k is at (k + 1) × 5 ms: the files start at ticks 0, 99 (500 ms) and 199 (1000 ms).
    assert_eq!(summary.files.len(), 3);
    assert_eq!(snapshots[0].file, first);
    assert_eq!(snapshots.last().unwrap().file, second);
    // The last snapshot (tick 180) is on the second file; once there, never back.
    let switch = snapshots.iter().position(|s| s.file == second).unwrap();
    assert!(snapshots[switch..].iter().all(|s| s.file == second));
    assert!(snapshots[..switch].iter().all(|s| s.file == first));
    assert_eq!(end, Some(summary.to_string()));
    // Ten snapshots a second: ticks 0, 20, ..., 180, the first one published after the watcher
    // connected; a queue of 64 drops none of them.
    let ticks: Vec<u64> = snapshots.iter().map(|s| s.tick).collect();
    assert_eq!(ticks, (0..10).map(|k| k * 20).collect::<Vec<_>>());
    let s = snapshots.last().unwrap();
    assert_eq!(s.tick, 180);
    assert_eq!(s.wheels.len(), 2);
    assert_eq!((s.wheels[0].n, s.wheels[0].raw), (1, 180));
    assert_eq!(s.wheels[0].current_a, 0.18);
    // Wheel 2 has no source here: it reads zero.
    assert_eq!((s.wheels[1].n, s.wheels[1].current_a), (2, 0.0));
    assert_eq!(s.samples, 181);
    // The energy so far: 12 V × 5 ms × Σ k/1000 A over ticks 0..=180 = 0.06 J × 16.29.
    assert_eq!(s.supply_v, Some(12.0));
    let expected_j = 12.0 * 0.005 * (0..=180).map(|k| k as f64 / 1000.0).sum::<f64>();
    assert!((s.wheels[0].energy_j.unwrap() - expected_j).abs() < 1e-9);
    assert_eq!(s.wheels[1].energy_j, Some(0.0));
    // No model here: no simulated current, nothing paired.
    assert!(s
        .wheels
        .iter()
        .all(|w| w.simulated_a.is_none() && w.paired_energy_j.is_none()));
    assert!(!socket.exists(), "the socket is removed at the end");
}

#[test]
fn virtual_time_without_a_duration_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let err = daemon::record(
        &config(),
        rig(&clock, vec![Counting::new(1)]),
        RecordOptions {
            duration: None,
            ..options(dir.path(), 0)
        },
    )
    .err()
    .unwrap();
    assert!(matches!(err, DaemonError::VirtualTimeNeedsDuration));
}

const SENSORS_ONLY: &str = r#"[rig]
name = "bench: sensors only"
period_ms = 5
supply_v = 11.1

[[ads1115]]
name = "adc0"
bus = "mock"
address = 0x48

[[wheel]]
n = 1
current = { source = "acs712", adc = "adc0", input = "A0" }

[[wheel]]
n = 2
current = { source = "acs712", adc = "adc0", input = "A1-A3", gain = 1.5, offset_a = -0.2 }

[[wheel]]
n = 3
current = { source = "ina219", bus = "mock", address = 0x41, shunt_ohm = 0.1 }
"#;

#[test]
fn a_sensor_only_rig_on_the_mock_bus_records_the_known_test_current() {
    use rig_daq::daemon::mock::test_current_a;
    let config = RigConfig::parse(SENSORS_ONLY, Path::new("bench.toml")).unwrap();
    assert!(config.wheels.iter().all(|w| w.module.is_none()));
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let rig = daemon::open_rig(&config, clock.clone()).unwrap();
    let summary = daemon::record(&config, rig, options(dir.path(), 2000)).unwrap();
    // 400 ticks × (2 ADS1115 currents + INA219 current and bus voltage); nothing commanded.
    assert_eq!(summary.samples, 400 * 4);
    assert_eq!(summary.drops.total(), 0);
    let rec = reader::read(&summary.files[0]).unwrap();
    assert!(!rec.topic_counts.keys().any(|t| t.ends_with("/command")));
    for (n, gain, offset_a) in [(1u8, 1.0, 0.0), (2, 1.5, -0.2), (3, 1.0, 0.0)] {
        let currents: Vec<&Sample> = rec.samples_of(Topic::new(n, Quantity::Current)).collect();
        assert_eq!(currents.len(), 400, "wheel {n}");
        for s in currents {
            let truth = gain * test_current_a(u32::from(n), s.host_time.as_secs_f64()) + offset_a;
            // Within a few codes: the test current moves ≤ 1.9 mA/ms during a conversion.
            assert!(
                (s.value - truth).abs() < 0.005,
                "wheel {n} tick {}: {} vs {truth}",
                s.tick,
                s.value
            );
        }
    }
    let volts: Vec<f64> = rec
        .samples_of(Topic::new(3, Quantity::BusVoltage))
        .map(|s| s.value)
        .collect();
    assert_eq!(volts.len(), 400);
    // 11.1 V in 4 mV steps.
    assert!(
        volts.iter().all(|&v| (v - 11.1).abs() < 0.002),
        "{}",
        volts[0]
    );
}

#[test]
fn a_stream_that_cannot_be_served_does_not_stop_the_recording() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let open = dir.path().join("open");
    std::fs::create_dir(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o755)).unwrap();
    let clock = Clock::virtual_clock();
    let summary = daemon::record(
        &config(),
        rig(&clock, vec![Counting::new(1)]),
        RecordOptions {
            stream: true,
            socket: Some(open.join("record.sock")),
            ..options(dir.path(), 100)
        },
    )
    .unwrap();
    assert_eq!(summary.samples, 40);
    assert!(!open.join("record.sock").exists());
}

#[test]
fn sigint_and_sigterm_raise_the_stop_flag_instead_of_killing() {
    use rig_daq::daemon::SignalGuard;
    for signal in [libc::SIGINT, libc::SIGTERM] {
        let flag = StopFlag::new();
        let guard = SignalGuard::install(flag.clone()).unwrap();
        // SAFETY: raise(3) with a valid signal number; the guard's handler is installed.
        assert_eq!(unsafe { libc::raise(signal) }, 0);
        let start = std::time::Instant::now();
        while !flag.is_raised() && start.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(flag.signal(), Some(signal));
        drop(guard);
    }
}

/// A device that hangs the tick thread: it answers until tick `hang_at`, then blocks in its
/// poll until the test lets it go.
struct Hanging {
    inner: Counting,
    hang_at: u64,
    release: std::sync::mpsc::Receiver<()>,
}

impl Source for Hanging {
    fn name(&self) -> &str {
        "hanging"
    }
    fn poll(&mut self, tick: &Tick, out: &mut Vec<Sample>) -> Result<(), SourceError> {
        if tick.index == self.hang_at {
            let _ = self.release.recv();
        }
        self.inner.poll(tick, out)
    }
    fn samples_per_tick(&self) -> u32 {
        1
    }
}

/// The samples a SIGKILL now would leave of `path`: recovered from a copy as it is on disk.
fn on_disk(path: &Path, dir: &Path) -> Vec<Sample> {
    let copy = dir.join("copy.mcap");
    let out = dir.join("copy.recovered.mcap");
    let _ = std::fs::remove_file(&out);
    if std::fs::copy(path, &copy).is_err() {
        return Vec::new();
    }
    match rig_daq::recover::recover(&copy, Some(&out)) {
        Ok(_) => reader::read(&out).map(|r| r.samples).unwrap_or_default(),
        Err(_) => Vec::new(),
    }
}

#[test]
fn a_hung_device_does_not_keep_the_last_samples_off_the_disk() {
    let dir = tempfile::tempdir().unwrap();
    let scratch = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let clock = Clock::monotonic();
    let (release, rx) = std::sync::mpsc::channel();
    // Tick 20 is 100 ms in, before the recorder's first flush at 250 ms: without a flush of its
    // own, ticks 0..20 would stay in memory for as long as the device hangs.
    let hang_at = 20;
    let source = Hanging {
        inner: Counting::new(1),
        hang_at,
        release: rx,
    };
    let rig = Rig {
        clock: clock.clone(),
        sources: vec![RigSource {
            source: Box::new(source),
            drives: None,
        }],
    };
    let recording = std::thread::spawn(move || {
        daemon::record(
            &config(),
            rig,
            RecordOptions {
                virtual_time: Some(false),
                clock_epoch_unix_ns: None,
                ..options(dir.path(), 400)
            },
        )
        .map(|summary| (summary, dir))
    });
    // No timing asserted: wait (20 s at most) until a kill would keep every tick before the
    // hang, while the tick thread is still stuck in the device's poll.
    let mut kept = Vec::new();
    for _ in 0..4000 {
        kept = on_disk(&path, scratch.path());
        if kept.len() as u64 >= hang_at {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let ticks: Vec<u64> = kept.iter().map(|s| s.tick).collect();
    release.send(()).unwrap();
    assert_eq!(ticks, (0..hang_at).collect::<Vec<_>>());
    let (summary, _dir) = recording.join().unwrap().unwrap();
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    // The hang was counted as missed ticks, and the ticks after it were recorded.
    assert!(summary.drops.missed_ticks > 0, "{summary}");
    assert!(rec.samples.iter().any(|s| s.tick > hang_at), "{summary}");
}

#[test]
fn a_sensor_that_stops_answering_stops_every_motor_when_faults_stop_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let mut quiet = Counting::new(2);
    quiet.silent_from = Some(100);
    let mut options = options(dir.path(), 2000);
    options.stop_on_fault = true;
    let summary = daemon::record(
        &config(),
        rig(&clock, vec![Counting::new(1), quiet]),
        options,
    )
    .unwrap();
    // Its last current was at tick 99; 20 ticks without one is tick 119, the last tick run.
    assert_eq!(
        summary.stop,
        daemon::StopCause::SensorSilent {
            wheel: 2,
            ticks: 20
        }
    );
    assert_eq!(summary.ticks, 120);
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    let stop = rec.events.iter().find(|e| e.kind == "stop").unwrap();
    assert_eq!(stop.tick, 119);
    assert!(
        stop.text.contains("wheel 2 gave nothing for 20 ticks"),
        "{}",
        stop.text
    );
    // Recordings without stop_on_fault count the loss and go on.
    let dir = tempfile::tempdir().unwrap();
    let mut quiet = Counting::new(2);
    quiet.silent_from = Some(100);
    let summary = daemon::record(
        &config(),
        rig(&clock, vec![Counting::new(1), quiet]),
        self::options(dir.path(), 1000),
    )
    .unwrap();
    assert_eq!(
        (summary.stop.clone(), summary.ticks),
        (daemon::StopCause::Duration, 200)
    );
}

#[test]
fn a_device_fault_stops_a_stop_on_fault_run_in_its_tick_and_is_an_event_otherwise() {
    let run = |stop_on_fault: bool| {
        let dir = tempfile::tempdir().unwrap();
        let clock = Clock::virtual_clock();
        let mut faulty = Counting::new(2);
        faulty.fault_at = Some(60);
        let mut options = options(dir.path(), 1000);
        options.stop_on_fault = stop_on_fault;
        let summary = daemon::record(
            &config(),
            rig(&clock, vec![Counting::new(1), faulty]),
            options,
        )
        .unwrap();
        let rec = reader::read(&summary.files[0]).unwrap();
        assert_eq!(rec.end, End::Finished);
        let faults: Vec<_> = rec
            .events
            .iter()
            .filter(|e| e.kind == "device_fault")
            .map(|e| (e.tick, e.text.clone()))
            .collect();
        (summary, rec, faults, dir)
    };
    // stop_on_fault (HIL runs): the run stops in the fault's tick, every motor with it.
    let (summary, rec, faults, _dir) = run(true);
    assert_eq!(
        summary.stop,
        daemon::StopCause::DeviceFault {
            device: "counting".into(),
            detail: "FAULT OVERCURRENT (detail 3)".into()
        }
    );
    assert!(summary.stop.is_fault());
    assert_eq!(summary.ticks, 61);
    assert_eq!(
        faults,
        [(
            60,
            "counting: FAULT OVERCURRENT (detail 3) (tick 60)".to_string()
        )]
    );
    let stop = rec.events.iter().find(|e| e.kind == "stop").unwrap();
    assert_eq!(stop.tick, 60);
    assert_eq!(
        stop.text,
        "counting reported a fault: FAULT OVERCURRENT (detail 3)"
    );
    // A recording notes it and goes on.
    let (summary, _, faults, _dir) = run(false);
    assert_eq!(
        (summary.stop, summary.ticks),
        (daemon::StopCause::Duration, 200)
    );
    assert_eq!(faults.len(), 1);
    assert_eq!(faults[0].0, 60);
}

#[test]
fn an_unplugged_module_stops_every_motor_in_the_same_tick() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let mut gone = Counting::new(1);
    gone.unplugged_at = Some(50);
    let mut options = options(dir.path(), 2000);
    options.stop_on_fault = true;
    let summary = daemon::record(
        &config(),
        rig(&clock, vec![gone, Counting::new(2)]),
        options,
    )
    .unwrap();
    let daemon::StopCause::LinkLost { module, detail } = &summary.stop else {
        panic!("{:?}", summary.stop)
    };
    assert_eq!((module.as_str(), summary.ticks), ("counting", 51));
    assert!(detail.contains("broken pipe"), "{detail}");
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    // Tick 50's commands went out (wheel 2's reached it), then nothing was polled: no current
    // of tick 50, and the stop event at tick 50.
    let last = |q| {
        rec.samples_of(Topic::new(2, q))
            .map(|s: &Sample| s.tick)
            .max()
            .unwrap()
    };
    assert_eq!((last(Quantity::Command), last(Quantity::Current)), (50, 49));
    let stop = rec.events.iter().find(|e| e.kind == "stop").unwrap();
    assert_eq!(stop.tick, 50);
    assert!(
        stop.text.starts_with("link to module counting lost"),
        "{}",
        stop.text
    );
}

/// The numbers after `before` in `line`, up to the next space or `)`: `"spin 12 µs"` → 12.
fn number_after(line: &str, before: &str) -> f64 {
    let at = line
        .find(before)
        .unwrap_or_else(|| panic!("{before:?} in {line}"))
        + before.len();
    let text: String = line[at..]
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    text.parse()
        .unwrap_or_else(|_| panic!("a number after {before:?} in {line}"))
}

/// On the real clock: the summary line gives the tick's CPU cost (work, spin, thread CPU)
/// beside its lateness, the same figures as the file's last `/daq/timing` record.
fn tick_cost_on_the_real_clock(wait: rig_daq::scheduler::Wait) -> (String, f64, f64) {
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::monotonic();
    let summary = daemon::record(
        &config(),
        rig(&clock, vec![Counting::new(1), Counting::new(2)]),
        RecordOptions {
            wait,
            ..options(dir.path(), 500)
        },
    )
    .unwrap();
    let line = summary.to_string();
    let rec = reader::read(&summary.files[0]).unwrap();
    let last = rec.timing.last().unwrap();
    let t = &summary.timing;
    assert_eq!(last.ticks, t.ticks);
    // The file holds what the summary was made from.
    assert_eq!(last.work_mean_us, t.work_mean.as_secs_f64() * 1e6);
    assert_eq!(last.work_p99_us, t.work_p99.as_secs_f64() * 1e6);
    assert_eq!(last.spin_us_per_tick, t.spin_per_tick().as_secs_f64() * 1e6);
    assert_eq!(last.spin_now_us, t.spin_now.as_secs_f64() * 1e6);
    // The spin's share of a core is the spin per tick over the period.
    let share = last.spin_us_per_tick / last.period_us;
    assert!((last.spin_fraction - share).abs() < 1e-6 * share.max(1.0));
    // And the line prints them, rounded as it prints them.
    let shown = |x: f64| format!("{x:.0}").parse::<f64>().unwrap();
    assert_eq!(
        number_after(&line, "tick work mean "),
        shown(last.work_mean_us)
    );
    assert_eq!(number_after(&line, " µs p99 "), shown(last.work_p99_us));
    assert_eq!(number_after(&line, ", spin "), shown(last.spin_us_per_tick));
    assert_eq!(number_after(&line, " µs a tick ("), {
        let pct = 100.0 * last.spin_fraction;
        format!("{pct:.1}").parse::<f64>().unwrap()
    });
    assert_eq!(number_after(&line, "now "), shown(last.spin_now_us));
    // Lateness first, the cost beside it.
    let lateness = line.find("lateness p99").unwrap();
    assert!(line.find("tick work mean").unwrap() > lateness, "{line}");
    assert!(line.contains(", CPU "), "{line}");
    (line, last.spin_us_per_tick, last.work_mean_us)
}

#[test]
fn the_summary_gives_the_ticks_cpu_cost_as_the_file_does() {
    use rig_daq::scheduler::Wait;
    // Adaptive: never more spin per tick than its 2 ms ceiling; the work was measured.
    let (line, spin_us, work_us) = tick_cost_on_the_real_clock(Wait::default());
    assert!(spin_us <= 2_000.0, "{line}");
    assert!(work_us > 0.0, "{line}");
    // Plain sleep spins nothing, exactly.
    let (line, spin_us, _) = tick_cost_on_the_real_clock(Wait::Sleep);
    assert_eq!(spin_us, 0.0, "{line}");
    assert!(
        line.contains(", spin 0 µs a tick (0.0 % of a core, now 0 µs)"),
        "{line}"
    );
    // A fixed spin reports itself as the spin now.
    let fixed = Wait::FixedSpin(Duration::from_micros(300));
    let (line, _, _) = tick_cost_on_the_real_clock(fixed);
    assert!(line.contains("now 300 µs)"), "{line}");
}

#[test]
fn a_loop_opened_without_output_reads_every_tick_and_touches_no_folder() {
    let dir = tempfile::tempdir().unwrap();
    // An unfinished file an output-less loop must leave alone, and a folder it must not make.
    let unfinished = dir.path().join("killed.mcap");
    std::fs::write(&unfinished, b"\x89MCAP0\r\n").unwrap();
    let never_made = dir.path().join("not-made");
    for out in [dir.path(), never_made.as_path()] {
        let clock = Clock::virtual_clock();
        let mut tick_loop = daemon::TickLoop::open(
            &config(),
            rig(&clock, vec![Counting::new(1), Counting::new(2)]),
            RecordOptions {
                no_output: true,
                ..options(out, 100)
            },
        )
        .unwrap();
        let mut commander =
            rig_daq::command::ProfileCommander::new(rig_daq::config::CommandProfile::None).unwrap();
        let mut ticks = 0u64;
        while tick_loop.tick(&mut commander) == daemon::TickOutcome::Continue {
            // Every tick's current is there to read, from both sources.
            let latest = tick_loop.latest();
            assert_eq!(latest[0].map(|s| s.tick), Some(ticks));
            assert_eq!(latest[1].map(|s| s.value), Some(ticks as f64 / 1000.0));
            ticks += 1;
        }
        assert_eq!(ticks, 20);
        assert!(!tick_loop.is_recording());
        if out == dir.path() {
            // A recording made for it is handed back, not taken.
            let recording = tick_loop
                .recording_maker()
                .create(Some("offered.mcap"), &[], &[])
                .unwrap();
            let back = tick_loop.attach_recording(recording).unwrap_err();
            back.finish().unwrap();
            assert!(!tick_loop.is_recording());
        }
        let summary = tick_loop.finish().unwrap();
        assert_eq!(summary.ticks, 20);
        assert!(summary.files.is_empty(), "{:?}", summary.files);
        assert!(summary.recovered.is_empty());
    }
    assert!(!never_made.exists());
    assert!(unfinished.exists(), "the unfinished file was salvaged");
}
