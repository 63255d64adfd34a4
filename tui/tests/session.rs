//! A session on the mock rig in real time, driven as the keys drive it: a recording started
//! while the loop runs, the profile driven, a mark written and read back from the file at the
//! tick the screen was told, the recording stopped while the ticks go on, a mark refused when
//! nothing records, and the screen's updates carrying the measured currents, each at the time it
//! was taken.

use std::path::Path;
use std::time::{Duration, Instant};

use rig_clock::Clock;
use rig_daq::config::RigConfig;
use rig_daq::daemon::{self, RecordOptions};
use rig_daq::reader::{self, End};
use rig_daq::sample::Quantity;
use rig_hil::lockstep::OpenLoop;
use rig_tui::session::{Control, Session};
use rig_tui::update::Update;

/// Drain updates until one matches `f` (its value), at most 10 s; every update seen goes to `seen`.
fn wait_for<T>(s: &Session, seen: &mut Vec<Update>, mut f: impl FnMut(&Update) -> Option<T>) -> T {
    let start = Instant::now();
    let mut batch = Vec::new();
    loop {
        s.drain(&mut batch);
        for u in batch.drain(..) {
            let hit = f(&u);
            seen.push(u);
            if let Some(v) = hit {
                return v;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "not seen; saw {:?}",
            &seen[seen.len().saturating_sub(5)..]
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn note_number(u: &Update, prefix: &str) -> Option<u64> {
    match u {
        Update::Note(n) if n.starts_with(prefix) => n[prefix.len()..].trim().parse().ok(),
        _ => None,
    }
}

#[test]
fn marks_land_in_the_file_at_their_tick_and_recording_stops_while_the_loop_runs() {
    let config =
        RigConfig::parse(rig_tui::MOCK_CONFIG, Path::new("configs/mock-diff2.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let rig = daemon::open_rig(&config, Clock::monotonic()).unwrap();
    let session = Session::spawn(
        &config,
        rig,
        RecordOptions {
            out_dir: Some(dir.path().to_path_buf()),
            ..RecordOptions::default()
        },
        OpenLoop::for_config(&config).ok(),
    )
    .unwrap();
    let mut seen = Vec::new();
    // Idle: no file yet.
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
    let recording = session.maker().create(None, &[], &[]).unwrap();
    let path = recording.path().to_path_buf();
    assert!(session.send(Control::StartRecording(recording)));
    let first = wait_for(&session, &mut seen, |u| match u {
        Update::RecordingStarted { tick, .. } => Some(*tick),
        _ => None,
    });
    assert!(session.send(Control::Drive));
    std::thread::sleep(Duration::from_millis(400));
    assert!(session.send(Control::Mark));
    let mark_tick = wait_for(&session, &mut seen, |u| {
        note_number(u, "mark 1 written at tick")
    });
    assert!(mark_tick > first);
    assert!(session.send(Control::StopRecording));
    let finished = wait_for(&session, &mut seen, |u| match u {
        Update::RecordingFinished(r) => Some(r.clone()),
        _ => None,
    });
    assert!(
        finished
            .as_ref()
            .is_ok_and(|s| s.contains(&path.display().to_string())),
        "{finished:?}"
    );
    assert!(session.send(Control::Mark));
    wait_for(&session, &mut seen, |u| match u {
        Update::Note(n) if n.starts_with("mark 2 not written: not recording") => Some(()),
        _ => None,
    });
    // The ticks went on after the recording stopped: statuses later than the file's last tick.
    let rec = reader::read(&path).unwrap();
    let last_in_file = rec.samples.iter().map(|s| s.tick).max().unwrap();
    let later = wait_for(&session, &mut seen, |u| match u {
        Update::Status(s) if s.tick > last_in_file + 20 => Some(s.tick),
        _ => None,
    });
    assert!(later > last_in_file);
    let summary = session.join().unwrap();
    // Idle at the end: the loop's own summary names no file.
    assert!(summary.files.is_empty(), "{:?}", summary.files);

    assert_eq!(rec.end, End::Finished);
    let marks: Vec<_> = rec.events.iter().filter(|e| e.kind == "mark").collect();
    assert_eq!(marks.len(), 1);
    assert_eq!(
        (marks[0].tick, marks[0].text.as_str()),
        (mark_tick, "mark 1")
    );
    assert!(rec
        .events
        .iter()
        .any(|e| e.kind == "stop" && e.text == "recording stopped"));
    let first_in_file = rec.samples.iter().map(|s| s.tick).min().unwrap();
    assert_eq!(first_in_file, first);
    // Driven: the profile's duty went out, and the modules' currents came back.
    assert!(rec
        .samples
        .iter()
        .any(|s| s.topic.quantity == Quantity::Command && s.value.abs() > 0.3));
    assert!(
        rec.samples
            .iter()
            .filter(|s| s.topic.quantity == Quantity::Current)
            .count()
            > 100
    );
    // The screen got the same currents, tick by tick.
    let measured: usize = seen
        .iter()
        .filter_map(|u| match u {
            Update::Chunk(c) => Some(c.measured_a.iter().filter(|a| a.is_finite()).count()),
            _ => None,
        })
        .sum();
    assert!(
        measured > 100,
        "{measured} measured currents reached the screen"
    );
    // Each at the time it was taken (its module's clock through the time sync), which is
    // within the tick before the one it arrived for: not at that tick's time, where the live
    // lag would read it late.
    let mut early_ms: Vec<f64> = seen
        .iter()
        .filter_map(|u| match u {
            Update::Chunk(c) => Some(c),
            _ => None,
        })
        .flat_map(|c| {
            let n = c.measured_a.len() / c.len().max(1);
            (0..c.measured_a.len())
                .filter(|&j| c.measured_a[j].is_finite())
                .map(move |j| (c.t_s[j / n] - c.measured_t_s[j]) * 1e3)
        })
        .collect();
    assert_eq!(early_ms.len(), measured);
    early_ms.sort_by(f64::total_cmp);
    let (first, median, last) = (
        early_ms[0],
        early_ms[early_ms.len() / 2],
        early_ms[early_ms.len() - 1],
    );
    let period_ms = config.period.as_secs_f64() * 1e3;
    eprintln!("samples taken before their tick by {first:.3} to {last:.3} ms, median {median:.3}");
    assert!(
        first > -0.5 && last < period_ms + 0.5 && median > 0.2,
        "taken before their tick by {first:.3} to {last:.3} ms, median {median:.3} ms"
    );
}
