//! `rig hil run`: replay the model's (or a CSV's) wheel commands on the rig in lockstep with the
//! tick, record measured and simulated currents side by side, then analyse the recording.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use rig_daq::config::RigConfig;
use rig_daq::daemon::{self, RecordOptions, SignalGuard, StopFlag};
use rig_hil::mock_robot::{MockRobotOptions, OwnParams};
use rig_hil::session::{run_hil_with, HilOutcome, HilProgress, HilRun, ReplaySource};

/// `rig hil ...`.
#[derive(Debug, Clone, PartialEq, clap::Subcommand)]
pub enum HilCommand {
    /// Replay the model's commands on the rig, tick for tick, and compare the currents.
    Run(RunArgs),
}

/// Arguments of `rig hil run`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct RunArgs {
    /// The rig's config file.
    #[arg(long)]
    pub config: PathBuf,
    /// The model: a parameter file or a built-in configuration name (default: the config's
    /// `configuration`).
    #[arg(long)]
    pub model: Option<String>,
    /// Replay this CSV (a Simulink export: `time_s`, `wheelN_rad_s` or `wheelN_duty`,
    /// optionally `wheelN_a`) instead of the model's run.
    #[arg(long, conflicts_with = "path")]
    pub sim: Option<PathBuf>,
    /// The model's path: `square` (the source's for the configuration), `square-turns`,
    /// `square-strafe` or a path CSV file.
    #[arg(long)]
    pub path: Option<String>,
    /// Output folder (default: the config's `output_dir`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run on the virtual clock (instant, deterministic) instead of the host's.
    #[arg(long)]
    pub virtual_time: bool,
    /// Do not analyse the recording at the end.
    #[arg(long)]
    pub no_analyze: bool,
    /// Keep each mock module's own DC motor instead of one mock robot behind them all.
    #[arg(long)]
    pub no_mock_robot: bool,
    /// The mock robot's motor + sensor lag, ms.
    #[arg(long, default_value_t = 7.5)]
    pub robot_lag_ms: f64,
    /// The mock robot's friction against the model's (1.2 = 20 % more).
    #[arg(long, default_value_t = 1.2)]
    pub robot_friction: f64,
    /// The mock robot's mass and inertia against the model's.
    #[arg(long, default_value_t = 1.15)]
    pub robot_inertia: f64,
    /// The mock robot's own parameter file (or a built-in name) instead of the model's changed
    /// by --robot-friction and --robot-inertia: a robot whose parameters are known exactly.
    #[arg(long, conflicts_with_all = ["robot_friction", "robot_inertia"])]
    pub robot_params: Option<String>,
    /// The mock robot's current spike at each reversal, A.
    #[arg(long, default_value_t = 0.6)]
    pub robot_spike_a: f64,
    /// Do not ask for SCHED_FIFO and locked memory (real clock only).
    #[arg(long)]
    pub no_realtime: bool,
    /// How the tick thread waits for each deadline, as `rig record --spin`.
    #[arg(long, value_name = "HOW", default_value = "adaptive", value_parser = crate::cmd::record::parse_spin)]
    pub spin: crate::cmd::record::Spin,
}

/// Run `rig hil ...`.
pub fn run(command: HilCommand) -> anyhow::Result<ExitCode> {
    match command {
        HilCommand::Run(args) => run_run(args),
    }
}

fn run_run(args: RunArgs) -> anyhow::Result<ExitCode> {
    daemon::ignore_file_size_signal().context("cannot ignore SIGXFSZ")?;
    let config = RigConfig::load(&args.config)?;
    let model = match (&args.model, config.configuration) {
        (Some(m), _) => m.clone(),
        (None, Some(c)) => c.name().to_string(),
        (None, None) => anyhow::bail!(
            "{}: no [rig] configuration to take the model from: give --model (a parameter file \
             or diff2, diff4, omni3, omni4, mecanum4)",
            args.config.display()
        ),
    };
    let path = args.path.as_deref().unwrap_or("square");
    if !rig_hil::trajectory::BUILTIN_PATHS.contains(&path) && !Path::new(path).is_file() {
        anyhow::bail!(
            "--path {path}: no such file; a path is `square`, `square-turns`, `square-strafe` or \
             a path CSV file (docs/model.md)"
        );
    }
    let mut hil = HilRun::of_model(&model, path).with_context(|| format!("model {model}"))?;
    if let Some(csv) = &args.sim {
        hil.replay = ReplaySource::Csv(csv.clone());
    }
    let own_params = args
        .robot_params
        .as_deref()
        .map(OwnParams::load)
        .transpose()
        .context("--robot-params")?;
    if let Some(own) = &own_params {
        if own.params.name != hil.model.name {
            anyhow::bail!(
                "--robot-params {}: a {} robot cannot stand in for the {} model",
                own.origin,
                own.params.name,
                hil.model.name
            );
        }
    }
    hil.robot = (!args.no_mock_robot).then(|| MockRobotOptions {
        own_params,
        lag_s: args.robot_lag_ms / 1000.0,
        friction_scale: args.robot_friction,
        inertia_scale: args.robot_inertia,
        reversal_spike_a: args.robot_spike_a,
        ..MockRobotOptions::default()
    });
    let stop = StopFlag::new();
    let _signals = SignalGuard::install(stop.clone()).context("cannot install signal handlers")?;
    let virtual_time = args.virtual_time.then_some(true);
    hil.record = RecordOptions {
        out_dir: args.out.clone(),
        virtual_time,
        stop,
        realtime: !args.no_realtime,
        stream: true,
        wait: args.spin.wait(),
        ..RecordOptions::default()
    };
    let clock = daemon::clock_for(&config, virtual_time);
    let started = Instant::now();
    let mut progress = Progress::new();
    let outcome = run_hil_with(&config, clock, hil, &mut |p| progress.update(p))?;
    progress.done();
    let took = started.elapsed();
    print_outcome(&outcome, took);
    let Some(file) = outcome.summary.files.first().cloned() else {
        anyhow::bail!("the recorder wrote no file");
    };
    let mut code = if outcome.summary.stop.is_fault() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    };
    if !args.no_analyze {
        let dir = report_dir(&file);
        match super::analyze::analyze_files(std::slice::from_ref(&file), &dir, &[]) {
            Ok((text, pass)) => {
                print!("{text}");
                if !pass && code == ExitCode::SUCCESS {
                    code = ExitCode::from(3);
                }
            }
            Err(e) => eprintln!("rig: analysis of {} failed: {e:#}", file.display()),
        }
    }
    Ok(code)
}

/// The run's progress: a bar (the path's time, the current move) on a terminal, else one line
/// per move on stderr.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    /// The move the last line was about.
    shown: Option<usize>,
}

/// Ticks between two updates of the bar (10 a second at 5 ms): drawing is the tick thread's.
const BAR_EVERY_TICKS: u64 = 20;

impl Progress {
    fn new() -> Progress {
        let bar = std::io::IsTerminal::is_terminal(&std::io::stderr()).then(|| {
            let bar = indicatif::ProgressBar::new(0);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "rig hil run {bar:30.cyan/blue} {msg} (elapsed {elapsed})",
            ) {
                bar.set_style(style);
            }
            bar
        });
        Progress { bar, shown: None }
    }

    fn update(&mut self, p: &HilProgress<'_>) {
        let period_s = p.period.as_secs_f64();
        let t = (p.tick + 1) as f64 * period_s;
        let total = p.ticks as f64 * period_s;
        let what = match p.current_move {
            Some((i, m)) => format!("move {i} of {}: {}", p.moves, m.kind.name()),
            None => "between moves".to_string(),
        };
        match &self.bar {
            Some(bar) => {
                if p.tick.is_multiple_of(BAR_EVERY_TICKS) || p.tick + 1 >= p.ticks {
                    bar.set_length(p.ticks);
                    bar.set_position(p.tick + 1);
                    bar.set_message(format!("{t:.1} s of {total:.1} s, {what}"));
                }
            }
            None => {
                let now = p.current_move.map(|(i, _)| i);
                if now.is_some() && now != self.shown {
                    self.shown = now;
                    let t = p.tick as f64 * period_s;
                    eprintln!(
                        "rig hil run: {t:.2} s of {total:.2} s, tick {}, {what}",
                        p.tick
                    );
                }
            }
        }
    }

    fn done(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// The report folder beside a recording: `NAME.report/`.
pub fn report_dir(file: &Path) -> PathBuf {
    let stem = file
        .file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
    file.with_file_name(format!("{stem}.report"))
}

fn print_outcome(outcome: &HilOutcome, took: Duration) {
    let s = &outcome.summary;
    println!(
        "rig hil run: replayed {} ({} ticks) in {:.2} s of real time; stopped: {}",
        outcome.replay.origin,
        outcome.replay.len(),
        took.as_secs_f64(),
        s.stop
    );
    println!("{s}");
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(subcommand)]
        hil: HilCommand,
    }

    #[test]
    fn a_csv_and_a_path_do_not_go_together() {
        let e = Cli::try_parse_from([
            "hil", "run", "--config", "r.toml", "--sim", "a.csv", "--path", "square",
        ])
        .unwrap_err();
        assert!(e.to_string().contains("cannot be used with"), "{e}");
        let ok =
            Cli::try_parse_from(["hil", "run", "--config", "r.toml", "--virtual-time"]).unwrap();
        let HilCommand::Run(a) = ok.hil;
        assert!(a.virtual_time && a.robot_lag_ms == 7.5 && a.path.is_none());
    }
}
