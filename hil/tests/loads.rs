//! Normal loads that follow the centre of mass: the static distribution of the weight over the
//! wheels, checked against statics and closed forms, and its effect on the wheels' friction.

use approx::assert_relative_eq;
use rig_hil::dynamics::Body;
use rig_hil::fit::{self, Target, TargetFile};
use rig_hil::lockstep::MoveKind;
use rig_hil::params::BUILTIN_NAMES;
use rig_hil::{HilError, Kinematics, Params, Simulator, Trajectory};

/// The weight the wheels carry (all of it but the casters' share), N.
fn wheel_weight_n(p: &Params) -> f64 {
    p.total_mass_kg() * p.ground.gravity_m_s2 * (1.0 - p.body.caster_load_fraction)
}

/// `name` with body and payload both centred at (cx, cy), so the whole robot's centre of mass
/// is there.
fn with_com(name: &str, cx: f64, cy: f64) -> Params {
    let mut p = Params::builtin(name).unwrap();
    p.body.com_x_m = cx;
    p.body.com_y_m = cy;
    p.payload.x_m = cx;
    p.payload.y_m = cy;
    p
}

#[test]
fn a_centred_mass_gives_every_wheel_its_equal_share() {
    for name in BUILTIN_NAMES {
        let p = Params::builtin(name).unwrap();
        let loads = p.wheel_normal_loads_n().unwrap();
        assert_eq!(loads.len(), p.wheels.len());
        for load in loads {
            // Exactly: the shipped geometry is symmetric, so nothing is left to correct.
            assert_eq!(load, p.wheel_normal_load_n(), "{name}");
        }
    }
}

#[test]
fn loads_sum_to_the_weight_and_balance_its_moment_about_the_centre_of_mass() {
    // Offsets up to 40 % of the half wheelbase (omni4: 0.139 × 0.08 m, mecanum4/diff4: 0.10 x 0.15 m,
    // omni3: the wheels' 0.16 m radius, 0.08 m to the front pair's line).
    for name in ["diff4", "omni3", "omni4", "mecanum4"] {
        for (cx, cy) in [(0.03, 0.0), (0.0, -0.04), (-0.025, 0.035), (0.04, 0.02)] {
            let mut p = with_com(name, cx, cy);
            // A payload off centre moves the combined centre of mass too.
            p.payload.x_m = -0.02;
            let (mx, my) = p.com_m();
            let loads = p.wheel_normal_loads_n().unwrap();
            let w = wheel_weight_n(&p);
            assert_relative_eq!(loads.iter().sum::<f64>(), w, max_relative = 1e-12);
            let (mut about_x, mut about_y) = (0.0, 0.0);
            for (wheel, load) in p.wheels.iter().zip(&loads) {
                assert!(*load > 0.0, "{name} ({cx}, {cy}): {} {load}", wheel.name);
                about_x += load * (wheel.x_m - mx);
                about_y += load * (wheel.y_m - my);
            }
            assert!(about_x.abs() < 1e-12 * w, "{name}: {about_x} N·m");
            assert!(about_y.abs() < 1e-12 * w, "{name}: {about_y} N·m");
            // Not the equal shares any more.
            let spread = loads.iter().cloned().fold(f64::MIN, f64::max)
                - loads.iter().cloned().fold(f64::MAX, f64::min);
            assert!(spread > 0.05 * w / loads.len() as f64, "{name}: {loads:?}");
        }
    }
}

/// Twice the signed area of the triangle (a, b, c).
fn area2(a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> f64 {
    (b.0 - a.0) * (c.1 - a.1) - (c.0 - a.0) * (b.1 - a.1)
}

#[test]
fn three_wheels_carry_the_centre_of_mass_by_its_barycentric_coordinates() {
    let (cx, cy) = (0.03, -0.02);
    let p = with_com("omni3", cx, cy);
    let pos: Vec<(f64, f64)> = p.wheels.iter().map(|w| (w.x_m, w.y_m)).collect();
    let c = p.com_m();
    let whole = area2(pos[0], pos[1], pos[2]);
    // Wheel i's share: the area of the triangle the centre of mass makes with the other two.
    let expected = [
        area2(c, pos[1], pos[2]) / whole,
        area2(pos[0], c, pos[2]) / whole,
        area2(pos[0], pos[1], c) / whole,
    ];
    let w = wheel_weight_n(&p);
    let loads = p.wheel_normal_loads_n().unwrap();
    for (load, share) in loads.iter().zip(expected) {
        assert_relative_eq!(*load, w * share, max_relative = 1e-12);
    }
    // Forward and to the right: the rear wheel M2 below a third, the front right M3 above M1.
    assert!(loads[1] < w / 3.0 && loads[2] > loads[0], "{loads:?}");
}

#[test]
fn four_wheels_on_a_rectangle_carry_it_as_a_rigid_plate() {
    // Wheels at (±a, ±b): Nᵢ = W·(1/4 + cx·xᵢ/(4a²) + cy·yᵢ/(4b²)).
    for name in ["diff4", "mecanum4"] {
        let (cx, cy) = (0.02, -0.03);
        let p = with_com(name, cx, cy);
        let (a, b) = (0.10, 0.15);
        let w = wheel_weight_n(&p);
        let loads = p.wheel_normal_loads_n().unwrap();
        for (wheel, load) in p.wheels.iter().zip(&loads) {
            let expected =
                w * (0.25 + cx * wheel.x_m / (4.0 * a * a) + cy * wheel.y_m / (4.0 * b * b));
            assert_relative_eq!(*load, expected, max_relative = 1e-12);
        }
        // M2, front right, is the heaviest: 0.25 + 0.05 + 0.05 of the weight.
        assert_relative_eq!(loads[1], w * 0.35, max_relative = 1e-12);
    }
}

#[test]
fn two_wheels_on_an_axle_share_by_the_sideways_offset_only() {
    // diff2: M1 left at y = +0.15, M2 right at −0.15; the casters keep their share and the
    // fore-aft offset.
    let p = with_com("diff2", 0.05, 0.03);
    let w = wheel_weight_n(&p);
    let (_, cy) = p.com_m();
    let loads = p.wheel_normal_loads_n().unwrap();
    assert_relative_eq!(loads[0], w * (0.5 + cy / 0.30), max_relative = 1e-12);
    assert_relative_eq!(loads[1], w * (0.5 - cy / 0.30), max_relative = 1e-12);
    // Without casters a fore-aft offset has nothing to stand on.
    let mut bare = p.clone();
    bare.body.caster_load_fraction = 0.0;
    assert!(matches!(
        bare.wheel_normal_loads_n(),
        Err(HilError::CentreOfMassOutsideSupport { .. })
    ));
}

#[test]
fn a_centre_of_mass_outside_the_support_is_refused_naming_the_wheel() {
    // omni3: the front wheels' line is at x = 0.08 m; 0.2 m forward is past it, the rear
    // wheel M2 would have to pull down.
    let err = with_com("omni3", 0.2, 0.0)
        .wheel_normal_loads_n()
        .unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, HilError::CentreOfMassOutsideSupport { .. }),
        "{text}"
    );
    assert!(text.contains("wheel M2 would carry -"), "{text}");
    // omni4: inside the rectangle of wheels (±0.139 m × ±0.08 m) but outside the diamond where a
    // rigid plate keeps all four down (|x|/0.139 + |y|/0.08 < 1): the rear right wheel lifts.
    let text = with_com("omni4", 0.1, 0.05)
        .wheel_normal_loads_n()
        .unwrap_err()
        .to_string();
    assert!(text.contains("wheel M4 would carry -"), "{text}");
    // A parameter file with it is refused when read, and so is the robot built from it.
    let file = include_str!("../params/omni3.toml").replace("com_x_m = 0.0  #", "com_x_m = 0.2  #");
    let err = Params::from_toml_str(&file, std::path::Path::new("far.toml")).unwrap_err();
    assert!(
        err.to_string().contains("outside the wheels' support"),
        "{err}"
    );
    let p = with_com("omni3", 0.2, 0.0);
    let k = Kinematics::new(&p).unwrap();
    assert!(Body::new(&p, &k).is_err());
}

#[test]
fn each_wheels_rolling_resistance_follows_its_own_load() {
    let p = with_com("omni4", 0.04, 0.0);
    let k = Kinematics::new(&p).unwrap();
    let b = Body::new(&p, &k).unwrap();
    let loads = p.wheel_normal_loads_n().unwrap();
    assert_eq!(b.wheel_loads_n(), &loads[..]);
    let r = p.wheel.radius_m;
    let c = p.ground.rolling_resistance_coefficient;
    for (i, load) in loads.iter().enumerate() {
        // At 4 rad/s the tanh is saturated: the full C_rr·Nᵢ·r.
        let full = c * load * r * (4.0 * r / p.ground.slip_speed_m_s).tanh();
        assert_relative_eq!(b.rolling_torque_nm(i, 4.0), full, max_relative = 1e-9);
    }
    // 40 mm forward on a 0.139 m half wheelbase: the front pair carries 1/4 + 0.04/(4·0.139).
    let w = wheel_weight_n(&p);
    assert_relative_eq!(
        loads[0],
        w * (0.25 + 0.04 / (4.0 * 0.138564065)),
        max_relative = 1e-9
    );
}

/// Steady current of each wheel on the first straight.
fn straight_currents(p: &Params) -> Vec<f64> {
    let file = TargetFile {
        source: "test".into(),
        path: "square".into(),
        targets: p
            .wheels
            .iter()
            .map(|w| Target {
                configuration: p.name.clone(),
                segment: MoveKind::Straight,
                occurrence: Some(1),
                wheels: vec![w.name.clone()],
                steady_a: Some(0.1),
                peak_a: None,
                steady_tolerance_a: None,
                peak_tolerance_a: None,
                label: w.name.clone(),
                fit: true,
            })
            .collect(),
    };
    fit::evaluate(p, &file)
        .unwrap()
        .iter()
        .map(|f| f.model_a.unwrap())
        .collect()
}

#[test]
fn on_omni4_only_a_sideways_centre_of_mass_splits_the_straight_currents_left_from_right() {
    // The wheels follow the body and every servo answers the same body error, so the wheels'
    // currents change with the loads only through the ground's net wrench on the body. Going
    // straight on omni4 a fore-aft shift leaves that wrench as it is (the front pair's extra
    // rolling resistance is the rear pair's loss); a sideways one adds a yaw moment, which the
    // left (M1, M3) and right (M2, M4) wheels answer oppositely.
    let mut centred = Params::builtin("omni4").unwrap();
    centred.trajectory.side_m = 0.4;
    let shifted_to = |cx: f64, cy: f64| {
        let mut p = centred.clone();
        (p.body.com_x_m, p.body.com_y_m) = (cx, cy);
        (p.payload.x_m, p.payload.y_m) = (cx, cy);
        straight_currents(&p)
    };
    let at_centre = straight_currents(&centred);
    for a in &at_centre {
        assert_relative_eq!(*a, at_centre[0], max_relative = 1e-9);
    }
    let forward = shifted_to(0.04, 0.0);
    for (a, b) in forward.iter().zip(&at_centre) {
        assert_relative_eq!(*a, *b, max_relative = 1e-9);
    }
    // 40 mm left (half the 0.08 m half track): the left wheels draw more, the right less.
    let left = shifted_to(0.0, 0.04);
    assert_relative_eq!(left[0], left[2], max_relative = 1e-6);
    assert_relative_eq!(left[1], left[3], max_relative = 1e-6);
    assert!(left[0] > at_centre[0] + 0.002, "{left:?} vs {at_centre:?}");
    assert!(left[1] < at_centre[1] - 0.002, "{left:?} vs {at_centre:?}");
    assert_relative_eq!(
        left.iter().sum::<f64>() / 4.0,
        at_centre[0],
        max_relative = 1e-3
    );
}

#[test]
fn on_four_wheels_the_loads_cannot_reach_the_currents_internal_mode() {
    // ω = J·u and every servo's voltage is linear in its own speed error Jᵢ·(u_cmd − u) (and
    // its integral), so the winding currents stay in J's column space, whatever each wheel's
    // friction: the combination orthogonal to it is zero at every tick, omni4's
    // i1 − i2 − i3 + i4 and mecanum4's i1 + i2 − i3 − i4. The loads reach the currents only
    // through the net ground wrench on the body (three numbers for four wheels), which is why
    // an off-centre mass barely separates wheels that rig's kinematics make alike.
    for (name, mode) in [
        ("omni4", [1.0, -1.0, -1.0, 1.0]),
        ("mecanum4", [1.0, 1.0, -1.0, -1.0]),
    ] {
        let p = with_com(name, 0.03, -0.02);
        let loads = p.wheel_normal_loads_n().unwrap();
        let spread = loads.iter().cloned().fold(f64::MIN, f64::max)
            / loads.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread > 1.4, "{name}: loads {loads:?}");
        let series = Simulator::new(&p, &Trajectory::square(&p))
            .unwrap()
            .run()
            .unwrap();
        let mut largest_a: f64 = 0.0;
        let mut internal_a: f64 = 0.0;
        for t in 0..series.len() {
            let currents: Vec<f64> = series.wheels.iter().map(|w| w.motor_current_a[t]).collect();
            largest_a = largest_a.max(currents[0].abs());
            let m: f64 = currents.iter().zip(mode).map(|(i, s)| i * s).sum();
            internal_a = internal_a.max(m.abs());
        }
        assert!(largest_a > 1.0, "{name}: {largest_a} A");
        assert!(
            internal_a < 1e-9,
            "{name}: internal mode up to {internal_a} A"
        );
    }
}
