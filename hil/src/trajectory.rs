//! Trajectories: timed body twists, open loop, as the source rig replayed them.
//!
//! A trajectory is a list of moves, each a constant body twist held for a time. The simulator
//! passes the set-point through a [`RateLimiter`] (linear and yaw acceleration limits). A move
//! that ends at rest covers exactly `twist × duration` under the limiter (the ramp up and down
//! lose and regain the same distance), so a 1 m straight at 0.2 m/s is a 5 s move.

use std::f64::consts::FRAC_PI_2;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::kinematics::{Mobility, Twist};
use crate::params::{Params, TrajectoryParams};
use crate::{HilError, Result, Scalar};

/// What a move does, for reporting currents per kind of motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    /// At rest.
    Stop,
    /// Translation only (forward, reverse or strafe).
    Straight,
    /// Rotation on the spot.
    Turn,
    /// Translation and rotation together.
    Arc,
}

impl Motion {
    /// Classify a twist.
    pub fn of(twist_body: &Twist) -> Self {
        let moving = twist_body.x.hypot(twist_body.y) > 1e-9;
        let turning = twist_body.z.abs() > 1e-9;
        match (moving, turning) {
            (false, false) => Motion::Stop,
            (true, false) => Motion::Straight,
            (false, true) => Motion::Turn,
            (true, true) => Motion::Arc,
        }
    }
}

/// What kind of motion a move is: the segment kinds the source reported (straight, strafe,
/// reverse, turn), as the HIL recording's `hil.move.i` metadata and the fit name them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MoveKind {
    /// Forward.
    Straight,
    /// Backwards.
    Reverse,
    /// Sideways (holonomic configurations).
    Strafe,
    /// Rotation on the spot.
    Turn,
    /// Translation and rotation together.
    Arc,
}

impl MoveKind {
    /// The kind of a body twist.
    pub fn of(twist_body: &Twist) -> MoveKind {
        let turning = twist_body.z.abs() > 1e-9;
        let (vx, vy) = (twist_body.x, twist_body.y);
        let moving = vx.hypot(vy) > 1e-9;
        match (moving, turning) {
            (true, true) => MoveKind::Arc,
            (false, _) => MoveKind::Turn,
            (true, false) if vy.abs() > vx.abs() => MoveKind::Strafe,
            (true, false) if vx < 0.0 => MoveKind::Reverse,
            _ => MoveKind::Straight,
        }
    }

    /// Its name in reports and events.
    pub fn name(self) -> &'static str {
        match self {
            MoveKind::Straight => "straight",
            MoveKind::Reverse => "reverse",
            MoveKind::Strafe => "strafe",
            MoveKind::Turn => "turn",
            MoveKind::Arc => "arc",
        }
    }
}

impl std::str::FromStr for MoveKind {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Ok(match s {
            "straight" => MoveKind::Straight,
            "reverse" => MoveKind::Reverse,
            "strafe" => MoveKind::Strafe,
            "turn" => MoveKind::Turn,
            "arc" => MoveKind::Arc,
            other => {
                return Err(format!(
                    "`{other}` is not a segment kind (straight, reverse, strafe, turn, arc)"
                ))
            }
        })
    }
}

/// One constant set-point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    /// Start, s.
    pub start_s: Scalar,
    /// Duration, s.
    pub duration_s: Scalar,
    /// Body twist held.
    pub twist_body: Twist,
}

/// A path as timed set-points and the acceleration limits to follow them with.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Name, e.g. `square`.
    pub name: String,
    /// The moves, in time order, not overlapping.
    pub moves: Vec<Move>,
    /// Linear acceleration limit per axis, m/s².
    pub acceleration_m_s2: Scalar,
    /// Yaw acceleration limit, rad/s².
    pub yaw_acceleration_rad_s2: Scalar,
    /// Total time to simulate, s (after the last move ends, the robot settles).
    pub duration_s: Scalar,
}

impl Move {
    /// The segment kind of this move.
    pub fn kind(&self) -> MoveKind {
        MoveKind::of(&self.twist_body)
    }
}

/// Names of the built-in paths, for messages.
pub const BUILTIN_PATHS: [&str; 3] = ["square", "square-turns", "square-strafe"];

impl Trajectory {
    /// The source's 1 m square for this configuration: for the differential ones four straights
    /// and three 90° turns on the spot ([`Self::square_turns`]); for the holonomic ones no turn,
    /// forward, sideways, backwards and sideways back, heading kept ([`Self::square_strafe`]),
    /// as the source drove them (thesis §6.3.1.3–6.3.1.5).
    pub fn square(params: &Params) -> Self {
        let p = &params.trajectory;
        match params.mobility() {
            Mobility::Differential => Self::square_turns(p).named("square"),
            Mobility::Holonomic => Self::square_strafe(p).named("square"),
        }
    }

    /// The 1 m square with turns: four straights and three 90° CCW turns on the spot.
    pub fn square_turns(p: &TrajectoryParams) -> Self {
        let straight = Twist::new(p.speed_m_s, 0.0, 0.0);
        let turn = Twist::new(0.0, 0.0, p.yaw_rate_rad_s);
        let straight_s = p.side_m / p.speed_m_s;
        let turn_s = FRAC_PI_2 / p.yaw_rate_rad_s;
        let mut steps = Vec::new();
        for k in 0..4 {
            if k > 0 {
                steps.push((turn, turn_s));
            }
            steps.push((straight, straight_s));
        }
        Self::from_steps("square-turns", &steps, p)
    }

    /// The holonomic square: forward, strafe left, reverse, strafe right, heading fixed.
    pub fn square_strafe(p: &TrajectoryParams) -> Self {
        let s = p.speed_m_s;
        let side_s = p.side_m / s;
        let steps = [
            (Twist::new(s, 0.0, 0.0), side_s),
            (Twist::new(0.0, s, 0.0), side_s),
            (Twist::new(-s, 0.0, 0.0), side_s),
            (Twist::new(0.0, -s, 0.0), side_s),
        ];
        Self::from_steps("square-strafe", &steps, p)
    }

    fn named(mut self, name: &str) -> Self {
        self.name = name.to_owned();
        self
    }

    /// Moves separated by stops of `pause_s`, starting after one pause.
    fn from_steps(name: &str, steps: &[(Twist, Scalar)], p: &TrajectoryParams) -> Self {
        let mut t = p.pause_s;
        let mut moves = Vec::with_capacity(steps.len());
        for &(twist_body, duration_s) in steps {
            moves.push(Move {
                start_s: t,
                duration_s,
                twist_body,
            });
            t += duration_s + p.pause_s;
        }
        Self {
            name: name.to_owned(),
            moves,
            acceleration_m_s2: p.acceleration_m_s2,
            yaw_acceleration_rad_s2: p.yaw_acceleration_rad_s2,
            duration_s: t + p.settle_s,
        }
    }

    /// A built-in path by name ([`BUILTIN_PATHS`]: `square` as [`Self::square`] makes it for
    /// `params`' configuration, `square-turns`, `square-strafe`) or a CSV file (see
    /// [`Self::from_csv`]).
    pub fn load(name_or_path: &str, params: &Params) -> Result<Self> {
        let p = &params.trajectory;
        match name_or_path {
            "square" => Ok(Self::square(params)),
            "square-turns" => Ok(Self::square_turns(p)),
            "square-strafe" => Ok(Self::square_strafe(p)),
            path => {
                let path = Path::new(path);
                let text = std::fs::read_to_string(path).map_err(|source| HilError::Io {
                    path: path.to_owned(),
                    source,
                })?;
                Self::from_csv(&text, path, p)
            }
        }
    }

    /// A user path from CSV text. The header decides the kind:
    /// - `t_s,vx_m_s,vy_m_s,wz_rad_s`: timed body twists; each row's twist holds until the
    ///   next row's time; the last row's time ends the path (its twist is not used).
    /// - `t_s,x_m,y_m,yaw_rad`: timed waypoints in the world frame; between two waypoints the
    ///   body follows the constant twist that joins them (a straight line or a circular arc).
    ///
    /// Blank lines and lines starting with `#` are skipped. Acceleration limits and the settle
    /// time come from `p`.
    pub fn from_csv(text: &str, path: &Path, p: &TrajectoryParams) -> Result<Self> {
        let err = |line: usize, message: String| HilError::PathFile {
            path: path.to_owned(),
            line,
            message,
        };
        let mut rows = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let (header_line, header) = rows
            .next()
            .ok_or_else(|| err(1, "empty path file".into()))?;
        let columns: Vec<&str> = header.split(',').map(str::trim).collect();
        let waypoints = match columns.as_slice() {
            ["t_s", "vx_m_s", "vy_m_s", "wz_rad_s"] => false,
            ["t_s", "x_m", "y_m", "yaw_rad"] => true,
            _ => {
                return Err(err(
                    header_line,
                    format!("header `{header}`: expected `t_s,vx_m_s,vy_m_s,wz_rad_s` or `t_s,x_m,y_m,yaw_rad`"),
                ))
            }
        };
        let mut values: Vec<(usize, [Scalar; 4])> = Vec::new();
        for (line, row) in rows {
            let fields: Vec<&str> = row.split(',').map(str::trim).collect();
            if fields.len() != 4 {
                return Err(err(line, format!("{} fields, expected 4", fields.len())));
            }
            let mut v = [0.0; 4];
            for (slot, field) in v.iter_mut().zip(&fields) {
                *slot = field
                    .parse::<Scalar>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| err(line, format!("`{field}` is not a finite number")))?;
            }
            if let Some((_, previous)) = values.last() {
                if v[0] <= previous[0] {
                    return Err(err(
                        line,
                        format!("time {} s does not follow {} s", v[0], previous[0]),
                    ));
                }
            }
            values.push((line, v));
        }
        if values.len() < 2 {
            return Err(err(
                header_line,
                format!("{} rows; a path needs at least 2", values.len()),
            ));
        }
        if values[0].1[0] < 0.0 {
            return Err(err(
                values[0].0,
                format!("time {} s is negative", values[0].1[0]),
            ));
        }
        let moves = values
            .windows(2)
            .map(|w| {
                let (a, b) = (w[0].1, w[1].1);
                let duration_s = b[0] - a[0];
                let twist_body = if waypoints {
                    twist_between([a[1], a[2], a[3]], [b[1], b[2], b[3]], duration_s)
                } else {
                    Twist::new(a[1], a[2], a[3])
                };
                Move {
                    start_s: a[0],
                    duration_s,
                    twist_body,
                }
            })
            .collect();
        let end_s = values[values.len() - 1].1[0];
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "path".into());
        Ok(Self {
            name,
            moves,
            acceleration_m_s2: p.acceleration_m_s2,
            yaw_acceleration_rad_s2: p.yaw_acceleration_rad_s2,
            duration_s: end_s + p.settle_s,
        })
    }

    /// The set-point at time `t_s` (zero between and after moves). A binary search over the
    /// moves' starts, so a path file of thousands of rows costs the step a few comparisons;
    /// it relies on the moves being in time order ([`Self::check_order`]).
    pub fn setpoint(&self, t_s: Scalar) -> Twist {
        // The last move that has started; back-to-back moves hand over at the next start.
        let started = self.moves.partition_point(|m| m.start_s <= t_s);
        match started.checked_sub(1).map(|i| &self.moves[i]) {
            Some(m) if t_s < m.start_s + m.duration_s => m.twist_body,
            _ => Twist::zeros(),
        }
    }

    /// [`Self::setpoint`] for times that never decrease: `started` holds the number of moves
    /// started by the previous call (0 before the first) and is advanced past the moves started
    /// by `t_s`, so a run walks the moves once instead of searching them every step. The same
    /// set-point as [`Self::setpoint`] for the same `t_s`.
    #[inline]
    pub fn setpoint_walking(&self, t_s: Scalar, started: &mut usize) -> Twist {
        while self.moves.get(*started).is_some_and(|m| m.start_s <= t_s) {
            *started += 1;
        }
        match started.checked_sub(1).map(|i| &self.moves[i]) {
            Some(m) if t_s < m.start_s + m.duration_s => m.twist_body,
            _ => Twist::zeros(),
        }
    }

    /// Check that the moves are in time order and do not overlap, as [`Self::setpoint`] needs.
    /// Rounding is allowed for: `start + (next − start)` may pass `next` by an ulp.
    pub fn check_order(&self) -> Result<()> {
        for (index, pair) in self.moves.windows(2).enumerate() {
            let (previous, next) = (&pair[0], &pair[1]);
            let previous_end_s = previous.start_s + previous.duration_s;
            let slack_s = 1e-9 * previous_end_s.abs().max(1.0);
            // Written so that NaN times are refused too.
            let in_order = next.start_s >= previous_end_s - slack_s;
            if !in_order {
                return Err(HilError::MovesOutOfOrder {
                    path: self.name.clone(),
                    index: index + 1,
                    start_s: next.start_s,
                    previous_end_s,
                });
            }
        }
        Ok(())
    }
}

/// The constant body twist that takes pose `a` to pose `b` (world `x m, y m, yaw rad`) in
/// `duration_s`: the SE(2) logarithm of `a⁻¹·b`, divided by the time.
pub fn twist_between(a: [Scalar; 3], b: [Scalar; 3], duration_s: Scalar) -> Twist {
    let (dx_w, dy_w) = (b[0] - a[0], b[1] - a[1]);
    let (s, c) = a[2].sin_cos();
    // The displacement in a's body frame.
    let (dx, dy) = (c * dx_w + s * dy_w, -s * dx_w + c * dy_w);
    let dtheta = wrap_angle(b[2] - a[2]);
    // For a constant twist (v, θ̇) over time 1: displacement = V(θ)·v with
    // V = [[sinθ/θ, −(1−cosθ)/θ], [(1−cosθ)/θ, sinθ/θ]]; invert it.
    let (a_, b_) = if dtheta.abs() < 1e-9 {
        (1.0 - dtheta * dtheta / 6.0, dtheta / 2.0)
    } else {
        (dtheta.sin() / dtheta, (1.0 - dtheta.cos()) / dtheta)
    };
    let det = a_ * a_ + b_ * b_;
    let vx = (a_ * dx + b_ * dy) / det;
    let vy = (-b_ * dx + a_ * dy) / det;
    Twist::new(vx, vy, dtheta) / duration_s
}

/// An angle wrapped to (−π, π], rad.
pub fn wrap_angle(angle_rad: Scalar) -> Scalar {
    let two_pi = 2.0 * std::f64::consts::PI;
    let a = (angle_rad + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if a <= -std::f64::consts::PI {
        a + two_pi
    } else {
        a
    }
}

/// Limits how fast a twist set-point may change, per component.
#[derive(Debug, Clone, PartialEq)]
pub struct RateLimiter {
    twist_body: Twist,
    limits: Twist,
}

impl RateLimiter {
    /// Starting at rest, with linear (m/s²) and yaw (rad/s²) acceleration limits.
    pub fn new(acceleration_m_s2: Scalar, yaw_acceleration_rad_s2: Scalar) -> Self {
        Self {
            twist_body: Twist::zeros(),
            limits: Twist::new(
                acceleration_m_s2,
                acceleration_m_s2,
                yaw_acceleration_rad_s2,
            ),
        }
    }

    /// Move toward `setpoint` by at most the limits times `dt_s`; returns the new twist.
    #[inline]
    pub fn step(&mut self, setpoint: &Twist, dt_s: Scalar) -> Twist {
        for k in 0..3 {
            let max = self.limits[k] * dt_s;
            let change = setpoint[k] - self.twist_body[k];
            // Land exactly on the set-point (a + (b − a) need not equal b in floating point).
            self.twist_body[k] = if change.abs() <= max {
                setpoint[k]
            } else {
                self.twist_body[k] + max.copysign(change)
            };
        }
        self.twist_body
    }
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;

    use super::*;
    use crate::Params;

    fn tp() -> TrajectoryParams {
        Params::builtin("diff2").unwrap().trajectory
    }

    /// Integrate a trajectory through the limiter at 1 ms; returns the final world pose.
    fn drive(traj: &Trajectory) -> [Scalar; 3] {
        let dt = 1e-4;
        let mut limiter = RateLimiter::new(traj.acceleration_m_s2, traj.yaw_acceleration_rad_s2);
        let mut pose = [0.0f64; 3];
        let steps = (traj.duration_s / dt).round() as usize;
        for k in 0..steps {
            let t = limiter.step(&traj.setpoint(k as f64 * dt), dt);
            let (s, c) = pose[2].sin_cos();
            pose[0] += (c * t.x - s * t.y) * dt;
            pose[1] += (s * t.x + c * t.y) * dt;
            pose[2] += t.z * dt;
        }
        pose
    }

    #[test]
    fn the_square_closes() {
        let traj = Trajectory::square_turns(&tp());
        assert_eq!(traj.moves.len(), 7);
        assert_relative_eq!(traj.moves[0].duration_s, 5.0, epsilon = 1e-12);
        let pose = drive(&traj);
        assert!(pose[0].abs() < 2e-3 && pose[1].abs() < 2e-3, "{pose:?}");
        assert_relative_eq!(pose[2], 3.0 * FRAC_PI_2, epsilon = 1e-3);
    }

    #[test]
    fn the_strafe_square_closes_without_turning() {
        let traj = Trajectory::square_strafe(&tp());
        let pose = drive(&traj);
        assert!(
            pose[0].abs() < 2e-3 && pose[1].abs() < 2e-3 && pose[2] == 0.0,
            "{pose:?}"
        );
    }

    #[test]
    fn waypoints_are_reached() {
        let text = "# an arc and a line\nt_s,x_m,y_m,yaw_rad\n0,0,0,0\n4,1,1,1.5707963267948966\n8,1,2,1.5707963267948966\n";
        let traj = Trajectory::from_csv(text, Path::new("w.csv"), &tp()).unwrap();
        // The first leg is a quarter circle of radius 1 m: vx = π/2 / 4 s, wz = π/2 / 4 s, vy = 0.
        assert_relative_eq!(
            traj.moves[0].twist_body,
            Twist::new(FRAC_PI_2 / 4.0, 0.0, FRAC_PI_2 / 4.0),
            epsilon = 1e-12
        );
        assert_relative_eq!(
            traj.moves[1].twist_body,
            Twist::new(0.25, 0.0, 0.0),
            epsilon = 1e-12
        );
        assert_relative_eq!(traj.duration_s, 9.0);
    }

    #[test]
    fn twist_files_hold_each_row() {
        let text = "t_s,vx_m_s,vy_m_s,wz_rad_s\n0,0.1,0,0\n2,0,0.1,0.5\n3,0,0,0\n";
        let traj = Trajectory::from_csv(text, Path::new("t.csv"), &tp()).unwrap();
        assert_eq!(traj.setpoint(1.0), Twist::new(0.1, 0.0, 0.0));
        assert_eq!(traj.setpoint(2.5), Twist::new(0.0, 0.1, 0.5));
        assert_eq!(traj.setpoint(3.5), Twist::zeros());
        assert_eq!(traj.name, "t");
    }

    #[test]
    fn bad_files_name_the_line() {
        let cases = [
            ("t_s,a,b,c\n", 1, "header"),
            ("t_s,vx_m_s,vy_m_s,wz_rad_s\n0,0,0,0\n1,0,x,0\n", 3, "`x`"),
            (
                "t_s,vx_m_s,vy_m_s,wz_rad_s\n0,0,0,0\n\n0,0,0,0\n",
                4,
                "does not follow",
            ),
            ("t_s,vx_m_s,vy_m_s,wz_rad_s\n0,0,0\n", 2, "3 fields"),
        ];
        for (text, line, needle) in cases {
            let err = Trajectory::from_csv(text, Path::new("p.csv"), &tp()).unwrap_err();
            let msg = err.to_string();
            assert!(
                matches!(err, HilError::PathFile { line: l, .. } if l == line),
                "{msg}"
            );
            assert!(
                msg.contains(needle) && msg.starts_with(&format!("p.csv:{line}:")),
                "{msg}"
            );
        }
    }

    #[test]
    fn setpoint_finds_each_move_of_a_long_path() {
        // 1000 back-to-back moves of 0.1 s, move k at vx = k mm/s, then a gap and one more.
        let mut text = String::from("t_s,vx_m_s,vy_m_s,wz_rad_s\n");
        for k in 0..=1000 {
            text.push_str(&format!("{},{},0,0\n", k as f64 * 0.1, k as f64 * 1e-3));
        }
        let traj = Trajectory::from_csv(&text, Path::new("long.csv"), &tp()).unwrap();
        assert_eq!(traj.moves.len(), 1000);
        traj.check_order().unwrap();
        assert_eq!(traj.setpoint(-1.0), Twist::zeros());
        for k in [0usize, 1, 499, 998, 999] {
            let mid = (k as f64 + 0.5) * 0.1;
            assert_eq!(traj.setpoint(mid).x, k as f64 * 1e-3, "move {k}");
        }
        // A row's time starts its move (t = 50.0 s is row 500's time).
        assert_eq!(traj.setpoint(50.0).x, 500.0 * 1e-3);
        // The last row ends the path: 100 s and after are at rest.
        assert_eq!(traj.setpoint(100.0), Twist::zeros());
        assert_eq!(traj.setpoint(1e6), Twist::zeros());
        // And between the square's moves, the pauses are at rest.
        let mut with_pauses = tp();
        with_pauses.pause_s = 0.5;
        let square = Trajectory::square_turns(&with_pauses);
        assert_eq!(square.setpoint(0.25), Twist::zeros());
        assert_eq!(square.setpoint(5.75), Twist::zeros());
        assert_eq!(square.setpoint(6.5), Twist::new(0.0, 0.0, 1.0));
    }

    #[test]
    fn walking_setpoint_is_the_searched_one() {
        let mut with_pauses = tp();
        with_pauses.pause_s = 0.5;
        for traj in [
            Trajectory::square_turns(&tp()),
            Trajectory::square_turns(&with_pauses),
        ] {
            let mut started = 0;
            for k in 0..=(traj.duration_s / 0.001).ceil() as usize + 10 {
                let t = k as f64 * 0.001;
                assert_eq!(
                    traj.setpoint_walking(t, &mut started),
                    traj.setpoint(t),
                    "t = {t}"
                );
            }
            assert_eq!(started, traj.moves.len());
        }
    }

    #[test]
    fn overlapping_moves_are_refused() {
        let mut traj = Trajectory::square_turns(&tp());
        traj.moves.swap(1, 2);
        match traj.check_order() {
            Err(HilError::MovesOutOfOrder { index, start_s, .. }) => {
                assert_eq!(index, 2);
                assert_relative_eq!(start_s, traj.moves[2].start_s);
            }
            other => panic!("{other:?}"),
        }
        traj.moves.swap(1, 2);
        traj.moves[1].start_s -= 0.6; // overlaps move 0 by 0.1 s
        assert!(matches!(
            traj.check_order(),
            Err(HilError::MovesOutOfOrder { index: 1, .. })
        ));
    }

    #[test]
    fn angles_wrap() {
        assert_relative_eq!(
            wrap_angle(3.0 * std::f64::consts::PI),
            std::f64::consts::PI,
            epsilon = 1e-12
        );
        assert_relative_eq!(wrap_angle(-FRAC_PI_2 * 5.0), -FRAC_PI_2, epsilon = 1e-12);
    }
}
