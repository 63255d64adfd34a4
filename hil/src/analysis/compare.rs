//! Comparison of aligned measured and simulated currents: error statistics, per-segment
//! currents, energy, limits; and [`analyze`], the whole analysis of one run.
//!
//! Percentages are relative to the simulated (reference) current. The standard deviation
//! divides by `n − 1`, as MATLAB's `std` does, so that figures match the source research's.

use serde::{Serialize, Serializer};

use super::align::{align_with, Aligned};
use super::{AnalysisError, AnalysisOptions, Result, RunInput, Segment, SegmentKind};
use crate::energy::{energy_at_voltage, Energy};
use crate::summary::EnergyJ;

/// The figures a [`super::Limit`] can bound.
pub const LIMIT_NAMES: [&str; 4] = ["mean_error_pct", "energy_rel_error_pct", "rmse_a", "lag_s"];

/// A figure for the simulated and the measured current.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Pair<T> {
    /// From the model.
    pub simulated: T,
    /// From the rig.
    pub measured: T,
}

/// Error of measured against simulated current over the aligned samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// `100·(mean|m| − mean|s|)/mean|s|`, %.
    pub mean_error_pct: f64,
    /// `100·std(m − s)/mean|s|` (std over `n − 1`), %.
    pub std_error_pct: f64,
    /// `sqrt(mean((m − s)²))`, A.
    pub rmse_a: f64,
    /// `max|m − s|`, A.
    pub max_abs_error_a: f64,
}

/// One segment of the path, clipped to the aligned overlap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SegmentStats {
    /// What the robot does.
    pub kind: SegmentKind,
    /// Start after clipping, s.
    pub start_s: f64,
    /// End after clipping, s.
    pub end_s: f64,
    /// Median |current| over the segment's second half (the plateau after a peak), A.
    pub steady_current_a: Pair<f64>,
    /// Largest |current| over the segment, A.
    pub peak_current_a: Pair<f64>,
}

/// One wheel's figures. Field names are part of the JSON output.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WheelAnalysis {
    /// Wheel name.
    pub name: String,
    /// This wheel's own lag, s (the comparison uses the overall one unless asked otherwise).
    pub lag_s: f64,
    /// See [`ErrorStats::mean_error_pct`].
    pub mean_error_pct: f64,
    /// See [`ErrorStats::std_error_pct`].
    pub std_error_pct: f64,
    /// See [`ErrorStats::rmse_a`].
    pub rmse_a: f64,
    /// See [`ErrorStats::max_abs_error_a`].
    pub max_abs_error_a: f64,
    /// Energy over the aligned overlap by the three methods, J.
    pub energy_j: Pair<EnergyJ>,
    /// Per segment of the path that falls in the overlap.
    pub segments: Vec<SegmentStats>,
    /// The aligned series, for plots (not in the JSON).
    #[serde(skip)]
    pub aligned: Aligned,
}

/// One limit checked.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LimitResult {
    /// The figure's name.
    pub name: String,
    /// Its value (the worst wheel, or the absolute value, see [`evaluate_limits`]).
    pub value: f64,
    /// The limit.
    pub limit: f64,
    /// `value ≤ limit`.
    pub pass: bool,
}

/// The analysis of one run. Field names are part of the JSON output.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunAnalysis {
    /// The run's label (configuration).
    pub label: String,
    /// The overall lag, s (positive: the measurement lags the simulation).
    pub lag_s: f64,
    /// Clock drift per module, ppm, as given (a JSON object module → ppm).
    #[serde(serialize_with = "as_map")]
    pub drift_ppm: Vec<(String, f64)>,
    /// Per wheel.
    pub wheels: Vec<WheelAnalysis>,
    /// Summed over the wheels, J.
    pub energy_j: Pair<EnergyJ>,
    /// Mean power of the wheels together (absolute method), W.
    pub mean_power_w: Pair<f64>,
    /// `100·(E_meas − E_sim)/E_sim` of the summed absolute energy, %.
    pub energy_rel_error_pct: f64,
    /// The limits asked for, in order.
    pub limits: Vec<LimitResult>,
    /// Whether every limit passed (true with no limits).
    pub pass: bool,
}

fn as_map<S: Serializer>(
    pairs: &[(String, f64)],
    serializer: S,
) -> std::result::Result<S::Ok, S::Error> {
    serializer.collect_map(pairs.iter().map(|(k, v)| (k, v)))
}

/// Error statistics of `measured` against `simulated` (equal lengths, at least two samples).
pub fn error_stats(wheel: &str, measured_a: &[f64], simulated_a: &[f64]) -> Result<ErrorStats> {
    let n = measured_a.len().min(simulated_a.len());
    if n < 2 {
        return Err(AnalysisError::TooShort {
            wheel: wheel.to_owned(),
            samples: n,
            needed: 2,
            max_lag_s: 0.0,
        });
    }
    let (m, s) = (&measured_a[..n], &simulated_a[..n]);
    let mean_abs = |x: &[f64]| x.iter().map(|v| v.abs()).sum::<f64>() / n as f64;
    let reference_a = mean_abs(s);
    if reference_a == 0.0 {
        return Err(AnalysisError::ZeroReference {
            wheel: wheel.to_owned(),
        });
    }
    let error: Vec<f64> = m.iter().zip(s).map(|(a, b)| a - b).collect();
    let mean_error = error.iter().sum::<f64>() / n as f64;
    let variance = error.iter().map(|e| (e - mean_error).powi(2)).sum::<f64>() / (n - 1) as f64;
    let mean_square = error.iter().map(|e| e * e).sum::<f64>() / n as f64;
    Ok(ErrorStats {
        mean_error_pct: 100.0 * (mean_abs(m) - reference_a) / reference_a,
        std_error_pct: 100.0 * variance.sqrt() / reference_a,
        rmse_a: mean_square.sqrt(),
        max_abs_error_a: error.iter().fold(0.0, |acc, e| acc.max(e.abs())),
    })
}

/// Steady and peak currents of each segment over the aligned series; segments are clipped to
/// its span, and those with no sample inside it are left out.
pub fn segment_stats(aligned: &Aligned, segments: &[Segment]) -> Vec<SegmentStats> {
    let t = &aligned.time_s;
    let (Some(&first), Some(&last)) = (t.first(), t.last()) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for segment in segments {
        let (start_s, end_s) = (segment.start_s.max(first), segment.end_s.min(last));
        let lo = t.partition_point(|&x| x < start_s);
        let hi = t.partition_point(|&x| x <= end_s);
        if start_s > end_s || lo >= hi {
            continue;
        }
        // The second half starts at the midpoint; a segment shorter than two ticks may have no
        // sample there, then its last sample stands for it.
        let mid = t[lo..hi].partition_point(|&x| x < 0.5 * (start_s + end_s)) + lo;
        let mid = mid.min(hi - 1);
        let steady = |x: &[f64]| median_abs(&x[mid..hi]);
        let peak = |x: &[f64]| x[lo..hi].iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
        out.push(SegmentStats {
            kind: segment.kind,
            start_s,
            end_s,
            steady_current_a: Pair {
                simulated: steady(&aligned.simulated_a),
                measured: steady(&aligned.measured_a),
            },
            peak_current_a: Pair {
                simulated: peak(&aligned.simulated_a),
                measured: peak(&aligned.measured_a),
            },
        });
    }
    out
}

fn median_abs(x: &[f64]) -> f64 {
    let mut v: Vec<f64> = x.iter().map(|v| v.abs()).collect();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => 0.0,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Check the limits' names and values before any work is done.
fn check_limits(options: &AnalysisOptions) -> Result<()> {
    for limit in &options.limits {
        if !LIMIT_NAMES.contains(&limit.name.as_str()) {
            return Err(AnalysisError::UnknownLimit {
                name: limit.name.clone(),
            });
        }
        if !(limit.max.is_finite() && limit.max >= 0.0) {
            return Err(AnalysisError::OutOfRange {
                name: format!("limit {}", limit.name),
                value: limit.max,
                reason: "must be a finite number ≥ 0",
            });
        }
    }
    Ok(())
}

/// Each limit against its figure: `mean_error_pct` the worst |value| over the wheels,
/// `rmse_a` the worst wheel, `energy_rel_error_pct` and `lag_s` their absolute values.
pub fn evaluate_limits(run: &RunAnalysis, limits: &[super::Limit]) -> Result<Vec<LimitResult>> {
    let worst = |f: fn(&WheelAnalysis) -> f64| run.wheels.iter().map(f).fold(0.0, f64::max);
    limits
        .iter()
        .map(|limit| {
            let value = match limit.name.as_str() {
                "mean_error_pct" => worst(|w| w.mean_error_pct.abs()),
                "energy_rel_error_pct" => run.energy_rel_error_pct.abs(),
                "rmse_a" => worst(|w| w.rmse_a),
                "lag_s" => run.lag_s.abs(),
                _ => {
                    return Err(AnalysisError::UnknownLimit {
                        name: limit.name.clone(),
                    })
                }
            };
            Ok(LimitResult {
                name: limit.name.clone(),
                value,
                limit: limit.max,
                pass: value <= limit.max,
            })
        })
        .collect()
}

/// Align, compare and check the limits of one run.
pub fn analyze(input: &RunInput, options: &AnalysisOptions) -> Result<RunAnalysis> {
    if !(input.supply_v.is_finite() && input.supply_v > 0.0) {
        return Err(AnalysisError::OutOfRange {
            name: "supply_v".into(),
            value: input.supply_v,
            reason: "must be a positive voltage",
        });
    }
    if input.wheels.is_empty() {
        return Err(AnalysisError::NoWheels {
            label: input.label.clone(),
        });
    }
    for (k, segment) in input.segments.iter().enumerate() {
        if !(segment.start_s.is_finite() && segment.end_s.is_finite())
            || segment.end_s <= segment.start_s
        {
            return Err(AnalysisError::OutOfRange {
                name: format!("segments[{k}].end_s"),
                value: segment.end_s,
                reason: "must be finite and after the segment's start_s",
            });
        }
    }
    check_limits(options)?;
    let alignment = align_with(&input.wheels, options.max_lag_s, options.per_wheel_lag)?;
    let mut wheels = Vec::with_capacity(input.wheels.len());
    let mut energies = Vec::with_capacity(input.wheels.len());
    for ((pair, lag), aligned) in input
        .wheels
        .iter()
        .zip(&alignment.wheels)
        .zip(alignment.aligned)
    {
        let stats = error_stats(&pair.name, &aligned.measured_a, &aligned.simulated_a)?;
        let energy = Pair {
            simulated: energy_at_voltage(&aligned.time_s, input.supply_v, &aligned.simulated_a)?,
            measured: energy_at_voltage(&aligned.time_s, input.supply_v, &aligned.measured_a)?,
        };
        energies.push(energy);
        wheels.push(WheelAnalysis {
            name: pair.name.clone(),
            lag_s: lag.lag_s,
            mean_error_pct: stats.mean_error_pct,
            std_error_pct: stats.std_error_pct,
            rmse_a: stats.rmse_a,
            max_abs_error_a: stats.max_abs_error_a,
            energy_j: Pair {
                simulated: energy.simulated.into(),
                measured: energy.measured.into(),
            },
            segments: segment_stats(&aligned, &input.segments),
            aligned,
        });
    }
    let total = Pair {
        simulated: Energy::sum(energies.iter().map(|e| &e.simulated)),
        measured: Energy::sum(energies.iter().map(|e| &e.measured)),
    };
    // Alignment refuses a constant simulated current, so its absolute energy is positive.
    let energy_rel_error_pct = 100.0 * (total.measured.absolute_j - total.simulated.absolute_j)
        / total.simulated.absolute_j;
    let mut run = RunAnalysis {
        label: input.label.clone(),
        lag_s: alignment.lag_s,
        drift_ppm: input.drift_ppm.clone(),
        wheels,
        energy_j: Pair {
            simulated: total.simulated.into(),
            measured: total.measured.into(),
        },
        mean_power_w: Pair {
            simulated: total.simulated.mean_power_w(),
            measured: total.measured.mean_power_w(),
        },
        energy_rel_error_pct,
        limits: Vec::new(),
        pass: true,
    };
    run.limits = evaluate_limits(&run, &options.limits)?;
    run.pass = run.limits.iter().all(|l| l.pass);
    Ok(run)
}
