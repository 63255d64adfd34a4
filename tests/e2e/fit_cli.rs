//! `rig fit --recording` from the command line: a mock-rig HIL recording whose mock robot has
//! its own parameter file, fitted back, the fitted file written with `fitted:` lines.

use crate::hil_cli::file_of;
use crate::util::{repo, rig, run};

/// diff4 on the short square (0.4 m sides, which keeps a fit's model runs quick), written to
/// `dir/diff4-short.toml`: the file's path and its text.
fn short_diff4(dir: &std::path::Path) -> (std::path::PathBuf, String) {
    let text = rig_hil::Params::builtin_toml("diff4")
        .unwrap()
        .replace("side_m = 1.0 ", "side_m = 0.4 ");
    let path = dir.join("diff4-short.toml");
    std::fs::write(&path, &text).unwrap();
    (path, text)
}

#[test]
fn fit_recording_writes_a_parameter_file_that_says_what_it_was_fitted_to() {
    let dir = tempfile::tempdir().unwrap();
    let (model, base) = short_diff4(dir.path());
    let truth = dir.path().join("truth.toml");
    std::fs::write(
        &truth,
        base.replace("coulomb_friction_nm = 0.09 ", "coulomb_friction_nm = 0.11 ")
            .replace(
                "lateral_friction_coefficient = 1.5 ",
                "lateral_friction_coefficient = 1.2 ",
            ),
    )
    .unwrap();
    let out = run(rig()
        .args(["hil", "run", "--virtual-time", "--no-analyze", "--config"])
        .arg(repo("configs/mock-diff4.toml"))
        .arg("--model")
        .arg(&model)
        .arg("--robot-params")
        .arg(&truth)
        .arg("--out")
        .arg(dir.path()));
    let recording = file_of(&String::from_utf8_lossy(&out.stdout));
    let fitted = dir.path().join("fitted.toml");
    let out = run(rig()
        .args(["fit", "--recording"])
        .arg(&recording)
        .arg("--config")
        .arg(&model)
        .args([
            "--free",
            "motor.coulomb_friction_nm,ground.lateral_friction_coefficient",
        ])
        .arg("--out")
        .arg(&fitted));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("diff4: fitted to "), "{stdout}");
    assert!(stdout.contains("RMS fitted (A)"), "{stdout}");
    assert!(
        stdout.contains(&format!("wrote {}", fitted.display())),
        "{stdout}"
    );
    let text = std::fs::read_to_string(&fitted).unwrap();
    let today = {
        // The date the note carries: the same civil date as the library computes.
        rig_hil::fit::today_utc()
    };
    for key in ["coulomb_friction_nm", "lateral_friction_coefficient"] {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{key} = ")))
            .unwrap();
        let note = format!("# fitted: {} (", recording.display());
        assert!(line.contains(&note), "{line}");
        assert!(line.contains(&format!("), {today}; ± ")), "{line}");
    }
    // The file reads back, with values near the mock robot's.
    let back = rig_hil::Params::from_file(&fitted).unwrap();
    assert!((back.motor.coulomb_friction_nm - 0.11).abs() < 0.011);
    assert!((back.ground.lateral_friction_coefficient - 1.2).abs() < 0.12);
    // A path parameter is refused: the recording fixes the commands.
    let out = rig()
        .args(["fit", "--recording"])
        .arg(&recording)
        .args(["--free", "trajectory.acceleration_m_s2"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("which the recording fixes"), "{stderr}");
}

/// Modules that draw differently: targets per wheel, each module's own idle current fitted by
/// its wheel's name, written into that wheel's entry, and simulated from the written file.
#[test]
fn fit_writes_each_modules_own_idle_current_into_its_wheel_entry() {
    let dir = tempfile::tempdir().unwrap();
    let (model, base) = short_diff4(dir.path());
    let targets = dir.path().join("modules.toml");
    std::fs::write(
        &targets,
        "path = \"square\"\n\
         [[target]]\nconfiguration = \"diff4\"\nsegment = \"straight\"\nwheels = [\"M1\"]\nsteady_a = 0.2\n\
         [[target]]\nconfiguration = \"diff4\"\nsegment = \"straight\"\nwheels = [\"M2\"]\nsteady_a = 0.14\n",
    )
    .unwrap();
    let fitted = dir.path().join("fitted.toml");
    let out = run(rig()
        .args(["fit", "--config"])
        .arg(&model)
        .arg("--targets")
        .arg(&targets)
        .args([
            "--free",
            "wheels.M1.idle_current_a,wheels.M2.idle_current_a",
        ])
        .arg("--out")
        .arg(&fitted));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("wheels.M1.idle_current_a"), "{stdout}");
    assert_eq!(stdout.matches("| yes |").count(), 2, "{stdout}");
    let text = std::fs::read_to_string(&fitted).unwrap();
    // One new line in each of M1's and M2's entries, none elsewhere.
    assert_eq!(text.lines().count(), base.lines().count() + 2);
    let back = rig_hil::Params::from_file(&fitted).unwrap();
    let (m1, m2) = (back.motor_of(0), back.motor_of(1));
    assert!(
        m1.idle_current_a > m2.idle_current_a + 0.05,
        "{m1:?} {m2:?}"
    );
    assert_eq!(back.motor_of(2), back.motor, "M3 keeps the shared motor");
    assert_eq!(back.wheels[0].name, "M1");
    assert!(back.wheels[0].idle_current_a.is_some() && back.wheels[2].idle_current_a.is_none());
    // The written file drives `rig simulate`: M1 draws its fitted 0.2 A going straight.
    let out = run(rig().args(["simulate", "--json", "--config"]).arg(&fitted));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let straight = |i: usize| json[0]["wheels"][i]["straight"]["steady_current_a"].as_f64();
    let (s1, s2) = (straight(0).unwrap(), straight(1).unwrap());
    assert!(
        (s1 - 0.2).abs() < 0.03 && (s2 - 0.14).abs() < 0.021,
        "{s1} {s2}"
    );
}
