//! How long to spin before a deadline: learned from how late the OS wakes the tick thread.
//!
//! After each sleep the scheduler tells [`SpinLearner::observe`] how late the wake-up came
//! behind the time it asked for. The learner keeps the last `window` wake-ups in a log-linear
//! histogram (16 buckets per power of two, ≤ 6 % wide, rounded up) and spins for their
//! `quantile` plus a margin, within `min_spin … max_spin`. A burst of late wake-ups raises the
//! spin as soon as it reaches the quantile (a dozen wake-ups at 0.995 of 2 000); the spin comes
//! down again once the burst has left the window. Everything here is arithmetic on the values it
//! is given, so it is tested without a clock.
//!
//! ```
//! use std::time::Duration;
//! use rig_daq::scheduler::{AdaptiveOptions, SpinLearner};
//!
//! let mut l = SpinLearner::new(AdaptiveOptions::default());
//! for _ in 0..2_000 {
//!     l.observe(Duration::from_micros(130)); // the OS wakes 130 µs late, every time
//! }
//! // 130 µs (its bucket's upper edge: 135 µs) + the 50 µs margin.
//! assert_eq!(l.spin(), Duration::from_micros(185));
//! ```

use std::time::Duration;

/// The adaptive spin's knobs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveOptions {
    /// The quantile of the wake-up latency to cover (0.995: one wake-up in 200 may land behind
    /// the spin and make its tick late).
    pub quantile: f64,
    /// Added to the learned quantile: the spin loop's own start-up, a little slack.
    pub margin: Duration,
    /// The least spin, whatever was learned.
    pub min_spin: Duration,
    /// The most spin: the CPU budget's ceiling (a burst of stalls would otherwise have the
    /// thread spin most of the period; under `SCHED_FIFO` that starves the other core's work).
    /// Also never more than half the period.
    pub max_spin: Duration,
    /// Wake-ups remembered (2 000: the last 10 s at 5 ms).
    pub window: usize,
    /// The spin until `warmup` wake-ups are known.
    pub initial_spin: Duration,
    /// Wake-ups observed before the learned spin is used.
    pub warmup: usize,
}

impl Default for AdaptiveOptions {
    fn default() -> Self {
        AdaptiveOptions {
            quantile: 0.995,
            margin: Duration::from_micros(50),
            min_spin: Duration::from_micros(20),
            max_spin: Duration::from_millis(2),
            window: 2_000,
            initial_spin: Duration::from_millis(1),
            warmup: 50,
        }
    }
}

/// Buckets of 1 µs below 32 µs, then 16 per power of two up to 2^26 µs (67 s).
const LINEAR: u64 = 32;
const SUB: u64 = 16;
const TOP_EXP: u64 = 26;
const BUCKETS: usize = (LINEAR + (TOP_EXP - 5 + 1) * SUB) as usize;

/// The bucket of a latency of `us` microseconds.
fn bucket_of(us: u64) -> usize {
    let us = us.min((1 << (TOP_EXP + 1)) - 1);
    if us < LINEAR {
        return us as usize;
    }
    let e = u64::from(63 - us.leading_zeros());
    let sub = (us >> (e - 4)) & (SUB - 1);
    (LINEAR + (e - 5) * SUB + sub) as usize
}

/// The largest latency, µs, that falls in bucket `b` (so a quantile is never under-estimated).
fn bucket_upper_us(b: usize) -> u64 {
    let b = b as u64;
    if b < LINEAR {
        return b;
    }
    let j = b - LINEAR;
    let e = j / SUB + 5;
    let sub = j % SUB;
    let width = 1 << (e - 4);
    ((SUB + sub) << (e - 4)) + width - 1
}

/// Learns the OS's wake-up latency and says how long to spin. See the module docs.
#[derive(Clone, Debug)]
pub struct SpinLearner {
    options: AdaptiveOptions,
    /// The last `window` wake-ups' buckets, oldest at `next` once full.
    ring: Vec<u16>,
    next: usize,
    counts: Vec<u32>,
    observed: u64,
    spin: Duration,
}

impl SpinLearner {
    /// A learner that knows nothing yet (it spins `initial_spin`).
    pub fn new(options: AdaptiveOptions) -> SpinLearner {
        let window = options.window.max(1);
        SpinLearner {
            options,
            ring: Vec::with_capacity(window),
            next: 0,
            counts: vec![0; BUCKETS],
            observed: 0,
            spin: options
                .initial_spin
                .max(options.min_spin)
                .min(options.max_spin),
        }
    }

    /// The options it was made with.
    pub fn options(&self) -> &AdaptiveOptions {
        &self.options
    }

    /// How long to spin before the next deadline.
    pub fn spin(&self) -> Duration {
        self.spin
    }

    /// Wake-ups observed so far (all of them, not only those in the window).
    pub fn observed(&self) -> u64 {
        self.observed
    }

    /// The learned quantile of the wake-up latency over the window (rounded up to its bucket's
    /// edge, 1 µs resolution); `None` before any wake-up.
    pub fn latency_quantile(&self) -> Option<Duration> {
        let n = self.ring.len();
        if n == 0 {
            return None;
        }
        // Up to `above` wake-ups may lie beyond the quantile.
        let q = self.options.quantile.clamp(0.0, 1.0);
        let above = ((1.0 - q) * n as f64).floor() as u64;
        let mut seen = 0u64;
        for b in (0..BUCKETS).rev() {
            seen += u64::from(self.counts[b]);
            if seen > above {
                return Some(Duration::from_micros(bucket_upper_us(b)));
            }
        }
        Some(Duration::ZERO)
    }

    /// One wake-up came `latency` behind the time asked for.
    pub fn observe(&mut self, latency: Duration) {
        let us = u64::try_from(latency.as_nanos().div_ceil(1_000)).unwrap_or(u64::MAX);
        let b = bucket_of(us);
        let window = self.options.window.max(1);
        if self.ring.len() < window {
            self.ring.push(b as u16);
        } else {
            let old = usize::from(self.ring[self.next]);
            self.counts[old] -= 1;
            self.ring[self.next] = b as u16;
            self.next = (self.next + 1) % window;
        }
        self.counts[b] += 1;
        self.observed += 1;
        if self.observed >= self.options.warmup as u64 {
            let q = self.latency_quantile().unwrap_or_default();
            self.spin = (q + self.options.margin)
                .max(self.options.min_spin)
                .min(self.options.max_spin);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const US: Duration = Duration::from_micros(1);

    fn learner(window: usize) -> SpinLearner {
        SpinLearner::new(AdaptiveOptions {
            window,
            warmup: 10,
            ..AdaptiveOptions::default()
        })
    }

    #[test]
    fn buckets_cover_every_latency_and_are_at_most_a_sixteenth_wide() {
        let mut last = 0;
        for us in 0..200_000u64 {
            let b = bucket_of(us);
            assert!(b >= last, "buckets rise with the latency ({us} µs)");
            last = b;
            let upper = bucket_upper_us(b);
            assert!(upper >= us, "{us} µs lies under its bucket's edge {upper}");
            assert!(upper <= us + us / 16, "{us} µs: edge {upper} too far");
        }
        assert!(bucket_of(u64::MAX) < BUCKETS);
        assert_eq!(bucket_upper_us(bucket_of(130)), 135);
    }

    #[test]
    fn before_the_warmup_it_spins_the_initial_spin() {
        let mut l = learner(100);
        assert_eq!(l.spin(), Duration::from_millis(1));
        assert_eq!(l.latency_quantile(), None);
        for _ in 0..9 {
            l.observe(100 * US);
        }
        assert_eq!(l.spin(), Duration::from_millis(1));
        l.observe(100 * US);
        // 100 µs (bucket edge 103 µs) + 50 µs.
        assert_eq!(l.spin(), 153 * US);
    }

    #[test]
    fn the_spin_covers_the_quantile_not_the_largest_wake_up() {
        // 2 000 wake-ups: 1 980 at 100 µs, 10 at 800 µs, 10 at 3 ms. At 0.995, 10 may lie
        // beyond: the 3 ms ones; the 800 µs ones are covered.
        let mut l = learner(2_000);
        for k in 0..2_000 {
            let late = match k % 200 {
                0 => 3_000,
                100 => 800,
                _ => 100,
            };
            l.observe(late * US);
        }
        assert_eq!(l.latency_quantile(), Some(831 * US));
        assert_eq!(l.spin(), 881 * US);
    }

    #[test]
    fn a_burst_raises_the_spin_at_once_and_it_falls_when_the_burst_leaves_the_window() {
        let mut l = learner(1_000);
        for _ in 0..1_000 {
            l.observe(80 * US);
        }
        assert_eq!(l.spin(), 133 * US); // 80 µs → edge 83 µs, + 50 µs
                                        // A burst: the 6th wake-up at 1.5 ms is beyond the 5 the quantile (0.995 of 1 000)
                                        // leaves out, so the spin rises to the burst's latency.
        for k in 1..=6 {
            l.observe(1_500 * US);
            let expect = if k <= 5 { 133 } else { 1_535 + 50 };
            assert_eq!(l.spin(), expect * US, "after {k} late wake-ups");
        }
        // 994 quiet wake-ups later the burst is still in the window ...
        for _ in 0..994 {
            l.observe(80 * US);
        }
        assert_eq!(l.spin(), 1_585 * US);
        // ... and one more pushes its first wake-up out: 5 left, the quantile is quiet again.
        l.observe(80 * US);
        assert_eq!(l.spin(), 133 * US);
    }

    #[test]
    fn the_spin_stays_within_its_bounds() {
        let mut l = learner(100);
        for _ in 0..100 {
            l.observe(Duration::from_millis(40));
        }
        assert_eq!(l.spin(), Duration::from_millis(2));
        for _ in 0..100 {
            l.observe(Duration::ZERO);
        }
        // 0 + 50 µs margin is above the 20 µs floor.
        assert_eq!(l.spin(), 50 * US);
        let mut tight = SpinLearner::new(AdaptiveOptions {
            margin: Duration::ZERO,
            warmup: 1,
            ..AdaptiveOptions::default()
        });
        tight.observe(3 * US);
        assert_eq!(tight.spin(), 20 * US);
        assert_eq!(tight.observed(), 1);
    }
}
