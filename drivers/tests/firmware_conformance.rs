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
    let (_sim, mut host) = start(&build_dir, &[]);
    let report = conformance::run(&mut host.link, &Options::new(MODULE_ID));
    println!("{}", report.table());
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
