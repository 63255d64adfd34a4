//! What the screen shows, built from [`Update`]s: per-wheel histories and figures, timing,
//! links, recording and HIL progress. Plain data, so layouts are tested on fixed views.

use std::collections::VecDeque;
use std::path::PathBuf;

use rig_hil::analysis::align::find_lags_with;

use crate::update::{Chunk, Motors, Status, Totals, Update};

/// Seconds of history kept per wheel (the widest time window).
pub const HISTORY_S: f64 = 60.0;
/// Seconds of measured and simulated current the live lag is found over.
pub const LAG_WINDOW_S: f64 = 10.0;
/// The largest lag the live estimate looks for, s: the analysis's default.
pub const LAG_MAX_S: f64 = 0.1;
/// Seconds of loop time between two live lag estimates (an FFT correlation of the window, about
/// a millisecond: far from the redraw's budget).
const LAG_EVERY_S: f64 = 1.0;
/// Notes kept for the message line.
const NOTES: usize = 8;

/// One wheel's figures since the recording (or HIL run) started.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WheelStats {
    /// The latest measured current, A.
    pub last_a: Option<f64>,
    /// Sum of measured currents, A (for the mean).
    pub sum_a: f64,
    /// Measured samples counted.
    pub count: u64,
    /// The measured current of largest magnitude, A.
    pub peak_a: f64,
    /// Electrical energy so far, J: supply voltage × |current| × tick period, summed.
    pub energy_j: f64,
    /// Σ|measured| over ticks that have a simulated current too (A summed per tick; from a
    /// stream, its energy in J): only its ratio to `paired_simulated` is read.
    pub paired_measured: f64,
    /// Σ|simulated| over the same ticks, in the same unit.
    pub paired_simulated: f64,
}

impl WheelStats {
    /// Mean measured current, A.
    pub fn mean_a(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_a / self.count as f64)
    }

    /// Mean error of measured against simulated, %: (Σ|measured| − Σ|simulated|) / Σ|simulated|
    /// over the ticks of the HIL run, the two at the same tick (no lag removed).
    pub fn mean_error_pct(&self) -> Option<f64> {
        (self.paired_simulated > 1e-9)
            .then(|| (self.paired_measured - self.paired_simulated) / self.paired_simulated * 100.0)
    }
}

/// One wheel on the screen.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WheelView {
    /// Wheel number.
    pub n: u32,
    /// Its configured `max_current_a`.
    pub max_current_a: Option<f64>,
    /// Measured current (t s, A), oldest first.
    pub measured: VecDeque<(f64, f64)>,
    /// Simulated current (t s, A), oldest first.
    pub simulated: VecDeque<(f64, f64)>,
    /// Measured − simulated, the simulated current taken [`View::lag_s`] earlier once the
    /// lag is known (until then at the same tick) (t s, A).
    pub difference: VecDeque<(f64, f64)>,
    /// Figures.
    pub stats: WheelStats,
}

/// Per link, what the screen works out from successive statuses.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinkRate {
    /// Frames per second over the last status interval.
    pub frames_per_s: f64,
    /// Time of the last status whose frame count had grown, s.
    pub last_seen_s: Option<f64>,
}

/// The recording as the screen shows it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordingView {
    /// The file being written.
    pub file: Option<PathBuf>,
    /// When the recording started (loop time, s).
    pub since_s: f64,
    /// The file's size on disk, bytes (filled in by the terminal loop).
    pub bytes: Option<u64>,
    /// Files the recording has rotated out of so far (the status names a new file each time).
    pub rotations: u32,
    /// The last finished recording's summary line (or error).
    pub last: Option<String>,
}

/// Everything the screen draws.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct View {
    /// The rig's name.
    pub rig_name: String,
    /// Tick period, s.
    pub period_s: f64,
    /// Supply voltage, V (for the energy).
    pub supply_v: f64,
    /// Watching a recording's stream read-only (its socket), instead of running the loop.
    pub attached: Option<String>,
    /// The HIL run `h` starts (`model diff2 on square, 5943 ticks`), if one is configured.
    pub hil_ready: Option<String>,
    /// The HIL run's mean-error limit, %.
    pub limit_mean_error_pct: Option<f64>,
    /// The latest status.
    pub status: Status,
    /// Per wheel.
    pub wheels: Vec<WheelView>,
    /// Per link (same order as `status.links`).
    pub link_rates: Vec<LinkRate>,
    /// The recording.
    pub recording: RecordingView,
    /// Acknowledgements and warnings, newest last.
    pub notes: VecDeque<String>,
    /// Why the run ended, once it has.
    pub ended: Option<String>,
    /// The energies and paired sums come from a watched stream's totals ([`Update::Totals`]),
    /// not from adding up the snapshots.
    pub totals_from_stream: bool,
    /// The lag of the measured current behind the simulated, s, found live over the last
    /// [`LAG_WINDOW_S`] of a HIL run (as the analysis finds it over the whole run): the
    /// difference chart is aligned by it.
    pub lag_s: Option<f64>,
    /// Loop time of the last lag estimate, s.
    pub lag_found_at_s: Option<f64>,
}

impl View {
    /// A view of a rig named `rig_name` with these wheels (number, `max_current_a`).
    pub fn new(
        rig_name: &str,
        period_s: f64,
        supply_v: f64,
        wheels: &[(u32, Option<f64>)],
    ) -> View {
        View {
            rig_name: rig_name.to_string(),
            period_s,
            supply_v,
            wheels: wheels
                .iter()
                .map(|&(n, max_current_a)| WheelView {
                    n,
                    max_current_a,
                    ..WheelView::default()
                })
                .collect(),
            ..View::default()
        }
    }

    /// Take one update in.
    pub fn apply(&mut self, update: Update) {
        match update {
            Update::Chunk(c) => self.add_chunk(&c),
            Update::Status(s) => self.set_status(s),
            Update::RecordingStarted { tick, file } => {
                self.recording.file = Some(file);
                self.recording.since_s = tick as f64 * self.period_s;
                self.recording.bytes = None;
                self.recording.rotations = 0;
                self.reset_stats();
            }
            Update::RecordingFinished(r) => {
                self.recording.last = Some(match r {
                    Ok(s) => s,
                    Err(e) => format!("failed: {e}"),
                });
            }
            Update::Totals(t) => self.set_totals(&t),
            Update::Note(n) => self.note(n),
            Update::Ended(cause) => {
                self.note(format!("the run has ended: {cause}"));
                self.ended = Some(cause);
                self.recording.file = None;
            }
        }
    }

    /// Add a note to the message line.
    pub fn note(&mut self, text: String) {
        if self.notes.len() == NOTES {
            self.notes.pop_front();
        }
        self.notes.push_back(text);
    }

    /// The figures restart (a new recording, a new HIL run).
    pub fn reset_stats(&mut self) {
        for w in &mut self.wheels {
            w.stats = WheelStats::default();
        }
    }

    fn add_chunk(&mut self, c: &Chunk) {
        let n = self.wheels.len();
        if n == 0
            || c.measured_a.len() != c.len() * n
            || c.simulated_a.len() != c.len() * n
            || !(c.measured_t_s.is_empty() || c.measured_t_s.len() == c.len() * n)
        {
            return;
        }
        let count_energy = !self.totals_from_stream;
        for (k, &t) in c.t_s.iter().enumerate() {
            for (i, w) in self.wheels.iter_mut().enumerate() {
                let m = c.measured_a[k * n + i];
                let s = c.simulated_a[k * n + i];
                if s.is_finite() {
                    w.simulated.push_back((t, s));
                }
                if m.is_finite() {
                    // At the time it was taken, in order: a sample is never drawn before the
                    // one it followed (a clock estimate that moved on may say so by µs).
                    let taken = c
                        .measured_t_s
                        .get(k * n + i)
                        .copied()
                        .filter(|x| x.is_finite())
                        .unwrap_or(t);
                    let t = w.measured.back().map_or(taken, |p| taken.max(p.0));
                    w.measured.push_back((t, m));
                    let st = &mut w.stats;
                    st.last_a = Some(m);
                    st.sum_a += m;
                    st.count += 1;
                    if m.abs() > st.peak_a.abs() {
                        st.peak_a = m;
                    }
                    if count_energy {
                        st.energy_j += self.supply_v * m.abs() * self.period_s;
                    }
                    let earlier = value_at(&w.simulated, t - self.lag_s.unwrap_or(0.0));
                    if let Some(e) = earlier {
                        w.difference.push_back((t, m - e));
                    }
                    if s.is_finite() && count_energy {
                        w.stats.paired_measured += m.abs();
                        w.stats.paired_simulated += s.abs();
                    }
                }
            }
        }
        if let Some(&newest) = c.t_s.last() {
            let oldest = newest - HISTORY_S;
            for w in &mut self.wheels {
                for q in [&mut w.measured, &mut w.simulated, &mut w.difference] {
                    while q.front().is_some_and(|p| p.0 < oldest) {
                        q.pop_front();
                    }
                }
            }
            let due = self
                .lag_found_at_s
                .is_none_or(|at| newest - at >= LAG_EVERY_S || newest < at);
            if due && self.wheels.iter().any(|w| !w.simulated.is_empty()) {
                self.lag_found_at_s = Some(newest);
                self.find_lag(newest);
            }
        }
    }

    /// The stream's own energies, in place of adding up snapshots.
    fn set_totals(&mut self, totals: &[Totals]) {
        for (w, t) in self.wheels.iter_mut().zip(totals) {
            if let Some(e) = t.energy_j {
                w.stats.energy_j = e;
            }
            if let Some((m, s)) = t.paired_j {
                w.stats.paired_measured = m;
                w.stats.paired_simulated = s;
            }
        }
    }

    /// The lag of the measured current behind the simulated over the last [`LAG_WINDOW_S`], as
    /// the analysis finds it (the peak of the wheels' mean cross-correlation); when it is found,
    /// the difference chart is redrawn with it. A window the correlation cannot place (a long
    /// straight at constant current) keeps the last lag. Snapshots of a watched stream (100 ms
    /// apart) cannot place a lag of milliseconds: no lag there.
    fn find_lag(&mut self, newest: f64) {
        let step = self.period_s;
        let max_lag = (LAG_MAX_S / step).round() as usize;
        if max_lag < 2 {
            return;
        }
        let from = newest - LAG_WINDOW_S;
        let mut series: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        for w in &self.wheels {
            // On the simulated current's ticks, the measured current read at that time, linear
            // between the samples around it (as the analysis resamples it), so a sample counts
            // at the time it was taken, not at the tick it arrived for.
            let start = w.simulated.partition_point(|p| p.0 < from);
            let mut m = Vec::with_capacity(w.simulated.len() - start);
            let mut s = Vec::with_capacity(m.capacity());
            for &(t, sim) in w.simulated.range(start..) {
                if let Some(v) = value_at(&w.measured, t) {
                    m.push(v);
                    s.push(sim);
                }
            }
            if m.len() >= 4 * max_lag {
                series.push((m, s));
            }
        }
        if series.is_empty() {
            return;
        }
        let pairs: Vec<(&[f64], &[f64])> = series
            .iter()
            .map(|(m, s)| (m.as_slice(), s.as_slice()))
            .collect();
        let names = vec!["wheel"; pairs.len()];
        let Ok((_, overall)) = find_lags_with(&names, &pairs, max_lag, step, false) else {
            return;
        };
        if !overall.lag_s.is_finite() {
            return;
        }
        self.lag_s = Some(overall.lag_s);
        for w in &mut self.wheels {
            let WheelView {
                measured,
                simulated,
                difference,
                ..
            } = w;
            difference.clear();
            difference.extend(
                measured
                    .iter()
                    .filter_map(|&(t, m)| Some((t, m - value_at(simulated, t - overall.lag_s)?))),
            );
        }
    }

    fn set_status(&mut self, s: Status) {
        let dt_s = s.t_s - self.status.t_s;
        let mut rates = Vec::with_capacity(s.links.len());
        for link in &s.links {
            let before = self
                .status
                .links
                .iter()
                .position(|l| l.name == link.name)
                .map(|i| (&self.status.links[i], self.link_rates.get(i)));
            let rate = match before {
                Some((b, r)) if dt_s > 0.0 => {
                    let grew = link.health.frames > b.health.frames;
                    LinkRate {
                        frames_per_s: link.health.frames.saturating_sub(b.health.frames) as f64
                            / dt_s,
                        last_seen_s: if grew {
                            Some(s.t_s)
                        } else {
                            r.and_then(|r| r.last_seen_s)
                        },
                    }
                }
                Some((_, r)) => r.cloned().unwrap_or_default(),
                None => LinkRate {
                    frames_per_s: 0.0,
                    last_seen_s: (link.health.frames > 0).then_some(s.t_s),
                },
            };
            rates.push(rate);
        }
        self.link_rates = rates;
        if let (Some(_), Motors::Hil { first_tick, .. }) = (&s.file, &s.motors) {
            // A new HIL run: its figures start at its first tick.
            let new_run = !matches!(&self.status.motors, Motors::Hil { first_tick: f, .. } if f == first_tick);
            if new_run {
                self.reset_stats();
            }
        }
        match (&s.file, &self.recording.file) {
            (None, _) => self.recording.file = None,
            // Attached to a stream: the file is known from the status alone.
            (Some(_), None) => self.recording.file = s.file.clone(),
            // The recording went on into its next file (rotation by time or size).
            (Some(now), Some(was)) if now != was => {
                self.recording.file = s.file.clone();
                self.recording.bytes = None;
                self.recording.rotations += 1;
            }
            _ => {}
        }
        self.status = s;
    }

    /// Seconds left of the HIL run and its progress 0…1, during one.
    pub fn hil_progress(&self) -> Option<(f64, f64)> {
        let Motors::Hil {
            first_tick, ticks, ..
        } = &self.status.motors
        else {
            return None;
        };
        let done = self.status.tick.saturating_sub(*first_tick).min(*ticks);
        let left_s = (ticks - done) as f64 * self.period_s;
        Some((left_s, done as f64 / (*ticks).max(1) as f64))
    }
}

/// A current's value at time `t`, linear between its points (t s, A; in time order); `None`
/// outside them.
fn value_at(series: &VecDeque<(f64, f64)>, t: f64) -> Option<f64> {
    let i = series.partition_point(|p| p.0 < t);
    let after = series.get(i)?;
    if (after.0 - t).abs() < 1e-9 {
        return Some(after.1);
    }
    let before = series.get(i.checked_sub(1)?)?;
    let f = (t - before.0) / (after.0 - before.0);
    Some(before.1 + (after.1 - before.1) * f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_of_a_chunk() {
        let mut v = View::new("t", 0.005, 12.0, &[(1, None), (2, Some(1.0))]);
        v.apply(Update::Chunk(Chunk {
            ticks: vec![0, 1],
            t_s: vec![0.0, 0.005],
            measured_a: vec![0.5, -1.0, 0.3, f64::NAN],
            simulated_a: vec![0.4, f64::NAN, 0.2, f64::NAN],
            measured_t_s: Vec::new(),
        }));
        let w1 = &v.wheels[0].stats;
        assert_eq!(w1.count, 2);
        assert!((w1.mean_a().unwrap() - 0.4).abs() < 1e-12);
        assert_eq!(w1.peak_a, 0.5);
        // 12 V × (0.5 + 0.3) A × 5 ms.
        assert!((w1.energy_j - 0.048).abs() < 1e-12);
        // (0.8 − 0.6) / 0.6.
        assert!((w1.mean_error_pct().unwrap() - 100.0 / 3.0).abs() < 1e-9);
        let w2 = &v.wheels[1].stats;
        assert_eq!((w2.count, w2.peak_a, w2.last_a), (1, -1.0, Some(-1.0)));
        assert_eq!(w2.mean_error_pct(), None);
        assert_eq!(v.wheels[0].difference.len(), 2);
    }

    #[test]
    fn history_keeps_the_last_minute() {
        let mut v = View::new("t", 0.5, 12.0, &[(1, None)]);
        for k in 0..200u64 {
            let t = k as f64 * 0.5;
            v.apply(Update::Chunk(Chunk {
                ticks: vec![k],
                t_s: vec![t],
                measured_a: vec![1.0],
                simulated_a: vec![f64::NAN],
                measured_t_s: Vec::new(),
            }));
        }
        let m = &v.wheels[0].measured;
        assert_eq!(m.back().unwrap().0, 99.5);
        assert_eq!(m.front().unwrap().0, 39.5);
    }

    /// A smooth current with something to correlate (a jump inside a tick would be placed at
    /// the tick after it, whatever the lag: see docs/hil.md).
    fn current(t: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI;
        0.3 + 0.2 * (w * 1.3 * t).sin()
            + 0.1 * (w * 3.7 * t + 1.0).sin()
            + 0.05 * (w * 0.31 * t).sin()
    }

    #[test]
    fn the_difference_is_aligned_by_the_lag_found_live() {
        let period = 0.005;
        let lag = 0.0075;
        let mut v = View::new("t", period, 12.0, &[(1, None), (2, None)]);
        let mut same_tick_sq = 0.0;
        let ticks = 2400u64;
        for k in 0..ticks {
            let t = k as f64 * period;
            // Wheel 2 runs at half the current; both lag the model by 7.5 ms.
            let (m1, m2) = (current(t - lag), 0.5 * current(t - lag));
            same_tick_sq += (m1 - current(t)).powi(2);
            v.apply(Update::Chunk(Chunk {
                ticks: vec![k],
                t_s: vec![t],
                measured_a: vec![m1, m2],
                simulated_a: vec![current(t), 0.5 * current(t)],
                measured_t_s: Vec::new(),
            }));
        }
        let found = v.lag_s.expect("a lag");
        assert!((found - lag).abs() < 0.5e-3, "lag {found}");
        // Aligned, the difference is the interpolation's error only: far below the same tick's.
        let d = &v.wheels[0].difference;
        let aligned_rms = (d.iter().map(|p| p.1 * p.1).sum::<f64>() / d.len() as f64).sqrt();
        let same_tick_rms = (same_tick_sq / ticks as f64).sqrt();
        assert!(
            aligned_rms < 0.2 * same_tick_rms,
            "aligned {aligned_rms} vs same tick {same_tick_rms}"
        );
        assert!(d.len() as u64 >= ticks - 2);
    }

    #[test]
    fn the_live_lag_counts_a_sample_at_the_time_it_was_taken_not_its_tick() {
        // Each sample is taken 1.6 ms before the tick it arrives for (as a PTY module's are on
        // the mock rig), and the current lags the model by 7.5 ms. Placed at its tick, the lag
        // reads 1.6 ms late; at the time it was taken, as the analysis places it, it does not.
        let (period, lag, early) = (0.005, 0.0075, 0.0016);
        let found = |with_times: bool| {
            let mut v = View::new("t", period, 12.0, &[(1, None)]);
            for k in 0..2400u64 {
                let t = k as f64 * period;
                v.apply(Update::Chunk(Chunk {
                    ticks: vec![k],
                    t_s: vec![t],
                    measured_a: vec![current(t - early - lag)],
                    simulated_a: vec![current(t)],
                    measured_t_s: if with_times {
                        vec![t - early]
                    } else {
                        Vec::new()
                    },
                }));
            }
            v.lag_s.expect("a lag")
        };
        let (taken, ticked) = (found(true), found(false));
        assert!((taken - lag).abs() < 0.3e-3, "lag {taken}");
        assert!((ticked - (lag + early)).abs() < 0.3e-3, "lag {ticked}");
    }

    #[test]
    fn a_streams_snapshots_are_too_sparse_for_a_lag() {
        let mut v = View::new("t", 0.1, 12.0, &[(1, None)]);
        for k in 0..300u64 {
            let t = k as f64 * 0.1;
            v.apply(Update::Chunk(Chunk {
                ticks: vec![k],
                t_s: vec![t],
                measured_a: vec![current(t - 0.0075)],
                simulated_a: vec![current(t)],
                measured_t_s: Vec::new(),
            }));
        }
        assert_eq!(v.lag_s, None);
        // Same-tick difference.
        let (t, d) = *v.wheels[0].difference.back().unwrap();
        assert!((d - (current(t - 0.0075) - current(t))).abs() < 1e-12);
    }
}
