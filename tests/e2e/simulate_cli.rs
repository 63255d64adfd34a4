//! `rig simulate` as a user runs it: the documented `--json` keys of all five configurations, and
//! user path files of both kinds (timed twists, waypoints) driven to where the file says.

use std::path::Path;

use serde_json::Value;

use crate::util::{rig, run};

/// The five configurations in the order `--all` runs them, with their wheel counts.
const CONFIGURATIONS: [(&str, usize); 5] = [
    ("diff2", 2),
    ("diff4", 4),
    ("omni3", 3),
    ("omni4", 4),
    ("mecanum4", 4),
];

/// The least idle current (`idle_current_a`, fitted per configuration) of the shipped files,
/// A: a floor for any wheel's steady current while it drives.
const IDLE_CURRENT_A: f64 = 0.004;

/// The configuration's own idle current, A.
fn idle_current_a(name: &str) -> f64 {
    rig_hil::Params::builtin(name).unwrap().motor.idle_current_a
}

fn number(value: &Value, key: &str) -> f64 {
    value[key]
        .as_f64()
        .unwrap_or_else(|| panic!("`{key}` is not a number in {value}"))
}

#[test]
fn simulate_all_json_has_the_documented_keys_for_all_five() {
    let out = run(rig().args(["simulate", "--all", "--json"]));
    let json: Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    let runs = json.as_array().expect("a JSON array");
    let names: Vec<&str> = runs
        .iter()
        .map(|r| r["configuration"].as_str().unwrap())
        .collect();
    assert_eq!(names, CONFIGURATIONS.map(|(n, _)| n));
    // The square, moves back to back: for the differential configurations 4 × 5 s straight and
    // 3 × π/2 s turn, for the holonomic ones 4 × 5 s (forward, sideways, back, sideways), then
    // 1 s to settle.
    for (r, (name, wheel_count)) in runs.iter().zip(CONFIGURATIONS) {
        let square_s = if name.starts_with("diff") {
            4.0 * 5.0 + 3.0 * std::f64::consts::FRAC_PI_2 + 1.0
        } else {
            4.0 * 5.0 + 1.0
        };
        let duration_s = number(r, "duration_s");
        assert!(
            duration_s <= square_s && square_s - duration_s < 0.005,
            "{name}: {duration_s} s"
        );
        let energy = &r["energy_j"];
        let (signed, absolute, positive) = (
            number(energy, "signed"),
            number(energy, "absolute"),
            number(energy, "positive"),
        );
        assert!(
            absolute >= positive && positive >= signed && signed > 0.0,
            "{name}: {energy}"
        );
        let mean_power_w = number(r, "mean_power_w");
        assert!(
            (mean_power_w - absolute / duration_s).abs() < 1e-9 * mean_power_w,
            "{name}: mean power {mean_power_w} W vs {absolute} J / {duration_s} s"
        );
        // At least the standby current on every wheel for the whole run, 12 V.
        let idle_j = wheel_count as f64 * 12.0 * idle_current_a(name) * duration_s;
        assert!(
            absolute > idle_j,
            "{name}: {absolute} J below idle {idle_j} J"
        );
        let wheels = r["wheels"].as_array().expect("wheels array");
        assert_eq!(wheels.len(), wheel_count, "{name}");
        let mut wheel_sum_j = 0.0;
        for (k, w) in wheels.iter().enumerate() {
            assert_eq!(w["name"], format!("M{}", k + 1));
            let steady = number(w, "steady_current_a");
            let peak = number(w, "peak_current_a");
            assert!(
                steady > IDLE_CURRENT_A && peak >= steady,
                "{name} M{}: steady {steady} A, peak {peak} A",
                k + 1
            );
            let e = &w["energy_j"];
            for key in ["signed", "absolute", "positive"] {
                assert!(number(e, key) > 0.0, "{name} M{}: energy_j.{key}", k + 1);
            }
            wheel_sum_j += number(e, "absolute");
        }
        assert!(
            (wheel_sum_j - absolute).abs() < 1e-9 * absolute,
            "{name}: wheels {wheel_sum_j} J vs total {absolute} J"
        );
    }
}

/// The last CSV row's world pose `(x m, y m, yaw rad)`, checking the header names them.
fn last_pose_in_csv(path: &Path) -> [f64; 3] {
    let text = std::fs::read_to_string(path).expect("the CSV was written");
    let mut lines = text.lines();
    let header = lines.next().expect("a header");
    assert!(header.starts_with("t_s,x_m,y_m,yaw_rad,"), "{header}");
    let last = lines.last().expect("at least one row");
    let fields: Vec<f64> = last
        .split(',')
        .skip(1)
        .take(3)
        .map(|f| f.parse().unwrap())
        .collect();
    [fields[0], fields[1], fields[2]]
}

/// `final pose: x 0.500 m, y 0.400 m, yaw 57.3°` → `(x m, y m, yaw °)`.
fn final_pose_in_table(stdout: &str) -> [f64; 3] {
    let line = stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("final pose: "))
        .unwrap_or_else(|| panic!("no final pose in {stdout}"));
    let numbers: Vec<f64> = line
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
        .filter(|s| !s.is_empty() && *s != "-")
        .map(|s| s.parse().unwrap())
        .collect();
    assert_eq!(numbers.len(), 3, "{line}");
    [numbers[0], numbers[1], numbers[2]]
}

#[test]
fn simulate_drives_a_timed_twist_file_to_where_it_says() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("twists.csv");
    // From rest to rest each time, so each move covers twist × duration (docs/model.md):
    // forward 0.1 m/s × 5 s = 0.5 m, strafe left 0.1 m/s × 4 s = 0.4 m, turn 0.5 rad/s × 2 s.
    std::fs::write(
        &path,
        "t_s,vx_m_s,vy_m_s,wz_rad_s\n\
         # forward, strafe left, turn; the last row ends the path\n\
         0,0,0,0\n0.5,0.1,0,0\n5.5,0,0,0\n6.0,0,0.1,0\n10.0,0,0,0\n10.5,0,0,0.5\n12.5,0,0,0\n\
         13.0,0,0,0\n",
    )
    .unwrap();
    let csv = dir.path().join("sim.csv");
    let out = run(rig()
        .args(["simulate", "--config", "omni4", "--path"])
        .arg(&path)
        .arg("--out")
        .arg(&csv));
    let stdout = String::from_utf8_lossy(&out.stdout);
    // Which file it wrote, on stderr (stdout is the table).
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("rig simulate: wrote {}", csv.display())),
        "{stderr}"
    );
    // The path is named after the file; 13 s of path and 1 s to settle.
    assert!(stdout.starts_with("omni4 on twists: 14.00 s,"), "{stdout}");
    let [x, y, yaw_deg] = final_pose_in_table(&stdout);
    assert_eq!([x, y, yaw_deg], [0.5, 0.4, 57.3], "{stdout}"); // 1 rad = 57.3°
    let [x, y, yaw] = last_pose_in_csv(&csv);
    assert!(
        (x - 0.5).abs() < 2e-3 && (y - 0.4).abs() < 2e-3 && (yaw - 1.0).abs() < 2e-3,
        "ended at {x} m, {y} m, {yaw} rad"
    );
}

#[test]
fn simulate_drives_a_waypoint_file_to_its_last_waypoint() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("waypoints.csv");
    // World-frame waypoints: 0.5 m along x, a quarter turn on the spot, then 0.4 m along world
    // y, which after the turn is the body's forward. Repeated waypoints hold still.
    std::fs::write(
        &path,
        "t_s,x_m,y_m,yaw_rad\n\
         0,0,0,0\n0.5,0,0,0\n5.5,0.5,0,0\n6.0,0.5,0,0\n\
         8.0,0.5,0,1.5707963267948966\n8.5,0.5,0,1.5707963267948966\n\
         12.5,0.5,0.4,1.5707963267948966\n13.0,0.5,0.4,1.5707963267948966\n",
    )
    .unwrap();
    let out = run(rig()
        .args(["simulate", "--config", "omni4", "--json", "--path"])
        .arg(&path));
    let json: Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    let r = &json[0];
    assert_eq!(r["configuration"], "omni4");
    assert_eq!(r["path"], "waypoints");
    let pose = &r["final_pose_world"];
    let (x, y, yaw_deg) = (
        number(pose, "x_m"),
        number(pose, "y_m"),
        number(pose, "yaw_deg"),
    );
    assert!(
        (x - 0.5).abs() < 2e-3 && (y - 0.4).abs() < 2e-3 && (yaw_deg - 90.0).abs() < 0.1,
        "ended at {x} m, {y} m, {yaw_deg}°"
    );
    // The straights ran: the body's forward legs show as straights with a steady current.
    for w in r["wheels"].as_array().unwrap() {
        assert!(number(&w["straight"], "steady_current_a") > IDLE_CURRENT_A);
        assert!(number(&w["turn"], "steady_current_a") > IDLE_CURRENT_A);
    }
}
