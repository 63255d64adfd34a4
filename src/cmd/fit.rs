//! `rig fit`: identify a configuration's uncertain parameters from target segment currents or
//! from a HIL recording's measured currents (`--recording`), or report the model's figures
//! beside the targets (`--report`).

use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rig_hil::fit::{
    self, FigureResult, FitOutcome, FreeParameter, RecordingFit, RecordingFitOutcome, TargetFile,
};
use rig_hil::Params;

/// Arguments of `rig fit`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct Args {
    /// Configuration to fit: a parameter TOML file or a built-in name. With --report, only this
    /// one (default: every configuration the targets name, from the built-in files). With
    /// --recording, the model to start from (default: the recording's attached model file).
    #[arg(long)]
    pub config: Option<String>,
    /// Target segment currents (e.g. hil/targets/source-simulated.toml).
    #[arg(
        long,
        required_unless_present = "recording",
        conflicts_with = "recording"
    )]
    pub targets: Option<PathBuf>,
    /// Fit to this HIL recording's measured currents instead (aligned by the analysis's lag,
    /// the model driven by the recorded commands).
    #[arg(long, value_name = "RUN.mcap", conflicts_with = "report")]
    pub recording: Option<PathBuf>,
    /// Parameters to fit, comma separated, each `name` or `name=lo:hi` (default: the file's
    /// `assumed` ones that a fit may change). A drive module's own idle current or gearbox
    /// friction by its wheel's name: `wheels.M2.idle_current_a`.
    #[arg(long, value_delimiter = ',')]
    pub free: Vec<String>,
    /// Where to write the fitted parameter file (default: `<config>.fitted.toml` in the
    /// current folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Do not fit: print the model's figures beside the targets as a Markdown table.
    #[arg(long)]
    pub report: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Run `rig fit`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if let Some(recording) = &args.recording {
        return run_recording(&args, recording);
    }
    let Some(targets_path) = &args.targets else {
        anyhow::bail!("rig fit needs --targets or --recording");
    };
    let targets = TargetFile::from_file(targets_path)?;
    if args.report {
        return report(&args, &targets);
    }
    let Some(config) = &args.config else {
        anyhow::bail!("rig fit needs --config (or --report)");
    };
    let params = Params::load(config)?;
    let text = match Params::builtin_toml(config) {
        Some(t) => t.to_owned(),
        None => std::fs::read_to_string(config).with_context(|| format!("cannot read {config}"))?,
    };
    let free = free_parameters(&args.free, &text)?;
    if targets.of_configuration(&params.name).next().is_none() {
        anyhow::bail!(
            "{}: no target for configuration {}",
            targets_path.display(),
            params.name
        );
    }
    let outcome = fit::fit(&params, &targets, &free)
        .with_context(|| format!("fitting {} to {}", params.name, targets_path.display()))?;
    let fitted_figures = outcome.figures.iter().filter(|f| f.fitted).count();
    let note = format!(
        "{} ({fitted_figures} figures), {}",
        targets_path.display(),
        fit::today_utc()
    );
    let new_text = fit::rewrite_params(&text, &outcome.values, &note)?;
    let out = out_path(&args, config, &params.name);
    std::fs::write(&out, new_text).with_context(|| format!("cannot write {}", out.display()))?;
    let mut stdout = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut stdout, &outcome)?;
        writeln!(stdout)?;
    } else {
        write!(stdout, "{}", describe(&outcome))?;
        writeln!(stdout, "wrote {}", out.display())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `--free` as given, or the file's `assumed` fittable parameters.
fn free_parameters(given: &[String], text: &str) -> anyhow::Result<Vec<FreeParameter>> {
    let names = if given.is_empty() {
        fit::assumed_parameters(text)
    } else {
        given.to_vec()
    };
    Ok(names
        .iter()
        .map(|n| FreeParameter::parse(n))
        .collect::<Result<Vec<_>, _>>()?)
}

/// `--out`, or `<config stem>.fitted.toml` in the current folder.
fn out_path(args: &Args, config: &str, name: &str) -> PathBuf {
    args.out.clone().unwrap_or_else(|| {
        let stem = Path::new(config)
            .file_stem()
            .map_or_else(|| name.to_owned(), |s| s.to_string_lossy().into_owned());
        PathBuf::from(format!("{stem}.fitted.toml"))
    })
}

/// `rig fit --recording`: the free parameters fitted to a HIL recording's measured currents.
fn run_recording(args: &Args, recording: &Path) -> anyhow::Result<ExitCode> {
    let data = RecordingFit::read(recording)
        .with_context(|| format!("reading {}", recording.display()))?;
    let (params, text, config) = match &args.config {
        Some(config) => {
            let params = Params::load(config)?;
            let text = match Params::builtin_toml(config) {
                Some(t) => t.to_owned(),
                None => std::fs::read_to_string(config)
                    .with_context(|| format!("cannot read {config}"))?,
            };
            (params, text, config.clone())
        }
        None => {
            let text = data.model_text.clone().with_context(|| {
                format!(
                    "{} has no model.toml attached: give the model to start from with --config",
                    recording.display()
                )
            })?;
            let origin = format!("{} (model.toml)", recording.display());
            let params = Params::from_toml_str(&text, Path::new(&origin))?;
            let name = params.name.clone();
            (params, text, name)
        }
    };
    let free = free_parameters(&args.free, &text)?;
    let outcome = fit::fit_recording(&params, &data, &free)
        .with_context(|| format!("fitting {} to {}", params.name, recording.display()))?;
    let note = format!(
        "{} ({} samples, lag {:+.2} ms), {}",
        recording.display(),
        outcome.samples,
        outcome.lag_s * 1e3,
        fit::today_utc()
    );
    let new_text = fit::rewrite_params(&text, &outcome.values, &note)?;
    let out = out_path(args, &config, &params.name);
    std::fs::write(&out, new_text).with_context(|| format!("cannot write {}", out.display()))?;
    let mut stdout = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut stdout, &outcome)?;
        writeln!(stdout)?;
    } else {
        write!(stdout, "{}", describe_recording(&outcome, &data))?;
        writeln!(stdout, "wrote {}", out.display())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// A recording fit as text: alignment, values with uncertainty, RMS per wheel before and after.
fn describe_recording(outcome: &RecordingFitOutcome, data: &RecordingFit) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: fitted to {} ({} on {}, {} ticks): {} samples, measurement lag {:+.2} ms \
         (fitted with the parameters; the analysis's {:+.2} ms with the starting model); {} model \
         runs ({})",
        outcome.configuration,
        outcome.recording,
        data.model_origin,
        data.path,
        data.ticks(),
        outcome.samples,
        outcome.lag_s * 1e3,
        outcome.start_lag_s * 1e3,
        outcome.runs,
        outcome.termination
    );
    for v in &outcome.values {
        let sigma = v.sigma.map_or("σ unknown".into(), |s| format!("± {s:.3e}"));
        let _ = writeln!(
            s,
            "  {:<42} {:>12.6} {sigma:<14} (from {}, bounds {}..{})",
            v.name, v.value, v.start, v.lo, v.hi
        );
    }
    let _ = writeln!(s, "  wheel   | RMS start (A) | RMS fitted (A)");
    for ((w, a), b) in outcome
        .wheels
        .iter()
        .zip(&outcome.rms_start_a)
        .zip(&outcome.rms_fitted_a)
    {
        let _ = writeln!(s, "  {w:<7} | {a:>13.4} | {b:>14.4}");
    }
    s
}

/// The fit as text: values with uncertainty, then the residual of every target.
fn describe(outcome: &FitOutcome) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} model runs ({})",
        outcome.configuration, outcome.runs, outcome.termination
    );
    for v in &outcome.values {
        let sigma = v.sigma.map_or("σ unknown".into(), |s| format!("± {s:.3e}"));
        let _ = writeln!(
            s,
            "  {:<42} {:>12.6} {sigma:<14} (from {}, bounds {}..{})",
            v.name, v.value, v.start, v.lo, v.hi
        );
    }
    s.push_str(&table(&outcome.figures, false));
    s
}

/// Markdown rows of figures (with a configuration column when `many`).
fn table(figures: &[FigureResult], many: bool) -> String {
    let mut s = String::new();
    let lead = if many { "| configuration " } else { "" };
    let _ = writeln!(
        s,
        "{lead}| target | segment | wheels | figure | source (A) | rig (A) | diff | within |"
    );
    let _ = writeln!(
        s,
        "{}|---|---|---|---|---:|---:|---:|---|",
        if many { "|---" } else { "" }
    );
    for f in figures {
        let lead = if many {
            format!("| {} ", f.configuration)
        } else {
            String::new()
        };
        let (model, diff) = match f.model_a {
            Some(m) if f.target_a.abs() > 1e-9 => (
                format!("{m:.3}"),
                format!("{:+.0} %", 100.0 * (m - f.target_a) / f.target_a),
            ),
            Some(m) => (format!("{m:.3}"), format!("{:+.3} A", m - f.target_a)),
            None => ("—".into(), "—".into()),
        };
        let within = match (f.within(), f.fitted) {
            (true, true) => "yes",
            (false, true) => "**no**",
            (true, false) => "yes (not fitted)",
            (false, false) => "no (not fitted)",
        };
        let _ = writeln!(
            s,
            "{lead}| {} | {} | {} | {} | {:.3} | {model} | {diff} | {within} |",
            f.label,
            f.segment,
            f.wheels.join(", "),
            f.quantity,
            f.target_a,
        );
    }
    s
}

fn report(args: &Args, targets: &TargetFile) -> anyhow::Result<ExitCode> {
    let configs: Vec<String> = match &args.config {
        Some(c) => vec![c.clone()],
        None => {
            let mut names: Vec<String> = Vec::new();
            for t in &targets.targets {
                if !names.contains(&t.configuration) {
                    names.push(t.configuration.clone());
                }
            }
            names
        }
    };
    let mut all = Vec::new();
    for c in &configs {
        let params = Params::load(c)?;
        all.extend(fit::evaluate(&params, targets).with_context(|| format!("running {c}"))?);
    }
    let mut stdout = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut stdout, &all)?;
        writeln!(stdout)?;
    } else {
        write!(stdout, "{}", table(&all, true))?;
        let fitted: Vec<&FigureResult> = all.iter().filter(|f| f.fitted).collect();
        let within = fitted.iter().filter(|f| f.within()).count();
        writeln!(
            stdout,
            "\n{within} of {} fitted figures within tolerance (steady: 15 % or 0.03 A; peak: 35 %), path `{}`",
            fitted.len(),
            targets.path
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    #[test]
    fn free_parameters_split_on_commas_with_bounds() {
        let cli = Cli::try_parse_from([
            "fit",
            "--config",
            "diff2",
            "--targets",
            "t.toml",
            "--free",
            "motor.idle_current_a,ground.rolling_resistance_coefficient=0:0.1",
        ])
        .unwrap();
        assert_eq!(
            cli.args.free,
            [
                "motor.idle_current_a",
                "ground.rolling_resistance_coefficient=0:0.1"
            ]
        );
        let p = FreeParameter::parse(&cli.args.free[1]).unwrap();
        assert_eq!((p.lo, p.hi), (0.0, 0.1));
    }
}
