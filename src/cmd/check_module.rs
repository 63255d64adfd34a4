//! `rig check-module PORT`: the drive-module conformance suite (docs/protocol.md, "Checking a
//! module: rig check-module") against a module on a serial port, or `--mock` against a built-in
//! mock module on a pseudo-terminal.

use std::io::Write;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use rig_clock::Clock;
use rig_drivers::link::conformance::{self, Options, Report};
use rig_drivers::link::{identify, Reconnect, SerialLink, BROADCAST};
use rig_drivers::mock::module::serve::{serve_serial, Pty};
use rig_drivers::mock::module::{Break, MockModule, ModuleConfig};

use super::record::parse_duration;

/// How long to wait for a module's first `IDENTITY` before the suite: opening the port of an
/// Arduino Mega-class board resets it, and its bootloader holds the line for about a second
/// (docs/protocol.md, Timing), as rig itself allows.
const WAKE: Duration = Duration::from_secs(3);

/// Arguments of `rig check-module`.
#[derive(Debug, PartialEq, clap::Args)]
pub struct Args {
    /// The module's serial port, e.g. /dev/ttyACM0 (omit it with --mock).
    #[arg(required_unless_present = "mock", conflicts_with = "mock")]
    pub port: Option<String>,
    /// Line rate (8N1, no flow control).
    #[arg(long, default_value_t = 115_200)]
    pub baud: u32,
    /// The module id to check (0..=126).
    #[arg(long, default_value_t = 1)]
    pub id: u8,
    /// Print the report as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Check a built-in mock module on a pseudo-terminal instead (no hardware needed).
    #[arg(long)]
    pub mock: bool,
    /// With --mock: departures from the spec for the mock to play, comma-separated: watchdog,
    /// bad-frame, crc, unknown-mode, stop-broadcast, seq, other-id, heartbeat.
    #[arg(
        long = "break",
        value_name = "BREAK",
        value_delimiter = ',',
        requires = "mock",
        conflicts_with = "port"
    )]
    pub breaks: Vec<Break>,
    /// With --mock: the mock's first sample seq (65400 brings the 16-bit wrap within the
    /// budget).
    #[arg(long, default_value_t = 0, requires = "mock", conflicts_with = "port")]
    pub first_seq: u16,
    /// Longest stream the seq-wrap check may run (it needs 65536 samples from seq 0: 328 s at
    /// 5 ms); a wrap further away is skipped, saying how long it would take.
    #[arg(long, default_value = "10s", value_parser = parse_duration)]
    pub wrap_budget: Duration,
    /// Longest wait for any one expected frame before a check fails.
    #[arg(long, default_value = "2s", value_parser = parse_duration)]
    pub timeout: Duration,
}

/// Run `rig check-module`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.id >= BROADCAST {
        anyhow::bail!(
            "--id {}: a module id is 0..=126 (127 is the broadcast id)",
            args.id
        );
    }
    let options = Options {
        module: args.id,
        baud: args.baud,
        frame_timeout: args.timeout,
        wrap_budget: args.wrap_budget,
    };
    let report = match &args.port {
        Some(port) => check_port(port, &args, &options)?,
        None => check_mock(&args, &options)?,
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        write!(out, "{}", report.table())?;
    }
    out.flush()?;
    Ok(if report.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn open(port: &str, baud: u32) -> anyhow::Result<SerialLink> {
    if !std::path::Path::new(port).exists() {
        anyhow::bail!(
            "{port}: no such serial port (is the module plugged in? its port is usually \
             /dev/ttyACM* or /dev/ttyUSB*; `rig check-module --mock` shows the suite without one)"
        );
    }
    // Never reopened: a port that vanishes mid-suite fails the checks that follow.
    let once = Reconnect {
        attempts: 0,
        ..Reconnect::default()
    };
    SerialLink::open_with(port, baud, once, Clock::monotonic())
        .with_context(|| format!("opening {port} at {baud} baud"))
}

/// Wait for the module's first `IDENTITY`, asking every 250 ms, as rig does when it opens one.
fn wake(link: &mut SerialLink, id: u8, port: &str) -> anyhow::Result<()> {
    let clock = Clock::monotonic();
    let end = clock.now() + WAKE;
    while clock.now() < end {
        match identify(link, &clock, id, Duration::from_millis(250)) {
            Ok(_) => return Ok(()),
            Err(rig_drivers::link::Error::Timeout { .. }) => {}
            Err(e) => return Err(e).with_context(|| format!("asking {port} for module {id}")),
        }
    }
    anyhow::bail!(
        "no IDENTITY from module {id} on {port} within {} s: check the id (--id), the baud \
         rate (--baud) and that the firmware runs",
        WAKE.as_secs()
    )
}

fn check_port(port: &str, args: &Args, options: &Options) -> anyhow::Result<Report> {
    let mut link = open(port, args.baud)?;
    wake(&mut link, args.id, port)?;
    Ok(conformance::run(&mut link, options))
}

fn check_mock(args: &Args, options: &Options) -> anyhow::Result<Report> {
    let clock = Clock::monotonic();
    let config = ModuleConfig {
        id: args.id,
        baud: args.baud,
        first_seq: args.first_seq,
        breaks: args.breaks.clone(),
        ..ModuleConfig::default()
    };
    let mut module = MockModule::new(config, clock.clone()).context("building the mock module")?;
    let mut pty = Pty::open().context("opening a pseudo-terminal for the mock module")?;
    let path = pty.path.clone();
    if !args.json {
        let breaks: Vec<&str> = args.breaks.iter().map(|b| b.name()).collect();
        eprintln!(
            "rig: checking a built-in mock module {} on {path}{}",
            args.id,
            if breaks.is_empty() {
                String::new()
            } else {
                format!(", playing the breaks {}", breaks.join(","))
            }
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let stop = Arc::clone(&stop);
        let clock = clock.clone();
        std::thread::spawn(move || serve_serial(&mut module, &mut pty.master, &clock, &stop))
    };
    let report = open(&path, args.baud).and_then(|mut link| {
        wake(&mut link, args.id, &path)?;
        Ok(conformance::run(&mut link, options))
    });
    stop.store(true, Ordering::Relaxed);
    let served = server
        .join()
        .map_err(|_| anyhow::anyhow!("the mock module's thread panicked"))?;
    served.context("serving the mock module")?;
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        a: Args,
    }

    #[test]
    fn a_port_or_mock_and_the_breaks_parse() {
        let a = Cli::try_parse_from(["x", "/dev/ttyACM0", "--id", "3", "--json"])
            .unwrap()
            .a;
        assert_eq!(
            (a.port.as_deref(), a.id, a.json, a.baud),
            (Some("/dev/ttyACM0"), 3, true, 115_200)
        );
        assert_eq!(a.wrap_budget, Duration::from_secs(10));
        let m = Cli::try_parse_from(["x", "--mock", "--break", "crc,watchdog"])
            .unwrap()
            .a;
        assert_eq!(m.breaks, [Break::Crc, Break::Watchdog]);
        assert!(Cli::try_parse_from(["x"]).is_err(), "a port or --mock");
        assert!(Cli::try_parse_from(["x", "/dev/x", "--mock"]).is_err());
        assert!(Cli::try_parse_from(["x", "/dev/x", "--break", "crc"]).is_err());
        assert!(Cli::try_parse_from(["x", "/dev/x", "--first-seq", "9"]).is_err());
        assert!(Cli::try_parse_from(["x", "/dev/x"]).is_ok());
        let bad = Cli::try_parse_from(["x", "--mock", "--break", "nope"]).unwrap_err();
        assert!(
            bad.to_string().contains("one of watchdog, bad-frame"),
            "{bad}"
        );
    }
}
