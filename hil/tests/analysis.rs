//! The analysis of measured against simulated current: lag recovery, error figures and energy
//! against hand-computed and closed-form values, refusals, CSV input and the report.

use std::f64::consts::PI;

use approx::assert_relative_eq;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rig_hil::analysis::compare::{error_stats, segment_stats};
use rig_hil::analysis::csv::read_csv_str;
use rig_hil::analysis::report::{render_markdown, write_report};
use rig_hil::analysis::{
    analyze, Aligned, AnalysisError, AnalysisOptions, Limit, RunInput, Segment, SegmentKind, Trace,
    WheelPair,
};

const TICK_S: f64 = 0.005;
const DURATION_S: f64 = 30.0;

/// The moves of a 1 m square: (kind, start s, end s, start peak A).
const MOVES: [(SegmentKind, f64, f64, f64); 7] = [
    (SegmentKind::Straight, 1.0, 5.0, 1.5),
    (SegmentKind::Turn, 6.0, 8.0, 1.0),
    (SegmentKind::Straight, 9.0, 13.0, 2.0),
    (SegmentKind::Turn, 14.0, 16.0, 1.2),
    (SegmentKind::Straight, 17.0, 21.0, 2.5),
    (SegmentKind::Turn, 22.0, 24.0, 1.4),
    (SegmentKind::Straight, 25.0, 29.0, 3.0),
];

/// A robot driving the square: 0.1 A standby, plateaus 0.1 A above it on straights and 0.3 A
/// in turns, an alpha-shaped 1–3 A peak at each start (maximum 80 ms after it). Wheel 2 turns
/// the other way, so its current is negative in turns (0.1 − 0.3 = −0.2 A on the plateau).
fn profile(t: f64, wheel: usize) -> f64 {
    let mut i = 0.1;
    for &(kind, start, end, peak) in &MOVES {
        let sign = if wheel == 2 && kind == SegmentKind::Turn {
            -1.0
        } else {
            1.0
        };
        let dt = t - start;
        if dt <= 0.0 {
            continue;
        }
        let level = if kind == SegmentKind::Turn { 0.3 } else { 0.1 };
        let rise = |dt: f64| level * (1.0 - (-dt / 0.02).exp());
        let plateau = if t < end {
            rise(dt)
        } else {
            rise(end - start) * (-(t - end) / 0.05).exp()
        };
        let tau = 0.08;
        i += sign * (plateau + peak * dt / tau * (1.0 - dt / tau).exp());
    }
    i
}

fn segments() -> Vec<Segment> {
    MOVES
        .iter()
        .map(|&(kind, start_s, end_s, _)| Segment {
            kind,
            start_s,
            end_s,
        })
        .collect()
}

fn simulated(wheel: usize) -> Trace {
    let n = (DURATION_S / TICK_S).round() as usize + 1;
    let time_s: Vec<f64> = (0..n).map(|k| k as f64 * TICK_S).collect();
    let current_a = time_s.iter().map(|&t| profile(t, wheel)).collect();
    Trace::new(time_s, current_a)
}

/// The "measurement": `gain·profile(t − lag)` plus seeded 20 mA Gaussian noise, on the tick
/// grid jittered by ±1 ms, with 1 % of the samples dropped.
fn measured(wheel: usize, lag_s: f64, gain: f64, seed: u64) -> Trace {
    let mut rng = StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.020).unwrap();
    let n = (DURATION_S / TICK_S).round() as usize + 1;
    let mut trace = Trace::default();
    for k in 0..n {
        let t = k as f64 * TICK_S + rng.random_range(-0.001..0.001);
        if rng.random::<f64>() < 0.01 {
            continue;
        }
        trace.time_s.push(t);
        trace
            .current_a
            .push(gain * profile(t - lag_s, wheel) + noise.sample(&mut rng));
    }
    trace
}

fn run(lag_s: f64, gain: f64) -> RunInput {
    run_seeded(lag_s, gain, 40)
}

fn run_seeded(lag_s: f64, gain: f64, seed: u64) -> RunInput {
    RunInput {
        label: "diff2".into(),
        supply_v: 12.0,
        wheels: (1..=2)
            .map(|w| WheelPair {
                name: format!("wheel{w}"),
                measured: measured(w, lag_s, gain, seed + w as u64),
                simulated: simulated(w),
            })
            .collect(),
        segments: segments(),
        drift_ppm: vec![("m1".into(), 12.5), ("m2".into(), -3.0)],
    }
}

#[test]
fn a_lag_of_one_and_a_half_ticks_is_recovered_per_wheel_and_overall() {
    let out = analyze(&run(0.0075, 1.0), &AnalysisOptions::default()).unwrap();
    let per_wheel: Vec<f64> = out.wheels.iter().map(|w| w.lag_s).collect();
    eprintln!(
        "injected 7.5 ms: overall {} s, per wheel {per_wheel:?} s",
        out.lag_s
    );
    assert!((out.lag_s - 0.0075).abs() < 0.0005, "overall {}", out.lag_s);
    for w in &out.wheels {
        assert!((w.lag_s - 0.0075).abs() < 0.0005, "{} {}", w.name, w.lag_s);
        // After alignment only the noise is left: RMSE near its 20 mA.
        assert!(w.rmse_a < 0.03, "{} rmse {}", w.name, w.rmse_a);
        assert!(
            w.mean_error_pct.abs() < 1.0,
            "{} {}",
            w.name,
            w.mean_error_pct
        );
    }
}

#[test]
fn a_negative_lag_is_recovered() {
    let out = analyze(&run(-0.012, 1.0), &AnalysisOptions::default()).unwrap();
    let per_wheel: Vec<f64> = out.wheels.iter().map(|w| w.lag_s).collect();
    eprintln!(
        "injected −12 ms: overall {} s, per wheel {per_wheel:?} s",
        out.lag_s
    );
    assert!((out.lag_s + 0.012).abs() < 0.0005, "overall {}", out.lag_s);
    for w in &out.wheels {
        assert!((w.lag_s + 0.012).abs() < 0.0005, "{} {}", w.name, w.lag_s);
    }
}

#[test]
fn lags_are_recovered_whatever_the_noise_seed() {
    // The same two lags over eight noise, jitter and drop patterns: the worst error stays
    // within the 0.5 ms asked for.
    let mut worst_s: f64 = 0.0;
    for seed in 0..8 {
        for lag_s in [0.0075, -0.012] {
            let out = analyze(
                &run_seeded(lag_s, 1.0, 100 * seed),
                &AnalysisOptions::default(),
            )
            .unwrap();
            for found in std::iter::once(out.lag_s).chain(out.wheels.iter().map(|w| w.lag_s)) {
                worst_s = worst_s.max((found - lag_s).abs());
            }
        }
    }
    eprintln!("worst lag error over 8 seeds: {worst_s} s");
    assert!(worst_s < 0.0005, "{worst_s}");
}

#[test]
fn a_five_percent_gain_error_shows_as_mean_error() {
    let out = analyze(&run(0.0, 1.05), &AnalysisOptions::default()).unwrap();
    for w in &out.wheels {
        assert!(
            (w.mean_error_pct - 5.0).abs() < 0.3,
            "{} {}",
            w.name,
            w.mean_error_pct
        );
    }
    // Absolute energy scales with the gain as well.
    assert!((out.energy_rel_error_pct - 5.0).abs() < 0.3);
}

#[test]
fn per_segment_currents_are_the_plateau_and_the_peak() {
    let out = analyze(&run(0.0075, 1.0), &AnalysisOptions::default()).unwrap();
    let wheel1 = &out.wheels[0];
    assert_eq!(wheel1.segments.len(), 7);
    let last = &wheel1.segments[6];
    assert_eq!(last.kind, SegmentKind::Straight);
    // Second half of a straight: standby 0.1 + plateau 0.1 (the peak has long decayed).
    assert_relative_eq!(last.steady_current_a.simulated, 0.2, epsilon = 1e-3);
    assert!((last.steady_current_a.measured - 0.2).abs() < 0.005);
    // The alpha peak tops out at 3 A over 0.1 + ~0.098 A.
    assert!((last.peak_current_a.simulated - 3.198).abs() < 0.01);
    assert!((last.peak_current_a.measured - 3.198).abs() < 0.1);
    // Wheel 2 turns backwards: |I| counts. Its first turn: −0.2 A on the plateau; the peak is
    // 0.1 − (1.0 + ~0.29 of plateau risen by then) ≈ −1.19 A, the largest |I| on the ticks.
    let turn = &out.wheels[1].segments[1];
    assert_eq!(turn.kind, SegmentKind::Turn);
    assert_relative_eq!(turn.steady_current_a.simulated, 0.2, epsilon = 1e-3);
    let on_ticks = (1200..=1600)
        .map(|k| profile(k as f64 * TICK_S, 2).abs())
        .fold(0.0, f64::max);
    assert_eq!(turn.peak_current_a.simulated, on_ticks);
    assert!((on_ticks - 1.19).abs() < 0.01, "{on_ticks}");
    assert!((turn.peak_current_a.measured - on_ticks).abs() < 0.1);
}

#[test]
fn statistics_match_a_hand_computed_case() {
    // m = [1, 2, 3, 4], s = [1, 1, 3, 3]: mean|s| = 2, mean|m| = 2.5 → mean error 25 %;
    // e = m − s = [0, 1, 0, 1], mean 0.5, sample variance (4 · 0.25)/3 = 1/3, so
    // std error = 100·√(1/3)/2 = 28.8675 %; RMSE = √(2/4) = 0.70711 A; max |e| = 1 A.
    let stats = error_stats("w", &[1.0, 2.0, 3.0, 4.0], &[1.0, 1.0, 3.0, 3.0]).unwrap();
    assert_relative_eq!(stats.mean_error_pct, 25.0, epsilon = 1e-12);
    assert_relative_eq!(
        stats.std_error_pct,
        100.0 * (1.0f64 / 3.0).sqrt() / 2.0,
        epsilon = 1e-12
    );
    assert_relative_eq!(stats.std_error_pct, 28.8675, epsilon = 1e-4);
    assert_relative_eq!(stats.rmse_a, 0.5f64.sqrt(), epsilon = 1e-15);
    assert_eq!(stats.max_abs_error_a, 1.0);

    // Segments over t = 0..=3 s: [0.5, 3] clips to samples t = 1, 2, 3; its second half
    // (t ≥ 1.75) is t = 2, 3: median |m| = 3.5, median |s| = 3; peaks 4 and 3.
    let aligned = Aligned {
        time_s: vec![0.0, 1.0, 2.0, 3.0],
        measured_a: vec![1.0, 2.0, 3.0, 4.0],
        simulated_a: vec![1.0, 1.0, 3.0, 3.0],
    };
    let stats = segment_stats(
        &aligned,
        &[
            Segment {
                kind: SegmentKind::Turn,
                start_s: 0.5,
                end_s: 9.0,
            },
            Segment {
                kind: SegmentKind::Stop,
                start_s: 5.0,
                end_s: 6.0,
            },
        ],
    );
    assert_eq!(
        stats.len(),
        1,
        "the segment outside the overlap is left out"
    );
    assert_eq!((stats[0].start_s, stats[0].end_s), (0.5, 3.0));
    assert_eq!(stats[0].steady_current_a.measured, 3.5);
    assert_eq!(stats[0].steady_current_a.simulated, 3.0);
    assert_eq!(stats[0].peak_current_a.measured, 4.0);
    assert_eq!(stats[0].peak_current_a.simulated, 3.0);
}

/// I(t) = 1 + 0.5 sin(2πt) on a 1 ms grid over one whole second, measured = simulated + 0.1 A.
fn sine_run() -> RunInput {
    let time_s: Vec<f64> = (0..=1000).map(|k| k as f64 * 0.001).collect();
    let sim: Vec<f64> = time_s
        .iter()
        .map(|t| 1.0 + 0.5 * (2.0 * PI * t).sin())
        .collect();
    let meas: Vec<f64> = sim.iter().map(|i| i + 0.1).collect();
    RunInput {
        label: "sine".into(),
        supply_v: 12.0,
        wheels: vec![WheelPair {
            name: "m1".into(),
            measured: Trace::new(time_s.clone(), meas),
            simulated: Trace::new(time_s, sim),
        }],
        segments: vec![],
        drift_ppm: vec![],
    }
}

fn sine_options() -> AnalysisOptions {
    AnalysisOptions {
        max_lag_s: 0.05,
        ..AnalysisOptions::default()
    }
}

#[test]
fn energy_of_a_sine_matches_its_closed_form() {
    // ∫₀¹ 12·(1 + 0.5 sin 2πt) dt = 12 J by every method (I > 0); the trapezoidal rule is exact
    // for a sine over whole periods. Measured +0.1 A: 13.2 J, +10 %. Error figures: mean|s| =
    // 1 A (the sine sums to zero over the grid), so mean error 10 %, std 0 (constant error),
    // RMSE = max = 0.1 A. Mean power 12 W and 13.2 W over 1 s.
    let out = analyze(&sine_run(), &sine_options()).unwrap();
    assert!(out.lag_s.abs() < 1e-9, "lag {}", out.lag_s);
    let e = out.energy_j;
    for v in [
        e.simulated.signed,
        e.simulated.absolute,
        e.simulated.positive,
    ] {
        assert_relative_eq!(v, 12.0, epsilon = 1e-9);
    }
    assert_relative_eq!(e.measured.absolute, 13.2, epsilon = 1e-9);
    assert_relative_eq!(out.mean_power_w.simulated, 12.0, epsilon = 1e-9);
    assert_relative_eq!(out.mean_power_w.measured, 13.2, epsilon = 1e-9);
    assert_relative_eq!(out.energy_rel_error_pct, 10.0, epsilon = 1e-7);
    let w = &out.wheels[0];
    assert_relative_eq!(w.mean_error_pct, 10.0, epsilon = 1e-7);
    assert!(w.std_error_pct < 1e-9);
    assert_relative_eq!(w.rmse_a, 0.1, epsilon = 1e-9);
    assert_relative_eq!(w.max_abs_error_a, 0.1, epsilon = 1e-9);
    assert_relative_eq!(w.energy_j.simulated.absolute, 12.0, epsilon = 1e-9);
}

#[test]
fn a_current_below_zero_splits_the_energy_methods() {
    // I = 0.5 sin(2πt) − 0.25 on 12 V: signed = −3 J; negative-going parts count in absolute.
    let mut input = sine_run();
    for w in &mut input.wheels {
        for i in w.simulated.current_a.iter_mut() {
            *i -= 1.25;
        }
    }
    let out = analyze(&input, &sine_options()).unwrap();
    let e = out.energy_j.simulated;
    assert_relative_eq!(e.signed, -3.0, epsilon = 1e-9);
    assert!(e.positive > 0.0 && e.positive < e.absolute);
    assert_relative_eq!(e.absolute - e.positive, 3.0 + e.positive, epsilon = 1e-9);
}

#[test]
fn limits_pass_and_fail_on_their_figures() {
    let options = AnalysisOptions {
        limits: vec![
            Limit::new("mean_error_pct", 12.0),
            Limit::new("energy_rel_error_pct", 5.0),
            Limit::new("rmse_a", 0.1),
            Limit::new("lag_s", 0.001),
        ],
        ..sine_options()
    };
    let out = analyze(&sine_run(), &options).unwrap();
    let passes: Vec<(&str, bool)> = out
        .limits
        .iter()
        .map(|l| (l.name.as_str(), l.pass))
        .collect();
    assert_eq!(
        passes,
        [
            ("mean_error_pct", true),
            ("energy_rel_error_pct", false),
            ("rmse_a", true),
            ("lag_s", true)
        ]
    );
    assert_relative_eq!(out.limits[1].value, 10.0, epsilon = 1e-7);
    assert!(!out.pass);

    let bad = AnalysisOptions {
        limits: vec![Limit::new("mean_error", 1.0)],
        ..sine_options()
    };
    let err = analyze(&sine_run(), &bad).unwrap_err();
    assert!(matches!(err, AnalysisError::UnknownLimit { ref name } if name == "mean_error"));
    assert!(err
        .to_string()
        .contains("known: mean_error_pct, energy_rel_error_pct, rmse_a, lag_s"));
}

#[test]
fn the_json_has_the_documented_fields() {
    let out = analyze(&run(0.0075, 1.0), &AnalysisOptions::default()).unwrap();
    let json = serde_json::to_value(&out).unwrap();
    let keys = |v: &serde_json::Value| -> Vec<String> {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    assert_eq!(
        keys(&json),
        [
            "drift_ppm",
            "energy_j",
            "energy_rel_error_pct",
            "label",
            "lag_s",
            "limits",
            "mean_power_w",
            "pass",
            "wheels"
        ]
    );
    assert_eq!(json["drift_ppm"]["m1"], 12.5);
    assert_eq!(json["drift_ppm"]["m2"], -3.0);
    assert_eq!(keys(&json["energy_j"]), ["measured", "simulated"]);
    assert_eq!(
        keys(&json["energy_j"]["measured"]),
        ["absolute", "positive", "signed"]
    );
    assert_eq!(
        keys(&json["wheels"][0]),
        [
            "energy_j",
            "lag_s",
            "max_abs_error_a",
            "mean_error_pct",
            "name",
            "rmse_a",
            "segments",
            "std_error_pct"
        ]
    );
    assert_eq!(json["wheels"][0]["segments"][1]["kind"], "turn");
}

#[test]
fn a_constant_signal_is_refused() {
    let mut input = run(0.0, 1.0);
    let w = &mut input.wheels[1].measured;
    w.current_a.iter_mut().for_each(|i| *i = 0.5);
    let err = analyze(&input, &AnalysisOptions::default()).unwrap_err();
    assert!(
        matches!(err, AnalysisError::Constant { ref wheel, which: "measured", .. } if wheel == "wheel2"),
        "{err}"
    );
    assert!(err
        .to_string()
        .contains("wheel wheel2: the measured current is constant (0.5 A"));
}

#[test]
fn a_too_short_overlap_is_refused() {
    let mut input = sine_run();
    // 1 s at 1 ms with ±0.5 s: 3 windows of 1001 ticks are needed.
    let err = analyze(&input, &AnalysisOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            AnalysisError::TooShort {
                samples: 1001,
                needed: 3003,
                ..
            }
        ),
        "{err}"
    );
    assert!(err
        .to_string()
        .contains("record longer, or lower max_lag_s"));
    // Fewer than 20 samples are refused whatever the window.
    for w in &mut input.wheels {
        w.measured.time_s.truncate(10);
        w.measured.current_a.truncate(10);
    }
    let err = analyze(&input, &sine_options()).unwrap_err();
    assert!(
        matches!(
            err,
            AnalysisError::TooShort {
                samples: 10,
                needed: 303,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn unrelated_noise_is_refused_as_a_weak_peak() {
    let mut rng = StdRng::seed_from_u64(3);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let time_s: Vec<f64> = (0..6000).map(|k| k as f64 * TICK_S).collect();
    let mut white = || -> Vec<f64> { time_s.iter().map(|_| noise.sample(&mut rng)).collect() };
    let (a, b) = (white(), white());
    let input = RunInput {
        label: "noise".into(),
        supply_v: 12.0,
        wheels: vec![WheelPair {
            name: "left".into(),
            measured: Trace::new(time_s.clone(), a),
            simulated: Trace::new(time_s.clone(), b),
        }],
        segments: vec![],
        drift_ppm: vec![],
    };
    let err = analyze(&input, &AnalysisOptions::default()).unwrap_err();
    let AnalysisError::WeakPeak {
        ref wheel, peak, ..
    } = err
    else {
        panic!("{err}")
    };
    assert_eq!(wheel, "left");
    // Unrelated noise correlates at about 1/√n per lag; the best of 201 lags stays far below.
    assert!(peak < 0.1, "{peak}");
    assert!(err
        .to_string()
        .contains("do not match well enough to align"));
}

#[test]
fn a_periodic_signal_shorter_than_the_window_is_ambiguous() {
    // A 0.2 s square wave: peaks every 40 ticks inside ±0.5 s, all of the same height.
    let time_s: Vec<f64> = (0..6000).map(|k| k as f64 * TICK_S).collect();
    let wave = |lag_s: f64| -> Vec<f64> {
        time_s
            .iter()
            .map(|t| {
                if ((t - lag_s) / 0.1).floor() as i64 % 2 == 0 {
                    1.0
                } else {
                    0.2
                }
            })
            .collect()
    };
    let input = RunInput {
        label: "square wave".into(),
        supply_v: 12.0,
        wheels: vec![WheelPair {
            name: "right".into(),
            measured: Trace::new(time_s.clone(), wave(0.01)),
            simulated: Trace::new(time_s.clone(), wave(0.0)),
        }],
        segments: vec![],
        drift_ppm: vec![],
    };
    let err = analyze(&input, &AnalysisOptions::default()).unwrap_err();
    assert!(
        matches!(err, AnalysisError::AmbiguousPeak { ref wheel, .. } if wheel == "right"),
        "{err}"
    );
    assert!(err.to_string().contains("the lag is ambiguous"));
}

#[test]
fn a_lag_beyond_the_window_is_refused_at_its_edge() {
    // A slow 10 s sine, 0.7 s late: within ±0.5 s the correlation rises all the way to +0.5 s.
    let time_s: Vec<f64> = (0..6000).map(|k| k as f64 * TICK_S).collect();
    let wave = |lag_s: f64| -> Vec<f64> {
        time_s
            .iter()
            .map(|t| 1.0 + 0.5 * (2.0 * PI * (t - lag_s) / 10.0).sin())
            .collect()
    };
    let input = RunInput {
        label: "slow".into(),
        supply_v: 12.0,
        wheels: vec![WheelPair {
            name: "left".into(),
            measured: Trace::new(time_s.clone(), wave(0.7)),
            simulated: Trace::new(time_s.clone(), wave(0.0)),
        }],
        segments: vec![],
        drift_ppm: vec![],
    };
    let err = analyze(&input, &AnalysisOptions::default()).unwrap_err();
    assert!(
        matches!(err, AnalysisError::LagAtLimit { lag_s, .. } if (lag_s - 0.5).abs() < 1e-9),
        "{err}"
    );
    assert!(err.to_string().contains("widen max_lag_s"));
}

#[test]
fn an_irregular_simulated_grid_is_resampled_at_its_median_step() {
    // The simulated trace on a jittered grid: the reference becomes the regular median grid,
    // and the lag is still found.
    let mut input = run(0.0075, 1.0);
    for (k, w) in input.wheels.iter_mut().enumerate() {
        // One jittered grid for both wheels, as one simulator gives.
        w.simulated = measured(k + 1, 0.0, 1.0, 90);
        // Without noise: re-evaluate the profile on the jittered times.
        w.simulated.current_a = w
            .simulated
            .time_s
            .iter()
            .map(|&t| profile(t, k + 1))
            .collect();
    }
    let out = analyze(&input, &AnalysisOptions::default()).unwrap();
    assert!((out.lag_s - 0.0075).abs() < 0.001, "overall {}", out.lag_s);
    let t = &out.wheels[0].aligned.time_s;
    assert_relative_eq!(t[1] - t[0], TICK_S, epsilon = 1e-4);
}

// ---- CSV ----

#[test]
fn csv_reads_each_time_unit_and_milliamps() {
    let seconds = read_csv_str(
        "time_s,wheel1,wheel2_a,note\n0.0,0.5,1.0,x\n0.01,0.6,,y\n",
        "a.csv",
    )
    .unwrap();
    assert_eq!(seconds.len(), 2);
    assert_eq!(seconds[0].0, "wheel1");
    assert_eq!(seconds[0].1.time_s, vec![0.0, 0.01]);
    assert_eq!(seconds[0].1.current_a, vec![0.5, 0.6]);
    // The empty cell leaves wheel2 without its second sample.
    assert_eq!(seconds[1].1.time_s, vec![0.0]);
    let plain = read_csv_str("\u{feff}Time, wheel3\n1.5, 2\n", "b.csv").unwrap();
    assert_eq!(plain[0].0, "wheel3");
    assert_eq!(plain[0].1.time_s, vec![1.5]);
    let millis = read_csv_str("time_ms,wheel1_ma\n5,250\n10,-125\n", "c.csv").unwrap();
    assert_eq!(millis[0].1.time_s, vec![0.005, 0.01]);
    assert_eq!(millis[0].1.current_a, vec![0.25, -0.125]);
}

#[test]
fn csv_errors_name_line_and_column() {
    let err = |text: &str| read_csv_str(text, "run.csv").unwrap_err().to_string();
    assert_eq!(
        err("time_s,wheel1\n0,1\n0.005,abc\n"),
        "run.csv:3:2: `abc` in column wheel1 is not a number"
    );
    assert_eq!(
        err("time_s,wheel1\n0,1\n,2\n"),
        "run.csv:3:1: `` in column time_s is not a number"
    );
    assert!(
        err("t,wheel1\n0,1\n").starts_with("run.csv:1: no time column (time_s, time or time_ms)")
    );
    assert!(err("time_s,left\n0,1\n").starts_with("run.csv:1: no wheel column"));
    assert_eq!(
        err("x,time_s,wheel1\n0,0.01,1\n0,0.01,2\n"),
        "run.csv:3:2: time goes from 0.01 s to 0.01 s in column time_s; it must increase"
    );
    assert_eq!(
        err("time_s,wheel1,wheel2\n0,1,2\n0.005,1\n"),
        "run.csv:3:3: row has 2 cells, the header has 3: column 3 (wheel2) is missing"
    );
    assert_eq!(
        err("time_s,wheel1\n0,1\n0.005,1,7\n"),
        "run.csv:3:3: row has 3 cells, the header has 2: column 3 (`7`) has no header"
    );
    assert_eq!(
        err("time_s,wheel1,wheel1_ma\n0,1,2\n"),
        "run.csv:1:3: column wheel1_ma repeats wheel1 of column 2"
    );
}

#[test]
fn a_csv_file_that_is_not_utf8_names_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latin1.csv");
    std::fs::write(&path, b"time_s,wheel1\n0,1\n0.005,2\xb5\n").unwrap();
    // A Latin-1 "µ" after the 2 of wheel1 on line 3.
    let text = rig_hil::analysis::csv::read_csv(&path)
        .unwrap_err()
        .to_string();
    let at = format!("{}:3:2: ", path.display());
    assert!(text.starts_with(&at), "{text}");
    assert!(text.ends_with(" (column wheel1)"), "{text}");
}

/// Shortest round-trip formatting: the CSV holds exactly the in-memory values.
fn to_csv(traces: &[&Trace]) -> String {
    let mut text = String::from("time_s");
    for k in 0..traces.len() {
        text.push_str(&format!(",wheel{}", k + 1));
    }
    text.push('\n');
    for (row, &t) in traces[0].time_s.iter().enumerate() {
        text.push_str(&format!("{t}"));
        for trace in traces {
            text.push_str(&format!(",{}", trace.current_a[row]));
        }
        text.push('\n');
    }
    text
}

#[test]
fn csv_and_in_memory_traces_give_identical_figures() {
    let input = run(0.0075, 1.0);
    let direct = analyze(&input, &AnalysisOptions::default()).unwrap();
    // The measured traces have different times per wheel (dropped samples), so one file each;
    // the simulated traces share their grid and go into one file.
    let mut from_csv = input.clone();
    for w in &mut from_csv.wheels {
        let parsed = read_csv_str(&to_csv(&[&w.measured]), "measured.csv").unwrap();
        w.measured = parsed[0].1.clone();
    }
    let sims = read_csv_str(
        &to_csv(&[&input.wheels[0].simulated, &input.wheels[1].simulated]),
        "simulated.csv",
    )
    .unwrap();
    for (w, (_, trace)) in from_csv.wheels.iter_mut().zip(sims) {
        w.simulated = trace;
    }
    assert_eq!(from_csv, input);
    let parsed = analyze(&from_csv, &AnalysisOptions::default()).unwrap();
    assert_eq!(
        serde_json::to_string(&parsed).unwrap(),
        serde_json::to_string(&direct).unwrap()
    );
}

// ---- report ----

#[test]
fn the_markdown_report_holds_the_tables() {
    let sine = analyze(&sine_run(), &sine_options()).unwrap();
    let mut square = analyze(
        &run(0.0075, 1.0),
        &AnalysisOptions {
            limits: vec![Limit::new("lag_s", 0.001)],
            ..AnalysisOptions::default()
        },
    )
    .unwrap();
    square.label = "diff4".into();
    let md = render_markdown(&[sine.clone(), square.clone()]);
    // Ranked by measured energy: the sine run's 13.2 J is below the square's.
    assert!(square.energy_j.measured.absolute > 13.2);
    let rank1 =
        "| 1 | [sine](#run-1) | 12.000 | 13.200 | +10.00 | 12.000 | 13.200 | 0.000 | PASS |";
    assert!(md.contains(rank1), "{md}");
    assert!(md.contains("| 2 | [diff4](#run-2) |"), "{md}");
    assert!(
        md.contains("| m1 | 0.000 | +10.00 | 0.00 | 0.1000 | 0.1000 | 12.000 | 13.200 |"),
        "{md}"
    );
    assert!(md.contains("[run1-sine.svg](run1-sine.svg)"));
    assert!(md.contains("[run2-diff4.svg](run2-diff4.svg)"));
    assert!(md.contains("![Absolute energy per run](energy.svg)"));
    assert!(md.contains("Clock drift: m1 +12.5 ppm, m2 -3.0 ppm."));
    // The segment table: the last straight of wheel1, steady 0.2 A simulated.
    assert!(
        md.contains("| wheel1 | straight | 25.000 | 29.000 | 0.2000 |"),
        "{md}"
    );
    // The limit table with the lag's value in s.
    let lag = format!("| lag_s | {:.4} | 0.0010 | FAIL |", square.lag_s.abs());
    assert!(square.lag_s.abs() > 0.001);
    assert!(md.contains(&lag), "{md}");
    assert!(md.contains("Overall: **FAIL**"));
    assert!(md.contains("No limits set."));
}

#[test]
fn write_report_writes_markdown_and_svgs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report");
    let runs = [
        analyze(&sine_run(), &sine_options()).unwrap(),
        analyze(&run(0.0075, 1.0), &AnalysisOptions::default()).unwrap(),
    ];
    let path = write_report(&out, &runs).unwrap();
    assert_eq!(path, out.join("report.md"));
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        render_markdown(&runs)
    );
    for name in ["run1-sine.svg", "run2-diff2.svg", "energy.svg"] {
        let svg = std::fs::read_to_string(out.join(name)).unwrap();
        assert!(
            svg.starts_with("<svg"),
            "{name}: {}",
            &svg[..40.min(svg.len())]
        );
        assert!(svg.trim_end().ends_with("</svg>"), "{name}");
    }
    // The energy chart labels each run.
    let energy = std::fs::read_to_string(out.join("energy.svg")).unwrap();
    let texts: Vec<&str> = energy.lines().map(str::trim).collect();
    assert!(
        texts.contains(&"sine") && texts.contains(&"diff2"),
        "{energy}"
    );
    // No runs: only the Markdown.
    let empty = dir.path().join("empty");
    write_report(&empty, &[]).unwrap();
    assert!(!empty.join("energy.svg").exists());
    assert!(std::fs::read_to_string(empty.join("report.md"))
        .unwrap()
        .contains("No runs."));
}
