//! What the screen shows, built from [`Update`]s: per-wheel histories and figures, timing,
//! links, recording and HIL progress. Plain data, so layouts are tested on fixed views.

use std::collections::VecDeque;
use std::path::PathBuf;

use crate::update::{Chunk, Motors, Status, Update};

/// Seconds of history kept per wheel (the widest time window).
pub const HISTORY_S: f64 = 60.0;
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
    /// Σ|measured| over ticks that have a simulated current too, A.
    pub paired_measured_a: f64,
    /// Σ|simulated| over the same ticks, A.
    pub paired_simulated_a: f64,
}

impl WheelStats {
    /// Mean measured current, A.
    pub fn mean_a(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_a / self.count as f64)
    }

    /// Mean error of measured against simulated, %: (Σ|measured| − Σ|simulated|) / Σ|simulated|
    /// over the ticks of the HIL run, the two at the same tick (no lag removed).
    pub fn mean_error_pct(&self) -> Option<f64> {
        (self.paired_simulated_a > 1e-9).then(|| {
            (self.paired_measured_a - self.paired_simulated_a) / self.paired_simulated_a * 100.0
        })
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
    /// Measured − simulated at the same tick (t s, A).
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
        if n == 0 || c.measured_a.len() != c.len() * n || c.simulated_a.len() != c.len() * n {
            return;
        }
        for (k, &t) in c.t_s.iter().enumerate() {
            for (i, w) in self.wheels.iter_mut().enumerate() {
                let m = c.measured_a[k * n + i];
                let s = c.simulated_a[k * n + i];
                if m.is_finite() {
                    w.measured.push_back((t, m));
                    let st = &mut w.stats;
                    st.last_a = Some(m);
                    st.sum_a += m;
                    st.count += 1;
                    if m.abs() > st.peak_a.abs() {
                        st.peak_a = m;
                    }
                    st.energy_j += self.supply_v * m.abs() * self.period_s;
                }
                if s.is_finite() {
                    w.simulated.push_back((t, s));
                    if m.is_finite() {
                        w.difference.push_back((t, m - s));
                        w.stats.paired_measured_a += m.abs();
                        w.stats.paired_simulated_a += s.abs();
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
            }));
        }
        let m = &v.wheels[0].measured;
        assert_eq!(m.back().unwrap().0, 99.5);
        assert_eq!(m.front().unwrap().0, 39.5);
    }
}
