//! `rig check-config`: validate a rig.toml and say what it describes.

use std::path::PathBuf;
use std::process::ExitCode;

use rig_daq::config::{CurrentSensor, I2cBus, RigConfig, Transport};

/// Arguments of `rig check-config`.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct Args {
    /// The configuration file.
    pub file: PathBuf,
}

/// Run `rig check-config`: exit 0 and a description when the file is good, 1 and every problem
/// (file:line:col: what was expected) when it is not.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let config = match RigConfig::load(&args.file) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            let n = e.diagnostics().len();
            if n > 1 {
                eprintln!("{n} problems in {}", args.file.display());
            }
            return Ok(ExitCode::FAILURE);
        }
    };
    print!("{}", describe(&config));
    Ok(ExitCode::SUCCESS)
}

/// What a good config describes, as `check-config` prints it.
pub fn describe(c: &RigConfig) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "{}: ok", c.file.display());
    let _ = writeln!(
        s,
        "  rig `{}`{}: tick {} ms, supply {} V, {} clock",
        c.name,
        c.configuration
            .map(|k| format!(" ({})", k.name()))
            .unwrap_or_default(),
        c.period.as_secs_f64() * 1e3,
        c.supply_v,
        if c.virtual_time { "virtual" } else { "host" }
    );
    for m in &c.modules {
        let how = match &m.transport {
            Transport::Serial { port, baud } => format!("serial {} at {baud} baud", port.display()),
            Transport::Can { interface } => format!("CAN on {interface}"),
            Transport::Dynamixel {
                port,
                baud,
                fast_sync_read,
            } => {
                let read = if *fast_sync_read {
                    ", Fast Sync Read"
                } else {
                    ""
                };
                format!("Dynamixel servo on {} at {baud} baud{read}", port.display())
            }
            Transport::Mock {
                seed,
                drop_rate,
                corrupt_rate,
                drift_ppm,
                sensor_gain,
                sensor_offset_a,
            } => {
                let chain = if *sensor_gain != 1.0 || *sensor_offset_a != 0.0 {
                    format!(", sensor chain {sensor_gain}·I {sensor_offset_a:+} A")
                } else {
                    String::new()
                };
                format!(
                    "mock (seed {seed}, clock {drift_ppm:+} ppm, drops {drop_rate}, \
                     corruption {corrupt_rate}{chain})"
                )
            }
        };
        let _ = writeln!(s, "  module {} (id {}): {how}", m.name, m.id);
    }
    for a in &c.ads1115 {
        let _ = writeln!(
            s,
            "  ads1115 {} at {:#04x} on {}: {} SPS, ±{} V, {}",
            a.name,
            a.address,
            bus_name(&a.bus),
            a.data_rate_sps,
            a.full_scale_v,
            match a.mode {
                rig_daq::config::AdsMode::SingleShot => "single-shot",
                rig_daq::config::AdsMode::Continuous => "continuous",
            }
        );
    }
    for line in dynamixel_budget(c) {
        let _ = writeln!(s, "  {line}");
    }
    for (i, a) in c.ads1115.iter().enumerate() {
        if let Some(plan) = c.scan_plan(i) {
            if let Ok(checked) = plan.check(c.period) {
                let _ = writeln!(
                    s,
                    "  ads1115 {} scan fits the tick at worst: {} ({:.0} % of the tick)",
                    a.name,
                    checked.budget(),
                    checked.tick_fraction() * 100.0
                );
            }
        }
    }
    for w in &c.wheels {
        let sensor = match &w.current {
            CurrentSensor::Acs712 { adc, input, .. } => {
                format!("ACS712 on {} {input}", c.ads1115[*adc].name)
            }
            CurrentSensor::Ina219 { bus, address, .. } => {
                format!("INA219 at {address:#04x} on {}", bus_name(bus))
            }
            CurrentSensor::Module { channel, sensor } => format!(
                "module-reported, channel {channel} (ACS712 {:.1} mV/A, zero {:.3} V)",
                sensor.sensitivity_v_per_a() * 1e3,
                sensor.zero_v() + sensor.zero_offset_v
            ),
        };
        let _ = writeln!(
            s,
            "  wheel {}: module {}, current {sensor}, calibrated I = {}{}",
            w.n,
            c.module_of(w)
                .map_or("none (measured only)", |m| m.name.as_str()),
            w.calibration,
            w.calibration_file
                .as_ref()
                .map(|f| format!(
                    " (from {}: {}{})",
                    f.path.display(),
                    f.sensor,
                    f.date
                        .as_ref()
                        .map(|d| format!(", {d}"))
                        .unwrap_or_default()
                ))
                .unwrap_or_default()
        );
    }
    let _ = writeln!(s, "  recordings go to {}", c.output_dir.display());
    let rotate = match (c.recording.rotate_bytes, c.recording.rotate_every) {
        (None, None) => "one file per recording".to_string(),
        (bytes, every) => {
            let mut when = Vec::new();
            if let Some(b) = bytes {
                when.push(format!("{} MB", b as f64 / 1e6));
            }
            if let Some(d) = every {
                when.push(format!("{} s", d.as_secs_f64()));
            }
            format!("a new file every {}", when.join(" or "))
        }
    };
    let _ = writeln!(s, "  rotation: {rotate}");
    s
}

fn bus_name(b: &I2cBus) -> String {
    match b {
        I2cBus::Linux(p) => p.display().to_string(),
        I2cBus::Mock => "the mock bus".into(),
    }
}

/// Per Dynamixel chain, what its tick costs on the wire at its baud rate (Return Delay Time 0,
/// as rig sets it at start-up): one Sync Write of every goal velocity and one Sync Read of every
/// present current and velocity, what Fast Sync Read would take instead, and what fits the tick:
/// how many servos at this baud rate, or the lowest baud rate for these servos.
fn dynamixel_budget(c: &RigConfig) -> Vec<String> {
    use rig_drivers::dynamixel::timing::{chain_tick, BAUD_RATES};
    let tick = c.period;
    let share = |d: std::time::Duration| 100.0 * d.as_secs_f64() / tick.as_secs_f64();
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    c.dynamixel_chains()
        .into_iter()
        .map(|chain| {
            let n = chain.modules.len();
            let baud = chain.baud;
            let ids: Vec<String> = chain
                .modules
                .iter()
                .map(|&i| c.modules[i].id.to_string())
                .collect();
            let sync = chain_tick(baud, 0, n, false);
            let fast = chain_tick(baud, 0, n, true);
            // Servos past 252 cannot share a bus anyway.
            let most = (1..=252).take_while(|&k| chain_tick(baud, 0, k, false) <= tick).last();
            let verdict = if sync <= tick {
                format!(
                    "fits; up to {} servos would at this baud rate",
                    most.unwrap_or(0)
                )
            } else {
                let lowest = BAUD_RATES
                    .iter()
                    .find(|&&b| chain_tick(b, 0, n, false) <= tick)
                    .map_or("no baud rate the servo has".to_string(), |b| {
                        format!("{b} baud")
                    });
                format!(
                    "does NOT fit: {} at this baud rate, or {lowest} for these {n}",
                    match most {
                        Some(k) => format!("at most {k} servo{}", if k == 1 { "" } else { "s" }),
                        None => "not one servo".to_string(),
                    }
                )
            };
            format!(
                "dynamixel chain {} at {baud} baud, {n} servo{} (id {}): one Sync Write + one Sync Read a tick {:.2} ms ({:.0} % of the tick), {verdict}; with Fast Sync Read {:.2} ms ({:.0} %)",
                chain.port.display(),
                if n == 1 { "" } else { "s" },
                ids.join(", "),
                ms(sync),
                share(sync),
                ms(fast),
                share(fast),
            )
        })
        .collect()
}

#[cfg(test)]
mod dynamixel_tests {
    use super::*;

    fn chain(baud: u32, ids: &[u8]) -> RigConfig {
        let mut text = String::from("[rig]\nperiod_ms = 5\nsupply_v = 12\n");
        for &id in ids {
            text += &format!(
                "[[module]]\nname = \"d{id}\"\nkind = \"dynamixel\"\nport = \"/dev/ttyUSB0\"\nbaud = {baud}\nid = {id}\n[[wheel]]\nn = {id}\nmodule = \"d{id}\"\ncurrent = {{ source = \"module\" }}\n"
            );
        }
        RigConfig::parse(&text, std::path::Path::new("r.toml")).unwrap()
    }

    #[test]
    fn a_chain_at_57600_does_not_fit_and_says_what_would() {
        // 4 servos: a 34-byte Sync Write (5.90 ms) alone is over the tick; the Sync Read adds
        // 86 bytes (14.93 ms): 20.83 ms.
        let lines = dynamixel_budget(&chain(57_600, &[1, 2, 3, 4]));
        assert_eq!(lines.len(), 1, "{lines:?}");
        let l = &lines[0];
        assert!(l.contains("4 servos (id 1, 2, 3, 4)"), "{l}");
        assert!(l.contains("20.83 ms"), "{l}");
        assert!(
            l.contains("does NOT fit: not one servo at this baud rate, or 1000000 baud"),
            "{l}"
        );
    }

    #[test]
    fn a_chain_at_1_mbps_fits_and_says_how_many_would() {
        // 1.20 ms for 4: 340 µs of Sync Write, 860 µs of Sync Read; Fast Sync Read 1.00 ms.
        // 20 servos: 10 + 4 + 100 = 114 bytes of Sync Write + 34 + 20 × 17 = 374 of Sync Read:
        // 4.88 ms; 21 would take 5.11 ms.
        let l = &dynamixel_budget(&chain(1_000_000, &[1, 2, 3, 4]))[0];
        assert!(
            l.contains("1.20 ms (24 % of the tick), fits; up to 20 servos"),
            "{l}"
        );
        assert!(l.contains("with Fast Sync Read 1.00 ms (20 %)"), "{l}");
    }
}
