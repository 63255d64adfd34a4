//! Planar rigid-body dynamics of the base with its wheels held to the body's motion.
//!
//! The generalised velocity is the body twist `u = (vx, vy, wz)`; wheel speeds follow it
//! exactly, `ω = J·u` (no longitudinal wheel slip). Newton–Euler about the body origin with
//! the centre of mass at `c = (cx, cy)`, and the wheels' and gearboxes' inertia `I_w` added
//! through the Jacobian:
//!
//! `(M_b + I_w·JᵀJ)·u̇ = Jᵀ·(τ + τ_ground) + W_ground − b(u)`,
//!
//! where `τ` holds the wheel torques (motor output minus rolling resistance), `Jᵀ·τ` is the
//! wheel forces mapped to a body wrench, `W_ground` the wrench on the body of sideways scrub
//! (conventional wheels), roller friction (omni and mecanum) and caster rolling resistance,
//! `τ_ground` the roller friction's reaction on the wheels (non-zero for mecanum rollers only;
//! see [`Body::ground_load_into`] for the derivation), and `b(u)` the
//! centripetal and Coriolis terms of an off-centre mass. Differential bases add the constraint
//! vy = 0: the equation is projected on (vx, wz) with `B = [e_x e_z]`.

use nalgebra::{Matrix2, Matrix3, Vector2};

use crate::kinematics::{Kinematics, Mobility, Twist};
use crate::math::tanh;
use crate::params::{Params, WheelKind};
use crate::{HilError, Result, Scalar};

/// Constant mass properties and ground parameters of one configuration.
#[derive(Debug, Clone)]
pub struct Body {
    mass_kg: Scalar,
    com_body_m: Vector2<Scalar>,
    /// Maps a generalised force (body wrench) to the twist's rate of change.
    acceleration_map: Matrix3<Scalar>,
    caster_load_n: Scalar,
    caster_coefficient: Scalar,
    slip_speed_m_s: Scalar,
    /// `C_rr · Nᵢ · r` per wheel: its rolling torque at full slip, N·m (`Nᵢ` its share of the
    /// weight, [`Params::wheel_normal_loads_n`]).
    rolling_torque_full_nm: Vec<Scalar>,
    /// `r / v_s`: wheel speed (rad/s) to the rolling friction's tanh argument.
    rolling_scale_s: Scalar,
    /// `1 / v_s`, s/m.
    inverse_slip_s_m: Scalar,
    /// Per wheel with ground friction, what the step needs of it, worked out once.
    contacts: Vec<Contact>,
    /// Each wheel's static normal load, N.
    wheel_loads_n: Vec<Scalar>,
}

/// One wheel's ground contact, its constants precomputed (a wheel without friction has none in
/// [`Body`]'s list; [`Body::contact`] gives it one whose friction is zero).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Contact {
    /// Index of the wheel.
    wheel: usize,
    /// Contact point, body frame, m.
    position_m: Vector2<Scalar>,
    /// Free (sliding or rolling) direction.
    free: Vector2<Scalar>,
    /// `μ · Nᵢ` (scrub) or `c_roller · Nᵢ` (rollers), N, with this wheel's normal load.
    full_n: Scalar,
    /// `r · (d·f)`: the wheel speed's share of the slip, m/rad (0 for conventional wheels).
    drive_share_m: Scalar,
}

impl Contact {
    /// A contact without friction: its load is exactly zero.
    pub(crate) const NONE: Contact = Contact {
        wheel: usize::MAX,
        position_m: Vector2::new(0.0, 0.0),
        free: Vector2::new(0.0, 0.0),
        full_n: 0.0,
        drive_share_m: 0.0,
    };

    /// The friction of this contact for body twist `(vx, vy, wz)` and the wheel turning at
    /// `speed_rad_s`: the wrench on the body at the origin and the torque on the wheel (N·m,
    /// positive along its speed). See [`Body::ground_load_into`] for the derivation.
    #[inline(always)]
    pub(crate) fn load(
        &self,
        twist_body: &Twist,
        speed_rad_s: Scalar,
        inverse_slip_s_m: Scalar,
    ) -> (Twist, Scalar) {
        let (vx, vy, wz) = (twist_body.x, twist_body.y, twist_body.z);
        let p = self.position_m;
        // Contact-point velocity along the free direction, less the wheel's own share.
        let along_m_s = (vx - wz * p.y) * self.free.x + (vy + wz * p.x) * self.free.y;
        let slip_m_s = along_m_s - speed_rad_s * self.drive_share_m;
        let friction_n = self.full_n * tanh(slip_m_s * inverse_slip_s_m);
        let (fx, fy) = (-self.free.x * friction_n, -self.free.y * friction_n);
        (
            Twist::new(fx, fy, p.x * fy - p.y * fx),
            friction_n * self.drive_share_m,
        )
    }
}

impl Body {
    /// Mass properties (body + payload) and the acceleration map for these wheels.
    pub fn new(params: &Params, kinematics: &Kinematics) -> Result<Self> {
        let (b, p) = (&params.body, &params.payload);
        let mass_kg = b.mass_kg + p.mass_kg;
        let body_com = Vector2::new(b.com_x_m, b.com_y_m);
        let payload_com = Vector2::new(p.x_m, p.y_m);
        let com_body_m = (body_com * b.mass_kg + payload_com * p.mass_kg) / mass_kg;
        let yaw_inertia_com = b.yaw_inertia_kg_m2
            + b.mass_kg * (body_com - com_body_m).norm_squared()
            + p.yaw_inertia_kg_m2
            + p.mass_kg * (payload_com - com_body_m).norm_squared();
        let (cx, cy) = (com_body_m.x, com_body_m.y);
        let inertia_origin = yaw_inertia_com + mass_kg * (cx * cx + cy * cy);
        let mass_body = Matrix3::new(
            mass_kg,
            0.0,
            -mass_kg * cy, //
            0.0,
            mass_kg,
            mass_kg * cx, //
            -mass_kg * cy,
            mass_kg * cx,
            inertia_origin,
        );
        let wheel_inertia = params.wheel.inertia_kg_m2 + params.motor.reflected_inertia_kg_m2;
        let mass_wheels = kinematics
            .inverse_rows()
            .iter()
            .fold(Matrix3::zeros(), |acc, row| {
                acc + row * row.transpose() * wheel_inertia
            });
        let mass_total = mass_body + mass_wheels;
        let singular = || HilError::Kinematics {
            configuration: params.name.clone(),
            rank: 0,
            needed: 3,
            why: "the mass matrix is singular".into(),
        };
        let acceleration_map = match kinematics.mobility() {
            Mobility::Holonomic => mass_total.try_inverse().ok_or_else(singular)?,
            Mobility::Differential => {
                let reduced = Matrix2::new(
                    mass_total[(0, 0)],
                    mass_total[(0, 2)], //
                    mass_total[(2, 0)],
                    mass_total[(2, 2)],
                );
                let inv = reduced.try_inverse().ok_or_else(singular)?;
                Matrix3::new(
                    inv[(0, 0)],
                    0.0,
                    inv[(0, 1)],
                    0.0,
                    0.0,
                    0.0,
                    inv[(1, 0)],
                    0.0,
                    inv[(1, 1)],
                )
            }
        };
        let g = &params.ground;
        let weight_n = mass_kg * g.gravity_m_s2;
        // Per-wheel loads from the centre of mass, fixed for the run: the step only reads the
        // products below.
        let wheel_loads_n = params.wheel_normal_loads_n()?;
        let radius_m = params.wheel.radius_m;
        let contacts = kinematics
            .wheels()
            .iter()
            .enumerate()
            .filter_map(|(i, wheel)| {
                let (coefficient, drive_share) = match wheel.kind {
                    WheelKind::Conventional => (g.lateral_friction_coefficient, 0.0),
                    WheelKind::Omni | WheelKind::Mecanum => (
                        g.roller_friction_coefficient,
                        wheel.drive_body.dot(&wheel.free_body),
                    ),
                };
                (coefficient != 0.0).then_some(Contact {
                    wheel: i,
                    position_m: wheel.position_body_m,
                    free: wheel.free_body,
                    full_n: coefficient * wheel_loads_n[i],
                    drive_share_m: radius_m * drive_share,
                })
            })
            .collect();
        Ok(Self {
            mass_kg,
            com_body_m,
            acceleration_map,
            caster_load_n: weight_n * b.caster_load_fraction,
            caster_coefficient: g.caster_rolling_resistance_coefficient,
            slip_speed_m_s: g.slip_speed_m_s,
            rolling_torque_full_nm: wheel_loads_n
                .iter()
                .map(|load_n| g.rolling_resistance_coefficient * load_n * radius_m)
                .collect(),
            rolling_scale_s: radius_m / g.slip_speed_m_s,
            inverse_slip_s_m: 1.0 / g.slip_speed_m_s,
            contacts,
            wheel_loads_n,
        })
    }

    /// Total mass, kg.
    pub fn mass_kg(&self) -> Scalar {
        self.mass_kg
    }

    /// Each wheel's static normal load, N, in wheel order (from the centre of mass,
    /// [`Params::wheel_normal_loads_n`]).
    pub fn wheel_loads_n(&self) -> &[Scalar] {
        &self.wheel_loads_n
    }

    /// Centre of mass of body and payload, body frame, m.
    pub fn com_body_m(&self) -> Vector2<Scalar> {
        self.com_body_m
    }

    /// Rolling-resistance torque on wheel `wheel` (index) turning at `speed_rad_s`, N·m
    /// (opposes the speed; 0 for an index past the last wheel).
    #[inline(always)]
    pub fn rolling_torque_nm(&self, wheel: usize, speed_rad_s: Scalar) -> Scalar {
        self.rolling_torque_of(self.rolling_torque_full_nm(wheel), speed_rad_s)
    }

    /// Ground loads for body twist `u` and wheel speeds `ω`: returns the wrench on the body at
    /// the origin, `(Fx N, Fy N, Mz N·m)`, and writes the torque on each wheel (N·m, positive
    /// along its speed) into `wheel_torques_nm` (one per wheel; extra entries are left alone).
    ///
    /// Sideways scrub of conventional wheels, friction of omni and mecanum rollers, caster
    /// resistance. Each wheel's slip rate `s` (sideways sliding, or the rollers' rolling speed)
    /// is linear in `(u, ω)`; the friction `F = μ·N·tanh(s/v_s)` opposes it, so by virtual power
    /// its generalised forces are `−F·∂s/∂u` on the body and `−F·∂s/∂ω_i` on wheel `i`, and its
    /// power is `−F·s ≤ 0` whatever `u` and `ω` are. With `v_i = G_i·u`,
    /// `G_i = [[1, 0, −y_i], [0, 1, x_i]]`:
    ///
    /// - roller: `v_i = r·ω_i·d + s·f` gives `s = f·G_i·u − r·(d·f)·ω_i`, hence a force `−F·f`
    ///   on the body at the contact point and a torque `+F·r·(d·f)` on the wheel. With `ω = J·u`
    ///   the torque reaches the body through `J_iᵀ` like the motor's, and the total is
    ///   `−F·(f·G_i − r·(d·f)·J_i)ᵀ`. For omni rollers `d ⊥ f` and the wheel term is zero; for
    ///   mecanum rollers at 45° it is not: leaving it out makes roller friction push the body
    ///   in turns (positive work) and counts half its loss when strafing.
    /// - conventional wheel: `s = f·G_i·u` with `f` sideways, `d·f = 0`: no wheel term.
    /// - casters: a force `−C·N_c·tanh(|v|/v_s)·v/|v|` at the origin, power `≤ 0`.
    #[inline(always)]
    pub fn ground_load_into(
        &self,
        kinematics: &Kinematics,
        twist_body: &Twist,
        wheel_speeds_rad_s: &[Scalar],
        wheel_torques_nm: &mut [Scalar],
    ) -> Twist {
        let mut wrench = Twist::zeros();
        for t in wheel_torques_nm.iter_mut().take(kinematics.wheel_count()) {
            *t = 0.0;
        }
        for c in &self.contacts {
            let (Some(&speed), Some(torque_nm)) = (
                wheel_speeds_rad_s.get(c.wheel),
                wheel_torques_nm.get_mut(c.wheel),
            ) else {
                continue;
            };
            let (on_body, on_wheel) = c.load(twist_body, speed, self.inverse_slip_s_m);
            wrench += on_body;
            *torque_nm = on_wheel;
        }
        self.add_caster_wrench(twist_body, &mut wrench);
        wrench
    }

    /// Wheel `wheel`'s ground contact ([`Contact::NONE`] for a wheel without friction).
    pub(crate) fn contact(&self, wheel: usize) -> Contact {
        self.contacts
            .iter()
            .find(|c| c.wheel == wheel)
            .copied()
            .unwrap_or(Contact::NONE)
    }

    /// `1 / v_s`, s/m: a contact's slip speed to its friction's tanh argument.
    #[inline(always)]
    pub(crate) fn inverse_slip_s_m(&self) -> Scalar {
        self.inverse_slip_s_m
    }

    /// Wheel `wheel`'s rolling torque at full slip, N·m (0 past the last wheel).
    pub(crate) fn rolling_torque_full_nm(&self, wheel: usize) -> Scalar {
        self.rolling_torque_full_nm
            .get(wheel)
            .copied()
            .unwrap_or(0.0)
    }

    /// Rolling-resistance torque of a wheel whose full-slip torque is `full_nm` turning at
    /// `speed_rad_s`, N·m (opposes the speed).
    #[inline(always)]
    pub(crate) fn rolling_torque_of(&self, full_nm: Scalar, speed_rad_s: Scalar) -> Scalar {
        full_nm * tanh(speed_rad_s * self.rolling_scale_s)
    }

    /// Add the casters' rolling resistance at body twist `twist_body` to `wrench`.
    #[inline(always)]
    pub(crate) fn add_caster_wrench(&self, twist_body: &Twist, wrench: &mut Twist) {
        if self.caster_load_n > 0.0 {
            let v = Vector2::new(twist_body.x, twist_body.y);
            let speed = v.norm();
            if speed > 0.0 {
                let magnitude = self.caster_coefficient
                    * self.caster_load_n
                    * tanh(speed / self.slip_speed_m_s);
                let force = -v * (magnitude / speed);
                *wrench += Twist::new(force.x, force.y, 0.0);
            }
        }
    }

    /// Generalised force of the ground on the twist `u` when the wheels follow it (`ω = J·u`):
    /// the body wrench of [`Self::ground_load_into`] plus its wheel torques through `Jᵀ`.
    /// Allocates; the simulator uses [`Self::ground_load_into`] with its own buffer.
    pub fn ground_wrench(&self, kinematics: &Kinematics, twist_body: &Twist) -> Twist {
        let speeds = kinematics.inverse(twist_body);
        let mut torques = vec![0.0; speeds.len()];
        let wrench = self.ground_load_into(kinematics, twist_body, &speeds, &mut torques);
        kinematics
            .inverse_rows()
            .iter()
            .zip(&torques)
            .fold(wrench, |acc, (row, t)| acc + row * *t)
    }

    /// Centripetal and Coriolis wrench `b(u)` of a centre of mass off the origin.
    #[inline(always)]
    pub fn bias_wrench(&self, twist_body: &Twist) -> Twist {
        let (vx, vy, w) = (twist_body.x, twist_body.y, twist_body.z);
        let (cx, cy) = (self.com_body_m.x, self.com_body_m.y);
        let m = self.mass_kg;
        // Velocity of the centre of mass; ω × v_com is the acceleration not in u̇.
        let (ux, uy) = (vx - w * cy, vy + w * cx);
        let (ax, ay) = (-w * uy, w * ux);
        Twist::new(m * ax, m * ay, m * (cx * ay - cy * ax))
    }

    /// Rate of change of the twist for a generalised force (body wrench at the origin).
    #[inline(always)]
    pub fn acceleration(&self, generalised_force: &Twist) -> Twist {
        self.acceleration_map * generalised_force
    }
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    use super::*;
    use crate::params::BUILTIN_NAMES;

    fn body(name: &str) -> (Params, Kinematics, Body) {
        let p = Params::builtin(name).unwrap();
        let k = Kinematics::new(&p).unwrap();
        let b = Body::new(&p, &k).unwrap();
        (p, k, b)
    }

    #[test]
    fn a_push_accelerates_body_and_wheels() {
        // diff2 pushed forward by 1 N: ẍ = 1 / (m + 2·I_w/r²).
        let (p, _, b) = body("diff2");
        let a = b.acceleration(&Twist::new(1.0, 0.0, 0.0));
        let i_w = p.wheel.inertia_kg_m2 + p.motor.reflected_inertia_kg_m2;
        let r = p.wheel.radius_m;
        assert_relative_eq!(a.x, 1.0 / (4.3 + 2.0 * i_w / (r * r)), max_relative = 1e-12);
        assert_eq!(a.y, 0.0);
        assert_relative_eq!(a.z, 0.0, epsilon = 1e-15);
    }

    #[test]
    fn skid_steer_scrubs_only_when_turning() {
        let (p, k, b) = body("diff4");
        let straight = Twist::new(0.2, 0.0, 0.0);
        let w = b.ground_wrench(&k, &straight);
        assert!(w.norm() < 1e-12, "{w:?}");
        let turn = Twist::new(0.0, 0.0, 1.0);
        let w = b.ground_wrench(&k, &turn);
        // Each wheel slides sideways at wz·x = ±0.1 m/s: full friction μ·N at arm 0.1 m, 4 wheels.
        let load = p.wheel_normal_load_n();
        let mu = p.ground.lateral_friction_coefficient;
        let expected = -4.0 * mu * load * 0.1 * (0.1f64 / 0.02).tanh();
        assert_relative_eq!(w.z, expected, max_relative = 1e-12);
        assert_relative_eq!(w.x, 0.0, epsilon = 1e-12);
        assert_relative_eq!(w.y, 0.0, epsilon = 1e-12);
    }

    #[test]
    fn mecanum_rollers_are_still_when_driving_straight_and_roll_when_strafing() {
        let (_, k, b) = body("mecanum4");
        let straight = Twist::new(0.2, 0.0, 0.0);
        assert_relative_eq!(b.ground_wrench(&k, &straight).norm(), 0.0, epsilon = 1e-12);
        let strafe = Twist::new(0.0, 0.2, 0.0);
        let w = b.ground_wrench(&k, &strafe);
        assert!(w.y < 0.0, "roller friction should resist the strafe: {w:?}");
    }

    #[test]
    fn mecanum_turn_is_resisted_by_the_rollers_own_rolling_speed() {
        // M1 at (0.10, 0.15), f = (1, 1)/√2, turning at wz = 1 rad/s: v = (−0.15, 0.10),
        // r·ω1 = −k·wz = −0.25 m/s (k = 0.25 m). s = f·v − r·ω1·(d·f) = (−0.05 + 0.25)/√2, the
        // same on every wheel by symmetry, and ∂s/∂wz = s/wz. The generalised yaw force is
        // −4·c·N·tanh(s/v_s)·∂s/∂wz, power −4·c·N·tanh(s/v_s)·s. (Without the wheel's reaction
        // it was +4·c·N·tanh(s/v_s)·0.05/√2: the rollers pushed the turn along.)
        let (p, k, b) = body("mecanum4");
        let s = 0.2 / std::f64::consts::SQRT_2;
        let n = p.wheel_normal_load_n();
        let w = b.ground_wrench(&k, &Twist::new(0.0, 0.0, 1.0));
        let c = p.ground.roller_friction_coefficient;
        let expected = -4.0 * c * n * (s / 0.02).tanh() * s;
        assert_relative_eq!(w.z, expected, max_relative = 1e-12);
        assert_relative_eq!(w.x, 0.0, epsilon = 1e-12);
        assert_relative_eq!(w.y, 0.0, epsilon = 1e-12);
    }

    #[test]
    fn mecanum_strafe_loses_the_full_roller_power() {
        // Strafing at vy: each roller rolls at s = √2·vy (the hub moves vy sideways, the wheel
        // turns back at r·ω = ∓vy, both along f). Power −4·c·N·tanh(s/v_s)·s.
        let (p, k, b) = body("mecanum4");
        let vy = 0.2;
        let s = std::f64::consts::SQRT_2 * vy;
        let w = b.ground_wrench(&k, &Twist::new(0.0, vy, 0.0));
        let c = p.ground.roller_friction_coefficient;
        let expected_w = -4.0 * c * p.wheel_normal_load_n() * (s / 0.02).tanh() * s;
        assert_relative_eq!(w.y * vy, expected_w, max_relative = 1e-12);
    }

    /// Power of all ground friction (scrub, rollers, casters, rolling resistance) at twist `u`
    /// and wheel speeds `ω`, which need not follow `u`: `W·u + Σ τ_i·ω_i`.
    fn friction_power_w(k: &Kinematics, b: &Body, twist: &Twist, speeds: &[f64]) -> f64 {
        let mut torques = vec![0.0; speeds.len()];
        let wrench = b.ground_load_into(k, twist, speeds, &mut torques);
        wrench.dot(twist)
            + torques
                .iter()
                .zip(speeds)
                .enumerate()
                .map(|(i, (t, w))| (t - b.rolling_torque_nm(i, *w)) * w)
                .sum::<f64>()
    }

    proptest! {
        #[test]
        fn ground_friction_never_adds_power(
            vx in -1.0..1.0f64, vy in -1.0..1.0f64, wz in -4.0..4.0f64,
            speeds in proptest::collection::vec(-30.0..30.0f64, 4),
            follow in proptest::bool::ANY,
        ) {
            for name in BUILTIN_NAMES {
                let (_, k, b) = body(name);
                let twist = Twist::new(vx, vy, wz);
                // Wheels following the body (as the simulator runs them) or turning freely.
                let speeds = if follow { k.inverse(&twist) } else { speeds[..k.wheel_count()].to_vec() };
                let power = friction_power_w(&k, &b, &twist, &speeds);
                prop_assert!(power <= 1e-12, "{name}: {power} W at {twist:?}, {speeds:?}");
                if follow {
                    // The generalised force on u alone has the same power when ω = J·u.
                    let rolling: f64 = speeds
                        .iter()
                        .enumerate()
                        .map(|(i, w)| b.rolling_torque_nm(i, *w) * w)
                        .sum();
                    let via_u = b.ground_wrench(&k, &twist).dot(&twist) - rolling;
                    prop_assert!((via_u - power).abs() < 1e-9 * (1.0 + power.abs()));
                }
            }
        }
    }

    #[test]
    fn an_offset_mass_feels_centrifugal_force() {
        let mut p = Params::builtin("omni3").unwrap();
        p.payload.x_m = 0.1;
        let k = Kinematics::new(&p).unwrap();
        let b = Body::new(&p, &k).unwrap();
        let w = 2.0;
        let bias = b.bias_wrench(&Twist::new(0.0, 0.0, w));
        // Centripetal acceleration −ω²·cx along x needs force m·(−ω²·cx).
        assert_relative_eq!(
            bias.x,
            -b.mass_kg() * w * w * b.com_body_m().x,
            max_relative = 1e-12
        );
    }
}
