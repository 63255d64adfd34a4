//! `rig`: a hardware-in-the-loop test rig and data-acquisition tool for wheeled mobile robots.
//!
//! The binary is thin: it parses arguments and hands each subcommand to its module in `cmd/`.
//! Everything reusable lives in the `rig-*` library crates.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

/// Hardware-in-the-loop test rig and data acquisition for wheeled mobile robots.
#[derive(Debug, Parser)]
#[command(name = "rig", version, about, long_about = None)]
struct Cli {
    /// Log filter (tracing `EnvFilter` syntax), e.g. `info` or `rig_daq=debug`.
    #[arg(long, global = true, default_value = "warn", env = "RIG_LOG")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Read the current sensors (mock chips by default) for a few seconds and print amps.
    Sensors(cmd::sensors::Args),
    /// Run mock devices (a drive module on a pseudo-terminal, ...).
    #[command(subcommand)]
    Mock(cmd::mock::MockCommand),
    /// Simulate the robot model on a path and report currents and energy.
    Simulate(cmd::simulate::Args),
    /// Fit the model's uncertain parameters to target segment currents (or report against them).
    Fit(cmd::fit::Args),
    /// Record a rig headless from its config file to MCAP (the recording daemon).
    Record(cmd::record::Args),
    /// Salvage an unfinished MCAP recording into a complete, readable file.
    Recover(cmd::recover::Args),
    /// Watch a running recording's live stream, a line per second.
    Watch(cmd::watch::Args),
    /// The HIL demo: all five configurations on the built-in mock rig, recorded, compared, reported.
    Demo(cmd::demo::Args),
    /// Hardware-in-the-loop runs: the model's commands replayed on the rig in lockstep.
    #[command(subcommand)]
    Hil(cmd::hil::HilCommand),
    /// Align, compare and report measured against simulated currents (recordings or CSV).
    Analyze(cmd::analyze::Args),
    /// Every topic of a recording as CSV tables (pandas, MATLAB readtable).
    Export(cmd::export::Args),
    /// Rank configurations by the analytic hierarchy process (energy from measured runs).
    Rank(cmd::rank::Args),
    /// Calibrate a current sensor against a reference meter (typed, SCPI, sigrok, a script).
    Calibrate(cmd::calibrate::Args),
    /// The terminal UI at the bench: live currents, timing, links, recording, HIL runs, stop all.
    Tui(cmd::tui::Args),
    /// Validate a rig.toml, including the ADS1115 scan plans against the tick period.
    CheckConfig(cmd::check_config::Args),
    /// Check a drive module against docs/protocol.md, rule by rule (the conformance suite).
    CheckModule(cmd::check_module::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_new(&cli.log)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match run(cli) {
        Ok(code) => code,
        // `rig simulate --json | head`: the reader has all it wanted.
        Err(err) if is_closed_stdout(&err) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("rig: error: {}", describe(&err));
            ExitCode::FAILURE
        }
    }
}

/// A broken pipe that surfaced bare (a `println!`-style write or `serde_json` to stdout).
/// Device and file errors always arrive wrapped in rig's own error types or context, so those
/// are never taken for this.
fn is_closed_stdout(err: &anyhow::Error) -> bool {
    let broken = |k: std::io::ErrorKind| k == std::io::ErrorKind::BrokenPipe;
    // The outermost error itself, not anyhow's downcast, which also sees through `.context()`.
    let Some(top) = err.chain().next() else {
        return false;
    };
    top.downcast_ref::<std::io::Error>()
        .is_some_and(|e| broken(e.kind()))
        || top
            .downcast_ref::<serde_json::Error>()
            .and_then(serde_json::Error::io_error_kind)
            .is_some_and(broken)
}

/// The error and its causes, `: `-separated like anyhow's `{:#}`, but without a cause whose text
/// the message before it already ends with: library errors that show their source in their own
/// message would otherwise print it twice ("x: File exists: File exists").
pub(crate) fn describe(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if out.ends_with(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Sensors(args) => cmd::sensors::run(args),
        Command::Mock(c) => cmd::mock::run(c),
        Command::Simulate(args) => cmd::simulate::run(args),
        Command::Fit(args) => cmd::fit::run(args),
        Command::Record(args) => cmd::record::run(args),
        Command::Recover(args) => cmd::recover::run(args),
        Command::Watch(args) => cmd::watch::run(args),
        Command::Demo(args) => cmd::demo::run(args),
        Command::Hil(c) => cmd::hil::run(c),
        Command::Analyze(args) => cmd::analyze::run(args),
        Command::Export(args) => cmd::export::run(args),
        Command::Rank(args) => cmd::rank::run(args),
        Command::Calibrate(args) => cmd::calibrate::run(args),
        Command::CheckConfig(args) => cmd::check_config::run(args),
        Command::CheckModule(args) => cmd::check_module::run(args),
        Command::Tui(args) => cmd::tui::run(args),
    }
}

#[cfg(test)]
mod tests {
    use super::describe;

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::AlreadyExists, "File exists");
        // A library error that prints its source in its own message, as rig-daq's do.
        #[derive(Debug)]
        struct Lib(std::io::Error);
        impl std::fmt::Display for Lib {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "/data/run.recovered.mcap: {}", self.0)
            }
        }
        impl std::error::Error for Lib {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.0)
            }
        }
        let err = anyhow::Error::new(Lib(io)).context("cannot recover /data/run.mcap");
        assert_eq!(
            describe(&err),
            "cannot recover /data/run.mcap: /data/run.recovered.mcap: File exists"
        );
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(describe(&plain), "outer: inner");
    }

    #[test]
    fn only_a_bare_broken_pipe_counts_as_a_closed_stdout() {
        use super::is_closed_stdout;
        let pipe = || std::io::Error::from(std::io::ErrorKind::BrokenPipe);
        assert!(is_closed_stdout(&anyhow::Error::new(pipe())));
        let json = serde_json::Error::io(pipe());
        assert!(is_closed_stdout(&anyhow::Error::new(json)));
        // The same kind from a device, wrapped in context, is a real error.
        assert!(!is_closed_stdout(
            &anyhow::Error::new(pipe()).context("serial link m1")
        ));
        let other = std::io::Error::from(std::io::ErrorKind::NotFound);
        assert!(!is_closed_stdout(&anyhow::Error::new(other)));
    }
}
