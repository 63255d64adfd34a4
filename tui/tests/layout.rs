//! The screen drawn into ratatui's `TestBackend` from a fixed view: titles, axis labels and the
//! table's values asserted in the rendered buffer, at 80×24 and at 160×48.
//!
//! The view: 10 s (2000 ticks of 5 ms) of a HIL run on two wheels. Wheel 1 measures 0.300 A
//! against a simulated 0.250 A throughout; wheel 2 measures −0.150 A with one tick at 1.050 A,
//! against −0.120 A simulated, and has `max_current_a = 0.8`. Supply 12 V. So, by hand:
//! wheel 1 mean +0.300 A, peak +0.300 A, energy 12 × 0.3 × 10 = 36.00 J, error (600 − 500) / 500
//! = +20.0 %; wheel 2 mean (−0.15 × 1999 + 1.05) / 2000 = −0.1494 A, peak +1.050 A, energy
//! 12 × (0.15 × 1999 + 1.05) × 0.005 = 18.054 J, error (300.9 − 240) / 240 = +25.4 %, over its
//! limit. HIL: tick 1999 of 5943, so (5943 − 1999) × 5 ms = 19.7 s left, 34 % done.

use std::path::PathBuf;

use ratatui::backend::TestBackend;
use ratatui::Terminal;
use rig_daq::recorder::schema::LinkHealth;
use rig_daq::timesync::ClockEstimate;
use rig_tui::render::{draw, Ui};
use rig_tui::update::{Chunk, Link, Motors, Status, Timing, Update};
use rig_tui::view::View;

fn status(t_s: f64, tick: u64, frames: u64) -> Status {
    let link = |name: &str, crc, drift_ppm| Link {
        name: name.to_string(),
        health: LinkHealth {
            frames,
            crc_errors: crc,
            dropped: 1,
            resync_bytes: 0,
            timeouts: 0,
            queue_full: 0,
            wrong_direction: 0,
        },
        clock: Some(ClockEstimate {
            offset_us: 1234.0,
            drift_ppm,
            rtt_min_us: 180,
            rtt_p50_us: 210,
            samples: 30,
            drift_fitted: true,
        }),
    };
    Status {
        tick,
        t_s,
        timing: Timing {
            ticks: tick + 1,
            p50_us: Some(12.0),
            p99_us: 1200.0,
            max_us: Some(3400.0),
            missed: 2,
            overruns: Some(5),
        },
        dropped: 7,
        links: vec![link("m1", 3, 40.0), link("m2", 0, -12.5)],
        file: Some(PathBuf::from("/data/hil-diff2.mcap")),
        motors: Motors::Hil {
            origin: "model diff2 on square".into(),
            first_tick: 0,
            ticks: 5943,
            current: "move 3 of 7: straight".into(),
        },
        chunks_dropped: 0,
    }
}

fn fixed_view() -> View {
    let mut v = View::new("mock diff2", 0.005, 12.0, &[(1, None), (2, Some(0.8))]);
    v.limit_mean_error_pct = Some(15.0);
    v.apply(Update::RecordingStarted {
        tick: 0,
        file: PathBuf::from("/data/hil-diff2.mcap"),
    });
    v.apply(Update::Status(status(8.995, 1799, 1800)));
    for k in 0..2000u64 {
        let w2 = if k == 1000 { 1.05 } else { -0.15 };
        v.apply(Update::Chunk(Chunk {
            ticks: vec![k],
            t_s: vec![k as f64 * 0.005],
            measured_a: vec![0.3, w2],
            simulated_a: vec![0.25, -0.12],
            measured_t_s: Vec::new(),
        }));
    }
    v.apply(Update::Status(status(9.995, 1999, 2000)));
    v.recording.bytes = Some(1_234_567);
    v.apply(Update::Note("mark 2 written at tick 1990".into()));
    v
}

/// The rendered screen, one string per row.
fn screen(view: &View, width: u16, height: u16) -> Vec<String> {
    let mut terminal = Terminal::new(TestBackend::new(width, height)).unwrap();
    terminal
        .draw(|f| draw(view, &Ui::default(), f.area(), f.buffer_mut()))
        .unwrap();
    let buf = terminal.backend().buffer();
    (0..height)
        .map(|y| (0..width).map(|x| buf[(x, y)].symbol()).collect())
        .collect()
}

fn row_with<'a>(rows: &'a [String], needle: &str) -> &'a str {
    rows.iter()
        .find(|r| r.contains(needle))
        .unwrap_or_else(|| panic!("no row with {needle:?} in\n{}", rows.join("\n")))
}

/// The cells of a table row, split on whitespace and the border.
fn cells(row: &str) -> Vec<&str> {
    row.split(|c: char| c.is_whitespace() || c == '│')
        .filter(|s| !s.is_empty())
        .collect()
}

fn assert_common(rows: &[String]) {
    let all = rows.join("\n");
    // Header: rig, tick, recording with its size, HIL progress and the limit.
    assert!(
        rows[0].starts_with("rig tui · mock diff2 · t 10.0 s · tick 1999 · HIL run"),
        "{}",
        rows[0]
    );
    assert!(
        rows[1].contains("● REC /data/hil-diff2.mcap · 1.2 MB · 10.0 s"),
        "{}",
        rows[1]
    );
    assert!(
        rows[2].contains("model diff2 on square · move 3 of 7: straight · 19.7 s left · 34 %"),
        "{}",
        rows[2]
    );
    // Charts: a title per wheel, the axis titles and the window's ends as labels.
    assert!(all.contains(" wheel 1 current "), "{all}");
    assert!(all.contains(" wheel 2 current "), "{all}");
    let top = row_with(rows, " wheel 1 current ");
    assert!(top.contains(" wheel 2 current "), "side by side: {top}");
    assert!(row_with(rows, "t s").matches("t s").count() == 2);
    // The y axis of wheel 2 spans its spike: its top label is above 1.05 A.
    let y_labels: Vec<f64> = rows
        .iter()
        .flat_map(|r| r.split('│'))
        .filter_map(|c| c.trim().parse::<f64>().ok())
        .collect();
    assert!(
        y_labels.iter().any(|&y| y > 1.05 && y < 1.3),
        "{y_labels:?}"
    );
    // Braille dots: the charts have data in them.
    let dots = all
        .chars()
        .filter(|c| ('\u{2801}'..='\u{28ff}').contains(c))
        .count();
    assert!(dots > 20, "{dots} braille cells\n{all}");
    // The wheel table.
    assert!(all.contains(" wheels (since the recording started) "));
    let w1 = cells(row_with(rows, "+20.0"));
    assert_eq!(
        &w1[..5],
        ["1", "+0.300", "+0.300", "+0.300", "36.00"].as_slice(),
        "{w1:?}"
    );
    assert_eq!(&w1[w1.len() - 2..], ["+20.0", "none"].as_slice(), "{w1:?}");
    let w2 = cells(row_with(rows, "+25.4"));
    assert_eq!(w2[0], "2");
    assert_eq!(
        &w2[1..5],
        ["-0.150", "-0.149", "+1.050", "18.05"].as_slice(),
        "{w2:?}"
    );
    assert!(row_with(rows, "+25.4").contains("0.8 A FAIL"));
    // Timing and links.
    assert!(all.contains(" tick lateness (5 ms) "));
    assert!(all.contains("p50 12 µs  p99 1.20 ms"), "{all}");
    assert!(all.contains("max 3.40 ms"));
    assert!(all.contains("missed 2  overruns 5"));
    assert!(all.contains("dropped 7 samples"));
    // The links table is the right-hand block of its rows.
    let m1 = cells(row_with(rows, "m1 ").rsplit("││").next().unwrap());
    assert_eq!(
        &m1[..7],
        ["m1", "200", "3", "1", "0.0", "s", "+40.0"].as_slice(),
        "{m1:?}"
    );
    assert!(row_with(rows, "m2 ").contains("-12.5 ppm"));
    // The latest note and the help bar, whole.
    assert!(rows[rows.len() - 2].contains("mark 2 written at tick 1990"));
    assert_eq!(
        rows[rows.len() - 1].trim_end(),
        "r record  m mark  h HIL run  d drive  s/Esc stop all  +/- zoom  p pause  q quit"
    );
}

#[test]
fn the_screen_at_80_by_24() {
    let rows = screen(&fixed_view(), 80, 24);
    assert_common(&rows);
    // The limit's verdict on the HIL line is cut at 80 columns; the narrow tables leave out
    // the sample count and the clock offset.
    assert!(!rows.join("\n").contains("offset"));
    assert!(!row_with(&rows, "wheel  last A").contains("samples"));
}

#[test]
fn the_screen_at_160_by_48() {
    let rows = screen(&fixed_view(), 160, 48);
    assert_common(&rows);
    let all = rows.join("\n");
    assert!(
        rows[2].contains("mean error 25.4 % > 15 %: FAIL"),
        "{}",
        rows[2]
    );
    // Wider tables: samples per wheel, clock offset and round trip per module.
    assert!(row_with(&rows, "wheel  last A").contains("samples"));
    assert!(row_with(&rows, "+20.0").contains("2000"));
    assert!(row_with(&rows, "m1 ").contains("+1234 µs"));
    assert!(row_with(&rows, "m1 ").contains("210 µs"));
    // Room for the legend.
    assert!(all.contains("measured") && all.contains("simulated") && all.contains("difference"));
    // Flat currents give the live lag nothing to correlate: the difference is at the same tick.
    assert!(!all.contains("difference, lag"), "{all}");
    // Once the lag is found, the legend says the difference is aligned by it.
    let mut view = fixed_view();
    view.lag_s = Some(0.0075);
    let all = screen(&view, 160, 48).join("\n");
    assert!(all.contains("difference, lag 7.5 ms"), "{all}");
}

#[test]
fn four_wheels_fit_80_by_24() {
    let mut v = View::new(
        "mock omni4",
        0.005,
        12.0,
        &[(1, None), (2, None), (3, None), (4, None)],
    );
    v.apply(Update::Chunk(Chunk {
        ticks: vec![0, 1],
        t_s: vec![0.0, 0.005],
        measured_a: vec![0.1, 0.2, 0.3, 0.4, 0.1, 0.2, 0.3, 0.4],
        simulated_a: vec![f64::NAN; 8],
        measured_t_s: Vec::new(),
    }));
    let rows = screen(&v, 80, 24);
    for n in 1..=4 {
        assert!(
            rows.join("\n").contains(&format!(" wheel {n} current ")),
            "wheel {n}"
        );
        assert!(row_with(&rows, &format!("│{n}      +0.")).contains(&format!("+0.{n}00")));
    }
    assert!(rows[2].contains("HIL: no model"), "{}", rows[2]);
    assert!(rows[1].contains("not recording · r starts a recording"));
}

#[test]
fn a_rotated_recording_shows_its_current_file_and_how_many_came_before() {
    let mut v = fixed_view();
    let mut s = status(10.995, 2199, 2200);
    s.file = Some(PathBuf::from("/data/hil-diff2-001.mcap"));
    v.apply(Update::Status(s.clone()));
    // The same file again is no new rotation.
    v.apply(Update::Status(s.clone()));
    assert_eq!(v.recording.rotations, 1);
    s.file = Some(PathBuf::from("/data/hil-diff2-002.mcap"));
    v.apply(Update::Status(s));
    v.recording.bytes = Some(52_000);
    let rows = screen(&v, 160, 48);
    assert!(
        rows[1].contains("/data/hil-diff2-002.mcap · 52 kB · file 3 (rotated)"),
        "{}",
        rows[1]
    );
    // A new recording starts counting again.
    v.apply(Update::RecordingStarted {
        tick: 2300,
        file: PathBuf::from("/data/next.mcap"),
    });
    assert_eq!(v.recording.rotations, 0);
}
