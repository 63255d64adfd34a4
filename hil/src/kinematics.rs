//! Kinematics of wheeled bases from each wheel's geometry.
//!
//! Body twist `twist_body = (vx m/s, vy m/s, wz rad/s)` in the body frame (x forward, y left,
//! z up, yaw counter-clockwise positive). Wheel `i` sits at `(x_i, y_i)` and drives along
//! `d_i = (cos θ_i, sin θ_i)`. Its contact point moves at
//! `v_i = (vx − wz·y_i, vy + wz·x_i)`. A wheel can only supply the component of `v_i` that its
//! free directions do not absorb: for rollers whose free-rolling direction is `f_i` (90° from
//! `d_i` for omni wheels, the roller angle for mecanum wheels) take `e_i ⊥ f_i`; for a
//! conventional wheel `e_i = d_i`. Then
//!
//! `ω_i = (e_i · v_i) / (r · (d_i · e_i))`,
//!
//! one row of the inverse Jacobian `J` (n×3). The forward map is `J⁺`, the pseudo-inverse
//! (the inverse when n = 3). Differential bases (all wheels conventional, along x) have no vy
//! column: their forward map returns vy = 0, i.e. it projects a twist on what they can do.

use nalgebra::{DMatrix, Vector2, Vector3};

use crate::params::{Params, WheelKind};
use crate::{HilError, Result, Scalar};

/// A body twist `(vx m/s, vy m/s, wz rad/s)` in the body frame.
pub type Twist = Vector3<Scalar>;

/// Whether the base can move in every planar direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mobility {
    /// vx, vy and wz independently (omni, mecanum).
    Holonomic,
    /// vx and wz only; vy = 0 (differential and skid-steer).
    Differential,
}

/// One wheel's geometry, resolved from its mounting.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelGeometry {
    /// Contact point in the body frame, m.
    pub position_body_m: Vector2<Scalar>,
    /// Unit drive direction in the body frame.
    pub drive_body: Vector2<Scalar>,
    /// Unit free-rolling direction of the rollers, or the sideways direction of a conventional
    /// wheel (along which it slides rather than rolls).
    pub free_body: Vector2<Scalar>,
    /// The wheel's kind.
    pub kind: WheelKind,
}

impl WheelGeometry {
    /// Velocity of the contact point for a body twist, body frame, m/s.
    #[inline]
    pub fn contact_velocity_m_s(&self, twist_body: &Twist) -> Vector2<Scalar> {
        let p = self.position_body_m;
        Vector2::new(
            twist_body.x - twist_body.z * p.y,
            twist_body.y + twist_body.z * p.x,
        )
    }
}

/// Inverse and forward kinematics of one configuration.
#[derive(Debug, Clone)]
pub struct Kinematics {
    wheels: Vec<WheelGeometry>,
    /// Rows of the inverse Jacobian: wheel speed (rad/s) = row · twist.
    inverse_rows: Vec<Twist>,
    /// Columns of the forward map: twist = Σ column_i · ω_i.
    forward_columns: Vec<Twist>,
    mobility: Mobility,
    radius_m: Scalar,
}

impl Kinematics {
    /// Build from a configuration's wheel mountings; checks the rank the mobility needs.
    pub fn new(params: &Params) -> Result<Self> {
        let radius_m = params.wheel.radius_m;
        let all_conventional = params
            .wheels
            .iter()
            .all(|w| w.kind == WheelKind::Conventional);
        let mobility = if all_conventional {
            Mobility::Differential
        } else {
            Mobility::Holonomic
        };
        let mut wheels = Vec::with_capacity(params.wheels.len());
        for mount in &params.wheels {
            let theta = mount.drive_angle_deg.to_radians();
            let drive_body = Vector2::new(theta.cos(), theta.sin());
            let free_angle = match mount.kind {
                WheelKind::Conventional | WheelKind::Omni => std::f64::consts::FRAC_PI_2,
                WheelKind::Mecanum => mount.roller_angle_deg.unwrap_or(45.0).to_radians(),
            };
            let free_body = Vector2::new((theta + free_angle).cos(), (theta + free_angle).sin());
            if mount.kind == WheelKind::Conventional && drive_body.y.abs() > 1e-9 {
                return Err(HilError::WheelNotAlongX {
                    configuration: params.name.clone(),
                    wheel: mount.name.clone(),
                    angle_deg: mount.drive_angle_deg,
                });
            }
            wheels.push(WheelGeometry {
                position_body_m: Vector2::new(mount.x_m, mount.y_m),
                drive_body,
                free_body,
                kind: mount.kind,
            });
        }
        let inverse_rows: Vec<Twist> = wheels.iter().map(|w| inverse_row(w, radius_m)).collect();
        let n = inverse_rows.len();
        let jacobian = DMatrix::from_fn(n, 3, |i, j| inverse_rows[i][j]);
        let svd = jacobian.clone().svd(true, true);
        let max_sv = svd.singular_values.max();
        let tol = max_sv * 1e-9;
        let rank = svd.singular_values.iter().filter(|s| **s > tol).count();
        let needed = match mobility {
            Mobility::Holonomic => 3,
            Mobility::Differential => 2,
        };
        if rank < needed {
            return Err(HilError::Kinematics {
                configuration: params.name.clone(),
                rank,
                needed,
                why: "wheels are placed or aimed so that some body motion moves none of them"
                    .into(),
            });
        }
        let forward = svd
            .pseudo_inverse(tol)
            .map_err(|why| HilError::Kinematics {
                configuration: params.name.clone(),
                rank,
                needed,
                why: why.to_owned(),
            })?;
        let forward_columns = (0..n)
            .map(|i| Twist::new(forward[(0, i)], forward[(1, i)], forward[(2, i)]))
            .collect();
        Ok(Self {
            wheels,
            inverse_rows,
            forward_columns,
            mobility,
            radius_m,
        })
    }

    /// Number of wheels.
    pub fn wheel_count(&self) -> usize {
        self.wheels.len()
    }

    /// Holonomic or differential.
    pub fn mobility(&self) -> Mobility {
        self.mobility
    }

    /// Wheel radius, m.
    pub fn radius_m(&self) -> Scalar {
        self.radius_m
    }

    /// Each wheel's resolved geometry, in wheel order.
    pub fn wheels(&self) -> &[WheelGeometry] {
        &self.wheels
    }

    /// Rows of the inverse Jacobian `J` (wheel speed rad/s per unit of vx, vy, wz).
    #[inline]
    pub fn inverse_rows(&self) -> &[Twist] {
        &self.inverse_rows
    }

    /// The inverse Jacobian as a matrix (n × 3).
    pub fn jacobian(&self) -> DMatrix<Scalar> {
        DMatrix::from_fn(self.inverse_rows.len(), 3, |i, j| self.inverse_rows[i][j])
    }

    /// Inverse kinematics into a caller's buffer (no allocation): wheel speeds, rad/s.
    /// `wheel_speeds_rad_s` must hold [`Self::wheel_count`] values; extra entries are left alone.
    #[inline(always)]
    pub fn inverse_into(&self, twist_body: &Twist, wheel_speeds_rad_s: &mut [Scalar]) {
        for (out, row) in wheel_speeds_rad_s.iter_mut().zip(&self.inverse_rows) {
            *out = row.dot(twist_body);
        }
    }

    /// Inverse kinematics: body twist → wheel speeds, rad/s.
    pub fn inverse(&self, twist_body: &Twist) -> Vec<Scalar> {
        let mut speeds = vec![0.0; self.wheel_count()];
        self.inverse_into(twist_body, &mut speeds);
        speeds
    }

    /// Forward kinematics: wheel speeds (rad/s) → body twist, the least-squares fit when the
    /// wheels over-determine it. Extra or missing speeds are ignored / taken as zero.
    pub fn forward(&self, wheel_speeds_rad_s: &[Scalar]) -> Twist {
        self.forward_columns
            .iter()
            .zip(wheel_speeds_rad_s)
            .fold(Twist::zeros(), |acc, (col, w)| acc + col * *w)
    }

    /// The part of a twist this base can follow: vy removed for differential bases.
    pub fn feasible(&self, twist_body: &Twist) -> Twist {
        match self.mobility {
            Mobility::Holonomic => *twist_body,
            Mobility::Differential => Twist::new(twist_body.x, 0.0, twist_body.z),
        }
    }
}

fn inverse_row(wheel: &WheelGeometry, radius_m: Scalar) -> Twist {
    let e = match wheel.kind {
        WheelKind::Conventional => wheel.drive_body,
        WheelKind::Omni | WheelKind::Mecanum => Vector2::new(wheel.free_body.y, -wheel.free_body.x),
    };
    let scale = 1.0 / (radius_m * wheel.drive_body.dot(&e));
    let p = wheel.position_body_m;
    // e · (vx − wz·y, vy + wz·x) = e_x·vx + e_y·vy + (e_y·x − e_x·y)·wz
    Twist::new(e.x, e.y, e.y * p.x - e.x * p.y) * scale
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    use super::*;
    use crate::params::BUILTIN_NAMES;

    struct WheelMountForTest;

    impl WheelMountForTest {
        /// A copy of `template` at `at_deg` around the centre, `distance_m` out, driving at `drive_deg`.
        fn mount(
            template: &crate::params::WheelMount,
            i: usize,
            at_deg: f64,
            distance_m: f64,
            drive_deg: f64,
        ) -> crate::params::WheelMount {
            let mut w = template.clone();
            w.name = format!("M{}", i + 1);
            w.x_m = distance_m * at_deg.to_radians().cos();
            w.y_m = distance_m * at_deg.to_radians().sin();
            w.drive_angle_deg = drive_deg;
            w
        }
    }

    fn kin(name: &str) -> (Params, Kinematics) {
        let p = Params::builtin(name).unwrap();
        let k = Kinematics::new(&p).unwrap();
        (p, k)
    }

    #[test]
    fn diff2_matches_the_textbook_formula() {
        let (p, k) = kin("diff2");
        let (r, track) = (p.wheel.radius_m, 0.30);
        let (v, w) = (0.3, 0.8);
        let speeds = k.inverse(&Twist::new(v, 0.0, w));
        assert_relative_eq!(speeds[0], (v - w * track / 2.0) / r, epsilon = 1e-12); // left
        assert_relative_eq!(speeds[1], (v + w * track / 2.0) / r, epsilon = 1e-12); // right
        let (wl, wr) = (2.0, 5.0);
        let twist = k.forward(&[wl, wr]);
        assert_relative_eq!(twist.x, r * (wr + wl) / 2.0, epsilon = 1e-12);
        assert_relative_eq!(twist.y, 0.0, epsilon = 1e-12);
        assert_relative_eq!(twist.z, r * (wr - wl) / track, epsilon = 1e-12);
    }

    #[test]
    fn diff4_sides_turn_alike() {
        let (_, k) = kin("diff4");
        let s = k.inverse(&Twist::new(0.2, 0.0, 1.0));
        assert_relative_eq!(s[0], s[2], epsilon = 1e-12);
        assert_relative_eq!(s[1], s[3], epsilon = 1e-12);
        assert_relative_eq!(s[0], (0.2 - 0.15) / 0.05, epsilon = 1e-12);
    }

    #[test]
    fn mecanum_matches_the_source_formula() {
        // thesis-rig.md: ω1 = (vx−vy−kω)/r, ω2 = (vx+vy+kω)/r, ω3 = (vx+vy−kω)/r,
        // ω4 = (vx−vy+kω)/r with k = (Lx+Ly)/2 and Lx, Ly the full wheel spacings.
        let (p, k) = kin("mecanum4");
        let r = p.wheel.radius_m;
        let kk = (0.20 + 0.30) / 2.0;
        let (vx, vy, w) = (0.3, -0.2, 0.7);
        let s = k.inverse(&Twist::new(vx, vy, w));
        assert_relative_eq!(s[0], (vx - vy - kk * w) / r, epsilon = 1e-12);
        assert_relative_eq!(s[1], (vx + vy + kk * w) / r, epsilon = 1e-12);
        assert_relative_eq!(s[2], (vx + vy - kk * w) / r, epsilon = 1e-12);
        assert_relative_eq!(s[3], (vx - vy + kk * w) / r, epsilon = 1e-12);
        // And the forward map of the source: vx = r/4 Σω, vy = r/4 (−ω1+ω2+ω3−ω4),
        // wz = r/(2(Lx+Ly)) (−ω1+ω2−ω3+ω4).
        let om = [1.0, 2.0, -3.0, 4.5];
        let t = k.forward(&om);
        assert_relative_eq!(
            t.x,
            r / 4.0 * (om[0] + om[1] + om[2] + om[3]),
            epsilon = 1e-12
        );
        assert_relative_eq!(
            t.y,
            r / 4.0 * (-om[0] + om[1] + om[2] - om[3]),
            epsilon = 1e-12
        );
        assert_relative_eq!(
            t.z,
            r / (2.0 * 0.5) * (-om[0] + om[1] - om[2] + om[3]),
            epsilon = 1e-12
        );
    }

    #[test]
    fn omni3_rows_are_tangential() {
        // Wheel at angle α and distance D, driving at α + 90°: ω = (−sin α·vx + cos α·vy + D·wz)/r.
        let (p, k) = kin("omni3");
        let r = p.wheel.radius_m;
        let twist = Twist::new(0.25, 0.1, -0.6);
        let speeds = k.inverse(&twist);
        for (mount, speed) in p.wheels.iter().zip(speeds) {
            let alpha = mount.y_m.atan2(mount.x_m);
            let d = mount.x_m.hypot(mount.y_m);
            let expected = (-alpha.sin() * twist.x + alpha.cos() * twist.y + d * twist.z) / r;
            assert_relative_eq!(speed, expected, epsilon = 1e-7);
        }
        // Driving straight ahead: the rear wheel (M2) does not turn; M1 and M3 turn opposite.
        let s = k.inverse(&Twist::new(0.2, 0.0, 0.0));
        assert_relative_eq!(s[1], 0.0, epsilon = 1e-12);
        assert_relative_eq!(s[0], -s[2], epsilon = 1e-9);
    }

    #[test]
    fn omni4_pure_rotation_turns_all_wheels_alike() {
        let (p, k) = kin("omni4");
        let s = k.inverse(&Twist::new(0.0, 0.0, 1.0));
        let d = p.wheels[0].x_m.hypot(p.wheels[0].y_m);
        for speed in s {
            assert_relative_eq!(speed, d / p.wheel.radius_m, epsilon = 1e-9);
        }
    }

    #[test]
    fn a_sideways_conventional_wheel_is_rejected() {
        let mut p = Params::builtin("diff2").unwrap();
        p.wheels[0].drive_angle_deg = 30.0;
        assert!(matches!(
            Kinematics::new(&p),
            Err(HilError::WheelNotAlongX { .. })
        ));
    }

    #[test]
    fn collinear_omni_wheels_are_rejected() {
        let mut p = Params::builtin("omni3").unwrap();
        for w in &mut p.wheels {
            w.drive_angle_deg = 0.0;
        }
        assert!(matches!(
            Kinematics::new(&p),
            Err(HilError::Kinematics {
                rank: 2,
                needed: 3,
                ..
            })
        ));
    }

    proptest! {
        #[test]
        fn forward_inverts_inverse(vx in -1.0..1.0f64, vy in -1.0..1.0f64, wz in -3.0..3.0f64) {
            for name in BUILTIN_NAMES {
                let (_, k) = kin(name);
                let twist = k.feasible(&Twist::new(vx, vy, wz));
                let back = k.forward(&k.inverse(&twist));
                prop_assert!((back - twist).norm() < 1e-9, "{name}: {twist:?} -> {back:?}");
            }
        }

        #[test]
        fn forward_inverts_inverse_for_any_holonomic_geometry(
            angles in proptest::collection::vec((0.0..360.0f64, 0.05..0.4f64, 0.0..360.0f64), 3..=6),
            mecanum in proptest::bool::ANY,
            vx in -1.0..1.0f64, vy in -1.0..1.0f64, wz in -3.0..3.0f64,
        ) {
            let mut p = Params::builtin(if mecanum { "mecanum4" } else { "omni4" }).unwrap();
            let template = p.wheels[0].clone();
            p.wheels = angles
                .iter()
                .enumerate()
                .map(|(i, &(at_deg, distance_m, drive_deg))| WheelMountForTest::mount(&template, i, at_deg, distance_m, drive_deg))
                .collect();
            // Random placements can be degenerate; those must be refused, the rest must invert.
            if let Ok(k) = Kinematics::new(&p) {
                let sv = k.jacobian().singular_values();
                prop_assume!(sv.max() / sv.min() < 1e6, "ill-conditioned placement");
                let twist = Twist::new(vx, vy, wz);
                let back = k.forward(&k.inverse(&twist));
                prop_assert!((back - twist).norm() < 1e-6 * (1.0 + twist.norm()), "{twist:?} -> {back:?}");
            }
        }

        #[test]
        fn differential_forward_drops_vy(vx in -1.0..1.0f64, vy in -1.0..1.0f64, wz in -3.0..3.0f64) {
            for name in ["diff2", "diff4"] {
                let (_, k) = kin(name);
                let back = k.forward(&k.inverse(&Twist::new(vx, vy, wz)));
                prop_assert!((back - Twist::new(vx, 0.0, wz)).norm() < 1e-9);
            }
        }
    }
}
