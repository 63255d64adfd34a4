//! Hostile wires under `rig record`'s tick loop, on real pseudo-terminals: a drive module that
//! sends seconds of random bytes instead of its frames, and one that floods the port with valid
//! frames as fast as the PTY takes them. The tick keeps running (missed ticks and lateness are
//! printed; the bounds are what a shared 2-core machine allows), the link resynchronises on the
//! first frame after the noise, the faults are counted in the link's counters and in the file,
//! and a second module on a clean wire loses nothing.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use rig_clock::Clock;
use rig_daq::config::RigConfig;
use rig_daq::daemon::{self, RecordOptions, RecordSummary};
use rig_daq::reader::{self, End, Recording};
use rig_daq::recorder::schema::LinkHealth;
use rig_daq::sample::{Quantity, Sample, Topic};
use rig_drivers::mock::module::serve::{serve_serial, Pty, ServeStats};
use rig_drivers::mock::module::{MockModule, ModuleConfig};

/// A mock module served on a PTY of its own until stopped.
struct Served {
    path: String,
    stop: Arc<AtomicBool>,
    thread: JoinHandle<ServeStats>,
}

fn serve(config: ModuleConfig, clock: &Clock) -> Served {
    let mut pty = Pty::open().expect("a pseudo-terminal");
    let path = pty.path.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let thread = {
        let (clock, stop) = (clock.clone(), Arc::clone(&stop));
        std::thread::spawn(move || {
            let mut module = MockModule::new(config, clock.clone()).unwrap();
            serve_serial(&mut module, &mut pty.master, &clock, &stop).unwrap()
        })
    };
    Served { path, stop, thread }
}

impl Served {
    fn finish(self) -> ServeStats {
        self.stop.store(true, Ordering::Release);
        self.thread.join().unwrap()
    }
}

/// Modules `m1`, `m2`, … (ids 1, 2, …) on `ports`, one wheel each.
fn config(ports: &[&str]) -> RigConfig {
    let mut text = String::from(
        "[rig]\nperiod_ms = 5\nsupply_v = 12\n[command]\nprofile = \"constant\"\nduty = 0.3\n",
    );
    for (i, port) in ports.iter().enumerate() {
        let n = i + 1;
        text += &format!(
            "[[module]]\nname = \"m{n}\"\nkind = \"serial\"\nid = {n}\nport = \"{port}\"\n\
             [[wheel]]\nn = {n}\nmodule = \"m{n}\"\ncurrent = {{ source = \"module\" }}\n"
        );
    }
    RigConfig::parse(&text, Path::new("wire_faults.toml")).unwrap()
}

fn module_config(id: u8) -> ModuleConfig {
    ModuleConfig {
        id,
        seed: u64::from(id),
        ..ModuleConfig::default()
    }
}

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

fn currents(rec: &Recording, wheel: u8) -> Vec<&Sample> {
    rec.samples_of(Topic::new(wheel, Quantity::Current))
        .collect()
}

fn last_health(rec: &Recording, module: &str) -> LinkHealth {
    rec.health
        .iter()
        .rev()
        .find(|(m, _)| m == module)
        .map(|(_, h)| h.health)
        .unwrap_or_else(|| panic!("no /link/{module}/health"))
}

/// Every sample of the module's sequence, 5000 µs apart on its clock.
fn contiguous(samples: &[&Sample]) {
    for pair in samples.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        assert_eq!(b.sequence, a.sequence.map(|q| q + 1), "{a:?} then {b:?}");
        assert_eq!(
            b.device_time_us,
            a.device_time_us.map(|t| t + 5000),
            "{a:?} then {b:?}"
        );
    }
}

fn timing_line(summary: &RecordSummary) -> String {
    let t = &summary.timing;
    format!(
        "{} ticks, {} executed, {} missed in {} gaps, lateness p50 {:?} p99 {:?} max {:?}",
        summary.ticks, t.ticks, t.missed, t.gaps, t.lateness_p50, t.lateness_p99, t.lateness_max
    )
}

#[test]
fn two_seconds_of_line_noise_are_skipped_counted_and_the_first_frame_after_them_is_decoded() {
    let clock = Clock::monotonic();
    let dir = tempfile::tempdir().unwrap();
    // m1: 2 s of random bytes at 115 200 baud from 0.5 s after its stream started.
    let noisy = serve(
        ModuleConfig {
            garbage_after_ms: 500,
            garbage_ms: 2000,
            ..module_config(1)
        },
        &clock,
    );
    let clean = serve(module_config(2), &clock);
    let config = config(&[&noisy.path, &clean.path]);
    let summary = record(&config, &clock, dir.path(), Duration::from_millis(3500));
    let (noisy, clean) = (noisy.finish(), clean.finish());
    eprintln!("{}", timing_line(&summary));
    eprintln!("noisy module: {noisy:?}");
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);

    // The tick ran through it all: every tick of 3.5 s handed out, few skipped.
    assert_eq!(summary.ticks, 700, "{summary}");
    assert!(summary.timing.missed < 100, "{}", timing_line(&summary));

    // About 2 s of a 115 200-baud wire's worth of noise went out, in place of about 400
    // samples.
    assert!(
        (20_000..=24_000).contains(&noisy.garbage_bytes),
        "{noisy:?}"
    );
    assert!((390..=410).contains(&noisy.samples_garbled), "{noisy:?}");

    // The first frame after the noise ran into its last byte (not a 0x00) and was decoded:
    // the current with its sequence number is in the file, and from there on none is missing.
    let first = noisy
        .first_seq_after_garbage
        .expect("a sample after the noise");
    let m1 = currents(&rec, 1);
    let at = m1
        .iter()
        .position(|s| s.sequence == Some(u64::from(first)))
        .unwrap_or_else(|| panic!("seq {first} (the first after the noise) not recorded"));
    contiguous(&m1[at..]);
    // Before it, the gap is exactly the samples the noise replaced.
    assert_eq!(
        m1[at].sequence.unwrap() - m1[at - 1].sequence.unwrap() - 1,
        noisy.samples_garbled,
        "{:?} then {:?}",
        m1[at - 1],
        m1[at]
    );
    contiguous(&m1[..at]);

    // Counted in the file: every noise byte other than 0x00 skipped (a 0x00 only ends a run),
    // the samples it replaced lost, no frame decoded out of the noise.
    let h1 = last_health(&rec, "m1");
    assert_eq!(h1.resync_bytes, noisy.garbage_nonzero_bytes, "{h1:?}");
    assert_eq!(h1.dropped, noisy.samples_garbled, "{h1:?}");
    assert_eq!(
        summary.drops.sequence_gaps, noisy.samples_garbled,
        "{summary}"
    );

    // The other module, on its own wire, lost nothing.
    let m2 = currents(&rec, 2);
    assert!(m2.len() > 600, "{}", m2.len());
    contiguous(&m2);
    let h2 = last_health(&rec, "m2");
    assert_eq!((h2.dropped, h2.resync_bytes, h2.crc_errors), (0, 0, 0));
    assert_eq!(clean.garbage_bytes, 0);
}

#[test]
fn a_flood_of_frames_at_the_ptys_full_speed_is_counted_and_the_tick_runs_through_it() {
    let clock = Clock::monotonic();
    let dir = tempfile::tempdir().unwrap();
    // m1: 1.5 s of HEARTBEATs as fast as the PTY takes them, from 0.5 s after its stream
    // started, between its own frames.
    let flooding = serve(
        ModuleConfig {
            flood_after_ms: 500,
            flood_ms: 1500,
            ..module_config(1)
        },
        &clock,
    );
    let clean = serve(module_config(2), &clock);
    let config = config(&[&flooding.path, &clean.path]);
    let summary = record(&config, &clock, dir.path(), Duration::from_secs(3));
    let (flooding, clean) = (flooding.finish(), clean.finish());
    eprintln!("{}", timing_line(&summary));
    eprintln!("flooding module: {flooding:?}");
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    let h1 = last_health(&rec, "m1");
    eprintln!("m1 health: {h1:?}");

    assert_eq!(summary.ticks, 600, "{summary}");
    assert!(summary.timing.missed < 100, "{}", timing_line(&summary));

    // Far more frames than the module's own: the flood ran.
    assert!(flooding.flood_frames > 100_000, "{flooding:?}");
    // Every flood frame crossed the wire whole and was decoded and counted (the module's own
    // last frames, after the host's last health record, may not be).
    assert!(
        (flooding.flood_frames..=flooding.flood_frames + flooding.frames_sent).contains(&h1.frames),
        "{h1:?} against {flooding:?}"
    );
    assert_eq!((h1.resync_bytes, h1.crc_errors), (0, 0), "{h1:?}");

    // The flood is of HEARTBEATs, a host → module type: the link's reader sets each aside
    // (counted) before its queue, so the module's own samples are never crowded out.
    assert!(
        h1.wrong_direction >= flooding.flood_frames && h1.wrong_direction <= h1.frames,
        "{h1:?} against {flooding:?}"
    );
    assert_eq!(h1.queue_full, 0, "{h1:?}");
    let m1 = currents(&rec, 1);
    eprintln!("m1: {} currents", m1.len());
    contiguous(&m1);
    assert_eq!(h1.dropped, 0, "{h1:?}");
    assert!(m1.len() > 500, "{}", m1.len());
    let m2 = currents(&rec, 2);
    contiguous(&m2);
    assert!(m2.len() > 500, "{}", m2.len());
    let h2 = last_health(&rec, "m2");
    assert_eq!((h2.dropped, h2.resync_bytes), (0, 0));
    assert_eq!(clean.flood_frames, 0);
}
