//! rig's recordings read by Foxglove's own TypeScript libraries (`@mcap/core`, `@foxglove/rosmsg`,
//! `@foxglove/rosmsg2-serialization`, zstd through `@mcap/support`), run by node from
//! `tests/foxglove/read.mjs`, and compared value for value with rig's reader: a `rig record`, a
//! `rig hil run` with the model's pose and twist, and a recording cut short as a killed
//! recorder leaves it.
//!
//! The tests skip (printing why) when `tests/foxglove/node_modules` is missing, unless
//! `RIG_FOXGLOVE_REQUIRED` is set (CI runs `npm ci --prefix tests/foxglove` in setup).

use std::path::Path;
use std::process::Command;

use rig_daq::reader::{self, End, Recording};
use rig_daq::sample::{Sample, Topic};
use serde_json::Value;

use crate::hil_cli::file_of;
use crate::util::{parse_summary, repo, rig, run};

/// Whether node and the packages of `tests/foxglove` are there. When not, the calling test
/// returns early after printing `skipped: …`, unless `RIG_FOXGLOVE_REQUIRED` is set, in which
/// case it fails.
fn foxglove_ready() -> bool {
    let modules = repo("tests/foxglove/node_modules/@mcap/core/package.json");
    let node = Command::new("node").arg("--version").output();
    let why = if !matches!(node, Ok(ref o) if o.status.success()) {
        "node does not run".to_string()
    } else if !modules.exists() {
        format!(
            "{} is missing (npm ci --prefix tests/foxglove)",
            modules.display()
        )
    } else {
        return true;
    };
    assert!(
        std::env::var_os("RIG_FOXGLOVE_REQUIRED").is_none(),
        "RIG_FOXGLOVE_REQUIRED is set but {why}"
    );
    println!("skipped: {why}");
    false
}

/// What `tests/foxglove/read.mjs FILE ARGS` prints, parsed. A script that fails fails the test,
/// with node's error.
fn foxglove_read(file: &Path, args: &[&str]) -> Value {
    let out = Command::new("node")
        .arg(repo("tests/foxglove/read.mjs"))
        .arg(file)
        .args(args)
        .output()
        .expect("node runs");
    assert!(
        out.status.success(),
        "read.mjs failed ({:?}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("read.mjs prints JSON")
}

/// Whether two JSON values are equal, numbers by value (`5000` equals `5000.0`; JSON's shortest
/// decimal text of a double parses back to the same double, so no tolerance).
fn json_eq(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => match (x.as_i64(), y.as_i64()) {
            (Some(i), Some(j)) => i == j,
            _ => match (x.as_u64(), y.as_u64()) {
                (Some(i), Some(j)) => i == j,
                _ => x.as_f64() == y.as_f64(),
            },
        },
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len()
                && x.iter()
                    .all(|(k, v)| y.get(k).is_some_and(|w| json_eq(v, w)))
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(v, w)| json_eq(v, w))
        }
        _ => a == b,
    }
}

/// Assert that Foxglove's decoding of a JSON record equals rig's.
fn assert_json_record(theirs: &Value, ours: &impl serde::Serialize, what: &str) {
    let ours = serde_json::to_value(ours).unwrap();
    assert!(
        json_eq(theirs, &ours),
        "{what}:\nfoxglove {theirs}\nrig      {ours}"
    );
}

/// Assert that a `rig_msgs/msg/Sample` decoded by rosmsg2 equals rig's sample, field by field.
fn assert_sample(m: &Value, s: &Sample) {
    let what = format!("{} tick {}", s.topic.name(), s.tick);
    assert_eq!(m["tick"].as_u64(), Some(s.tick), "{what}: {m}");
    assert_eq!(
        m["host_time_ns"].as_u64(),
        Some(u64::try_from(s.host_time.as_nanos()).unwrap()),
        "{what}: {m}"
    );
    assert_eq!(m["value"].as_f64(), Some(s.value), "{what}: {m}");
    assert_eq!(m["raw"].as_i64(), Some(i64::from(s.raw)), "{what}: {m}");
    assert_eq!(m["unit"], s.unit.symbol(), "{what}: {m}");
    assert_eq!(
        m["has_device_time"],
        s.device_time_us.is_some(),
        "{what}: {m}"
    );
    assert_eq!(m["has_sequence"], s.sequence.is_some(), "{what}: {m}");
    if let Some(d) = s.device_time_us {
        assert_eq!(m["device_time_us"].as_u64(), Some(d), "{what}: {m}");
    }
    if let Some(q) = s.sequence {
        assert_eq!(m["sequence"].as_u64(), Some(q), "{what}: {m}");
    }
}

/// Every topic's message count in Foxglove's reading equals rig's, and the first and last
/// decoded message of each sample topic equals rig's first and last sample of it.
fn assert_topics_match(v: &Value, rec: &Recording) {
    let topics = v["topics"].as_object().unwrap();
    for (topic, n) in &rec.topic_counts {
        assert_eq!(topics[topic]["count"], *n, "{topic}");
    }
    // A channel with no message (`/daq/gaps` of a run that missed no tick) is one rig's reader,
    // which counts messages, does not list.
    for (topic, t) in topics {
        if t["count"] != 0 {
            assert!(rec.topic_counts.contains_key(topic), "{topic} not in rig's");
        }
    }
    for (topic, t) in topics {
        let Some(parsed) = Topic::parse(topic) else {
            continue;
        };
        assert_eq!(t["schema_name"], "rig_msgs/msg/Sample", "{topic}");
        assert_eq!(t["schema_encoding"], "ros2msg", "{topic}");
        assert_eq!(t["message_encoding"], "cdr", "{topic}");
        // rosmsg2 read every message to its last byte: the schema text and the layout agree.
        assert_eq!(t["trailing_bytes"], 0, "{topic}");
        assert_eq!(t["metadata"]["wheel"], parsed.wheel.to_string(), "{topic}");
        let ours: Vec<&Sample> = rec.samples_of(parsed).collect();
        if let (Some(first), Some(last)) = (ours.first(), ours.last()) {
            assert_eq!(t["metadata"]["unit"], first.unit.symbol(), "{topic}");
            assert_sample(&t["first"], first);
            assert_sample(&t["last"], last);
        }
    }
}

/// A 10 s `rig record --virtual-time` of mock-diff2 into `dir`: its file and rig's reading of it.
fn record_diff2(dir: &Path) -> (std::path::PathBuf, Recording) {
    let out = run(rig()
        .args([
            "record",
            "--duration",
            "10s",
            "--virtual-time",
            "--no-stream",
        ])
        .arg("--config")
        .arg(repo("configs/mock-diff2.toml"))
        .arg("--out")
        .arg(dir));
    let (samples, file) = parse_summary(&String::from_utf8_lossy(&out.stdout));
    let rec = reader::read(&file).unwrap();
    assert_eq!(rec.samples.len() as u64, samples);
    (file, rec)
}

#[test]
fn foxglove_reads_a_virtual_time_recording_as_rig_does() {
    if !foxglove_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (file, rec) = record_diff2(dir.path());
    assert_eq!(rec.end, End::Finished);
    let v = foxglove_read(
        &file,
        &["--all", "/wheel/1/current", "--all", "/wheel/2/current"],
    );
    // A finished file: Foxglove seeks by its summary, as it opens a local file.
    assert_eq!(v["reader"], "indexed", "{}", v["indexed_error"]);
    assert_eq!(v["end"]["finished"], true);
    assert_topics_match(&v, &rec);
    let topics = &v["topics"];
    for (topic, n) in &rec.topic_counts {
        assert_eq!(topics[topic]["stats"], *n, "{topic} (summary statistics)");
    }
    // 2000 ticks of 5 ms; each module samples on its own 40 ppm fast clock once commanded.
    assert_eq!(topics["/wheel/1/command"]["count"], 2000);
    let currents = topics["/wheel/1/current"]["count"].as_u64().unwrap();
    assert!((1997..=2000).contains(&currents), "{currents} currents");
    // Every current decoded by rosmsg2 equals rig's sample.
    for n in [1u8, 2] {
        let topic = format!("/wheel/{n}/current");
        let theirs = topics[&topic]["all"].as_array().unwrap();
        let ours: Vec<&Sample> = rec.samples_of(Topic::parse(&topic).unwrap()).collect();
        assert_eq!(theirs.len(), ours.len(), "{topic}");
        for (m, s) in theirs.iter().zip(ours) {
            assert_sample(m, s);
        }
    }
    // The JSON topics: /daq/timing as rig reads it, the last one 2000 ticks, none missed.
    let timing = &topics["/daq/timing"];
    assert_eq!(timing["schema_name"], "rig.Timing");
    assert_eq!(timing["schema_encoding"], "jsonschema");
    assert_eq!(timing["message_encoding"], "json");
    assert_json_record(&timing["first"], &rec.timing[0], "first /daq/timing");
    assert_json_record(
        &timing["last"],
        rec.timing.last().unwrap(),
        "last /daq/timing",
    );
    assert_eq!(timing["last"]["ticks"], 2000);
    assert_eq!(timing["last"]["missed"], 0);
    assert_eq!(timing["last"]["period_us"].as_f64(), Some(5000.0));
    for module in ["m1", "m2"] {
        let health = rec.health.iter().rev().find(|(m, _)| m == module).unwrap();
        let clock = rec.clock.iter().rev().find(|(m, _)| m == module).unwrap();
        let t = format!("/link/{module}/health");
        assert_json_record(&topics[&t]["last"], &health.1, &t);
        let t = format!("/link/{module}/clock");
        assert_json_record(&topics[&t]["last"], &clock.1, &t);
    }
    assert_json_record(
        &topics["/daq/events"]["last"],
        rec.events.last().unwrap(),
        "last /daq/events",
    );
    assert_eq!(topics["/daq/events"]["last"]["kind"], "stop");
    assert_json_record(&v["metadata"], &rec.metadata, "metadata");
    assert_eq!(v["metadata"]["rig"]["rig.configuration"], "diff2");
    let config = std::fs::read(repo("configs/mock-diff2.toml")).unwrap();
    assert_eq!(
        v["attachments"],
        serde_json::json!([{"name": "rig.toml", "media_type": "application/toml",
                            "length": config.len()}])
    );
    // The stream reader, record by record from the front, reads the same file the same.
    let s = foxglove_read(&file, &["--stream"]);
    assert_eq!(s["reader"], "stream");
    assert_eq!(
        s["end"],
        serde_json::json!({"finished": true, "bytes_left": 0})
    );
    for (topic, t) in v["topics"].as_object().unwrap() {
        let mut t = t.clone();
        let t = t.as_object_mut().unwrap();
        t.remove("stats");
        t.remove("all");
        assert_eq!(s["topics"][topic], Value::Object(t.clone()), "{topic}");
    }
    assert_eq!(s["metadata"], v["metadata"]);
    assert_eq!(s["attachments"], v["attachments"]);
}

#[test]
fn foxglove_reads_a_hil_runs_simulated_currents_and_the_models_pose_and_twist() {
    if !foxglove_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = run(rig()
        .args(["hil", "run", "--virtual-time", "--no-analyze", "--config"])
        .arg(repo("configs/mock-diff2.toml"))
        .arg("--out")
        .arg(dir.path()));
    let file = file_of(&String::from_utf8_lossy(&out.stdout));
    let rec = reader::read(&file).unwrap();
    let v = foxglove_read(
        &file,
        &[
            "--all",
            "/model/pose",
            "--all",
            "/model/twist",
            "--all",
            "/wheel/1/simulated",
            "--all",
            "/wheel/2/simulated",
        ],
    );
    assert_eq!(v["reader"], "indexed", "{}", v["indexed_error"]);
    assert_topics_match(&v, &rec);
    let topics = &v["topics"];
    // diff2's square: 5143 ticks, a simulated current per wheel and a pose and twist each.
    for n in [1u8, 2] {
        let topic = format!("/wheel/{n}/simulated");
        let theirs = topics[&topic]["all"].as_array().unwrap();
        let ours: Vec<&Sample> = rec.samples_of(Topic::parse(&topic).unwrap()).collect();
        assert_eq!((theirs.len(), ours.len()), (5143, 5143), "{topic}");
        for (m, s) in theirs.iter().zip(ours) {
            assert_sample(m, s);
        }
    }
    let (pose, twist) = (&topics["/model/pose"], &topics["/model/twist"]);
    assert_eq!(pose["schema_name"], "rig.Pose2D");
    assert_eq!(twist["schema_name"], "rig.Twist2D");
    for t in [pose, twist] {
        assert_eq!(t["schema_encoding"], "jsonschema");
        assert_eq!(t["message_encoding"], "json");
    }
    let body = rec.body();
    let (poses, twists) = (
        pose["all"].as_array().unwrap(),
        twist["all"].as_array().unwrap(),
    );
    assert_eq!((poses.len(), twists.len(), body.len()), (5143, 5143, 5143));
    for ((p, t), b) in poses.iter().zip(twists).zip(&body) {
        let ns = u64::try_from(b.host_time.as_nanos()).unwrap();
        for m in [p, t] {
            assert_eq!(m["tick"].as_u64(), Some(b.tick), "{m}");
            assert_eq!(m["host_time_ns"].as_u64(), Some(ns), "{m}");
        }
        assert_eq!(p["x_m"].as_f64(), Some(b.x_m), "{p} vs {b:?}");
        assert_eq!(p["y_m"].as_f64(), Some(b.y_m), "{p} vs {b:?}");
        assert_eq!(
            p["heading_rad"].as_f64(),
            Some(b.heading_rad),
            "{p} vs {b:?}"
        );
        assert_eq!(t["vx_m_s"].as_f64(), Some(b.vx_m_s), "{t} vs {b:?}");
        assert_eq!(t["vy_m_s"].as_f64(), Some(b.vy_m_s), "{t} vs {b:?}");
        assert_eq!(
            t["omega_rad_s"].as_f64(),
            Some(b.omega_rad_s),
            "{t} vs {b:?}"
        );
    }
    // Back at the start after three quarter turns to the left.
    let last = poses.last().unwrap();
    assert!(last["x_m"].as_f64().unwrap().abs() < 0.03, "{last}");
    assert!(last["y_m"].as_f64().unwrap().abs() < 0.03, "{last}");
    let turned = last["heading_rad"].as_f64().unwrap() - 3.0 * std::f64::consts::FRAC_PI_2;
    assert!(turned.abs() < 0.03, "{last}");
    // The model travels with the file.
    let attachments = v["attachments"].as_array().unwrap();
    for name in ["rig.toml", "model.toml"] {
        let a = attachments
            .iter()
            .find(|a| a["name"] == name)
            .unwrap_or_else(|| panic!("no {name} in {attachments:?}"));
        assert_eq!(
            a["length"].as_u64(),
            Some(rec.attachment(name).unwrap().len() as u64),
            "{name}"
        );
    }
    assert_eq!(attachments.len(), rec.attachments.len());
    assert_eq!(v["metadata"]["rig"]["hil.model_name"], "diff2");
}

#[test]
fn foxglove_stream_reader_reads_a_recording_cut_short_up_to_the_cut() {
    if !foxglove_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (file, full) = record_diff2(&dir.path().join("rec"));
    let bytes = std::fs::read(&file).unwrap();
    // As a killed recorder leaves a file: the last third never written (mid-chunk, most
    // likely), or only the footer's end.
    for keep in [bytes.len() - bytes.len() / 3, bytes.len() - 8] {
        let cut = dir.path().join(format!("cut-{keep}.mcap"));
        std::fs::write(&cut, &bytes[..keep]).unwrap();
        let rec = reader::read(&cut).unwrap();
        let footer_only = keep + 8 == bytes.len();
        // Without its end magic the data section still ends with its data-end record; cut
        // inside, it stops at the last whole chunk.
        assert_eq!(
            rec.end == End::Finished,
            footer_only,
            "{keep} of {} bytes: {:?}",
            bytes.len(),
            rec.end
        );
        let v = foxglove_read(&cut, &[]);
        // No summary to seek by: the indexed reader refuses it and the stream reader takes over.
        assert_eq!(v["reader"], "stream", "{keep} bytes");
        assert!(v["indexed_error"].as_str().is_some_and(|e| !e.is_empty()));
        assert_eq!(v["end"]["finished"], false, "{keep} bytes");
        assert_topics_match(&v, &rec);
        assert_json_record(&v["metadata"], &rec.metadata, "metadata");
        assert_eq!(v["attachments"][0]["name"], "rig.toml");
        let currents = full.topic_counts["/wheel/1/current"];
        let kept = rec.topic_counts["/wheel/1/current"];
        if footer_only {
            // Only the footer lost: every message is still there.
            assert_eq!(rec.topic_counts, full.topic_counts);
        } else {
            // Two thirds of the bytes hold about two thirds of the 10 s, to the last whole chunk
            // (250 ms), which the stream reader waits on past the cut.
            assert!(
                kept > currents / 2 && kept < currents * 3 / 4,
                "{kept} of {currents} currents kept"
            );
            assert!(v["end"]["bytes_left"].as_u64().unwrap() > 0, "{}", v["end"]);
        }
    }
}
