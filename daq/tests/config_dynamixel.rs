//! Dynamixel chains in `rig.toml`: several servos on one port build one chain; a duplicate id
//! or a second baud rate on a port, a baud rate the servo cannot run at, and a module of
//! another kind on a chain's port are errors at their line and column.

use std::path::{Path, PathBuf};

use rig_daq::config::{ConfigError, DynamixelChain, RigConfig};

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

/// A servo table: 6 lines, `id` on the 4th, `baud` on the 6th.
fn servo(name: &str, id: u8, port: &str, baud: u32) -> String {
    format!(
        "[[module]]\nname = \"{name}\"\nkind = \"dynamixel\"\nid = {id}\nport = \"{port}\"\nbaud = {baud}\n"
    )
}

const HEAD: &str = "[rig]\nperiod_ms = 5\nsupply_v = 12\n";

fn wheels(names: &[&str]) -> String {
    names
        .iter()
        .enumerate()
        .map(|(i, m)| {
            format!(
                "[[wheel]]\nn = {}\nmodule = \"{m}\"\ncurrent = {{ source = \"module\" }}\n",
                i + 1
            )
        })
        .collect()
}

#[test]
fn four_servos_on_one_port_and_one_on_another_make_two_chains() {
    let text = [
        HEAD.to_string(),
        servo("fl", 1, "/dev/ttyUSB0", 1_000_000),
        servo("fr", 2, "/dev/ttyUSB0", 1_000_000),
        servo("solo", 1, "/dev/ttyUSB1", 57_600),
        servo("rl", 3, "/dev/ttyUSB0", 1_000_000),
        servo("rr", 4, "/dev/ttyUSB0", 1_000_000),
        wheels(&["fl", "fr", "solo", "rl", "rr"]),
    ]
    .concat();
    let c = parse(&text).unwrap();
    assert_eq!(
        c.dynamixel_chains(),
        [
            DynamixelChain {
                port: PathBuf::from("/dev/ttyUSB0"),
                baud: 1_000_000,
                modules: vec![0, 1, 3, 4],
                fast_sync_read: false,
            },
            DynamixelChain {
                port: PathBuf::from("/dev/ttyUSB1"),
                baud: 57_600,
                modules: vec![2],
                fast_sync_read: false,
            },
        ]
    );
}

#[test]
fn a_duplicate_id_on_one_port_points_at_the_second_id() {
    let text = [
        HEAD.to_string(),
        servo("a", 1, "/dev/ttyUSB0", 57_600),
        servo("b", 1, "/dev/ttyUSB0", 57_600),
    ]
    .concat();
    let (line, col, msg) = one_error(&text);
    // The second table starts on line 10; its id is its 4th line.
    assert_eq!((line, col), (13, 6));
    assert_eq!(
        msg,
        "module `b` has id 1 like module `a` (line 5) on the Dynamixel chain at /dev/ttyUSB0; \
         servos on one port need distinct ids"
    );
    // The same id on two ports is two chains, not a clash.
    let apart = text.replacen("/dev/ttyUSB0", "/dev/ttyUSB1", 1);
    assert!(parse(&apart).is_ok());
}

#[test]
fn a_second_baud_rate_on_one_port_points_at_its_baud() {
    let text = [
        HEAD.to_string(),
        servo("a", 1, "/dev/ttyUSB0", 57_600),
        servo("b", 2, "/dev/ttyUSB0", 1_000_000),
    ]
    .concat();
    let (line, col, msg) = one_error(&text);
    assert_eq!((line, col), (15, 8));
    assert_eq!(
        msg,
        "module `b` runs /dev/ttyUSB0 at 1000000 baud but module `a` (line 5) at 57600; \
         a Dynamixel chain has one baud rate"
    );
    // Left out, the baud is the default 57 600: the same as the first's, so no clash.
    let default = text.replace("baud = 1000000\n", "");
    assert!(parse(&default).is_ok());
    // The first at 1 Mbps and the second at the default: the clash points at its kind.
    let swapped = [
        HEAD.to_string(),
        servo("a", 1, "/dev/ttyUSB0", 1_000_000),
        servo("b", 2, "/dev/ttyUSB0", 57_600).replace("baud = 57600\n", ""),
    ]
    .concat();
    let (line, col, msg) = one_error(&swapped);
    assert_eq!((line, col), (12, 8));
    assert!(
        msg.contains("at 57600 baud but module `a` (line 5) at 1000000"),
        "{msg}"
    );
}

#[test]
fn fast_sync_read_is_chosen_per_chain_and_must_agree_on_a_port() {
    let fast =
        |name: &str, id: u8| servo(name, id, "/dev/ttyUSB0", 1_000_000) + "fast_sync_read = true\n";
    let text = [
        HEAD.to_string(),
        fast("a", 1),
        fast("b", 2),
        wheels(&["a", "b"]),
    ]
    .concat();
    let c = parse(&text).unwrap();
    assert!(c.dynamixel_chains()[0].fast_sync_read);
    // One servo of the port without it: the clash points at that servo's kind.
    let mixed = [
        HEAD.to_string(),
        fast("a", 1),
        servo("b", 2, "/dev/ttyUSB0", 1_000_000),
    ]
    .concat();
    let (line, col, msg) = one_error(&mixed);
    // a takes lines 4..10 (its last is fast_sync_read); b's kind is on line 13.
    assert_eq!((line, col), (13, 8));
    assert_eq!(
        msg,
        "module `b` sets fast_sync_read = false on /dev/ttyUSB0 but module `a` (line 5) true; \
         a Dynamixel chain is read one way, so give every servo on the port the same value"
    );
    // Not a key of a serial module.
    let serial = "[[module]]\nname = \"s\"\nkind = \"serial\"\nid = 1\nport = \"/dev/ttyACM0\"\n\
                  fast_sync_read = true\n";
    let (_, _, msg) = one_error(&[HEAD, serial].concat());
    assert!(
        msg.contains("fast_sync_read") && msg.contains("dynamixel"),
        "{msg}"
    );
}

#[test]
fn a_baud_rate_the_servo_cannot_run_at_is_refused() {
    let text = [HEAD.to_string(), servo("a", 1, "/dev/ttyUSB0", 250_000)].concat();
    let (line, col, msg) = one_error(&text);
    assert_eq!((line, col), (9, 8));
    assert_eq!(
        msg,
        "a Dynamixel servo cannot run at 250000 baud; its Baud Rate(8) offers 9600, 57600, \
         115200, 1000000, 2000000, 3000000, 4000000, 4500000"
    );
}

#[test]
fn a_serial_module_on_a_chains_port_is_refused_either_way_round() {
    let serial = "[[module]]\nname = \"s\"\nkind = \"serial\"\nid = 7\nport = \"/dev/ttyUSB0\"\n";
    let text = [
        HEAD.to_string(),
        servo("a", 1, "/dev/ttyUSB0", 57_600),
        serial.to_string(),
    ]
    .concat();
    let (line, _, msg) = one_error(&text);
    assert_eq!(line, 11);
    assert_eq!(
        msg,
        "module `s` uses port /dev/ttyUSB0 like module `a` (line 5); each needs its own"
    );
    let text = [
        HEAD.to_string(),
        serial.to_string(),
        servo("a", 1, "/dev/ttyUSB0", 57_600),
    ]
    .concat();
    let (line, _, msg) = one_error(&text);
    assert_eq!(line, 10);
    assert!(
        msg.starts_with("module `a` uses port /dev/ttyUSB0 like module `s`"),
        "{msg}"
    );
}

#[test]
fn every_clash_of_a_chain_is_reported_at_once() {
    let text = [
        HEAD.to_string(),
        servo("a", 1, "/dev/ttyUSB0", 57_600),
        servo("b", 1, "/dev/ttyUSB0", 1_000_000),
        servo("c", 3, "/dev/ttyUSB0", 12_345),
    ]
    .concat();
    let err = parse(&text).unwrap_err();
    let lines: Vec<usize> = err.diagnostics().iter().map(|d| d.line).collect();
    // b's id and b's baud; c's baud the servo cannot run at.
    assert_eq!(lines, [13, 15, 21], "{err}");
}
