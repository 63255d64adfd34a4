//! The Dynamixel chain source against the mock chain on a real pseudo-terminal: four servos on
//! one bus get one Sync Write and one Sync Read a tick, each servo's source reports its own
//! current and speed, and a servo that stops answering fails only its own polls, leaves the
//! Sync Read and rejoins when it answers again.

use std::time::Duration;

use rig_clock::Clock;
use rig_daq::calibration::Calibration;
use rig_daq::command::WheelCommand;
use rig_daq::sample::{Quantity, Sample};
use rig_daq::scheduler::Tick;
use rig_daq::source::{ChainOptions, ChainServo, DynamixelSource, Source};
use rig_drivers::dynamixel::Bus;
use rig_drivers::mock::dynamixel::{MockChain, Pacing, ServoConfig};
use serialport::TTYPort;

const PERIOD: Duration = Duration::from_millis(5);
/// The mock's velocity lag (ServoConfig::mx64).
const TAU_S: f64 = 0.05;
/// Raw velocity unit of the MX-64: 0.229 rpm in rad/s.
const VELOCITY_UNIT: f64 = 0.229 * 2.0 * std::f64::consts::PI / 60.0;

type Sources = Vec<DynamixelSource<TTYPort>>;

/// One servo per id, each on the wheel of its number.
fn chain_servos(ids: &[u8]) -> Vec<ChainServo> {
    ids.iter()
        .map(|&id| ChainServo {
            name: format!("wheel{id}"),
            id,
            wheel: id,
            calibration: Calibration::IDENTITY,
        })
        .collect()
}

fn chain(ids: &[u8], options: ChainOptions, clock: &Clock) -> (MockChain, Sources) {
    let servos = ids.iter().map(|&id| ServoConfig::mx64(id)).collect();
    let (mock, host) = MockChain::start_with(servos, Pacing::Instant, clock.clone()).unwrap();
    let bus = Bus::new(host, clock.clone()).with_timeout(Duration::from_secs(2));
    let servos = chain_servos(ids);
    let sources = DynamixelSource::open_chain(bus, servos, clock.clone(), options).unwrap();
    (mock, sources)
}

/// For tests in which every servo answers: a response slack no stall of a loaded machine
/// reaches (the mock chain answers from a thread of its own, on the machine's time, while the
/// test's clock is virtual), so a late thread is not taken for a silent servo.
fn answering() -> ChainOptions {
    ChainOptions {
        response_slack: Duration::from_millis(500),
        ..ChainOptions::default()
    }
}

fn tick(index: u64) -> Tick {
    Tick {
        index,
        deadline: PERIOD * index as u32,
        lateness: Duration::ZERO,
        missed_before: 0,
    }
}

/// Command every source, then poll every source, as the tick loop does; the samples and which
/// polls failed.
fn run_tick(sources: &mut Sources, k: u64, speeds: &[f64]) -> (Vec<Sample>, Vec<bool>) {
    let t = tick(k);
    for (s, &w) in sources.iter_mut().zip(speeds) {
        s.command(&t, WheelCommand::Speed(w)).unwrap();
    }
    let mut out = Vec::new();
    let ok = sources
        .iter_mut()
        .map(|s| s.poll(&t, &mut out).is_ok())
        .collect();
    (out, ok)
}

fn value(samples: &[Sample], wheel: u8, q: Quantity) -> Option<f64> {
    samples
        .iter()
        .find(|s| s.topic.wheel == wheel && s.topic.quantity == q)
        .map(|s| s.value)
}

#[test]
fn four_servos_share_one_sync_write_and_one_sync_read_a_tick() {
    let clock = Clock::virtual_clock();
    let (mock, mut sources) = chain(&[1, 2, 3, 4], answering(), &clock);
    let speeds = [1.0, -1.0, 2.0, -2.0];
    let before = mock.instructions();
    let ticks = 40u64;
    let mut last = Vec::new();
    for k in 0..ticks {
        let (samples, ok) = run_tick(&mut sources, k, &speeds);
        assert_eq!(ok, [true; 4], "tick {k}");
        assert_eq!(samples.len(), 8, "a current and a speed per servo");
        last = samples;
        clock.advance(PERIOD);
    }
    // Exactly two instructions a tick for the four servos.
    assert_eq!(mock.instructions() - before, 2 * ticks);
    let stats = sources[0].chain_stats();
    assert_eq!((stats.sync_writes, stats.group_reads), (ticks, ticks));
    // The last read saw 39 periods since the first goal: v = w (1 − e^(−t/τ)), quantised to
    // the velocity unit and read back within one unit.
    let t_s = 39.0 * PERIOD.as_secs_f64();
    for (id, &w) in (1u8..=4).zip(&speeds) {
        let want = w * (1.0 - (-t_s / TAU_S).exp());
        let got = value(&last, id, Quantity::Speed).unwrap();
        assert!(
            (got - want).abs() <= VELOCITY_UNIT,
            "servo {id}: {got} vs {want}"
        );
        // Current follows the mock's load model, with the sign of the speed.
        let i = value(&last, id, Quantity::Current).unwrap();
        let want_i = want.signum() * (0.1 + 0.05 * want.abs());
        assert!(
            (i - want_i).abs() < 0.0034,
            "servo {id}: {i} A vs {want_i} A"
        );
    }
    // Health per servo: its own answers.
    let h = sources[2].health().unwrap();
    assert_eq!((h.frames, h.timeouts), (ticks, 0));
}

#[test]
fn a_silent_servo_fails_its_own_polls_and_rejoins_when_it_answers() {
    let clock = Clock::virtual_clock();
    let options = ChainOptions {
        response_slack: Duration::from_millis(5),
        absent_after: 1,
        probe_every: 10,
        fast_sync_read: false,
    };
    let (mock, mut sources) = chain(&[1, 2, 3, 4], options, &clock);
    let speeds = [1.0; 4];
    run_tick(&mut sources, 0, &speeds);
    mock.set_silent(3, true);
    // Tick 1: the Sync Read times out on servo 3 only.
    let (_, ok) = run_tick(&mut sources, 1, &speeds);
    assert_eq!(ok, [true, true, false, true]);
    // Ticks 2..: servo 3 is out of the Sync Read; the others answer at once, two
    // instructions a tick, and servo 3 is tried alone at tick 11 (10 after it went silent).
    let before = mock.instructions();
    for k in 2..=10 {
        let (samples, ok) = run_tick(&mut sources, k, &speeds);
        assert_eq!(ok, [true, true, false, true], "tick {k}");
        assert!(value(&samples, 3, Quantity::Current).is_none());
    }
    assert_eq!(mock.instructions() - before, 2 * 9);
    let (_, ok) = run_tick(&mut sources, 11, &speeds);
    assert_eq!(ok, [true, true, false, true]);
    assert_eq!(sources[0].chain_stats().probes, 1);
    // It answers again: the next probe (tick 21) brings it back into the Sync Read.
    mock.set_silent(3, false);
    for k in 12..21 {
        assert!(!run_tick(&mut sources, k, &speeds).1[2], "tick {k}");
    }
    let (samples, ok) = run_tick(&mut sources, 21, &speeds);
    assert_eq!(ok, [true; 4]);
    assert!(value(&samples, 3, Quantity::Current).is_some());
    let before = mock.instructions();
    assert_eq!(run_tick(&mut sources, 22, &speeds).1, [true; 4]);
    assert_eq!(mock.instructions() - before, 2);
    // Its health counts the timeouts: tick 1's and the probe at tick 11's.
    let h = sources[2].health().unwrap();
    assert_eq!(h.timeouts, 2);
    // Its goal came with the others' Sync Writes all along.
    let goal = |id| mock.table(id, rig_drivers::dynamixel::control_table::GOAL_VELOCITY);
    assert_eq!(goal(3), goal(1));
    assert!(goal(3).is_some_and(|g| g > 0));
}

#[test]
fn fast_sync_read_falls_back_to_sync_read_when_a_servo_is_missing() {
    let clock = Clock::virtual_clock();
    let options = ChainOptions {
        fast_sync_read: true,
        absent_after: 1,
        ..ChainOptions::default()
    };
    let (mock, mut sources) = chain(&[1, 2, 3], options, &clock);
    let speeds = [1.0, 1.0, 1.0];
    let before = mock.instructions();
    assert_eq!(run_tick(&mut sources, 0, &speeds).1, [true; 3]);
    assert_eq!(mock.instructions() - before, 2);
    mock.set_silent(2, true);
    // The Fast Sync Read's packet comes short; the Sync Read in the same tick finds servo 2.
    assert_eq!(run_tick(&mut sources, 1, &speeds).1, [true, false, true]);
    assert_eq!(sources[0].chain_stats().fast_fallbacks, 1);
    // Then one Fast Sync Read of the two that answer, no fallback.
    let before = mock.instructions();
    assert_eq!(run_tick(&mut sources, 2, &speeds).1, [true, false, true]);
    assert_eq!(mock.instructions() - before, 2);
    assert_eq!(sources[0].chain_stats().fast_fallbacks, 1);
}

#[test]
fn stop_turns_each_servo_off() {
    let clock = Clock::virtual_clock();
    let (mock, mut sources) = chain(&[1, 2], answering(), &clock);
    run_tick(&mut sources, 0, &[2.0, 2.0]);
    for s in &mut sources {
        s.stop().unwrap();
    }
    // Torque Enable(64) and Goal Velocity(104) back at 0.
    for id in [1, 2] {
        let torque = mock.table(id, rig_drivers::dynamixel::control_table::TORQUE_ENABLE);
        let goal = mock.table(id, rig_drivers::dynamixel::control_table::GOAL_VELOCITY);
        assert_eq!((torque, goal), (Some(0), Some(0)));
    }
}

#[test]
fn one_missed_answer_does_not_take_a_servo_out_of_the_sync_read() {
    let clock = Clock::virtual_clock();
    let (mock, mut sources) = chain(&[1, 2], ChainOptions::default(), &clock);
    let speeds = [1.0, 1.0];
    run_tick(&mut sources, 0, &speeds);
    // Two reads in a row without servo 2 (the default leaves it in until the third).
    mock.set_silent(2, true);
    assert_eq!(run_tick(&mut sources, 1, &speeds).1, [true, false]);
    assert_eq!(run_tick(&mut sources, 2, &speeds).1, [true, false]);
    mock.set_silent(2, false);
    // Back at the next tick, no probe needed.
    assert_eq!(run_tick(&mut sources, 3, &speeds).1, [true, true]);
    assert_eq!(sources[0].chain_stats().probes, 0);
    // Three in a row: out, and only the probe brings it back.
    mock.set_silent(2, true);
    for k in 4..=6 {
        assert_eq!(
            run_tick(&mut sources, k, &speeds).1,
            [true, false],
            "tick {k}"
        );
    }
    mock.set_silent(2, false);
    assert_eq!(run_tick(&mut sources, 7, &speeds).1, [true, false]);
}

/// Start a mock chain of `ids` and open the chain source on it after `corrupt` damaged answers.
fn open_after_damaged_answers(
    ids: &[u8],
    corrupt: u32,
    clock: &Clock,
) -> (MockChain, Result<Sources, rig_daq::source::SourceError>) {
    let servos = ids.iter().map(|&id| ServoConfig::mx64(id)).collect();
    let (mock, host) = MockChain::start_with(servos, Pacing::Instant, clock.clone()).unwrap();
    mock.corrupt_answers(corrupt);
    let bus = Bus::new(host, clock.clone());
    let servos = chain_servos(ids);
    let opened = DynamixelSource::open_chain(bus, servos, clock.clone(), ChainOptions::default());
    (mock, opened)
}

#[test]
fn set_up_tries_a_step_again_after_a_damaged_answer() {
    let clock = Clock::virtual_clock();
    // Two damaged answers in a row: the first step (the ping of servo 1) succeeds at its third
    // attempt, and the chain runs.
    let (mock, opened) = open_after_damaged_answers(&[1, 2], 2, &clock);
    let mut sources = opened.expect("two damaged answers are retried");
    assert_eq!(run_tick(&mut sources, 0, &[1.0, 1.0]).1, [true, true]);
    assert_eq!(
        mock.table(2, rig_drivers::dynamixel::control_table::OPERATING_MODE),
        Some(1)
    );
}

#[test]
fn set_up_refuses_a_servo_whose_answers_stay_damaged() {
    let clock = Clock::virtual_clock();
    // As many damaged answers as attempts: the chain is refused, naming the servo and the CRC.
    let (_mock, opened) = open_after_damaged_answers(&[1, 2], 3, &clock);
    let e = opened
        .err()
        .expect("three damaged answers refuse the chain")
        .to_string();
    assert!(
        e.contains("wheel1") && e.contains("id 1") && e.contains("CRC"),
        "{e}"
    );
}

#[test]
fn a_servo_in_hardware_error_is_still_read_its_alerts_counted_and_its_torque_is_off() {
    let clock = Clock::virtual_clock();
    let (mock, mut sources) = chain(&[1, 2], answering(), &clock);
    let speeds = [2.0, 2.0];
    for k in 0..20 {
        assert_eq!(run_tick(&mut sources, k, &speeds).1, [true; 2]);
        clock.advance(PERIOD);
    }
    // Servo 2 overloads (Hardware Error Status 0x20): it shuts its torque off and every status
    // packet it sends carries the alert bit, as the real servo does.
    assert!(mock.set_hardware_error(2, 0x20));
    let mut speed_2 = Vec::new();
    let mut faults = Vec::new();
    for k in 20..60 {
        let (samples, ok) = run_tick(&mut sources, k, &speeds);
        // Its answers are good data: both servos read every tick.
        assert_eq!(ok, [true; 2], "tick {k}");
        for (i, s) in sources.iter_mut().enumerate() {
            if let Some(f) = s.take_fault() {
                faults.push((i, k, f));
            }
        }
        speed_2.push(value(&samples, 2, Quantity::Speed).unwrap());
        clock.advance(PERIOD);
    }
    assert_eq!(
        (sources[0].hardware_alerts(), sources[1].hardware_alerts()),
        (0, 40)
    );
    // The error's start is one fault for the tick loop (which stops a HIL run on it), not 40.
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!((faults[0].0, faults[0].1), (1, 20));
    assert!(
        faults[0].2.starts_with("id 2: hardware error at tick 20"),
        "{faults:?}"
    );
    // Torque off: its speed decays from 2 rad/s towards 0 while servo 1 keeps 2 rad/s.
    assert_eq!(
        mock.table(2, rig_drivers::dynamixel::control_table::TORQUE_ENABLE),
        Some(0)
    );
    assert!(speed_2[0] > 1.5, "{speed_2:?}");
    assert!(speed_2[39].abs() < 0.1, "{speed_2:?}");
    let (samples, _) = run_tick(&mut sources, 60, &speeds);
    assert!((value(&samples, 1, Quantity::Speed).unwrap() - 2.0).abs() < 0.03);
    let h = sources[1].health().unwrap();
    assert_eq!((h.frames, h.timeouts), (61, 0));
}
