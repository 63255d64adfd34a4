//! `rig hil run` and `rig analyze` from the command line: the model's replay and a CSV made by a
//! script (not by rig) on the mock rig, the analysis's JSON, limits and exit codes.

use std::process::Command;

use rig_daq::reader;
use rig_daq::sample::{Quantity, Topic};

use crate::util::{python_has, repo, rig, run, run_python};

/// The summary line's file (`...; file PATH`).
pub(crate) fn file_of(stdout: &str) -> std::path::PathBuf {
    let line = stdout
        .lines()
        .find(|l| l.contains("; file "))
        .expect("a summary line");
    line.rsplit("; file ").next().unwrap().trim().into()
}

/// `rig hil run` of the mock diff2 rig's model replay in virtual time, no analysis, into `dir`:
/// its output and the recording's path.
fn diff2_replay(dir: &std::path::Path) -> (std::process::Output, std::path::PathBuf) {
    let out = run(rig()
        .args(["hil", "run", "--virtual-time", "--no-analyze", "--config"])
        .arg(repo("configs/mock-diff2.toml"))
        .arg("--out")
        .arg(dir));
    let file = file_of(&String::from_utf8_lossy(&out.stdout));
    (out, file)
}

#[test]
fn hil_run_replays_the_model_records_and_analyses() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(rig()
        .args(["hil", "run", "--virtual-time", "--config"])
        .arg(repo("configs/mock-omni3.toml"))
        .arg("--out")
        .arg(dir.path()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("stopped: path finished"), "{stdout}");
    assert!(stdout.contains("omni3: lag "), "{stdout}");
    let file = file_of(&stdout);
    let rec = reader::read(&file).unwrap();
    // omni3's square (forward, sideways, back, sideways back, no stops): 4201 ticks.
    for n in 1..=3u8 {
        assert!(rec.samples_of(Topic::new(n, Quantity::Simulated)).count() > 4000);
    }
    // The report sits beside the recording; the JSON carries the issue's fields.
    let report = file.with_file_name(format!(
        "{}.report/report.md",
        file.file_stem().unwrap().to_string_lossy()
    ));
    assert!(report.exists(), "{}", report.display());
    let out = run(rig()
        .arg("analyze")
        .arg(&file)
        .arg("--json")
        .arg("--out")
        .arg(dir.path().join("r")));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "lag_s",
        "drift_ppm",
        "wheels",
        "energy_j",
        "energy_rel_error_pct",
        "limits",
    ] {
        assert!(v.get(key).is_some(), "{key} missing: {v}");
    }
    for which in ["simulated", "measured"] {
        for method in ["signed", "absolute", "positive"] {
            assert!(
                v["energy_j"][which][method].as_f64().unwrap() > 0.0,
                "{which} {method}"
            );
        }
    }
    assert_eq!(v["wheels"].as_array().unwrap().len(), 3);
    // A limit that fails gives exit code 3 and says FAIL.
    let out = rig()
        .arg("analyze")
        .arg(&file)
        .args(["--limit", "mean_error_pct=0.001", "--out"])
        .arg(dir.path().join("r2"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&out.stdout).contains("FAIL"));
}

#[test]
fn a_csv_of_commands_made_by_a_script_replays_and_is_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("commands.csv");
    // awk, not rig: 4 s of a speed ramp on both wheels of diff2 and a simulated current.
    let status = Command::new("awk")
        .arg(
            "BEGIN { print \"time_s,wheel1_rad_s,wheel2_rad_s,wheel1_a,wheel2_a\"; \
             for (i = 0; i <= 400; i++) { t = i * 0.01; w = (t < 2) ? 2 * t : 4 - 2 * (t - 2); \
             printf \"%.2f,%.3f,%.3f,%.3f,%.3f\\n\", t, w, -w, 0.1 + 0.05 * w, 0.1 + 0.05 * w } }",
        )
        .stdout(std::fs::File::create(&csv).unwrap())
        .status()
        .unwrap();
    assert!(status.success());
    let out = run(rig()
        .args(["hil", "run", "--virtual-time", "--no-analyze", "--config"])
        .arg(repo("configs/mock-diff2.toml"))
        .arg("--sim")
        .arg(&csv)
        .arg("--out")
        .arg(dir.path()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let rec = reader::read(file_of(&stdout)).unwrap();
    // 4 s at 5 ms: 801 ticks; the commands are the file's, held from row to row.
    let cmd: Vec<_> = rec.samples_of(Topic::new(2, Quantity::Command)).collect();
    assert_eq!(cmd.len(), 801);
    assert!((cmd[100].value - (-1.0)).abs() < 1e-9, "{}", cmd[100].value);
    assert!((cmd[400].value - (-4.0)).abs() < 1e-9, "{}", cmd[400].value);
    assert!(rec.attachment("replay.csv").is_some());
    // A CSV carries no model: nothing on /model/pose or /model/twist.
    assert!(rec.pose.is_empty() && rec.twist.is_empty());
    // The mock robot turned: the right wheel (−w) and left (+w) spin it on the spot.
    let cur: Vec<_> = rec.samples_of(Topic::new(1, Quantity::Current)).collect();
    assert!(cur.len() > 790);
    // A broken CSV is refused before anything runs, with its line and column.
    std::fs::write(
        &csv,
        "time_s,wheel1_rad_s,wheel2_rad_s\n0,1,1\n0.1,1,oops\n",
    )
    .unwrap();
    let out = rig()
        .args(["hil", "run", "--virtual-time", "--config"])
        .arg(repo("configs/mock-diff2.toml"))
        .arg("--sim")
        .arg(&csv)
        .arg("--out")
        .arg(dir.path().join("never"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("commands.csv:3:") && stderr.contains("`oops`"),
        "{stderr}"
    );
    assert!(!dir.path().join("never").exists());
}

#[test]
fn analyze_compares_csv_logs() {
    let dir = tempfile::tempdir().unwrap();
    let (sim, meas) = (dir.path().join("sim.csv"), dir.path().join("meas.csv"));
    let mut s = String::from("time_s,wheel1\n");
    let mut m = String::from("time_ms,wheel1_ma\n");
    for k in 0..4000 {
        let t = k as f64 * 0.005;
        let i = |t: f64| if (t % 4.0) < 1.0 { 1.5 } else { 0.3 };
        s.push_str(&format!("{t:.3},{:.4}\n", i(t)));
        // 10 % more, 20 ms late, at 2 ms steps from another start.
        let tm = 0.1 + k as f64 * 0.002;
        m.push_str(&format!("{:.1},{:.2}\n", tm * 1e3, 1100.0 * i(tm - 0.02)));
    }
    std::fs::write(&sim, s).unwrap();
    std::fs::write(&meas, m).unwrap();
    let out = run(rig()
        .arg("analyze")
        .arg("--sim")
        .arg(&sim)
        .arg("--measured")
        .arg(&meas)
        .arg("--json")
        .arg("--out")
        .arg(dir.path().join("r")));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let lag = v["lag_s"].as_f64().unwrap();
    assert!((lag - 0.02).abs() < 0.001, "{lag}");
    let e = v["wheels"][0]["mean_error_pct"].as_f64().unwrap();
    assert!((e - 10.0).abs() < 0.5, "{e}");
}

#[test]
fn rank_orders_the_example_and_takes_energies_from_analyze_json() {
    let out = run(rig()
        .arg("rank")
        .arg(repo("configs/ahp-example.toml"))
        .arg("--json"));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<&str> = v["alternatives"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["name"].as_str().unwrap())
        .collect();
    assert_eq!(names[0], "omni4", "{v}");
    assert!(v["cr"].as_f64().unwrap() < 0.1 && v["consistent"].as_bool().unwrap());
    // Measured energies from a run that covers only diff2: every alternative needs one.
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("a.json");
    std::fs::write(
        &json,
        r#"{"label":"diff2","energy_j":{"measured":{"absolute":150.0}}}"#,
    )
    .unwrap();
    let out = rig()
        .arg("rank")
        .arg(repo("configs/ahp-example.toml"))
        .arg("--energy")
        .arg(&json)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("`diff4` has no value"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn hil_run_with_a_path_that_is_not_there_says_what_a_path_is() {
    let out = rig()
        .args([
            "hil",
            "run",
            "--virtual-time",
            "--path",
            "nowhere.csv",
            "--config",
        ])
        .arg(repo("configs/mock-diff2.toml"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("`square`, `square-turns`, `square-strafe` or a path CSV file"),
        "{stderr}"
    );
}

#[test]
fn hil_run_prints_a_line_per_move_when_not_on_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    // stderr is a pipe here, not a terminal: no bar, one line per move.
    let (out, file) = diff2_replay(dir.path());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let rec = reader::read(file).unwrap();
    let meta = &rec.metadata["rig"];
    // The moves as the file states them: `KIND FIRST_TICK TICKS`.
    let moves: Vec<(String, u64)> = (1..)
        .map_while(|i| meta.get(&format!("hil.move.{i}")))
        .map(|v| {
            let p: Vec<&str> = v.split_whitespace().collect();
            (p[0].to_string(), p[1].parse().unwrap())
        })
        .collect();
    // diff2's square: four straights and three turns.
    assert_eq!(moves.len(), 7, "{meta:?}");
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("rig hil run: "))
        .collect();
    assert_eq!(lines.len(), moves.len(), "{stderr}");
    let total_s = 5143.0 * 0.005;
    for (i, (line, (kind, first))) in lines.iter().zip(&moves).enumerate() {
        let expected = format!(
            "rig hil run: {:.2} s of {total_s:.2} s, tick {first}, move {} of 7: {kind}",
            *first as f64 * 0.005,
            i + 1
        );
        assert_eq!(*line, expected);
    }
}

/// The figures of `rig analyze --json` that do not depend on the input's format.
fn figures(v: &serde_json::Value) -> Vec<(String, f64)> {
    let mut out = vec![("lag_s".to_string(), v["lag_s"].as_f64().unwrap())];
    for w in v["wheels"].as_array().unwrap() {
        for key in ["lag_s", "mean_error_pct", "std_error_pct", "rmse_a"] {
            out.push((format!("{} {key}", w["name"]), w[key].as_f64().unwrap()));
        }
    }
    for which in ["simulated", "measured"] {
        for method in ["signed", "absolute", "positive"] {
            let e = v["energy_j"][which][method].as_f64().unwrap();
            out.push((format!("energy {which} {method}"), e));
        }
    }
    out
}

#[test]
fn an_mcap_recording_and_the_same_data_as_csv_give_the_same_figures() {
    let dir = tempfile::tempdir().unwrap();
    let (_, file) = diff2_replay(dir.path());
    let analyze = |args: &[&std::ffi::OsStr], out: &str| -> serde_json::Value {
        let o = run(rig()
            .arg("analyze")
            .args(args)
            .args(["--json", "--supply-v", "12", "--out"])
            .arg(dir.path().join(out)));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let from_mcap = analyze(&[file.as_os_str()], "r-mcap");
    // The same traces, the ones the MCAP path reads (measured on host time through each
    // module's fitted clock), written as the CSV logs a lab would have.
    let input = rig_hil::recording::run_input(&file).unwrap();
    assert_eq!(input.wheels.len(), 2);
    let mut sim = String::from("time_s,wheel1,wheel2\n");
    let (s1, s2) = (&input.wheels[0].simulated, &input.wheels[1].simulated);
    assert_eq!(s1.time_s, s2.time_s);
    for (k, t) in s1.time_s.iter().enumerate() {
        sim.push_str(&format!("{t:.9},{},{}\n", s1.current_a[k], s2.current_a[k]));
    }
    // Measured: one row per time, each wheel's cell empty where its module had no sample.
    let mut rows: std::collections::BTreeMap<String, [Option<f64>; 2]> = Default::default();
    for (w, pair) in input.wheels.iter().enumerate() {
        for (t, i) in pair.measured.time_s.iter().zip(&pair.measured.current_a) {
            rows.entry(format!("{:020.9}", t + 1000.0)).or_default()[w] = Some(*i);
        }
    }
    let mut meas = String::from("time_s,wheel1,wheel2\n");
    for (t, cells) in &rows {
        let t: f64 = t.parse::<f64>().unwrap() - 1000.0;
        let cell = |c: Option<f64>| c.map_or(String::new(), |v| v.to_string());
        meas.push_str(&format!("{t:.9},{},{}\n", cell(cells[0]), cell(cells[1])));
    }
    let (sim_csv, meas_csv) = (dir.path().join("sim.csv"), dir.path().join("meas.csv"));
    std::fs::write(&sim_csv, sim).unwrap();
    std::fs::write(&meas_csv, meas).unwrap();
    let from_csv = analyze(
        &[
            "--sim".as_ref(),
            sim_csv.as_os_str(),
            "--measured".as_ref(),
            meas_csv.as_os_str(),
        ],
        "r-csv",
    );
    let (a, b) = (figures(&from_mcap), figures(&from_csv));
    assert_eq!(a.len(), b.len());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        // The CSV's times are written to the nanosecond: equal to rounding.
        assert!(
            (x - y).abs() <= 1e-6 * x.abs().max(1e-3),
            "{name}: MCAP {x}, CSV {y}"
        );
    }
    // And the figures are a real comparison, not two empty ones.
    assert!(a[0].1.abs() > 1e-4, "lag {}", a[0].1);
}

#[test]
fn a_model_replay_records_the_models_pose_and_twist_every_tick() {
    let dir = tempfile::tempdir().unwrap();
    let (_, file) = diff2_replay(dir.path());
    let rec = reader::read(&file).unwrap();
    let commands = rec.samples_of(Topic::new(1, Quantity::Command)).count();
    let body = rec.body();
    python_pose_check(&file, &body);
    // One pose and one twist per tick, stamped with the tick, as the commands are.
    assert_eq!(rec.pose.len(), commands);
    assert_eq!(body.len(), commands);
    assert!(body.iter().enumerate().all(|(k, b)| b.tick == k as u64));
    // diff2's square: out along +x, three quarter turns to the left, back to the start.
    let max_x = body.iter().map(|b| b.x_m).fold(f64::MIN, f64::max);
    let max_y = body.iter().map(|b| b.y_m).fold(f64::MIN, f64::max);
    assert!((max_x - 1.0).abs() < 0.03, "max x {max_x}");
    assert!((max_y - 1.0).abs() < 0.03, "max y {max_y}");
    let last = body.last().unwrap();
    assert!(last.x_m.hypot(last.y_m) < 0.03, "{last:?}");
    let turned = last.heading_rad - 3.0 * std::f64::consts::FRAC_PI_2;
    assert!(turned.abs() < 0.03, "{last:?}");
    // A differential drive never moves sideways; it turns counter-clockwise here (the body's
    // dynamics overshoot a little as a turn ends: a few % of the turn rate backwards).
    assert!(body.iter().all(|b| b.vy_m_s.abs() < 1e-9));
    let max_omega = body.iter().map(|b| b.omega_rad_s).fold(f64::MIN, f64::max);
    let min_omega = body.iter().map(|b| b.omega_rad_s).fold(f64::MAX, f64::min);
    assert!(max_omega > 0.5, "{max_omega}");
    assert!(min_omega > -0.1 * max_omega, "{min_omega} vs {max_omega}");
    // The pose is the integral of the twist (world frame): rebuild x and y from it.
    let dt = 0.005;
    let (mut x, mut y) = (0.0, 0.0);
    for w in body.windows(2) {
        let h = 0.5 * (w[0].heading_rad + w[1].heading_rad);
        let v = 0.5 * (w[0].vx_m_s + w[1].vx_m_s);
        x += v * h.cos() * dt;
        y += v * h.sin() * dt;
    }
    assert!(
        (x - last.x_m).abs() < 0.01 && (y - last.y_m).abs() < 0.01,
        "({x}, {y}) vs {last:?}"
    );
}

/// Read `/model/pose` and `/model/twist` with the Python `mcap` package and compare every record
/// with rig's body states: same ticks, the same doubles.
fn python_pose_check(file: &std::path::Path, body: &[rig_daq::sample::BodyState]) {
    if !python_has("mcap.reader") {
        return;
    }
    let script = r#"
import json, sys
from mcap.reader import make_reader
out = {}
with open(sys.argv[1], "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages(topics=["/model/pose", "/model/twist"]):
        t = out.setdefault(channel.topic, {"schema": schema.name, "encoding": schema.encoding,
                                           "messages": []})
        t["messages"].append(json.loads(message.data))
print(json.dumps(out))
"#;
    let v: serde_json::Value = serde_json::from_str(&run_python(script, file)).unwrap();
    assert_eq!(v["/model/pose"]["schema"], "rig.Pose2D");
    assert_eq!(v["/model/twist"]["schema"], "rig.Twist2D");
    assert_eq!(v["/model/pose"]["encoding"], "jsonschema");
    let poses = v["/model/pose"]["messages"].as_array().unwrap();
    let twists = v["/model/twist"]["messages"].as_array().unwrap();
    assert_eq!((poses.len(), twists.len()), (body.len(), body.len()));
    for ((p, t), b) in poses.iter().zip(twists).zip(body) {
        assert_eq!(p["tick"].as_u64(), Some(b.tick), "{p}");
        assert_eq!(t["tick"].as_u64(), Some(b.tick), "{t}");
        // Python writes a double's shortest round-trip text: equal to the bit.
        let pose = [
            p["x_m"].as_f64(),
            p["y_m"].as_f64(),
            p["heading_rad"].as_f64(),
        ];
        assert_eq!(pose, [Some(b.x_m), Some(b.y_m), Some(b.heading_rad)], "{p}");
        let twist = [
            t["vx_m_s"].as_f64(),
            t["vy_m_s"].as_f64(),
            t["omega_rad_s"].as_f64(),
        ];
        assert_eq!(
            twist,
            [Some(b.vx_m_s), Some(b.vy_m_s), Some(b.omega_rad_s)],
            "{t}"
        );
    }
}
