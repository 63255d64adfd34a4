//! Whole-model behaviour: currents and energy of simulated runs against hand calculations.

use approx::assert_relative_eq;
use rig_hil::params::BUILTIN_NAMES;
use rig_hil::trajectory::Move;
use rig_hil::{HilError, Params, Simulator, Summary, Trajectory, Twist};

/// A single straight at `speed_m_s` for `duration_s`, after 0.5 s at rest; the simulation
/// ends `after_s` after the move (negative: before it ends, still cruising).
fn straight_for(params: &Params, speed_m_s: f64, duration_s: f64, after_s: f64) -> Trajectory {
    Trajectory {
        name: "straight".into(),
        moves: vec![Move {
            start_s: 0.5,
            duration_s,
            twist_body: Twist::new(speed_m_s, 0.0, 0.0),
        }],
        acceleration_m_s2: params.trajectory.acceleration_m_s2,
        yaw_acceleration_rad_s2: params.trajectory.yaw_acceleration_rad_s2,
        duration_s: 0.5 + duration_s + after_s,
    }
}

/// A straight whose simulation ends 0.1 s before the move does, at cruise speed.
fn straight(params: &Params, speed_m_s: f64, duration_s: f64) -> Trajectory {
    straight_for(params, speed_m_s, duration_s, -0.1)
}

#[test]
fn driving_straight_draws_friction_over_kt_plus_idle() {
    // diff2 at 0.2 m/s: each wheel turns at v/r = 4 rad/s and must overcome gearbox friction
    // (Coulomb + viscous), its own rolling resistance and half the casters' resistance.
    let p = Params::builtin("diff2").unwrap();
    let series = Simulator::new(&p, &straight(&p, 0.2, 6.0))
        .unwrap()
        .run()
        .unwrap();
    let omega = 0.2 / p.wheel.radius_m;
    let weight = p.total_mass_kg() * p.ground.gravity_m_s2;
    let wheel_load = weight * (1.0 - p.body.caster_load_fraction) / 2.0;
    let caster_force =
        p.ground.caster_rolling_resistance_coefficient * weight * p.body.caster_load_fraction;
    let friction_nm = p.motor.coulomb_friction_nm
        + p.motor.viscous_friction_nm_s_per_rad * omega
        + p.wheel.radius_m
            * (p.ground.rolling_resistance_coefficient * wheel_load + caster_force / 2.0);
    let expected_a = friction_nm / p.output_torque_constant_nm_per_a() + p.motor.idle_current_a;
    // (0.09 + 0.08 + 0.0243) N·m / 1.456 N·m/A = 0.1334 A above the idle current.
    assert_relative_eq!(
        expected_a - p.motor.idle_current_a,
        0.1334,
        max_relative = 1e-3
    );
    let last = series.len() - 1;
    for wheel in &series.wheels {
        assert_relative_eq!(wheel.current_a[last], expected_a, max_relative = 1e-4);
        assert_relative_eq!(wheel.speed_rad_s[last], omega, max_relative = 1e-4);
    }
}

#[test]
fn mecanum_straight_is_the_same_hand_calculation_without_casters() {
    let p = Params::builtin("mecanum4").unwrap();
    let series = Simulator::new(&p, &straight(&p, 0.15, 6.0))
        .unwrap()
        .run()
        .unwrap();
    let omega = 0.15 / p.wheel.radius_m;
    let friction_nm = p.motor.coulomb_friction_nm
        + p.motor.viscous_friction_nm_s_per_rad * omega
        + p.wheel.radius_m * p.ground.rolling_resistance_coefficient * p.wheel_normal_load_n();
    let expected_a = friction_nm / p.output_torque_constant_nm_per_a() + p.motor.idle_current_a;
    let last = series.len() - 1;
    for wheel in &series.wheels {
        assert_relative_eq!(wheel.current_a[last], expected_a, max_relative = 1e-4);
    }
}

#[test]
fn diff2_straight_gives_equal_wheel_currents() {
    let p = Params::builtin("diff2").unwrap();
    let series = Simulator::new(&p, &straight_for(&p, 0.2, 5.0, 1.0))
        .unwrap()
        .run()
        .unwrap();
    let (left, right) = (&series.wheels[0].current_a, &series.wheels[1].current_a);
    for (l, r) in left.iter().zip(right) {
        assert_relative_eq!(*l, *r, max_relative = 1e-9);
    }
    // And the robot went straight: 1 m along x, no yaw.
    let pose = series.pose_world[series.len() - 1];
    assert_relative_eq!(pose.x, 0.2 * 5.0, max_relative = 2e-3);
    assert!(pose.y.abs() < 1e-9 && pose.z.abs() < 1e-9, "{pose:?}");
}

#[test]
fn skid_steer_turns_cost_more_than_straights() {
    let p = Params::builtin("diff4").unwrap();
    let series = Simulator::new(&p, &Trajectory::square_turns(&p.trajectory))
        .unwrap()
        .run()
        .unwrap();
    let summary = Summary::from_series(&series).unwrap();
    for w in &summary.wheels {
        let straight = w.straight.steady_current_a.unwrap();
        let turn = w.turn.steady_current_a.unwrap();
        // Scrub: 4 wheels × μ·N at 0.1 m arm, resisted by wheel forces at 0.15 m: about +0.17 A.
        assert!(
            turn > straight + 0.1,
            "{}: turn {turn} A vs straight {straight} A",
            w.name
        );
    }
    // A diff2 has no scrub: its turns draw far less extra than the diff4's.
    let p2 = Params::builtin("diff2").unwrap();
    let s2 = Summary::from_series(
        &Simulator::new(&p2, &Trajectory::square_turns(&p2.trajectory))
            .unwrap()
            .run()
            .unwrap(),
    )
    .unwrap();
    let extra4 = summary.wheels[0].turn.steady_current_a.unwrap()
        - summary.wheels[0].straight.steady_current_a.unwrap();
    let extra2 = s2.wheels[0].turn.steady_current_a.unwrap()
        - s2.wheels[0].straight.steady_current_a.unwrap();
    assert!(
        extra4 > 3.0 * extra2.abs(),
        "diff4 +{extra4} A, diff2 +{extra2} A"
    );
}

#[test]
fn every_configuration_drives_the_square_and_closes_it() {
    for name in BUILTIN_NAMES {
        let mut p = Params::builtin(name).unwrap();
        // A stop between moves, so each turn ends before the next straight whatever the file's
        // yaw acceleration (the shipped files run their moves back to back, as the source did).
        p.trajectory.pause_s = 0.5;
        let series = Simulator::new(&p, &Trajectory::square_turns(&p.trajectory))
            .unwrap()
            .run()
            .unwrap();
        let s = Summary::from_series(&series).unwrap();
        // Open loop, but the servos hold speed: the square closes within a few centimetres.
        let pose = s.final_pose_world;
        assert!(pose.x_m.hypot(pose.y_m) < 0.05, "{name}: ended at {pose:?}");
        assert_relative_eq!(pose.yaw_deg, 270.0, epsilon = 2.0);
        assert!(
            s.energy_j.absolute >= s.energy_j.positive && s.energy_j.positive >= s.energy_j.signed
        );
        // Idle current alone over the run is a floor: n · 12 V · I_idle · t.
        let idle_j = p.wheels.len() as f64 * 12.0 * p.motor.idle_current_a * s.duration_s;
        assert!(
            s.energy_j.absolute > idle_j,
            "{name}: {} J vs idle {idle_j} J",
            s.energy_j.absolute
        );
        assert_relative_eq!(
            s.mean_power_w,
            s.energy_j.absolute / s.duration_s,
            max_relative = 1e-12
        );
    }
}

#[test]
fn holonomic_square_strafes_and_reverses_and_differential_refuses_it() {
    use rig_hil::lockstep::MoveKind;
    for name in ["omni3", "omni4", "mecanum4"] {
        let p = Params::builtin(name).unwrap();
        // The source's path for the holonomic configurations: no turn.
        let square = Trajectory::square(&p);
        assert_eq!(square.name, "square");
        let kinds: Vec<MoveKind> = square.moves.iter().map(|m| m.kind()).collect();
        assert_eq!(
            kinds,
            [
                MoveKind::Straight,
                MoveKind::Strafe,
                MoveKind::Reverse,
                MoveKind::Strafe
            ]
        );
        assert_eq!(square.moves, Trajectory::square_strafe(&p.trajectory).moves);
        let series = Simulator::new(&p, &square).unwrap().run().unwrap();
        let s = Summary::from_series(&series).unwrap();
        assert!(
            s.final_pose_world.x_m.hypot(s.final_pose_world.y_m) < 0.05,
            "{name}: {:?}",
            s.final_pose_world
        );
        assert!(s.final_pose_world.yaw_deg.abs() < 1.0);
        assert!(s.wheels.iter().all(|w| w.turn.steady_current_a.is_none()));
    }
    let p = Params::builtin("diff4").unwrap();
    // The differential square keeps its turns, and is the same as `square-turns`.
    let square = Trajectory::square(&p);
    assert_eq!(square.moves, Trajectory::square_turns(&p.trajectory).moves);
    assert_eq!(
        square
            .moves
            .iter()
            .filter(|m| m.kind() == MoveKind::Turn)
            .count(),
        3
    );
    let err = Simulator::new(&p, &Trajectory::square_strafe(&p.trajectory)).unwrap_err();
    assert!(
        matches!(err, HilError::PathNotFeasible { vy_m_s, .. } if vy_m_s == 0.2),
        "{err}"
    );
}

#[test]
fn pwm_drive_reaches_about_the_commanded_speed() {
    let mut p = Params::builtin("diff2").unwrap();
    p.drive = rig_hil::params::DriveParams::Pwm {
        friction_compensation: true,
    };
    let series = Simulator::new(&p, &straight(&p, 0.2, 6.0))
        .unwrap()
        .run()
        .unwrap();
    let last = series.len() - 1;
    // Open loop: compensates gearbox friction but not rolling resistance, so a little slow.
    let speed = series.wheels[0].speed_rad_s[last];
    assert!(speed < 4.0 && speed > 3.9, "{speed}");
}

#[test]
fn csv_has_a_header_and_a_row_per_tick() {
    let p = Params::builtin("omni3").unwrap();
    let series = Simulator::new(&p, &straight(&p, 0.1, 1.0))
        .unwrap()
        .run()
        .unwrap();
    let mut out = Vec::new();
    series.write_csv(&mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), series.len() + 1);
    assert_eq!(series.len(), 281); // 1.4 s at 5 ms, both ends
    assert!(lines[0].starts_with("t_s,x_m,y_m,yaw_rad,") && lines[0].contains("M3_current_a"));
    assert_eq!(lines[0].split(',').count(), lines[1].split(',').count());
    assert!(lines[2].starts_with("0.005,"));
}

#[test]
fn plot_is_an_svg_with_text() {
    let p = Params::builtin("diff2").unwrap();
    let series = Simulator::new(&p, &straight(&p, 0.1, 1.0))
        .unwrap()
        .run()
        .unwrap();
    let svg = rig_hil::plot::plot_currents_svg(&series).unwrap();
    assert!(svg.starts_with("<svg"));
    assert!(svg.contains("<polyline") || svg.contains("<path"));
    assert!(
        svg.contains("current (A)")
            && svg.contains("\nM1\n</text>")
            && svg.contains("diff2 on straight"),
        "text missing"
    );
}

#[test]
fn a_user_path_file_is_loaded_and_driven() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("lap.csv");
    // Forward 0.5 m in 2.5 s, then a quarter-circle arc of 0.5 m radius in 4 s.
    let text = "t_s,x_m,y_m,yaw_rad\n0,0,0,0\n2.5,0.5,0,0\n6.5,1.0,0.5,1.5707963267948966\n";
    std::fs::write(&file, text).unwrap();
    let mut p = Params::builtin("diff2").unwrap();
    // The gentle ramps the miss below is worked out for.
    p.trajectory.acceleration_m_s2 = 0.4;
    p.trajectory.yaw_acceleration_rad_s2 = 2.0;
    let traj = Trajectory::load(file.to_str().unwrap(), &p).unwrap();
    assert_eq!(traj.name, "lap");
    let series = Simulator::new(&p, &traj).unwrap().run().unwrap();
    let pose = series.pose_world[series.len() - 1];
    // Consecutive moves without a stop: the arc begins while the robot still lags the first
    // leg's ramp-up by v²/(2a) = 0.2²/0.8 = 0.05 m, so the end is off by about that much.
    let miss_m = (pose.x - 1.0).hypot(pose.y - 0.5);
    assert!(miss_m > 0.01 && miss_m < 0.06, "{pose:?}");
    assert_relative_eq!(pose.z, std::f64::consts::FRAC_PI_2, epsilon = 0.01);
    let missing = Trajectory::load(dir.path().join("none.csv").to_str().unwrap(), &p);
    assert!(matches!(missing, Err(HilError::Io { .. })));
}

#[test]
fn an_off_centre_payload_loads_the_near_wheel() {
    // Payload of 1 kg 0.1 m to the left: accelerating it at a needs a yaw moment m·y·a that the
    // wheels (±0.15 m) supply as a force difference m·y·a/0.15 = 0.267 N, i.e. a current
    // difference of 0.267 N · r / (N·kₜ·η) = 9.2 mA, left (M1) above right, during the ramp.
    let mut p = Params::builtin("diff2").unwrap();
    p.payload.y_m = 0.1;
    // A 0.5 s ramp to 0.2 m/s, so t = 0.75 s below is mid ramp-up.
    p.trajectory.acceleration_m_s2 = 0.4;
    let series = Simulator::new(&p, &straight(&p, 0.2, 3.0))
        .unwrap()
        .run()
        .unwrap();
    let ramp = series.time_s.iter().position(|t| *t >= 0.75).unwrap(); // mid ramp-up
    let (left, right) = (&series.wheels[0].current_a, &series.wheels[1].current_a);
    let inertial_a = 1.0 * 0.1 * p.trajectory.acceleration_m_s2 / 0.15 * p.wheel.radius_m
        / p.output_torque_constant_nm_per_a();
    // The payload's weight also sits nearer the left wheel: its extra rolling resistance
    // C_rr·(N_L − N_R)·r (at 0.1 m/s, tanh(5) of it) is 3.1 mA more.
    let loads = p.wheel_normal_loads_n().unwrap();
    let rolling_a = p.ground.rolling_resistance_coefficient
        * (loads[0] - loads[1])
        * p.wheel.radius_m
        * (0.1f64 / p.ground.slip_speed_m_s).tanh()
        / p.output_torque_constant_nm_per_a();
    assert!(rolling_a > 0.003 && rolling_a < 0.0033, "{rolling_a}");
    let expected_a = inertial_a + rolling_a;
    assert_relative_eq!(left[ramp] - right[ramp], expected_a, max_relative = 0.05);
    // At 0.2 m/s, the ramp over, only the rolling resistance's difference is left.
    let last = series.len() - 1;
    assert_relative_eq!(
        left[last] - right[last],
        rolling_a / (0.1f64 / p.ground.slip_speed_m_s).tanh(),
        max_relative = 0.02
    );
    // And the robot still drives straight (the servos hold both wheel speeds).
    assert!(series.pose_world[last].z.abs() < 1e-3);
}

#[test]
fn an_absurdly_long_path_is_refused() {
    let p = Params::builtin("omni4").unwrap();
    let mut traj = straight(&p, 0.1, 1.0);
    traj.duration_s = 1e9;
    assert!(matches!(
        Simulator::new(&p, &traj),
        Err(HilError::PathTooLong { .. })
    ));
}

#[test]
fn json_keeps_the_documented_names() {
    let p = Params::builtin("omni4").unwrap();
    let series = Simulator::new(&p, &Trajectory::square_turns(&p.trajectory))
        .unwrap()
        .run()
        .unwrap();
    let value = serde_json::to_value(Summary::from_series(&series).unwrap()).unwrap();
    assert_eq!(value["configuration"], "omni4");
    for key in ["duration_s", "mean_power_w"] {
        assert!(value[key].as_f64().unwrap() > 0.0, "{key}");
    }
    for key in ["signed", "absolute", "positive"] {
        assert!(
            value["energy_j"][key].as_f64().unwrap() > 0.0,
            "energy_j.{key}"
        );
    }
    let wheels = value["wheels"].as_array().unwrap();
    assert_eq!(wheels.len(), 4);
    for w in wheels {
        assert!(w["steady_current_a"].as_f64().unwrap() > 0.1);
        assert!(w["peak_current_a"].as_f64().unwrap() >= w["steady_current_a"].as_f64().unwrap());
        assert!(w["energy_j"]["absolute"].as_f64().unwrap() > 0.0);
    }
}

#[test]
fn a_path_faster_than_the_servos_is_flagged_not_silently_reported() {
    let p = Params::builtin("diff2").unwrap();
    // 0.2 m/s is within the MX-64's 63 rpm on these wheels; 2 m/s is ten times beyond it.
    let ok = Simulator::new(&p, &straight(&p, 0.2, 5.0))
        .unwrap()
        .run()
        .unwrap();
    for off in ok.off_command_fraction() {
        assert!(off < 0.01, "{off}");
    }
    let too_fast = Simulator::new(&p, &straight(&p, 2.0, 5.0))
        .unwrap()
        .run()
        .unwrap();
    for off in too_fast.off_command_fraction() {
        assert!(off > 0.5, "{off}");
    }
}

/// Steady turn current of M1 on the square for a roller friction coefficient.
fn mecanum_turn_current_a(roller_friction_coefficient: f64) -> f64 {
    let mut p = Params::builtin("mecanum4").unwrap();
    p.ground.roller_friction_coefficient = roller_friction_coefficient;
    let series = Simulator::new(&p, &Trajectory::square_turns(&p.trajectory))
        .unwrap()
        .run()
        .unwrap();
    Summary::from_series(&series).unwrap().wheels[0]
        .turn
        .steady_current_a
        .unwrap()
}

#[test]
fn mecanum_turns_cost_more_with_stiffer_rollers() {
    // Regression: roller friction left out its reaction on the wheel, so it did positive work in
    // turns and the turn current fell as the coefficient rose (0.239, 0.234, 0.221 A).
    let currents: Vec<f64> = [0.0, 0.08, 0.3]
        .into_iter()
        .map(mecanum_turn_current_a)
        .collect();
    println!("mecanum4 M1 turn steady current for c_roller 0 / 0.08 / 0.3: {currents:?} A");
    assert!(
        currents[0] < currents[1] && currents[1] < currents[2],
        "{currents:?}"
    );
    // At wz = 1 rad/s each roller rolls at s = 0.2/√2 m/s, so the rollers take 4·c·N·s and
    // each wheel, through the servo, F·s/ω more torque: Δi = c·N·s / (|ω|·N_g·kₜ·η) per wheel
    // with |ω| = k·wz/r = 5 rad/s. With c = 0.3: 0.3 · 12.0 N · 0.1414 m/s / 5 / 1.456 = 70 mA.
    let p = Params::builtin("mecanum4").unwrap();
    let s_m_s = 0.2 / std::f64::consts::SQRT_2;
    let omega = 0.25 * p.trajectory.yaw_rate_rad_s / p.wheel.radius_m;
    let per_coefficient_a =
        p.wheel_normal_load_n() * s_m_s / omega / p.output_torque_constant_nm_per_a();
    assert_relative_eq!(
        currents[2] - currents[0],
        0.3 * per_coefficient_a,
        max_relative = 0.02
    );
}
