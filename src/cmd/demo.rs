//! `rig demo`: the HIL run of the 1 m square for all five configurations on the built-in mock
//! rig (each mock rig's modules drive one mock robot), in virtual time; then the analysis of
//! the five recordings in one report, and the headline figures.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use rig_daq::config::RigConfig;
use rig_daq::daemon::{self, RecordOptions};
use rig_hil::analysis::{self, AnalysisOptions};
use rig_hil::session::{run_hil, HilRun};

/// The five mock rigs, as in `configs/`.
const CONFIGS: [(&str, &str); 5] = [
    ("diff2", include_str!("../../configs/mock-diff2.toml")),
    ("diff4", include_str!("../../configs/mock-diff4.toml")),
    ("omni3", include_str!("../../configs/mock-omni3.toml")),
    ("omni4", include_str!("../../configs/mock-omni4.toml")),
    ("mecanum4", include_str!("../../configs/mock-mecanum4.toml")),
];

/// Arguments of `rig demo`.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct Args {
    /// Where to put the recordings and the report (default: `rig/demo` in your cache folder,
    /// `$XDG_CACHE_HOME` or `~/.cache`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Only these configurations (comma-separated), e.g. `diff4,omni3`.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
}

/// The per-user folder the demo writes to when `--out` is not given.
pub fn default_out() -> PathBuf {
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")));
    match cache {
        Some(c) => c.join("rig").join("demo"),
        // No home at all (a bare service account): the current folder.
        None => PathBuf::from("rig-demo"),
    }
}

/// Run `rig demo`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // A file-size limit must end the recording with an error, not kill it (SIGXFSZ).
    daemon::ignore_file_size_signal().context("cannot ignore SIGXFSZ")?;
    let out = args.out.clone().unwrap_or_else(default_out);
    for o in &args.only {
        if !CONFIGS.iter().any(|(n, _)| n == o) {
            anyhow::bail!(
                "unknown configuration `{o}` in --only: one of diff2, diff4, omni3, omni4, mecanum4"
            );
        }
    }
    let started = Instant::now();
    let mut files = Vec::new();
    let mut lines = Vec::new();
    for (name, text) in CONFIGS {
        if !args.only.is_empty() && !args.only.iter().any(|o| o == name) {
            continue;
        }
        let config = RigConfig::parse(text, &PathBuf::from(format!("configs/mock-{name}.toml")))?;
        let mut hil = HilRun::of_model(name, "square")?;
        hil.record = RecordOptions {
            out_dir: Some(out.clone()),
            file_name: Some(format!("hil-{name}-square.mcap")),
            virtual_time: Some(true),
            stream: false,
            // Fixed epoch: the same demo writes the same bytes.
            clock_epoch_unix_ns: Some(1_800_000_000_000_000_000),
            ..RecordOptions::default()
        };
        // The same file name each run: the previous demo's file goes.
        let path = out.join(format!("hil-{name}-square.mcap"));
        if path.exists() {
            std::fs::remove_file(&path)
                .with_context(|| format!("removing the last demo's {}", path.display()))?;
        }
        let clock = daemon::clock_for(&config, Some(true));
        let outcome = run_hil(&config, clock, hil).with_context(|| format!("HIL run of {name}"))?;
        let file = outcome
            .summary
            .files
            .first()
            .context("the recorder wrote no file")?
            .clone();
        lines.push(format!(
            "  {name:<9} {} ticks, {} samples, {} dropped, stopped: {}; {}",
            outcome.summary.ticks,
            outcome.summary.samples,
            outcome.summary.drops.total(),
            outcome.summary.stop,
            file.display()
        ));
        files.push(file);
    }
    let recorded = started.elapsed();
    let inputs = super::analyze::inputs_of(&files)?;
    let runs = super::analyze::analyze_inputs(&inputs, &AnalysisOptions::default())?;
    let report_dir = out.join("report");
    let report = analysis::report::write_report(&report_dir, &runs)?;
    let took = started.elapsed();
    println!(
        "rig demo: HIL runs of the 1 m square on the mock rig of {} configurations (virtual time), \
         recorded in {:.2} s, analysed in {:.2} s of real time.",
        files.len(),
        recorded.as_secs_f64(),
        (took - recorded).as_secs_f64()
    );
    println!("Each mock rig's modules drive one mock robot: the model's own equations with 20 % more friction, 15 % more mass, an off-centre centre of mass, a 7.5 ms motor + sensor lag, ACS712 noise, drifting module clocks and a spike at each reversal. rig replays the model's wheel commands on it tick for tick and compares.\n");
    println!("recordings");
    for l in &lines {
        println!("{l}");
    }
    println!("\nmeasured against simulated, after alignment");
    print!("{}", super::analyze::headline(&runs, &report));
    println!("\nenergy per configuration (absolute, J), lowest measured first");
    for i in analysis::report::ranked_by_energy(&runs) {
        let r = &runs[i];
        println!(
            "  {:<9} simulated {:7.1}  measured {:7.1}  ({:+.1} %)",
            r.label,
            r.energy_j.simulated.absolute,
            r.energy_j.measured.absolute,
            r.energy_rel_error_pct
        );
    }
    println!("\nOpen them:");
    println!("  report    {} (Markdown with SVG plots)", report.display());
    if let Some(f) = files.first() {
        println!(
            "  Foxglove  https://app.foxglove.dev -> Open local file -> {}, plot /wheel/1/current.value and /wheel/1/simulated.value",
            f.display()
        );
        println!(
            "  Python    .venv/bin/python3 -c \"from mcap.reader import make_reader; from mcap_ros2.decoder import DecoderFactory; r = make_reader(open('{}', 'rb'), decoder_factories=[DecoderFactory()]); [print(d.tick, d.value) for _, _, _, d in r.iter_decoded_messages(topics=['/wheel/1/simulated'])]\"",
            f.display()
        );
    }
    println!("  Your rig  rig check-config configs/hardware.toml, then rig hil run --config <file> (docs/hil.md)");
    Ok(ExitCode::SUCCESS)
}
