//! What a finished recording did, and the one summary line `rig record` prints for it.

use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

use super::files::Recovered;
use crate::scheduler::TimingStats;
use crate::timesync::ClockEstimate;

/// Samples lost, by cause. Each cause counts samples, not events.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Drops {
    /// Gaps in drive modules' sample sequence numbers.
    pub sequence_gaps: u64,
    /// Host-paced samples of ticks that did not happen (missed ticks × samples per tick).
    pub missed_ticks: u64,
    /// Samples of polls that failed (bus or link errors).
    pub bus_errors: u64,
    /// Samples dropped because the recorder thread was behind.
    pub behind: u64,
}

impl Drops {
    /// Every lost sample.
    pub fn total(&self) -> u64 {
        self.sequence_gaps + self.missed_ticks + self.bus_errors + self.behind
    }
}

/// What a [`LinkGap`] lost: a device's link, or a sensor's readings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GapKind {
    /// A drive module's (or servo chain's) link was down: a vanished serial port, a servo
    /// that stopped answering.
    Link,
    /// A sensor on a bus (ADS1115, INA219) gave no reading: bus errors, refused readings.
    Readings,
}

/// A run of ticks in which one source gave nothing: a drive module's link that was down (a
/// vanished serial port), or a sensor whose reads failed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LinkGap {
    /// The source's name (module or sensor).
    pub module: String,
    /// What was lost.
    pub kind: GapKind,
    /// The first tick the link was found down on.
    pub first_tick: u64,
    /// Ticks it stayed down (to the end of the run if `back` is false).
    pub ticks: u64,
    /// Host time it stayed down, on the rig's clock.
    pub duration: Duration,
    /// Whether it came back before the run ended.
    pub back: bool,
}

impl LinkGap {
    /// The `/daq/events` kinds of this gap's start, return and end-of-run: `link_lost`,
    /// `link_back`, `link_down` for a link; `readings_lost`, `readings_back`, `readings_down`
    /// for a sensor.
    pub fn event_kinds(kind: GapKind) -> [&'static str; 3] {
        match kind {
            GapKind::Link => ["link_lost", "link_back", "link_down"],
            GapKind::Readings => ["readings_lost", "readings_back", "readings_down"],
        }
    }

    /// How the gap's start is worded, at `tick`.
    pub fn start_text(name: &str, kind: GapKind, tick: u64) -> String {
        match kind {
            GapKind::Link => format!("module {name}: link down at tick {tick}"),
            GapKind::Readings => format!("sensor {name}: no readings from tick {tick}"),
        }
    }
}

impl fmt::Display for LinkGap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (what, down) = match self.kind {
            GapKind::Link => ("module", "link down from"),
            GapKind::Readings => ("sensor", "no readings from"),
        };
        write!(
            f,
            "{what} {}: {down} tick {} for {} ticks ({:.3} s){}",
            self.module,
            self.first_tick,
            self.ticks,
            self.duration.as_secs_f64(),
            if self.back {
                ""
            } else {
                ", still down at the end"
            }
        )
    }
}

/// Why a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum StopCause {
    /// The duration asked for was reached.
    Duration,
    /// The commander had nothing more to command (a replay reached its end).
    Finished,
    /// A signal (SIGINT, SIGTERM) asked for a stop.
    Signal(i32),
    /// The caller asked for a stop.
    Requested,
    /// Writing the file failed (a full disk); the file is finished as far as it got.
    WriterFailed,
    /// A drive module's link failed (an unplugged cable, a vanished port).
    LinkLost {
        /// The module's name.
        module: String,
        /// What the link said.
        detail: String,
    },
    /// A wheel's measured current went above its `max_current_a`.
    OverCurrent {
        /// Wheel number.
        wheel: u32,
        /// The current measured, A.
        current_a: f64,
        /// The limit, A.
        limit_a: f64,
    },
    /// A device reported a fault that leaves its wheel not doing what it is told (a drive
    /// module's `FAULT`, a servo's hardware error).
    DeviceFault {
        /// The source's name (module or servo).
        device: String,
        /// The fault, in words.
        detail: String,
    },
    /// A sensor that had been answering gave no current for this many ticks.
    SensorSilent {
        /// Wheel number.
        wheel: u32,
        /// Ticks without a current.
        ticks: u64,
    },
}

impl StopCause {
    /// True for the causes that stop the motors because something went wrong.
    pub fn is_fault(&self) -> bool {
        matches!(
            self,
            StopCause::WriterFailed
                | StopCause::LinkLost { .. }
                | StopCause::OverCurrent { .. }
                | StopCause::DeviceFault { .. }
                | StopCause::SensorSilent { .. }
        )
    }
}

impl fmt::Display for StopCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopCause::Duration => write!(f, "duration reached"),
            StopCause::Finished => write!(f, "path finished"),
            StopCause::Signal(s) => write!(f, "signal {s}"),
            StopCause::Requested => write!(f, "stop requested"),
            StopCause::WriterFailed => write!(f, "writing the file failed"),
            StopCause::LinkLost { module, detail } => {
                write!(f, "link to module {module} lost: {detail}")
            }
            StopCause::OverCurrent {
                wheel,
                current_a,
                limit_a,
            } => write!(
                f,
                "over-current on wheel {wheel}: {current_a:+.3} A beyond its max_current_a {limit_a} A"
            ),
            StopCause::DeviceFault { device, detail } => {
                write!(f, "{device} reported a fault: {detail}")
            }
            StopCause::SensorSilent { wheel, ticks } => {
                write!(f, "the current sensor of wheel {wheel} gave nothing for {ticks} ticks")
            }
        }
    }
}

/// What a finished recording did. `Display` is the one-line summary.
#[derive(Clone, Debug)]
pub struct RecordSummary {
    /// The files written, in order (one unless rotated).
    pub files: Vec<PathBuf>,
    /// Sample messages in the files.
    pub samples: u64,
    /// Ticks spanned: the last tick's index + 1 (missed ticks included).
    pub ticks: u64,
    /// Time spanned on the rig's clock: ticks × period.
    pub duration: Duration,
    /// Samples lost, by cause.
    pub drops: Drops,
    /// The scheduler's timing.
    pub timing: TimingStats,
    /// The signal that stopped it, if one did.
    pub signal: Option<i32>,
    /// Unfinished files found and salvaged before starting.
    pub recovered: Vec<Recovered>,
    /// Whether it ran on the virtual clock.
    pub virtual_time: bool,
    /// Each drive module's last clock estimate, by module name.
    pub clocks: Vec<(String, ClockEstimate)>,
    /// Per wheel (by number), the current samples outside the span its calibration file's
    /// reference points covered (`valid_a`): extrapolated values. Only wheels with some.
    pub outside_calibration: Vec<(u32, u64)>,
    /// Why it ended.
    pub stop: StopCause,
    /// The tick thread's CPU time per tick (work and spin), where the OS tells it.
    pub cpu_per_tick: Option<Duration>,
    /// Drive modules' links that were down, in the order they went down (each is also a
    /// `link_lost` and a `link_back` event on `/daq/events`).
    pub link_gaps: Vec<LinkGap>,
}

/// A module's drift as the summary shows it: `+40.0 ppm`, or `n/a (4 syncs)` while its round
/// trips spanned too little time to tell drift from jitter (the estimate's 0 is an assumption).
pub fn drift_text(c: &ClockEstimate) -> String {
    if c.drift_fitted {
        format!("{:+.1} ppm", c.drift_ppm)
    } else {
        let syncs = if c.samples == 1 { "sync" } else { "syncs" };
        format!("n/a ({} {syncs})", c.samples)
    }
}

impl fmt::Display for RecordSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = &self.drops;
        write!(
            f,
            "recorded {} samples in {} ticks ({:.3} s{}, {} missed); dropped {} (sequence gaps {}, \
             of missed ticks {}, bus errors {}, recorder behind {}); lateness p99 {:.3} ms",
            self.samples,
            self.ticks,
            self.duration.as_secs_f64(),
            if self.virtual_time {
                ", virtual time"
            } else {
                ""
            },
            self.timing.missed,
            d.total(),
            d.sequence_gaps,
            d.missed_ticks,
            d.bus_errors,
            d.behind,
            self.timing.lateness_p99.as_secs_f64() * 1e3,
        )?;
        if !self.virtual_time {
            // The tick's CPU cost: its work, the spin before its deadline, the thread's total.
            let t = &self.timing;
            write!(
                f,
                ", tick work mean {:.0} µs p99 {:.0} µs, spin {:.0} µs a tick ({:.1} % of a core, \
                 now {:.0} µs)",
                t.work_mean.as_secs_f64() * 1e6,
                t.work_p99.as_secs_f64() * 1e6,
                t.spin_per_tick().as_secs_f64() * 1e6,
                100.0 * t.spin_fraction(),
                t.spin_now.as_secs_f64() * 1e6,
            )?;
            if let Some(cpu) = self.cpu_per_tick {
                let period = self.timing.period.as_secs_f64();
                let share = if period > 0.0 {
                    100.0 * cpu.as_secs_f64() / period
                } else {
                    0.0
                };
                write!(
                    f,
                    ", CPU {:.0} µs a tick ({share:.1} % of a core)",
                    cpu.as_secs_f64() * 1e6
                )?;
            }
        }
        if self.stop.is_fault() {
            write!(f, "; STOPPED: {}", self.stop)?;
        }
        if !self.clocks.is_empty() {
            let drifts: Vec<String> = self
                .clocks
                .iter()
                .map(|(m, c)| format!("{m} {}", drift_text(c)))
                .collect();
            write!(f, "; module clocks {}", drifts.join(", "))?;
        }
        for (kind, words) in [
            (GapKind::Link, "link down"),
            (GapKind::Readings, "no readings"),
        ] {
            let gaps: Vec<String> = self
                .link_gaps
                .iter()
                .filter(|g| g.kind == kind)
                .map(|g| {
                    format!(
                        "{} {} ticks{}",
                        g.module,
                        g.ticks,
                        if g.back { "" } else { " (still down)" }
                    )
                })
                .collect();
            if !gaps.is_empty() {
                write!(f, "; {words} {}", gaps.join(", "))?;
            }
        }
        if !self.outside_calibration.is_empty() {
            let wheels: Vec<String> = self
                .outside_calibration
                .iter()
                .map(|(n, k)| format!("wheel {n} {k}"))
                .collect();
            write!(f, "; outside calibration range {}", wheels.join(", "))?;
        }
        let files: Vec<String> = self.files.iter().map(|p| p.display().to_string()).collect();
        match files.len() {
            0 => write!(f, "; no file"),
            1 => write!(f, "; file {}", files[0]),
            n => write!(f, "; {n} files {}", files.join(", ")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(drift_ppm: f64, samples: usize, drift_fitted: bool) -> ClockEstimate {
        ClockEstimate {
            offset_us: 0.0,
            drift_ppm,
            rtt_min_us: 100,
            rtt_p50_us: 120,
            samples,
            drift_fitted,
        }
    }

    fn summary(files: &[&str], clocks: Vec<(String, ClockEstimate)>) -> RecordSummary {
        RecordSummary {
            files: files.iter().map(PathBuf::from).collect(),
            samples: 800,
            ticks: 200,
            duration: Duration::from_secs(1),
            drops: Drops::default(),
            timing: crate::scheduler::Scheduler::new(
                rig_clock::Clock::virtual_clock(),
                Duration::from_millis(5),
                Default::default(),
            )
            .unwrap()
            .stats(),
            signal: None,
            recovered: Vec::new(),
            virtual_time: true,
            clocks,
            outside_calibration: Vec::new(),
            stop: StopCause::Duration,
            cpu_per_tick: None,
            link_gaps: Vec::new(),
        }
    }

    #[test]
    fn extrapolated_currents_are_counted_per_wheel_before_the_files() {
        let mut s = summary(&["r/a.mcap"], Vec::new());
        s.outside_calibration = vec![(1, 37), (3, 2)];
        assert!(
            s.to_string()
                .ends_with("; outside calibration range wheel 1 37, wheel 3 2; file r/a.mcap"),
            "{s}"
        );
    }

    #[test]
    fn an_unfitted_drift_is_not_shown_as_zero() {
        let s = summary(
            &["r/a.mcap"],
            vec![
                ("m1".into(), estimate(0.0, 4, false)),
                ("m2".into(), estimate(39.96, 9, true)),
                ("m3".into(), estimate(0.0, 1, false)),
            ],
        );
        let line = s.to_string();
        assert!(
            line.ends_with(
                "; module clocks m1 n/a (4 syncs), m2 +40.0 ppm, m3 n/a (1 sync); file r/a.mcap"
            ),
            "{line}"
        );
    }

    #[test]
    fn every_file_of_a_rotated_recording_is_listed() {
        let one = summary(&["r/a.mcap"], Vec::new()).to_string();
        assert!(
            one.ends_with("lateness p99 0.000 ms; file r/a.mcap"),
            "{one}"
        );
        let three = summary(&["r/a.mcap", "r/a-001.mcap", "r/a-002.mcap"], Vec::new());
        assert!(
            three
                .to_string()
                .ends_with("; 3 files r/a.mcap, r/a-001.mcap, r/a-002.mcap"),
            "{three}"
        );
    }
}
