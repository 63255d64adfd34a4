//! Each source against the real codecs and register-accurate mock chips: exact codes, amps,
//! calibration, sequence gaps and failed reads.

use std::time::Duration;

use rig_clock::Clock;
use rig_daq::calibration::Calibration;
use rig_daq::command::WheelCommand;
use rig_daq::sample::{Quantity, Sample, Topic, Unit};
use rig_daq::scheduler::Tick;
use rig_daq::source::{
    Ads1115Source, Ina219Source, ModuleChannel, ModuleSource, ScanWheel, Source, SourceError,
};
use rig_drivers::acs712::{Acs712, Variant};
use rig_drivers::ads1115::{Channel, DataRate, Pga};
use rig_drivers::ina219::Ina219;
use rig_drivers::link::{
    CanBus, CanLink, ChannelInfo, Command, Identity, Link, Message, Mode, SensorKind, MAX_CHANNELS,
};
use rig_drivers::mock::ads1115::MockAds1115;
use rig_drivers::mock::bus::MockBus;
use rig_drivers::mock::ina219::MockIna219;
use rig_drivers::mock::signal::{Acs712Model, Signal};
use rig_drivers::scan::{Ads1115Scan, ScanMode, ScanPlan};

fn tick(index: u64) -> Tick {
    Tick {
        index,
        deadline: Duration::from_millis(5 * (index + 1)),
        lateness: Duration::ZERO,
        missed_before: 0,
    }
}

const CAL: Calibration = Calibration::linear(2.0, 0.1);

fn identity() -> Identity {
    let mut channel = [ChannelInfo::default(); MAX_CHANNELS];
    // ACS712 on AIN0 against GND (MUX 100), ±4.096 V (PGA 001).
    channel[0] = ChannelInfo {
        sensor: SensorKind::Acs712SingleEnded,
        mux: 4,
        pga: 1,
    };
    Identity {
        firmware_major: 1,
        firmware_minor: 0,
        capabilities: Identity::CAP_DUTY | Identity::CAP_AMPS,
        sample_period_us: 5000,
        channels: 1,
        channel,
    }
}

fn sample(seq: u16, code: i16, flags: u8, amps_ma: i16) -> Message {
    let mut codes = [0i16; MAX_CHANNELS];
    codes[0] = code;
    let mut amps = [0i16; MAX_CHANNELS];
    amps[0] = amps_ma;
    Message::Sample(rig_drivers::link::Sample {
        seq,
        module_time_us: u32::from(seq) * 5000,
        command_tick: 0,
        flags,
        channels: 1,
        codes,
        amps_ma: amps,
    })
}

#[test]
fn a_module_stream_becomes_calibrated_samples_with_gaps_counted() {
    let clock = Clock::virtual_clock();
    let bus = CanBus::new();
    let mut module = CanLink::new(bus.endpoint(), clock.clone());
    let host = CanLink::new(bus.endpoint(), clock.clone());
    // The module's IDENTITY waits on the bus when the host asks.
    module.send(7, &Message::Identity(identity())).unwrap();
    let channels = vec![ModuleChannel {
        wheel: 3,
        channel: 0,
        calibration: CAL,
        acs712: Acs712::new(Variant::A05B, 5.0),
    }];
    let mut source = ModuleSource::open("m7", 7, host, clock.clone(), channels).unwrap();
    assert_eq!(source.identity().channels, 1);

    // 1 A through an ACS712-05B at 5 V is 2.685 V: code 21480 at ±4.096 V.
    module.send(7, &sample(10, 21_480, 0, 0)).unwrap();
    module.send(7, &sample(11, 20_000, 0, 0)).unwrap();
    // 12 and 13 are lost.
    module.send(7, &sample(14, 21_480, 0, 0)).unwrap();
    // A failed sensor read, then a sample with the module's own amps.
    let read_failed = rig_drivers::link::Sample::FLAG_READ_FAILED;
    module.send(7, &sample(15, 0, read_failed, 0)).unwrap();
    let with_amps = rig_drivers::link::Sample::FLAG_AMPS;
    module
        .send(7, &sample(16, 19_000, with_amps, -1_250))
        .unwrap();
    // Someone else's sample is not ours.
    module.send(8, &sample(99, 1, 0, 0)).unwrap();

    let mut all: Vec<Sample> = Vec::new();
    source.poll(&tick(42), &mut all).unwrap();
    // Each current comes with the tick of the command the module had applied (0 here), with
    // the same tick and sequence number.
    let (out, applied): (Vec<Sample>, Vec<Sample>) = all
        .iter()
        .partition(|s| s.topic.quantity == Quantity::Current);
    assert_eq!(applied.len(), out.len());
    for (a, c) in applied.iter().zip(&out) {
        assert_eq!(a.topic, Topic::new(3, Quantity::Applied));
        assert_eq!(
            (a.tick, a.sequence, a.value, a.raw),
            (c.tick, c.sequence, 0.0, 0)
        );
    }
    let got: Vec<(Option<u64>, i32, f64)> =
        out.iter().map(|s| (s.sequence, s.raw, s.value)).collect();
    // 20000 is 2.5 V: the ACS712's zero, 0 A.
    let expect = [
        (Some(10), 21_480, 2.0 * 1.0 + 0.1),
        (Some(11), 20_000, 0.1),
        (Some(14), 21_480, 2.1),
        (Some(16), 19_000, 2.0 * -1.25 + 0.1),
    ];
    assert_eq!(got.len(), expect.len(), "{got:?}");
    for (g, e) in got.iter().zip(expect) {
        assert_eq!((g.0, g.1), (e.0, e.1));
        assert!((g.2 - e.2).abs() < 1e-9, "{g:?} vs {e:?}");
    }
    assert!(out
        .iter()
        .all(|s| s.topic == Topic::new(3, Quantity::Current)
            && s.tick == 42
            && s.unit == Unit::Ampere));
    assert_eq!(out[2].device_time_us, Some(14 * 5000));
    let health = source.health().unwrap();
    assert_eq!(health.dropped, 2);
    assert_eq!(source.failed_reads(), 1);
    assert_eq!(source.samples_per_tick(), 0);

    // The tick's command reaches the module with the tick and the duty in 1/10000.
    source.command(&tick(42), WheelCommand::Duty(0.5)).unwrap();
    source.command(&tick(43), WheelCommand::Duty(-2.0)).unwrap();
    source.stop().unwrap();
    let mut got = Vec::new();
    while let Some(f) = module.recv(Duration::ZERO).unwrap() {
        got.push(f.message);
    }
    assert_eq!(
        got,
        vec![
            Message::Identify,
            Message::Command(Command {
                tick: 42,
                mode: Mode::Duty,
                value: 5000
            }),
            // Clamped to full scale.
            Message::Command(Command {
                tick: 43,
                mode: Mode::Duty,
                value: -10_000
            }),
            Message::StopAll,
        ]
    );
}

#[test]
fn module_codes_go_through_the_wheels_own_acs712_part_and_supply() {
    let clock = Clock::virtual_clock();
    let bus = CanBus::new();
    let mut module = CanLink::new(bus.endpoint(), clock.clone());
    let host = CanLink::new(bus.endpoint(), clock.clone());
    module.send(7, &Message::Identity(identity())).unwrap();
    // An ACS712-20A (100 mV/A) on a measured 4.9 V supply: zero at 2.45 V, 98 mV/A.
    let channels = vec![ModuleChannel {
        wheel: 1,
        channel: 0,
        calibration: Calibration::IDENTITY,
        acs712: Acs712::new(Variant::A20A, 4.9),
    }];
    let mut source = ModuleSource::open("m7", 7, host, clock.clone(), channels).unwrap();
    // 2.45 V + 1.5 A · 98 mV/A = 2.597 V = code 20776 at 125 µV per code.
    module.send(7, &sample(1, 20_776, 0, 0)).unwrap();
    // The zero: 2.45 V = code 19600.
    module.send(7, &sample(2, 19_600, 0, 0)).unwrap();
    let mut out: Vec<Sample> = Vec::new();
    source.poll(&tick(1), &mut out).unwrap();
    out.retain(|s| s.topic.quantity == Quantity::Current);
    assert_eq!(out.len(), 2);
    assert!((out[0].value - 1.5).abs() < 1e-9, "{}", out[0].value);
    assert!(out[1].value.abs() < 1e-9, "{}", out[1].value);
}

#[test]
fn a_silent_module_fails_to_open_after_its_tries() {
    let clock = Clock::virtual_clock();
    let bus = CanBus::new();
    let _nobody = bus.endpoint();
    let host = CanLink::new(bus.endpoint(), clock.clone());
    let err = ModuleSource::open("m1", 1, host, clock.clone(), Vec::new())
        .err()
        .unwrap();
    assert!(matches!(err, SourceError::Link { .. }), "{err}");
    assert!(
        err.to_string().contains("no IDENTITY after 3 tries"),
        "{err}"
    );
    // Three timeouts of 250 ms on the virtual clock.
    assert_eq!(clock.now(), Duration::from_millis(750));
}

#[test]
fn an_ads1115_scan_reads_each_wheels_acs712() {
    let clock = Clock::virtual_clock();
    let bus = MockBus::new();
    let model = Acs712Model::new(Variant::A05B, 5.0);
    // 1 A on AIN0, 0.5 A on AIN1.
    let chip = MockAds1115::new(clock.clone())
        .with_input(0, model.output(Signal::constant(1.0)))
        .with_input(1, model.output(Signal::constant(0.5)));
    bus.attach(0x48, chip).unwrap();
    let plan = ScanPlan::new(
        0x48,
        &[Channel::SingleA0, Channel::SingleA1],
        DataRate::Sps860,
        ScanMode::SingleShot,
    )
    .with_pga(Pga::Within4_096V)
    .with_sensor(model.sensor);
    let checked = plan.check(Duration::from_millis(5)).unwrap();
    let scan = Ads1115Scan::new(bus, checked).unwrap();
    let wheels = vec![
        ScanWheel {
            wheel: 1,
            calibration: Calibration::IDENTITY,
        },
        ScanWheel {
            wheel: 2,
            calibration: CAL,
        },
    ];
    let mut source = Ads1115Source::new("adc0", scan, wheels, clock.clone());
    let mut out = Vec::new();
    source.poll(&tick(0), &mut out).unwrap();
    source.poll(&tick(1), &mut out).unwrap();
    assert_eq!(out.len(), 4);
    // 2.685 V → 21480; 2.5925 V → 20740 (125 µV per code).
    assert_eq!((out[0].topic.wheel, out[0].raw), (1, 21_480));
    assert_eq!((out[1].topic.wheel, out[1].raw), (2, 20_740));
    assert!((out[0].value - 1.0).abs() < 1e-9, "{}", out[0].value);
    assert!(
        (out[1].value - (2.0 * 0.5 + 0.1)).abs() < 1e-9,
        "{}",
        out[1].value
    );
    assert_eq!((out[2].tick, out[3].raw), (1, 20_740));
    assert_eq!(source.samples_per_tick(), 2);
    // Each conversion is stamped inside the tick, after the previous one.
    assert!(out[1].host_time > out[0].host_time);
}

#[test]
fn a_missing_adc_is_a_bus_error_not_a_panic() {
    let clock = Clock::virtual_clock();
    let bus = MockBus::new();
    let plan = ScanPlan::new(
        0x49,
        &[Channel::SingleA0],
        DataRate::Sps860,
        ScanMode::SingleShot,
    );
    let scan = Ads1115Scan::new(bus, plan.check(Duration::from_millis(5)).unwrap()).unwrap();
    let wheels = vec![ScanWheel {
        wheel: 1,
        calibration: Calibration::IDENTITY,
    }];
    let mut source = Ads1115Source::new("adc1", scan, wheels, clock);
    let mut out = Vec::new();
    let err = source.poll(&tick(0), &mut out).unwrap_err();
    assert!(matches!(err, SourceError::Bus { .. }), "{err}");
    assert!(err.to_string().contains("0x49"), "{err}");
    assert!(out.is_empty());
}

#[test]
fn an_ina219_yields_calibrated_current_and_bus_voltage() {
    let clock = Clock::virtual_clock();
    let bus = MockBus::new();
    let chip = MockIna219::new(clock.clone())
        .with_current(Signal::constant(1.5), 0.1)
        .with_bus_voltage(Signal::constant(12.0));
    bus.attach(0x40, chip).unwrap();
    let ina = Ina219::new(bus, 0x40, 0.1, 3.2).unwrap();
    let mut source = Ina219Source::new("ina219-1", ina, 1, CAL, clock.clone());
    // The first conversion cycle (12-bit shunt + bus, about 1.1 ms) must finish first.
    clock.advance(Duration::from_millis(5));
    let mut out = Vec::new();
    source.poll(&tick(0), &mut out).unwrap();
    assert_eq!(out.len(), 2);
    // 1.5 A through 0.1 Ω: 150 mV = 15000 shunt counts; Current LSB 100 µA: 15000 counts.
    assert_eq!(out[0].topic, Topic::new(1, Quantity::Current));
    assert_eq!(out[0].raw, 15_000);
    assert!(
        (out[0].value - (2.0 * 1.5 + 0.1)).abs() < 1e-9,
        "{}",
        out[0].value
    );
    // 12 V in 4 mV counts.
    assert_eq!(out[1].topic, Topic::new(1, Quantity::BusVoltage));
    assert_eq!((out[1].raw, out[1].unit), (3000, Unit::Volt));
    assert!((out[1].value - 12.0).abs() < 1e-9);
}

#[test]
fn a_dynamixel_gets_velocity_from_duty_and_reports_present_current() {
    use rig_daq::source::{DynamixelSource, FULL_DUTY_RAD_S};
    use rig_drivers::dynamixel::control_table as ct;
    use rig_drivers::dynamixel::{Bus, Model};
    use rig_drivers::mock::dynamixel::{MockChain, ServoConfig};

    let clock = Clock::virtual_clock();
    let (chain, host) = MockChain::start(vec![ServoConfig::mx64(4)], clock.clone()).unwrap();
    let bus = Bus::new(host, clock.clone()).with_timeout(Duration::from_secs(2));
    // The mock chain answers from its own thread on the machine's time: 500 ms of slack, not
    // the 5 ms a run gets, so a loaded machine cannot fail the test.
    let servo = rig_daq::source::ChainServo {
        name: "rear_right".into(),
        id: 4,
        wheel: 4,
        calibration: CAL,
    };
    let options = rig_daq::source::ChainOptions {
        response_slack: Duration::from_millis(500),
        ..rig_daq::source::ChainOptions::default()
    };
    let mut source = DynamixelSource::open_chain(bus, vec![servo], clock.clone(), options)
        .unwrap()
        .pop()
        .unwrap();
    // Velocity mode, torque on.
    assert_eq!(chain.table(4, ct::OPERATING_MODE), Some(1));
    assert_eq!(chain.table(4, ct::TORQUE_ENABLE), Some(1));

    source.command(&tick(0), WheelCommand::Duty(0.5)).unwrap();
    // The goals of a chain go out together, in one Sync Write, by the tick's first poll.
    source.poll(&tick(0), &mut Vec::new()).unwrap();
    let goal = Model::Mx64.velocity_raw(0.5 * FULL_DUTY_RAD_S).unwrap();
    assert_eq!(chain.table(4, ct::GOAL_VELOCITY), Some(goal as u32));
    // Long after the 50 ms lag the shaft turns at the goal: the mock draws 0.1 A + 0.05 A/(rad/s).
    clock.advance(Duration::from_secs(2));
    let mut out = Vec::new();
    source.poll(&tick(400), &mut out).unwrap();
    // Present current and present velocity, both from one Sync Read.
    assert_eq!(out.len(), 2);
    let v_rad_s = Model::Mx64.velocity_rad_s(goal);
    let raw = ((0.1 + 0.05 * v_rad_s) / 3.36e-3).round() as i32;
    assert_eq!(out[0].topic, Topic::new(4, Quantity::Current));
    assert_eq!(out[0].raw, raw);
    assert!((out[0].value - CAL.apply(f64::from(raw) * 3.36e-3)).abs() < 1e-12);
    assert_eq!(out[1].topic, Topic::new(4, Quantity::Speed));
    assert!((out[1].value - v_rad_s).abs() < 1e-9, "{}", out[1].value);
    assert_eq!(source.samples_per_tick(), 2);

    source.stop().unwrap();
    assert_eq!(chain.table(4, ct::TORQUE_ENABLE), Some(0));
    assert_eq!(chain.table(4, ct::GOAL_VELOCITY), Some(0));

    // A servo that stops answering is an error for that tick, never a hang.
    chain.set_silent(4, true);
    let err = source.poll(&tick(401), &mut out).unwrap_err();
    assert!(matches!(err, SourceError::Link { .. }), "{err}");
    assert!(source.health().unwrap().timeouts >= 1);
}

/// A link whose frames arrive at given host times, as a serial port's reader thread stamps them.
struct Stamped {
    frames: std::collections::VecDeque<(Duration, rig_drivers::link::Frame)>,
    last: Option<Duration>,
}

impl Link for Stamped {
    fn send(&mut self, module: u8, message: &Message) -> rig_drivers::link::Result<()> {
        // The IDENTIFY of `open` is answered at once.
        if *message == Message::Identify {
            self.frames.push_front((
                Duration::ZERO,
                rig_drivers::link::Frame {
                    module,
                    message: Message::Identity(identity()),
                },
            ));
        }
        Ok(())
    }

    fn recv(
        &mut self,
        _timeout: Duration,
    ) -> rig_drivers::link::Result<Option<rig_drivers::link::Frame>> {
        Ok(self.frames.pop_front().map(|(at, f)| {
            self.last = Some(at);
            f
        }))
    }

    fn counters(&self) -> rig_drivers::link::Counters {
        rig_drivers::link::Counters::default()
    }

    fn arrived_at(&self) -> Option<Duration> {
        self.last
    }
}

#[test]
fn a_late_tick_gives_each_module_sample_the_tick_due_at_or_after_its_arrival() {
    // Samples arrive 2.7 ms into every 5 ms tick. Tick k is due at 5 (k + 1) ms (`tick`).
    let clock = Clock::virtual_clock();
    let link = Stamped {
        frames: Default::default(),
        last: None,
    };
    let channels = vec![ModuleChannel {
        wheel: 1,
        channel: 0,
        calibration: Calibration::IDENTITY,
        acs712: Acs712::new(Variant::A05B, 5.0),
    }];
    let mut source = ModuleSource::open("m7", 7, link, clock, channels)
        .unwrap()
        .with_period(Duration::from_millis(5));
    let arrive = |seq: u16| Duration::from_micros(5000 * (u64::from(seq) + 1) + 2700);
    let mut out = Vec::new();
    // Tick 763 polls on time (sample 762, which arrived during tick 762); tick 764 wakes 3 ms
    // late and finds samples 763 and 764, the latter arrived after tick 764 was due; tick 765
    // finds nothing new. Each sample still gets the tick after the one it arrived in.
    for (poll, seqs) in [(763u64, vec![762u16]), (764, vec![763, 764]), (765, vec![])] {
        for &seq in &seqs {
            let mut s = match sample(seq, 20_000, 0, 0) {
                Message::Sample(s) => s,
                _ => unreachable!(),
            };
            s.command_tick = u32::from(seq);
            source.link_mut().frames.push_back((
                arrive(seq),
                rig_drivers::link::Frame {
                    module: 7,
                    message: Message::Sample(s),
                },
            ));
        }
        source.poll(&tick(poll), &mut out).unwrap();
    }
    let currents: Vec<(u64, Option<u64>)> = out
        .iter()
        .filter(|s| s.topic.quantity == Quantity::Current)
        .map(|s| (s.tick, s.sequence))
        .collect();
    // Once tick 764 had samples 763 and 764 and tick 765 none.
    assert_eq!(
        currents,
        vec![(763, Some(762)), (764, Some(763)), (765, Some(764))]
    );
    // The applied command ticks ride along: the command of the tick before each sample's.
    let applied: Vec<(u64, f64)> = out
        .iter()
        .filter(|s| s.topic.quantity == Quantity::Applied)
        .map(|s| (s.tick, s.value))
        .collect();
    assert_eq!(applied, vec![(763, 762.0), (764, 763.0), (765, 764.0)]);
}

#[test]
fn a_module_fault_that_stops_its_wheel_is_handed_to_the_tick_loop_once() {
    let clock = Clock::virtual_clock();
    let bus = CanBus::new();
    let mut module = CanLink::new(bus.endpoint(), clock.clone());
    let host = CanLink::new(bus.endpoint(), clock.clone());
    module.send(7, &Message::Identity(identity())).unwrap();
    let mut source = ModuleSource::open("m7", 7, host, clock.clone(), Vec::new()).unwrap();
    let fault = |code, detail| Message::Fault { code, detail };
    use rig_drivers::link::FaultCode;
    // A dropped host frame (repaired by the next COMMAND) and a reserved code are counted, not
    // handed on; an over-current and the watchdog are.
    module.send(7, &fault(FaultCode::BadFrame, 1)).unwrap();
    module.send(7, &fault(FaultCode::Overcurrent, 3)).unwrap();
    module.send(7, &fault(FaultCode::Reserved(9), 0)).unwrap();
    module.send(7, &fault(FaultCode::Watchdog, 104)).unwrap();
    // Another module's fault is not this one's.
    module.send(8, &fault(FaultCode::Motor, 2)).unwrap();
    assert_eq!(source.take_fault(), None, "nothing before a poll reads it");
    source.poll(&tick(1), &mut Vec::new()).unwrap();
    assert_eq!(source.faults(), 4);
    assert_eq!(
        source.take_fault().as_deref(),
        Some("FAULT OVERCURRENT (detail 3)")
    );
    assert_eq!(
        source.take_fault().as_deref(),
        Some("FAULT WATCHDOG: no COMMAND for 104 ms, the module stopped its motor")
    );
    assert_eq!(source.take_fault(), None);
}
