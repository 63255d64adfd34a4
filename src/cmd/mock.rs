//! `rig mock ...`: mock devices for use without hardware.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use rig_clock::Clock;
use rig_daq::daemon::{SignalGuard, StopFlag};
use rig_drivers::dynamixel::timing;
use rig_drivers::mock::dynamixel::{MockChain, Pacing, ServoConfig};
use rig_drivers::mock::module::serve::{serve_serial, Pty};
use rig_drivers::mock::module::{MockModule, ModuleConfig};

/// Mock devices.
#[derive(Debug, PartialEq, clap::Subcommand)]
pub enum MockCommand {
    /// A mock drive module (docs/protocol.md) on a pseudo-terminal, in real time.
    Module(ModuleArgs),
    /// A mock chain of Dynamixel servos (Protocol 2.0, docs/dynamixel.md) on a
    /// pseudo-terminal, paced to the baud rate and return delay like real servos.
    Dynamixel(DynamixelArgs),
    /// A mock bench multimeter speaking SCPI (`*IDN?`, `MEAS:CURR:DC?`) on a TCP port or a
    /// pseudo-terminal; it reads the current a mock bench writes to its probe file.
    Meter(MeterArgs),
}

/// Arguments of `rig mock meter`.
#[derive(Debug, PartialEq, clap::Args)]
pub struct MeterArgs {
    /// Serve on a new pseudo-terminal and print its path.
    #[arg(long, conflicts_with = "tcp")]
    pub pty: bool,
    /// Serve raw SCPI on this TCP address (the usual port is 5025), e.g. 127.0.0.1:5025;
    /// prints the address it listens on (port 0 picks a free one).
    #[arg(long)]
    pub tcp: Option<String>,
    /// The probe: a file holding the current in amperes (`rig calibrate --mock-probe`
    /// writes it); no file reads 0 A.
    #[arg(long)]
    pub probe: PathBuf,
    /// Stop after this many seconds (default: run until killed).
    #[arg(long)]
    pub seconds: Option<f64>,
}

/// Servo models `rig mock dynamixel` can play.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ServoModel {
    /// MX-64T/R/AT/AR with the MX(2.0) firmware (model number 311).
    Mx64,
}

/// Arguments of `rig mock dynamixel`.
#[derive(Debug, PartialEq, clap::Args)]
pub struct DynamixelArgs {
    /// Serve on a new pseudo-terminal and print its path (the only transport).
    #[arg(long, default_value_t = true)]
    pub pty: bool,
    /// Servo IDs on the chain (0..=252), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1u8, 2, 3, 4])]
    pub ids: Vec<u8>,
    /// Servo model.
    #[arg(long, value_enum, default_value_t = ServoModel::Mx64)]
    pub model: ServoModel,
    /// Baud rate of the servos at start (Baud Rate(8)): 9600, 57600, 115200, 1000000,
    /// 2000000, 3000000, 4000000 or 4500000. Answers are paced to it (a PTY itself ignores it).
    #[arg(long, default_value_t = 57_600)]
    pub baud: u32,
    /// Answer at once instead of pacing to the wire.
    #[arg(long)]
    pub unpaced: bool,
    /// Start these servos in overload (Hardware Error Status(70) = 0x20, torque off, the alert
    /// bit in every answer) so that Reboot can be tried; comma-separated IDs.
    #[arg(long, value_delimiter = ',')]
    pub overload: Vec<u8>,
    /// Stop after this many seconds (default: until SIGINT or SIGTERM).
    #[arg(long)]
    pub seconds: Option<f64>,
}

impl DynamixelArgs {
    fn servos(&self) -> anyhow::Result<Vec<ServoConfig>> {
        if timing::code_of_baud(self.baud).is_none() {
            anyhow::bail!(
                "--baud {}: an MX(2.0) servo runs at one of {:?} bps",
                self.baud,
                timing::BAUD_RATES
            );
        }
        let mut seen = std::collections::BTreeSet::new();
        for &id in &self.ids {
            if id > 252 {
                anyhow::bail!("--ids: {id} is not a servo ID (0..=252)");
            }
            if !seen.insert(id) {
                anyhow::bail!("--ids: {id} appears twice; two servos with one ID collide");
            }
        }
        Ok(self
            .ids
            .iter()
            .map(|&id| match self.model {
                ServoModel::Mx64 => ServoConfig::mx64(id).with_baud(self.baud),
            })
            .collect())
    }
}

/// Arguments of `rig mock module`.
#[derive(Debug, PartialEq, clap::Args)]
pub struct ModuleArgs {
    /// Serve on a new pseudo-terminal and print its path (the only transport so far).
    #[arg(long, default_value_t = true)]
    pub pty: bool,
    /// Module id (0..=126).
    #[arg(long, default_value_t = 1)]
    pub id: u8,
    /// Wire speed the mock paces itself to (a PTY ignores baud rates).
    #[arg(long, default_value_t = 115_200)]
    pub baud: u32,
    /// Command-to-current lag, ms.
    #[arg(long, default_value_t = 2.0)]
    pub lag_ms: f64,
    /// Module clock drift, ppm.
    #[arg(long, default_value_t = 40.0, allow_negative_numbers = true)]
    pub drift_ppm: f64,
    /// Module clock at start, µs.
    #[arg(long, default_value_t = 1_000_000)]
    pub offset_us: u64,
    /// Probability of dropping each frame the module sends.
    #[arg(long, default_value_t = 0.0)]
    pub drop_rate: f64,
    /// Probability of flipping a bit in each frame the module sends.
    #[arg(long, default_value_t = 0.0)]
    pub corrupt_rate: f64,
    /// ACS712 output noise, volts RMS.
    #[arg(long, default_value_t = 0.0035)]
    pub noise_v_rms: f64,
    /// Seed of noise and faults.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also send module-side amps in each sample.
    #[arg(long)]
    pub module_amps: bool,
    /// How long the module takes to answer a TIME_SYNC, µs (a firmware that handles it late).
    #[arg(long, default_value_t = 0)]
    pub sync_reply_delay_us: u32,
    /// Take the next sample this long after each COMMAND, µs (default: on the module's own
    /// timer only); half the host's period puts every sample midway between two commands.
    #[arg(long)]
    pub sample_after_command_us: Option<u32>,
    /// A motor fault: the sensor sees this much more current, A, from `--fault-after-ms` after
    /// the stream started (an over-current for the host to stop on).
    #[arg(long, default_value_t = 0.0)]
    pub fault_current_a: f64,
    /// When `--fault-current-a` starts, ms after the stream started.
    #[arg(long, default_value_t = 0)]
    pub fault_after_ms: u64,
    /// Line noise: for this long, ms, send random bytes at the baud instead of frames.
    #[arg(long, default_value_t = 0)]
    pub garbage_ms: u64,
    /// When `--garbage-ms` starts, ms after the stream started.
    #[arg(long, default_value_t = 0)]
    pub garbage_after_ms: u64,
    /// A runaway sender: for this long, ms, write HEARTBEAT frames as fast as the port takes
    /// them, between the module's own frames.
    #[arg(long, default_value_t = 0)]
    pub flood_ms: u64,
    /// When `--flood-ms` starts, ms after the stream started.
    #[arg(long, default_value_t = 0)]
    pub flood_after_ms: u64,
    /// Also make this symlink to the pseudo-terminal (a stable name, as `/dev/serial/by-id/…`
    /// is for a USB adapter), replacing one that is there, and remove it on exit: a module
    /// started again with the same `--link` is the same port plugged back.
    #[arg(long)]
    pub link: Option<std::path::PathBuf>,
    /// Stop after this many seconds (default: until SIGINT or SIGTERM, which end it as cleanly:
    /// what the host already sent is still read, and the counts are printed).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Departures from docs/protocol.md to play, comma-separated, so `rig check-module` can be
    /// seen to catch them: watchdog (never fires), bad-frame (no FAULT BAD_FRAME), crc (frames
    /// with a bad CRC acted on), unknown-mode (reserved modes applied as DUTY), stop-broadcast
    /// (broadcast STOP_ALL ignored), seq (the 20th sample of each stream lost), other-id (frames
    /// for any id acted on), heartbeat (HEARTBEAT does not feed the watchdog).
    #[arg(long = "break", value_name = "BREAK", value_delimiter = ',')]
    pub breaks: Vec<rig_drivers::mock::module::Break>,
    /// The first sample's seq (65400 brings the 16-bit wrap within a second of stream).
    #[arg(long, default_value_t = 0)]
    pub first_seq: u16,
    /// Serve under SCHED_FIFO with locked memory, as steady as a module's firmware (a shared
    /// machine otherwise delays the mock's samples by milliseconds; refused without the right
    /// privileges, with a warning).
    #[arg(long)]
    pub realtime: bool,
}

impl ModuleArgs {
    fn config(&self) -> ModuleConfig {
        ModuleConfig {
            id: self.id,
            baud: self.baud,
            lag_ms: self.lag_ms,
            drift_ppm: self.drift_ppm,
            clock_offset_us: self.offset_us,
            drop_rate: self.drop_rate,
            corrupt_rate: self.corrupt_rate,
            noise_v_rms: self.noise_v_rms,
            seed: self.seed,
            module_amps: self.module_amps,
            sync_reply_delay_us: self.sync_reply_delay_us,
            sample_after_command_us: self.sample_after_command_us,
            fault_current_a: self.fault_current_a,
            fault_after_ms: self.fault_after_ms,
            garbage_ms: self.garbage_ms,
            garbage_after_ms: self.garbage_after_ms,
            flood_ms: self.flood_ms,
            flood_after_ms: self.flood_after_ms,
            first_seq: self.first_seq,
            breaks: self.breaks.clone(),
            ..ModuleConfig::default()
        }
    }
}

/// Run `rig mock ...`.
pub fn run(c: MockCommand) -> anyhow::Result<ExitCode> {
    match c {
        MockCommand::Module(args) => module(&args),
        MockCommand::Dynamixel(args) => dynamixel(&args),
        MockCommand::Meter(args) => meter(&args),
    }
}

fn meter(args: &MeterArgs) -> anyhow::Result<ExitCode> {
    use rig_calibration::mock_meter::{MockMeter, IDENTITY};
    let mut meter = MockMeter::new(args.probe.clone());
    if let Some(s) = args.seconds {
        let d = Duration::try_from_secs_f64(s.max(0.0))
            .map_err(|_| anyhow::anyhow!("--seconds {s} is not a duration rig can wait"))?;
        std::thread::spawn(move || {
            std::thread::sleep(d);
            std::process::exit(0);
        });
    }
    match (&args.tcp, args.pty) {
        (Some(address), _) => {
            let listener = std::net::TcpListener::bind(address)
                .with_context(|| format!("cannot listen on {address}"))?;
            let local = listener
                .local_addr()
                .context("the listener has no address")?;
            println!("{local}");
            std::io::stdout().flush().ok();
            eprintln!(
                "rig: mock SCPI meter ({IDENTITY}) on tcp {local}, probe {}",
                args.probe.display()
            );
            meter
                .serve_tcp(&listener)
                .context("serving the mock meter")?;
        }
        (None, true) => {
            let pty = Pty::open().context("opening a pseudo-terminal for the mock meter")?;
            println!("{}", pty.path);
            std::io::stdout().flush().ok();
            eprintln!(
                "rig: mock SCPI meter ({IDENTITY}) on {}, probe {}",
                pty.path,
                args.probe.display()
            );
            meter.serve_pty(pty).context("serving the mock meter")?;
        }
        (None, false) => anyhow::bail!("rig mock meter needs --pty or --tcp ADDRESS"),
    }
    Ok(ExitCode::SUCCESS)
}

/// A stop flag raised after `seconds`, if given, and by SIGINT or SIGTERM while the guard lives:
/// a mock stopped either way ends its loop and prints what it counted.
fn stop_after(seconds: Option<f64>) -> anyhow::Result<(StopFlag, SignalGuard)> {
    let stop = StopFlag::new();
    let guard = SignalGuard::install(stop.clone()).context("cannot install signal handlers")?;
    if let Some(s) = seconds {
        let stop = stop.clone();
        let d = Duration::try_from_secs_f64(s.max(0.0))
            .map_err(|_| anyhow::anyhow!("--seconds {s} is not a duration rig can wait"))?;
        std::thread::spawn(move || {
            std::thread::sleep(d);
            stop.raise();
        });
    }
    Ok((stop, guard))
}

fn dynamixel(args: &DynamixelArgs) -> anyhow::Result<ExitCode> {
    let servos = args.servos()?;
    // Before the path is printed: a signal from whoever read it ends the chain cleanly.
    let (stop, _signals) = stop_after(args.seconds)?;
    let pacing = if args.unpaced {
        Pacing::Instant
    } else {
        Pacing::Wire
    };
    // The host end stays open here for as long as the chain runs: a pseudo-terminal whose
    // last slave closes makes the chain's reads fail.
    let (chain, _host_end) = MockChain::start_with(servos, pacing, Clock::monotonic())
        .context("opening a pseudo-terminal for the mock chain")?;
    for &id in &args.overload {
        if !chain.set_hardware_error(id, 0x20) {
            anyhow::bail!("--overload {id}: no servo with that ID in --ids");
        }
    }
    let path = chain
        .port_name()
        .context("the pseudo-terminal has no path")?
        .to_string();
    println!("{path}");
    std::io::stdout().flush().ok();
    eprintln!(
        "rig: mock Dynamixel chain (MX-64(2.0), ids {:?}) serving on {path} at {} baud{}; \
         point rig, the DYNAMIXEL SDK or Dynamixel Wizard at that path",
        args.ids,
        args.baud,
        if args.unpaced { ", unpaced" } else { "" }
    );
    while !stop.is_raised() {
        if let Some(e) = chain.host_error() {
            anyhow::bail!("the mock chain stopped: {e}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!(
        "rig: mock Dynamixel chain done: {} instruction packets, {} CRC errors in them",
        chain.instructions(),
        chain.decoder_stats().crc_errors
    );
    Ok(ExitCode::SUCCESS)
}

fn module(args: &ModuleArgs) -> anyhow::Result<ExitCode> {
    let clock = Clock::monotonic();
    let mut module =
        MockModule::new(args.config(), clock.clone()).context("building the mock module")?;
    let mut pty = Pty::open().context("opening a pseudo-terminal")?;
    // Before the path is printed: a signal from whoever read it ends the module cleanly.
    let (stop, _signals) = stop_after(args.seconds)?;
    let shown = match &args.link {
        Some(link) => {
            match std::fs::remove_file(link) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(e).with_context(|| format!("replacing {}", link.display())),
            }
            std::os::unix::fs::symlink(&pty.path, link)
                .with_context(|| format!("--link {}: making the symlink", link.display()))?;
            link.display().to_string()
        }
        None => pty.path.clone(),
    };
    println!("{shown}");
    std::io::stdout().flush().ok();
    eprintln!(
        "rig: mock module {} serving on {shown} at {} baud; point rig at that path",
        args.id, args.baud
    );
    if args.realtime {
        // After the timer and signal threads exist, so only the serving thread runs
        // SCHED_FIFO; below the host's tick thread (80), which must win a shared core.
        let grant = rig_daq::scheduler::request_realtime(70);
        tracing::info!(?grant, "realtime");
    }
    let served = serve_serial(&mut module, &mut pty.master, &clock, stop.as_atomic());
    // The name goes before the device, as an unplugged adapter's does: a host reopening it
    // never finds a PTY that is not this module's.
    if let Some(link) = &args.link {
        let _ = std::fs::remove_file(link);
    }
    let stats = served.context("serving the mock module")?;
    eprintln!(
        "rig: mock module done: {} frames sent, {} received, {} writes failed, {} STOP_ALL received",
        stats.frames_sent, stats.frames_received, stats.write_failures, stats.stops_received
    );
    if stats.garbage_bytes > 0 || stats.flood_frames > 0 {
        eprintln!(
            "rig: mock module wire faults: {} noise bytes in place of {} frames, {} flood frames",
            stats.garbage_bytes, stats.frames_garbled, stats.flood_frames
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(subcommand)]
        c: MockCommand,
    }

    #[test]
    fn module_knobs_parse_into_the_config() {
        let cli = Cli::try_parse_from([
            "mock",
            "module",
            "--pty",
            "--id",
            "3",
            "--drift-ppm",
            "-25",
            "--drop-rate",
            "0.01",
            "--seconds",
            "2",
            "--garbage-ms",
            "2000",
            "--garbage-after-ms",
            "500",
            "--flood-ms",
            "300",
            "--break",
            "watchdog,seq",
            "--first-seq",
            "65500",
        ])
        .expect("parses");
        let MockCommand::Module(a) = cli.c else {
            panic!("not module: {:?}", cli.c);
        };
        let c = a.config();
        assert_eq!((c.id, c.drift_ppm, c.drop_rate), (3, -25.0, 0.01));
        assert_eq!(
            (
                c.garbage_ms,
                c.garbage_after_ms,
                c.flood_ms,
                c.flood_after_ms
            ),
            (2000, 500, 300, 0)
        );
        assert_eq!(a.seconds, Some(2.0));
        assert_eq!(c.baud, 115_200);
        use rig_drivers::mock::module::Break;
        assert_eq!(
            (c.breaks, c.first_seq),
            (vec![Break::Watchdog, Break::Seq], 65500)
        );
    }

    #[test]
    fn dynamixel_knobs_parse_into_servos() {
        let cli = Cli::try_parse_from([
            "mock",
            "dynamixel",
            "--pty",
            "--ids",
            "1,2",
            "--model",
            "mx64",
            "--baud",
            "1000000",
        ])
        .expect("parses");
        let MockCommand::Dynamixel(a) = cli.c else {
            panic!("not dynamixel: {:?}", cli.c);
        };
        let servos = a.servos().unwrap();
        assert_eq!(servos.len(), 2);
        assert_eq!((servos[1].id, servos[1].baud), (2, 1_000_000));
        let d = Cli::try_parse_from(["mock", "dynamixel"]).unwrap();
        let MockCommand::Dynamixel(d) = d.c else {
            panic!("not dynamixel");
        };
        assert_eq!((d.ids, d.baud), (vec![1, 2, 3, 4], 57_600));
        let bad = Cli::try_parse_from(["mock", "dynamixel", "--baud", "12345"]).unwrap();
        let MockCommand::Dynamixel(bad) = bad.c else {
            panic!("not dynamixel");
        };
        assert!(bad.servos().is_err());
    }
}
