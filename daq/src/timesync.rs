//! A drive module's clock against the host clock, from `TIME_SYNC` round trips (sans-IO).
//!
//! Each round trip gives a triple: the host time the `TIME_SYNC` left, the host time its
//! `TIME_SYNC_REPLY` was read, and the module clock in the reply. As in NTP, the module read its
//! clock at the round trip's host midpoint, give or take half the round trip; a round trip much
//! slower than the best recent ones (it waited in a queue) is rejected. The accepted points of a
//! sliding window are fitted by least squares to `module = offset + (1 + drift) × host`.
//!
//! A constant asymmetry between the two directions shifts the offset by half the difference and
//! no two-way method can see it; the drift is not affected.
//!
//! ```
//! use std::time::Duration;
//! use rig_daq::timesync::{TimeSync, TimeSyncConfig};
//!
//! let mut sync = TimeSync::new(TimeSyncConfig::default());
//! for k in 0..20u64 {
//!     let send = Duration::from_secs(k);
//!     // The module runs 50 ppm fast from 1000 µs and answers 100 µs after the send.
//!     let module_us = 1000 + (send.as_micros() as u64 + 100) * 1_000_050 / 1_000_000;
//!     sync.observe(send, send + Duration::from_micros(200), module_us);
//! }
//! let e = sync.estimate().unwrap();
//! assert!(e.drift_fitted);
//! assert!((e.drift_ppm - 50.0).abs() < 0.1);
//! assert!((e.offset_us - 1000.0).abs() < 2.0);
//! ```

use std::collections::VecDeque;
use std::time::Duration;

/// Points a round-trip class needs before the fit prefers it to a slower class (see
/// [`TimeSync`]'s fit).
pub const MIN_CLASS_POINTS: usize = 8;

/// How the estimator filters and fits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeSyncConfig {
    /// Accepted round trips the fit uses (the most recent ones).
    pub window: usize,
    /// Round trips (accepted or not) whose fastest sets the rejection limit.
    pub rtt_window: usize,
    /// A round trip slower than `rtt_factor × fastest recent + rtt_slack` is rejected.
    pub rtt_factor: f64,
    /// See `rtt_factor`: keeps a few µs of jitter from rejecting everything on a fast link.
    pub rtt_slack: Duration,
    /// Below this host-time span the points cannot tell drift from jitter: drift is taken as 0
    /// and only the offset is fitted.
    pub min_drift_span: Duration,
    /// Nor with fewer round trips than this, whatever their span: four midpoints scattered by
    /// a millisecond over half a second fit a slope thousands of ppm off.
    pub min_drift_points: usize,
}

impl Default for TimeSyncConfig {
    fn default() -> Self {
        TimeSyncConfig {
            window: 64,
            rtt_window: 64,
            rtt_factor: 1.5,
            rtt_slack: Duration::from_micros(100),
            min_drift_span: Duration::from_millis(500),
            min_drift_points: MIN_CLASS_POINTS,
        }
    }
}

/// What [`TimeSync::observe`] did with a round trip.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Used in the fit.
    Accepted,
    /// Slower than the limit set by the fastest recent round trips.
    SlowRoundTrip {
        /// This round trip, µs.
        rtt_us: u64,
        /// The limit it exceeded, µs.
        limit_us: u64,
    },
    /// The reply was read before the request left: the caller paired the wrong times.
    Backwards {
        /// Send time, µs.
        send_us: u64,
        /// Receive time, µs.
        recv_us: u64,
    },
}

/// A module clock against the host clock.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClockEstimate {
    /// The module clock at host time zero, µs.
    pub offset_us: f64,
    /// Module clock rate error, ppm (positive: the module runs fast).
    pub drift_ppm: f64,
    /// Fastest round trip among the recent ones, µs.
    pub rtt_min_us: u64,
    /// Median round trip among the recent ones, µs.
    pub rtt_p50_us: u64,
    /// Round trips the fit used.
    pub samples: usize,
    /// False while the round trips span less than [`TimeSyncConfig::min_drift_span`] or are
    /// fewer than [`TimeSyncConfig::min_drift_points`]: then `drift_ppm` is 0 by assumption,
    /// not measured.
    pub drift_fitted: bool,
}

impl ClockEstimate {
    /// The module clock at host time `host`, µs.
    pub fn module_time_us_at(&self, host: Duration) -> f64 {
        self.offset_us + (1.0 + self.drift_ppm * 1e-6) * host.as_secs_f64() * 1e6
    }

    /// The host time at which the module clock read `module_time_us`; `None` before host time
    /// zero.
    pub fn host_time_of(&self, module_time_us: u64) -> Option<Duration> {
        let host_us = (module_time_us as f64 - self.offset_us) / (1.0 + self.drift_ppm * 1e-6);
        Duration::try_from_secs_f64(host_us * 1e-6).ok()
    }
}

/// One accepted round trip: host midpoint and module time, µs.
#[derive(Clone, Copy, Debug)]
struct Point {
    host_us: f64,
    module_us: f64,
    rtt_us: u64,
}

/// The estimator. Feed it with [`observe`](TimeSync::observe), read it with
/// [`estimate`](TimeSync::estimate).
#[derive(Clone, Debug)]
pub struct TimeSync {
    config: TimeSyncConfig,
    points: VecDeque<Point>,
    rtts: VecDeque<u64>,
    rejected: u64,
    estimate: Option<ClockEstimate>,
}

impl TimeSync {
    /// An estimator with no round trips yet.
    pub fn new(config: TimeSyncConfig) -> Self {
        TimeSync {
            config: TimeSyncConfig {
                window: config.window.max(2),
                rtt_window: config.rtt_window.max(1),
                ..config
            },
            points: VecDeque::new(),
            rtts: VecDeque::new(),
            rejected: 0,
            estimate: None,
        }
    }

    /// Take one round trip: sent at host time `send`, reply read at `recv`, the module clock in
    /// the reply `module_time_us` (unwrapped).
    pub fn observe(&mut self, send: Duration, recv: Duration, module_time_us: u64) -> Verdict {
        let (send_us, recv_us) = (send.as_micros() as u64, recv.as_micros() as u64);
        if recv < send {
            self.rejected += 1;
            return Verdict::Backwards { send_us, recv_us };
        }
        let rtt_us = recv_us - send_us;
        if self.rtts.len() == self.config.rtt_window {
            self.rtts.pop_front();
        }
        self.rtts.push_back(rtt_us);
        let limit_us = self.limit_us();
        // Points that a faster link has since made look slow leave the fit too.
        self.points.retain(|p| p.rtt_us <= limit_us);
        let verdict = if rtt_us > limit_us {
            self.rejected += 1;
            Verdict::SlowRoundTrip { rtt_us, limit_us }
        } else {
            if self.points.len() == self.config.window {
                self.points.pop_front();
            }
            let mid = send + (recv - send) / 2;
            self.points.push_back(Point {
                host_us: mid.as_secs_f64() * 1e6,
                module_us: module_time_us as f64,
                rtt_us,
            });
            Verdict::Accepted
        };
        self.estimate = self.fit();
        verdict
    }

    /// The current estimate; `None` before the first accepted round trip.
    pub fn estimate(&self) -> Option<ClockEstimate> {
        self.estimate
    }

    /// The module clock at host time zero, µs (see [`ClockEstimate::offset_us`]).
    pub fn offset_us(&self) -> Option<f64> {
        self.estimate.map(|e| e.offset_us)
    }

    /// Module clock rate error, ppm (see [`ClockEstimate::drift_ppm`]).
    pub fn drift_ppm(&self) -> Option<f64> {
        self.estimate.map(|e| e.drift_ppm)
    }

    /// The host time of a module time (see [`ClockEstimate::host_time_of`]).
    pub fn host_time_of(&self, module_time_us: u64) -> Option<Duration> {
        self.estimate.and_then(|e| e.host_time_of(module_time_us))
    }

    /// Round trips rejected so far (slow or backwards).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    fn limit_us(&self) -> u64 {
        self.class_limit_us(self.rtts.iter().copied().min().unwrap_or(0))
    }

    /// A round trip's limit given the fastest of its class, µs.
    fn class_limit_us(&self, best_us: u64) -> u64 {
        (best_us as f64 * self.config.rtt_factor) as u64 + self.config.rtt_slack.as_micros() as u64
    }

    /// The points of one round-trip class: those close to the fastest of `points`.
    fn class_of<'a>(&self, points: impl Iterator<Item = &'a Point> + Clone) -> Vec<Point> {
        let Some(best_us) = points.clone().map(|p| p.rtt_us).min() else {
            return Vec::new();
        };
        let limit_us = self.class_limit_us(best_us);
        points.filter(|p| p.rtt_us <= limit_us).copied().collect()
    }

    /// The round-trip class the fit uses (see [`TimeSync::fit`]).
    fn fitted_points(&self) -> Option<Vec<Point>> {
        let mut points = self.class_of(self.points.iter());
        if points.len() < MIN_CLASS_POINTS && points.len() < self.points.len() {
            let limit_us = self.class_limit_us(points.iter().map(|p| p.rtt_us).min()?);
            points = self.class_of(self.points.iter().filter(|p| p.rtt_us > limit_us));
        }
        Some(points)
    }

    /// The estimate with its drift taken from elsewhere (a [`DelayEnvelope`] of the module's
    /// samples, steadier than a few round trips a second): the offset fitted over the same
    /// round trips with that slope. `None` before the first accepted round trip.
    pub fn estimate_with_drift(&self, drift_ppm: f64) -> Option<ClockEstimate> {
        let e = self.estimate?;
        let points = self.fitted_points()?;
        let slope = 1.0 + drift_ppm * 1e-6;
        let offset_us = points
            .iter()
            .map(|p| p.module_us - slope * p.host_us)
            .sum::<f64>()
            / points.len().max(1) as f64;
        Some(ClockEstimate {
            offset_us,
            drift_ppm,
            drift_fitted: true,
            ..e
        })
    }

    /// Least squares over the window, around the first point so the sums stay small.
    ///
    /// Only one round-trip class is fitted: a link whose round trips turned slower for good
    /// (accepted once the fast ones left the RTT window) must not mix two midpoint biases,
    /// which would read as drift. The fastest class is fitted while it has
    /// [`MIN_CLASS_POINTS`]; then the slower one that is pushing it out of the window.
    fn fit(&self) -> Option<ClockEstimate> {
        let points = self.fitted_points()?;
        let first = *points.first()?;
        let last = *points.last()?;
        let n = points.len() as f64;
        let (mut sx, mut sy) = (0.0, 0.0);
        for p in &points {
            sx += p.host_us - first.host_us;
            sy += p.module_us - first.module_us;
        }
        let (mx, my) = (sx / n, sy / n);
        let span_us = last.host_us - first.host_us;
        let drift_fitted = span_us >= self.config.min_drift_span.as_secs_f64() * 1e6
            && points.len() >= self.config.min_drift_points.max(2);
        let slope = if drift_fitted {
            let (mut sxx, mut sxy) = (0.0, 0.0);
            for p in &points {
                let dx = p.host_us - first.host_us - mx;
                sxx += dx * dx;
                sxy += dx * (p.module_us - first.module_us - my);
            }
            if sxx > 0.0 {
                sxy / sxx
            } else {
                1.0
            }
        } else {
            1.0
        };
        let mut sorted: Vec<u64> = self.rtts.iter().copied().collect();
        sorted.sort_unstable();
        Some(ClockEstimate {
            offset_us: first.module_us + my - slope * (first.host_us + mx),
            drift_ppm: (slope - 1.0) * 1e6,
            rtt_min_us: sorted.first().copied().unwrap_or(0),
            rtt_p50_us: sorted.get(sorted.len() / 2).copied().unwrap_or(0),
            samples: points.len(),
            drift_fitted,
        })
    }
}

mod envelope;
pub use envelope::{DelayEnvelope, MIN_BINS};

#[cfg(test)]
mod tests;
