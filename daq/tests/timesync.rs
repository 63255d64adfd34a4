//! Time sync end to end: the daemon on the virtual clock runs `TIME_SYNC` with mock modules whose
//! clocks drift, records `/link/<module>/clock`, and the file holds their drift and offset.

use std::path::Path;
use std::time::Duration;

use rig_clock::Clock;
use rig_daq::calibration::Calibration;
use rig_daq::config::RigConfig;
use rig_daq::daemon::{self, RecordOptions};
use rig_daq::reader::{self, End};
use rig_daq::scheduler::Tick;
use rig_daq::source::{ModuleChannel, ModuleSource, Source};
use rig_drivers::acs712::{Acs712, Variant};
use rig_drivers::link::{encode, Message, MAX_WIRE};
use rig_drivers::mock::module::serve::ModuleLink;
use rig_drivers::mock::module::{MockModule, ModuleConfig};

const CONFIG: &str = r#"[rig]
name = "timesync rig"
configuration = "diff2"
period_ms = 5
supply_v = 12.0

[command]
profile = "constant"
duty = 0.5

[[module]]
name = "left"
kind = "mock"
id = 1
drift_ppm = 40.0

[[module]]
name = "right"
kind = "mock"
id = 2
drift_ppm = -25.0

[[wheel]]
n = 1
module = "left"
current = { source = "module" }

[[wheel]]
n = 2
module = "right"
current = { source = "module" }
"#;

#[test]
fn the_recording_holds_each_module_clock_drift_and_offset() {
    let config = RigConfig::parse(CONFIG, Path::new("rig.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let rig = daemon::open_rig(&config, clock.clone()).unwrap();
    let summary = daemon::record(
        &config,
        rig,
        RecordOptions {
            duration: Some(Duration::from_secs(30)),
            out_dir: Some(dir.path().to_path_buf()),
            file_name: Some("run.mcap".into()),
            stream: false,
            ..RecordOptions::default()
        },
    )
    .unwrap();
    assert_eq!(summary.drops.total(), 0);
    let line = summary.to_string();
    assert!(
        line.contains("; module clocks left +40.0 ppm, right -25.0 ppm; file "),
        "{line}"
    );
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    // One a second, the last one at the last tick written once (it was twice: the last tick's
    // own statistics and the closing ones, with the same tick).
    assert_eq!(rec.topic_counts["/link/left/clock"], 30);
    assert_eq!(rec.topic_counts["/link/right/clock"], 30);
    let mut ticks: Vec<u64> = rec
        .clock
        .iter()
        .filter(|(m, _)| m == "left")
        .map(|(_, c)| c.tick)
        .collect();
    assert_eq!(ticks.last(), Some(&5999));
    ticks.dedup();
    assert_eq!(ticks.len(), 30, "{ticks:?}");

    // The daemon's mock modules keep the mock's default clock offset (its module clock at host
    // time zero); only the drift is configured.
    let mock = ModuleConfig::default();
    let true_offset_us = mock.clock_offset_us as f64;
    // The TIME_SYNC leaves first in its tick and the module reads its clock when the frame is
    // in, one frame's wire time later; the reply is stamped when its last byte arrives, one
    // reply's wire time after that (not when the next tick's poll reads it, a period after the
    // send). The midpoint is half the round trip after the send, so the fitted offset is off
    // by (1 + drift) × (round trip / 2 − wire time): what two-way sync cannot see.
    let mut wire = [0u8; MAX_WIRE];
    let n = encode(&Message::TimeSync { token: 0 }, 1, &mut wire).unwrap();
    let to_module_us = mock.wire_time(n).as_secs_f64() * 1e6;
    let reply = Message::TimeSyncReply {
        token: 0,
        module_time_us: 0,
    };
    let n = encode(&reply, 1, &mut wire).unwrap();
    let rtt_us = (to_module_us + mock.wire_time(n).as_secs_f64() * 1e6).round() as u64;
    for (module, drift_ppm) in [("left", 40.0), ("right", -25.0)] {
        let last = &rec.clock.iter().rev().find(|(m, _)| m == module).unwrap().1;
        assert_eq!(last.tick, 5999, "{module}");
        assert!(
            last.rtt_min_us.abs_diff(rtt_us) <= 1,
            "{module}: {} µs",
            last.rtt_min_us
        );
        assert!(
            last.rtt_p50_us.abs_diff(rtt_us) <= 1,
            "{module}: {} µs",
            last.rtt_p50_us
        );
        // 4 at the start, then one every 20 ticks (20, 40, …, 5980): 303, of which the
        // estimate keeps the last 256.
        assert_eq!(last.samples, 256, "{module}");
        assert!(
            (last.drift_ppm - drift_ppm).abs() < 0.05,
            "{module}: {} ppm",
            last.drift_ppm
        );
        let k = 1.0 + drift_ppm * 1e-6;
        let expected_us = true_offset_us - k * (last.rtt_min_us as f64 / 2.0 - to_module_us);
        assert!(
            (last.offset_us - expected_us).abs() < 2.0,
            "{module}: {} µs, expected {expected_us}",
            last.offset_us
        );
        // The bound any NTP-style estimate has: within half the fastest round trip.
        assert!((last.offset_us - true_offset_us).abs() <= last.rtt_min_us as f64 / 2.0);
    }
    // The first record, a second in: the start burst and ticks 20 … 180, 0.9 s, a drift already.
    let first = &rec.clock.iter().find(|(m, _)| m == "left").unwrap().1;
    assert_eq!((first.tick, first.samples), (199, 13));
    assert!((first.drift_ppm - 40.0).abs() < 1.0, "{first:?}");
}

/// A module source on an in-process mock link, ticked `ticks` times 5 ms apart.
fn run_source(ticks: u64, mute: bool) -> ModuleSource<ModuleLink> {
    let clock = Clock::virtual_clock();
    let module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
    let channels = vec![ModuleChannel {
        wheel: 1,
        channel: 0,
        calibration: Calibration::IDENTITY,
        acs712: Acs712::new(Variant::A05B, 5.0),
    }];
    let link = ModuleLink::new(module, clock.clone());
    let mut source = ModuleSource::open("m1", 1, link, clock.clone(), channels).unwrap();
    source.link_mut().mute = mute;
    let start = clock.now();
    let mut out = Vec::new();
    for index in 0..ticks {
        let deadline = start + Duration::from_millis(5 * (index + 1));
        clock.sleep_until(deadline);
        let tick = Tick {
            index,
            deadline,
            lateness: Duration::ZERO,
            missed_before: 0,
        };
        source
            .command(&tick, rig_daq::command::WheelCommand::Duty(0.2))
            .unwrap();
        source.poll(&tick, &mut out).unwrap();
    }
    source
}

#[test]
fn the_start_burst_gives_an_offset_within_a_tick() {
    let source = run_source(10, false);
    let e = source.clock_estimate().unwrap();
    // Ticks 0…3 sent a TIME_SYNC each, answered within the tick (two frames' wire time at
    // 115 200 baud: stamped on arrival, not when the next poll reads it); too close for a drift.
    assert_eq!(e.samples, 4);
    assert!(e.rtt_min_us < 2500 && e.rtt_p50_us < 2500, "{e:?}");
    assert_eq!(e.drift_ppm, 0.0);
    let truth_us = ModuleConfig::default().clock_offset_us as f64;
    assert!((e.offset_us - truth_us).abs() < 2500.0, "{e:?}");
    assert_eq!(source.health().unwrap().timeouts, 0);
}

#[test]
fn unanswered_time_syncs_are_counted_as_timeouts() {
    // 4 TIME_SYNCs at ticks 0…3; each is given up 100 ms later: the one of tick k at tick 20 + k.
    let source = run_source(22, true);
    assert_eq!(source.health().unwrap().timeouts, 2);
    let source = run_source(40, true);
    assert_eq!(source.health().unwrap().timeouts, 4);
    assert_eq!(source.clock_estimate(), None);
}

/// A commander that stalls the loop (moves the virtual clock on) at one tick, as a host that
/// stops the tick thread for a while, so the scheduler skips ticks after it.
struct StallAt {
    tick: u64,
    clock: Clock,
    stall: Duration,
}

impl rig_daq::command::Commander for StallAt {
    fn command(
        &mut self,
        tick: &rig_daq::command::TickContext,
        out: &mut [rig_daq::command::WheelCommand],
        _extra: &mut Vec<rig_daq::sample::Sample>,
    ) {
        out.fill(rig_daq::command::WheelCommand::Duty(0.5));
        if tick.index == self.tick {
            self.clock.advance(self.stall);
        }
    }
}

#[test]
fn the_closing_statistics_never_repeat_a_tick_the_statistics_had() {
    // Statistics go out at tick 199 (one a second); the loop then stalls 20 ms, the scheduler
    // hands out tick 203 (200…202 missed), which is past the 202-tick run: the run stops
    // without running it. The closing statistics include that wait, so they carry tick 203;
    // they once carried 199 again, the tick of the statistics just written.
    let config = RigConfig::parse(CONFIG, Path::new("rig.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let clock = Clock::virtual_clock();
    let rig = daemon::open_rig(&config, clock.clone()).unwrap();
    let mut commander = StallAt {
        tick: 199,
        clock: clock.clone(),
        stall: Duration::from_millis(20),
    };
    let summary = daemon::record_with(
        &config,
        rig,
        RecordOptions {
            duration: Some(Duration::from_millis(1010)),
            out_dir: Some(dir.path().to_path_buf()),
            file_name: Some("run.mcap".into()),
            stream: false,
            ..RecordOptions::default()
        },
        &mut commander,
    )
    .unwrap();
    assert_eq!(summary.ticks, 200);
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    let timing: Vec<u64> = rec.timing.iter().map(|t| t.tick).collect();
    assert_eq!(timing, vec![199, 203]);
    for module in ["left", "right"] {
        let ticks: Vec<u64> = rec
            .clock
            .iter()
            .filter(|(m, _)| m == module)
            .map(|(_, c)| c.tick)
            .collect();
        assert_eq!(ticks, vec![199, 203], "{module}");
        let health: Vec<u64> = rec
            .health
            .iter()
            .filter(|(m, _)| m == module)
            .map(|(_, h)| h.tick)
            .collect();
        assert_eq!(health, vec![199, 203], "{module}");
    }
    // The file's last statistics are the summary's.
    let last = rec.timing.last().unwrap();
    assert_eq!(last.missed, summary.timing.missed);
    assert_eq!(summary.timing.missed, 3);
}
