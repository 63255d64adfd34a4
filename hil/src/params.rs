//! Parameters of one configuration: serde structs, loading from TOML, validation.
//!
//! Every float carries its unit in its name. The five configurations of the source platform are
//! built in (the files in `hil/params/`, embedded at compile time); a user copies one, edits it
//! and passes its path instead of the name.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::{HilError, Result, Scalar};

/// Names of the built-in configurations, in the order `--all` runs them.
pub const BUILTIN_NAMES: [&str; 5] = ["diff2", "diff4", "omni3", "omni4", "mecanum4"];

/// Most wheels a configuration may have. The step keeps each wheel's state in arrays of a size
/// fixed at compile time (see `robot.rs`); two, three and four wheels have arrays of their own
/// size, five to eight share arrays of eight.
pub const MAX_WHEELS: usize = 8;

/// Why a configuration with more than [`MAX_WHEELS`] wheels is refused.
pub const TOO_MANY_WHEELS: &str = "rig models at most 8 wheels";

const BUILTIN_TOML: [&str; 5] = [
    include_str!("../params/diff2.toml"),
    include_str!("../params/diff4.toml"),
    include_str!("../params/omni3.toml"),
    include_str!("../params/omni4.toml"),
    include_str!("../params/mecanum4.toml"),
];

/// All parameters of one configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Configuration name, e.g. `diff2`.
    pub name: String,
    /// One line saying what the configuration is.
    pub description: String,
    /// The robot body without payload.
    pub body: BodyParams,
    /// The payload carried.
    pub payload: PayloadParams,
    /// Wheel–ground contact.
    pub ground: GroundParams,
    /// What all wheels share.
    pub wheel: WheelParams,
    /// Each wheel's mounting, in wheel-number order (M1 first).
    pub wheels: Vec<WheelMount>,
    /// The motor of every drive module.
    pub motor: MotorParams,
    /// How the motor is driven.
    pub drive: DriveParams,
    /// The square path's speeds and limits.
    pub trajectory: TrajectoryParams,
    /// Integration step and output tick.
    pub simulation: SimulationParams,
}

/// The robot body without payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyParams {
    /// Mass, kg.
    pub mass_kg: Scalar,
    /// Yaw inertia about the body's own centre of mass, kg·m².
    pub yaw_inertia_kg_m2: Scalar,
    /// Centre of mass, body x, m.
    pub com_x_m: Scalar,
    /// Centre of mass, body y, m.
    pub com_y_m: Scalar,
    /// Share of the weight carried by ball casters (0 when there are none).
    pub caster_load_fraction: Scalar,
}

/// The payload, a rigid mass fixed to the body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadParams {
    /// Mass, kg.
    pub mass_kg: Scalar,
    /// Yaw inertia about its own centre of mass, kg·m².
    pub yaw_inertia_kg_m2: Scalar,
    /// Position, body x, m.
    pub x_m: Scalar,
    /// Position, body y, m.
    pub y_m: Scalar,
}

/// Wheel–ground contact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundParams {
    /// Gravity, m/s².
    pub gravity_m_s2: Scalar,
    /// Rolling resistance coefficient of a wheel (force / normal load).
    pub rolling_resistance_coefficient: Scalar,
    /// Rolling resistance coefficient of the ball casters.
    pub caster_rolling_resistance_coefficient: Scalar,
    /// Sliding friction coefficient of a conventional wheel pushed sideways (skid-steer scrub).
    pub lateral_friction_coefficient: Scalar,
    /// Resistance of omni or mecanum rollers to rolling freely (force / normal load).
    pub roller_friction_coefficient: Scalar,
    /// Slip speed at which friction reaches 76 % (tanh(1)) of its full value, m/s.
    pub slip_speed_m_s: Scalar,
}

/// What all wheels share.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelParams {
    /// Rolling radius, m.
    pub radius_m: Scalar,
    /// Wheel inertia about its axle, kg·m².
    pub inertia_kg_m2: Scalar,
}

/// The kind of wheel, which decides its kinematic row and its ground friction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WheelKind {
    /// A plain wheel: rolls along its drive direction, slides sideways.
    Conventional,
    /// Rollers at 90° to the hub axis: rolls freely sideways.
    Omni,
    /// Rollers at `roller_angle_deg` (usually ±45°) to the hub axis.
    Mecanum,
}

/// One wheel's mounting on the body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelMount {
    /// Name, e.g. `M1`.
    pub name: String,
    /// Kind of wheel.
    pub kind: WheelKind,
    /// Contact point, body x, m.
    pub x_m: Scalar,
    /// Contact point, body y, m.
    pub y_m: Scalar,
    /// Drive direction (where a positive wheel speed pushes the hub), from body x, CCW, degrees.
    pub drive_angle_deg: Scalar,
    /// Mecanum only: angle from the drive direction to the rollers' free-rolling direction,
    /// CCW, degrees (the roller-axis angle to the hub axis). Omni wheels use 90.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roller_angle_deg: Option<Scalar>,
    /// This wheel's drive module's own idle current, A, where it is not `[motor]`'s: the
    /// modules are separate boards and servos, and draw differently (see
    /// [`Params::motor_of`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub idle_current_a: Option<Scalar>,
    /// This wheel's own gearbox Coulomb friction, N·m, where it is not `[motor]`'s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coulomb_friction_nm: Option<Scalar>,
    /// This wheel's own gearbox viscous friction, N·m·s/rad, where it is not `[motor]`'s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viscous_friction_nm_s_per_rad: Option<Scalar>,
}

impl WheelMount {
    /// The motor parameters a wheel may set for itself, by key, with where each is kept:
    /// what `[[wheels]]` takes beside its mounting, and what [`Params::motor_of`] applies.
    pub const OWN_MOTOR_KEYS: [&'static str; 3] = [
        "idle_current_a",
        "coulomb_friction_nm",
        "viscous_friction_nm_s_per_rad",
    ];

    /// This wheel's own value of the motor parameter `key` (one of [`Self::OWN_MOTOR_KEYS`]),
    /// to read or set; `None` for another key.
    pub fn own_motor_mut(&mut self, key: &str) -> Option<&mut Option<Scalar>> {
        match key {
            "idle_current_a" => Some(&mut self.idle_current_a),
            "coulomb_friction_nm" => Some(&mut self.coulomb_friction_nm),
            "viscous_friction_nm_s_per_rad" => Some(&mut self.viscous_friction_nm_s_per_rad),
            _ => None,
        }
    }
}

/// The DC motor and gearbox of a drive module. Friction and inertia are at the output shaft.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Supply voltage, V.
    pub supply_voltage_v: Scalar,
    /// Winding resistance, Ω.
    pub resistance_ohm: Scalar,
    /// Winding inductance, H.
    pub inductance_h: Scalar,
    /// Torque constant at the motor shaft, N·m/A.
    pub torque_constant_nm_per_a: Scalar,
    /// Back-EMF constant at the motor shaft, V·s/rad.
    pub back_emf_constant_v_s_per_rad: Scalar,
    /// Gear ratio (motor turns per output turn).
    pub gear_ratio: Scalar,
    /// Gearbox efficiency, 0..1.
    pub gear_efficiency: Scalar,
    /// Rotor and gearbox inertia reflected to the output shaft, kg·m².
    pub reflected_inertia_kg_m2: Scalar,
    /// Coulomb friction at the output shaft, N·m.
    pub coulomb_friction_nm: Scalar,
    /// Viscous friction at the output shaft, N·m·s/rad.
    pub viscous_friction_nm_s_per_rad: Scalar,
    /// Output speed at which Coulomb friction reaches 76 % (tanh(1)) of its value, rad/s.
    pub friction_speed_rad_s: Scalar,
    /// Current the electronics draw whatever the motor does, A.
    pub idle_current_a: Scalar,
}

/// How the motor is driven.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum DriveParams {
    /// A velocity-controlled servo: back-EMF feed-forward plus a PI speed loop, limited by the
    /// supply voltage.
    Servo {
        /// Proportional gain, V per rad/s of output speed error.
        speed_kp_v_s_per_rad: Scalar,
        /// Integral gain, V per rad of integrated output speed error.
        speed_ki_v_per_rad: Scalar,
    },
    /// Open-loop PWM: the voltage that would hold the commanded speed (back-EMF, plus the
    /// friction's IR drop when `friction_compensation`), limited by the supply voltage.
    Pwm {
        /// Add R·(friction torque)/kₜ to the voltage.
        friction_compensation: bool,
    },
}

/// The square path: speeds, accelerations, pauses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryParams {
    /// Side of the square, m.
    pub side_m: Scalar,
    /// Cruise speed on straights, m/s.
    pub speed_m_s: Scalar,
    /// Yaw rate in turns, rad/s.
    pub yaw_rate_rad_s: Scalar,
    /// Linear acceleration limit, m/s².
    pub acceleration_m_s2: Scalar,
    /// Yaw acceleration limit, rad/s².
    pub yaw_acceleration_rad_s2: Scalar,
    /// Stop between moves, s.
    pub pause_s: Scalar,
    /// Time simulated after the last move, s.
    pub settle_s: Scalar,
}

/// Integration step and output tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationParams {
    /// Internal integration step, s.
    pub step_s: Scalar,
    /// Output sample period (the rig's tick), s; a whole number of steps.
    pub tick_s: Scalar,
}

impl Params {
    /// A built-in configuration by name (`diff2`, `diff4`, `omni3`, `omni4`, `mecanum4`).
    pub fn builtin(name: &str) -> Result<Self> {
        let index = BUILTIN_NAMES
            .iter()
            .position(|n| *n == name)
            .ok_or_else(|| HilError::UnknownConfiguration {
                name: name.to_owned(),
            })?;
        Self::from_toml_str(BUILTIN_TOML[index], Path::new(&format!("builtin:{name}")))
    }

    /// The built-in TOML text of a configuration, for users to copy and edit.
    pub fn builtin_toml(name: &str) -> Option<&'static str> {
        BUILTIN_NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| BUILTIN_TOML[i])
    }

    /// A built-in name, or else a path to a parameter TOML file.
    pub fn load(name_or_path: &str) -> Result<Self> {
        if BUILTIN_NAMES.contains(&name_or_path) {
            Self::builtin(name_or_path)
        } else if Path::new(name_or_path).exists() || name_or_path.ends_with(".toml") {
            Self::from_file(Path::new(name_or_path))
        } else {
            Err(HilError::UnknownConfiguration {
                name: name_or_path.to_owned(),
            })
        }
    }

    /// Read and validate a parameter file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| HilError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parse and validate TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self> {
        let params: Params = toml::from_str(text).map_err(|err| {
            let (line, column) = err
                .span()
                .map(|span| line_column(text, span.start))
                .unwrap_or((0, 0));
            HilError::ParamsSyntax {
                path: origin.to_owned(),
                line,
                column,
                message: err.message().trim().to_owned(),
            }
        })?;
        params.validate(origin).map_err(|e| match e {
            HilError::ParamOutOfRange {
                path,
                field,
                value,
                reason,
                ..
            } => HilError::ParamOutOfRange {
                line: field_line(text, &field),
                path,
                field,
                value,
                reason,
            },
            other => other,
        })?;
        // A fit names a wheel's own parameters by the wheel's name, so names must differ.
        if let Some(i) = (0..params.wheels.len()).find(|&i| {
            params.wheels[..i]
                .iter()
                .any(|b| b.name == params.wheels[i].name)
        }) {
            return Err(HilError::ParamsSyntax {
                path: origin.to_owned(),
                line: field_line(text, &format!("wheels[{i}].name")),
                column: 1,
                message: format!(
                    "a second wheel named {:?}: each wheel needs a name of its own",
                    params.wheels[i].name
                ),
            });
        }
        Ok(params)
    }

    /// The whole parameter set as TOML (without the comments of the source file).
    pub fn to_toml(&self) -> std::result::Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    /// Differential when every wheel is conventional, holonomic otherwise (as
    /// [`crate::Kinematics`] decides it).
    pub fn mobility(&self) -> crate::kinematics::Mobility {
        if self
            .wheels
            .iter()
            .all(|w| w.kind == WheelKind::Conventional)
        {
            crate::kinematics::Mobility::Differential
        } else {
            crate::kinematics::Mobility::Holonomic
        }
    }

    /// Total mass with payload, kg.
    pub fn total_mass_kg(&self) -> Scalar {
        self.body.mass_kg + self.payload.mass_kg
    }

    /// The motor of wheel `index` (in wheel order): `[motor]` with whatever that wheel's
    /// `[[wheels]]` entry sets for itself (its idle current and gearbox frictions, which differ
    /// from module to module). `[motor]` itself for an index past the wheels.
    pub fn motor_of(&self, index: usize) -> MotorParams {
        let mut m = self.motor.clone();
        if let Some(w) = self.wheels.get(index) {
            m.idle_current_a = w.idle_current_a.unwrap_or(m.idle_current_a);
            m.coulomb_friction_nm = w.coulomb_friction_nm.unwrap_or(m.coulomb_friction_nm);
            m.viscous_friction_nm_s_per_rad = w
                .viscous_friction_nm_s_per_rad
                .unwrap_or(m.viscous_friction_nm_s_per_rad);
        }
        m
    }

    /// Output-shaft torque constant when motoring, N·m/A: kₜ · gear ratio · efficiency.
    pub fn output_torque_constant_nm_per_a(&self) -> Scalar {
        self.motor.torque_constant_nm_per_a * self.motor.gear_ratio * self.motor.gear_efficiency
    }

    /// Each wheel's equal share of the weight not on casters, N: what
    /// [`Self::wheel_normal_loads_n`] gives every wheel when the centre of mass is at the wheels'
    /// centroid.
    pub fn wheel_normal_load_n(&self) -> Scalar {
        let weight_n = self.total_mass_kg() * self.ground.gravity_m_s2;
        weight_n * (1.0 - self.body.caster_load_fraction) / self.wheels.len() as Scalar
    }

    /// Centre of mass of body and payload together, body frame, m.
    pub fn com_m(&self) -> (Scalar, Scalar) {
        let (b, p) = (&self.body, &self.payload);
        let m = b.mass_kg + p.mass_kg;
        (
            (b.com_x_m * b.mass_kg + p.x_m * p.mass_kg) / m,
            (b.com_y_m * b.mass_kg + p.y_m * p.mass_kg) / m,
        )
    }

    /// Static normal load on each wheel, N, in wheel order, from where the centre of mass
    /// (body and payload) is.
    ///
    /// The wheels carry the weight not on casters, `W = m·g·(1 − caster_load_fraction)`, and
    /// balance its moment about the centre of mass: `Σ Nᵢ = W`, `Σ Nᵢ·(pᵢ − c) = 0`. Three
    /// wheels not on one line determine the loads (the centre of mass's barycentric
    /// coordinates in their triangle times `W`). Four are statically indeterminate; of the
    /// distributions that balance, this is the least-norm one, `N = Aᵀ(AAᵀ)⁻¹b` with
    /// `A`'s rows `1, xᵢ, yᵢ`, which is also a rigid plate on wheels of equal vertical
    /// stiffness (its loads are affine in the wheel positions). With the centre of mass at the
    /// wheels' centroid every wheel carries `W/n`, as [`Self::wheel_normal_load_n`].
    ///
    /// Wheels on one line (`diff2`'s axle) balance only the moment about that line; the
    /// offset across it is the casters' (their share stays `caster_load_fraction`, their
    /// contact at the origin), and without casters such a base is refused unless the centre
    /// of mass is on the line.
    ///
    /// Refused, naming the wheel, when a load would be negative: the centre of mass is outside
    /// the support triangle (three wheels) or, on four, outside the region where the rigid
    /// plate keeps every wheel down (on a rectangle the diamond joining its sides' midpoints).
    pub fn wheel_normal_loads_n(&self) -> Result<Vec<Scalar>> {
        let weight_n = self.total_mass_kg()
            * self.ground.gravity_m_s2
            * (1.0 - self.body.caster_load_fraction);
        let n = self.wheels.len();
        let equal_n = weight_n / n as Scalar;
        let (cx, cy) = self.com_m();
        let row = |w: &WheelMount| Vector3::new(1.0, w.x_m, w.y_m);
        let gram = self
            .wheels
            .iter()
            .fold(Matrix3::zeros(), |acc, w| acc + row(w) * row(w).transpose());
        // Start from the equal shares (in the row space of A, so the result is still the
        // least-norm one) and correct for what they leave unbalanced: zero at the centroid.
        let (sum_x, sum_y) = self
            .wheels
            .iter()
            .fold((0.0, 0.0), |(sx, sy), w| (sx + w.x_m, sy + w.y_m));
        let unbalanced = Vector3::new(
            0.0,
            weight_n * cx - equal_n * sum_x,
            weight_n * cy - equal_n * sum_y,
        );
        let refuse = |why: String| HilError::CentreOfMassOutsideSupport {
            configuration: self.name.clone(),
            com_x_m: cx,
            com_y_m: cy,
            why,
        };
        let tolerance = 1e-12 * gram.trace();
        let gram_pinv = gram.pseudo_inverse(tolerance).map_err(|e| {
            refuse(format!(
                "the wheel positions give no load distribution ({e})"
            ))
        })?;
        let correction = gram_pinv * unbalanced;
        let loads: Vec<Scalar> = self
            .wheels
            .iter()
            .map(|w| equal_n + row(w).dot(&correction))
            .collect();
        // What the wheels could not balance (only when they stand on one line).
        let (mut moment_x, mut moment_y) = (-weight_n * cx, -weight_n * cy);
        for (w, load) in self.wheels.iter().zip(&loads) {
            moment_x += load * w.x_m;
            moment_y += load * w.y_m;
        }
        let reach = self
            .wheels
            .iter()
            .map(|w| w.x_m.hypot(w.y_m))
            .fold(1e-3, Scalar::max);
        if self.body.caster_load_fraction == 0.0
            && moment_x.hypot(moment_y) > 1e-9 * weight_n * reach
        {
            return Err(refuse(format!(
                "the wheels stand on one line and no caster carries the moment of {:.3} N·m off it",
                moment_x.hypot(moment_y)
            )));
        }
        if let Some((w, load)) = self
            .wheels
            .iter()
            .zip(&loads)
            .find(|(_, load)| **load < 0.0 || !load.is_finite())
        {
            return Err(refuse(format!(
                "wheel {} would carry {load:.3} N of the {weight_n:.3} N on the wheels (it would lift)",
                w.name
            )));
        }
        Ok(loads)
    }

    fn validate(&self, origin: &Path) -> Result<()> {
        let check = |field: &str, value: Scalar, ok: bool, reason: &'static str| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(HilError::ParamOutOfRange {
                    path: origin.to_owned(),
                    line: 0,
                    field: field.to_owned(),
                    value,
                    reason,
                })
            }
        };
        let pos = "must be finite and > 0";
        // Bounds of a wheeled robot a bench rig drives, so a slip of the exponent (1e300 for
        // 1e3) is refused here rather than simulated into nonsense.
        let mass = "must be within (0, 1000] kg";
        let payload = "must be within [0, 1000] kg";
        let inertia = "must be within (0, 1000] kg·m²";
        let nonneg = "must be finite and >= 0";
        let any = "must be finite";
        let b = &self.body;
        check("body.mass_kg", b.mass_kg, b.mass_kg > 0.0, pos)?;
        check("body.mass_kg", b.mass_kg, b.mass_kg <= 1000.0, mass)?;
        let bi = b.yaw_inertia_kg_m2;
        check("body.yaw_inertia_kg_m2", bi, bi > 0.0, pos)?;
        check("body.yaw_inertia_kg_m2", bi, bi <= 1000.0, inertia)?;
        check("body.com_x_m", b.com_x_m, true, any)?;
        check("body.com_y_m", b.com_y_m, true, any)?;
        let f = b.caster_load_fraction;
        check(
            "body.caster_load_fraction",
            f,
            (0.0..1.0).contains(&f),
            "must be in [0, 1)",
        )?;
        let p = &self.payload;
        check("payload.mass_kg", p.mass_kg, p.mass_kg >= 0.0, nonneg)?;
        check("payload.mass_kg", p.mass_kg, p.mass_kg <= 1000.0, payload)?;
        let pi = p.yaw_inertia_kg_m2;
        check("payload.yaw_inertia_kg_m2", pi, pi >= 0.0, nonneg)?;
        check("payload.x_m", p.x_m, true, any)?;
        check("payload.y_m", p.y_m, true, any)?;
        let g = &self.ground;
        check(
            "ground.gravity_m_s2",
            g.gravity_m_s2,
            g.gravity_m_s2 > 0.0,
            pos,
        )?;
        for (field, value) in [
            (
                "ground.rolling_resistance_coefficient",
                g.rolling_resistance_coefficient,
            ),
            (
                "ground.caster_rolling_resistance_coefficient",
                g.caster_rolling_resistance_coefficient,
            ),
            (
                "ground.lateral_friction_coefficient",
                g.lateral_friction_coefficient,
            ),
            (
                "ground.roller_friction_coefficient",
                g.roller_friction_coefficient,
            ),
        ] {
            check(field, value, value >= 0.0, nonneg)?;
        }
        check(
            "ground.slip_speed_m_s",
            g.slip_speed_m_s,
            g.slip_speed_m_s > 0.0,
            pos,
        )?;
        let w = &self.wheel;
        check("wheel.radius_m", w.radius_m, w.radius_m > 0.0, pos)?;
        check(
            "wheel.radius_m",
            w.radius_m,
            w.radius_m <= 1.0,
            "must be within (0, 1] m",
        )?;
        check(
            "wheel.inertia_kg_m2",
            w.inertia_kg_m2,
            w.inertia_kg_m2 >= 0.0,
            nonneg,
        )?;
        if self.wheels.len() < 2 || self.wheels.len() > MAX_WHEELS {
            return Err(HilError::ParamOutOfRange {
                path: origin.to_owned(),
                line: 0,
                field: "wheels (count)".to_owned(),
                value: self.wheels.len() as f64,
                reason: if self.wheels.len() < 2 {
                    "needs at least 2 wheels"
                } else {
                    TOO_MANY_WHEELS
                },
            });
        }
        for (i, mount) in self.wheels.iter().enumerate() {
            let name = |f: &str| format!("wheels[{i}].{f}");
            check(&name("x_m"), mount.x_m, true, any)?;
            check(&name("y_m"), mount.y_m, true, any)?;
            check(&name("drive_angle_deg"), mount.drive_angle_deg, true, any)?;
            let roller = mount.roller_angle_deg;
            match mount.kind {
                WheelKind::Mecanum => {
                    let a = roller.unwrap_or(f64::NAN);
                    let ok = a.abs() > 1.0 && a.abs() < 89.0;
                    check(
                        &name("roller_angle_deg"),
                        a,
                        ok,
                        "mecanum needs 1 < |angle| < 89",
                    )?;
                }
                WheelKind::Omni | WheelKind::Conventional => {
                    if let Some(a) = roller {
                        check(
                            &name("roller_angle_deg"),
                            a,
                            false,
                            "only mecanum wheels take it",
                        )?;
                    }
                }
            }
            for (key, value) in [
                ("idle_current_a", mount.idle_current_a),
                ("coulomb_friction_nm", mount.coulomb_friction_nm),
                (
                    "viscous_friction_nm_s_per_rad",
                    mount.viscous_friction_nm_s_per_rad,
                ),
            ] {
                if let Some(v) = value {
                    check(&name(key), v, v >= 0.0, nonneg)?;
                }
            }
        }
        let m = &self.motor;
        for (field, value) in [
            ("motor.supply_voltage_v", m.supply_voltage_v),
            ("motor.resistance_ohm", m.resistance_ohm),
            ("motor.inductance_h", m.inductance_h),
            ("motor.torque_constant_nm_per_a", m.torque_constant_nm_per_a),
            (
                "motor.back_emf_constant_v_s_per_rad",
                m.back_emf_constant_v_s_per_rad,
            ),
            ("motor.gear_ratio", m.gear_ratio),
            ("motor.friction_speed_rad_s", m.friction_speed_rad_s),
        ] {
            check(field, value, value > 0.0, pos)?;
        }
        for (field, value) in [
            ("motor.reflected_inertia_kg_m2", m.reflected_inertia_kg_m2),
            ("motor.coulomb_friction_nm", m.coulomb_friction_nm),
            (
                "motor.viscous_friction_nm_s_per_rad",
                m.viscous_friction_nm_s_per_rad,
            ),
            ("motor.idle_current_a", m.idle_current_a),
        ] {
            check(field, value, value >= 0.0, nonneg)?;
        }
        let e = m.gear_efficiency;
        check(
            "motor.gear_efficiency",
            e,
            e > 0.0 && e <= 1.0,
            "must be in (0, 1]",
        )?;
        if let DriveParams::Servo {
            speed_kp_v_s_per_rad,
            speed_ki_v_per_rad,
        } = self.drive
        {
            let (kp, ki) = (speed_kp_v_s_per_rad, speed_ki_v_per_rad);
            check("drive.speed_kp_v_s_per_rad", kp, kp >= 0.0, nonneg)?;
            check("drive.speed_ki_v_per_rad", ki, ki >= 0.0, nonneg)?;
        }
        let t = &self.trajectory;
        for (field, value) in [
            ("trajectory.side_m", t.side_m),
            ("trajectory.speed_m_s", t.speed_m_s),
            ("trajectory.yaw_rate_rad_s", t.yaw_rate_rad_s),
            ("trajectory.acceleration_m_s2", t.acceleration_m_s2),
            (
                "trajectory.yaw_acceleration_rad_s2",
                t.yaw_acceleration_rad_s2,
            ),
        ] {
            check(field, value, value > 0.0, pos)?;
        }
        check("trajectory.pause_s", t.pause_s, t.pause_s >= 0.0, nonneg)?;
        check("trajectory.settle_s", t.settle_s, t.settle_s >= 0.0, nonneg)?;
        let s = &self.simulation;
        check(
            "simulation.step_s",
            s.step_s,
            s.step_s > 0.0 && s.step_s <= 0.01,
            "must be in (0, 0.01]",
        )?;
        let ratio = s.tick_s / s.step_s;
        let whole = ratio >= 1.0 && (ratio - ratio.round()).abs() < 1e-6;
        check(
            "simulation.tick_s",
            s.tick_s,
            whole,
            "must be a whole number (>= 1) of steps",
        )?;
        // The wheels must be able to carry the centre of mass where the file puts it.
        self.wheel_normal_loads_n()?;
        Ok(())
    }

    /// How many internal steps make one output tick.
    pub fn steps_per_tick(&self) -> usize {
        (self.simulation.tick_s / self.simulation.step_s).round() as usize
    }
}

/// The 1-based line where `field` (`table.key` or `table[i].key`, as validation names it) is
/// written in TOML `text`; 0 when it is not there. A plain scan for `[table]` (or the i-th
/// `[[table]]`) and then `key =`, which covers the parameter files' layout.
fn field_line(text: &str, field: &str) -> usize {
    let Some((table, key)) = field.rsplit_once('.') else {
        return 0;
    };
    let (table, index) = match table.split_once('[') {
        Some((t, rest)) => (t, rest.trim_end_matches(']').parse::<usize>().ok()),
        None => (table, None),
    };
    let header = match index {
        Some(_) => format!("[[{table}]]"),
        None => format!("[{table}]"),
    };
    let mut seen = 0;
    let mut inside = false;
    for (n, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.starts_with('[') {
            let name = line.split('#').next().unwrap_or("").trim();
            inside = name == header && index.is_none_or(|i| i == seen);
            if name == header {
                seen += 1;
            }
            continue;
        }
        if inside {
            if let Some((k, _)) = line.split_once('=') {
                if k.trim() == key {
                    return n + 1;
                }
            }
        }
    }
    0
}

/// 1-based line and column (in characters) of a byte offset.
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    // Back off to a character boundary so that a span inside a multi-byte character cannot panic.
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let before = &text[..end];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
    (line, before[line_start..].chars().count() + 1)
}
