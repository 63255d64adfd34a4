//! The crate's error type.

use std::path::PathBuf;

use crate::energy::EnergyError;

/// Result with [`HilError`].
pub type Result<T> = std::result::Result<T, HilError>;

/// Everything that can go wrong in the model, with the numbers that explain it.
#[derive(Debug, thiserror::Error)]
pub enum HilError {
    /// A setting of a run (mock robot, replay, open loop) is out of range or inconsistent.
    #[error("{0}")]
    Invalid(String),
    /// The rig could not run or record (a device, the output folder, the recorder).
    #[error(transparent)]
    Rig(#[from] rig_daq::daemon::DaemonError),
    /// A device of the rig could not be opened.
    #[error(transparent)]
    Source(#[from] rig_daq::source::SourceError),
    /// A recording could not be read.
    #[error(transparent)]
    Recording(#[from] rig_daq::error::Error),
    /// The analysis of a recording failed (a lag that cannot be found, a trace too short).
    #[error(transparent)]
    Analysis(#[from] crate::analysis::AnalysisError),
    /// A CSV file (a replayed export) is malformed.
    #[error("{}:{line}:{column}: {message}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column (character position in the line).
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// A file could not be read or written.
    #[error("cannot access {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A parameter file is not valid TOML or does not match the parameter layout.
    #[error("{path}:{line}:{column}: {message}")]
    ParamsSyntax {
        /// The file (or `builtin:<name>`).
        path: PathBuf,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A parameter parsed but is out of its physical range.
    #[error(
        "{path}{}: {field} = {} is out of range: {reason}",
        line_suffix(*line),
        short_number(*value)
    )]
    ParamOutOfRange {
        /// The file (or `builtin:<name>`).
        path: PathBuf,
        /// 1-based line of the parameter in the file; 0 when it is not written there (a
        /// default) or not found.
        line: usize,
        /// Dotted name of the parameter, e.g. `motor.resistance_ohm`.
        field: String,
        /// Its value.
        value: f64,
        /// What the range is.
        reason: &'static str,
    },
    /// No built-in configuration has that name.
    #[error("unknown configuration `{name}` (built in: diff2, diff4, omni3, omni4, mecanum4)")]
    UnknownConfiguration {
        /// The name asked for.
        name: String,
    },
    /// The wheel geometry cannot move the body as its kind requires.
    #[error("{configuration}: wheel Jacobian has rank {rank}, needs {needed} ({why})")]
    Kinematics {
        /// Configuration name.
        configuration: String,
        /// Rank found (singular values above tolerance).
        rank: usize,
        /// Rank required.
        needed: usize,
        /// Why the rank is what it is.
        why: String,
    },
    /// The wheels cannot carry the centre of mass where it is: a wheel's share of the weight
    /// would be negative (the base would tip or lift that wheel).
    #[error("{configuration}: the centre of mass (body and payload) at x = {com_x_m} m, y = {com_y_m} m is outside the wheels' support: {why}")]
    CentreOfMassOutsideSupport {
        /// Configuration name.
        configuration: String,
        /// Centre of mass, body x, m.
        com_x_m: f64,
        /// Centre of mass, body y, m.
        com_y_m: f64,
        /// Which wheel would lift, and its load.
        why: String,
    },
    /// A conventional wheel of a differential configuration does not point along x.
    #[error("{configuration}: conventional wheel {wheel} drives at {angle_deg}°; differential configurations need 0° or 180°")]
    WheelNotAlongX {
        /// Configuration name.
        configuration: String,
        /// Wheel name.
        wheel: String,
        /// Its drive angle, degrees.
        angle_deg: f64,
    },
    /// A path asks a differential configuration to move sideways.
    #[error("{configuration} cannot move sideways, but the path asks vy = {vy_m_s} m/s at t = {time_s} s")]
    PathNotFeasible {
        /// Configuration name.
        configuration: String,
        /// Start of the offending move, seconds.
        time_s: f64,
        /// The sideways speed asked for, m/s.
        vy_m_s: f64,
    },
    /// A path file is malformed.
    #[error("{path}:{line}: {message}")]
    PathFile {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The path is too long to simulate in memory.
    #[error("path {path} lasts {duration_s} s; rig simulate handles at most {max_s} s")]
    PathTooLong {
        /// Path name.
        path: String,
        /// Its duration, s.
        duration_s: f64,
        /// The limit, s.
        max_s: f64,
    },
    /// A trajectory's moves are not in time order, or overlap (only a hand-built
    /// [`crate::Trajectory`] can be; the built-in paths and path files are in order).
    #[error("path {path}: move {index} starts at {start_s} s, before move {} ends at {previous_end_s} s", index - 1)]
    MovesOutOfOrder {
        /// Path name.
        path: String,
        /// Index of the move that starts too early.
        index: usize,
        /// Its start, s.
        start_s: f64,
        /// End of the move before it, s.
        previous_end_s: f64,
    },
    /// The simulation diverged (a state became NaN or infinite).
    #[error("simulation of {configuration} diverged at t = {time_s} s (step {step_s} s too large for these parameters?)")]
    Diverged {
        /// Configuration name.
        configuration: String,
        /// Time of divergence, seconds.
        time_s: f64,
        /// Internal step, seconds.
        step_s: f64,
    },
    /// Energy could not be computed.
    #[error(transparent)]
    Energy(#[from] EnergyError),
    /// The plot could not be drawn.
    #[error("plot {path}: {message}")]
    Plot {
        /// The SVG file.
        path: PathBuf,
        /// The backend's message.
        message: String,
    },
    /// A targets file is not valid TOML or does not match the targets layout.
    #[error("{}:{line}:{column}: {message}", path.display())]
    TargetsSyntax {
        /// The file.
        path: PathBuf,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// A parameter named for a fit is not one the fit can change.
    #[error("`{name}` is not a fittable parameter ({known})")]
    UnknownParameter {
        /// The name given.
        name: String,
        /// The parameters that can be fitted, comma separated.
        known: String,
    },
    /// The targets (or the recording) do not determine a free parameter: the fit is refused.
    #[error("ill-posed fit of {configuration}: {parameter} is not constrained by what it is fitted to ({why}); leave it out of --free, or fit to targets or a run that depend on it")]
    IllPosed {
        /// Configuration fitted.
        configuration: String,
        /// The parameter the targets do not determine.
        parameter: String,
        /// Why (the sensitivity found).
        why: String,
    },
}

/// `:LINE` for a known line, nothing for 0.
fn line_suffix(line: usize) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(":{line}")
    }
}

/// A number as a person writes it: 1e300 rather than its 301 digits.
fn short_number(value: f64) -> String {
    if value != 0.0 && !(1e-4..1e6).contains(&value.abs()) {
        format!("{value:e}")
    } else {
        format!("{value}")
    }
}
