//! The example recordings in `recordings/` were written by an earlier build: today's reader (and,
//! where installed, the Python `mcap` reader) must still read them, with the contents their README
//! describes.

use rig_daq::reader::{self, End};
use rig_daq::sample::{Quantity, Topic, Unit};

use crate::util::repo;

#[test]
fn the_example_recordings_still_read_back_as_documented() {
    let diff2 = reader::read(repo("recordings/mock-diff2-2s.mcap")).unwrap();
    assert_eq!(diff2.end, End::Finished);
    for n in [1u8, 2] {
        let currents: Vec<_> = diff2.samples_of(Topic::new(n, Quantity::Current)).collect();
        assert_eq!(currents.len(), 398);
        assert_eq!(currents[0].tick, 2);
        assert!(currents
            .iter()
            .all(|s| s.unit == Unit::Ampere && s.sequence.is_some() && s.device_time_us.is_some()));
        let commands = diff2.samples_of(Topic::new(n, Quantity::Command)).count();
        assert_eq!(commands, 400);
    }
    assert_eq!(diff2.metadata["rig"]["rig.configuration"], "diff2");
    assert!(diff2.attachment("rig.toml").is_some());

    use rig_daq::daemon::mock::test_current_a;
    let sensors = reader::read(repo("recordings/mock-sensors-2s.mcap")).unwrap();
    assert_eq!(sensors.end, End::Finished);
    for n in [1u8, 2] {
        let currents: Vec<_> = sensors
            .samples_of(Topic::new(n, Quantity::Current))
            .collect();
        assert_eq!(currents.len(), 400);
        // The known test current, within the chain's resolution (as in virtual_time.rs).
        let worst = currents
            .iter()
            .map(|s| (s.value - test_current_a(u32::from(n), s.host_time.as_secs_f64())).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.005, "wheel {n}: worst error {worst} A");
    }
    assert_eq!(
        sensors
            .samples_of(Topic::new(2, Quantity::BusVoltage))
            .count(),
        400
    );
}

#[test]
fn the_example_hil_recording_still_analyses_as_its_report_says() {
    let file = repo("recordings/hil-diff2-square.mcap");
    let rec = reader::read(&file).unwrap();
    assert_eq!(rec.end, End::Finished);
    for n in [1u8, 2] {
        assert_eq!(
            rec.samples_of(Topic::new(n, Quantity::Simulated)).count(),
            5143
        );
        assert_eq!(
            rec.samples_of(Topic::new(n, Quantity::Command)).count(),
            5143
        );
    }
    assert!(rec
        .events
        .iter()
        .any(|e| e.kind == "stop" && e.text == "path finished"));
    // The model's pose and twist, one of each per tick.
    assert_eq!(rec.body().len(), 5143);
    let input = rig_hil::recording::run_input(&file).unwrap();
    let run = rig_hil::analysis::analyze(&input, &Default::default()).unwrap();
    let report =
        std::fs::read_to_string(repo("recordings/hil-diff2-square.report/report.md")).unwrap();
    // The report's figures, as today's analysis computes them from the file.
    let lag = format!("Overall lag {:.3} ms", run.lag_s * 1e3);
    assert!(report.contains(&lag), "{lag} not in:\n{report}");
    let energy = format!("measured {:.3} J", run.energy_j.measured.absolute);
    assert!(report.contains(&energy), "{energy} not in:\n{report}");
}
