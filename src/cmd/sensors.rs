//! `rig sensors`: read the current sensors for a few seconds and print raw codes and amps.
//!
//! By default it reads the built-in mock: ACS712s on a mock ADS1115 and an INA219 on the same
//! mock I²C bus, fed the mock bus's known test current, on the real clock. With
//! `--i2c /dev/i2c-1` it reads the same chips on hardware; with `--config rig.toml` it reads
//! every sensor of a rig (its modules are opened and kept stopped).
//!
//! It runs rig's one tick loop ([`TickLoop`]) opened without output: the same sources, scan
//! plan check, scheduler and lateness figures as `rig record`, so what it shows is what a
//! recording of the same sensors would hold.

use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{anyhow, Context};
use rig_daq::command::ProfileCommander;
use rig_daq::config::{CommandProfile, CurrentSensor, I2cBus, RigConfig, WheelConfig};
use rig_daq::daemon::{self, mock::test_current_a, RecordOptions, TickLoop, TickOutcome};
use rig_drivers::acs712::{Variant, Wiring};
use rig_drivers::ads1115::{Channel, Pga};
use rig_drivers::ina219::{calibration_register, choose_current_lsb_ua};

/// Arguments of `rig sensors`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct Args {
    /// How long to read, in seconds.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Read real chips on this I²C bus (e.g. /dev/i2c-1) instead of the built-in mock.
    #[arg(long, value_name = "PATH")]
    pub i2c: Option<PathBuf>,
    /// ADS1115 channels to scan: a0..a3 (single-ended) or a0-a1, a0-a3, a1-a3, a2-a3
    /// (differential against a VCC/2 reference).
    #[arg(long, value_delimiter = ',', default_value = "a0,a1", value_parser = parse_channel)]
    pub channels: Vec<Channel>,
    /// ADS1115 address.
    #[arg(long, default_value = "0x48", value_parser = parse_address)]
    pub ads1115: u8,
    /// INA219 address.
    #[arg(long, default_value = "0x40", value_parser = parse_address)]
    pub ina219: u8,
    /// Do not read an INA219.
    #[arg(long)]
    pub no_ina219: bool,
    /// ACS712 part: 05b, 20a or 30a.
    #[arg(long, default_value = "05b", value_parser = parse_variant)]
    pub acs712: Variant,
    /// The ACS712s' measured supply, volts (zero and sensitivity scale with it).
    #[arg(long, default_value_t = 5.0)]
    pub vcc: f64,
    /// ADS1115 full scale, volts: 6.144, 4.096, 2.048, 1.024, 0.512 or 0.256.
    #[arg(long, default_value = "4.096", value_parser = parse_pga)]
    pub pga: Pga,
    /// INA219 shunt resistance, ohms.
    #[arg(long, default_value_t = 0.1)]
    pub shunt_ohms: f64,
    /// I²C clock for the scan plan check, kHz: 100 or 400.
    #[arg(long, default_value_t = 400)]
    pub i2c_khz: u32,
    /// Tick period, milliseconds.
    #[arg(long, default_value_t = 5.0)]
    pub tick_ms: f64,
    /// Print a line every this many milliseconds.
    #[arg(long, default_value_t = 500)]
    pub print_ms: u64,
    /// Run the mock on a virtual clock (instant, deterministic) instead of the real one.
    #[arg(long)]
    pub virtual_clock: bool,
    /// Read every sensor of this rig config instead of the chips the flags describe (its drive
    /// modules are opened and kept stopped; the config's tick is used).
    #[arg(long, value_name = "PATH", conflicts_with_all = ["i2c", "channels", "tick_ms"])]
    pub config: Option<PathBuf>,
}

fn parse_channel(s: &str) -> Result<Channel, String> {
    let c = match s.trim().to_ascii_lowercase().as_str() {
        "a0" => Channel::SingleA0,
        "a1" => Channel::SingleA1,
        "a2" => Channel::SingleA2,
        "a3" => Channel::SingleA3,
        "a0-a1" => Channel::DifferentialA0A1,
        "a0-a3" => Channel::DifferentialA0A3,
        "a1-a3" => Channel::DifferentialA1A3,
        "a2-a3" => Channel::DifferentialA2A3,
        other => {
            return Err(format!(
                "`{other}` is not an ADS1115 channel: use a0..a3, or a0-a1, a0-a3, a1-a3, a2-a3"
            ))
        }
    };
    Ok(c)
}

fn parse_address(s: &str) -> Result<u8, String> {
    let t = s.trim();
    let parsed = match t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
        Some(hex) => u8::from_str_radix(hex, 16),
        None => t.parse::<u8>(),
    };
    parsed.map_err(|_| format!("`{s}` is not a 7-bit I2C address (e.g. 0x48)"))
}

fn parse_variant(s: &str) -> Result<Variant, String> {
    match s.trim().to_ascii_lowercase().trim_start_matches("acs712-") {
        "05b" | "5" | "5a" => Ok(Variant::A05B),
        "20a" | "20" => Ok(Variant::A20A),
        "30a" | "30" => Ok(Variant::A30A),
        other => Err(format!(
            "`{other}` is not an ACS712 part: use 05b, 20a or 30a"
        )),
    }
}

fn parse_pga(s: &str) -> Result<Pga, String> {
    let v: f64 = s
        .trim()
        .trim_end_matches('V')
        .parse()
        .map_err(|_| format!("`{s}` is not a voltage"))?;
    Pga::ALL
        .into_iter()
        .find(|p| (p.full_scale_v() - v).abs() < 1e-9)
        .ok_or_else(|| {
            format!(
                "±{v} V is not an ADS1115 range: use 6.144, 4.096, 2.048, 1.024, 0.512 or 0.256"
            )
        })
}

/// Run `rig sensors`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let stdout = std::io::stdout();
    run_with(&args, &mut stdout.lock())
}

/// The `[[ads1115]]` input name of an ADS1115 channel, as rig.toml writes it.
fn input_name(c: Channel) -> &'static str {
    match c {
        Channel::SingleA0 => "A0",
        Channel::SingleA1 => "A1",
        Channel::SingleA2 => "A2",
        Channel::SingleA3 => "A3",
        Channel::DifferentialA0A1 => "A0-A1",
        Channel::DifferentialA0A3 => "A0-A3",
        Channel::DifferentialA1A3 => "A1-A3",
        Channel::DifferentialA2A3 => "A2-A3",
    }
}

/// The rig config the flags describe: one wheel per ADS1115 channel (wheels 1, 2, …), then the
/// INA219 as the next wheel, all sensor-only, on the mock bus or `--i2c`'s.
fn config_text(args: &Args) -> String {
    let bus = match &args.i2c {
        None => "mock".to_string(),
        Some(p) => p.display().to_string(),
    };
    let bus = toml_string(&bus);
    let mut t = String::new();
    // `write!` to a String cannot fail.
    let _ = write!(
        t,
        "[rig]\nname = \"rig sensors\"\nperiod_ms = {}\nsupply_v = 12.0\n\n\
         [command]\nprofile = \"none\"\n\n\
         [[ads1115]]\nname = \"adc\"\nbus = {bus}\naddress = {}\ndata_rate_sps = 860\n\
         full_scale_v = {}\nmode = \"single_shot\"\ni2c_khz = {}\n",
        args.tick_ms,
        args.ads1115,
        args.pga.full_scale_v(),
        args.i2c_khz
    );
    for (i, c) in args.channels.iter().enumerate() {
        let _ = write!(
            t,
            "\n[[wheel]]\nn = {}\ncurrent = {{ source = \"acs712\", adc = \"adc\", input = \"{}\", \
             variant = \"{}\", vcc_v = {} }}\n",
            i + 1,
            input_name(*c),
            args.acs712.suffix(),
            args.vcc
        );
    }
    if !args.no_ina219 {
        let _ = write!(
            t,
            "\n[[wheel]]\nn = {}\ncurrent = {{ source = \"ina219\", bus = {bus}, address = {}, \
             shunt_ohm = {}, max_current_a = 3.2 }}\n",
            args.channels.len() + 1,
            args.ina219,
            args.shunt_ohms
        );
    }
    t
}

/// `s` as a TOML basic string.
fn toml_string(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => {
                let _ = write!(out, "\\u{:04X}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// What one wheel's sensor is, for the lines: its label and whether the mock bus feeds it (so
/// its true current is known).
struct View {
    label: String,
    mock: bool,
}

fn view(config: &RigConfig, w: &WheelConfig) -> View {
    match &w.current {
        CurrentSensor::Acs712 { adc, input, .. } => {
            let a = &config.ads1115[*adc];
            View {
                label: format!("w{} {}", w.n, input_name(input.channel())),
                mock: a.bus == I2cBus::Mock,
            }
        }
        CurrentSensor::Ina219 { bus, address, .. } => View {
            label: format!("w{} INA219@{address:#04x}", w.n),
            mock: *bus == I2cBus::Mock,
        },
        CurrentSensor::Module { channel, .. } => View {
            label: format!(
                "w{} {} ch{channel}",
                w.n,
                config.module_of(w).map_or("module", |m| m.name.as_str())
            ),
            mock: false,
        },
    }
}

/// Run `rig sensors`, writing to `out`.
pub fn run_with(args: &Args, out: &mut dyn Write) -> anyhow::Result<ExitCode> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        anyhow::bail!("--seconds must be a positive number, not {}", args.seconds);
    }
    if !(args.tick_ms.is_finite() && args.tick_ms > 0.0) {
        anyhow::bail!("--tick-ms must be a positive number, not {}", args.tick_ms);
    }
    // The flags become a rig.toml: refused here in their own words, not at a line of it.
    for (flag, v) in [("--vcc", args.vcc), ("--shunt-ohms", args.shunt_ohms)] {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("{flag} must be a positive number, not {v}");
        }
    }
    if !matches!(args.i2c_khz, 100 | 400) {
        anyhow::bail!(
            "--i2c-khz {}: the plan check knows 100 and 400 kHz",
            args.i2c_khz
        );
    }
    let run_for = Duration::try_from_secs_f64(args.seconds)
        .map_err(|_| anyhow!("--seconds {} is too long", args.seconds))?;
    let (config, what) = match &args.config {
        Some(path) => (
            RigConfig::load(path)?,
            format!("the sensors of {}", path.display()),
        ),
        None => {
            let config = RigConfig::parse(&config_text(args), Path::new("(rig sensors flags)"))
                .context("the sensors the flags describe")?;
            let what = match &args.i2c {
                None => "built-in mock: ADS1115 and INA219 on one mock I2C bus".to_string(),
                Some(p) => format!("{} (real chips)", p.display()),
            };
            (config, what)
        }
    };
    if config.wheels.is_empty() {
        anyhow::bail!("no [[wheel]] to read a current from");
    }
    let virtual_time = args.virtual_clock.then_some(true);
    let clock = daemon::clock_for(&config, virtual_time);
    writeln!(
        out,
        "rig sensors: {what}, {} clock",
        if clock.is_virtual() {
            "virtual"
        } else {
            "real"
        }
    )?;
    describe_sensors(&config, out)?;
    let rig = daemon::open_rig(&config, clock.clone())?;
    let mut tick_loop = TickLoop::open(
        &config,
        rig,
        RecordOptions {
            duration: Some(run_for),
            virtual_time,
            no_output: true,
            ..RecordOptions::default()
        },
    )?;
    let mut commander = ProfileCommander::new(CommandProfile::None)?;
    let views: Vec<View> = config.wheels.iter().map(|w| view(&config, w)).collect();
    let numbers: Vec<u32> = config.wheels.iter().map(|w| w.n).collect();
    let mut stats: Vec<Stats> = views.iter().map(|_| Stats::default()).collect();
    let mut seen: Vec<Option<u64>> = vec![None; views.len()];
    let print_every = Duration::from_millis(args.print_ms.max(1));
    let t0 = clock.now();
    let mut next_print = t0 + print_every;
    let mut ticks_in_line = 0u64;
    while tick_loop.tick(&mut commander) == TickOutcome::Continue {
        ticks_in_line += 1;
        for (i, s) in tick_loop.latest().iter().enumerate() {
            let Some(s) = s else { continue };
            if seen[i] == Some(s.tick) {
                continue;
            }
            seen[i] = Some(s.tick);
            stats[i].n += 1;
            if views[i].mock {
                let err = s.value - test_current_a(numbers[i], s.host_time.as_secs_f64());
                stats[i].sum_sq_err_a += err * err;
                stats[i].worst_err_a = stats[i].worst_err_a.max(err.abs());
            }
        }
        let now = clock.now();
        if now >= next_print {
            let mut line = format!("{:6.2} s ", now.saturating_sub(t0).as_secs_f64());
            for (i, s) in tick_loop.latest().iter().enumerate() {
                let v = &views[i];
                match s {
                    None => {
                        let _ = write!(line, " │ {} (no sample yet)", v.label);
                    }
                    Some(s) => {
                        let _ = write!(line, " │ {} {:6} {:+7.3} A", v.label, s.raw, s.value);
                        if v.mock {
                            let true_a = test_current_a(numbers[i], s.host_time.as_secs_f64());
                            let _ = write!(line, " (mock {true_a:+7.3})");
                        }
                    }
                }
            }
            writeln!(out, "{line} │ {ticks_in_line} ticks")?;
            ticks_in_line = 0;
            while next_print <= now {
                next_print += print_every;
            }
        }
    }
    let summary = tick_loop.finish()?;
    let timing = &summary.timing;
    writeln!(
        out,
        "done: {:.2} s, {} ticks of {} ms, {} missed, lateness p99 {:.3} ms (max {:.3} ms), \
         tick work p99 {:.3} ms, {} failed reads",
        summary.duration.as_secs_f64(),
        summary.ticks,
        config.period.as_secs_f64() * 1e3,
        timing.missed,
        timing.lateness_p99.as_secs_f64() * 1e3,
        timing.lateness_max.as_secs_f64() * 1e3,
        timing.work_p99.as_secs_f64() * 1e3,
        summary.drops.bus_errors
    )?;
    for (i, s) in stats.iter().enumerate() {
        let v = &views[i];
        if v.mock {
            let rms = (s.sum_sq_err_a / s.n.max(1) as f64).sqrt();
            writeln!(
                out,
                "  {}: {} samples; amps vs the mock's current: rms error {:.1} mA, worst {:.1} mA",
                v.label,
                s.n,
                rms * 1e3,
                s.worst_err_a * 1e3
            )?;
        } else {
            writeln!(out, "  {}: {} samples", v.label, s.n)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The header: each ADS1115's sensors and scan plan against the tick, each INA219's
/// calibration. The plan is checked here as the tick loop will, so a plan that does not fit
/// is refused with what fits before anything is opened.
fn describe_sensors(config: &RigConfig, out: &mut dyn Write) -> anyhow::Result<()> {
    let tick_ms = config.period.as_secs_f64() * 1e3;
    for (i, a) in config.ads1115.iter().enumerate() {
        let Some(plan) = config.scan_plan(i) else {
            continue;
        };
        let checked = plan
            .check(config.period)
            .with_context(|| format!("the scan plan of ADS1115 `{}` was refused", a.name))?;
        let p = checked.plan();
        for c in &p.channels {
            let Some(s) = c.sensor else { continue };
            let (lo_a, hi_a) = s.covered_range_a(Wiring::of_channel(c.channel), p.pga);
            writeln!(
                out,
                "  ACS712-{} on {} of {} at {:#04x} (±{} V, {} SPS {}), VCC {:.3} V: {:.1} mV/A, \
                 {:.3} mA per LSB, range {:+.2}..{:+.2} A",
                s.variant.suffix(),
                c.channel,
                a.name,
                a.address,
                p.pga.full_scale_v(),
                p.data_rate.sps(),
                match p.mode {
                    rig_drivers::scan::ScanMode::SingleShot => "single-shot",
                    rig_drivers::scan::ScanMode::Continuous => "continuous",
                },
                s.vcc_v,
                s.sensitivity_v_per_a() * 1e3,
                s.amps_per_lsb(p.pga) * 1e3,
                lo_a.max(-s.variant.range_a()),
                hi_a.min(s.variant.range_a())
            )?;
        }
        writeln!(
            out,
            "  scan plan of {}: {}, {:.0} % of the {tick_ms} ms tick",
            a.name,
            checked.budget(),
            checked.tick_fraction() * 100.0
        )?;
    }
    for w in &config.wheels {
        if let CurrentSensor::Ina219 {
            address,
            shunt_ohm,
            max_current_a,
            ..
        } = w.current.clone()
        {
            let lsb_a = choose_current_lsb_ua(max_current_a) as f64 * 1e-6;
            writeln!(
                out,
                "  INA219 at {address:#04x} (wheel {}): {shunt_ohm} Ω shunt, Cal {} ({:.0} µA \
                 per LSB, up to {max_current_a:.2} A)",
                w.n,
                calibration_register(lsb_a, shunt_ohm),
                lsb_a * 1e6
            )?;
        }
    }
    Ok(())
}

/// Per-wheel statistics over the run.
#[derive(Default)]
struct Stats {
    n: u64,
    sum_sq_err_a: f64,
    worst_err_a: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(argv: &[&str]) -> Result<Args, clap::Error> {
        Cli::try_parse_from(std::iter::once("sensors").chain(argv.iter().copied())).map(|c| c.args)
    }

    #[test]
    fn defaults_are_the_mock_for_three_seconds() {
        let a = parse(&[]).unwrap();
        assert_eq!(a.seconds, 3.0);
        assert_eq!(a.i2c, None);
        assert_eq!(a.channels, [Channel::SingleA0, Channel::SingleA1]);
        assert_eq!(
            (a.ads1115, a.ina219, a.pga),
            (0x48, 0x40, Pga::Within4_096V)
        );
    }

    #[test]
    fn parses_channels_addresses_and_parts() {
        let a = parse(&[
            "--channels",
            "a0-a3,a1-a3",
            "--ads1115",
            "0x49",
            "--acs712",
            "30a",
            "--pga",
            "1.024",
        ])
        .unwrap();
        assert_eq!(
            a.channels,
            [Channel::DifferentialA0A3, Channel::DifferentialA1A3]
        );
        assert_eq!(
            (a.ads1115, a.acs712, a.pga),
            (0x49, Variant::A30A, Pga::Within1_024V)
        );
        assert!(parse(&["--channels", "a4"]).is_err());
        assert!(parse(&["--pga", "3.3"]).is_err());
    }

    #[test]
    fn four_channels_are_refused_with_what_fits() {
        let a = parse(&["--channels", "a0,a1,a2,a3", "--virtual-clock"]).unwrap();
        let err = run_with(&a, &mut Vec::new()).unwrap_err();
        let text = format!("{err:#}");
        assert!(text.contains("2 of these channels fit"), "{text}");
    }

    /// The `rms error` figure of a summary line.
    fn rms_ma(line: &str) -> f64 {
        line.split("rms error ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no rms error in {line:?}"))
    }

    #[test]
    fn mock_run_prints_lines_and_recovers_the_current() {
        let a = parse(&["--seconds", "2", "--virtual-clock"]).unwrap();
        let mut out = Vec::new();
        assert_eq!(run_with(&a, &mut out).unwrap(), ExitCode::SUCCESS);
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        // A line per 0.5 s, each naming the three wheels.
        let rows: Vec<&&str> = lines.iter().filter(|l| l.ends_with("ticks")).collect();
        assert_eq!(rows.len(), 4, "{text}");
        assert!(rows
            .iter()
            .all(|l| l.contains("w1 A0") && l.contains("w2 A1") && l.contains("w3 INA219@0x40")));
        assert!(
            lines
                .iter()
                .any(|l| l.starts_with("done: 2.00 s, 400 ticks of 5 ms, 0 missed")),
            "{text}"
        );
        assert!(text.contains("Cal 4096"), "{text}");
        assert!(
            text.contains("3.683 ms per scan, 74 % of the 5 ms tick"),
            "{text}"
        );
        // Through the tick loop, every tick gives every wheel a sample; the ACS712 path is within
        // an ADS1115 step (0.68 mA) rms of the mock's current, the INA219 within 3 of its
        // 100 µA steps plus its conversion's averaging of a moving current.
        for (label, bound_ma) in [("w1 A0", 1.0), ("w2 A1", 1.0), ("w3 INA219@0x40", 3.0)] {
            let summary = lines
                .iter()
                .find(|l| l.trim_start().starts_with(&format!("{label}: 400 samples")))
                .unwrap_or_else(|| panic!("no 400-sample summary for {label}: {text}"));
            let rms = rms_ma(summary);
            assert!(rms < bound_ma, "{summary}");
        }
    }

    #[test]
    fn a_rig_config_reads_every_sensor_of_the_rig_with_its_modules_stopped() {
        let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/mock-sensors.toml");
        let a = parse(&["--config", config, "--seconds", "1", "--virtual-clock"]).unwrap();
        let mut out = Vec::new();
        assert_eq!(run_with(&a, &mut out).unwrap(), ExitCode::SUCCESS);
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("the sensors of"), "{text}");
        assert!(
            text.contains("done: 1.00 s, 200 ticks of 5 ms, 0 missed"),
            "{text}"
        );
        for label in ["w1 A0: 200 samples", "w2 INA219@0x40: 200 samples"] {
            let line = text
                .lines()
                .find(|l| l.trim_start().starts_with(label))
                .unwrap_or_else(|| panic!("no {label}: {text}"));
            assert!(rms_ma(line) < 3.0, "{line}");
        }
        // The file names the chips: the flags that describe chips conflict with it.
        assert!(parse(&["--config", config, "--channels", "a0"]).is_err());
    }

    #[test]
    fn bad_numbers_are_refused_by_their_flag() {
        for (argv, text) in [
            ("--vcc=nan", "--vcc must be a positive number, not NaN"),
            (
                "--shunt-ohms=-1",
                "--shunt-ohms must be a positive number, not -1",
            ),
        ] {
            let a = parse(&[argv]).unwrap();
            let err = format!("{:#}", run_with(&a, &mut Vec::new()).unwrap_err());
            assert_eq!(err, text);
        }
    }

    #[test]
    fn real_hardware_path_names_the_missing_bus() {
        let a = parse(&["--i2c", "/dev/i2c-1", "--seconds", "1"]).unwrap();
        let err = run_with(&a, &mut Vec::new()).unwrap_err();
        let text = format!("{err:#}");
        assert!(text.contains("/dev/i2c-1 does not exist"), "{text}");
    }
}
