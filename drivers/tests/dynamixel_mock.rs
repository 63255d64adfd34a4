//! The mock chain against the MX-64(2.0) e-manual, item by item and instruction by
//! instruction, through rig's own bus over a real pseudo-terminal; and the paced mock's
//! schedule against the wire-time arithmetic, computed here by hand.
//!
//! Addresses and defaults are re-declared from the e-manual as a second reading (ads1x1x's
//! habit), not taken from `control_table`.

use std::time::Duration;

use rig_clock::Clock;
use rig_drivers::dynamixel::control_table as ct;
use rig_drivers::dynamixel::packet::Instruction;
use rig_drivers::dynamixel::{Bus, Error, Model, StatusErrorKind};
use rig_drivers::mock::dynamixel::{MockChain, Pacing, ServoConfig, BOOT_TIME, CLEAR_MULTI_TURN};
use serialport::TTYPort;

/// Where an answer must arrive: far above any stall of the chain's thread.
const ANSWER: Duration = Duration::from_secs(2);
/// Where nothing may arrive.
const SILENCE: Duration = Duration::from_millis(50);

fn chain(ids: &[u8], pacing: Pacing, clock: &Clock) -> (MockChain, Bus<TTYPort>) {
    let servos = ids.iter().map(|&id| ServoConfig::mx64(id)).collect();
    let (chain, host) = MockChain::start_with(servos, pacing, clock.clone()).unwrap();
    (chain, Bus::new(host, clock.clone()).with_timeout(ANSWER))
}

fn rig() -> (Clock, MockChain, Bus<TTYPort>) {
    let clock = Clock::virtual_clock();
    let (c, b) = chain(&[1, 2, 3], Pacing::Instant, &clock);
    (clock, c, b)
}

fn expect_status(r: Result<(), Error>, want: StatusErrorKind) {
    match r {
        Err(Error::Status { kind, .. }) if kind == want => {}
        other => panic!("expected {want:?}, got {other:?}"),
    }
}

fn expect_timeout<T: std::fmt::Debug>(r: Result<T, Error>) {
    assert!(
        matches!(r, Err(Error::Timeout { .. })),
        "expected timeout, got {r:?}"
    );
}

#[test]
fn factory_defaults_of_the_whole_table() {
    let (_clock, _chain, mut bus) = rig();
    // (address, size, e-manual initial value)
    let defaults: [(u16, u16, u32); 22] = [
        (0, 2, 311),    // Model Number
        (7, 1, 1),      // ID (servo 1)
        (8, 1, 1),      // Baud Rate: 57 600
        (9, 1, 250),    // Return Delay Time: 500 µs
        (10, 1, 0),     // Drive Mode
        (11, 1, 3),     // Operating Mode: position
        (12, 1, 255),   // Secondary ID
        (13, 1, 2),     // Protocol Type
        (24, 4, 10),    // Moving Threshold
        (31, 1, 80),    // Temperature Limit
        (32, 2, 160),   // Max Voltage Limit
        (34, 2, 95),    // Min Voltage Limit
        (36, 2, 885),   // PWM Limit
        (38, 2, 1941),  // Current Limit
        (40, 4, 32767), // Acceleration Limit
        (44, 4, 435),   // Velocity Limit
        (48, 4, 4095),  // Max Position Limit
        (63, 1, 52),    // Shutdown
        (68, 1, 2),     // Status Return Level
        (76, 2, 1920),  // Velocity I Gain
        (84, 2, 850),   // Position P Gain
        (168, 2, 224),  // Indirect Address 1
    ];
    for (address, size, want) in defaults {
        let got = bus.read(1, address, size).unwrap();
        let v = got
            .iter()
            .rev()
            .fold(0u32, |acc, &b| (acc << 8) | u32::from(b));
        assert_eq!(v, want, "address {address}");
    }
    assert_eq!(bus.read(1, 578, 2).unwrap(), 634u16.to_le_bytes()); // Indirect Address 29
    assert_eq!(bus.read(1, 632, 2).unwrap(), 661u16.to_le_bytes()); // Indirect Address 56
                                                                    // The items the old 16-item table lacked are writable now.
    bus.write_item(1, ct::RETURN_DELAY_TIME, 0).unwrap();
    bus.write_item(1, ct::VELOCITY_P_GAIN, 200).unwrap();
    bus.write_item(1, ct::PROFILE_ACCELERATION, 50).unwrap();
    bus.write_item(1, ct::PROFILE_VELOCITY, 100).unwrap();
    assert_eq!(bus.read_item(1, ct::VELOCITY_P_GAIN).unwrap(), 200);
    // Past the table's end (661) is an Access error.
    match bus.read(1, 660, 4) {
        Err(Error::Status {
            kind: StatusErrorKind::Access,
            ..
        }) => {}
        other => panic!("expected access error, got {other:?}"),
    }
}

#[test]
fn out_of_range_values_are_data_range_errors_and_not_stored() {
    let (_clock, chain, mut bus) = rig();
    expect_status(
        bus.write_item(1, ct::OPERATING_MODE, 2),
        StatusErrorKind::DataRange,
    );
    expect_status(
        bus.write_item(1, ct::VELOCITY_LIMIT, 5000),
        StatusErrorKind::DataRange,
    );
    expect_status(
        bus.write_item(1, ct::STATUS_RETURN_LEVEL, 3),
        StatusErrorKind::DataRange,
    );
    expect_status(
        bus.write_item(1, ct::BAUD_RATE, 8),
        StatusErrorKind::DataRange,
    );
    assert_eq!(chain.table(1, ct::OPERATING_MODE), Some(3));
    assert_eq!(chain.table(1, ct::VELOCITY_LIMIT), Some(435));
    // The edges are accepted.
    bus.write_item(1, ct::VELOCITY_LIMIT, 1023).unwrap();
    bus.write_item(1, ct::OPERATING_MODE, 16).unwrap();
    // Goal Position beyond Max Position Limit in position mode: Data Limit.
    bus.write_item(2, ct::GOAL_POSITION, 4095).unwrap();
    expect_status(
        bus.write_item(2, ct::GOAL_POSITION, 4096),
        StatusErrorKind::DataLimit,
    );
}

#[test]
fn an_id_change_takes_effect_at_once() {
    let (_clock, chain, mut bus) = rig();
    bus.write_item(2, ct::ID, 5).unwrap();
    assert_eq!(chain.ids(), [1, 5, 3]);
    assert_eq!(bus.ping(5).unwrap().model_number, 311);
    let mut bus = bus.with_timeout(SILENCE);
    expect_timeout(bus.ping(2));
    // The bus moved what it knew about 2 to 5.
    assert!(bus.model(5).is_some());
}

#[test]
fn status_return_level_decides_what_is_answered() {
    let (_clock, chain, bus) = rig();
    let mut bus = bus.with_timeout(SILENCE);
    // Level 1: Ping and Read answered, Write not (the bus knows and does not wait).
    bus.set_status_return_level(1, 1).unwrap();
    assert_eq!(bus.status_level(1), 1);
    bus.write_item(1, ct::LED, 1).unwrap();
    assert_eq!(bus.read_item(1, ct::LED).unwrap(), 1);
    assert_eq!(chain.table(1, ct::LED), Some(1));
    // A Write that waits anyway times out: the servo is silent.
    expect_timeout(bus.request(1, Instruction::Write, &[65, 0, 0], 0));
    // Level 0: Ping only.
    bus.set_status_return_level(1, 0).unwrap();
    expect_timeout(bus.read_item(1, ct::LED));
    assert_eq!(bus.ping(1).unwrap().model_number, 311);
    // Sync Read follows the level too; the others still answer.
    bus.set_status_return_level(2, 1).unwrap();
    let d = bus.sync_read(&[2, 3], ct::ID.address, 1).unwrap();
    assert_eq!(d, [vec![2], vec![3]]);
}

#[test]
fn status_items_follow_the_turning_shaft() {
    let (clock, chain, mut bus) = rig();
    bus.set_velocity_mode(1).unwrap();
    bus.set_torque(1, true).unwrap();
    bus.write_item(1, ct::GOAL_VELOCITY, 100).unwrap();
    clock.advance(Duration::from_millis(250)); // five time constants
    assert_eq!(bus.read_item(1, ct::REALTIME_TICK).unwrap(), 250);
    assert_eq!(bus.read_item(1, ct::MOVING).unwrap(), 1);
    assert_eq!(bus.read_item(1, ct::VELOCITY_TRAJECTORY).unwrap(), 100);
    // No profile (Profile Acceleration 0), reached: Moving Status 0.
    assert_eq!(bus.read_item(1, ct::MOVING_STATUS).unwrap(), 0);
    // Present PWM: 885 · v / no-load speed; v = 100·(1−e⁻⁵) raw of 0.229 rpm = 22.746 rpm,
    // 22.746 / 63 · 885 = 319.5 → 320 (rounded from the unrounded velocity).
    let v_rpm = 100.0 * 0.229 * (1.0 - (-5.0f64).exp());
    let pwm = (v_rpm / 63.0 * 885.0).round() as u32;
    assert_eq!(bus.read_item(1, ct::PRESENT_PWM).unwrap(), pwm);
    assert_eq!(pwm, 320);
    // Servo 2 stands still: Moving 0, PWM 0.
    assert_eq!(bus.read_item(2, ct::MOVING).unwrap(), 0);
    assert_eq!(bus.read_item(2, ct::PRESENT_PWM).unwrap(), 0);
    // With a profile: the trajectory ramps, Moving Status shows it (0x10 | 0x02).
    bus.write_item(1, ct::PROFILE_ACCELERATION, 10).unwrap();
    bus.write_item(1, ct::GOAL_VELOCITY, 300).unwrap();
    clock.advance(Duration::from_millis(100));
    // 10 · 214.577 rev/min² = 35.76 rpm/s: 3.576 rpm in 0.1 s = 15.6 raw above 100.
    assert_eq!(bus.read_item(1, ct::VELOCITY_TRAJECTORY).unwrap(), 116);
    assert_eq!(bus.read_item(1, ct::MOVING_STATUS).unwrap(), 0x12);
    // Realtime Tick wraps after 32767 ms.
    clock.advance(Duration::from_millis(40_000 - 350));
    assert_eq!(
        bus.read_item(2, ct::REALTIME_TICK).unwrap(),
        40_000 - 32_768
    );
    drop(chain);
}

#[test]
fn reboot_clears_a_hardware_error_and_restores_ram() {
    let (clock, chain, mut bus) = rig();
    bus.write_item(1, ct::LED, 1).unwrap();
    bus.write_item(1, ct::RETURN_DELAY_TIME, 10).unwrap(); // EEPROM: kept
    chain.set_hardware_error(1, 0x20);
    expect_status(bus.set_torque(1, true), StatusErrorKind::ResultFail);
    bus.reboot(1).unwrap();
    // Booting: silent for a while.
    let mut bus = bus.with_timeout(SILENCE);
    expect_timeout(bus.ping(1));
    clock.advance(BOOT_TIME);
    let mut bus = bus.with_timeout(ANSWER);
    assert_eq!(bus.hardware_error_status(1).unwrap(), 0);
    assert_eq!(bus.read_item(1, ct::LED).unwrap(), 0);
    assert_eq!(bus.read_item(1, ct::RETURN_DELAY_TIME).unwrap(), 10);
    bus.set_torque(1, true).unwrap();
}

#[test]
fn reg_write_waits_for_action() {
    let (_clock, chain, mut bus) = rig();
    bus.request(1, Instruction::RegWrite, &[65, 0, 1], 0)
        .unwrap();
    assert_eq!(chain.table(1, ct::REGISTERED_INSTRUCTION), Some(1));
    assert_eq!(chain.table(1, ct::LED), Some(0));
    // A bad value is refused at registration.
    match bus.request(1, Instruction::RegWrite, &[11, 0, 2], 0) {
        Err(Error::Status {
            kind: StatusErrorKind::DataRange,
            ..
        }) => {}
        other => panic!("expected data range error, got {other:?}"),
    }
    bus.request(1, Instruction::Action, &[], 0).unwrap();
    assert_eq!(chain.table(1, ct::LED), Some(1));
    assert_eq!(chain.table(1, ct::REGISTERED_INSTRUCTION), Some(0));
}

#[test]
fn factory_reset_options() {
    let clock = Clock::virtual_clock();
    let (chain, mut bus) = chain(&[7], Pacing::Instant, &clock);
    bus.write_item(7, ct::RETURN_DELAY_TIME, 0).unwrap();
    bus.write_item(7, ct::BAUD_RATE, 3).unwrap();
    // 0x02: all but ID and baud rate.
    bus.request(7, Instruction::FactoryReset, &[0x02], 0)
        .unwrap();
    clock.advance(BOOT_TIME);
    assert_eq!(chain.table(7, ct::RETURN_DELAY_TIME), Some(250));
    assert_eq!(chain.table(7, ct::BAUD_RATE), Some(3));
    // 0x01: all but ID.
    bus.request(7, Instruction::FactoryReset, &[0x01], 0)
        .unwrap();
    clock.advance(BOOT_TIME);
    assert_eq!(chain.table(7, ct::BAUD_RATE), Some(1));
    assert_eq!(chain.ids(), [7]);
    // 0xFF: everything, ID back to 1.
    bus.request(7, Instruction::FactoryReset, &[0xFF], 0)
        .unwrap();
    clock.advance(BOOT_TIME);
    assert_eq!(chain.ids(), [1]);
    assert_eq!(bus.ping(1).unwrap().model_number, 311);
}

#[test]
fn clear_resets_the_multi_turn_count_only_when_stopped() {
    let (clock, chain, mut bus) = rig();
    bus.write_item(1, ct::OPERATING_MODE, 4).unwrap(); // extended position
    bus.set_torque(1, false).unwrap();
    bus.set_velocity_mode(1).unwrap();
    bus.set_torque(1, true).unwrap();
    bus.write_item(1, ct::GOAL_VELOCITY, 400).unwrap(); // 9.6 rad/s
    clock.advance(Duration::from_secs(2)); // about 3 turns
    match bus.request(1, Instruction::Clear, &CLEAR_MULTI_TURN, 0) {
        Err(Error::Status {
            kind: StatusErrorKind::ResultFail,
            ..
        }) => {}
        other => panic!("expected result fail while moving, got {other:?}"),
    }
    bus.set_torque(1, false).unwrap();
    clock.advance(Duration::from_secs(1)); // 20 τ: stopped
    let before = bus.read_item(1, ct::PRESENT_POSITION).unwrap() as i32;
    assert!(before > 2 * 4096, "{before}");
    bus.request(1, Instruction::Clear, &CLEAR_MULTI_TURN, 0)
        .unwrap();
    let after = bus.read_item(1, ct::PRESENT_POSITION).unwrap() as i32;
    assert_eq!(after, before.rem_euclid(4096));
    drop(chain);
}

#[test]
fn bulk_read_and_bulk_write_different_items() {
    let (_clock, chain, mut bus) = rig();
    let goal = 40i32.to_le_bytes();
    bus.bulk_write(&[(1, 65, &[1][..]), (3, 104, &goal[..])])
        .unwrap();
    // Nothing answers a Bulk Write: a Ping after it shows the chain has handled it.
    bus.ping(1).unwrap();
    assert_eq!(chain.table(1, ct::LED), Some(1));
    assert_eq!(chain.table(3, ct::GOAL_VELOCITY), Some(40));
    let d = bus
        .bulk_read(&[(1, 65, 1), (2, 0, 2), (3, 104, 4)])
        .unwrap();
    assert_eq!(d, [vec![1], vec![0x37, 0x01], goal.to_vec()]);
}

#[test]
fn indirect_data_reads_and_writes_through() {
    let (_clock, chain, mut bus) = rig();
    // Indirect Address 1 and 29 → LED(65).
    bus.write(1, 168, &65u16.to_le_bytes()).unwrap();
    bus.write(1, 578, &65u16.to_le_bytes()).unwrap();
    bus.write(1, 224, &[1]).unwrap();
    assert_eq!(chain.table(1, ct::LED), Some(1));
    assert_eq!(bus.read(1, 634, 1).unwrap(), [1]);
    // Indirect addresses reach the RAM area only (64..=661): ID(7) is out of range.
    expect_status(
        bus.write(1, 578, &7u16.to_le_bytes()),
        StatusErrorKind::DataRange,
    );
}

/// The paced chain on a virtual clock: the clock jumps by exactly the wire schedule, so the
/// host's elapsed time equals the hand-computed transaction time.
#[test]
fn paced_read_takes_the_wire_time_at_57600() {
    let clock = Clock::virtual_clock();
    let (chain, mut bus) = chain(&[1, 2, 3, 4], Pacing::Wire, &clock);
    for id in 1..=4 {
        bus.set_model(id, Model::Mx64); // no Ping inside the timed requests
    }
    let t0 = clock.now();
    bus.read_item(1, ct::PRESENT_VELOCITY).unwrap();
    let elapsed = clock.now() - t0;
    // 14-byte request + 500 µs + 15-byte answer, 10 bits a byte at 57 600 bd:
    // 290 / 57 600 s = 5 034 722.2 ns (rounded up) + 500 000 ns.
    let want = Duration::from_nanos(5_034_723 + 500_000);
    assert_eq!(chain.last_schedule().unwrap().end(), want);
    assert_eq!(elapsed, want);
    assert!(elapsed >= Duration::from_micros(5_200));
    // Sync Read of current + velocity (6 bytes) from 4 servos at the default return delay:
    // 18-byte request, 4 × (500 µs + 17 bytes).
    let t0 = clock.now();
    bus.sync_present_current_velocity(&[1, 2, 3, 4]).unwrap();
    let s = chain.last_schedule().unwrap();
    let byte_ns = 10.0e9 / 57_600.0;
    let want_ns = (18.0 + 4.0 * 17.0) * byte_ns + 4.0 * 500_000.0;
    assert!((s.end().as_nanos() as f64 - want_ns).abs() < 5.0, "{s:?}");
    assert_eq!(clock.now() - t0, s.end());
    let ends: Vec<u8> = s.answers.iter().map(|a| a.0).collect();
    assert_eq!(ends, [1, 2, 3, 4]);
}

#[test]
fn paced_sync_read_at_1_mbps_with_return_delay_zero() {
    let clock = Clock::virtual_clock();
    let servos = (1..=4)
        .map(|id| ServoConfig::mx64(id).with_baud(1_000_000))
        .collect();
    let (chain, host) = MockChain::start_with(servos, Pacing::Wire, clock.clone()).unwrap();
    let mut bus = Bus::new(host, clock.clone())
        .with_timeout(ANSWER)
        .with_baud(1_000_000);
    for id in 1..=4 {
        bus.set_model(id, Model::Mx64);
        bus.set_return_delay_time(id, 0).unwrap();
    }
    let t0 = clock.now();
    bus.sync_present_current_velocity(&[1, 2, 3, 4]).unwrap();
    // 18 + 4 × 17 bytes = 86 bytes = 860 µs at 1 Mbps: fits a 5 ms tick with room.
    assert_eq!(clock.now() - t0, Duration::from_micros(860));
    drop(chain);
}

/// On the monotonic clock the pacing is real sleeping: the read takes at least the wire time
/// (the upper bound only guards against a hang; the machine is shared).
#[test]
fn paced_read_on_the_monotonic_clock_is_not_faster_than_the_wire() {
    let clock = Clock::monotonic();
    let (_chain, bus) = chain(&[1], Pacing::Wire, &clock);
    let mut bus = bus.with_baud(57_600);
    let t0 = clock.now();
    bus.read_item(1, ct::PRESENT_VELOCITY).unwrap();
    let elapsed = clock.now() - t0;
    assert!(elapsed >= Duration::from_micros(5_500), "{elapsed:?}");
    assert!(elapsed < Duration::from_millis(1_500), "{elapsed:?}");
}
