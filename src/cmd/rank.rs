//! `rig rank`: the analytic hierarchy process over the configurations, as the source research
//! chose its configuration; energy scores from measured energies when given.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use rig_hil::ahp::{Better, Problem};

/// Arguments of `rig rank`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct Args {
    /// The criteria, judgements and scores (see `configs/ahp-example.toml`).
    pub criteria: PathBuf,
    /// `rig analyze --json` outputs: each run's measured absolute energy scores the `energy`
    /// criterion (lower is better), by the run's label.
    #[arg(long = "energy")]
    pub energy: Vec<PathBuf>,
    /// Print the ranking as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `rig rank`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut problem = Problem::from_file(&args.criteria)?;
    if !args.energy.is_empty() {
        let mut values = Vec::new();
        for f in &args.energy {
            let text =
                std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
            let v: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("{} is not JSON from rig analyze --json", f.display()))?;
            // One run or several.
            let runs = match v.as_array() {
                Some(a) => a.clone(),
                None => vec![v],
            };
            for r in runs {
                let (Some(label), Some(e)) = (
                    r["label"].as_str(),
                    r["energy_j"]["measured"]["absolute"].as_f64(),
                ) else {
                    anyhow::bail!(
                        "{}: a run without label and energy_j.measured.absolute",
                        f.display()
                    );
                };
                values.push((label.to_string(), e));
            }
        }
        problem
            .set_values("energy", &values, Better::Lower)
            .context("scoring the energy criterion by the measured energies")?;
    }
    let ranking = problem.rank();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&ranking)?);
    } else {
        let mut s = String::new();
        let _ = writeln!(s, "rank  alternative   score");
        for a in &ranking.alternatives {
            let _ = writeln!(s, "{:>4}  {:<12} {:.4}", a.rank, a.name, a.score);
        }
        let _ = writeln!(s, "criteria weights");
        for c in &ranking.criteria {
            let _ = writeln!(
                s,
                "  {:<18} {:.4}{}",
                c.name,
                c.weight,
                c.consistency.as_ref().map_or(String::new(), |k| format!(
                    "  (alternatives CR {:.3})",
                    k.cr
                ))
            );
        }
        let _ = writeln!(
            s,
            "criteria λmax {:.4}, CI {:.4}, CR {:.4}: {}",
            ranking.lambda_max,
            ranking.ci,
            ranking.cr,
            if ranking.consistent {
                "consistent (CR ≤ 0.1 everywhere)"
            } else {
                "WARNING: a matrix has CR > 0.1; revise its judgements"
            }
        );
        print!("{s}");
    }
    Ok(ExitCode::SUCCESS)
}
