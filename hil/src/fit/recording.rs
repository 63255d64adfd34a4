//! Fitting to a HIL recording: the free parameters that make the model's currents match the
//! measured ones over the whole run (`rig fit --recording run.mcap`).
//!
//! - The model is driven by the recording's own per-tick wheel commands (`/wheel/<n>/command`,
//!   each held for its tick as the modules held it), not by re-running the path: the robot was
//!   given those commands, whatever model made them, so a fit never changes what the robot was
//!   asked to do. Path parameters (`trajectory.*`) are therefore refused.
//! - The measured currents are put on the recorder's time line with each module's clock
//!   estimate (offset and drift, as [`crate::recording`] does for the analysis), then aligned to
//!   the model's currents by the analysis's lag ([`crate::analysis::align`]: FFT
//!   cross-correlation of all wheels, one lag for the robot), found with the starting
//!   parameters. A correlation peak found with a wrong model is biased (a heavier robot's
//!   slower response reads as more lag), and a lag held there is paid for by the inertia, so
//!   the lag is refined with the parameters: a golden-section search over ±[`LAG_SPAN_S`] of
//!   the analysis's lag, the parameters fitted by Levenberg–Marquardt at each lag (for a fixed
//!   lag the residuals are smooth in them), then one joint fit with the lag among the unknowns
//!   for the σ. A joint fit from the start stalls: in the lag the residuals have kinks (the
//!   model is linear between its 1 ms steps and a current jumps within one at a reversal).
//! - The cost is every measured sample of every wheel, as taken, against the model read at the
//!   sample's time − lag: `(model − measured) / RESIDUAL_UNIT_A`. Why samples, not per-segment
//!   figures: the transients carry the inertias and the accelerations' torque, the plateaus
//!   the frictions, the rests the idle current; segment means throw the first away and depend
//!   on where a segment is cut. Why the model is interpolated and not the samples: resampling
//!   the 5 ms samples smears every jump of the current, and a fit pays for the smear with
//!   smaller transients. Noise, lost frames (simply absent) and unmodelled spikes average out
//!   over thousands of samples. The σ of each value assumes independent residuals; the
//!   residuals of a real run are correlated over a few ticks, so σ is a lower bound.
//!
//! The recording's wheels in number order are the model's wheels in order (M1, M2, …), as
//! `rig hil run` pairs them.

use std::path::Path;

use nalgebra::DVector;
use rig_daq::reader::{self, Recording};
use rig_daq::sample::{Quantity, Topic, Unit};
use serde::Serialize;

use super::{solve, FittedValue, FreeParameter, Nuisance};
use crate::analysis::{Trace, WheelPair};
use crate::params::Params;
use crate::robot::{Robot, WheelDrive};
use crate::{HilError, Result, Scalar};

/// The unit of a recording fit's residuals, A (the floor of a steady target's tolerance): a
/// parameter that moves no sample by 1 % of it across its range is refused as unconstrained.
pub const RESIDUAL_UNIT_A: Scalar = 0.03;

/// Samples compared keep their time − lag this far inside the model's run, s, so that the lag
/// can move while the fit runs and every residual stays a comparison.
pub const LAG_MARGIN_S: Scalar = 0.05;

/// The finite-difference step of the lag in the final joint fit (for the σ), s.
pub const LAG_STEP_S: Scalar = 2.5e-4;

/// The fitted lag is searched within ±this of the analysis's, s.
pub const LAG_SPAN_S: Scalar = 2e-3;

/// The golden-section search of the lag stops when its bracket is this narrow, s.
pub const LAG_TOLERANCE_S: Scalar = 5e-5;

/// The lag is searched within ±this, s (as `rig analyze` does by default).
pub const MAX_LAG_S: Scalar = 0.5;

/// A recorded command, as the module applied it.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Command {
    /// Speed set-point, rad/s.
    Speed(Scalar),
    /// PWM duty, −1…1.
    Duty(Scalar),
    /// Output off.
    Off,
}

/// What a recording gives a fit: per tick the commands, per wheel the measured current.
#[derive(Debug, Clone)]
pub struct RecordingFit {
    /// The recording, as named to the reader.
    pub source: String,
    /// The model the run replayed (`hil.model_name`, else `rig.configuration`).
    pub configuration: String,
    /// The replayed path (`hil.path`), for reports.
    pub path: String,
    /// Where the replayed model came from (`hil.model`).
    pub model_origin: String,
    /// The replayed model's parameter file (the `model.toml` attachment), if attached.
    pub model_text: Option<String>,
    /// The tick, s.
    pub period_s: Scalar,
    /// Wheel numbers, ascending: column i is the model's wheel i.
    pub wheels: Vec<u8>,
    /// Row k: each wheel's command of tick k.
    commands: Vec<Vec<Command>>,
    /// Per wheel, the measured current on the recording's tick time line (tick 0 at 0 s).
    measured: Vec<Trace>,
}

impl RecordingFit {
    /// Read a HIL recording.
    pub fn read(path: &Path) -> Result<Self> {
        let rec = reader::read(path)?;
        Self::of_recording(&rec, &path.display().to_string())
    }

    /// The fit's data of a recording already read; `name` names it in errors.
    pub fn of_recording(rec: &Recording, name: &str) -> Result<Self> {
        let input = crate::recording::run_input_of(rec, name)?;
        let meta = rec.metadata.get("rig").cloned().unwrap_or_default();
        let get = |k: &str| meta.get(k).cloned();
        let period_s = crate::recording::period_s(rec);
        let wheels: Vec<u8> = input
            .wheels
            .iter()
            .filter_map(|w| w.name.strip_prefix("wheel")?.parse().ok())
            .collect();
        let mut commands: Vec<Vec<Command>> = Vec::new();
        for (i, &n) in wheels.iter().enumerate() {
            let mut seen = false;
            for s in rec.samples_of(Topic::new(n, Quantity::Command)) {
                let Ok(k) = usize::try_from(s.tick) else {
                    continue;
                };
                // A recording of a day at 1 ms is 86 M ticks: past that a tick number is
                // corrupt, not a command.
                if k > 100_000_000 {
                    continue;
                }
                if commands.len() <= k {
                    commands.resize(k + 1, vec![Command::Off; wheels.len()]);
                }
                commands[k][i] = match s.unit {
                    Unit::RadianPerSecond => Command::Speed(s.value),
                    _ if s.value == 0.0 => Command::Off,
                    _ => Command::Duty(s.value),
                };
                seen = true;
            }
            if !seen {
                return Err(HilError::Invalid(format!(
                    "{name} has no /wheel/{n}/command samples: a fit drives the model with the \
                     recorded commands"
                )));
            }
        }
        let model_text = rec
            .attachment("model.toml")
            .and_then(|b| std::str::from_utf8(b).ok())
            .map(str::to_owned);
        Ok(RecordingFit {
            source: name.to_owned(),
            configuration: get("hil.model_name")
                .or_else(|| get("rig.configuration"))
                .unwrap_or_else(|| input.label.clone()),
            path: get("hil.path").unwrap_or_default(),
            model_origin: get("hil.model").unwrap_or_default(),
            model_text,
            period_s,
            wheels,
            commands,
            measured: input.wheels.into_iter().map(|w| w.measured).collect(),
        })
    }

    /// Ticks commanded.
    pub fn ticks(&self) -> usize {
        self.commands.len()
    }

    /// The model's module current per wheel after every internal step (`(s + 1) × step_s` for
    /// step s, as the mock robot stamps its own), driven by the recorded commands, each held
    /// for its tick; and the step, s.
    pub fn model_currents(&self, params: &Params) -> Result<(Vec<Vec<Scalar>>, Scalar)> {
        let mut robot = Robot::new(params)?;
        let n = robot.wheel_count();
        if n != self.wheels.len() {
            return Err(HilError::Invalid(format!(
                "{}: the recording has {} wheels and the model {} has {}",
                self.source,
                self.wheels.len(),
                params.name,
                n
            )));
        }
        let step_s = robot.step_s();
        let per_tick = (self.period_s / step_s).round();
        if per_tick < 1.0 || (per_tick * step_s - self.period_s).abs() > 1e-6 * self.period_s {
            return Err(HilError::Invalid(format!(
                "{}: its tick of {} s is not a whole number of the model's {} s steps",
                self.source, self.period_s, step_s
            )));
        }
        let per_tick = per_tick as usize;
        let supply_v = params.motor.supply_voltage_v;
        let steps = self.ticks() * per_tick;
        let mut out: Vec<Vec<Scalar>> = (0..n).map(|_| Vec::with_capacity(steps)).collect();
        let mut drives = vec![WheelDrive::Off; n];
        for row in &self.commands {
            for (d, c) in drives.iter_mut().zip(row) {
                *d = match *c {
                    Command::Speed(w) => WheelDrive::Speed(w),
                    Command::Duty(duty) => WheelDrive::Voltage(duty * supply_v),
                    Command::Off => WheelDrive::Off,
                };
            }
            for _ in 0..per_tick {
                robot.step(&drives)?;
                for (w, o) in out.iter_mut().zip(robot.outputs()) {
                    w.push(o.current_a);
                }
            }
        }
        Ok((out, step_s))
    }

    /// The analysis's alignment of the measured currents to the model of `params`: the lag
    /// (FFT cross-correlation of the measurement resampled onto the model's steps, one lag for
    /// the robot) and, per wheel, the measured samples whose time − lag lies inside the model's
    /// run by at least [`LAG_MARGIN_S`].
    pub fn align(&self, params: &Params) -> Result<AlignedRecording> {
        let (model, step_s) = self.model_currents(params)?;
        let end_s = model.first().map_or(0.0, |m| m.len() as Scalar * step_s);
        let pairs: Vec<WheelPair> = self
            .wheels
            .iter()
            .zip(&self.measured)
            .zip(model)
            .map(|((n, m), i)| WheelPair {
                name: format!("wheel{n}"),
                measured: m.clone(),
                simulated: Trace::new((1..=i.len()).map(|s| s as Scalar * step_s).collect(), i),
            })
            .collect();
        let a = crate::analysis::align(&pairs, MAX_LAG_S)?;
        let samples = self
            .measured
            .iter()
            .map(|m| {
                (0..m.len())
                    .filter(|&j| {
                        let t = m.time_s[j] - a.lag_s;
                        t >= LAG_MARGIN_S && t <= end_s - LAG_MARGIN_S
                    })
                    .collect()
            })
            .collect();
        Ok(AlignedRecording {
            lag_s: a.lag_s,
            peak: a.peak,
            samples,
        })
    }

    /// Residuals `(model − measured) / RESIDUAL_UNIT_A` of every aligned sample, wheel after
    /// wheel: each measured sample as it was taken, the model read at its time − `lag_s`
    /// (linear between the model's steps, which are finer than the samples: interpolating the
    /// 5 ms samples instead would smear each jump of the current, and a fit would pay for that
    /// with smaller transients).
    fn residuals(
        &self,
        aligned: &AlignedRecording,
        model: &(Vec<Vec<Scalar>>, Scalar),
        lag_s: Scalar,
    ) -> DVector<Scalar> {
        let (model, step_s) = model;
        let mut r = Vec::with_capacity(aligned.samples());
        for ((samples, m), trace) in aligned.samples.iter().zip(model).zip(&self.measured) {
            for &j in samples {
                let i = model_at(m, *step_s, trace.time_s[j] - lag_s);
                r.push((i - trace.current_a[j]) / RESIDUAL_UNIT_A);
            }
        }
        DVector::from_vec(r)
    }

    /// Root-mean-square of model − measured per wheel, A, for `params` with the
    /// measurement `lag_s` behind it, over `aligned`'s samples.
    pub fn rms_of(
        &self,
        aligned: &AlignedRecording,
        params: &Params,
        lag_s: Scalar,
    ) -> Result<Vec<Scalar>> {
        Ok(self.rms_a(aligned, &self.model_currents(params)?, lag_s))
    }

    /// Root-mean-square of model − measured per wheel, A.
    fn rms_a(
        &self,
        aligned: &AlignedRecording,
        model: &(Vec<Vec<Scalar>>, Scalar),
        lag_s: Scalar,
    ) -> Vec<Scalar> {
        let r = self.residuals(aligned, model, lag_s);
        let mut at = 0;
        aligned
            .samples
            .iter()
            .map(|t| {
                let part = r.rows(at, t.len());
                at += t.len();
                RESIDUAL_UNIT_A * (part.norm_squared() / t.len().max(1) as Scalar).sqrt()
            })
            .collect()
    }
}

/// A model series with value s at `(s + 1) × step_s`, at `t_s`: linear between steps, held
/// past its ends.
fn model_at(m: &[Scalar], step_s: Scalar, t_s: Scalar) -> Scalar {
    let x = t_s / step_s - 1.0;
    if m.is_empty() {
        return 0.0;
    }
    if x <= 0.0 {
        return m[0];
    }
    let k = x.floor() as usize;
    if k + 1 >= m.len() {
        return m[m.len() - 1];
    }
    let f = x - k as Scalar;
    m[k] + f * (m[k + 1] - m[k])
}

/// The measurement aligned to a model: see [`RecordingFit::align`].
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedRecording {
    /// The lag, s (positive: the measurement lags the model).
    pub lag_s: Scalar,
    /// The mean normalised correlation at that lag.
    pub peak: Scalar,
    /// Per wheel, the indices of the measured samples compared.
    pub samples: Vec<Vec<usize>>,
}

impl AlignedRecording {
    /// Samples compared, all wheels.
    pub fn samples(&self) -> usize {
        self.samples.iter().map(Vec::len).sum()
    }
}

/// What a fit to a recording found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordingFitOutcome {
    /// Configuration.
    pub configuration: String,
    /// The recording.
    pub recording: String,
    /// Each free parameter.
    pub values: Vec<FittedValue>,
    /// Model runs made.
    pub runs: usize,
    /// Why the solver stopped (the last fit's).
    pub termination: String,
    /// Lag of the measurement behind the fitted model, s, fitted with the parameters.
    pub lag_s: Scalar,
    /// Lag the analysis found with the starting parameters (where the fit started it), s.
    pub start_lag_s: Scalar,
    /// Samples fitted to (all wheels).
    pub samples: usize,
    /// Wheel names (`wheel<n>`), in the order of the RMS figures.
    pub wheels: Vec<String>,
    /// RMS model − measured per wheel with the starting parameters, A.
    pub rms_start_a: Vec<Scalar>,
    /// RMS model − measured per wheel with the fitted parameters, A.
    pub rms_fitted_a: Vec<Scalar>,
    /// The parameters with the fitted values.
    #[serde(skip)]
    pub params: Params,
}

/// Fit `free` parameters of `params` (the starting model) to `data`'s measured currents: see
/// the module docs. The recording must be of `params`' configuration.
pub fn fit_recording(
    params: &Params,
    data: &RecordingFit,
    free: &[FreeParameter],
) -> Result<RecordingFitOutcome> {
    if free.is_empty() {
        return Err(HilError::Invalid("no free parameter to fit".into()));
    }
    if data.configuration != params.name {
        return Err(HilError::Invalid(format!(
            "{} is a recording of {} and the model to fit is {}",
            data.source, data.configuration, params.name
        )));
    }
    if let Some(f) = free.iter().find(|f| f.name.starts_with("trajectory.")) {
        return Err(HilError::Invalid(format!(
            "{}: {} shapes the path's commands, which the recording fixes; a fit to a recording \
             takes the robot's own parameters",
            data.source, f.name
        )));
    }
    let aligned = data.align(params)?;
    let rms_start_a = data.rms_a(&aligned, &data.model_currents(params)?, aligned.lag_s);
    let objective = |p: &Params, extra: &[Scalar]| -> Result<DVector<Scalar>> {
        let lag_s = extra.first().copied().unwrap_or(aligned.lag_s);
        Ok(data.residuals(&aligned, &data.model_currents(p)?, lag_s))
    };
    let mut runs = 2;
    // The lag by golden section, the parameters fitted at each lag (warm-started from the best
    // so far): for a fixed lag the residuals are smooth in the parameters; see the module docs.
    let mut best: Option<(Scalar, Scalar, Params)> = None;
    let mut at_lag = |lag_s: Scalar, what: Option<&str>| -> Result<Scalar> {
        let from = best.as_ref().map_or(params, |b| &b.2).clone();
        let fixed = |p: &Params, _: &[Scalar]| objective(p, &[lag_s]);
        let solved = solve(&from, free, &[], &fixed, what)?;
        runs += solved.runs;
        let cost = objective(&solved.params, &[lag_s])?.norm_squared();
        runs += 1;
        if best.as_ref().is_none_or(|b| cost < b.1) {
            best = Some((lag_s, cost, solved.params));
        }
        Ok(cost)
    };
    // The first fit, at the analysis's lag, also refuses what the samples do not determine.
    at_lag(aligned.lag_s, Some("sample"))?;
    let phi = 0.5 * (5.0_f64.sqrt() - 1.0);
    let (mut a, mut b) = (aligned.lag_s - LAG_SPAN_S, aligned.lag_s + LAG_SPAN_S);
    let (mut c, mut d) = (b - phi * (b - a), a + phi * (b - a));
    let (mut fc, mut fd) = (at_lag(c, None)?, at_lag(d, None)?);
    while b - a > LAG_TOLERANCE_S {
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - phi * (b - a);
            fc = at_lag(c, None)?;
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + phi * (b - a);
            fd = at_lag(d, None)?;
        }
    }
    let Some((lag_s, _, from)) = best else {
        return Err(HilError::Invalid("the fit made no model run".into()));
    };
    // The values' σ with the lag among the unknowns (its steps wide: the residuals have kinks
    // in the lag finer than the model's step); the solver may still improve on the profile.
    let lag = Nuisance {
        start: lag_s,
        scale: LAG_STEP_S * 1e3,
    };
    let solved = solve(&from, free, std::slice::from_ref(&lag), &objective, None)?;
    runs += solved.runs;
    let lag_s = solved.nuisance.first().copied().unwrap_or(lag_s);
    let rms_fitted_a = data.rms_a(&aligned, &data.model_currents(&solved.params)?, lag_s);
    let values = solved
        .values
        .into_iter()
        .map(|mut v| {
            v.start = super::field_mut(&mut params.clone(), &v.name).map_or(v.start, |s| *s);
            v
        })
        .collect();
    Ok(RecordingFitOutcome {
        configuration: params.name.clone(),
        recording: data.source.clone(),
        values,
        runs,
        termination: solved.termination,
        lag_s,
        start_lag_s: aligned.lag_s,
        samples: aligned.samples(),
        wheels: data.wheels.iter().map(|n| format!("wheel{n}")).collect(),
        rms_start_a,
        rms_fitted_a,
        params: solved.params,
    })
}
