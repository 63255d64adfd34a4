//! Alignment of measured to simulated current: resampling onto the simulated grid, the lag by
//! FFT cross-correlation with sub-tick parabolic refinement, and the shifted series.
//!
//! The simulated trace is the reference. When its steps are regular (within 0.1 % of their
//! median) its own times are the grid; otherwise the grid is regular at its median step and
//! the simulated current is interpolated onto it. The measured current is interpolated
//! linearly onto the grid where it has data on both sides (no extrapolation; gaps are bridged
//! linearly).
//!
//! The correlation at lag `L` ticks is `Σ m̃[k]·s̃[k−L]` of the mean-removed signals over the
//! samples where both exist, divided by the norms of exactly those samples, so a value of 1 is
//! a perfect match at every lag and the trust thresholds ([`MIN_PEAK`], [`AMBIGUITY`]) mean
//! the same for any length and amplitude. A positive lag means the measurement lags:
//! `measured(t) ≈ simulated(t − lag_s)`.

use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use super::{AnalysisError, Result, Trace, WheelPair};

/// A normalised correlation peak below this is not trusted.
pub const MIN_PEAK: f64 = 0.3;
/// A second local maximum further than [`AMBIGUITY_TICKS`] from the best and within this
/// fraction of it makes the lag ambiguous.
pub const AMBIGUITY: f64 = 0.02;
/// Local maxima this close to the best (ticks) belong to the same peak.
pub const AMBIGUITY_TICKS: usize = 2;
/// The fewest overlapping samples searched at all.
pub const MIN_SAMPLES: usize = 20;
/// The overlap must hold this many lag windows (`2·max_lag + 1` ticks each).
pub const WINDOWS_NEEDED: usize = 3;

/// Steps within this fraction of the median make a grid regular.
const REGULAR_TOLERANCE: f64 = 1e-3;

/// One wheel after alignment: the measured current shifted by −lag and resampled onto the
/// simulated grid, over the overlap only.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Aligned {
    /// Grid times, s (the simulated trace's time base).
    pub time_s: Vec<f64>,
    /// Measured current at `time_s + lag_s`, A.
    pub measured_a: Vec<f64>,
    /// Simulated current at `time_s`, A.
    pub simulated_a: Vec<f64>,
}

/// A lag found from one correlation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagEstimate {
    /// The lag, s (positive: the measurement lags).
    pub lag_s: f64,
    /// The normalised correlation at the refined peak.
    pub peak: f64,
}

/// One wheel's own lag.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelLag {
    /// Wheel name.
    pub name: String,
    /// Its lag from its own correlation, s.
    pub lag_s: f64,
    /// Its correlation peak.
    pub peak: f64,
}

/// The lags of a run and the aligned series.
#[derive(Debug, Clone, PartialEq)]
pub struct Alignment {
    /// One lag for the whole robot, from the mean of the wheels' correlations, s.
    pub lag_s: f64,
    /// The mean correlation at that lag.
    pub peak: f64,
    /// Grid step, s.
    pub step_s: f64,
    /// Per wheel, in input order.
    pub wheels: Vec<WheelLag>,
    /// Per wheel, shifted by the overall lag (or by its own, see [`align_with`]).
    pub aligned: Vec<Aligned>,
}

/// The reference grid of a simulated trace: `(times, currents on them, step)`.
pub fn reference_grid(simulated: &Trace) -> (Vec<f64>, Vec<f64>, f64) {
    let t = &simulated.time_s;
    if t.len() < 2 {
        return (t.clone(), simulated.current_a.clone(), 0.0);
    }
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    let median_s = steps[steps.len() / 2];
    let regular = steps
        .iter()
        .all(|s| (s - median_s).abs() <= REGULAR_TOLERANCE * median_s);
    let (first, last) = (t[0], t[t.len() - 1]);
    if regular {
        // The mean step is the exact tick of a regular grid (k·tick rounds per sample).
        let step_s = (last - first) / (t.len() - 1) as f64;
        return (t.clone(), simulated.current_a.clone(), step_s);
    }
    // Small tolerance so that a last sample on the grid is not lost to rounding.
    let count = ((last - first) / median_s + 1e-9).floor() as usize + 1;
    let grid: Vec<f64> = (0..count).map(|k| first + k as f64 * median_s).collect();
    let (offset, current) = resample(simulated, &grid);
    // The grid lies inside the trace's span, so every point got a value.
    debug_assert_eq!((offset, current.len()), (0, grid.len()));
    (grid, current, median_s)
}

/// Linear interpolation of `trace` at the increasing times `grid_s`, where it has data on both
/// sides: returns the index of the first grid point covered and the values from there on, one
/// per covered point. The trace must be checked (increasing, finite, equal lengths).
pub fn resample(trace: &Trace, grid_s: &[f64]) -> (usize, Vec<f64>) {
    let (t, i) = (&trace.time_s, &trace.current_a);
    let (Some(&first), Some(&last)) = (t.first(), t.last()) else {
        return (0, Vec::new());
    };
    // A grid point a rounding error outside the span still counts as inside (its value is the
    // end sample's): a sub-tick lag of 1e-16 s must not cost the last sample.
    let tolerance_s = 1e-9 * (last - first);
    let start = grid_s.partition_point(|&g| g < first - tolerance_s);
    let end = grid_s.partition_point(|&g| g <= last + tolerance_s);
    let mut out = Vec::with_capacity(end.saturating_sub(start));
    let mut j = 0;
    for &g in &grid_s[start..end.max(start)] {
        // Advance to the interval [t[j], t[j+1]] that holds g; both walk forward only.
        while j + 2 < t.len() && t[j + 1] < g {
            j += 1;
        }
        if j + 1 >= t.len() {
            out.push(i[j]);
            continue;
        }
        let f = (g - t[j]) / (t[j + 1] - t[j]);
        out.push(i[j] + f.clamp(0.0, 1.0) * (i[j + 1] - i[j]));
    }
    (start, out)
}

/// Smallest FFT length ≥ `n` whose factors are 2, 3 and 5 (fast in rustfft).
fn fast_len(n: usize) -> usize {
    let mut best = n.next_power_of_two();
    let mut p5 = 1;
    while p5 < best {
        let mut p35 = p5;
        while p35 < best {
            let mut p = p35;
            while p < n {
                p *= 2;
            }
            best = best.min(p);
            p35 *= 3;
        }
        p5 *= 5;
    }
    best
}

/// Normalised cross-correlation of two equally long series at lags −`max_lag`..=`max_lag`
/// ticks (index 0 is −`max_lag`), `Σ m̃[k]·s̃[k−L]` over the overlapping samples divided by
/// the norms of those samples; 0 where a norm vanishes.
pub fn cross_correlation(measured: &[f64], simulated: &[f64], max_lag: usize) -> Vec<f64> {
    cross_correlations(&[(measured, simulated)], max_lag)
        .pop()
        .unwrap_or_default()
}

/// [`cross_correlation`] of several pairs at once (each pair equally long; pairs may differ).
///
/// Why it is fast: each pair is one complex FFT (measured in the real part, simulated in the
/// imaginary part, split by conjugate symmetry), two pairs share one inverse FFT (their
/// correlations are real), and the padding is only `n + max_lag`, since lags beyond the window
/// are never read.
pub fn cross_correlations(pairs: &[(&[f64], &[f64])], max_lag: usize) -> Vec<Vec<f64>> {
    let mut planner = FftPlanner::<f64>::new();
    let mut out: Vec<Vec<f64>> = Vec::with_capacity(pairs.len());
    let mut k = 0;
    while k < pairs.len() {
        let take = if k + 1 < pairs.len() && pairs[k].0.len() == pairs[k + 1].0.len() {
            2
        } else {
            1
        };
        let n = pairs[k].0.len().min(pairs[k].1.len());
        let size = fast_len(n + max_lag + 1);
        let forward = planner.plan_fft_forward(size);
        let inverse = planner.plan_fft_inverse(size);
        let mut spectrum = vec![Complex::new(0.0, 0.0); size];
        let mut buffer = vec![Complex::new(0.0, 0.0); size];
        for (slot, &(m, s)) in pairs[k..k + take].iter().enumerate() {
            let product = pair_spectrum(m, s, &forward, &mut buffer);
            // The second pair's (Hermitian) spectrum goes in as i·P, so its real correlation
            // comes back in the imaginary part.
            let weight = if slot == 0 {
                Complex::new(1.0, 0.0)
            } else {
                Complex::new(0.0, 1.0)
            };
            for (acc, p) in spectrum.iter_mut().zip(&product) {
                *acc += weight * p;
            }
        }
        inverse.process(&mut spectrum);
        for (slot, &(m, s)) in pairs[k..k + take].iter().enumerate() {
            let raw = |index: usize| {
                let c = spectrum[index] / size as f64;
                if slot == 0 {
                    c.re
                } else {
                    c.im
                }
            };
            out.push(normalise(m, s, max_lag, size, raw));
        }
        k += take;
    }
    out
}

/// Mean-removed `m`, `s` packed as `m + i·s`, transformed, and split into `M·conj(S)`.
fn pair_spectrum(
    m: &[f64],
    s: &[f64],
    forward: &Arc<dyn Fft<f64>>,
    buffer: &mut [Complex<f64>],
) -> Vec<Complex<f64>> {
    let n = m.len().min(s.len());
    let (mean_m, mean_s) = (mean(&m[..n]), mean(&s[..n]));
    let size = buffer.len();
    for (k, z) in buffer.iter_mut().enumerate() {
        *z = if k < n {
            Complex::new(m[k] - mean_m, s[k] - mean_s)
        } else {
            Complex::new(0.0, 0.0)
        };
    }
    forward.process(buffer);
    (0..size)
        .map(|k| {
            let z = buffer[k];
            let zc = buffer[(size - k) % size].conj();
            let big_m = (z + zc) * 0.5;
            let big_s = (z - zc) * Complex::new(0.0, -0.5);
            big_m * big_s.conj()
        })
        .collect()
}

/// Picks lags −max..=max out of the circular correlation `raw(index)` and divides each by the
/// norms of the samples that overlap at that lag.
fn normalise(
    m: &[f64],
    s: &[f64],
    max_lag: usize,
    size: usize,
    raw: impl Fn(usize) -> f64,
) -> Vec<f64> {
    let n = m.len().min(s.len());
    let (mean_m, mean_s) = (mean(&m[..n]), mean(&s[..n]));
    // Prefix sums of squares: energy of any run of samples in O(1).
    let prefix = |x: &[f64], mean: f64| {
        let mut acc = Vec::with_capacity(n + 1);
        acc.push(0.0);
        let mut sum = 0.0;
        for v in &x[..n] {
            sum += (v - mean) * (v - mean);
            acc.push(sum);
        }
        acc
    };
    let (pm, ps) = (prefix(m, mean_m), prefix(s, mean_s));
    let max_lag = max_lag.min(n.saturating_sub(1));
    (0..=2 * max_lag)
        .map(|index| {
            let lag = index as isize - max_lag as isize;
            let l = lag.unsigned_abs();
            // m[k] pairs with s[k − lag]: for lag ≥ 0, k ∈ [l, n), s ∈ [0, n − l).
            let (energy_m, energy_s, at) = if lag >= 0 {
                (pm[n] - pm[l], ps[n - l], l)
            } else {
                (pm[n - l], ps[n] - ps[l], size - l)
            };
            let norm = (energy_m * energy_s).sqrt();
            if norm > 0.0 {
                raw(at) / norm
            } else {
                0.0
            }
        })
        .collect()
}

fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        0.0
    } else {
        x.iter().sum::<f64>() / x.len() as f64
    }
}

/// The lag at the maximum of `correlation` (lags −max..=max ticks of `step_s`), refined by a
/// parabola through the three points around it; refused when the peak is at the window's
/// edge, below [`MIN_PEAK`], or not a clear maximum (see [`AMBIGUITY`]). `wheel` names the
/// wheel (or `overall`) in errors.
pub fn peak_lag(correlation: &[f64], step_s: f64, wheel: &str) -> Result<LagEstimate> {
    let max_lag = correlation.len() / 2;
    let lag_at = |index: usize| (index as f64 - max_lag as f64) * step_s;
    let Some((best, &value)) = correlation
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
    else {
        return Err(AnalysisError::TooShort {
            wheel: wheel.to_owned(),
            samples: 0,
            needed: MIN_SAMPLES,
            max_lag_s: 0.0,
        });
    };
    // A weak peak first: at the edge or not, it is not to be trusted.
    if value < MIN_PEAK {
        return Err(AnalysisError::WeakPeak {
            wheel: wheel.to_owned(),
            peak: value,
            lag_s: lag_at(best),
            min_peak: MIN_PEAK,
        });
    }
    if best == 0 || best + 1 == correlation.len() {
        return Err(AnalysisError::LagAtLimit {
            wheel: wheel.to_owned(),
            lag_s: lag_at(best),
            max_lag_s: max_lag as f64 * step_s,
        });
    }
    let last = correlation.len() - 1;
    for k in 0..=last {
        let c = correlation[k];
        let rises = k == 0 || c >= correlation[k - 1];
        let falls = k == last || c >= correlation[k + 1];
        if k.abs_diff(best) > AMBIGUITY_TICKS && rises && falls && c >= (1.0 - AMBIGUITY) * value {
            return Err(AnalysisError::AmbiguousPeak {
                wheel: wheel.to_owned(),
                best: value,
                lag_s: lag_at(best),
                second: c,
                second_lag_s: lag_at(k),
            });
        }
    }
    let (before, after) = (correlation[best - 1], correlation[best + 1]);
    let curvature = before - 2.0 * value + after;
    // A flat top (curvature ≥ 0 cannot happen at a strict maximum, but ties can) stays at the
    // integer lag; otherwise the vertex lies within half a tick of it.
    let delta = if curvature < 0.0 {
        (0.5 * (before - after) / curvature).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Ok(LagEstimate {
        lag_s: lag_at(best) + delta * step_s,
        peak: value - 0.25 * (before - after) * delta,
    })
}

/// Check one trace: equal lengths, finite, strictly increasing time.
pub(crate) fn check_trace(wheel: &str, which: &'static str, trace: &Trace) -> Result<()> {
    if trace.time_s.len() != trace.current_a.len() {
        return Err(AnalysisError::LengthMismatch {
            wheel: wheel.to_owned(),
            which,
            times: trace.time_s.len(),
            currents: trace.current_a.len(),
        });
    }
    for (index, (&t, &i)) in trace.time_s.iter().zip(&trace.current_a).enumerate() {
        if !(t.is_finite() && i.is_finite()) {
            return Err(AnalysisError::NotFinite {
                wheel: wheel.to_owned(),
                which,
                index,
                time_s: t,
                current_a: i,
            });
        }
        if index > 0 && t <= trace.time_s[index - 1] {
            return Err(AnalysisError::TimeNotIncreasing {
                wheel: wheel.to_owned(),
                which,
                index,
                previous_s: trace.time_s[index - 1],
                time_s: t,
            });
        }
    }
    Ok(())
}

/// Refuse a series that does not vary.
fn check_varies(wheel: &str, which: &'static str, x: &[f64]) -> Result<()> {
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let m = mean(x);
    // Relative to the level, so that rounding noise on a constant is still "constant".
    if hi - lo <= 1e-9 * m.abs().max(1.0) {
        return Err(AnalysisError::Constant {
            wheel: wheel.to_owned(),
            which,
            current_a: m,
            spread_a: hi - lo,
        });
    }
    Ok(())
}

/// One wheel on its grid: the simulated current on the whole grid and the measured current
/// over the overlap.
struct OnGrid {
    grid_s: Vec<f64>,
    step_s: f64,
    simulated_a: Vec<f64>,
    /// First grid index where the measurement has data.
    offset: usize,
    measured_a: Vec<f64>,
}

impl OnGrid {
    /// The simulated current where the (unshifted) measurement has data.
    fn simulated_overlap(&self) -> &[f64] {
        &self.simulated_a[self.offset..self.offset + self.measured_a.len()]
    }
}

/// The lag search on series already on one grid of `step_s`: each pair's correlation within
/// ±`max_lag` ticks and its peak, and the peak of their mean (the overall lag). Errors name
/// the pair by `names[k]`, or `overall`. This is the part [`align_with`] spends its time in.
pub fn find_lags(
    names: &[&str],
    pairs: &[(&[f64], &[f64])],
    max_lag: usize,
    step_s: f64,
) -> Result<(Vec<LagEstimate>, LagEstimate)> {
    find_lags_with(names, pairs, max_lag, step_s, true)
}

/// [`find_lags`]; unless `strict`, a wheel whose own peak cannot be trusted (a wheel whose
/// current repeats itself along the path) gets a NaN lag instead of refusing the run: the
/// overall lag, from every wheel's correlation together, is what the comparison uses.
pub fn find_lags_with(
    names: &[&str],
    pairs: &[(&[f64], &[f64])],
    max_lag: usize,
    step_s: f64,
    strict: bool,
) -> Result<(Vec<LagEstimate>, LagEstimate)> {
    let correlations = cross_correlations(pairs, max_lag);
    let mut estimates = Vec::with_capacity(pairs.len());
    let mut total = vec![0.0; 2 * max_lag + 1];
    for (k, c) in correlations.iter().enumerate() {
        let name = names.get(k).copied().unwrap_or("?");
        estimates.push(match peak_lag(c, step_s, name) {
            Ok(e) => e,
            Err(e) if strict => return Err(e),
            Err(_) => LagEstimate {
                lag_s: f64::NAN,
                peak: f64::NAN,
            },
        });
        for (t, v) in total.iter_mut().zip(c) {
            *t += v / pairs.len() as f64;
        }
    }
    // With one wheel the overall correlation is that wheel's: name it in errors.
    let overall_name = match names {
        [one] => one,
        _ => "overall",
    };
    let overall = peak_lag(&total, step_s, overall_name)?;
    Ok((estimates, overall))
}

/// Align with one overall lag; see [`align_with`].
pub fn align(wheels: &[WheelPair], max_lag_s: f64) -> Result<Alignment> {
    align_with(wheels, max_lag_s, false)
}

/// Find each wheel's lag and the overall lag (the maximum of the mean of the wheels'
/// correlations), and shift each measurement by the overall lag, or by its own when
/// `per_wheel_lag`. With `per_wheel_lag` every wheel must give a trustworthy correlation peak
/// on its own; without, a wheel that does not gets a NaN lag (`null` in JSON) and the overall
/// peak must be trustworthy.
pub fn align_with(wheels: &[WheelPair], max_lag_s: f64, per_wheel_lag: bool) -> Result<Alignment> {
    if !(max_lag_s.is_finite() && max_lag_s > 0.0) {
        return Err(AnalysisError::OutOfRange {
            name: "max_lag_s".into(),
            value: max_lag_s,
            reason: "must be a positive number of seconds",
        });
    }
    let mut on_grid = Vec::with_capacity(wheels.len());
    let mut max_lag = 0;
    for (k, pair) in wheels.iter().enumerate() {
        check_trace(&pair.name, "measured", &pair.measured)?;
        check_trace(&pair.name, "simulated", &pair.simulated)?;
        if pair.simulated.len() < MIN_SAMPLES {
            return Err(AnalysisError::TooShort {
                wheel: pair.name.clone(),
                samples: pair.simulated.len(),
                needed: MIN_SAMPLES,
                max_lag_s,
            });
        }
        let (grid_s, simulated_a, step_s) = reference_grid(&pair.simulated);
        if k == 0 {
            if step_s > 0.0 {
                max_lag = (max_lag_s / step_s + 1e-9).floor() as usize;
            }
            if max_lag < 2 {
                return Err(AnalysisError::OutOfRange {
                    name: "max_lag_s".into(),
                    value: max_lag_s,
                    reason: "must span at least two ticks of the simulated grid",
                });
            }
        }
        let first_step_s: f64 = on_grid.first().map_or(step_s, |g: &OnGrid| g.step_s);
        if (step_s - first_step_s).abs() > REGULAR_TOLERANCE * first_step_s {
            return Err(AnalysisError::GridsDiffer {
                wheel: pair.name.clone(),
                step_s,
                first_step_s,
            });
        }
        let (offset, measured_a) = resample(&pair.measured, &grid_s);
        let needed = MIN_SAMPLES.max(WINDOWS_NEEDED * (2 * max_lag + 1));
        if measured_a.len() < needed {
            return Err(AnalysisError::TooShort {
                wheel: pair.name.clone(),
                samples: measured_a.len(),
                needed,
                max_lag_s,
            });
        }
        let g = OnGrid {
            grid_s,
            step_s,
            simulated_a,
            offset,
            measured_a,
        };
        check_varies(&pair.name, "simulated", g.simulated_overlap())?;
        check_varies(&pair.name, "measured", &g.measured_a)?;
        on_grid.push(g);
    }
    let Some(step_s) = on_grid.first().map(|g| g.step_s) else {
        return Err(AnalysisError::NoWheels {
            label: String::new(),
        });
    };
    let pairs: Vec<(&[f64], &[f64])> = on_grid
        .iter()
        .map(|g| (g.measured_a.as_slice(), g.simulated_overlap()))
        .collect();
    let names: Vec<&str> = wheels.iter().map(|w| w.name.as_str()).collect();
    let (estimates, overall) = find_lags_with(&names, &pairs, max_lag, step_s, per_wheel_lag)?;
    let lags: Vec<WheelLag> = names
        .iter()
        .zip(&estimates)
        .map(|(name, e)| WheelLag {
            name: (*name).to_owned(),
            lag_s: e.lag_s,
            peak: e.peak,
        })
        .collect();
    let aligned = wheels
        .iter()
        .zip(&on_grid)
        .zip(&lags)
        .map(|((pair, g), own)| {
            let lag_s = if per_wheel_lag {
                own.lag_s
            } else {
                overall.lag_s
            };
            shift(&pair.measured, g, lag_s)
        })
        .collect();
    Ok(Alignment {
        lag_s: overall.lag_s,
        peak: overall.peak,
        step_s,
        wheels: lags,
        aligned,
    })
}

/// The measurement read at `grid + lag_s` onto the grid, over the overlap.
fn shift(measured: &Trace, g: &OnGrid, lag_s: f64) -> Aligned {
    let shifted: Vec<f64> = g.grid_s.iter().map(|t| t + lag_s).collect();
    let (offset, measured_a) = resample(measured, &shifted);
    let range = offset..offset + measured_a.len();
    Aligned {
        time_s: g.grid_s[range.clone()].to_vec(),
        measured_a,
        simulated_a: g.simulated_a[range].to_vec(),
    }
}
