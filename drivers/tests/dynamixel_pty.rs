//! The Dynamixel bus against the mock chain over a real pseudo-terminal.
//!
//! Timeouts: a request that expects something to arrive (an answer, a damaged answer, a late
//! one) waits [`ANSWER`], 2 s, since the chain's thread can stall tens of ms on a loaded
//! machine and an answer normally takes microseconds. Only a request that expects silence gets
//! the short [`SILENCE`]: nothing would arrive however long it waited, so a stall cannot make it
//! fail. The "late answer" is late by order, not by wall time: the mock holds it back until the
//! next request, so no race decides it.

use std::f64::consts::PI;
use std::time::Duration;

use rig_clock::Clock;
use rig_drivers::dynamixel::control_table as ct;
use rig_drivers::dynamixel::{Bus, DynamixelBus, Error, Model, StatusErrorKind};
use rig_drivers::mock::dynamixel::{MockChain, ServoConfig};
use serialport::TTYPort;

// The MX-64(2.0) units, re-declared from the e-manual as a second reading.
const CURRENT_UNIT_A: f64 = 3.36e-3;
const VELOCITY_UNIT_RAD_S: f64 = 0.229 * 2.0 * PI / 60.0;

/// Response timeout where an answer must arrive: far above any stall of the chain's thread.
const ANSWER: Duration = Duration::from_secs(2);
/// Response timeout where nothing may arrive: short, since only silence is waited out.
const SILENCE: Duration = Duration::from_millis(50);

/// A chain of MX-64s with ids 1, 2, 3 on a virtual clock, and a bus on the host end with a
/// generous timeout (the machine is shared; answers take microseconds, stalls tens of ms).
fn rig() -> (Clock, MockChain, Bus<TTYPort>) {
    let clock = Clock::virtual_clock();
    let servos = (1..=3).map(ServoConfig::mx64).collect();
    let (chain, host) = MockChain::start(servos, clock.clone()).unwrap();
    let bus = Bus::new(host, clock.clone()).with_timeout(ANSWER);
    (clock, chain, bus)
}

/// What the mock's load model reports after `t_s` of following `goal_raw` from rest, quantised
/// as the servo does.
fn expected_after(goal_raw: i32, t_s: f64) -> (f64, f64) {
    let v_rad_s = f64::from(goal_raw) * VELOCITY_UNIT_RAD_S * (1.0 - (-t_s / 0.05).exp());
    let vel_raw = (v_rad_s / VELOCITY_UNIT_RAD_S).round();
    let i_a = (0.1 + 0.05 * v_rad_s.abs()) * v_rad_s.signum();
    let cur_raw = (i_a / CURRENT_UNIT_A).round();
    (vel_raw * VELOCITY_UNIT_RAD_S, cur_raw * CURRENT_UNIT_A)
}

#[test]
fn ping_read_write_round_trip() {
    let (clock, chain, mut bus) = rig();
    let info = bus.ping(1).unwrap();
    assert_eq!((info.model_number, info.firmware_version), (311, 45));
    assert_eq!(bus.model(1), Some(Model::Mx64));
    assert_eq!(bus.read_item(2, ct::MODEL_NUMBER).unwrap(), 311);
    assert_eq!(bus.read(3, 7, 1).unwrap(), [3]); // ID item

    assert_eq!(bus.read_item(1, ct::OPERATING_MODE).unwrap(), 3); // factory default: position
    bus.set_velocity_mode(1).unwrap();
    bus.set_torque(1, true).unwrap();
    bus.set_goal_velocity_rad_s(1, 3.0).unwrap();
    // 3 rad/s = 28.648 rpm = 125.1 units of 0.229 rpm.
    assert_eq!(bus.read_item(1, ct::GOAL_VELOCITY).unwrap(), 125);
    assert_eq!(chain.table(1, ct::TORQUE_ENABLE), Some(1));

    clock.advance(Duration::from_millis(100)); // two time constants
    let (v_rad_s, i_a) = expected_after(125, 0.1);
    let got_v = bus.present_velocity_rad_s(1).unwrap();
    let got_i = bus.present_current_a(1).unwrap();
    assert!(
        (got_v - v_rad_s).abs() < 1e-9,
        "velocity {got_v} vs {v_rad_s}"
    );
    assert!((got_i - i_a).abs() < 1e-9, "current {got_i} vs {i_a}");
    // 125·(1−e⁻²) = 108.1 → 108 raw = 2.590 rad/s; 0.1 + 0.05·2.5918 = 0.2296 A → 68 raw.
    assert!((got_v - 108.0 * VELOCITY_UNIT_RAD_S).abs() < 1e-12);
    assert!((got_i - 68.0 * CURRENT_UNIT_A).abs() < 1e-12);

    // Position: the integral of the lag from rest, target·(t − τ(1 − e^(−t/τ))), in 4096ths of a turn.
    let target_rad_s = 125.0 * VELOCITY_UNIT_RAD_S;
    let pos_rad = target_rad_s * (0.1 - 0.05 * (1.0 - (-2.0f64).exp()));
    let pos_raw = (pos_rad / (2.0 * PI) * 4096.0).round() as u32;
    assert_eq!(bus.read_item(1, ct::PRESENT_POSITION).unwrap(), pos_raw);
    assert_eq!(pos_raw, 111); // 0.1702 rad

    // Servo 2 still has torque off: no current, no motion.
    assert_eq!(bus.present_current_a(2).unwrap(), 0.0);
    assert_eq!(bus.stats().timeouts, 0);
    assert_eq!(bus.decoder_stats().crc_errors, 0);
}

#[test]
fn header_bytes_inside_data_survive_stuffing_both_ways() {
    let (_clock, chain, mut bus) = rig();
    // Homing Offset -131073 = 0xFFFDFFFF is FF FF FD FF on the wire: the header pattern,
    // stuffed by both sides (Goal Position could not hold it: 0..=4095 in position mode).
    bus.write_item(2, ct::HOMING_OFFSET, 0xFFFD_FFFF).unwrap();
    assert_eq!(chain.table(2, ct::HOMING_OFFSET), Some(0xFFFD_FFFF));
    assert_eq!(bus.read_item(2, ct::HOMING_OFFSET).unwrap(), 0xFFFD_FFFF);
    assert_eq!(chain.decoder_stats().crc_errors, 0);
}

#[test]
fn sync_write_then_sync_read_several_ids() {
    let (clock, _chain, mut bus) = rig();
    for id in 1..=3 {
        bus.set_velocity_mode(id).unwrap();
        bus.set_torque(id, true).unwrap();
    }
    bus.sync_set_goal_velocity_rad_s(&[(1, 1.0), (2, -2.0), (3, 4.0)])
        .unwrap();
    let goals = bus
        .sync_read(&[1, 2, 3], ct::GOAL_VELOCITY.address, 4)
        .unwrap();
    let raw: Vec<i32> = goals
        .iter()
        .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    // 1 rad/s = 41.7 raw, -2 rad/s = -83.4, 4 rad/s = 166.8.
    assert_eq!(raw, [42, -83, 167]);

    clock.advance(Duration::from_secs(1)); // 20 time constants: at the goal
    let currents = bus.sync_present_current_a(&[3, 1, 2]).unwrap();
    let want: Vec<f64> = [167, 42, -83]
        .iter()
        .map(|&g| expected_after(g, 1.0).1)
        .collect();
    for (got, want) in currents.iter().zip(&want) {
        assert!((got - want).abs() < 1e-9, "{currents:?} vs {want:?}");
    }
    // Id 2 turns backwards: negative current.
    assert!(currents[2] < -0.1);
}

#[test]
fn bus_opened_by_path() {
    let clock = Clock::virtual_clock();
    let (chain, host) = MockChain::start(vec![ServoConfig::mx64(5)], clock.clone()).unwrap();
    let path = chain.port_name().unwrap().to_string();
    let mut bus = DynamixelBus::open(&path, 1_000_000, clock)
        .unwrap()
        .with_timeout(ANSWER);
    assert_eq!(bus.ping(5).unwrap().model_number, 311);
    drop(bus);
    drop(host); // the pair's own host end, kept open until here
}

#[test]
fn garbage_between_answers_is_skipped() {
    let (_clock, chain, mut bus) = rig();
    // Noise, a header with a bad reserved byte, then a false header (id 1, length 3) whose
    // "CRC" AA BB is wrong: the decoder must drop all 16 bytes and find the real answer.
    let garbage = [
        0x13, 0x37, 0xFF, 0xFF, 0xFD, 0x01, 0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x55, 0xAA,
        0xBB,
    ];
    chain.set_garbage(&garbage);
    let n = 50;
    for _ in 0..n {
        assert_eq!(bus.ping(1).unwrap().model_number, 311);
    }
    let s = bus.decoder_stats();
    assert_eq!(s.packets, n);
    assert_eq!(s.crc_errors, n);
    assert_eq!(s.bytes_skipped, n * garbage.len() as u64);
}

#[test]
fn silent_servo_times_out_instead_of_hanging() {
    let (_clock, chain, bus) = rig();
    // Only silence is expected here, so the short timeout cannot be broken by a stall.
    let mut bus = bus.with_timeout(SILENCE);
    assert!(chain.set_silent(2, true));
    match bus.read_item(2, ct::PRESENT_CURRENT) {
        // On the virtual clock the wait is counted from the port's read timeouts: exactly 50 ms.
        Err(Error::Timeout { id: 2, waited_ms }) => assert_eq!(waited_ms, 50),
        other => panic!("expected a timeout, got {other:?}"),
    }
    // Ids 1 and 3 must answer before the timeout may name id 2 as the one missing (a stall
    // past a short timeout would name id 1): the generous timeout, waited out in full for id 2.
    let mut bus = bus.with_timeout(ANSWER);
    match bus.sync_read(&[1, 2, 3], ct::PRESENT_CURRENT.address, 2) {
        Err(Error::Timeout { id: 2, waited_ms }) => assert_eq!(waited_ms, 2000),
        other => panic!("expected a timeout on id 2, got {other:?}"),
    }
    // The answers of 1 and 3 did arrive; they are not counted as strays.
    assert_eq!(bus.stats().stray_packets, 0);
    // The bus is not left out of step: the next request to a live servo works.
    assert_eq!(bus.ping(1).unwrap().model_number, 311);
    chain.set_silent(2, false);
    assert_eq!(bus.ping(2).unwrap().model_number, 311);
    assert_eq!(bus.stats().timeouts, 2);
}

#[test]
fn silent_servo_times_out_on_the_monotonic_clock() {
    let clock = Clock::monotonic();
    let (chain, host) = MockChain::start(vec![ServoConfig::mx64(1)], clock.clone()).unwrap();
    chain.set_silent(1, true);
    // Silence expected: a short timeout, checked only from below.
    let mut bus = Bus::new(host, clock).with_timeout(Duration::from_millis(30));
    match bus.ping(1) {
        Err(Error::Timeout { id: 1, waited_ms }) => assert!(waited_ms >= 30),
        other => panic!("expected a timeout, got {other:?}"),
    }
}

#[test]
fn hardware_alert_is_surfaced_and_readable() {
    let (_clock, chain, mut bus) = rig();
    bus.set_torque(3, true).unwrap();
    assert!(chain.set_hardware_error(3, 0x20)); // overload
    match bus.ping(3) {
        Err(Error::Alert {
            id: 3,
            error: 0x80,
            params,
        }) => assert_eq!(params, [0x37, 0x01, 45]),
        other => panic!("expected an alert, got {other:?}"),
    }
    assert_eq!(bus.hardware_error_status(3).unwrap(), 0x20);
    // Shutdown turned torque off; turning it back on fails until a reboot.
    assert_eq!(chain.table(3, ct::TORQUE_ENABLE), Some(0));
    match bus.set_torque(3, true) {
        Err(Error::Status {
            id: 3,
            error: 0x81,
            kind: StatusErrorKind::ResultFail,
        }) => {}
        other => panic!("expected result fail with alert, got {other:?}"),
    }
    // Neighbours are unaffected.
    assert_eq!(bus.ping(1).unwrap().model_number, 311);
}

#[test]
fn status_errors_are_typed() {
    let (_clock, _chain, mut bus) = rig();
    bus.set_velocity_mode(1).unwrap();
    bus.set_torque(1, true).unwrap();
    // Operating Mode is EEPROM: refused with torque on.
    match bus.set_velocity_mode(1) {
        Err(Error::Status {
            id: 1,
            error: 0x07,
            kind: StatusErrorKind::Access,
        }) => {}
        other => panic!("expected access error, got {other:?}"),
    }
    // 20 rad/s = 834 raw, above Velocity Limit(44) = 435.
    match bus.set_goal_velocity_rad_s(1, 20.0) {
        Err(Error::Status {
            id: 1,
            error: 0x06,
            kind: StatusErrorKind::DataLimit,
        }) => {}
        other => panic!("expected data limit error, got {other:?}"),
    }
    // Present Current is read-only.
    match bus.write(1, ct::PRESENT_CURRENT.address, &[0, 0]) {
        Err(Error::Status {
            error: 0x07,
            kind: StatusErrorKind::Access,
            ..
        }) => {}
        other => panic!("expected access error, got {other:?}"),
    }
    // Half of Goal Velocity.
    match bus.write(1, ct::GOAL_VELOCITY.address, &[1, 0]) {
        Err(Error::Status {
            error: 0x05,
            kind: StatusErrorKind::DataLength,
            ..
        }) => {}
        other => panic!("expected data length error, got {other:?}"),
    }
    // EEPROM (Velocity Limit) while torque is on.
    match bus.write_item(1, ct::VELOCITY_LIMIT, 500) {
        Err(Error::Status {
            kind: StatusErrorKind::Access,
            ..
        }) => {}
        other => panic!("expected access error, got {other:?}"),
    }
    bus.set_torque(1, false).unwrap();
    bus.write_item(1, ct::VELOCITY_LIMIT, 500).unwrap();
    assert!(matches!(bus.ping(253), Err(Error::InvalidId { id: 253 })));
}

#[test]
fn damaged_answer_is_a_crc_error_with_both_values() {
    // The damaged answer must arrive before the timeout, so the generous one; the bus waits it
    // out in full (a good answer might still follow), 2 s of real time for this test.
    let (_clock, chain, mut bus) = rig();
    chain.corrupt_answers(1);
    match bus.ping(1) {
        // The mock flips the low bit of the CRC's high byte.
        Err(Error::Crc {
            id: 1,
            expected,
            got,
        }) => assert_eq!(got, expected ^ 0x0100),
        other => panic!("expected a CRC error, got {other:?}"),
    }
    assert_eq!(bus.stats().timeouts, 1);
    assert_eq!(bus.ping(1).unwrap().model_number, 311);
    assert_eq!(bus.decoder_stats().crc_errors, 1);
}

#[test]
fn late_answer_of_another_shape_is_not_taken_for_the_current_one() {
    let (_clock, chain, bus) = rig();
    // The mock holds the ping answer back until it answers the next request: the first request
    // meets silence whatever the timing, so a short timeout is safe for it.
    let mut bus = bus.with_timeout(SILENCE);
    chain.delay_answers(1);
    match bus.ping(1) {
        Err(Error::Timeout { id: 1, .. }) => {}
        other => panic!("expected a timeout, got {other:?}"),
    }
    // From here answers are expected: the generous timeout. The ping answer (3 bytes) arrives
    // just before the read answer (2 bytes), in the same write.
    bus = bus.with_timeout(ANSWER);
    assert_eq!(bus.read(1, ct::PRESENT_CURRENT.address, 2).unwrap(), [0, 0]);
    assert_eq!(bus.stats().stray_packets, 1);
    assert_eq!(bus.ping(1).unwrap().model_number, 311);
    assert_eq!(bus.stats().timeouts, 1);
}

#[test]
fn goal_velocity_does_nothing_outside_velocity_mode() {
    let (clock, _chain, mut bus) = rig();
    bus.set_torque(2, true).unwrap(); // still in position control mode (3)
    bus.set_goal_velocity_rad_s(2, 2.0).unwrap();
    clock.advance(Duration::from_secs(1));
    assert_eq!(bus.present_velocity_rad_s(2).unwrap(), 0.0);
    // Torque on at rest: the idle current, 0.1 A → 30 raw (29.76) → 0.1008 A.
    let i_a = bus.present_current_a(2).unwrap();
    assert!((i_a - 30.0 * CURRENT_UNIT_A).abs() < 1e-12, "{i_a}");
}

#[test]
fn damaged_instruction_gets_a_crc_error_status() {
    use rig_drivers::dynamixel::packet::{encode, Decoder, Status};
    use serialport::SerialPort;
    use std::io::{Read, Write};
    let clock = Clock::virtual_clock();
    let (chain, mut host) = MockChain::start(vec![ServoConfig::mx64(1)], clock).unwrap();
    let mut ping = Vec::new();
    encode(1, 0x01, &[], &mut ping).unwrap();
    *ping.last_mut().unwrap() ^= 0xFF;
    host.write_all(&ping).unwrap();
    host.set_timeout(Duration::from_secs(2)).unwrap();
    let mut d = Decoder::new();
    let mut buf = [0u8; 64];
    let status = loop {
        let n = host.read(&mut buf).unwrap();
        d.push(&buf[..n]);
        if let Some(p) = d.next_packet() {
            break Status::from_packet(p.unwrap()).unwrap();
        }
    };
    assert_eq!((status.id, status.error, status.params.len()), (1, 0x03, 0));
    assert_eq!(chain.decoder_stats().crc_errors, 1);
    assert_eq!(chain.instructions(), 0);
}

#[test]
fn chain_gone_is_an_io_error_not_a_hang() {
    let (_clock, chain, mut bus) = rig();
    assert!(bus.ping(1).is_ok());
    drop(chain);
    // Linux reports EIO on the host's end once the other end is gone.
    match bus.ping(1) {
        Err(Error::Io(_)) => {}
        other => panic!("expected an I/O error, got {other:?}"),
    }
}
