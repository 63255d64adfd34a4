//! `rig simulate`: drive the robot model along a path and report currents and energy.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rig_hil::params::BUILTIN_NAMES;
use rig_hil::{Params, Simulator, Summary, Trajectory};

/// Arguments of `rig simulate`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
#[command(group(clap::ArgGroup::new("which").required(true).args(["config", "all"])))]
pub struct Args {
    /// Configuration: diff2, diff4, omni3, omni4, mecanum4, or a path to a parameter TOML.
    #[arg(long)]
    pub config: Option<String>,
    /// Simulate all five built-in configurations.
    #[arg(long)]
    pub all: bool,
    /// Path: `square` (the source's: turns on the spot for diff2/diff4; forward, sideways,
    /// backwards, sideways back for the holonomic ones), `square-turns` (turns on the spot, every
    /// configuration), `square-strafe` (holonomic only), or a CSV file of
    /// timed twists (`t_s,vx_m_s,vy_m_s,wz_rad_s`) or waypoints (`t_s,x_m,y_m,yaw_rad`).
    #[arg(long, default_value = "square")]
    pub path: String,
    /// Write the series per tick: `.csv`, or `.mcap` (a rig recording with `/wheel/<n>/simulated`,
    /// `command` and `speed` topics). With --all, the configuration name is added to the
    /// file name (`sim.csv` → `sim-diff2.csv`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Draw current per wheel over time (SVG). With --all, one file per configuration.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Print a JSON array (one object per configuration) instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// Run `rig simulate`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if let Some(out) = &args.out {
        match extension(out).as_deref() {
            Some("csv") | Some("mcap") => {}
            _ => anyhow::bail!("{}: --out must end in .csv or .mcap", out.display()),
        }
    }
    if let Some(plot) = &args.plot {
        if extension(plot).as_deref() != Some("svg") {
            anyhow::bail!("{}: --plot must end in .svg", plot.display());
        }
    }
    let configs: Vec<String> = match (&args.config, args.all) {
        (Some(_), true) => anyhow::bail!("give either --config or --all, not both"),
        (Some(c), false) => vec![c.clone()],
        (None, _) => BUILTIN_NAMES.iter().map(|s| s.to_string()).collect(),
    };
    let many = configs.len() > 1;
    let mut summaries = Vec::with_capacity(configs.len());
    for config in &configs {
        let params = Params::load(config).map_err(|e| rig_toml_hint(e, config))?;
        let trajectory = Trajectory::load(&args.path, &params)?;
        let series = match Simulator::new(&params, &trajectory).and_then(|sim| sim.run()) {
            Ok(series) => series,
            // With --all, a path only some configurations can follow (square-strafe) runs on
            // those; asked for one configuration by name, it is an error.
            Err(err @ rig_hil::HilError::PathNotFeasible { .. }) if many => {
                eprintln!("rig simulate: skipping {}: {err}", params.name);
                continue;
            }
            Err(err) => {
                return Err(anyhow::Error::new(err)
                    .context(format!("simulating {} on {}", params.name, args.path)))
            }
        };
        // The model never refuses a path its motors cannot follow; it falls behind. Say so, or
        // the table reads as the run that was asked for.
        for (wheel, off) in series.wheels.iter().zip(series.off_command_fraction()) {
            if off > 0.05 {
                eprintln!(
                    "rig simulate: warning: {} {} was off its commanded speed on {:.0} % of its moving ticks: the path asks more than its drive gives, so this run does not follow it",
                    params.name,
                    wheel.name,
                    off * 100.0
                );
            }
        }
        if let Some(out) = &args.out {
            let path = per_configuration(out, &params.name, many);
            if extension(&path).as_deref() == Some("mcap") {
                write_mcap(&series, &params, &path)?;
            } else {
                let file = File::create(&path)
                    .with_context(|| format!("cannot create {}", path.display()))?;
                let mut writer = BufWriter::new(file);
                series
                    .write_csv(&mut writer)
                    .and_then(|()| writer.flush())
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            // On stderr: stdout holds the table or the JSON.
            eprintln!("rig simulate: wrote {}", path.display());
        }
        if let Some(plot) = &args.plot {
            let path = per_configuration(plot, &params.name, many);
            rig_hil::plot::plot_currents(&series, &path)?;
            eprintln!("rig simulate: wrote {}", path.display());
        }
        summaries.push(Summary::from_series(&series)?);
    }
    let mut stdout = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut stdout, &summaries)?;
        writeln!(stdout)?;
    } else {
        for (k, s) in summaries.iter().enumerate() {
            if k > 0 {
                writeln!(stdout)?;
            }
            write!(stdout, "{s}")?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// A parameter file that does not parse but has a `[rig]` or `[[module]]` table is a rig.toml
/// given where a model's parameters are wanted: say so, since the parser's "unknown field
/// `command`" does not.
fn rig_toml_hint(err: rig_hil::HilError, config: &str) -> anyhow::Error {
    let rig_toml = matches!(err, rig_hil::HilError::ParamsSyntax { .. })
        && std::fs::read_to_string(config).is_ok_and(|text| {
            text.lines()
                .any(|l| matches!(l.trim(), "[rig]" | "[[module]]" | "[[wheel]]"))
        });
    let err = anyhow::Error::new(err);
    if rig_toml {
        err.context(format!(
            "{config} is a rig configuration (rig.toml); --config wants a model parameter file \
             (as in hil/params/, e.g. diff2.toml) or a built-in name: {}",
            BUILTIN_NAMES.join(", ")
        ))
    } else {
        err
    }
}

/// Write a simulated run as a rig recording: per wheel `/wheel/<n>/simulated` (A),
/// `/wheel/<n>/command` and `/wheel/<n>/speed` (rad/s), wheels numbered from 1 as in rig.toml,
/// stamped with the tick and the tick's time on a virtual clock; the parameters are attached.
fn write_mcap(series: &rig_hil::Series, params: &Params, path: &Path) -> anyhow::Result<()> {
    use rig_daq::recorder::{Recorder, RecorderOptions, Session};
    use rig_daq::sample::{Quantity, Sample, Topic, Unit};

    let clock = rig_clock::Clock::virtual_clock();
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown".into());
    let session = Session::new(env!("CARGO_PKG_VERSION"), host)
        .with_attachment(
            "model-parameters.toml",
            "application/toml",
            params.to_toml()?.into_bytes(),
        )
        .with_extra("source", "rig simulate")
        .with_extra("configuration", params.name.clone())
        .with_extra("path", series.path.clone());
    let options = RecorderOptions {
        session,
        overwrite: true,
        ..RecorderOptions::default()
    };
    let mut recorder = Recorder::create(path, &clock, options)
        .with_context(|| format!("cannot create {}", path.display()))?;
    for (tick, &t_s) in series.time_s.iter().enumerate() {
        let host_time = std::time::Duration::from_secs_f64(t_s.max(0.0));
        clock.sleep_until(host_time);
        for (k, wheel) in series.wheels.iter().enumerate() {
            let n = u8::try_from(k + 1).context("more than 255 wheels")?;
            let values = [
                (Quantity::Simulated, wheel.current_a[tick], Unit::Ampere),
                (
                    Quantity::Command,
                    wheel.speed_command_rad_s[tick],
                    Unit::RadianPerSecond,
                ),
                (
                    Quantity::Speed,
                    wheel.speed_rad_s[tick],
                    Unit::RadianPerSecond,
                ),
            ];
            for (quantity, value, unit) in values {
                recorder.write(&Sample {
                    topic: Topic::new(n, quantity),
                    tick: tick as u64,
                    host_time,
                    device_time_us: None,
                    sequence: None,
                    raw: 0,
                    value,
                    unit,
                })?;
            }
        }
    }
    recorder
        .finish()
        .with_context(|| format!("cannot finish {}", path.display()))?;
    Ok(())
}

fn extension(path: &Path) -> Option<String> {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
}

/// `sim.csv` → `sim-diff2.csv` when several configurations share one --out.
fn per_configuration(path: &Path, name: &str, many: bool) -> PathBuf {
    if !many {
        return path.to_owned();
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    path.with_file_name(format!("{stem}-{name}{ext}"))
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(argv: &[&str]) -> Result<Args, clap::Error> {
        Cli::try_parse_from(std::iter::once("simulate").chain(argv.iter().copied())).map(|c| c.args)
    }

    #[test]
    fn parses_the_documented_forms() {
        let a = parse(&[
            "--config", "diff2", "--path", "square", "--out", "sim.csv", "--plot", "sim.svg",
        ])
        .unwrap();
        assert_eq!(a.config.as_deref(), Some("diff2"));
        assert_eq!(a.out, Some(PathBuf::from("sim.csv")));
        let a = parse(&["--all", "--json"]).unwrap();
        assert!(a.all && a.json && a.path == "square");
        assert!(parse(&[]).is_err(), "one of --config / --all is required");
        assert!(parse(&["--all", "--config", "diff2"]).is_err());
    }

    #[test]
    fn other_output_kinds_are_refused_clearly() {
        let a = parse(&["--config", "diff2", "--out", "sim.txt"]).unwrap();
        let err = run(a).unwrap_err().to_string();
        assert!(err.contains("must end in .csv or .mcap"), "{err}");
    }

    #[test]
    fn several_configurations_get_their_own_files() {
        assert_eq!(
            per_configuration(Path::new("out/sim.csv"), "omni3", true),
            PathBuf::from("out/sim-omni3.csv")
        );
        assert_eq!(
            per_configuration(Path::new("sim.csv"), "omni3", false),
            PathBuf::from("sim.csv")
        );
    }

    #[test]
    fn mcap_output_reads_back_with_the_model_values() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sim.mcap");
        let params = Params::load("diff2").unwrap();
        let trajectory = Trajectory::load("square", &params).unwrap();
        let series = Simulator::new(&params, &trajectory).unwrap().run().unwrap();
        write_mcap(&series, &params, &path).unwrap();

        let rec = rig_daq::reader::read(&path).unwrap();
        use rig_daq::sample::{Quantity, Topic};
        for (k, wheel) in series.wheels.iter().enumerate() {
            let n = (k + 1) as u8;
            let current: Vec<_> = rec.samples_of(Topic::new(n, Quantity::Simulated)).collect();
            assert_eq!(current.len(), series.len());
            for (tick, s) in current.iter().enumerate() {
                assert_eq!(s.tick, tick as u64);
                assert!((s.value - wheel.current_a[tick]).abs() < 1e-12);
            }
            let speed = rec.samples_of(Topic::new(n, Quantity::Speed)).count();
            assert_eq!(speed, series.len());
        }
        let attached = rec.attachment("model-parameters.toml").unwrap();
        let back = Params::from_toml_str(
            std::str::from_utf8(attached).unwrap(),
            Path::new("attached"),
        )
        .unwrap();
        assert_eq!(back.name, "diff2");
    }

    #[test]
    fn a_rig_toml_given_as_the_model_is_named_for_what_it_is() {
        let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/mock-diff2.toml");
        let a = parse(&["--config", config]).unwrap();
        let err = format!("{:#}", run(a).unwrap_err());
        assert!(
            err.starts_with(&format!(
                "{config} is a rig configuration (rig.toml); --config wants a model parameter file"
            )),
            "{err}"
        );
        assert!(err.contains("diff2, diff4"), "{err}");
        // The parser's own words stay, with their line.
        assert!(
            err.contains("unknown field `rig`") || err.contains("unknown field"),
            "{err}"
        );
    }

    #[test]
    fn all_skips_configurations_that_cannot_follow_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sim.csv");
        let a = parse(&[
            "--all",
            "--path",
            "square-strafe",
            "--out",
            out.to_str().unwrap(),
        ])
        .unwrap();
        run(a).unwrap();
        for name in ["omni3", "omni4", "mecanum4"] {
            assert!(
                dir.path().join(format!("sim-{name}.csv")).exists(),
                "{name}"
            );
        }
        for name in ["diff2", "diff4"] {
            assert!(
                !dir.path().join(format!("sim-{name}.csv")).exists(),
                "{name}"
            );
        }
        let one = parse(&["--config", "diff2", "--path", "square-strafe"]).unwrap();
        let err = format!("{:#}", run(one).unwrap_err());
        assert!(err.contains("cannot move sideways"), "{err}");
    }
}
