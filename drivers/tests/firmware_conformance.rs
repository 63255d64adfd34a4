//! The conformance suite (`rig_drivers::link::conformance`, what `rig check-module` runs)
//! against the reference firmware built for an ATmega2560 and run under simavr on a PTY.
//!
//! Needs the same tools as `firmware.rs` (scripts/setup-debian.sh); without them the test prints
//! "skipped: ..." and passes, unless RIG_FIRMWARE_TEST_REQUIRED=1. The simulator runs at most
//! as fast as real time and may run slower; the suite judges time by the module's clock.

// The shared host helpers serve firmware.rs too; this test uses a part of them.
#[allow(dead_code)]
mod firmware_host;

use firmware_host::{build, start, tool_missing, MODULE_ID};
use rig_drivers::link::conformance::{self, Options, Verdict};

#[test]
fn reference_firmware_passes_the_conformance_suite() {
    if let Some(why) = tool_missing() {
        assert!(
            std::env::var_os("RIG_FIRMWARE_TEST_REQUIRED").is_none(),
            "RIG_FIRMWARE_TEST_REQUIRED is set but {why}"
        );
        println!("skipped: {why}");
        return;
    }
    let build_dir = build();
    // A second attempt on a fresh simulator when the first fails: a host stalled past the
    // module's 100 ms watchdog on a loaded machine fails a check without the firmware at
    // fault, while a real departure fails both.
    let mut report = None;
    for attempt in 1..=2 {
        let (_sim, mut host) = start(&build_dir, &[]);
        let r = conformance::run(&mut host.link, &Options::new(MODULE_ID));
        println!("attempt {attempt}:\n{}", r.table());
        let passed = r.passed();
        report = Some(r);
        if passed {
            break;
        }
    }
    let report = report.expect("one attempt ran");
    assert!(report.passed(), "{}", report.table());
    // The one skip: the 16-bit wrap is 5½ minutes of stream away.
    let skipped: Vec<_> = report
        .results
        .iter()
        .filter(|r| matches!(r.verdict, Verdict::Skip { .. }))
        .map(|r| r.name)
        .collect();
    assert_eq!(skipped, ["seq-wrap"], "{}", report.table());
}
