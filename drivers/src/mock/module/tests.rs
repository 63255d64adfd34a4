use super::serve::ModuleLink;
use super::*;
use crate::link::{identify, Link};

fn cmd(tick: u32, mode: Mode, value: i16) -> Message {
    Message::Command(Command { tick, mode, value })
}

#[test]
fn module_clock_has_offset_and_drift() {
    let c = ModuleConfig {
        drift_ppm: 100.0,
        clock_offset_us: 5_000,
        ..ModuleConfig::default()
    };
    // After 10 s of host time, a 100 ppm fast clock is 1 ms ahead.
    assert_eq!(
        c.module_time_us(Duration::from_secs(10)),
        5_000 + 10_001_000
    );
    let t = c.host_time_of(5_000 + 10_001_000);
    assert_eq!(c.module_time_us(t), 5_000 + 10_001_000);
    assert!(c.module_time_us(t - Duration::from_micros(1)) < 5_000 + 10_001_000);
}

#[test]
fn in_process_module_streams_samples_on_its_own_clock() {
    let clock = Clock::virtual_clock();
    let config = ModuleConfig {
        drift_ppm: 200.0,
        noise_v_rms: 0.0,
        ..ModuleConfig::default()
    };
    let module = MockModule::new(config.clone(), clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    let id = identify(&mut link, &clock, 1, Duration::from_millis(50)).unwrap();
    assert_eq!(id.sample_period_us, 5000);
    assert_eq!(id.channel[0].mux, 4); // AIN0 single-ended
    assert_eq!(id.channel[0].pga, 1); // ±4.096 V
    link.send(1, &cmd(0, Mode::Duty, 0)).unwrap();
    let mut samples = Vec::new();
    while samples.len() < 50 {
        match link.recv(Duration::from_millis(20)).unwrap() {
            Some(Frame {
                message: Message::Sample(s),
                ..
            }) => samples.push(s),
            Some(_) => {}
            None => panic!("no sample within 20 ms"),
        }
        if samples.len() % 10 == 0 {
            let tick = samples.len() as u32;
            link.send(1, &cmd(tick, Mode::Duty, 0)).unwrap(); // feed the watchdog
        }
    }
    // Consecutive samples are exactly one period apart on the module clock.
    for w in samples.windows(2) {
        assert_eq!(w[1].seq, w[0].seq.wrapping_add(1));
        assert_eq!(w[1].module_time_us.wrapping_sub(w[0].module_time_us), 5000);
    }
    // At zero current the ACS712 sits at VCC/2 = 2.5 V: code 2.5 / 125 µV = 20000.
    assert_eq!(samples[10].codes[0], 20000);
    assert_eq!(link.counters().samples_lost, 0);
}

#[test]
fn duty_step_shows_up_in_the_codes_after_the_lag() {
    let clock = Clock::virtual_clock();
    let config = ModuleConfig {
        noise_v_rms: 0.0,
        lag_ms: 20.0,
        ..ModuleConfig::default()
    };
    let module = MockModule::new(config, clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    link.send(1, &cmd(1, Mode::Duty, 10000)).unwrap();
    let mut codes = Vec::new();
    while codes.len() < 12 {
        if let Some(Frame {
            message: Message::Sample(s),
            ..
        }) = link.recv(Duration::from_millis(20)).unwrap()
        {
            codes.push(s.codes[0]);
            assert_eq!(s.command_tick, 1);
        }
    }
    // Nothing for the first 20 ms (3 samples at 5, 10, 15 ms), then a stall-like inrush:
    // 185 mV/A × a few amps is thousands of codes.
    assert!(codes[..3].iter().all(|&c| c == 20000), "{codes:?}");
    assert!(codes[5] > 20000 + 2000, "{codes:?}");
}

#[test]
fn watchdog_stops_the_motor_and_faults_after_100_ms() {
    let clock = Clock::virtual_clock();
    let module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    link.send(1, &cmd(1, Mode::Speed, 5000)).unwrap();
    let mut samples = 0;
    let fault_at = loop {
        match link.recv(Duration::from_millis(50)).unwrap() {
            Some(Frame {
                message: Message::Fault { code, .. },
                ..
            }) => {
                assert_eq!(code, FaultCode::Watchdog);
                break clock.now();
            }
            Some(_) => samples += 1,
            None => panic!("no fault"),
        }
    };
    // The command arrives after its 14 wire bytes; 100 ms later the watchdog fires just after
    // the 20th sample (40 ppm fast clock: 4 µs early) left, so the fault's 10 bytes queue
    // behind that sample's 21 bytes. At 115200 baud a byte takes 86.8 µs.
    let byte_s = 10.0 / 115_200.0;
    let expected_s = 14.0 * byte_s + 0.100 - 4e-6 + 21.0 * byte_s + 10.0 * byte_s;
    assert!(
        (fault_at.as_secs_f64() - expected_s).abs() < 10e-6,
        "{fault_at:?} vs {expected_s}"
    );
    assert_eq!(samples, 20); // 5, 10, …, 100 ms
    assert!(!link.module().is_streaming());
    assert_eq!(link.recv(Duration::from_millis(50)).unwrap(), None);
}

#[test]
fn unknown_mode_is_answered_with_fault_motor() {
    let clock = Clock::virtual_clock();
    let module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    link.send(1, &cmd(1, Mode::Reserved(7), 0)).unwrap();
    let f = link.recv(Duration::from_millis(10)).unwrap().unwrap();
    assert_eq!(
        f.message,
        Message::Fault {
            code: FaultCode::Motor,
            detail: 7
        }
    );
}

#[test]
fn dropped_and_corrupted_frames_are_counted_by_the_host() {
    let clock = Clock::virtual_clock();
    let config = ModuleConfig {
        drop_rate: 0.05,
        corrupt_rate: 0.05,
        seed: 9,
        ..ModuleConfig::default()
    };
    let module = MockModule::new(config, clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    let mut got = 0u64;
    for tick in 0..400 {
        link.send(1, &cmd(tick, Mode::Duty, 2000)).unwrap();
        clock.advance(Duration::from_millis(5));
        while let Some(f) = link.recv(Duration::ZERO).unwrap() {
            got += u64::from(matches!(f.message, Message::Sample(_)));
        }
    }
    let c = link.counters();
    let faults = link.impairments();
    assert!(faults.dropped > 5 && faults.corrupted > 5);
    // Every corrupted frame is exactly one CRC or COBS error (or, rarely, another reject).
    assert_eq!(c.dropped(), faults.corrupted);
    // Each lost sample is a seq gap; nothing else is missing.
    assert_eq!(got, c.frames);
    assert_eq!(c.samples_lost, faults.dropped + faults.corrupted);
}

#[test]
fn broadcast_stop_all_ends_the_stream_and_the_current() {
    let clock = Clock::virtual_clock();
    let module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    link.send(1, &cmd(1, Mode::Duty, 5000)).unwrap();
    clock.advance(Duration::from_millis(50));
    while link.recv(Duration::ZERO).unwrap().is_some() {}
    assert!(link.module().true_current_a() > 0.1);
    link.send(BROADCAST, &Message::StopAll).unwrap();
    // At most the sample already on the wire still arrives; then silence.
    let mut after = 0;
    while link.recv(Duration::from_millis(20)).unwrap().is_some() {
        after += 1;
    }
    assert!(after <= 1, "{after}");
    assert!(!link.module().is_streaming());
    // The freewheeling current decays with L/R = 0.6 ms: gone after tens of ms.
    assert!(link.module().true_current_a().abs() < 1e-6);
}

#[test]
fn a_muted_module_is_a_timeout_in_virtual_time() {
    let clock = Clock::virtual_clock();
    let module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    link.mute = true;
    let err = identify(&mut link, &clock, 1, Duration::from_millis(250)).unwrap_err();
    assert!(
        matches!(
            err,
            crate::link::Error::Timeout {
                module: 1,
                waited_ms: 250,
                ..
            }
        ),
        "{err}"
    );
    assert_eq!(clock.now(), Duration::from_millis(250));
}

#[test]
fn the_watchdog_arms_with_the_stream_at_zero_duty_and_reports_the_silence_in_ms() {
    let clock = Clock::virtual_clock();
    let module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    // Zero duty: the motor never runs, the stream does.
    link.send(1, &cmd(1, Mode::Duty, 0)).unwrap();
    let mut samples = 0;
    let detail = loop {
        match link.recv(Duration::from_millis(50)).unwrap() {
            Some(Frame {
                message: Message::Fault { code, detail },
                ..
            }) => {
                assert_eq!(code, FaultCode::Watchdog);
                break detail;
            }
            Some(_) => samples += 1,
            None => panic!("no watchdog fault at zero duty"),
        }
    };
    assert_eq!(samples, 20);
    // 100 ms of silence, reported in ms.
    assert_eq!(detail, 100);
    assert!(!link.module().is_streaming());
}

#[test]
fn a_heartbeat_of_any_state_feeds_the_watchdog_and_only_running_starts_the_stream() {
    let clock = Clock::virtual_clock();
    let module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
    let mut link = ModuleLink::new(module, clock.clone());
    let beat = |state| Message::Heartbeat { state };
    // IDLE and a reserved state start nothing.
    link.send(1, &beat(ModuleState::Idle)).unwrap();
    link.send(1, &beat(ModuleState::Reserved(9))).unwrap();
    assert_eq!(link.recv(Duration::from_millis(20)).unwrap(), None);
    link.send(1, &beat(ModuleState::Running)).unwrap();
    // Fed every 50 ms by IDLE, FAULT and a reserved state in turn, it streams 300 ms on.
    let mut samples = 0;
    for state in [
        ModuleState::Idle,
        ModuleState::Fault,
        ModuleState::Reserved(3),
        ModuleState::Reserved(255),
        ModuleState::Idle,
        ModuleState::Idle,
    ] {
        let until = clock.now() + Duration::from_millis(50);
        while let Some(f) = link.recv(until.saturating_sub(clock.now())).unwrap() {
            assert!(matches!(f.message, Message::Sample(_)), "{f:?}");
            samples += 1;
        }
        link.send(1, &beat(state)).unwrap();
    }
    assert!(link.module().is_streaming());
    // The first sample one period after the stream started, then one a period: 59 or 60 in
    // 300 ms (the last may still be on the wire).
    assert!((59..=60).contains(&samples), "{samples}");
}
