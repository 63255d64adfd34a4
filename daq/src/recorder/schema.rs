//! What rig's MCAP files hold on the wire: the `ros2msg` schema of a sample with its hand-written
//! CDR codec, and the JSON Schemas of the timing, gap and link-health topics.
//!
//! Samples are CDR (little-endian, `ros2msg` schema `rig_msgs/msg/Sample`): a fixed 56-byte
//! layout for a one-letter unit, that Foxglove decodes natively and that any reader can unpack
//! from the schema text alone. The low-rate statistics topics are JSON with a JSON Schema, which
//! both Foxglove and the Python `mcap` package read without extra packages.
//! `docs/recording.md` says why (it is a benchmark result).

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::sample::{BodyState, Sample, Topic, Unit};

/// Schema name of the sample message.
pub const SAMPLE_SCHEMA_NAME: &str = "rig_msgs/msg/Sample";

/// The `ros2msg` definition of a sample, field order = wire order.
pub const SAMPLE_ROS2MSG: &str = "\
# One rig sample: a value of one wheel's quantity at one tick. See docs/recording.md.
uint64 tick             # scheduler tick
int64 host_time_ns      # host time on the rig clock, ns since the recording's clock epoch
uint64 device_time_us   # device clock (unwrapped), valid if has_device_time
uint64 sequence         # device sequence number (unwrapped), valid if has_sequence
float64 value           # calibrated value, in unit
int32 raw               # raw reading (ADC code, register, wire value)
string unit             # A, V, rad/s, duty, raw
bool has_device_time
bool has_sequence
";

/// CDR encapsulation header: CDR, little-endian, no options.
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Longest encoded sample (the longest unit symbol is `rad/s`).
pub const SAMPLE_MAX_BYTES: usize = 64;

/// Encode `s` as CDR into `buf`, returning the length used.
pub fn encode_sample(s: &Sample, buf: &mut [u8; SAMPLE_MAX_BYTES]) -> usize {
    let host_ns = i64::try_from(s.host_time.as_nanos()).unwrap_or(i64::MAX);
    buf[0..4].copy_from_slice(&CDR_LE);
    // Offsets below are from the start of `buf`; CDR alignment counts from byte 4.
    buf[4..12].copy_from_slice(&s.tick.to_le_bytes());
    buf[12..20].copy_from_slice(&host_ns.to_le_bytes());
    buf[20..28].copy_from_slice(&s.device_time_us.unwrap_or(0).to_le_bytes());
    buf[28..36].copy_from_slice(&s.sequence.unwrap_or(0).to_le_bytes());
    buf[36..44].copy_from_slice(&s.value.to_le_bytes());
    buf[44..48].copy_from_slice(&s.raw.to_le_bytes());
    let unit = s.unit.symbol().as_bytes();
    let len_with_nul = unit.len() + 1;
    // Unit symbols are at most 5 bytes, so the cast and the slices below stay in bounds.
    buf[48..52].copy_from_slice(&(len_with_nul as u32).to_le_bytes());
    let end = 52 + unit.len();
    buf[52..end].copy_from_slice(unit);
    buf[end] = 0;
    buf[end + 1] = u8::from(s.device_time_us.is_some());
    buf[end + 2] = u8::from(s.sequence.is_some());
    end + 3
}

/// Decode a CDR sample of `topic`; `Err` says what is wrong.
pub fn decode_sample(topic: Topic, data: &[u8]) -> Result<Sample, String> {
    if data.len() < 56 {
        return Err(format!("{} bytes, a sample has at least 56", data.len()));
    }
    if data[0..4] != CDR_LE {
        return Err(format!(
            "encapsulation {:02x?}, expected little-endian CDR",
            &data[0..4]
        ));
    }
    let u64_at = |o: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&data[o..o + 8]);
        b
    };
    let tick = u64::from_le_bytes(u64_at(4));
    let host_ns = i64::from_le_bytes(u64_at(12));
    let device = u64::from_le_bytes(u64_at(20));
    let sequence = u64::from_le_bytes(u64_at(28));
    let value = f64::from_le_bytes(u64_at(36));
    let raw = i32::from_le_bytes([data[44], data[45], data[46], data[47]]);
    let len = u32::from_le_bytes([data[48], data[49], data[50], data[51]]) as usize;
    let end = 52usize.saturating_add(len);
    if len == 0 || end + 2 > data.len() {
        return Err(format!(
            "unit string of {len} bytes overruns a {}-byte message",
            data.len()
        ));
    }
    let symbol = std::str::from_utf8(&data[52..end - 1]).map_err(|e| e.to_string())?;
    let unit = Unit::from_symbol(symbol).ok_or_else(|| format!("unknown unit {symbol:?}"))?;
    let host_ns = u64::try_from(host_ns).map_err(|_| format!("negative host time {host_ns}"))?;
    Ok(Sample {
        topic,
        tick,
        host_time: Duration::from_nanos(host_ns),
        device_time_us: (data[end] != 0).then_some(device),
        sequence: (data[end + 1] != 0).then_some(sequence),
        raw,
        value,
        unit,
    })
}

/// JSON Schema of a sample written as JSON ([`JsonSample`]).
pub const SAMPLE_JSON_SCHEMA: &str = r#"{"title":"rig.Sample","description":"One rig sample: a value of one wheel's quantity at one tick","type":"object","properties":{"tick":{"type":"integer"},"host_time_ns":{"type":"integer"},"device_time_us":{"type":["integer","null"]},"sequence":{"type":["integer","null"]},"raw":{"type":"integer"},"value":{"type":"number"},"unit":{"type":"string"}},"required":["tick","host_time_ns","device_time_us","sequence","raw","value","unit"]}"#;

/// A sample as JSON: the same fields as the CDR message, absent device values as `null`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JsonSample<'a> {
    /// Scheduler tick.
    pub tick: u64,
    /// Host time on the rig clock, ns.
    pub host_time_ns: u64,
    /// Device clock, µs.
    pub device_time_us: Option<u64>,
    /// Device sequence number.
    pub sequence: Option<u64>,
    /// Raw reading.
    pub raw: i32,
    /// Calibrated value.
    pub value: f64,
    /// Unit symbol.
    #[serde(borrow)]
    pub unit: std::borrow::Cow<'a, str>,
}

/// Append `s` as JSON to `out`.
pub fn encode_sample_json(s: &Sample, out: &mut Vec<u8>) {
    let j = JsonSample {
        tick: s.tick,
        host_time_ns: u64::try_from(s.host_time.as_nanos()).unwrap_or(u64::MAX),
        device_time_us: s.device_time_us,
        sequence: s.sequence,
        raw: s.raw,
        value: s.value,
        unit: std::borrow::Cow::Borrowed(s.unit.symbol()),
    };
    // Writing plain numbers and a short string into a Vec cannot fail; a NaN value becomes
    // `null`, which decoding refuses rather than guessing.
    let _ = serde_json::to_writer(out, &j);
}

/// Decode a JSON sample of `topic`.
pub fn decode_sample_json(topic: Topic, data: &[u8]) -> Result<Sample, String> {
    let j: JsonSample<'_> = serde_json::from_slice(data).map_err(|e| e.to_string())?;
    let unit = Unit::from_symbol(&j.unit).ok_or_else(|| format!("unknown unit {:?}", j.unit))?;
    Ok(Sample {
        topic,
        tick: j.tick,
        host_time: Duration::from_nanos(j.host_time_ns),
        device_time_us: j.device_time_us,
        sequence: j.sequence,
        raw: j.raw,
        value: j.value,
        unit,
    })
}

/// Topic of the tick timing statistics.
pub const TIMING_TOPIC: &str = "/daq/timing";
/// Topic of missed-tick gaps.
pub const GAPS_TOPIC: &str = "/daq/gaps";

/// Topic of session events: stop causes, moves of a path, marks a person made.
pub const EVENTS_TOPIC: &str = "/daq/events";

/// A `/daq/events` message: something that happened at a tick.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EventRecord {
    /// The tick it happened at.
    pub tick: u64,
    /// Host time on the rig clock, ns.
    pub host_time_ns: u64,
    /// What kind of event: `stop` (why the run ended), `move` (a path's move began), `mark`
    /// (a person marked the moment), `fault` (a module reported one).
    pub kind: String,
    /// What happened, in words.
    pub text: String,
}

/// JSON Schema of [`EventRecord`].
pub const EVENT_JSON_SCHEMA: &str = r#"{"title":"rig.Event","description":"Something that happened at a tick: a stop and its cause, a move of the path, a mark","type":"object","properties":{"tick":{"type":"integer"},"host_time_ns":{"type":"integer"},"kind":{"type":"string"},"text":{"type":"string"}},"required":["tick","host_time_ns","kind","text"]}"#;

/// Topic of the model's pose in the world frame (a HIL run's simulated robot).
pub const POSE_TOPIC: &str = "/model/pose";

/// Topic of the model's twist in the body frame.
pub const TWIST_TOPIC: &str = "/model/twist";

/// A `/model/pose` message: where the model's robot is at a tick (world frame: the path's
/// start at the origin, heading along +x, angles counter-clockwise).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// The tick.
    pub tick: u64,
    /// Host time on the rig clock, ns.
    pub host_time_ns: u64,
    /// World x, m.
    pub x_m: f64,
    /// World y, m.
    pub y_m: f64,
    /// Heading, rad.
    pub heading_rad: f64,
}

/// JSON Schema of [`PoseRecord`].
pub const POSE_JSON_SCHEMA: &str = r#"{"title":"rig.Pose2D","description":"The model's robot at a tick, world frame: the path starts at the origin heading along +x, angles counter-clockwise","type":"object","properties":{"tick":{"type":"integer"},"host_time_ns":{"type":"integer"},"x_m":{"type":"number"},"y_m":{"type":"number"},"heading_rad":{"type":"number"}},"required":["tick","host_time_ns","x_m","y_m","heading_rad"]}"#;

/// A `/model/twist` message: how the model's robot moves at a tick, body frame (x forward,
/// y to the left).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TwistRecord {
    /// The tick.
    pub tick: u64,
    /// Host time on the rig clock, ns.
    pub host_time_ns: u64,
    /// Forward speed, m/s.
    pub vx_m_s: f64,
    /// Sideways speed (to the left), m/s.
    pub vy_m_s: f64,
    /// Turn rate, rad/s (counter-clockwise).
    pub omega_rad_s: f64,
}

/// JSON Schema of [`TwistRecord`].
pub const TWIST_JSON_SCHEMA: &str = r#"{"title":"rig.Twist2D","description":"The model's robot's velocity at a tick, body frame: x forward, y to the left, turn rate counter-clockwise","type":"object","properties":{"tick":{"type":"integer"},"host_time_ns":{"type":"integer"},"vx_m_s":{"type":"number"},"vy_m_s":{"type":"number"},"omega_rad_s":{"type":"number"}},"required":["tick","host_time_ns","vx_m_s","vy_m_s","omega_rad_s"]}"#;

impl PoseRecord {
    /// The pose of `b`.
    pub fn of(b: &BodyState) -> PoseRecord {
        PoseRecord {
            tick: b.tick,
            host_time_ns: u64::try_from(b.host_time.as_nanos()).unwrap_or(u64::MAX),
            x_m: b.x_m,
            y_m: b.y_m,
            heading_rad: b.heading_rad,
        }
    }
}

impl TwistRecord {
    /// The twist of `b`.
    pub fn of(b: &BodyState) -> TwistRecord {
        TwistRecord {
            tick: b.tick,
            host_time_ns: u64::try_from(b.host_time.as_nanos()).unwrap_or(u64::MAX),
            vx_m_s: b.vx_m_s,
            vy_m_s: b.vy_m_s,
            omega_rad_s: b.omega_rad_s,
        }
    }
}

/// The body state of a tick's pose and twist (the reader joins them by tick).
pub fn body_state(pose: &PoseRecord, twist: &TwistRecord) -> BodyState {
    BodyState {
        tick: pose.tick,
        host_time: Duration::from_nanos(pose.host_time_ns),
        x_m: pose.x_m,
        y_m: pose.y_m,
        heading_rad: pose.heading_rad,
        vx_m_s: twist.vx_m_s,
        vy_m_s: twist.vy_m_s,
        omega_rad_s: twist.omega_rad_s,
    }
}

/// The topic of a link's health, `/link/<module>/health`.
pub fn health_topic(module: &str) -> String {
    format!("/link/{module}/health")
}

/// The topic of a module clock's estimate, `/link/<module>/clock`.
pub fn clock_topic(module: &str) -> String {
    format!("/link/{module}/clock")
}

/// A `/daq/timing` message: the scheduler's statistics at a tick, lateness in µs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimingRecord {
    /// The tick at which the statistics were taken.
    pub tick: u64,
    /// Host time on the rig clock, ns.
    pub host_time_ns: u64,
    /// Tick period, µs.
    pub period_us: f64,
    /// Ticks so far.
    pub ticks: u64,
    /// Overruns so far.
    pub overruns: u64,
    /// Missed ticks so far.
    pub missed: u64,
    /// Gaps so far.
    pub gaps: u64,
    /// Median lateness, µs.
    pub lateness_p50_us: f64,
    /// 99th percentile lateness, µs.
    pub lateness_p99_us: f64,
    /// 99.9th percentile lateness, µs.
    pub lateness_p999_us: f64,
    /// Largest lateness, µs.
    pub lateness_max_us: f64,
    /// Mean time spun before a deadline per tick, µs (0 in files from before the adaptive spin).
    #[serde(default)]
    pub spin_us_per_tick: f64,
    /// Time spun over the ticks' time: the share of a core the waiting costs.
    #[serde(default)]
    pub spin_fraction: f64,
    /// The spin used now (learned, fixed or 0), µs.
    #[serde(default)]
    pub spin_now_us: f64,
    /// Mean work of a tick (commands, polls, hand-off), µs.
    #[serde(default)]
    pub work_mean_us: f64,
    /// 99th percentile of a tick's work, µs.
    #[serde(default)]
    pub work_p99_us: f64,
}

/// JSON Schema of [`TimingRecord`].
pub const TIMING_JSON_SCHEMA: &str = r#"{"title":"rig.Timing","description":"Tick timing statistics so far; lateness behind the absolute deadline","type":"object","properties":{"tick":{"type":"integer"},"host_time_ns":{"type":"integer"},"period_us":{"type":"number"},"ticks":{"type":"integer"},"overruns":{"type":"integer"},"missed":{"type":"integer"},"gaps":{"type":"integer"},"lateness_p50_us":{"type":"number"},"lateness_p99_us":{"type":"number"},"lateness_p999_us":{"type":"number"},"lateness_max_us":{"type":"number"},"spin_us_per_tick":{"type":"number"},"spin_fraction":{"type":"number"},"spin_now_us":{"type":"number"},"work_mean_us":{"type":"number"},"work_p99_us":{"type":"number"}},"required":["tick","host_time_ns","period_us","ticks","overruns","missed","gaps","lateness_p50_us","lateness_p99_us","lateness_p999_us","lateness_max_us"]}"#;

/// A `/daq/gaps` message: ticks that did not happen.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct GapRecord {
    /// First missed tick.
    pub first_tick: u64,
    /// Number of consecutive missed ticks.
    pub missed: u64,
    /// Host time when the gap was noticed, ns.
    pub host_time_ns: u64,
}

/// JSON Schema of [`GapRecord`].
pub const GAP_JSON_SCHEMA: &str = r#"{"title":"rig.Gap","description":"Consecutive ticks that did not happen","type":"object","properties":{"first_tick":{"type":"integer"},"missed":{"type":"integer"},"host_time_ns":{"type":"integer"}},"required":["first_tick","missed","host_time_ns"]}"#;

/// Counters of one drive-module link, as written to `/link/<module>/health`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkHealth {
    /// Frames received intact.
    pub frames: u64,
    /// Frames dropped for a bad checksum.
    pub crc_errors: u64,
    /// Samples lost (gaps in the module's sequence numbers).
    pub dropped: u64,
    /// Bytes skipped while resynchronising on garbage.
    pub resync_bytes: u64,
    /// Requests that got no answer in time.
    pub timeouts: u64,
    /// Good frames dropped because the link's receive queue was full (a sender flooding the
    /// wire faster than the ticks take its frames). Absent in files written before it existed.
    #[serde(default)]
    pub queue_full: u64,
    /// Frames of a host → module type that arrived from the module (a stray `HEARTBEAT`, an
    /// echo), set aside by the link's reader before its queue so they cannot crowd the
    /// module's samples out. Absent in files written before it existed.
    #[serde(default)]
    pub wrong_direction: u64,
}

/// A `/link/<module>/health` message.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct HealthRecord {
    /// The tick at which the counters were read.
    pub tick: u64,
    /// Host time, ns.
    pub host_time_ns: u64,
    /// The counters (flattened into the message).
    #[serde(flatten)]
    pub health: LinkHealth,
}

/// JSON Schema of [`HealthRecord`].
pub const HEALTH_JSON_SCHEMA: &str = r#"{"title":"rig.LinkHealth","description":"Counters of one drive-module link so far","type":"object","properties":{"tick":{"type":"integer"},"host_time_ns":{"type":"integer"},"frames":{"type":"integer"},"crc_errors":{"type":"integer"},"dropped":{"type":"integer"},"resync_bytes":{"type":"integer"},"timeouts":{"type":"integer"},"queue_full":{"type":"integer"},"wrong_direction":{"type":"integer"}},"required":["tick","host_time_ns","frames","crc_errors","dropped","resync_bytes","timeouts"]}"#;

/// A `/link/<module>/clock` message: the module clock against the host clock, from `TIME_SYNC`
/// round trips (see [`crate::timesync`]). Module time = `offset_us` + (1 + `drift_ppm` × 10⁻⁶) ×
/// host time in µs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClockRecord {
    /// The tick at which the estimate was taken.
    pub tick: u64,
    /// Host time, ns.
    pub host_time_ns: u64,
    /// The module clock at host time zero, µs.
    pub offset_us: f64,
    /// Module clock rate error, ppm (positive: the module runs fast).
    pub drift_ppm: f64,
    /// Fastest recent round trip, µs.
    pub rtt_min_us: u64,
    /// Median recent round trip, µs.
    pub rtt_p50_us: u64,
    /// Round trips the fit used.
    pub samples: u64,
}

/// JSON Schema of [`ClockRecord`].
pub const CLOCK_JSON_SCHEMA: &str = r#"{"title":"rig.ModuleClock","description":"A drive module's clock against the host clock: module_us = offset_us + (1 + drift_ppm * 1e-6) * host_us","type":"object","properties":{"tick":{"type":"integer"},"host_time_ns":{"type":"integer"},"offset_us":{"type":"number"},"drift_ppm":{"type":"number"},"rtt_min_us":{"type":"integer"},"rtt_p50_us":{"type":"integer"},"samples":{"type":"integer"}},"required":["tick","host_time_ns","offset_us","drift_ppm","rtt_min_us","rtt_p50_us","samples"]}"#;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::Quantity;

    fn sample(unit: Unit) -> Sample {
        Sample {
            topic: Topic::new(3, Quantity::Command),
            tick: 0x0102_0304_0506_0708,
            host_time: Duration::from_nanos(5_000_123),
            device_time_us: Some(77),
            sequence: None,
            raw: -1234,
            value: -0.5,
            unit,
        }
    }

    #[test]
    fn cdr_layout_matches_the_schema_by_hand() {
        let mut buf = [0u8; SAMPLE_MAX_BYTES];
        let n = encode_sample(&sample(Unit::Ampere), &mut buf);
        assert_eq!(n, 56);
        assert_eq!(&buf[..4], &[0, 1, 0, 0]);
        assert_eq!(&buf[4..12], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(
            u64::from_le_bytes(buf[12..20].try_into().unwrap()),
            5_000_123
        );
        assert_eq!(f64::from_le_bytes(buf[36..44].try_into().unwrap()), -0.5);
        assert_eq!(i32::from_le_bytes(buf[44..48].try_into().unwrap()), -1234);
        // string: u32 length 2 ("A" + NUL), then the bools.
        assert_eq!(&buf[48..56], &[2, 0, 0, 0, b'A', 0, 1, 0]);
    }

    #[test]
    fn every_unit_round_trips_and_fits() {
        for unit in Unit::ALL {
            let s = sample(unit);
            let mut buf = [0u8; SAMPLE_MAX_BYTES];
            let n = encode_sample(&s, &mut buf);
            assert!(n <= SAMPLE_MAX_BYTES);
            assert_eq!(decode_sample(s.topic, &buf[..n]), Ok(s));
        }
    }

    #[test]
    fn json_samples_round_trip_with_nulls() {
        let s = sample(Unit::Duty);
        let mut out = Vec::new();
        encode_sample_json(&s, &mut out);
        let text = std::str::from_utf8(&out).unwrap();
        assert!(text.contains(r#""sequence":null"#), "{text}");
        assert!(text.contains(r#""unit":"duty""#), "{text}");
        assert_eq!(decode_sample_json(s.topic, &out), Ok(s));
        assert!(decode_sample_json(s.topic, b"{}").is_err());
    }

    #[test]
    fn damaged_samples_are_refused() {
        let mut buf = [0u8; SAMPLE_MAX_BYTES];
        let n = encode_sample(&sample(Unit::Volt), &mut buf);
        let t = Topic::new(0, Quantity::Current);
        assert!(decode_sample(t, &buf[..n - 3]).is_err());
        let mut bad = buf;
        bad[1] = 0; // big-endian CDR
        assert!(decode_sample(t, &bad[..n])
            .unwrap_err()
            .contains("encapsulation"));
        let mut bad = buf;
        bad[48] = 40; // unit longer than the message
        assert!(decode_sample(t, &bad[..n])
            .unwrap_err()
            .contains("overruns"));
    }

    #[test]
    fn json_schemas_are_json() {
        for s in [
            TIMING_JSON_SCHEMA,
            GAP_JSON_SCHEMA,
            HEALTH_JSON_SCHEMA,
            CLOCK_JSON_SCHEMA,
            SAMPLE_JSON_SCHEMA,
            POSE_JSON_SCHEMA,
            TWIST_JSON_SCHEMA,
        ] {
            let v: serde_json::Value = serde_json::from_str(s).unwrap();
            assert_eq!(v["type"], "object");
        }
        let h = HealthRecord {
            tick: 1,
            host_time_ns: 2,
            health: LinkHealth {
                frames: 3,
                ..Default::default()
            },
        };
        let v: serde_json::Value = serde_json::to_value(&h).unwrap();
        assert_eq!(v["frames"], 3);
    }

    #[test]
    fn a_clock_record_has_every_field_its_schema_requires() {
        let c = ClockRecord {
            tick: 199,
            host_time_ns: 1_000_000_000,
            offset_us: 998_454.5,
            drift_ppm: 40.0,
            rtt_min_us: 5000,
            rtt_p50_us: 5000,
            samples: 4,
        };
        let v = serde_json::to_value(&c).unwrap();
        let schema: serde_json::Value = serde_json::from_str(CLOCK_JSON_SCHEMA).unwrap();
        let required = schema["required"].as_array().unwrap();
        assert_eq!(required.len(), v.as_object().unwrap().len());
        for field in required {
            assert!(v.get(field.as_str().unwrap()).is_some(), "{field}");
        }
        assert_eq!(v["drift_ppm"], 40.0);
        assert_eq!(serde_json::from_value::<ClockRecord>(v).unwrap(), c);
    }

    #[test]
    fn pose_and_twist_records_carry_every_field_their_schemas_require_and_join_back() {
        let b = BodyState {
            tick: 812,
            host_time: Duration::from_micros(4_065_000),
            x_m: 1.0,
            y_m: -0.25,
            heading_rad: std::f64::consts::FRAC_PI_2,
            vx_m_s: 0.2,
            vy_m_s: 0.0,
            omega_rad_s: -0.5,
        };
        let pose = serde_json::to_value(PoseRecord::of(&b)).unwrap();
        let twist = serde_json::to_value(TwistRecord::of(&b)).unwrap();
        for (v, schema) in [(&pose, POSE_JSON_SCHEMA), (&twist, TWIST_JSON_SCHEMA)] {
            let schema: serde_json::Value = serde_json::from_str(schema).unwrap();
            let required = schema["required"].as_array().unwrap();
            assert_eq!(required.len(), v.as_object().unwrap().len());
            for field in required {
                assert!(v.get(field.as_str().unwrap()).is_some(), "{field}");
            }
        }
        let joined = body_state(
            &serde_json::from_value(pose).unwrap(),
            &serde_json::from_value(twist).unwrap(),
        );
        assert_eq!(joined, b);
    }
}
