//! A synthetic module clock, +40 ppm from 12 345 µs, seen through round trips with known delays.

use super::*;

const OFFSET_US: f64 = 12_345.0;
const DRIFT_PPM: f64 = 40.0;

/// The module clock at host µs `t_us`, floored to its 1 µs tick as firmware reads it.
fn module_us(t_us: u64) -> u64 {
    (OFFSET_US + t_us as f64 * (1.0 + DRIFT_PPM * 1e-6)).floor() as u64
}

/// A small deterministic generator (xorshift64), so the jitter is the same on every run.
struct Jitter(u64);

impl Jitter {
    /// 0…max_us, uniform.
    fn next_us(&mut self, max_us: u64) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0 % (max_us + 1)
    }
}

/// Run `n` round trips 100 ms apart from host time 1 s: out and back take `out_us` and `back_us`
/// plus up to `jitter_us` each; every `slow_every`-th reply waits `slow_us` more on the way back.
fn run(
    sync: &mut TimeSync,
    n: u64,
    (out_us, back_us, jitter_us): (u64, u64, u64),
    (slow_every, slow_us): (u64, u64),
) -> u64 {
    let mut j = Jitter(0x9E37_79B9_7F4A_7C15);
    let mut slow_rejected = 0;
    for k in 0..n {
        let send_us = 1_000_000 + k * 100_000;
        let at_module_us = send_us + out_us + j.next_us(jitter_us);
        let mut recv_us = at_module_us + back_us + j.next_us(jitter_us);
        if slow_every > 0 && k % slow_every == slow_every - 1 {
            recv_us += slow_us;
        }
        let v = sync.observe(
            Duration::from_micros(send_us),
            Duration::from_micros(recv_us),
            module_us(at_module_us),
        );
        if matches!(v, Verdict::SlowRoundTrip { .. }) {
            slow_rejected += 1;
        }
    }
    slow_rejected
}

#[test]
fn symmetric_jitter_gives_drift_and_offset() {
    let mut sync = TimeSync::new(TimeSyncConfig::default());
    assert_eq!(run(&mut sync, 200, (300, 300, 50), (0, 0)), 0);
    let e = sync.estimate().unwrap();
    assert!((e.drift_ppm - DRIFT_PPM).abs() < 1.0, "{e:?}");
    assert!((e.offset_us - OFFSET_US).abs() < 5.0, "{e:?}");
    assert_eq!(e.samples, 64);
    // Round trips are 600…700 µs.
    assert!((600..=620).contains(&e.rtt_min_us), "{e:?}");
    assert!((630..=670).contains(&e.rtt_p50_us), "{e:?}");
    // The module time of host 15 s maps back to 15 s, within a few µs.
    let back = e.host_time_of(module_us(15_000_000)).unwrap();
    let err_us = back.as_secs_f64() * 1e6 - 15_000_000.0;
    assert!(err_us.abs() < 5.0, "{err_us} µs");
    assert_eq!(e.host_time_of(0), None);
}

#[test]
fn asymmetry_shifts_the_offset_by_half_and_leaves_the_drift() {
    let mut sync = TimeSync::new(TimeSyncConfig::default());
    // Out 100 µs, back 300 µs: the midpoint is 100 µs after the module read its clock, so the
    // offset comes out 100 µs × (1 + drift) low.
    run(&mut sync, 200, (100, 300, 50), (0, 0));
    let e = sync.estimate().unwrap();
    assert!((e.drift_ppm - DRIFT_PPM).abs() < 1.0, "{e:?}");
    assert!((e.offset_us - (OFFSET_US - 100.0)).abs() < 5.0, "{e:?}");
}

#[test]
fn slow_round_trips_are_rejected() {
    let mut sync = TimeSync::new(TimeSyncConfig::default());
    // Every 7th reply waits 5 ms in a queue on the way back.
    let rejected = run(&mut sync, 200, (300, 300, 50), (7, 5000));
    assert_eq!(rejected, 200 / 7);
    assert_eq!(sync.rejected(), 28);
    let e = sync.estimate().unwrap();
    assert!((e.drift_ppm - DRIFT_PPM).abs() < 1.0, "{e:?}");
    assert!((e.offset_us - OFFSET_US).abs() < 5.0, "{e:?}");

    // The same round trips without the filter: each slow one moves its midpoint 2.5 ms, which
    // pulls the offset down by about 2500 / 7 µs.
    let mut unfiltered = TimeSync::new(TimeSyncConfig {
        rtt_factor: 1000.0,
        ..TimeSyncConfig::default()
    });
    assert_eq!(run(&mut unfiltered, 200, (300, 300, 50), (7, 5000)), 0);
    let bad = unfiltered.estimate().unwrap();
    assert!(OFFSET_US - bad.offset_us > 200.0, "{bad:?}");
}

#[test]
fn a_short_span_fits_the_offset_only() {
    let mut sync = TimeSync::new(TimeSyncConfig::default());
    for k in 0..3u64 {
        let send_us = 2_000_000 + k * 5000;
        sync.observe(
            Duration::from_micros(send_us),
            Duration::from_micros(send_us + 400),
            module_us(send_us + 200),
        );
    }
    let e = sync.estimate().unwrap();
    assert_eq!(e.drift_ppm, 0.0);
    assert!(!e.drift_fitted, "10 ms of round trips cannot show drift");
    // Drift taken as 0 puts the 80 µs the clock gained by host 2 s into the offset.
    assert!((e.offset_us - (OFFSET_US + 80.0)).abs() < 2.0, "{e:?}");
    assert_eq!(e.samples, 3);
}

#[test]
fn four_round_trips_over_a_second_are_too_few_for_a_drift() {
    // A module 40 ppm fast; four round trips 300 ms apart, their midpoints 0.4 ms apart in
    // jitter: fitted, the slope would be off by about a hundred ppm.
    let fit = |n: u64| {
        let mut sync = TimeSync::new(TimeSyncConfig::default());
        for k in 0..n {
            let send_us = 1_000_000 + k * 300_000;
            let rtt = 400 + (k % 2) * 200;
            sync.observe(
                Duration::from_micros(send_us),
                Duration::from_micros(send_us + rtt),
                module_us(send_us + 200),
            );
        }
        sync.estimate().unwrap()
    };
    let few = fit(4);
    assert_eq!(few.samples, 4);
    assert!(!few.drift_fitted, "{few:?}");
    assert_eq!(few.drift_ppm, 0.0);
    let enough = fit(MIN_CLASS_POINTS as u64);
    assert!(enough.drift_fitted, "{enough:?}");
}

#[test]
fn a_reply_before_its_request_is_refused() {
    let mut sync = TimeSync::new(TimeSyncConfig::default());
    let v = sync.observe(Duration::from_micros(500), Duration::from_micros(400), 1);
    assert_eq!(
        v,
        Verdict::Backwards {
            send_us: 500,
            recv_us: 400
        }
    );
    assert_eq!(sync.estimate(), None);
    assert_eq!(sync.rejected(), 1);
}

#[test]
fn a_link_that_turns_slower_for_good_never_mixes_two_biases() {
    let mut sync = TimeSync::new(TimeSyncConfig::default());
    let k = 1.0 + DRIFT_PPM * 1e-6;
    // The module always reads its clock 1000 µs after the send; the reply is read 5 ms after the
    // send for 40 round trips a second apart, then 10 ms after it for good.
    let mut slow_accepted = 0usize;
    for i in 0..200u64 {
        let send_us = 1_000_000 + i * 1_000_000;
        let rtt_us = if i < 40 { 5000 } else { 10_000 };
        let v = sync.observe(
            Duration::from_micros(send_us),
            Duration::from_micros(send_us + rtt_us),
            module_us(send_us + 1000),
        );
        if i >= 40 && v == Verdict::Accepted {
            slow_accepted += 1;
        }
        if i == 0 {
            continue;
        }
        let e = sync.estimate().unwrap();
        // Whichever class is fitted, the drift stays right (a mix would read ±80 ppm), once
        // there are enough round trips to fit one.
        if e.samples < MIN_CLASS_POINTS {
            assert!(!e.drift_fitted, "round trip {i}: {e:?}");
            assert_eq!(e.drift_ppm, 0.0, "round trip {i}");
        } else {
            assert!(e.drift_fitted, "round trip {i}: {e:?}");
            assert!(
                (e.drift_ppm - DRIFT_PPM).abs() < 0.1,
                "round trip {i}: {e:?}"
            );
        }
        // The window of 64 keeps the newest accepted points: the fast ones left are fitted
        // while there are at least 8 of them, then the slow ones.
        let fast_left = 40.min(64 - slow_accepted.min(64));
        let (fitted_rtt_us, fitted) = if fast_left >= MIN_CLASS_POINTS {
            (5000.0, fast_left.min(i as usize + 1))
        } else {
            (10_000.0, slow_accepted.min(64))
        };
        assert_eq!(e.samples, fitted, "round trip {i}");
        // The fitted class's bias: the midpoint is rtt / 2 − 1000 µs after the clock read.
        // (Before the drift is fitted the offset also takes what the clock gained by then.)
        let expected_us = OFFSET_US - k * (fitted_rtt_us / 2.0 - 1000.0);
        let gained_us = if e.drift_fitted {
            0.0
        } else {
            DRIFT_PPM * 1e-6 * (1_000_000.0 + i as f64 * 1_000_000.0)
        };
        assert!(
            (e.offset_us - expected_us).abs() < 2.0 + gained_us,
            "round trip {i}: {e:?}, expected {expected_us}"
        );
    }
    // Slow ones were rejected until the 64-round-trip RTT window held no fast one: from 103 on.
    assert_eq!(slow_accepted, 200 - 103);
    let e = sync.estimate().unwrap();
    assert_eq!((e.rtt_min_us, e.samples), (10_000, 64));
}
