//! `rig record`: the headless recording daemon.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use rig_daq::config::{check_rotate_bytes, check_rotate_every, RigConfig};
use rig_daq::daemon::{self, DaemonError, RecordOptions, SignalGuard, StopFlag};

/// Arguments of `rig record`.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct Args {
    /// The rig configuration.
    #[arg(long, short)]
    pub config: PathBuf,
    /// Stop after this long on the rig's clock, e.g. `60s`, `500ms`, `2m`, `1h` (default: until
    /// SIGINT or SIGTERM).
    #[arg(long, value_parser = parse_duration)]
    pub duration: Option<Duration>,
    /// Output folder (default: the config's `output_dir`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run on the virtual clock (mock rigs; needs --duration).
    #[arg(long)]
    pub virtual_time: bool,
    /// The live stream's socket (default: `$XDG_RUNTIME_DIR/rig/record.sock`).
    #[arg(long)]
    pub socket: Option<PathBuf>,
    /// Serve no live stream.
    #[arg(long)]
    pub no_stream: bool,
    /// Start a new file once the current one holds this much, e.g. `512MB`, `2GB`, `500MiB`
    /// (default: the config's `[recording] rotate_mb`; none: one file).
    #[arg(long, value_name = "SIZE", value_parser = parse_size)]
    pub rotate_size: Option<u64>,
    /// Start a new file after this long on the rig's clock, e.g. `10m`, `1h` (default: the
    /// config's `[recording] rotate_s`).
    #[arg(long, value_name = "DURATION", value_parser = parse_rotate_every)]
    pub rotate_every: Option<Duration>,
    /// Do not ask for SCHED_FIFO and locked memory for the tick thread (asked for by default on
    /// the real clock; never on the virtual one).
    #[arg(long)]
    pub no_realtime: bool,
    /// The default since realtime is asked for unless `--no-realtime`; still accepted so older
    /// unit files keep working.
    #[arg(long, hide = true, conflicts_with = "no_realtime")]
    pub realtime: bool,
    /// How the tick thread waits for each deadline: `adaptive` (learns the OS's wake-up latency
    /// and spins just that long), a fixed spin such as `200us`, or `sleep` (no spin).
    #[arg(long, value_name = "HOW", default_value = "adaptive", value_parser = parse_spin)]
    pub spin: Spin,
}

/// `--spin`: how the tick thread waits (see `rig_daq::scheduler::Wait`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spin {
    /// Learn the wake-up latency, spin just that long.
    Adaptive,
    /// Spin this many microseconds before each deadline.
    FixedUs(u64),
    /// Sleep only.
    Sleep,
}

impl Spin {
    /// The scheduler's wait.
    pub fn wait(self) -> rig_daq::scheduler::Wait {
        use rig_daq::scheduler::Wait;
        match self {
            Spin::Adaptive => Wait::default(),
            Spin::FixedUs(us) => Wait::FixedSpin(Duration::from_micros(us)),
            Spin::Sleep => Wait::Sleep,
        }
    }
}

/// `adaptive`, `sleep`, or a duration such as `200us`, `1ms` (a fixed spin).
pub fn parse_spin(s: &str) -> Result<Spin, String> {
    match s {
        "adaptive" => Ok(Spin::Adaptive),
        "sleep" => Ok(Spin::Sleep),
        _ => {
            let d = parse_duration(s).map_err(|e| format!("{e} (or `adaptive`, `sleep`)"))?;
            let us = u64::try_from(d.as_nanos().div_ceil(1_000)).unwrap_or(u64::MAX);
            Ok(if us == 0 {
                Spin::Sleep
            } else {
                Spin::FixedUs(us)
            })
        }
    }
}

/// `s` as a number and the unit after it (`1.5GB` → 1.5, `GB`); `what` and `try_` word the
/// error for a string that does not start with a number.
fn number_and_unit<'a>(s: &'a str, what: &str, try_: &str) -> Result<(f64, &'a str), String> {
    let split = s
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(s.len());
    let (number, unit) = s.split_at(split);
    let value = number
        .parse()
        .map_err(|_| format!("`{s}` is not a {what} (try {try_})"))?;
    Ok((value, unit.trim()))
}

/// The longest `--duration` (and `--rotate-every`) accepted: 10⁹ s, about 31 years.
const MAX_DURATION_S: f64 = 1e9;

/// Parse `500ms`, `60s`, `2m`, `1h`, `1.5s` or a bare number of seconds.
pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let (value, unit) = number_and_unit(s, "duration", "60s, 500ms, 2m")?;
    let scale = match unit {
        "" | "s" => 1.0,
        "ms" => 1e-3,
        "us" | "µs" => 1e-6,
        "m" | "min" => 60.0,
        "h" => 3600.0,
        other => {
            return Err(format!(
                "unknown unit `{other}` in `{s}` (use ms, s, m or h)"
            ))
        }
    };
    let secs = value * scale;
    if !(secs.is_finite() && secs > 0.0) {
        return Err(format!("`{s}` must be a positive duration"));
    }
    if secs >= MAX_DURATION_S {
        return Err(format!(
            "`{s}` is too long: at most {} h",
            (MAX_DURATION_S / 3600.0).floor()
        ));
    }
    Ok(Duration::from_secs_f64(secs))
}

/// Parse a file size: `512MB`, `1.5GB`, `500kB`, `100MiB`, `2GiB` or a bare number of bytes.
/// MB and GB are SI (10⁶, 10⁹ bytes), MiB and GiB binary; the result is checked against the
/// rotation sizes the config accepts.
pub fn parse_size(s: &str) -> Result<u64, String> {
    let s = s.trim();
    let (value, unit) = number_and_unit(s, "size", "512MB, 2GB, 500MiB")?;
    let scale = match unit {
        "" | "B" => 1.0,
        "kB" | "KB" => 1e3,
        "MB" => 1e6,
        "GB" => 1e9,
        "TB" => 1e12,
        "KiB" => 1024.0,
        "MiB" => 1024.0 * 1024.0,
        "GiB" => 1024.0 * 1024.0 * 1024.0,
        other => {
            return Err(format!(
                "unknown unit `{other}` in `{s}` (use kB, MB, GB, TB, KiB, MiB or GiB)"
            ))
        }
    };
    check_rotate_bytes(value * scale).map_err(|e| format!("`{s}`: {e}"))
}

/// Parse `--rotate-every` like `--duration`, within the rotation periods the config accepts.
pub fn parse_rotate_every(s: &str) -> Result<Duration, String> {
    let d = parse_duration(s)?;
    check_rotate_every(d.as_secs_f64()).map_err(|e| format!("`{}`: {e}", s.trim()))
}

/// The daemon's error, with what to do about it when the cause is the output folder: a path
/// in it that is a file, or a folder we may not write in.
fn with_hint(err: DaemonError, out_dir: &Path) -> anyhow::Error {
    let io = match &err {
        DaemonError::OutputDir { error, .. } => Some(error),
        DaemonError::Recorder(rig_daq::error::Error::Io { source, .. }) => Some(source),
        _ => None,
    };
    match io.map(std::io::Error::kind) {
        Some(std::io::ErrorKind::PermissionDenied) => anyhow::Error::new(err).context(format!(
            "cannot write in {dir}: permission denied (choose another --out, or check its \
             owner with ls -ld {dir})",
            dir = out_dir.display()
        )),
        Some(std::io::ErrorKind::AlreadyExists | std::io::ErrorKind::NotADirectory) => {
            anyhow::Error::new(err).context(format!(
                "{} (or a folder above it) is a file, not a folder: give --out a folder",
                out_dir.display()
            ))
        }
        _ => err.into(),
    }
}

/// Run `rig record`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // First: a file-size limit must end the recording with an error, not kill it (SIGXFSZ).
    daemon::ignore_file_size_signal().context("cannot ignore SIGXFSZ")?;
    let config = RigConfig::load(&args.config)?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| config.output_dir.clone());
    if out_dir.exists() && !out_dir.is_dir() {
        anyhow::bail!(
            "{} is a file, not a folder: give --out a folder",
            out_dir.display()
        );
    }
    // A file further up would only fail when the folder is made, after the devices are
    // opened: say so before any of them is touched.
    if let Some(file) = out_dir
        .ancestors()
        .skip(1)
        .find(|p| !p.as_os_str().is_empty() && p.exists())
        .filter(|p| !p.is_dir())
    {
        anyhow::bail!(
            "{} cannot be made: {} is a file, not a folder: give --out a folder",
            out_dir.display(),
            file.display()
        );
    }
    let stop = StopFlag::new();
    // Installed before any device is opened: a SIGTERM from now on finishes cleanly.
    let _signals = SignalGuard::install(stop.clone()).context("cannot install signal handlers")?;
    let virtual_time = args.virtual_time.then_some(true);
    let clock = daemon::clock_for(&config, virtual_time);
    // The open-loop profile from the configuration's kinematics, the same motion `rig hil run`
    // replays.
    let mut commander = rig_hil::lockstep::OpenLoop::for_config(&config)?;
    let rig = daemon::open_rig(&config, clock)?;
    let summary = daemon::record_with(
        &config,
        rig,
        RecordOptions {
            duration: args.duration,
            out_dir: args.out,
            virtual_time,
            socket: args.socket,
            stream: !args.no_stream,
            stop,
            // The daemon asks only on the real clock.
            realtime: !args.no_realtime,
            rotate_bytes: args.rotate_size,
            rotate_every: args.rotate_every,
            wait: args.spin.wait(),
            ..RecordOptions::default()
        },
        &mut commander,
    )
    .map_err(|e| with_hint(e, &out_dir))?;
    for r in &summary.recovered {
        match (&r.recovered, &r.damaged) {
            (Some(recovered), _) => println!(
                "recovered an unfinished recording: {} ({} messages{}; original kept as {})",
                recovered.display(),
                r.messages,
                match r.skipped {
                    0 => String::new(),
                    n => format!(", {n} damaged stretches skipped"),
                },
                r.unfinished.display()
            ),
            (None, why) => println!(
                "moved a damaged recording aside: {} ({}); nothing could be salvaged",
                r.unfinished.display(),
                why.as_deref().unwrap_or("unreadable")
            ),
        }
    }
    println!("{summary}");
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_in_every_unit() {
        assert_eq!(parse_duration("60s"), Ok(Duration::from_secs(60)));
        assert_eq!(parse_duration("500ms"), Ok(Duration::from_millis(500)));
        assert_eq!(parse_duration("2m"), Ok(Duration::from_secs(120)));
        assert_eq!(parse_duration("1h"), Ok(Duration::from_secs(3600)));
        assert_eq!(parse_duration("1.5s"), Ok(Duration::from_millis(1500)));
        assert_eq!(parse_duration("10"), Ok(Duration::from_secs(10)));
        assert!(parse_duration("0s").is_err());
        assert!(parse_duration("fast").is_err());
        assert!(parse_duration("10 parsecs")
            .unwrap_err()
            .contains("unknown unit"));
    }

    #[test]
    fn an_overlong_duration_says_too_long_not_not_positive() {
        let err = parse_duration("99999999999h").unwrap_err();
        assert_eq!(err, "`99999999999h` is too long: at most 277777 h");
        assert!(parse_duration("277777h").is_ok());
        assert!(parse_duration("1e400").is_err());
    }

    #[test]
    fn output_folder_errors_get_a_hint() {
        let dir = Path::new("/data/rig");
        let denied = DaemonError::Recorder(rig_daq::error::Error::Io {
            path: dir.join("rig-1.mcap"),
            source: std::io::ErrorKind::PermissionDenied.into(),
        });
        let text = format!("{:#}", with_hint(denied, dir));
        assert!(
            text.starts_with(
                "cannot write in /data/rig: permission denied (choose another --out, or check \
                 its owner with ls -ld /data/rig)"
            ),
            "{text}"
        );
        let exists = DaemonError::OutputDir {
            path: dir.into(),
            error: std::io::ErrorKind::AlreadyExists.into(),
        };
        let text = format!("{:#}", with_hint(exists, dir));
        assert!(
            text.contains("is a file, not a folder: give --out a folder"),
            "{text}"
        );
    }

    #[test]
    fn arguments_parse() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            args: Args,
        }
        let cli = Cli::try_parse_from([
            "rig",
            "--config",
            "rig.toml",
            "--duration",
            "10s",
            "--virtual-time",
            "--no-stream",
        ])
        .unwrap();
        assert_eq!(
            cli.args,
            Args {
                config: "rig.toml".into(),
                duration: Some(Duration::from_secs(10)),
                out: None,
                virtual_time: true,
                socket: None,
                no_stream: true,
                rotate_size: None,
                rotate_every: None,
                no_realtime: false,
                realtime: false,
                spin: Spin::Adaptive,
            }
        );
        let rotated = Cli::try_parse_from([
            "rig",
            "-c",
            "rig.toml",
            "--rotate-size",
            "100MB",
            "--rotate-every",
            "10m",
            "--no-realtime",
        ])
        .unwrap()
        .args;
        assert_eq!(rotated.rotate_size, Some(100_000_000));
        assert_eq!(rotated.rotate_every, Some(Duration::from_secs(600)));
        assert!(rotated.no_realtime);
        let spin = |how: &str| {
            Cli::try_parse_from(["rig", "-c", "r.toml", "--spin", how]).map(|c| c.args.spin)
        };
        assert_eq!(spin("200us").unwrap(), Spin::FixedUs(200));
        assert_eq!(spin("1ms").unwrap(), Spin::FixedUs(1_000));
        assert_eq!(spin("sleep").unwrap(), Spin::Sleep);
        assert_eq!(spin("adaptive").unwrap(), Spin::Adaptive);
        assert!(spin("fast").is_err());
        // The old flag is still accepted, but not together with its opposite.
        assert!(Cli::try_parse_from(["rig", "-c", "r.toml", "--realtime"]).is_ok());
        assert!(
            Cli::try_parse_from(["rig", "-c", "r.toml", "--realtime", "--no-realtime"]).is_err()
        );
    }

    #[test]
    fn sizes_in_si_and_binary_units() {
        assert_eq!(parse_size("512MB"), Ok(512_000_000));
        assert_eq!(parse_size("1.5GB"), Ok(1_500_000_000));
        assert_eq!(parse_size("100MiB"), Ok(104_857_600));
        assert_eq!(parse_size("2GiB"), Ok(2_147_483_648));
        assert_eq!(parse_size("5000kB"), Ok(5_000_000));
        assert_eq!(parse_size("1000000"), Ok(1_000_000));
        // Below one MB a file would be cut at every chunk; zero, negative and NaN are no sizes.
        assert!(parse_size("999kB").unwrap_err().contains("1…1000000 MB"));
        assert!(parse_size("0MB").is_err());
        assert!(parse_size("-5MB").is_err());
        assert!(parse_size("NaN").is_err());
        assert!(parse_size("10 parsecs")
            .unwrap_err()
            .contains("unknown unit"));
    }

    #[test]
    fn a_rotation_period_is_a_duration_of_at_least_a_second() {
        assert_eq!(parse_rotate_every("10m"), Ok(Duration::from_secs(600)));
        assert_eq!(parse_rotate_every("2s"), Ok(Duration::from_secs(2)));
        assert!(parse_rotate_every("500ms")
            .unwrap_err()
            .contains("1…2592000 s"));
        assert!(parse_rotate_every("0s").is_err());
        assert!(parse_rotate_every("60d").is_err());
    }
}
