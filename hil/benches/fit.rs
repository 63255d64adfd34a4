//! Speed of a whole `rig fit` of one configuration (goal: at most 10 s), and the model runs per
//! second it makes.
//!
//! diff4 (four wheels, the slowest configuration to step) is fitted to the source's simulated
//! currents (`hil/targets/source-simulated.toml`) with the free set its shipped file was fitted
//! with: idle current, lateral friction, acceleration. The baseline, measured in the same
//! rounds, is one model run with everything a fit does per run (path, run, segment figures,
//! i.e. `rig_hil::fit::evaluate`): the ratio of a fit's wall time to it is the number of runs
//! a fit costs, and close to the runs it counts when the solver itself costs nothing.
//!
//! Run: `cargo bench -p rig-hil --bench fit`.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use rig_hil::fit::{self, FreeParameter, TargetFile};
use rig_hil::Params;

const CONFIGURATION: &str = "diff4";
const FREE: [&str; 3] = [
    "motor.idle_current_a",
    "ground.lateral_friction_coefficient",
    "trajectory.acceleration_m_s2",
];
/// Rounds of (evaluations, one fit), interleaved so both see the same machine load.
const ROUNDS: usize = 3;
/// Evaluations per round for the baseline.
const EVALUATIONS: usize = 20;
/// The goal for a whole fit, s.
const GOAL_S: f64 = 10.0;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let targets = TargetFile::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("targets/source-simulated.toml"),
    )
    .expect("the shipped targets load");
    let params = Params::builtin(CONFIGURATION).expect("built-in parameters load");
    let free: Vec<FreeParameter> = FREE
        .iter()
        .map(|n| FreeParameter::parse(n).expect("fittable name"))
        .collect();
    // Warm-up: one evaluation and one fit.
    black_box(fit::evaluate(&params, &targets).expect("evaluates"));
    let outcome = fit::fit(&params, &targets, &free).expect("diff4 fits");
    let (mut run_s, mut fit_s, mut runs) = (Vec::new(), Vec::new(), 0);
    for _ in 0..ROUNDS {
        let start = Instant::now();
        for _ in 0..EVALUATIONS {
            black_box(fit::evaluate(&params, &targets).expect("evaluates"));
        }
        run_s.push(start.elapsed().as_secs_f64() / EVALUATIONS as f64);
        let start = Instant::now();
        let o = black_box(fit::fit(&params, &targets, &free).expect("diff4 fits"));
        fit_s.push(start.elapsed().as_secs_f64());
        runs = o.runs;
    }
    let (run_s, fit_s) = (median(run_s), median(fit_s));
    let verdict = if fit_s <= GOAL_S { "meets" } else { "MISSES" };
    println!("rig fit of {CONFIGURATION} (free: {}):", FREE.join(", "));
    println!(
        "  whole fit {fit_s:7.3} s ({verdict} the {GOAL_S} s goal), {runs} model runs, \
         {:7.1} runs/s",
        runs as f64 / fit_s
    );
    println!(
        "  one model run (baseline) {:7.3} ms; the fit costs {:6.1} baselines for its {runs} runs",
        run_s * 1e3,
        fit_s / run_s
    );
    for v in &outcome.values {
        println!("  fitted {} = {:.4}", v.name, v.value);
    }
}
