//! Parameter identification: fit a configuration's uncertain parameters to target segment
//! currents by bounded nonlinear least squares on the model run.
//!
//! - [`TargetFile`] (in [`targets`]): the figures to reach, e.g. `hil/targets/source-simulated.toml`.
//! - [`FreeParameter`]: a parameter to fit by its dotted name (`ground.rolling_resistance_coefficient`)
//!   within bounds; [`FITTABLE`] lists them with default bounds.
//! - [`fit`]: Levenberg–Marquardt (the `levenberg-marquardt` crate) on residuals in units of each
//!   target's tolerance, with a forward-difference Jacobian (one model run per free parameter).
//!   Bounds are kept by a transform, `p = lo + (hi − lo)·(1 + sin u)/2`, so the solver works on an
//!   unbounded `u`. Before fitting, a free parameter that moves no target (or that moves them only
//!   as another one does) is refused by name ([`HilError::IllPosed`]). At the solution the
//!   uncertainty of each value is `σ = √diag((JᵀJ)⁻¹·s²)` with `J` the central-difference Jacobian in
//!   the parameters' own units and `s²` the residual variance per degree of freedom (1 when there
//!   are as many figures as parameters).
//! - [`evaluate`]: the model's figures beside the targets' without fitting (`rig fit --report`).
//! - [`rewrite_params`]: a parameter file with the fitted values, each line saying
//!   `fitted: <what to, when>`.

pub mod recording;
pub mod targets;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DMatrix, DVector, Dyn};
use serde::Serialize;

pub use recording::{fit_recording, RecordingFit, RecordingFitOutcome};
pub use targets::{Figure, Quantity, Target, TargetFile};

use crate::params::{DriveParams, Params};
use crate::simulate::Simulator;
use crate::trajectory::Trajectory;
use crate::{HilError, Result, Scalar};

/// Parameters a fit may change, with default bounds `(name, lo, hi)`. The rest (masses, radii,
/// the motor's electrical constants, geometry) are measured or sourced and stay as they are.
pub const FITTABLE: [(&str, Scalar, Scalar); 15] = [
    ("ground.rolling_resistance_coefficient", 0.0, 0.2),
    ("ground.caster_rolling_resistance_coefficient", 0.0, 0.2),
    ("ground.lateral_friction_coefficient", 0.0, 1.5),
    ("ground.roller_friction_coefficient", 0.0, 0.5),
    ("motor.idle_current_a", 0.0, 0.5),
    ("motor.coulomb_friction_nm", 0.0, 0.5),
    ("motor.viscous_friction_nm_s_per_rad", 0.0, 0.2),
    ("motor.reflected_inertia_kg_m2", 0.0, 0.1),
    ("wheel.inertia_kg_m2", 0.0, 0.01),
    ("body.yaw_inertia_kg_m2", 0.005, 1.0),
    ("body.com_x_m", -0.1, 0.1),
    ("body.com_y_m", -0.1, 0.1),
    ("trajectory.acceleration_m_s2", 0.05, 20.0),
    ("trajectory.yaw_acceleration_rad_s2", 0.2, 100.0),
    ("drive.speed_kp_v_s_per_rad", 0.05, 30.0),
];

/// The motor parameters a wheel may have of its own (`wheels.<name>.<key>`, e.g.
/// `wheels.M2.idle_current_a`): the drive modules are separate boards and servos. Their
/// default bounds are the shared `motor.<key>`'s in [`FITTABLE`].
pub const FITTABLE_PER_WHEEL: [&str; 3] = crate::params::WheelMount::OWN_MOTOR_KEYS;

/// `(wheel, key)` of a per-wheel name `wheels.<wheel>.<key>` whose key is one of
/// [`FITTABLE_PER_WHEEL`].
fn per_wheel(name: &str) -> Option<(&str, &str)> {
    let (wheel, key) = name.strip_prefix("wheels.")?.rsplit_once('.')?;
    (!wheel.is_empty() && FITTABLE_PER_WHEEL.contains(&key)).then_some((wheel, key))
}

/// The parameter of `params` named `name` (see [`FITTABLE`] and [`FITTABLE_PER_WHEEL`]), to
/// read or change. A wheel's own motor parameter that the file does not set is set to the
/// shared `[motor]` value first, which is what that wheel had.
pub fn field_mut<'a>(params: &'a mut Params, name: &str) -> Option<&'a mut Scalar> {
    if let Some((wheel, key)) = per_wheel(name) {
        let shared = *field_mut(params, &format!("motor.{key}"))?;
        let mount = params.wheels.iter_mut().find(|w| w.name == wheel)?;
        return Some(mount.own_motor_mut(key)?.get_or_insert(shared));
    }
    Some(match name {
        "ground.rolling_resistance_coefficient" => {
            &mut params.ground.rolling_resistance_coefficient
        }
        "ground.caster_rolling_resistance_coefficient" => {
            &mut params.ground.caster_rolling_resistance_coefficient
        }
        "ground.lateral_friction_coefficient" => &mut params.ground.lateral_friction_coefficient,
        "ground.roller_friction_coefficient" => &mut params.ground.roller_friction_coefficient,
        "motor.idle_current_a" => &mut params.motor.idle_current_a,
        "motor.coulomb_friction_nm" => &mut params.motor.coulomb_friction_nm,
        "motor.viscous_friction_nm_s_per_rad" => &mut params.motor.viscous_friction_nm_s_per_rad,
        "motor.reflected_inertia_kg_m2" => &mut params.motor.reflected_inertia_kg_m2,
        "wheel.inertia_kg_m2" => &mut params.wheel.inertia_kg_m2,
        "body.yaw_inertia_kg_m2" => &mut params.body.yaw_inertia_kg_m2,
        "body.com_x_m" => &mut params.body.com_x_m,
        "body.com_y_m" => &mut params.body.com_y_m,
        "trajectory.acceleration_m_s2" => &mut params.trajectory.acceleration_m_s2,
        "trajectory.yaw_acceleration_rad_s2" => &mut params.trajectory.yaw_acceleration_rad_s2,
        "drive.speed_kp_v_s_per_rad" => match &mut params.drive {
            DriveParams::Servo {
                speed_kp_v_s_per_rad,
                ..
            } => speed_kp_v_s_per_rad,
            DriveParams::Pwm { .. } => return None,
        },
        _ => return None,
    })
}

/// One parameter to fit and its bounds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FreeParameter {
    /// Dotted name, as in [`FITTABLE`].
    pub name: String,
    /// Lower bound.
    pub lo: Scalar,
    /// Upper bound.
    pub hi: Scalar,
}

impl FreeParameter {
    /// Parse `name` or `name=lo:hi` (default bounds from [`FITTABLE`]).
    pub fn parse(spec: &str) -> Result<Self> {
        let (name, bounds) = match spec.split_once('=') {
            Some((n, b)) => (n.trim(), Some(b.trim())),
            None => (spec.trim(), None),
        };
        let known = || {
            let per_wheel = FITTABLE_PER_WHEEL.map(|k| format!("wheels.<wheel>.{k}"));
            FITTABLE
                .map(|f| f.0.to_owned())
                .into_iter()
                .chain(per_wheel)
                .collect::<Vec<_>>()
                .join(", ")
        };
        // A wheel's own motor parameter takes the shared one's bounds.
        let shared = per_wheel(name).map(|(_, key)| format!("motor.{key}"));
        let lookup = shared.as_deref().unwrap_or(name);
        let &(_, lo, hi) =
            FITTABLE
                .iter()
                .find(|f| f.0 == lookup)
                .ok_or_else(|| HilError::UnknownParameter {
                    name: name.to_owned(),
                    known: known(),
                })?;
        let (lo, hi) = match bounds {
            None => (lo, hi),
            Some(b) => {
                let parsed = b.split_once(':').and_then(|(l, h)| {
                    Some((
                        l.trim().parse::<Scalar>().ok()?,
                        h.trim().parse::<Scalar>().ok()?,
                    ))
                });
                match parsed {
                    Some((l, h)) if l.is_finite() && h.is_finite() && l < h => (l, h),
                    _ => {
                        return Err(HilError::Invalid(format!(
                            "--free {spec}: bounds are `lo:hi` with lo < hi"
                        )))
                    }
                }
            }
        };
        Ok(Self {
            name: name.to_owned(),
            lo,
            hi,
        })
    }

    fn to_value(&self, u: Scalar) -> Scalar {
        self.lo + (self.hi - self.lo) * 0.5 * (1.0 + u.sin())
    }

    fn to_internal(&self, value: Scalar) -> Scalar {
        // Start strictly inside: at a bound the transform's slope is zero and the solver stalls.
        let span = self.hi - self.lo;
        let v = value.clamp(self.lo + 0.01 * span, self.hi - 0.01 * span);
        (2.0 * (v - self.lo) / span - 1.0).asin()
    }
}

/// The string of a TOML line's value part (`rest` after `=`), without its comment or quotes:
/// `"M3"  # rear left` is `M3`. What the line-by-line readers here take a wheel's name from.
fn string_value(rest: &str) -> &str {
    rest.split('#')
        .next()
        .unwrap_or("")
        .trim()
        .trim_matches('"')
}

/// The parameters marked `assumed` in a parameter file's text that a fit may change: the
/// default `--free` set.
///
/// A module's own motor value marked `assumed` in its `[[wheels]]` entry counts as
/// `wheels.<name>.<key>`.
pub fn assumed_parameters(text: &str) -> Vec<String> {
    let mut section = String::new();
    let mut out = Vec::new();
    // The `[[wheels]]` entry being read: its name (TOML lets it come after the values) and its
    // assumed own motor keys.
    let mut wheel: Option<String> = None;
    let mut own: Vec<String> = Vec::new();
    fn end_entry(wheel: &mut Option<String>, own: &mut Vec<String>, out: &mut Vec<String>) {
        if let Some(w) = wheel.take() {
            out.extend(own.iter().map(|k| format!("wheels.{w}.{k}")));
        }
        own.clear();
    }
    for line in text.lines() {
        let t = line.trim();
        if let Some(s) = t.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
            end_entry(&mut wheel, &mut own, &mut out);
            section = s.trim_matches(['[', ']']).to_owned();
            continue;
        }
        let Some((key, rest)) = t.split_once('=').filter(|_| !t.starts_with('#')) else {
            continue;
        };
        let key = key.trim();
        if section == "wheels" {
            if key == "name" {
                wheel = Some(string_value(rest).to_owned());
            } else if rest.contains("# assumed") && FITTABLE_PER_WHEEL.contains(&key) {
                own.push(key.to_owned());
            }
            continue;
        }
        let name = format!("{section}.{key}");
        if rest.contains("# assumed") && FITTABLE.iter().any(|f| f.0 == name) {
            out.push(name);
        }
    }
    end_entry(&mut wheel, &mut own, &mut out);
    out
}

/// One figure of a target row on a model run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FigureResult {
    /// Configuration.
    pub configuration: String,
    /// The row's label.
    pub label: String,
    /// Segment kind and occurrence, e.g. `turn` or `strafe 1`.
    pub segment: String,
    /// Wheels averaged.
    pub wheels: Vec<String>,
    /// `steady` or `peak`.
    pub quantity: &'static str,
    /// The target, A.
    pub target_a: Scalar,
    /// The model's figure, A (`None`: the path has no such segment).
    pub model_a: Option<Scalar>,
    /// `(model − target) / tolerance`.
    pub residual: Option<Scalar>,
    /// Tolerance, A.
    pub tolerance_a: Scalar,
    /// Whether the fit used it.
    pub fitted: bool,
}

impl FigureResult {
    /// Whether the model is within the tolerance.
    pub fn within(&self) -> bool {
        self.residual.is_some_and(|r| r.abs() <= 1.0)
    }
}

/// The model's figures for every row of `params`' configuration in `targets`.
pub fn evaluate(params: &Params, targets: &TargetFile) -> Result<Vec<FigureResult>> {
    let rows: Vec<(usize, &Target)> = targets.of_configuration(&params.name).collect();
    let trajectory = Trajectory::load(&targets.path, params)?;
    let series = Simulator::new(params, &trajectory)?.run()?;
    let mut out = Vec::new();
    for (row, target) in rows {
        let wheels = target.wheel_indices(&series).map_err(|w| {
            HilError::Invalid(format!(
                "target {} ({}): no wheel {w} in the configuration",
                row + 1,
                params.name
            ))
        })?;
        let figures = targets::segment_figures(&series, &trajectory, target, &wheels);
        for f in target.figures(row) {
            let model_a = figures.map(|s| match f.quantity {
                Quantity::Steady => s.steady_a,
                Quantity::Peak => s.peak_a(f.target_a, target.steady_a.unwrap_or(s.steady_a)),
            });
            out.push(FigureResult {
                configuration: params.name.clone(),
                label: target.label.clone(),
                segment: match target.occurrence {
                    Some(o) => format!("{} {o}", target.segment.name()),
                    None => target.segment.name().to_owned(),
                },
                wheels: target.wheels.clone(),
                quantity: f.quantity.name(),
                target_a: f.target_a,
                model_a,
                residual: model_a.map(|m| (m - f.target_a) / f.tolerance_a),
                tolerance_a: f.tolerance_a,
                fitted: target.fit,
            });
        }
    }
    Ok(out)
}

/// A fitted value.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FittedValue {
    /// Dotted name.
    pub name: String,
    /// Value before the fit.
    pub start: Scalar,
    /// Fitted value.
    pub value: Scalar,
    /// One standard deviation (`None` when `JᵀJ` cannot be inverted at the solution).
    pub sigma: Option<Scalar>,
    /// Bounds.
    pub lo: Scalar,
    /// Upper bound.
    pub hi: Scalar,
}

/// What a fit found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitOutcome {
    /// Configuration.
    pub configuration: String,
    /// Each free parameter.
    pub values: Vec<FittedValue>,
    /// Every target row's figures at the solution (those not fitted to as well).
    pub figures: Vec<FigureResult>,
    /// Model runs made.
    pub runs: usize,
    /// Why the solver stopped.
    pub termination: String,
    /// The parameters with the fitted values.
    #[serde(skip)]
    pub params: Params,
}

/// Residuals for a parameter set and the nuisance values (see [`Nuisance`]): what a fit drives
/// towards zero.
type Objective<'a> = dyn Fn(&Params, &[Scalar]) -> Result<DVector<Scalar>> + 'a;

/// A value fitted alongside the parameters that is not one of them (a recording's lag):
/// unbounded, the solver works on `(value − start) / scale`. Its finite-difference steps are
/// 10⁻³ × `scale`: a scale far above the value's own size makes them wide, which is what a
/// value whose residuals have kinks finer than that needs.
#[derive(Debug, Clone, PartialEq)]
struct Nuisance {
    /// Starting value.
    start: Scalar,
    /// The value's typical size, for the solver's unit and the finite-difference step.
    scale: Scalar,
}

struct Problem<'a> {
    base: Params,
    free: &'a [FreeParameter],
    nuisance: &'a [Nuisance],
    objective: &'a Objective<'a>,
    u: DVector<Scalar>,
    residuals: Option<DVector<Scalar>>,
    runs: std::cell::Cell<usize>,
    error: std::cell::RefCell<Option<HilError>>,
}

impl Problem<'_> {
    fn params_at(&self, u: &DVector<Scalar>) -> Params {
        let mut p = self.base.clone();
        for (f, &ui) in self.free.iter().zip(u.iter()) {
            if let Some(slot) = field_mut(&mut p, &f.name) {
                *slot = f.to_value(ui);
            }
        }
        p
    }

    fn nuisance_at(&self, u: &DVector<Scalar>) -> Vec<Scalar> {
        self.nuisance
            .iter()
            .zip(u.iter().skip(self.free.len()))
            .map(|(n, &ui)| n.start + ui * n.scale)
            .collect()
    }

    /// Residuals for parameters `p` and nuisance values `extra` (the first error is kept for
    /// the caller).
    fn residuals_of(&self, p: &Params, extra: &[Scalar]) -> Option<DVector<Scalar>> {
        self.runs.set(self.runs.get() + 1);
        match (self.objective)(p, extra) {
            Ok(r) => Some(r),
            Err(e) => {
                self.error.borrow_mut().get_or_insert(e);
                None
            }
        }
    }

    /// Finite-difference Jacobian with respect to the parameters' own values at `p` (steps of
    /// `rel` × each range, central when `central`), then to the nuisance values (steps of
    /// `rel` × their scale, central).
    fn jacobian_values(
        &self,
        p: &Params,
        extra: &[Scalar],
        rel: Scalar,
        central: bool,
    ) -> Option<DMatrix<Scalar>> {
        let r0 = self.residuals_of(p, extra)?;
        let mut j = DMatrix::zeros(r0.len(), self.free.len() + extra.len());
        for (c, f) in self.free.iter().enumerate() {
            let h = rel * (f.hi - f.lo);
            let mut plus = p.clone();
            let slot = field_mut(&mut plus, &f.name)?;
            let v = *slot;
            // Step inwards at a bound so that the run stays within it.
            let h = if v + h > f.hi { -h } else { h };
            *slot = v + h;
            let rp = self.residuals_of(&plus, extra)?;
            let column = if central && v - h >= f.lo.min(v) && v - h <= f.hi.max(v) {
                let mut minus = p.clone();
                *field_mut(&mut minus, &f.name)? = v - h;
                (rp - self.residuals_of(&minus, extra)?) / (2.0 * h)
            } else {
                (rp - &r0) / h
            };
            j.set_column(c, &column);
        }
        for (c, n) in self.nuisance.iter().enumerate() {
            let h = rel * n.scale;
            let (mut plus, mut minus) = (extra.to_vec(), extra.to_vec());
            plus[c] += h;
            minus[c] -= h;
            let column = (self.residuals_of(p, &plus)? - self.residuals_of(p, &minus)?) / (2.0 * h);
            j.set_column(self.free.len() + c, &column);
        }
        Some(j)
    }
}

impl LeastSquaresProblem<Scalar, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<Scalar, Dyn>;
    type JacobianStorage = Owned<Scalar, Dyn, Dyn>;
    type ParameterStorage = Owned<Scalar, Dyn>;

    fn set_params(&mut self, u: &DVector<Scalar>) {
        self.u.copy_from(u);
        let p = self.params_at(u);
        let extra = self.nuisance_at(u);
        self.residuals = self.residuals_of(&p, &extra);
    }

    fn params(&self) -> DVector<Scalar> {
        self.u.clone()
    }

    fn residuals(&self) -> Option<DVector<Scalar>> {
        self.residuals.clone()
    }

    fn jacobian(&self) -> Option<DMatrix<Scalar>> {
        let r0 = self.residuals.as_ref()?;
        let mut j = DMatrix::zeros(r0.len(), self.u.len());
        for c in 0..self.u.len() {
            let h = 1e-3;
            let mut u = self.u.clone();
            u[c] += h;
            let r = self.residuals_of(&self.params_at(&u), &self.nuisance_at(&u))?;
            j.set_column(c, &((r - r0) / h));
        }
        Some(j)
    }
}

/// Sensitivity below which a parameter counts as unconstrained: across its whole range it
/// moves no fitted figure by more than this share of the figure's tolerance.
const UNCONSTRAINED: Scalar = 0.01;

/// Smallest singular value of the range-scaled Jacobian, relative to the largest, below which
/// the free parameters count as not separable.
const COLLINEAR: Scalar = 1e-3;

/// Fit `free` parameters of `params` to the rows of `targets` for its configuration.
pub fn fit(params: &Params, targets: &TargetFile, free: &[FreeParameter]) -> Result<FitOutcome> {
    let fitted_rows = targets
        .of_configuration(&params.name)
        .filter(|(_, t)| t.fit)
        .map(|(i, t)| t.figures(i).len())
        .sum::<usize>();
    if free.is_empty() {
        return Err(HilError::Invalid("no free parameter to fit".into()));
    }
    if fitted_rows < free.len() {
        return Err(HilError::Invalid(format!(
            "{}: {} free parameters but only {fitted_rows} target figures for this configuration; \
             a fit needs at least as many figures as parameters",
            params.name,
            free.len()
        )));
    }
    let objective = |p: &Params, _: &[Scalar]| -> Result<DVector<Scalar>> {
        let r: Vec<Scalar> = evaluate(p, targets)?
            .iter()
            .filter(|f| f.fitted)
            .map(|f| f.residual.unwrap_or(0.0))
            .collect();
        Ok(DVector::from_vec(r))
    };
    let solved = solve(params, free, &[], &objective, Some("fitted figure"))?;
    let figures = evaluate(&solved.params, targets)?;
    Ok(FitOutcome {
        configuration: params.name.clone(),
        values: solved.values,
        figures,
        runs: solved.runs,
        termination: solved.termination,
        params: solved.params,
    })
}

/// What [`solve`] found.
struct Solved {
    values: Vec<FittedValue>,
    runs: usize,
    termination: String,
    params: Params,
    /// The nuisance values at the solution.
    nuisance: Vec<Scalar>,
}

/// Bounded Levenberg–Marquardt of `free` on `objective` from `params`: refuses what the
/// residuals do not determine (before: [`check_posed`] unless `what`, naming one residual, is
/// `None`; after: an uncertainty wider than the range), and gives each value with its σ. The `nuisance` values
/// are fitted alongside, unbounded; the σ of the parameters includes their uncertainty.
fn solve(
    params: &Params,
    free: &[FreeParameter],
    nuisance: &[Nuisance],
    objective: &Objective<'_>,
    what: Option<&str>,
) -> Result<Solved> {
    let mut start = params.clone();
    let mut u0 = DVector::zeros(free.len() + nuisance.len());
    for (i, f) in free.iter().enumerate() {
        let slot = field_mut(&mut start, &f.name).ok_or_else(|| match per_wheel(&f.name) {
            Some((wheel, _)) => HilError::Invalid(format!(
                "{}: {}: there is no wheel {wheel:?} (its wheels: {})",
                params.name,
                f.name,
                params
                    .wheels
                    .iter()
                    .map(|w| w.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
            None => HilError::Invalid(format!(
                "{}: {} does not apply to this configuration (a PWM drive has no speed gain)",
                params.name, f.name
            )),
        })?;
        u0[i] = f.to_internal(*slot);
        *slot = f.to_value(u0[i]);
    }
    let mut problem = Problem {
        base: start.clone(),
        free,
        nuisance,
        objective,
        u: u0.clone(),
        residuals: None,
        runs: std::cell::Cell::new(0),
        error: std::cell::RefCell::new(None),
    };
    let fail = |p: &Problem| {
        p.error
            .borrow_mut()
            .take()
            .unwrap_or_else(|| HilError::Invalid("the model run failed during the fit".into()))
    };
    // Refuse what the residuals cannot determine, before spending runs on it.
    if let Some(what) = what {
        let extra0: Vec<Scalar> = nuisance.iter().map(|n| n.start).collect();
        let j0 = problem
            .jacobian_values(&start, &extra0, 0.02, false)
            .ok_or_else(|| fail(&problem))?;
        check_posed(
            &params.name,
            free,
            &j0.columns(0, free.len()).into_owned(),
            what,
        )?;
    }
    problem.set_params(&u0);
    let (problem, report) = LevenbergMarquardt::new()
        .with_patience(60)
        .with_ftol(1e-10)
        .with_xtol(1e-10)
        .minimize(problem);
    if problem.residuals.is_none() {
        return Err(fail(&problem));
    }
    let solution = problem.params_at(&problem.u);
    let extra = problem.nuisance_at(&problem.u);
    let j = problem
        .jacobian_values(&solution, &extra, 1e-3, true)
        .ok_or_else(|| fail(&problem))?;
    let r = problem.residuals.clone().unwrap_or_default();
    let dof = r.len().saturating_sub(free.len() + nuisance.len());
    let s2 = if dof > 0 {
        r.norm_squared() / dof as Scalar
    } else {
        1.0
    };
    let covariance = (j.transpose() * &j).try_inverse().map(|c| c * s2);
    let values: Vec<FittedValue> = free
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let mut before = params.clone();
            let mut after = solution.clone();
            FittedValue {
                name: f.name.clone(),
                start: field_mut(&mut before, &f.name).map_or(Scalar::NAN, |v| *v),
                value: field_mut(&mut after, &f.name).map_or(Scalar::NAN, |v| *v),
                sigma: covariance
                    .as_ref()
                    .map(|c| c[(i, i)].max(0.0).sqrt())
                    .filter(|s| s.is_finite()),
                lo: f.lo,
                hi: f.hi,
            }
        })
        .collect();
    // A value the residuals leave uncertain over more than its whole range was not determined.
    if let Some(v) = values
        .iter()
        .find(|v| v.sigma.is_none_or(|s| s > v.hi - v.lo))
    {
        return Err(HilError::IllPosed {
            configuration: params.name.clone(),
            parameter: v.name.clone(),
            why: match v.sigma {
                Some(s) => format!(
                    "at the solution its uncertainty ± {s:.3e} is wider than its range {}..{}",
                    v.lo, v.hi
                ),
                None => "at the solution JᵀJ cannot be inverted".into(),
            },
        });
    }
    Ok(Solved {
        values,
        runs: problem.runs.get(),
        termination: format!("{:?}", report.termination),
        params: solution,
        nuisance: extra,
    })
}

/// Refuse parameters the targets do not determine: a Jacobian column (scaled to the
/// parameter's range) that moves no figure, or one the others reproduce (a near-zero singular
/// value; the parameter with the largest share of its direction is named).
fn check_posed(
    configuration: &str,
    free: &[FreeParameter],
    j: &DMatrix<Scalar>,
    what: &str,
) -> Result<()> {
    let mut scaled = j.clone();
    for (c, f) in free.iter().enumerate() {
        let span = f.hi - f.lo;
        let mut column = scaled.column_mut(c);
        column *= span;
    }
    for (c, f) in free.iter().enumerate() {
        let largest = scaled.column(c).amax();
        if largest < UNCONSTRAINED {
            return Err(HilError::IllPosed {
                configuration: configuration.to_owned(),
                parameter: f.name.clone(),
                why: format!(
                    "across {}..{} it moves no {what} by more than {:.2} % of its tolerance",
                    f.lo,
                    f.hi,
                    100.0 * largest
                ),
            });
        }
    }
    if free.len() > 1 {
        let svd = scaled.clone().svd(false, true);
        let (max, min) = (svd.singular_values.max(), svd.singular_values.min());
        if min < COLLINEAR * max {
            if let Some(v_t) = svd.v_t {
                let k = svd.singular_values.imin();
                let row = v_t.row(k);
                let c = row.iamax_full().1;
                return Err(HilError::IllPosed {
                    configuration: configuration.to_owned(),
                    parameter: free[c].name.clone(),
                    why: "the figures change with it only as they do with the other free \
                          parameters together"
                        .into(),
                });
            }
        }
    }
    Ok(())
}

/// `text` (a parameter file) with each fitted value on its line, the comment saying
/// `fitted: <note>`, its σ, and what the line held before. A wheel's own motor parameter
/// (`wheels.M2.idle_current_a`) that its `[[wheels]]` entry did not set gets a line of its own
/// after that entry's last value, saying it was the shared `[motor]` one. Checks that the
/// result parses.
pub fn rewrite_params(text: &str, values: &[FittedValue], note: &str) -> Result<String> {
    let fitted_line = |v: &FittedValue, key: &str, old: &str, comment: &str| {
        let sigma = v
            .sigma
            .map_or("σ unknown".into(), |s| format!("± {}", sig(s)));
        let comment = comment.split("; was ").next().unwrap_or(comment);
        format!(
            "{key} = {}  # fitted: {note}; {sigma}; was {old} ({})",
            sig(v.value),
            comment.trim_start_matches("fitted: ")
        )
    };
    // The fitted line for `key = rest` if `name` is fitted.
    let rewritten = |name: &str, key: &str, rest: &str, done: &mut [bool]| {
        let i = values.iter().position(|v| v.name == name)?;
        done[i] = true;
        let (old, comment) = match rest.split_once('#') {
            Some((o, c)) => (o.trim(), c.trim()),
            None => (rest.trim(), ""),
        };
        Some(fitted_line(&values[i], key, old, comment))
    };
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    // Lines to add after an input line: wheels' own values their entries did not set.
    let mut added: Vec<(usize, String)> = Vec::new();
    let mut done = vec![false; values.len()];
    let mut section = String::new();
    // The `[[wheels]]` entry being read: its value lines `(line, key, rest)`, and its name once
    // seen (TOML lets it come after the others).
    let mut entry: Vec<(usize, String, String)> = Vec::new();
    let mut entry_name: Option<String> = None;
    let mut end_entry = |entry: &mut Vec<(usize, String, String)>,
                         entry_name: &mut Option<String>,
                         lines: &mut Vec<String>,
                         done: &mut Vec<bool>| {
        let Some(wheel) = entry_name.take() else {
            entry.clear();
            return;
        };
        for (n, key, rest) in entry.iter() {
            if let Some(line) = rewritten(&format!("wheels.{wheel}.{key}"), key, rest, done) {
                lines[*n] = line;
            }
        }
        let last = entry.last().map_or(0, |(n, _, _)| *n);
        for (i, v) in values.iter().enumerate() {
            match per_wheel(&v.name) {
                Some((w, key)) if !done[i] && w == wheel => {
                    done[i] = true;
                    let origin = format!("the shared [motor] {key}");
                    added.push((last, fitted_line(v, key, &sig(v.start), &origin)));
                }
                _ => {}
            }
        }
        entry.clear();
    };
    for n in 0..lines.len() {
        let t = lines[n].trim().to_owned();
        if let Some(s) = t.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
            end_entry(&mut entry, &mut entry_name, &mut lines, &mut done);
            section = s.trim_matches(['[', ']']).to_owned();
            continue;
        }
        let Some((key, rest)) = t.split_once('=').filter(|_| !t.starts_with('#')) else {
            continue;
        };
        let key = key.trim();
        if section == "wheels" {
            if key == "name" {
                entry_name = Some(string_value(rest).to_owned());
            }
            entry.push((n, key.to_owned(), rest.to_owned()));
        } else if let Some(line) = rewritten(&format!("{section}.{key}"), key, rest, &mut done) {
            lines[n] = line;
        }
    }
    end_entry(&mut entry, &mut entry_name, &mut lines, &mut done);
    if let Some(i) = done.iter().position(|d| !d) {
        return Err(HilError::Invalid(format!(
            "{} has no line in the parameter file to write the fitted value on",
            values[i].name
        )));
    }
    let mut out = String::with_capacity(text.len() + 200 * values.len());
    for (n, line) in lines.iter().enumerate() {
        out.push_str(line);
        out.push('\n');
        for (_, extra) in added.iter().filter(|(after, _)| *after == n) {
            out.push_str(extra);
            out.push('\n');
        }
    }
    Params::from_toml_str(&out, std::path::Path::new("fitted parameters"))?;
    Ok(out)
}

/// Six significant digits, as TOML reads a float back.
fn sig(v: Scalar) -> String {
    let s = format!("{v:.6e}");
    let parsed: Scalar = s.parse().unwrap_or(v);
    let plain = format!("{parsed}");
    if plain.contains('.') || plain.contains('e') || plain.contains("inf") || plain.contains("NaN")
    {
        plain
    } else {
        format!("{plain}.0")
    }
}

/// Today's date (UTC) as `YYYY-MM-DD`, for the `fitted:` notes.
pub fn today_utc() -> String {
    let days = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86_400) as i64;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}
