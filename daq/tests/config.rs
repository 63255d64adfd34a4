//! `rig.toml` parsing: good files build the expected config, bad ones give errors at exact
//! lines and columns (never a panic).

use std::path::Path;
use std::time::Duration;

use rig_daq::config::{
    AdcInput, AdsMode, CommandProfile, ConfigError, CurrentSensor, I2cBus, RecordingConfig,
    RigConfig, RobotConfiguration, Transport,
};
use rig_drivers::acs712::{Acs712, Variant};

const GOOD: &str = r#"# a rig with one of everything
[rig]
name = "bench"
configuration = "omni3"
period_ms = 5
supply_v = 12.0
output_dir = "out"

[command]
profile = "square"
duty = 0.5
straight_s = 1.5
turn_s = 0.5

[[module]]
name = "m1"
kind = "serial"
id = 1
port = "/dev/ttyUSB0"

[[module]]
name = "m2"
kind = "can"
id = 2
interface = "can0"

[[module]]
name = "m3"
kind = "dynamixel"
id = 3
port = "/dev/ttyUSB1"
baud = 1000000

[[ads1115]]
name = "adc0"
bus = "/dev/i2c-1"
address = 0x48
data_rate_sps = 860
full_scale_v = 4.096

[[wheel]]
n = 1
module = "m1"
current = { source = "acs712", adc = "adc0", input = "A0", gain = 1.02, offset_a = -0.015 }

[[wheel]]
n = 2
module = "m2"
current = { source = "ina219", bus = "mock", address = 0x40 }

[[wheel]]
n = 3
module = "m3"
current = { source = "module" }
"#;

fn parse(text: &str) -> Result<RigConfig, ConfigError> {
    RigConfig::parse(text, Path::new("conf/rig.toml"))
}

/// The single diagnostic of a bad file, as (line, col, message).
fn one_error(text: &str) -> (usize, usize, String) {
    let err = parse(text).expect_err("the file is bad");
    let d = err.diagnostics();
    assert_eq!(d.len(), 1, "expected one diagnostic, got {err}");
    (d[0].line, d[0].col, d[0].message.clone())
}

#[test]
fn a_good_file_builds_every_part() {
    let c = parse(GOOD).unwrap();
    assert_eq!(c.name, "bench");
    assert_eq!(c.configuration, Some(RobotConfiguration::Omni3));
    assert_eq!(c.period, Duration::from_millis(5));
    assert_eq!(c.supply_v, 12.0);
    assert_eq!(c.output_dir, Path::new("conf/out"));
    assert!(!c.virtual_time);
    assert_eq!(
        c.command,
        CommandProfile::Square {
            duty: 0.5,
            straight: Duration::from_millis(1500),
            turn: Duration::from_millis(500)
        }
    );
    assert_eq!(
        c.modules[0].transport,
        Transport::Serial {
            port: "/dev/ttyUSB0".into(),
            baud: 115_200
        }
    );
    assert_eq!(
        c.modules[1].transport,
        Transport::Can {
            interface: "can0".into()
        }
    );
    assert_eq!(
        c.modules[2].transport,
        Transport::Dynamixel {
            port: "/dev/ttyUSB1".into(),
            baud: 1_000_000,
            fast_sync_read: false,
        }
    );
    assert_eq!(c.ads1115[0].address, 0x48);
    assert_eq!(c.ads1115[0].mode, AdsMode::SingleShot);
    assert_eq!(c.ads1115[0].bus, I2cBus::Linux("/dev/i2c-1".into()));
    assert_eq!(
        c.wheels[0].current,
        CurrentSensor::Acs712 {
            adc: 0,
            input: AdcInput::Single(0),
            sensor: Acs712::new(Variant::A05B, 5.0),
        }
    );
    assert_eq!(c.wheels[0].calibration.apply(2.0), 1.02 * 2.0 - 0.015);
    assert_eq!(
        c.wheels[1].current,
        CurrentSensor::Ina219 {
            bus: I2cBus::Mock,
            address: 0x40,
            shunt_ohm: 0.1,
            max_current_a: 3.2
        }
    );
    assert_eq!(
        c.wheels[2].current,
        CurrentSensor::Module {
            channel: 0,
            sensor: Acs712::new(Variant::A05B, 5.0)
        }
    );
    assert_eq!(
        c.ads1115_inputs(),
        vec![(0, vec![(1, AdcInput::Single(0))])]
    );
}

#[test]
fn adc_inputs_follow_the_datasheet_mux_table() {
    assert_eq!(AdcInput::parse("A0-A1").map(AdcInput::mux), Some(0));
    assert_eq!(AdcInput::parse("A0-A3").map(AdcInput::mux), Some(1));
    assert_eq!(AdcInput::parse("A2-A3").map(AdcInput::mux), Some(3));
    assert_eq!(AdcInput::parse("A0").map(AdcInput::mux), Some(4));
    assert_eq!(AdcInput::parse("A3").map(AdcInput::mux), Some(7));
    // Not a pair the ADS1115 can measure.
    assert_eq!(AdcInput::parse("A1-A2"), None);
    assert_eq!(AdcInput::parse("A4"), None);
}

#[test]
fn a_syntax_error_names_line_and_column() {
    let text = "[rig]\nperiod_ms = 5\nsupply_v = = 12\n";
    let (line, col, msg) = one_error(text);
    assert_eq!((line, col), (3, 12), "{msg}");
    let err = parse(text).unwrap_err().to_string();
    assert!(err.starts_with("conf/rig.toml:3:12: "), "{err}");
}

#[test]
fn a_wrong_type_points_at_the_value() {
    let (line, col, msg) = one_error("[rig]\nperiod_ms = \"fast\"\nsupply_v = 12\n");
    assert_eq!((line, col), (2, 13));
    assert!(msg.contains("invalid type"), "{msg}");
}

#[test]
fn an_unknown_key_is_named_with_what_was_expected() {
    let (line, col, msg) = one_error("[rig]\nperiod_ms = 5\nsuply_v = 12\n");
    assert_eq!((line, col), (3, 1));
    assert!(msg.contains("unknown field `suply_v`"), "{msg}");
    assert!(msg.contains("supply_v"), "{msg}");
}

#[test]
fn period_zero_points_at_the_value() {
    let (line, col, msg) = one_error("[rig]\nsupply_v = 12\n  period_ms = 0\n");
    assert_eq!((line, col), (3, 15));
    assert_eq!(msg, "period_ms must be within 0.1…1000 ms, got 0");
}

#[test]
fn period_nan_or_tiny_is_an_error_not_a_panic() {
    let (line, col, msg) = one_error("[rig]\nsupply_v = 12\nperiod_ms = nan\n");
    assert_eq!((line, col), (3, 13));
    assert_eq!(msg, "period_ms must be within 0.1…1000 ms, got NaN");
    let (_, _, msg) = one_error("[rig]\nsupply_v = 12\nperiod_ms = 0.0001\n");
    assert_eq!(msg, "period_ms must be within 0.1…1000 ms, got 0.0001");
}

const RIG: &str = "[rig]\nperiod_ms = 5\nsupply_v = 12\n";

#[test]
fn recording_rotation_keys_are_read_in_their_units() {
    let c = parse(&format!(
        "{RIG}[recording]\nrotate_mb = 512\nrotate_s = 600\n"
    ))
    .unwrap();
    assert_eq!(
        c.recording,
        RecordingConfig {
            rotate_bytes: Some(512_000_000),
            rotate_every: Some(Duration::from_secs(600)),
        }
    );
    // Fractions are fine; each key alone rotates on that alone.
    let c = parse(&format!("{RIG}[recording]\nrotate_mb = 1.5\n")).unwrap();
    assert_eq!(c.recording.rotate_bytes, Some(1_500_000));
    assert_eq!(c.recording.rotate_every, None);
    // No table: one file.
    assert_eq!(parse(RIG).unwrap().recording, RecordingConfig::default());
}

#[test]
fn bad_rotation_values_point_at_the_value() {
    // Zero, negative, NaN, infinite and too-small values are refused, each at its value.
    let cases = [
        (
            "rotate_mb = 0",
            13,
            "rotate_mb must be within 1…1000000 MB, got 0",
        ),
        (
            "rotate_mb = -512",
            13,
            "rotate_mb must be within 1…1000000 MB, got -512",
        ),
        (
            "rotate_mb = 0.5",
            13,
            "rotate_mb must be within 1…1000000 MB, got 0.5",
        ),
        (
            "rotate_mb = inf",
            13,
            "rotate_mb must be within 1…1000000 MB, got inf",
        ),
        (
            "rotate_s = nan",
            12,
            "rotate_s must be within 1…2592000 s, got NaN",
        ),
        (
            "rotate_s = 0",
            12,
            "rotate_s must be within 1…2592000 s, got 0",
        ),
        (
            "rotate_s = 0.25",
            12,
            "rotate_s must be within 1…2592000 s, got 0.25",
        ),
        (
            "rotate_s = -600",
            12,
            "rotate_s must be within 1…2592000 s, got -600",
        ),
    ];
    for (key, col, message) in cases {
        let (line, c, msg) = one_error(&format!("{RIG}[recording]\n{key}\n"));
        assert_eq!((line, c, msg.as_str()), (5, col, message), "{key}");
    }
    // Both at once, in file order, rendered as file:line:col.
    let err = parse(&format!(
        "{RIG}[recording]\nrotate_mb = 0\nrotate_s = nan\n"
    ))
    .unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with("conf/rig.toml:5:13: rotate_mb must be"),
        "{text}"
    );
    assert!(
        text.contains("\nconf/rig.toml:6:12: rotate_s must be"),
        "{text}"
    );
}

#[test]
fn a_misspelt_rotation_key_names_the_right_ones() {
    let (line, col, msg) = one_error(&format!("{RIG}[recording]\nrotate_bytes = 5\n"));
    assert_eq!((line, col), (5, 1));
    assert!(msg.contains("unknown field `rotate_bytes`"), "{msg}");
    assert!(
        msg.contains("rotate_mb") && msg.contains("rotate_s"),
        "{msg}"
    );
    // A number where the key wants one, a string where it does not.
    let (line, col, msg) = one_error(&format!("{RIG}[recording]\nrotate_s = \"10m\"\n"));
    assert_eq!((line, col), (5, 12));
    assert!(msg.contains("invalid type"), "{msg}");
}

const TWO_WHEELS: &str = r#"[rig]
period_ms = 5
supply_v = 12

[[module]]
name = "m1"
kind = "mock"
id = 1

[[wheel]]
n = 1
module = "m1"
current = { source = "module", channel = 0 }

[[wheel]]
n = 2
module = "MODULE2"
current = { source = "module", channel = 0 }
"#;

#[test]
fn an_unknown_module_points_at_the_reference() {
    let (line, col, msg) = one_error(TWO_WHEELS);
    assert_eq!((line, col), (17, 10));
    assert_eq!(msg, "unknown module `MODULE2`; modules are: m1");
}

#[test]
fn two_wheels_on_one_channel_point_at_the_second() {
    let text = TWO_WHEELS.replace("\"MODULE2\"", "\"m1\"");
    let (line, col, msg) = one_error(&text);
    assert_eq!((line, col), (18, 42));
    assert_eq!(
        msg,
        "two wheels read module `m1` channel 0 (the first on line 13)"
    );
}

#[test]
fn two_wheels_on_one_adc_input_point_at_the_second() {
    let text = r#"[rig]
period_ms = 5
supply_v = 12
[[module]]
name = "m1"
kind = "mock"
id = 1
[[ads1115]]
name = "adc0"
bus = "mock"
address = 0x48
[[wheel]]
n = 1
module = "m1"
current = { source = "acs712", adc = "adc0", input = "A1" }
[[wheel]]
n = 2
module = "m1"
current = { source = "acs712", adc = "adc0", input = "A1" }
"#;
    let (line, col, msg) = one_error(text);
    assert_eq!((line, col), (19, 54));
    assert_eq!(
        msg,
        "two wheels read ADS1115 `adc0` input A1 (the first on line 15)"
    );
}

#[test]
fn several_problems_are_all_reported_in_file_order() {
    let text = TWO_WHEELS
        .replace("period_ms = 5", "period_ms = -1")
        .replace("n = 2", "n = 1");
    let err = parse(&text).unwrap_err();
    let at: Vec<(usize, usize)> = err.diagnostics().iter().map(|d| (d.line, d.col)).collect();
    assert_eq!(at, vec![(2, 13), (16, 5), (17, 10)], "{err}");
    assert_eq!(
        err.diagnostics()[1].message,
        "wheel 1 is defined twice (first on line 11)"
    );
}

#[test]
fn a_module_missing_its_port_is_reported_at_its_kind() {
    let text = "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[module]]\nname = \"m1\"\nkind = \"serial\"\nid = 1\n";
    let (line, col, msg) = one_error(text);
    assert_eq!((line, col), (6, 8));
    assert_eq!(
        msg,
        "a serial module needs `port`, e.g. port = \"/dev/ttyUSB0\""
    );
}

#[test]
fn a_key_of_another_kind_is_rejected() {
    let text = "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[module]]\nname = \"m1\"\nkind = \"mock\"\nid = 1\ninterface = \"can0\"\n";
    let (line, col, msg) = one_error(text);
    assert_eq!((line, col), (8, 13));
    assert_eq!(msg, "`interface` applies only to kind = \"can\"");
}

#[test]
fn configuration_and_wheel_count_must_agree() {
    let text = TWO_WHEELS
        .replace("supply_v = 12", "supply_v = 12\nconfiguration = \"omni4\"")
        .replace("\"MODULE2\"", "\"m1\"")
        .replace(
            "n = 2\nmodule = \"m1\"\ncurrent = { source = \"module\", channel = 0 }",
            "n = 2\nmodule = \"m1\"\ncurrent = { source = \"module\", channel = 1 }",
        );
    let (line, col, msg) = one_error(&text);
    assert_eq!((line, col), (4, 17));
    assert_eq!(
        msg,
        "configuration omni4 has 4 wheels but the file has 2 [[wheel]] tables"
    );
}

#[test]
fn a_missing_file_is_a_read_error() {
    let err = RigConfig::load(Path::new("/nonexistent/rig.toml")).unwrap_err();
    assert!(matches!(err, ConfigError::Read { .. }));
    assert!(err
        .to_string()
        .starts_with("/nonexistent/rig.toml: cannot read"));
}

#[test]
fn a_missing_calibration_file_is_reported() {
    let text = TWO_WHEELS
        .replace("\"MODULE2\"", "\"m1\"")
        .replace(
            "channel = 0 }\n\n[[wheel]]\nn = 2",
            "channel = 0, calibration = \"cal/w1.toml\" }\n\n[[wheel]]\nn = 2",
        )
        .replace(
            "n = 2\nmodule = \"m1\"\ncurrent = { source = \"module\", channel = 0 }",
            "n = 2\nmodule = \"m1\"\ncurrent = { source = \"module\", channel = 1 }",
        );
    let (line, col, msg) = one_error(&text);
    assert_eq!((line, col), (13, 59));
    assert_eq!(msg, "calibration file conf/cal/w1.toml does not exist");
}

#[test]
fn garbage_never_panics() {
    // Every prefix of a good file is either fine or an error with a position inside the text.
    for end in 0..GOOD.len() {
        if !GOOD.is_char_boundary(end) {
            continue;
        }
        if let Err(e) = parse(&GOOD[..end]) {
            for d in e.diagnostics() {
                assert!(d.line >= 1 && d.line <= GOOD[..end].lines().count().max(1) + 1);
            }
        }
    }
}

#[test]
fn every_shipped_config_is_valid_and_matches_its_configuration() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    for c in RobotConfiguration::ALL {
        let path = dir.join(format!("mock-{}.toml", c.name()));
        let config = RigConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(config.configuration, Some(c));
        assert_eq!(config.wheels.len(), c.wheel_count());
        assert!(config
            .modules
            .iter()
            .all(|m| matches!(m.transport, Transport::Mock { .. })));
    }
    let sensors = RigConfig::load(&dir.join("mock-sensors.toml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        sensors.ads1115_inputs()[0].1,
        vec![(1, AdcInput::Single(0))]
    );
    assert!(matches!(
        sensors.wheels[1].current,
        CurrentSensor::Ina219 {
            bus: I2cBus::Mock,
            address: 0x40,
            ..
        }
    ));
    let bench = RigConfig::load(&dir.join("mock-bench.toml")).unwrap_or_else(|e| panic!("{e}"));
    assert!(bench.modules.is_empty() && bench.wheels.len() == 3);
    let hw = RigConfig::load(&dir.join("hardware.toml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(hw.wheels.len(), 4);
    assert_eq!(hw.ads1115_inputs()[0].1.len(), 2);
    assert_eq!(
        hw.recording,
        RecordingConfig {
            rotate_bytes: Some(512_000_000),
            rotate_every: Some(Duration::from_secs(600)),
        }
    );
}

const FOUR_ON_ONE_ADC: &str = r#"[rig]
period_ms = 5
supply_v = 12
[[module]]
name = "m1"
kind = "mock"
id = 1
[[ads1115]]
name = "adc0"
bus = "mock"
address = 0x48
[[wheel]]
n = 1
module = "m1"
current = { source = "acs712", adc = "adc0", input = "A0" }
[[wheel]]
n = 2
module = "m1"
current = { source = "acs712", adc = "adc0", input = "A1" }
[[wheel]]
n = 3
module = "m1"
current = { source = "acs712", adc = "adc0", input = "A2" }
[[wheel]]
n = 4
module = "m1"
current = { source = "acs712", adc = "adc0", input = "A3" }
"#;

#[test]
fn four_single_shot_inputs_do_not_fit_a_5ms_tick_but_fit_10ms() {
    // hardware.md §1.9: four single-shot conversions at 860 SPS take 5.6–6.8 ms.
    let (line, col, msg) = one_error(FOUR_ON_ONE_ADC);
    assert_eq!((line, col), (9, 8));
    assert!(
        msg.starts_with("the scan of ADS1115 `adc0` does not fit the 5 ms tick: "),
        "{msg}"
    );
    assert!(msg.contains("of these channels fit"), "{msg}");
    let c = parse(&FOUR_ON_ONE_ADC.replace("period_ms = 5", "period_ms = 10")).unwrap();
    let plan = c.scan_plan(0).unwrap();
    assert_eq!(plan.channels.len(), 4);
    let budget = plan.check(c.period).unwrap().budget();
    assert!(
        budget.scan > std::time::Duration::from_millis(5),
        "{budget}"
    );
    // Two of them fit the 5 ms tick.
    let two = FOUR_ON_ONE_ADC.split("[[wheel]]\nn = 3").next().unwrap();
    assert!(parse(two).is_ok());
}

#[test]
fn two_modules_on_one_serial_port_point_at_the_second() {
    let text = "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[module]]\nname = \"a\"\nkind = \"serial\"\nid = 1\nport = \"/dev/ttyUSB0\"\n[[module]]\nname = \"b\"\nkind = \"dynamixel\"\nid = 2\nport = \"/dev/ttyUSB0\"\n";
    let (line, col, msg) = one_error(text);
    assert_eq!((line, col), (10, 8));
    assert_eq!(
        msg,
        "module `b` uses port /dev/ttyUSB0 like module `a` (line 5); each needs its own"
    );
    // Two ids on one CAN bus are fine; one id twice is not.
    let can = "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[module]]\nname = \"a\"\nkind = \"can\"\nid = 1\ninterface = \"can0\"\n[[module]]\nname = \"b\"\nkind = \"can\"\nid = 2\ninterface = \"can0\"\n";
    assert!(parse(can).is_ok());
    let (line, _, msg) = one_error(&can.replace("id = 2", "id = 1"));
    assert_eq!(line, 10);
    assert!(msg.contains("uses id 1 on can0 like module `a`"), "{msg}");
}

#[test]
fn a_wheel_without_a_module_is_measured_only_but_cannot_read_a_module() {
    let text = "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[wheel]]\nn = 1\ncurrent = { source = \"ina219\", bus = \"mock\", address = 0x40 }\n";
    let c = parse(text).unwrap();
    assert_eq!(c.wheels[0].module, None);
    assert!(c.module_of(&c.wheels[0]).is_none());
    let (line, col, msg) = one_error(
        "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[wheel]]\nn = 1\ncurrent = { source = \"module\", channel = 1 }\n",
    );
    assert_eq!((line, col), (6, 42));
    assert_eq!(msg, "a module-reported current needs the wheel's `module`");
}

#[test]
fn two_inputs_fit_5ms_at_400khz_but_not_at_100khz() {
    let two = FOUR_ON_ONE_ADC.split("[[wheel]]\nn = 3").next().unwrap();
    let fast = parse(&two.replace("address = 0x48", "address = 0x48\ni2c_khz = 400")).unwrap();
    let scan = fast
        .scan_plan(0)
        .unwrap()
        .check(fast.period)
        .unwrap()
        .budget()
        .scan;
    // 2 × (1.402 ms worst-case conversion wait + 0.439 ms of I2C at 400 kHz).
    assert_eq!(scan.as_micros(), 3682, "{scan:?}"); // 3.68258 ms

    let slow = two.replace("address = 0x48", "address = 0x48\ni2c_khz = 100");
    let (line, col, msg) = one_error(&slow);
    assert_eq!((line, col), (9, 8));
    assert!(msg.contains("does not fit the 5 ms tick"), "{msg}");

    let (line, col, msg) =
        one_error(&two.replace("address = 0x48", "address = 0x48\ni2c_khz = 1000"));
    assert_eq!((line, col), (12, 11));
    assert_eq!(
        msg,
        "i2c_khz must be 100 or 400 (the bus clock rig plans the scan for), got 1000"
    );
}

#[test]
fn an_ina219_shunt_that_would_saturate_or_cannot_be_calibrated_is_refused() {
    let base = "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[wheel]]\nn = 1\n";
    let (line, col, msg) = one_error(&format!(
        "{base}current = {{ source = \"ina219\", bus = \"mock\", address = 0x40, shunt_ohm = 100.0, max_current_a = 3.2 }}\n"
    ));
    assert_eq!(line, 6);
    assert_eq!(col, 97); // the max_current_a value
    assert_eq!(
        msg,
        "a 100 Ω shunt drops 320000 mV at 3.2 A, more than the INA219's ±320 mV: it would saturate at 0.003 A"
    );
    let (_, _, msg) = one_error(&format!(
        "{base}current = {{ source = \"ina219\", bus = \"mock\", address = 0x40, shunt_ohm = 0.0001, max_current_a = 1e9 }}\n"
    ));
    assert!(msg.contains("more than the INA219's ±320 mV"), "{msg}");
    let (_, _, msg) = one_error(&format!(
        "{base}current = {{ source = \"ina219\", bus = \"mock\", address = 0x40, shunt_ohm = 0.000001, max_current_a = 1000 }}\n"
    ));
    assert!(msg.starts_with("no INA219 calibration exists"), "{msg}");
}

#[test]
fn a_wheel_with_an_error_of_its_own_does_not_also_break_the_wheel_count() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/mock-diff2.toml"
    ))
    .unwrap()
    .replace("channel = 0", "channel = 99999");
    let err = parse(&text).expect_err("both channels are out of range");
    let d = err.diagnostics();
    assert_eq!(d.len(), 2, "{err}");
    assert!(d.iter().all(|d| d.message.contains("channel")), "{err}");
    assert!(!err.to_string().contains("[[wheel]] tables"), "{err}");
}

/// `TWO_WHEELS` with wheel 1 reading channel 0 and wheel 2 channel 1 of one module, wheel 1's
/// current carrying `extra` (e.g. `, calibration = "w1.toml"`).
fn calibrated_wheels(extra: &str) -> String {
    TWO_WHEELS
        .replace("\"MODULE2\"", "\"m1\"")
        .replace(
            "channel = 0 }\n\n[[wheel]]\nn = 2",
            &format!("channel = 0{extra} }}\n\n[[wheel]]\nn = 2"),
        )
        .replace(
            "n = 2\nmodule = \"m1\"\ncurrent = { source = \"module\", channel = 0 }",
            "n = 2\nmodule = \"m1\"\ncurrent = { source = \"module\", channel = 1 }",
        )
}

const CALIBRATION: &str = "format = 1
sensor = \"ACS712-05B, wheel 1\"
date = 2026-12-01
reference = \"handheld multimeter, 10 A DC\"
coefficients = [0.05, 0.9, 0.01]
valid_a = [-3.0, 3.0]
";

#[test]
fn a_calibration_file_replaces_the_inline_calibration() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("w1.toml"), CALIBRATION).unwrap();
    let rig = dir.path().join("rig.toml");
    std::fs::write(&rig, calibrated_wheels(", calibration = \"w1.toml\"")).unwrap();
    let c = RigConfig::load(&rig).unwrap();
    let w = &c.wheels[0];
    let file = w.calibration_file.as_ref().expect("the file is kept");
    assert_eq!(file.sensor, "ACS712-05B, wheel 1");
    assert_eq!(file.date.as_deref(), Some("2026-12-01"));
    assert_eq!(file.text, CALIBRATION);
    // 0.05 + 0.9·2 + 0.01·4
    assert!((w.calibration.apply(2.0) - 1.89).abs() < 1e-12);
    // The other wheel keeps its (identity) inline calibration.
    assert_eq!(c.wheels[1].calibration.apply(2.0), 2.0);
}

#[test]
fn a_calibration_file_and_an_inline_gain_clash() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("w1.toml"), CALIBRATION).unwrap();
    let rig = dir.path().join("rig.toml");
    let text = calibrated_wheels(", gain = 1.1, calibration = \"w1.toml\"");
    std::fs::write(&rig, &text).unwrap();
    let err = RigConfig::load(&rig).unwrap_err();
    let d = err.diagnostics();
    assert_eq!(d.len(), 1, "{err}");
    assert_eq!(d[0].line, 13);
    let at: String = d[0].source_line.chars().skip(d[0].col - 1).collect();
    assert!(at.starts_with("1.1,"), "points at the gain: {err}");
    assert!(
        d[0].message.starts_with("`gain` and a calibration file"),
        "{err}"
    );
}

#[test]
fn a_broken_calibration_file_is_reported_at_its_own_line() {
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("w1.toml");
    std::fs::write(
        &cal,
        CALIBRATION.replace("[0.05, 0.9, 0.01]", "[0.05, 0.9, \"x\"]"),
    )
    .unwrap();
    let rig = dir.path().join("rig.toml");
    std::fs::write(&rig, calibrated_wheels(", calibration = \"w1.toml\"")).unwrap();
    let err = RigConfig::load(&rig).unwrap_err();
    let d = err.diagnostics();
    assert_eq!(d.len(), 1, "{err}");
    assert_eq!(d[0].file.as_deref(), Some(cal.as_path()));
    assert_eq!(d[0].line, 5, "{err}");
    assert!(d[0].message.ends_with("(named on line 13)"), "{err}");
    let shown = err.to_string();
    assert!(
        shown.starts_with(&format!("{}:5:", cal.display())),
        "the error names the calibration file: {shown}"
    );

    // A calibration that is valid TOML but folds back on itself is refused the same way.
    std::fs::write(
        &cal,
        CALIBRATION.replace("[0.05, 0.9, 0.01]", "[0.05, 0.9, 0.5]"),
    )
    .unwrap();
    let err = RigConfig::load(&rig).unwrap_err();
    assert!(
        err.to_string().contains("does not rise over -3 … 3 A"),
        "{err}"
    );
}

#[test]
fn a_tick_as_slow_as_the_module_watchdog_is_refused() {
    let text = TWO_WHEELS.replace("\"MODULE2\"", "\"m1\"").replace(
        "n = 2\nmodule = \"m1\"\ncurrent = { source = \"module\", channel = 0 }",
        "n = 2\nmodule = \"m1\"\ncurrent = { source = \"module\", channel = 1 }",
    );
    assert!(parse(&text.replace("period_ms = 5", "period_ms = 99")).is_ok());
    let (line, col, msg) = one_error(&text.replace("period_ms = 5", "period_ms = 100"));
    assert_eq!((line, col), (2, 13));
    assert!(
        msg.starts_with("a 100 ms tick is too slow for drive module `m1`"),
        "{msg}"
    );
}

const TWO_MOCKS: &str = "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[module]]\nname = \"a\"\nkind = \"mock\"\nid = 1\n[[module]]\nname = \"b\"\nkind = \"mock\"\nid = 2\n[[wheel]]\nn = 1\nmodule = \"a\"\ncurrent = { source = \"module\" }\n[[wheel]]\nn = 2\nmodule = \"b\"\ncurrent = { source = \"module\" }\n";

#[test]
fn two_mock_modules_with_one_id_point_at_the_second() {
    assert!(parse(TWO_MOCKS).is_ok());
    let (line, col, msg) = one_error(&TWO_MOCKS.replace("id = 2", "id = 1"));
    assert_eq!((line, col), (9, 8));
    assert_eq!(
        msg,
        "module `b` uses id 1 on the mock link like module `a` (line 5); each needs its own"
    );
}

#[test]
fn a_bad_module_id_or_kind_is_one_error_not_also_an_unknown_module() {
    let (line, col, msg) = one_error(&TWO_MOCKS.replace("id = 2", "id = 300"));
    assert_eq!((line, col), (11, 6));
    assert!(msg.contains("id"), "{msg}");
    let (line, _, msg) =
        one_error(&TWO_MOCKS.replacen("kind = \"mock\"\nid = 2", "kind = \"mok\"\nid = 2", 1));
    assert_eq!(line, 10);
    assert!(msg.starts_with("unknown module kind `mok`"), "{msg}");
}

#[test]
fn a_bad_ads1115_setting_is_one_error_not_also_an_unknown_ads1115() {
    let text = "[rig]\nperiod_ms = 5\nsupply_v = 12\n[[ads1115]]\nname = \"adc0\"\nbus = \"mock\"\naddress = 0x48\ndata_rate_sps = 861\n[[wheel]]\nn = 1\ncurrent = { source = \"acs712\", adc = \"adc0\", input = \"A0\" }\n";
    let (line, col, msg) = one_error(text);
    assert_eq!((line, col), (8, 17));
    assert!(msg.starts_with("data_rate_sps must be one of"), "{msg}");
    for bad in ["full_scale_v = 5.0", "mode = \"fast\"", "address = 0x50"] {
        let t = text.replace("data_rate_sps = 861", bad);
        let (line, _, msg) = one_error(&t);
        assert_eq!(line, 8, "{bad}: {msg}");
    }
}

#[test]
fn a_zero_segment_time_says_it_must_be_more_than_zero() {
    let text =
        "[rig]\nperiod_ms = 5\nsupply_v = 12\n[command]\nprofile = \"constant\"\nstraight_s = 0\n";
    let (line, _, msg) = one_error(text);
    assert_eq!(line, 6);
    assert_eq!(
        msg,
        "straight_s must be more than 0 s and at most 3600 s, got 0"
    );
}
