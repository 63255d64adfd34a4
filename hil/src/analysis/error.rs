//! The analysis error type: one enum for alignment, comparison, CSV input and reports, each
//! variant with the numbers that explain it and, where the caller can act, what to do.

use std::path::PathBuf;

use crate::energy::EnergyError;

/// Result with [`AnalysisError`].
pub type Result<T> = std::result::Result<T, AnalysisError>;

/// Everything that can go wrong when analysing a run.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// A trace's time and current vectors differ in length.
    #[error(
        "wheel {wheel}: {which} trace has {times} times and {currents} currents; they must match"
    )]
    LengthMismatch {
        /// Wheel name.
        wheel: String,
        /// `measured` or `simulated`.
        which: &'static str,
        /// Number of times.
        times: usize,
        /// Number of currents.
        currents: usize,
    },
    /// A time or current is NaN or infinite.
    #[error(
        "wheel {wheel}: {which} sample {index} is not finite (t = {time_s} s, I = {current_a} A)"
    )]
    NotFinite {
        /// Wheel name.
        wheel: String,
        /// `measured` or `simulated`.
        which: &'static str,
        /// Index of the sample.
        index: usize,
        /// Its time, s.
        time_s: f64,
        /// Its current, A.
        current_a: f64,
    },
    /// Time does not increase within a trace.
    #[error("wheel {wheel}: {which} time goes from {previous_s} s to {time_s} s at sample {index}; it must increase")]
    TimeNotIncreasing {
        /// Wheel name.
        wheel: String,
        /// `measured` or `simulated`.
        which: &'static str,
        /// Index of the offending sample.
        index: usize,
        /// Time of the sample before, s.
        previous_s: f64,
        /// Time of the sample, s.
        time_s: f64,
    },
    /// The run has no wheels.
    #[error("run {label}: no wheels to analyse")]
    NoWheels {
        /// Run label.
        label: String,
    },
    /// The measured and simulated traces overlap in too few samples to search the lag.
    #[error("wheel {wheel}: measured and simulated traces overlap in {samples} samples; the lag search over ±{max_lag_s} s needs at least {needed} (record longer, or lower max_lag_s)")]
    TooShort {
        /// Wheel name.
        wheel: String,
        /// Samples on the simulated grid where both traces are defined.
        samples: usize,
        /// Samples needed.
        needed: usize,
        /// The lag search window, s.
        max_lag_s: f64,
    },
    /// A signal does not vary, so no lag can be found from it.
    #[error("wheel {wheel}: the {which} current is constant ({current_a} A, spread {spread_a} A) over the overlap; a lag needs steps or peaks (drive the path, or check the sensor)")]
    Constant {
        /// Wheel name.
        wheel: String,
        /// `measured` or `simulated`.
        which: &'static str,
        /// Its mean current, A.
        current_a: f64,
        /// Its max − min, A.
        spread_a: f64,
    },
    /// The correlation peak is too low to trust.
    #[error("wheel {wheel}: the normalised correlation peaks at only {peak:.3} (at {lag_s} s); below {min_peak} the traces do not match well enough to align (check that they are the same wheel and run, or widen max_lag_s)")]
    WeakPeak {
        /// Wheel name, or `overall`.
        wheel: String,
        /// Normalised correlation at the peak.
        peak: f64,
        /// Lag at the peak, s.
        lag_s: f64,
        /// The lowest peak trusted.
        min_peak: f64,
    },
    /// A second local maximum nearly as high as the best one, further than two ticks away.
    #[error("wheel {wheel}: the correlation has two peaks of about the same height, {best:.4} at {lag_s} s and {second:.4} at {second_lag_s} s; the lag is ambiguous (use a run with distinct starts and stops, or narrow max_lag_s)")]
    AmbiguousPeak {
        /// Wheel name, or `overall`.
        wheel: String,
        /// Height of the best peak.
        best: f64,
        /// Its lag, s.
        lag_s: f64,
        /// Height of the second peak.
        second: f64,
        /// Its lag, s.
        second_lag_s: f64,
    },
    /// The best lag lies at the edge of the search window, so the true lag may lie outside it.
    #[error("wheel {wheel}: the correlation is largest at the edge of the search window ({lag_s} s of ±{max_lag_s} s); widen max_lag_s")]
    LagAtLimit {
        /// Wheel name, or `overall`.
        wheel: String,
        /// Lag at the edge, s.
        lag_s: f64,
        /// The window, s.
        max_lag_s: f64,
    },
    /// The wheels' simulated grids have different steps, so their correlations cannot be summed.
    #[error("wheel {wheel}: simulated step {step_s} s differs from the first wheel's {first_step_s} s; one overall lag needs one grid")]
    GridsDiffer {
        /// Wheel name.
        wheel: String,
        /// Its step, s.
        step_s: f64,
        /// The first wheel's step, s.
        first_step_s: f64,
    },
    /// An option or input figure is out of range.
    #[error("{name} = {value} is out of range: {reason}")]
    OutOfRange {
        /// Name of the option or field.
        name: String,
        /// Its value.
        value: f64,
        /// What the range is.
        reason: &'static str,
    },
    /// A limit has a name that no figure has.
    #[error("unknown limit `{name}` (known: mean_error_pct, energy_rel_error_pct, rmse_a, lag_s)")]
    UnknownLimit {
        /// The name asked for.
        name: String,
    },
    /// The simulated current is zero on average, so percentages relative to it are undefined.
    #[error("wheel {wheel}: mean |simulated current| is 0 A; errors in % of it are undefined")]
    ZeroReference {
        /// Wheel name.
        wheel: String,
    },
    /// Energy could not be computed.
    #[error(transparent)]
    Energy(#[from] EnergyError),
    /// rig's MCAP reader refused a recording (not MCAP, unreadable, a message it cannot place).
    #[error(transparent)]
    Reader(#[from] rig_daq::error::Error),
    /// A CSV file is not valid CSV.
    #[error("{origin}:{line}:{column}: {message}{}", column_name(header))]
    CsvSyntax {
        /// File name or other origin.
        origin: String,
        /// 1-based line.
        line: u64,
        /// 1-based column where the parser knows it (a cell that is not UTF-8), else 0.
        column: usize,
        /// That column's header, where there is one.
        header: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// A CSV row has a different number of cells than the header.
    #[error(
        "{origin}:{line}:{column}: row has {found} cells, the header has {expected}: {}",
        row_length_detail(*found, *expected, header, cell)
    )]
    CsvRowLength {
        /// File name or other origin.
        origin: String,
        /// 1-based line.
        line: u64,
        /// 1-based column of the first missing cell (short row) or the first extra one (long).
        column: usize,
        /// The header of the first missing cell (a short row).
        header: Option<String>,
        /// The text of the first extra cell (a long row).
        cell: Option<String>,
        /// Cells in the row.
        found: usize,
        /// Cells in the header.
        expected: usize,
    },
    /// A CSV cell is not a number.
    #[error("{origin}:{line}:{column}: `{cell}` in column {header} is not a number")]
    CsvNotNumeric {
        /// File name or other origin.
        origin: String,
        /// 1-based line.
        line: u64,
        /// 1-based column (cell index).
        column: usize,
        /// The column's header.
        header: String,
        /// The cell's text.
        cell: String,
    },
    /// No time column in the CSV header.
    #[error("{origin}:1: no time column (time_s, time or time_ms) among {headers:?}")]
    CsvNoTimeColumn {
        /// File name or other origin.
        origin: String,
        /// The header cells.
        headers: Vec<String>,
    },
    /// No wheel column in the CSV header.
    #[error("{origin}:1: no wheel column (wheel1, wheel1_a or wheel1_ma, …) among {headers:?}")]
    CsvNoWheelColumn {
        /// File name or other origin.
        origin: String,
        /// The header cells.
        headers: Vec<String>,
    },
    /// Two CSV columns give the same wheel, or the same time.
    #[error("{origin}:1:{column}: column {header} repeats {what} of column {first_column}")]
    CsvDuplicateColumn {
        /// File name or other origin.
        origin: String,
        /// 1-based column of the repeat.
        column: usize,
        /// Its header.
        header: String,
        /// What it repeats (`the time`, `wheel2`).
        what: String,
        /// 1-based column of the first.
        first_column: usize,
    },
    /// CSV time does not increase.
    #[error(
        "{origin}:{line}:{column}: time goes from {previous_s} s to {time_s} s in column \
         {header}; it must increase"
    )]
    CsvTimeNotIncreasing {
        /// File name or other origin.
        origin: String,
        /// 1-based line.
        line: u64,
        /// 1-based column of the time.
        column: usize,
        /// The time column's header.
        header: String,
        /// Time on the row before, s.
        previous_s: f64,
        /// Time on this row, s.
        time_s: f64,
    },
    /// A file could not be read or written.
    #[error("cannot access {path}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A recording could not be read or written as MCAP.
    #[error("{path}: {message}")]
    Recording {
        /// The file.
        path: PathBuf,
        /// What the MCAP reader or writer said.
        message: String,
    },
    /// A topic asked for is not in the recording.
    #[error("{path} has no topic {topic}; it has {available:?}")]
    UnknownTopic {
        /// The recording.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// The topics it has.
        available: Vec<String>,
    },
    /// A `.mat` file could not be read as current traces.
    #[error("{path}: {message}")]
    Mat {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the variable.
        message: String,
    },
    /// A plot could not be drawn.
    #[error("plot {path}: {message}")]
    Plot {
        /// The SVG file.
        path: PathBuf,
        /// The backend's message.
        message: String,
    },
}

/// ` (column NAME)` when a column's header is known.
fn column_name(header: &Option<String>) -> String {
    header
        .as_ref()
        .map_or_else(String::new, |h| format!(" (column {h})"))
}

/// What a row of the wrong length lacks or has too many of.
fn row_length_detail(
    found: usize,
    expected: usize,
    header: &Option<String>,
    cell: &Option<String>,
) -> String {
    if found < expected {
        format!(
            "column {} ({}) is missing",
            found + 1,
            header.as_deref().unwrap_or("?")
        )
    } else {
        format!(
            "column {} (`{}`) has no header",
            expected + 1,
            cell.as_deref().unwrap_or("")
        )
    }
}
