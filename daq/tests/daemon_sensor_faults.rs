//! Host-side sensors that misbehave under `rig record`'s tick loop, on the virtual clock with
//! register-accurate mock chips: an ADS1115 that NACKs a burst of transactions and an INA219
//! whose current register overflows (the OVF bit of its bus voltage register). Each missing
//! reading is counted, none is recorded as a current, and the sensor is read again as soon as
//! it answers.

use std::path::Path;
use std::time::Duration;

use rig_clock::Clock;
use rig_daq::calibration::Calibration;
use rig_daq::config::RigConfig;
use rig_daq::daemon::{self, RecordOptions, RecordSummary};
use rig_daq::reader::{self, End, Recording};
use rig_daq::sample::{Quantity, Sample, Topic};
use rig_daq::source::{Ads1115Source, Ina219Source, ScanWheel};
use rig_drivers::acs712::Variant;
use rig_drivers::ina219::Ina219;
use rig_drivers::mock::ads1115::MockAds1115;
use rig_drivers::mock::bus::MockBus;
use rig_drivers::mock::ina219::MockIna219;
use rig_drivers::mock::signal::{Acs712Model, Signal};
use rig_drivers::scan::Ads1115Scan;

/// configs/mock-sensors.toml: two mock modules, wheel 1's current from an ACS712 on an ADS1115,
/// wheel 2's from an INA219, both on the mock bus.
const CONFIG: &str = r#"[rig]
period_ms = 5
supply_v = 12.0
[command]
profile = "constant"
duty = 0.3
[[module]]
name = "m1"
kind = "mock"
id = 1
[[module]]
name = "m2"
kind = "mock"
id = 2
[[ads1115]]
name = "adc0"
bus = "mock"
address = 0x48
data_rate_sps = 860
full_scale_v = 4.096
mode = "single_shot"
[[wheel]]
n = 1
module = "m1"
current = { source = "acs712", adc = "adc0", input = "A0", variant = "05B", vcc_v = 5.0 }
[[wheel]]
n = 2
module = "m2"
current = { source = "ina219", bus = "mock", address = 0x40, shunt_ohm = 0.1, max_current_a = 3.2 }
"#;

const S: Duration = Duration::from_secs(1);

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

/// The config's rig, its ADS1115 and INA219 replaced by the same chips with fault knobs: the
/// ADS1115 carries 0.8 A and NACKs `nacks` transactions from 1 s; the INA219 carries 0.5 A.
fn record(nacks: u32) -> (RecordSummary, Recording) {
    let config = RigConfig::parse(CONFIG, Path::new("sensor_faults.toml")).unwrap();
    let clock = Clock::virtual_clock();
    let mut rig = daemon::open_rig(&config, clock.clone()).unwrap();
    // Modules first, then the ADS1115s, then the INA219s.
    assert_eq!(rig.sources.len(), 4);
    assert_eq!(
        (rig.sources[2].source.name(), rig.sources[3].source.name()),
        ("adc0", "ina219-2")
    );
    let bus = MockBus::new();
    let model = Acs712Model::new(Variant::A05B, 5.0);
    let adc = MockAds1115::new(clock.clone())
        .with_input(0, model.output(Signal::constant(0.8)))
        .with_nack_burst(S, nacks);
    let adc = bus.attach(0x48, adc).unwrap();
    let plan = config.scan_plan(0).unwrap().check(config.period).unwrap();
    let scan = Ads1115Scan::new(bus.clone(), plan).unwrap();
    let wheels = vec![ScanWheel {
        wheel: 1,
        calibration: Calibration::IDENTITY,
    }];
    rig.sources[2].source = Box::new(Ads1115Source::new("adc0", scan, wheels, clock.clone()));
    let ina = MockIna219::new(clock.clone())
        .with_current(Signal::constant(0.5), 0.1)
        .with_bus_voltage(Signal::constant(12.0));
    bus.attach(0x40, ina).unwrap();
    let ina = Ina219::new(bus.clone(), 0x40, 0.1, 3.2).unwrap();
    rig.sources[3].source = Box::new(Ina219Source::new(
        "ina219-2",
        ina,
        2,
        Calibration::IDENTITY,
        clock.clone(),
    ));
    let dir = tempfile::tempdir().unwrap();
    let summary = daemon::record(
        &config,
        rig,
        RecordOptions {
            duration: Some(2 * S),
            out_dir: Some(dir.path().to_path_buf()),
            ..RecordOptions::default()
        },
    )
    .unwrap();
    assert_eq!(adc.lock().nacked(), u64::from(nacks));
    let rec = reader::read(&summary.files[0]).unwrap();
    assert_eq!(rec.end, End::Finished);
    (summary, rec)
}

fn currents(rec: &Recording, wheel: u8) -> Vec<&Sample> {
    rec.samples_of(Topic::new(wheel, Quantity::Current))
        .collect()
}

/// The ticks in `0..ticks` with no sample in `samples`.
fn missing_ticks(samples: &[&Sample], ticks: u64) -> Vec<u64> {
    let have: std::collections::BTreeSet<u64> = samples.iter().map(|s| s.tick).collect();
    (0..ticks).filter(|t| !have.contains(t)).collect()
}

#[test]
fn an_ads1115_nacking_a_burst_of_transactions_loses_those_ticks_counted_and_recovers() {
    let (summary, rec) = record(30);
    assert_eq!(summary.ticks, 400, "{summary}");
    let adc = currents(&rec, 1);
    let missing = missing_ticks(&adc, 400);
    // Each NACK fails the tick's scan at its first transaction: 30 ticks from the one at 1 s,
    // in a row, then every tick has its reading again.
    assert_eq!(missing, (198..228).collect::<Vec<u64>>(), "{summary}");
    assert_eq!(adc.len(), 370);
    // Counted: one missing sample per failed scan, and nothing else lost.
    assert_eq!(summary.drops.bus_errors, 30, "{summary}");
    // The readings before and after are the chip's: 0.8 A through the ACS712-05B (185 mV/A)
    // at ±4.096 V is 2.648 V, code 21184; the driver's amps back within a code.
    for s in &adc {
        assert_eq!(s.raw, 21_184, "{s:?}");
        assert!((s.value - 0.8).abs() < 0.001, "{s:?}");
    }
    // The gap is in the file, with its length.
    let events: Vec<(&str, &str)> = rec
        .events
        .iter()
        .map(|e| (e.kind.as_str(), e.text.as_str()))
        .collect();
    assert_eq!(
        events[..2],
        [
            ("readings_lost", "sensor adc0: no readings from tick 198"),
            (
                "readings_back",
                "sensor adc0: no readings from tick 198 for 30 ticks (0.150 s)"
            )
        ],
        "{events:?}"
    );
    // The INA219 beside it on the same bus never noticed.
    assert_eq!(missing_ticks(&currents(&rec, 2), 400), Vec::<u64>::new());
}

/// An INA219 at 0x40 on a mock bus, a 0.1 Ω shunt carrying `current_a` at 12 V, read as wheel 2
/// through rig's driver calibrated for 3.2 A: the clock, the bus, the source and the calibration
/// register the driver wrote.
fn ina219_on_mock_bus(current_a: Signal) -> (Clock, MockBus, Ina219Source<MockBus>, u16) {
    let clock = Clock::virtual_clock();
    let bus = MockBus::new();
    let chip = MockIna219::new(clock.clone())
        .with_current(current_a, 0.1)
        .with_bus_voltage(Signal::constant(12.0));
    bus.attach(0x40, chip).unwrap();
    let ina = Ina219::new(bus.clone(), 0x40, 0.1, 3.2).unwrap();
    let written = ina.calibration_bits();
    let source = Ina219Source::new("ina219-2", ina, 2, Calibration::IDENTITY, clock.clone());
    (clock, bus, source, written)
}

/// Tick `index` of a punctual 5 ms loop.
fn tick(index: u64) -> rig_daq::scheduler::Tick {
    rig_daq::scheduler::Tick {
        index,
        deadline: ms(5 * (index + 1)),
        lateness: Duration::ZERO,
        missed_before: 0,
    }
}

/// An INA219 whose current register overflows sets OVF (bit 0 of its bus voltage register).
/// rig's calibration makes that unreachable from the current alone (the current LSB is rounded
/// up, so the shunt ADC saturates first: 0.1 Ω at 3.2 A gives a 100 µA LSB, full scale 32 000
/// counts); a calibration register that differs from the one the driver wrote (a 40 µA LSB
/// here, which holds only 1.31 A) reaches it. Such a reading is refused, not a current.
#[test]
fn an_ina219_overflow_is_refused_not_recorded_as_a_current() {
    use embedded_hal::i2c::I2c;
    use rig_daq::source::{Source, SourceError};

    let (clock, bus, mut source, written) = ina219_on_mock_bus(Signal::constant(1.5));
    let mut out = Vec::new();
    clock.advance(ms(5));
    source.poll(&tick(0), &mut out).unwrap();
    // 1.5 A in 100 µA counts.
    assert_eq!((out[0].raw, out[0].value), (15_000, 1.5));
    // Calibration 0x2800: a 40 µA LSB; 1.5 A is 37 500 counts, beyond the register.
    let mut b = bus.clone();
    b.write(0x40, &[0x05, 0x28, 0x00]).unwrap();
    clock.advance(ms(5));
    out.clear();
    let err = source.poll(&tick(1), &mut out).unwrap_err();
    assert!(matches!(err, SourceError::Refused { .. }), "{err}");
    assert!(err.to_string().contains("overflow"), "{err}");
    assert!(out.is_empty(), "{out:?}");
    // The driver's own calibration back: readings again.
    let [hi, lo] = written.to_be_bytes();
    b.write(0x40, &[0x05, hi, lo]).unwrap();
    clock.advance(ms(5));
    source.poll(&tick(2), &mut out).unwrap();
    assert_eq!(out[0].raw, 15_000);
}

/// A current beyond the shunt's range saturates the INA219's shunt ADC (0.1 Ω: ±320 mV is
/// 3.2 A); the chip's current register then holds a valid-looking 3.2 A. rig refuses it as
/// saturated, and reads again once the current is back in range.
#[test]
fn a_saturated_ina219_shunt_is_refused_not_recorded_as_its_full_scale() {
    use rig_daq::source::{Source, SourceError};

    // 3.0 A for 10 ms, then 4.5 A (beyond the range) for 10 ms, then 3.0 A again.
    let current = Signal::steps(3.0, vec![(ms(10), 4.5), (ms(20), 3.0)]);
    let (clock, _bus, mut source, _) = ina219_on_mock_bus(current);
    let mut got = Vec::new();
    for k in 0..6 {
        clock.advance(ms(5));
        let mut out = Vec::new();
        match source.poll(&tick(k), &mut out) {
            Ok(()) => got.push(format!("{:.3}", out[0].value)),
            Err(e) => {
                assert!(matches!(e, SourceError::Refused { .. }), "{e}");
                assert!(out.is_empty(), "{out:?}");
                got.push(e.to_string());
            }
        }
    }
    // The conversions read at 20 and 25 ms are of 4.5 A: saturated.
    let saturated = "ina219 ina219-2: reading refused: INA219 at 0x40: shunt voltage saturated \
                     at 320000 µV, the edge of its ±320 mV range (the current is 3.200 A or more)";
    assert_eq!(
        got,
        ["3.000", "3.000", saturated, saturated, "3.000", "3.000"],
        "{got:#?}"
    );
}

/// A chip that loses its calibration register (a brown-out resets it to 0) reads 0 A whatever
/// flows. rig notices the 0 against the shunt voltage, writes the calibration again and refuses
/// that one reading; the next conversion is right.
#[test]
fn an_ina219_that_lost_its_calibration_is_recalibrated_and_the_zero_refused() {
    use embedded_hal::i2c::I2c;
    use rig_daq::source::Source;

    let (clock, bus, mut source, _) = ina219_on_mock_bus(Signal::constant(1.25));
    let mut poll = |k: u64| {
        clock.advance(ms(5));
        let mut out = Vec::new();
        source
            .poll(&tick(k), &mut out)
            // Within the 12-bit ADC's 8-count steps at ±320 mV: 1.2496 A for 1.25 A.
            .map(|()| (out[0].value * 1e3).round() / 1e3)
            .map_err(|e| e.to_string())
    };
    assert_eq!(poll(0), Ok(1.25));
    let mut b = bus.clone();
    b.write(0x40, &[0x05, 0x00, 0x00]).unwrap();
    let err = poll(1).unwrap_err();
    assert!(err.contains("lost its calibration"), "{err}");
    assert!(err.contains("about 1.250 A"), "{err}");
    // Written again by the driver: the next conversion reads 1.25 A.
    assert_eq!(poll(2), Ok(1.25));
    assert_eq!(poll(3), Ok(1.25));
}
