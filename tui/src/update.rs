//! What the tick thread (or a watched stream) tells the screen: [`Update`]s through channels, so
//! the screen copies and the tick never waits for it.

use std::path::PathBuf;

use rig_daq::recorder::schema::LinkHealth;
use rig_daq::scheduler::TimingStats;
use rig_daq::timesync::ClockEstimate;

/// A few ticks' currents: per tick, its number, time and one value per wheel (config order).
/// `NaN` where a tick had no value (no sample that tick; no simulated current outside a HIL run).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Chunk {
    /// Tick numbers.
    pub ticks: Vec<u64>,
    /// Tick times since the loop's first tick, s.
    pub t_s: Vec<f64>,
    /// Measured currents, `ticks.len()` × wheels, A.
    pub measured_a: Vec<f64>,
    /// Simulated currents, same shape, A.
    pub simulated_a: Vec<f64>,
    /// When each measured current was taken, same shape, s on `t_s`'s scale: its module's clock
    /// through the time-sync estimate, else its arrival. A sample belongs to the first tick due
    /// at or after its arrival, so it was taken up to a tick before that tick's time. Empty: at
    /// the tick's time (a watched stream's snapshots).
    pub measured_t_s: Vec<f64>,
}

impl Chunk {
    /// Ticks in the chunk.
    pub fn len(&self) -> usize {
        self.ticks.len()
    }

    /// True when it holds no tick.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }
}

/// Tick timing as far as it is known (a watched stream gives only the p99).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timing {
    /// Ticks run so far.
    pub ticks: u64,
    /// Median lateness, µs.
    pub p50_us: Option<f64>,
    /// 99th percentile lateness, µs.
    pub p99_us: f64,
    /// Largest lateness, µs.
    pub max_us: Option<f64>,
    /// Ticks missed.
    pub missed: u64,
    /// Ticks that began after their deadline (the previous tick overran), when known.
    pub overruns: Option<u64>,
}

impl From<&TimingStats> for Timing {
    fn from(s: &TimingStats) -> Timing {
        let us = |d: std::time::Duration| d.as_secs_f64() * 1e6;
        Timing {
            ticks: s.ticks,
            p50_us: Some(us(s.lateness_p50)),
            p99_us: us(s.lateness_p99),
            max_us: Some(us(s.lateness_max)),
            missed: s.missed,
            overruns: Some(s.overruns),
        }
    }
}

/// One drive module's link now.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// The module's name.
    pub name: String,
    /// Its counters.
    pub health: LinkHealth,
    /// Its clock against the host's, once estimated.
    pub clock: Option<ClockEstimate>,
}

/// What the motors are doing.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Motors {
    /// Every motor commanded to stop.
    #[default]
    Stopped,
    /// Not known (watching a recording's stream, which does not say).
    Unknown,
    /// The config's `[command]` profile, open loop.
    Driving,
    /// A HIL run of the configured path.
    Hil {
        /// What is replayed (`model diff2 on square`).
        origin: String,
        /// The loop's tick at the replay's tick 0.
        first_tick: u64,
        /// Ticks the replay lasts.
        ticks: u64,
        /// The current move (`move 2 of 7: turn`).
        current: String,
    },
}

/// The state of the run every few ticks.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Status {
    /// The last tick run.
    pub tick: u64,
    /// Its time, s.
    pub t_s: f64,
    /// Tick timing.
    pub timing: Timing,
    /// Samples lost so far.
    pub dropped: u64,
    /// Each module's link.
    pub links: Vec<Link>,
    /// The file being written, if recording.
    pub file: Option<PathBuf>,
    /// What the motors do.
    pub motors: Motors,
    /// Chunks the screen was too slow to take (dropped, counted).
    pub chunks_dropped: u64,
}

/// One wheel's figures as a recording's live stream gives them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Totals {
    /// Energy of the measured current so far, J.
    pub energy_j: Option<f64>,
    /// Energy of the measured and of the simulated current over the ticks with both, J.
    pub paired_j: Option<(f64, f64)>,
}

/// One message to the screen.
#[derive(Clone, Debug, PartialEq)]
pub enum Update {
    /// Currents of a few ticks.
    Chunk(Chunk),
    /// The state of the run.
    Status(Status),
    /// A recording started at this tick into this file (the statistics restart).
    RecordingStarted {
        /// The tick of its first batch.
        tick: u64,
        /// The file.
        file: PathBuf,
    },
    /// A recording was finished: its summary line, or what went wrong.
    RecordingFinished(Result<String, String>),
    /// A watched stream's own figures per wheel (config order), which replace what the
    /// screen would add up from its snapshots (100 ms apart, they miss most ticks).
    Totals(Vec<Totals>),
    /// An acknowledgement or a warning for the person at the terminal.
    Note(String),
    /// The run is over (its stop cause); nothing more will come.
    Ended(String),
}
