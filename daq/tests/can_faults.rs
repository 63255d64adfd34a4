//! A drive module on CAN (rig's in-process bus, the real segmenting codec) that drops off the
//! bus and comes back: while it is gone its wheel has no samples and no error (CAN has no
//! connection to lose), its `TIME_SYNC`s time out and are counted; back on the bus, the next
//! `COMMAND` restarts its stream (its watchdog had stopped it), and the samples it took while
//! unheard are counted lost by their sequence numbers.

use std::time::Duration;

use rig_clock::Clock;
use rig_daq::calibration::Calibration;
use rig_daq::command::WheelCommand;
use rig_daq::sample::{Quantity, Sample};
use rig_daq::scheduler::Tick;
use rig_daq::source::{ModuleChannel, ModuleSource, Source};
use rig_drivers::acs712::{Acs712, Variant};
use rig_drivers::link::{CanBus, CanLink, Link, Message};
use rig_drivers::mock::module::serve::CanNode;
use rig_drivers::mock::module::{MockModule, ModuleConfig};

const PERIOD: Duration = Duration::from_millis(5);

fn tick(index: u64) -> Tick {
    Tick {
        index,
        deadline: PERIOD * (index as u32 + 1),
        lateness: Duration::ZERO,
        missed_before: 0,
    }
}

#[test]
fn a_can_module_off_the_bus_for_300_ms_comes_back_with_its_gap_counted() {
    let clock = Clock::virtual_clock();
    let bus = CanBus::new();
    let mut host = CanLink::new(bus.endpoint(), clock.clone());
    let module = MockModule::new(ModuleConfig::default(), clock.clone()).unwrap();
    let mut node = CanNode::new(module, bus.endpoint());
    // Its IDENTITY waits on the bus for the source's open (the node runs on this thread).
    host.send(1, &Message::Identify).unwrap();
    node.pump(clock.now(), Duration::ZERO).unwrap();
    let channels = vec![ModuleChannel {
        wheel: 1,
        channel: 0,
        calibration: Calibration::IDENTITY,
        acs712: Acs712::new(Variant::A05B, 5.0),
    }];
    let mut source = ModuleSource::open("m1", 1, host, clock.clone(), channels).unwrap();

    // Off the bus from tick 100 to tick 160 (300 ms), longer than its 100 ms watchdog.
    let mut currents: Vec<Sample> = Vec::new();
    for k in 0..300 {
        let t = tick(k);
        node.mute = (100..160).contains(&k);
        source.command(&t, WheelCommand::Duty(0.3)).unwrap();
        clock.advance(PERIOD);
        node.pump(clock.now(), Duration::ZERO).unwrap();
        let mut out = Vec::new();
        // No error while it is gone: nothing on CAN tells a silent node from an idle one.
        source.poll(&t, &mut out).unwrap();
        currents.extend(
            out.into_iter()
                .filter(|s| s.topic.quantity == Quantity::Current),
        );
    }
    let ticks_with: Vec<u64> = currents.iter().map(|s| s.tick).collect();
    // Samples every tick until it went, none while it was gone, and from the tick after it was
    // back (the first COMMAND it heard restarted its stream, one sample period later).
    let before = ticks_with.iter().filter(|&&k| k < 100).count();
    assert!(before >= 98, "{before}");
    assert!(
        !ticks_with.iter().any(|k| (100..161).contains(k)),
        "{ticks_with:?}"
    );
    let first_back = *ticks_with.iter().find(|&&k| k >= 160).unwrap();
    assert!(first_back <= 162, "first sample back at tick {first_back}");
    let after = ticks_with.iter().filter(|&&k| k >= 160).count();
    assert!(after >= 137, "{after}");

    // The samples it took while unheard (until its watchdog stopped it, 100 ms after the last
    // COMMAND it heard) are the gap in its sequence, and the health counts exactly those.
    let seqs: Vec<u64> = currents.iter().map(|s| s.sequence.unwrap()).collect();
    let i = ticks_with.iter().position(|&k| k >= 160).unwrap();
    let gap = seqs[i] - seqs[i - 1] - 1;
    assert!((19..=21).contains(&gap), "{} then {}", seqs[i - 1], seqs[i]);
    for w in seqs[..i].windows(2).chain(seqs[i..].windows(2)) {
        assert_eq!(w[1], w[0] + 1, "{seqs:?}");
    }
    let h = source.health().unwrap();
    assert_eq!(h.dropped, gap, "{h:?}");
    // TIME_SYNCs at ticks 100, 120 and 140 went unanswered.
    assert_eq!(h.timeouts, 3, "{h:?}");
    // Its watchdog FAULT went nowhere: the node was off the bus.
    assert_eq!(source.faults(), 0);
    assert!(node.muted_frames > 2 * gap, "{}", node.muted_frames);
}
