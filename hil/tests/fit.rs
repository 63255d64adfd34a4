//! Parameter identification: known truths fitted back, ill-posed fits refused, fitted files
//! written and read back, and the shipped configurations against the source's table.

use std::path::Path;

use rig_hil::fit::{self, FreeParameter, Target, TargetFile};
use rig_hil::lockstep::MoveKind;
use rig_hil::params::BUILTIN_NAMES;
use rig_hil::{HilError, Params};

/// A short square (0.4 m sides) so that a fit's dozens of runs take seconds in tests.
fn short(name: &str) -> Params {
    let mut p = Params::builtin(name).unwrap();
    p.trajectory.side_m = 0.4;
    p
}

fn set(p: &mut Params, name: &str, value: f64) {
    *fit::field_mut(p, name).unwrap() = value;
}

fn get(p: &Params, name: &str) -> f64 {
    *fit::field_mut(&mut p.clone(), name).unwrap()
}

/// Targets made from `truth`'s own run: steady and peak of every wheel on every segment kind.
fn targets_from(truth: &Params, kinds: &[MoveKind]) -> TargetFile {
    let mut file = TargetFile {
        source: "truth".into(),
        path: "square".into(),
        targets: Vec::new(),
    };
    for &segment in kinds {
        for w in &truth.wheels {
            file.targets.push(Target {
                configuration: truth.name.clone(),
                segment,
                occurrence: Some(1),
                wheels: vec![w.name.clone()],
                steady_a: Some(0.0),
                peak_a: Some(10.0),
                steady_tolerance_a: None,
                peak_tolerance_a: None,
                label: format!("{} {}", segment.name(), w.name),
                fit: true,
            });
        }
    }
    // Fill in the truth's figures.
    let figures = fit::evaluate(truth, &file).unwrap();
    for f in figures {
        let t = file
            .targets
            .iter_mut()
            .find(|t| t.label == f.label)
            .unwrap();
        let value = f.model_a.unwrap();
        match f.quantity {
            "steady" => t.steady_a = Some(value),
            _ => t.peak_a = Some(value),
        }
    }
    file
}

#[test]
fn a_known_truth_is_fitted_back_within_two_percent() {
    let free_names = [
        "motor.idle_current_a",
        "ground.lateral_friction_coefficient",
        "trajectory.acceleration_m_s2",
    ];
    let mut truth = short("diff4");
    set(&mut truth, "motor.idle_current_a", 0.06);
    set(&mut truth, "ground.lateral_friction_coefficient", 0.45);
    set(&mut truth, "trajectory.acceleration_m_s2", 1.5);
    let targets = targets_from(&truth, &[MoveKind::Straight, MoveKind::Turn]);
    // Start 20-30 % off.
    let mut start = truth.clone();
    set(&mut start, "motor.idle_current_a", 0.08);
    set(&mut start, "ground.lateral_friction_coefficient", 0.58);
    set(&mut start, "trajectory.acceleration_m_s2", 1.1);
    let free: Vec<FreeParameter> = free_names
        .iter()
        .map(|n| FreeParameter::parse(n).unwrap())
        .collect();
    let outcome = fit::fit(&start, &targets, &free).unwrap();
    for v in &outcome.values {
        let want = get(&truth, &v.name);
        let rel = (v.value - want).abs() / want;
        assert!(
            rel < 0.02,
            "{}: fitted {} vs truth {want} ({:.2} %)",
            v.name,
            v.value,
            rel * 100.0
        );
        assert!(v.sigma.is_some_and(|s| s.is_finite()), "{v:?}");
    }
    assert!(outcome.figures.iter().all(|f| f.within()));
}

#[test]
fn a_parameter_the_targets_do_not_see_is_refused_by_name() {
    // diff4 has no rollers: roller friction moves no current at all.
    let truth = short("diff4");
    let targets = targets_from(&truth, &[MoveKind::Straight]);
    let free = [
        FreeParameter::parse("motor.idle_current_a").unwrap(),
        FreeParameter::parse("ground.roller_friction_coefficient").unwrap(),
    ];
    let err = fit::fit(&truth, &targets, &free).unwrap_err();
    match &err {
        HilError::IllPosed { parameter, .. } => {
            assert_eq!(parameter, "ground.roller_friction_coefficient", "{err}")
        }
        other => panic!("expected IllPosed, got {other}"),
    }
    assert!(err
        .to_string()
        .contains("ground.roller_friction_coefficient"));
    // Unknown names and bad bounds are refused before any run.
    assert!(matches!(
        FreeParameter::parse("body.mass_kg"),
        Err(HilError::UnknownParameter { .. })
    ));
    assert!(FreeParameter::parse("motor.idle_current_a=0.3:0.1").is_err());
}

#[test]
fn a_fitted_file_says_what_it_was_fitted_to_and_reads_back() {
    let text = Params::builtin_toml("diff2").unwrap();
    let values = [fit::FittedValue {
        name: "motor.idle_current_a".into(),
        start: 0.1,
        value: 0.0734,
        sigma: Some(0.002),
        lo: 0.0,
        hi: 0.5,
    }];
    let out = fit::rewrite_params(text, &values, "targets.toml (5 figures), 2026-12-16").unwrap();
    let line = out
        .lines()
        .find(|l| l.starts_with("idle_current_a"))
        .unwrap();
    assert!(
        line.starts_with("idle_current_a = 0.0734  # fitted: targets.toml (5 figures), 2026-12-16; ± 0.002; was "),
        "{line}"
    );
    let back = Params::from_toml_str(&out, Path::new("x")).unwrap();
    assert_eq!(back.motor.idle_current_a, 0.0734);
    assert_eq!(out.lines().count(), text.lines().count());
}

#[test]
fn targets_files_refuse_bad_rows_with_their_place() {
    let bad = "path = \"square\"\n[[target]]\nconfiguration = \"diff2\"\nsegment = \"sideways\"\nwheels = [\"M1\"]\nsteady_a = 0.2\n";
    let err = TargetFile::from_toml_str(bad, Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("t.toml:4:"), "{err}");
    let empty = "[[target]]\nconfiguration = \"diff2\"\nsegment = \"turn\"\nwheels = [\"M1\"]\n";
    let err = TargetFile::from_toml_str(empty, Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("needs steady_a, peak_a or both"), "{err}");
}

/// The shipped source-simulated targets against the shipped (fitted) configurations.
fn source_figures() -> Vec<fit::FigureResult> {
    let targets = TargetFile::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("targets/source-simulated.toml"),
    )
    .unwrap();
    BUILTIN_NAMES
        .iter()
        .flat_map(|n| fit::evaluate(&Params::builtin(n).unwrap(), &targets).unwrap())
        .collect()
}

#[test]
fn every_source_row_has_a_model_figure() {
    let figures = source_figures();
    assert_eq!(figures.iter().filter(|f| !f.fitted).count(), 6);
    for f in &figures {
        assert!(
            f.model_a.is_some(),
            "{} {}: no segment",
            f.configuration,
            f.label
        );
    }
}

/// The rows the shipped model cannot reach, and why (docs/model.md, "Against the source"):
/// where the source's figures differ between wheels whose speeds rig's kinematics make equal
/// (omni4's straight and sideways wheels, the mecanum's two reversing wheels) or whose speed
/// changes are small (omni3's wheels 1 and 3), no parameter set reaches both. Loads that follow
/// an off-centre mass do not help: the wheels follow the body, so they reach the currents only
/// through the net ground wrench, and `rig fit` refuses the centre of mass as unconstrained by
/// these targets on omni3, omni4 and mecanum4 (the shipped files keep it at the centre).
const KNOWN_MISSES: [(&str, &str, &str); 8] = [
    ("omni3", "sideways, wheel 1", "peak"),
    ("omni3", "sideways, wheel 3", "peak"),
    ("omni4", "first straight, wheels 1 and 4", "steady"),
    ("omni4", "first straight, wheel 2", "steady"),
    ("omni4", "first straight, wheel 3", "steady"),
    ("omni4", "sideways, wheel 2", "steady"),
    ("omni4", "sideways, wheel 3", "steady"),
    ("mecanum4", "backwards, wheel 3", "peak"),
];

#[test]
fn the_fitted_configurations_meet_the_source_table_but_for_the_listed_rows() {
    let figures = source_figures();
    let fitted: Vec<_> = figures.iter().filter(|f| f.fitted).collect();
    assert_eq!(fitted.len(), 34);
    for f in &fitted {
        let known = KNOWN_MISSES
            .iter()
            .any(|&(c, l, q)| c == f.configuration && l == f.label && q == f.quantity);
        let model = f.model_a.unwrap();
        // Steady within 15 % or 0.03 A, peak within 35 %: the tolerance the residual is in.
        let within = match f.quantity {
            "steady" => (model - f.target_a).abs() <= (0.15 * f.target_a).max(0.03) + 1e-12,
            _ => (model - f.target_a).abs() <= 0.35 * f.target_a + 1e-12,
        };
        assert_eq!(
            within, !known,
            "{} {} {}: rig {model:.3} A vs source {:.3} A",
            f.configuration, f.label, f.quantity, f.target_a
        );
    }
    // Every differential row is met.
    assert!(fitted
        .iter()
        .filter(|f| f.configuration.starts_with("diff"))
        .all(|f| f.within()));
}

#[test]
fn the_source_table_does_not_constrain_mecanum4s_centre_of_mass() {
    // docs/model.md, "Against the source": within 40 % of the half wheelbase the centre of mass
    // moves no figure of the table by more than 0.045 A, and the fit says so by name.
    let targets = TargetFile::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("targets/source-simulated.toml"),
    )
    .unwrap();
    let free: Vec<_> = [
        "motor.idle_current_a",
        "ground.roller_friction_coefficient",
        "trajectory.acceleration_m_s2",
        "body.com_x_m=-0.04:0.04",
        "body.com_y_m=-0.06:0.06",
    ]
    .iter()
    .map(|n| FreeParameter::parse(n).unwrap())
    .collect();
    let err = fit::fit(&Params::builtin("mecanum4").unwrap(), &targets, &free).unwrap_err();
    match err {
        HilError::IllPosed { parameter, .. } => assert!(parameter.starts_with("body.com_")),
        other => panic!("expected IllPosed, got {other}"),
    }
}

/// The mock rig of diff4 with frame loss on every module.
fn lossy_mock_diff4() -> rig_daq::config::RigConfig {
    let text = include_str!("../../configs/mock-diff4.toml")
        .replace("kind = \"mock\"", "kind = \"mock\"\ndrop_rate = 0.02");
    rig_daq::config::RigConfig::parse(&text, Path::new("mock-diff4.toml")).unwrap()
}

/// A HIL run of the short diff4 square (`diff4_text(&[])`, also the fit's start) on the lossy
/// mock rig, recorded in virtual time to `dir/run.mcap`, whose mock robot has its own parameter
/// file `truth_text` and is otherwise the default one: 7.5 ms lag, a 0.6 A spike at each
/// reversal; the modules add ACS712 noise, 40 ppm clock drift and 2 % frame loss. Returns the
/// mock robot's parameters, the replayed model, the recording and the frames dropped.
fn mock_rig_recording(
    dir: &Path,
    truth_text: &str,
) -> (Params, Params, rig_daq::reader::Recording, u64) {
    use rig_hil::mock_robot::{MockRobotOptions, OwnParams};
    use rig_hil::session::{run_hil, HilRun};

    let model = dir.join("model.toml");
    let truth_file = dir.join("truth.toml");
    std::fs::write(&model, diff4_text(&[])).unwrap();
    std::fs::write(&truth_file, truth_text).unwrap();
    let model = model.to_str().unwrap();
    let own = OwnParams::load(truth_file.to_str().unwrap()).unwrap();
    let truth = own.params.clone();
    let mut run = HilRun::of_model(model, "square").unwrap();
    run.robot = Some(MockRobotOptions {
        own_params: Some(own),
        ..MockRobotOptions::default()
    });
    run.record = rig_daq::daemon::RecordOptions {
        out_dir: Some(dir.to_path_buf()),
        file_name: Some("run.mcap".into()),
        virtual_time: Some(true),
        stream: false,
        clock_epoch_unix_ns: Some(1_800_000_000_000_000_000),
        ..rig_daq::daemon::RecordOptions::default()
    };
    let out = run_hil(&lossy_mock_diff4(), rig_clock::Clock::virtual_clock(), run).unwrap();
    let rec = rig_daq::reader::read(&out.summary.files[0]).unwrap();
    let start = Params::from_file(Path::new(model)).unwrap();
    (truth, start, rec, out.summary.drops.total())
}

/// Every fitted value within 10 % of `truth`'s, each with a finite, positive uncertainty.
fn assert_within_ten_percent(values: &[fit::FittedValue], truth: &Params) {
    for v in values {
        let want = get(truth, &v.name);
        let rel = (v.value - want) / want;
        println!(
            "{}: fitted {:.6} ± {:.1e}, truth {want}, start {} ({:+.2} %)",
            v.name,
            v.value,
            v.sigma.unwrap_or(f64::NAN),
            v.start,
            100.0 * rel
        );
        assert!(rel.abs() < 0.10, "{}: {:+.1} %", v.name, 100.0 * rel);
        assert!(v.sigma.is_some_and(|s| s.is_finite() && s > 0.0), "{v:?}");
    }
}

/// diff4's file on the short square, with `lines` (`key = value` starts) replaced.
fn diff4_text(lines: &[(&str, &str)]) -> String {
    let mut text = Params::builtin_toml("diff4")
        .unwrap()
        .replace("side_m = 1.0 ", "side_m = 0.4 ");
    for (old, new) in lines {
        assert!(text.contains(old), "{old}");
        text = text.replace(old, new);
    }
    text
}

#[test]
fn a_mock_rig_recording_with_known_parameters_is_fitted_back_within_ten_percent() {
    use rig_hil::fit::{fit_recording, RecordingFit};

    let dir = tempfile::tempdir().unwrap();
    // The replayed model and the fit's start: the shipped diff4. The mock robot: its own file,
    // 22 % more gearbox friction, 20 % less scrub, 25 % more reflected inertia.
    let (truth, start, rec, drops) = mock_rig_recording(
        dir.path(),
        &diff4_text(&[
            ("coulomb_friction_nm = 0.09 ", "coulomb_friction_nm = 0.11 "),
            (
                "lateral_friction_coefficient = 1.5 ",
                "lateral_friction_coefficient = 1.2 ",
            ),
            (
                "reflected_inertia_kg_m2 = 0.012 ",
                "reflected_inertia_kg_m2 = 0.015 ",
            ),
        ]),
    );
    assert!(drops > 50, "{drops}");
    assert!(rec.attachment("mock-robot.toml").is_some());
    let data = RecordingFit::of_recording(&rec, "run.mcap").unwrap();
    assert_eq!(data.configuration, "diff4");
    let free: Vec<FreeParameter> = [
        "motor.coulomb_friction_nm",
        "ground.lateral_friction_coefficient",
        "motor.reflected_inertia_kg_m2",
    ]
    .iter()
    .map(|n| FreeParameter::parse(n).unwrap())
    .collect();
    let outcome = fit_recording(&start, &data, &free).unwrap();
    println!(
        "{} model runs, lag {:.2} ms (analysis {:.2} ms), RMS {:?} -> {:?} A",
        outcome.runs,
        outcome.lag_s * 1e3,
        outcome.start_lag_s * 1e3,
        outcome.rms_start_a,
        outcome.rms_fitted_a
    );
    assert_within_ten_percent(&outcome.values, &truth);
    for v in &outcome.values {
        // The start was off by 20-25 %: the fit moved.
        let want = get(&truth, &v.name);
        assert!((v.start - want).abs() / want > 0.15, "{}", v.name);
    }
    // The injected 7.5 ms and what the chain adds (under 4 ms, hil/tests/lockstep.rs).
    assert!(
        outcome.lag_s > 0.0075 && outcome.lag_s < 0.0115,
        "{}",
        outcome.lag_s
    );
    for (before, after) in outcome.rms_start_a.iter().zip(&outcome.rms_fitted_a) {
        assert!(after < before, "RMS {before} -> {after} A");
    }
    // What the currents do not see is refused by name: diff4 has no rollers.
    let err = fit_recording(
        &start,
        &data,
        &[FreeParameter::parse("ground.roller_friction_coefficient").unwrap()],
    )
    .unwrap_err();
    assert!(
        matches!(&err, HilError::IllPosed { parameter, .. } if parameter == "ground.roller_friction_coefficient"),
        "{err}"
    );
    // The recording fixes the commands, so the path's own parameters are not the robot's.
    let err = fit_recording(
        &start,
        &data,
        &[FreeParameter::parse("trajectory.acceleration_m_s2").unwrap()],
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("which the recording fixes"),
        "{err}"
    );
}

/// diff4's drive modules as the source measured them on the real robot: the left-front and
/// left-rear (M1, M3) draw about twice what M2 and M4 draw going straight (0.136 against
/// 0.07 A). Here each module has its own idle current and M2 its own gearbox friction.
fn diff4_modules_apart(p: &mut Params) {
    for (wheel, idle) in [("M1", 0.09), ("M2", 0.03), ("M3", 0.085), ("M4", 0.025)] {
        set(p, &format!("wheels.{wheel}.idle_current_a"), idle);
    }
    set(p, "wheels.M2.coulomb_friction_nm", 0.06);
}

#[test]
fn each_modules_own_idle_current_and_friction_are_fitted_back_within_two_percent() {
    let mut truth = short("diff4");
    diff4_modules_apart(&mut truth);
    // A wheel's own values are its motor's; the others keep the shared ones.
    assert_eq!(truth.motor_of(1).idle_current_a, 0.03);
    assert_eq!(truth.motor_of(1).coulomb_friction_nm, 0.06);
    assert_eq!(
        truth.motor_of(0).coulomb_friction_nm,
        truth.motor.coulomb_friction_nm
    );
    let targets = targets_from(&truth, &[MoveKind::Straight, MoveKind::Turn]);
    // Each module's steady current is its own: M1 and M3 draw more than M2 and M4.
    let figures = fit::evaluate(&truth, &targets).unwrap();
    let steady = |label: &str| {
        figures
            .iter()
            .find(|f| f.label == label && f.quantity == "steady")
            .and_then(|f| f.model_a)
            .unwrap()
    };
    assert!(steady("straight M1") > steady("straight M2") + 0.05);
    assert!(steady("straight M3") > steady("straight M4") + 0.05);

    // Start from the shared file, every module alike.
    let start = short("diff4");
    let free_names = [
        "wheels.M1.idle_current_a",
        "wheels.M2.idle_current_a",
        "wheels.M3.idle_current_a",
        "wheels.M4.idle_current_a",
        "wheels.M2.coulomb_friction_nm",
    ];
    let free: Vec<FreeParameter> = free_names
        .iter()
        .map(|n| FreeParameter::parse(n).unwrap())
        .collect();
    // A wheel's own parameter takes the shared one's bounds.
    assert_eq!((free[0].lo, free[0].hi), (0.0, 0.5));
    let outcome = fit::fit(&start, &targets, &free).unwrap();
    for v in &outcome.values {
        let want = get(&truth, &v.name);
        let rel = (v.value - want).abs() / want;
        println!(
            "{}: fitted {} vs truth {want} (start {})",
            v.name, v.value, v.start
        );
        assert!(rel < 0.02, "{}: fitted {} vs truth {want}", v.name, v.value);
        assert!(v.sigma.is_some_and(|s| s.is_finite()), "{v:?}");
        // The start was the shared value, which that wheel had.
        assert_eq!(v.start, get(&start, &v.name), "{}", v.name);
    }
    assert!(outcome.figures.iter().all(|f| f.within()));

    // With every module's own idle current free, the shared one moves nothing: refused by name.
    let mut with_shared = free.clone();
    with_shared.push(FreeParameter::parse("motor.idle_current_a").unwrap());
    let err = fit::fit(&start, &targets, &with_shared).unwrap_err();
    match &err {
        HilError::IllPosed { parameter, .. } => assert_eq!(parameter, "motor.idle_current_a"),
        other => panic!("expected IllPosed, got {other}"),
    }
    // A wheel the configuration does not have is named, with the ones it has.
    let err = fit::fit(
        &start,
        &targets,
        &[FreeParameter::parse("wheels.M7.idle_current_a").unwrap()],
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("no wheel \"M7\"") && err.contains("M1, M2, M3, M4"),
        "{err}"
    );
    // Only the motor parameters a module may have of its own are per wheel.
    let err = FreeParameter::parse("wheels.M1.gear_ratio").unwrap_err();
    assert!(matches!(err, HilError::UnknownParameter { .. }), "{err}");
    assert!(
        err.to_string().contains("wheels.<wheel>.idle_current_a"),
        "{err}"
    );
}

#[test]
fn a_modules_own_fitted_value_gets_a_line_in_its_wheel_entry_and_reads_back() {
    let text = Params::builtin_toml("diff4").unwrap();
    let values = [
        fit::FittedValue {
            name: "wheels.M2.idle_current_a".into(),
            start: 0.0359,
            value: 0.0712,
            sigma: Some(0.003),
            lo: 0.0,
            hi: 0.5,
        },
        fit::FittedValue {
            name: "motor.idle_current_a".into(),
            start: 0.0359,
            value: 0.13,
            sigma: None,
            lo: 0.0,
            hi: 0.5,
        },
    ];
    let note = "run.mcap (4000 samples, lag 9.1 ms), 2026-12-25";
    let out = fit::rewrite_params(text, &values, note).unwrap();
    assert_eq!(out.lines().count(), text.lines().count() + 1);
    // The new line is in M2's entry (after its last value, before M3's entry).
    let lines: Vec<&str> = out.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.starts_with("idle_current_a = 0.0712"))
        .unwrap();
    let m2 = lines
        .iter()
        .position(|l| l.starts_with("name = \"M2\""))
        .unwrap();
    let m3 = lines
        .iter()
        .position(|l| l.starts_with("name = \"M3\""))
        .unwrap();
    assert!(m2 < at && at < m3, "{m2} {at} {m3}");
    assert!(lines[at + 1].trim().is_empty() || lines[at + 1].starts_with('#'));
    assert_eq!(
        lines[at],
        format!("idle_current_a = 0.0712  # fitted: {note}; ± 0.003; was 0.0359 (the shared [motor] idle_current_a)")
    );
    let back = Params::from_toml_str(&out, Path::new("x")).unwrap();
    assert_eq!(back.motor.idle_current_a, 0.13);
    assert_eq!(back.motor_of(1).idle_current_a, 0.0712);
    assert_eq!(back.motor_of(0).idle_current_a, 0.13);
    // Fitted again, the line is rewritten in place, its origin kept.
    let again = [fit::FittedValue {
        value: 0.07,
        start: 0.0712,
        ..values[0].clone()
    }];
    let out2 = fit::rewrite_params(&out, &again, "second run").unwrap();
    assert_eq!(out2.lines().count(), out.lines().count());
    let line = out2
        .lines()
        .find(|l| l.starts_with("idle_current_a = 0.07 "))
        .unwrap();
    assert!(
        line.ends_with("was 0.0712 (run.mcap (4000 samples, lag 9.1 ms), 2026-12-25; ± 0.003)"),
        "{line}"
    );
}

#[test]
fn a_modules_own_value_written_before_its_name_is_rewritten_in_place() {
    // TOML lets `name` come last in a wheel entry: M2's own idle current stands above it.
    let text = Params::builtin_toml("diff4").unwrap().replacen(
        "[[wheels]]\nname = \"M2\"  # front right\n",
        "[[wheels]]\nidle_current_a = 0.05  # assumed: this module's own\nname = \"M2\"  # front right\n",
        1,
    );
    let values = [fit::FittedValue {
        name: "wheels.M2.idle_current_a".into(),
        start: 0.05,
        value: 0.0712,
        sigma: Some(0.003),
        lo: 0.0,
        hi: 0.5,
    }];
    let out = fit::rewrite_params(&text, &values, "run.mcap").unwrap();
    assert_eq!(out.lines().count(), text.lines().count());
    assert!(out.contains(
        "idle_current_a = 0.0712  # fitted: run.mcap; ± 0.003; was 0.05 (assumed: this module's own)\nname = \"M2\""
    ), "{out}");
    let back = Params::from_toml_str(&out, Path::new("x")).unwrap();
    assert_eq!(back.motor_of(1).idle_current_a, 0.0712);
}

#[test]
fn a_mock_rig_whose_modules_differ_is_fitted_back_module_by_module_within_ten_percent() {
    use rig_hil::fit::{fit_recording, RecordingFit};

    let dir = tempfile::tempdir().unwrap();
    // The replayed model: the shipped diff4, every module alike. The mock robot: each module
    // with its own idle current, as the source's measured diff4 (M1, M3 above M2, M4).
    let own_idle = [("M1", 0.09), ("M2", 0.02), ("M3", 0.08), ("M4", 0.025)];
    let mut truth_text = diff4_text(&[]);
    for (wheel, idle) in own_idle {
        let name_line = format!("name = \"{wheel}\"");
        let at = truth_text.find(&name_line).unwrap();
        let end = at + truth_text[at..].find('\n').unwrap();
        truth_text.insert_str(
            end,
            &format!("\nidle_current_a = {idle}  # assumed: this module's own"),
        );
    }
    let (truth, start, rec, _) = mock_rig_recording(dir.path(), &truth_text);
    assert_eq!(truth.motor_of(1).idle_current_a, 0.02);
    let data = RecordingFit::of_recording(&rec, "run.mcap").unwrap();
    let free: Vec<FreeParameter> = own_idle
        .iter()
        .map(|(w, _)| FreeParameter::parse(&format!("wheels.{w}.idle_current_a")).unwrap())
        .collect();
    let outcome = fit_recording(&start, &data, &free).unwrap();
    assert_within_ten_percent(&outcome.values, &truth);
    for (before, after) in outcome.rms_start_a.iter().zip(&outcome.rms_fitted_a) {
        assert!(after < before, "RMS {before} -> {after} A");
    }
}

#[test]
fn a_modules_own_assumed_value_is_free_by_default() {
    let text = Params::builtin_toml("diff4").unwrap().replacen(
        "name = \"M3\"  # rear left\n",
        "name = \"M3\"  # rear left\nidle_current_a = 0.2  # assumed: this module's own\n",
        1,
    );
    let free = fit::assumed_parameters(&text);
    assert!(
        free.contains(&"wheels.M3.idle_current_a".to_owned()),
        "{free:?}"
    );
    // Its mounting is not fittable, and the shared ones are still there.
    assert!(!free.iter().any(|n| n.ends_with(".x_m")), "{free:?}");
    assert!(
        free.contains(&"body.yaw_inertia_kg_m2".to_owned()),
        "{free:?}"
    );
    for name in &free {
        FreeParameter::parse(name).unwrap();
    }
    // An entry that names its wheel after its values (TOML allows it) is read whole.
    let late = text.replacen(
        "name = \"M3\"  # rear left\nidle_current_a = 0.2  # assumed: this module's own\n",
        "idle_current_a = 0.2  # assumed: this module's own\nname = \"M3\"  # rear left\n",
        1,
    );
    assert_ne!(late, text);
    assert_eq!(fit::assumed_parameters(&late), free);
}

#[test]
fn the_default_mock_robots_extra_friction_covers_each_modules_own() {
    let mut model = short("diff4");
    diff4_modules_apart(&mut model);
    let truth = rig_hil::mock_robot::MockRobotOptions::default().true_params(&model);
    // 20 % more on every friction, a module's own included; idle currents untouched.
    assert!((truth.motor_of(1).coulomb_friction_nm - 1.2 * 0.06).abs() < 1e-12);
    assert!(
        (truth.motor_of(0).coulomb_friction_nm - 1.2 * model.motor.coulomb_friction_nm).abs()
            < 1e-12
    );
    assert_eq!(truth.motor_of(1).idle_current_a, 0.03);
}
